"""Split faults: each fault surface's nodes duplicated so that its two sides are separate
(``--split-faults``), ready for contact or cohesive elements.

Around every node of a fault the tets that hold it fall into *sides*: two tets are on the
same side when they share a face through the node that is no fault face. Sides are the
connected components of that relation (a sort over the tets' faces and one sparse
connected-components call; no loop over nodes): two for a node inside one fault, four on
the line where two faults cross, three where a splay ends on its main fault, and one on a
tip edge, where the fault ends inside the block and the tets around the edge stay joined —
so tip edges stay shared and the split closes there, by construction. The first side
keeps the node; each other side gets a copy at the same place.
Fault faces then exist twice: ``fault_<name>`` on the side its normal points away from
(outward from that side's tets) and ``fault_<name>_pos`` on the other, reversed (outward
from its tets). Every other face takes the nodes of the tet that holds it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from terramesh.check.topology import TET_FACES, face_owners, face_sides, row_view
from terramesh.errors import InputError
from terramesh.records import TetMesh, index_dtype


def split_faults(mesh: TetMesh) -> tuple[TetMesh, np.ndarray]:
    """The mesh with its faults split, and the node pairs ``(k, 3)``: fault tag id (of the
    ``fault_<name>`` faces), the node, its copy on another side (0-based ids; a node with
    several copies, on a crossing or a splay's end, has a pair for each).

    Raises
    ------
    InputError
        If the mesh has no fault faces, or is split already.
    """
    if mesh.meta.get("split_faults"):
        raise InputError("expected a mesh whose faults are not split yet, found one split already")
    ids = [mesh.tag_ids[f.tag] for f in mesh.faults if f.tag in mesh.tag_ids]
    on_fault = np.isin(mesh.face_tags, ids)
    if not on_fault.any():
        raise InputError("expected fault faces to split (--split-faults needs --faults), found none")
    T = mesh.tets.astype(np.int64)
    faces = mesh.boundary_faces.astype(np.int64)
    n = mesh.n_points
    where, label = _sides(T, faces, on_fault, n)
    # The first side of each node (its lowest incidence) keeps it; the others are copies.
    node_of = T[where]
    first = np.full(n, np.iinfo(np.int64).max)
    np.minimum.at(first, node_of, np.arange(len(node_of)))
    keeps = label == label[first[node_of]]
    sides, copy_of = np.unique(label[~keeps], return_index=True)
    new_id = np.full(label.max() + 1 if len(label) else 0, -1, np.int64)
    new_id[sides] = n + np.arange(len(sides))
    origin = node_of[~keeps][copy_of]
    T2 = T.copy()
    T2[where] = np.where(keeps, node_of, new_id[label])
    out_faces, out_tags, names = _split_faces(mesh, T, T2, faces, on_fault)
    # The pairs: for each copy, the original node and a fault whose faces it lies on.
    fault_face = np.isin(out_tags % 1000, ids)
    v, t = out_faces[fault_face].ravel(), np.repeat(out_tags[fault_face] % 1000, 3)
    c, at = np.unique(v[v >= n], return_index=True)
    tag_of_copy = np.zeros(len(origin), np.int64)
    tag_of_copy[c - n] = t[v >= n][at]
    pairs = np.column_stack([tag_of_copy, origin, np.arange(n, n + len(origin))])
    points = np.vstack([mesh.points, mesh.points[origin]])
    idt = index_dtype(len(points))
    split_mesh = replace(
        mesh,
        points=points,
        tets=T2.astype(idt),
        boundary_faces=out_faces.astype(idt),
        face_tags=out_tags.astype(np.int32),
        tag_names=names,
        meta={**mesh.meta, "split_faults": True, "split_copies": int(len(origin))},
    )
    return split_mesh, pairs


def _sides(T: np.ndarray, faces: np.ndarray, on_fault: np.ndarray, n: int):
    """The incidences (tet, local vertex) of the fault nodes — ``where``, as from
    :func:`numpy.nonzero` — and the side (a component label) of each."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    split = np.zeros(n, bool)  # candidates; a node whose tets stay joined (a tip) keeps one side
    split[faces[on_fault].ravel()] = True
    inc = np.full(T.shape, -1, np.int64)
    where = np.nonzero(split[T])
    inc[where] = np.arange(len(where[0]))
    # The faces of the tets holding them, through at least one of them, nodes sorted (with
    # their local vertices) so a face's two tets give equal rows.
    cand = np.unique(where[0])
    loc = np.broadcast_to(TET_FACES, (len(cand), 4, 3)).reshape(-1, 3)
    tet = np.repeat(cand, 4)
    nodes = T[tet[:, None], loc]
    keep = split[nodes].any(axis=1)
    tet, loc, nodes = tet[keep], loc[keep], nodes[keep]
    order = np.argsort(nodes, axis=1)
    nodes = np.take_along_axis(nodes, order, axis=1)
    loc = np.take_along_axis(loc, order, axis=1)
    key = row_view(nodes)
    fault_keys = np.unique(row_view(np.sort(faces[on_fault], axis=1)))
    pos = np.minimum(np.searchsorted(fault_keys, key), len(fault_keys) - 1)
    joins = fault_keys[pos] != key  # faces through which the two tets are on one side
    srt = np.argsort(key, kind="stable")
    same = key[srt[1:]] == key[srt[:-1]]
    a, b = srt[:-1][same], srt[1:][same]
    a, b = a[joins[a]], b[joins[a]]
    ia, ib = inc[tet[a][:, None], loc[a]], inc[tet[b][:, None], loc[b]]
    link = (ia >= 0) & (ib >= 0)
    q = len(where[0])
    g = sp.coo_matrix((np.ones(int(link.sum())), (ia[link], ib[link])), shape=(q, q))
    return where, connected_components(g, directed=False)[1]


def _split_faces(mesh: TetMesh, T: np.ndarray, T2: np.ndarray, faces: np.ndarray, on_fault: np.ndarray):
    """Every face through the nodes of the tet holding it after the split (``T2``); fault
    faces once per side, the ``+`` side reversed and tagged ``fault_<name>_pos`` (tag id +
    1000). Returns (faces, tags, tag names)."""
    neg_t, _ = face_owners(T, faces)  # (every face but the faults': the tet holding it)
    fpos = np.flatnonzero(on_fault)
    fneg, _, pos_t, _ = face_sides(T, mesh.points, faces[fpos])
    neg_t[fpos] = fneg

    def through(owner, f):  # the face's nodes as the owner tet has them after the split
        local = np.argmax(T[owner][:, None, :] == f[:, :, None], axis=2)
        return T2[owner[:, None], local]

    pos_tags = mesh.face_tags[fpos] + 1000
    names = dict(mesh.tag_names)
    for t in np.unique(pos_tags).tolist():
        names[int(t)] = names[int(t) - 1000] + "_pos"
    out_faces = np.concatenate([through(neg_t, faces), through(pos_t, faces[fpos])[:, ::-1]])
    out_tags = np.concatenate([mesh.face_tags, pos_tags]).astype(np.int64)
    return out_faces, out_tags, names
