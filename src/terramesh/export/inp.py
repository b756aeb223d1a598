"""Abaqus / CalculiX input (``.inp``): mesh, sets and surfaces (the runnable gravity deck
of ``terramesh export --calculix`` appends materials, conditions and a step: fem/calculix.py).

Written:

- ``*NODE, NSET=NALL`` (1-based ids), ``*ELEMENT, TYPE=C3D4, ELSET=EALL`` — the node order
  of C3D4 is ours (positive volume: node 4 on the side of the normal of 1-2-3);
- per material: ``*ELSET`` of its tets and ``*NSET`` of their nodes (names upper-cased);
- per boundary tag: ``*NSET`` of its nodes, ``*ELSET`` of the tets that own its faces, and
  an element-based ``*SURFACE, NAME=<TAG>, TYPE=ELEMENT`` (``elem, S1..S4``, with C3D4
  faces S1 = 1-2-3, S2 = 1-4-2, S3 = 2-4-3, S4 = 3-4-1);
- per internal (fault) tag: the ``*NSET`` and both sides as surfaces, ``<TAG>_NEG`` (faces
  of the tets the recorded normals point away from) and ``<TAG>_POS`` (the other side), with
  their ``*ELSET``s, ready for split nodes or cohesive elements; and ``<TAG>_EDGES``, the
  ``*NSET`` of its tip edges where it ends inside the block
  (:func:`terramesh.check.topology.fault_tip_edges`);
- provenance as ``**`` comment lines (``** terramesh-meta: {json}``).
"""

from __future__ import annotations

import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from terramesh.check.topology import face_owners, face_sides, fault_tip_edges, marked
from terramesh.errors import InputError
from terramesh.export import _text
from terramesh.export._atomic import atomic
from terramesh.export._meta import crs_wkt, distinct_ids, meta_json, parse_meta
from terramesh.records import FAULT_TAG_BASE, TetMesh

#: C3D4 faces (0-based local nodes) S1..S4.
C3D4_FACES = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])


def set_name(name: str) -> str:
    """A name Abaqus and CalculiX accept: letters, digits, underscore; starts with a letter."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name).upper()
    return s if s[:1].isalpha() else f"S_{s}"


#: Longest number field CalculiX reads (its cards are parsed in fields of at most 20 characters).
FIELD_WIDTH = 20


def number(v: float) -> str:
    """``v`` in at most :data:`FIELD_WIDTH` characters: the shortest string that reads back
    exactly (Python's ``repr``) when it fits, else the most significant digits that do — only
    magnitudes below 0.1 or from 1e17 need fewer than 17 (e.g. a coordinate's round-off,
    -1.1368683772161603e-13, becomes -1.136868377216e-13)."""
    r = repr(float(v))
    if len(r) <= FIELD_WIDTH:
        return r
    for p in range(16, 0, -1):
        r = f"{v:.{p}g}"
        if len(r) <= FIELD_WIDTH:
            return r
    raise InputError(f"expected a number CalculiX can read in {FIELD_WIDTH} characters, found {v!r}")


def _node_lines(P: np.ndarray, f) -> None:
    """``id, x, y, z`` lines, every number in at most :data:`FIELD_WIDTH` characters: ``%.17g``
    (exact, <= 20 characters for magnitudes in [0.1, 1e17) and zero) at array speed
    (:mod:`._text`), and :func:`number` for the rows holding any other magnitude (rare:
    round-off near zero)."""
    a = np.abs(P)
    odd = np.flatnonzero(np.any(((a < _text.FLOAT_MIN) & (a > 0)) | (a >= _text.FLOAT_MAX) | ~np.isfinite(P), axis=1))
    if len(odd) and not np.all(np.isfinite(P[odd])):
        raise InputError("expected finite node coordinates, found NaN or infinite ones")
    lo = 0
    for i in [*odd.tolist(), len(P)]:  # the few odd rows one by one, the runs between them at machine speed
        if i > lo:
            _text.node_lines(lo + 1, P[lo:i], f)
        if i < len(P):
            f.write(f"{i + 1}, {number(P[i, 0])}, {number(P[i, 1])}, {number(P[i, 2])}\n".encode())
        lo = i + 1


def _face_edges(edges: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Indices (unique) into ``edges`` (k, 2) of the edges of ``faces``."""
    key = np.sort(edges, axis=1)
    n = int(key.max()) + 1
    k = key[:, 0].astype(np.int64) * n + key[:, 1]
    order = np.argsort(k)
    fe = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1).astype(np.int64)
    q = np.unique(fe[:, 0] * n + fe[:, 1])
    return order[np.searchsorted(k[order], q)]


def _tip_sets(mesh: TetMesh, quadratic) -> bytes:
    """``*NSET, NSET=<FAULT>_EDGES`` of each fault's tip edges (where it ends inside the
    block: the nodes a split keeps shared), with their mid-side nodes for C3D10."""
    out = []
    for t, e in fault_tip_edges(mesh).items():
        nodes = np.unique(e)
        if quadratic is not None:
            key = np.sort(quadratic[0], axis=1).astype(np.int64)
            n = int(max(key.max(), e.max())) + 1
            mid = np.flatnonzero(np.isin(key[:, 0] * n + key[:, 1], e[:, 0] * n + e[:, 1]))
            nodes = np.concatenate([nodes, mesh.n_points + mid])
        out.append(f"*NSET, NSET={set_name(mesh.tag_names[t])}_EDGES\n".encode() + _id_lines(nodes + 1))
    return b"".join(out)


def _id_lines(ids: np.ndarray, f=None) -> bytes:
    """Ids 16 to a line (the Abaqus limit), comma separated; written to ``f`` if given (then
    b"" is returned), else returned."""
    ids = np.asarray(ids, dtype=np.int64)
    full = len(ids) // 16 * 16
    rest = (", ".join(str(v) for v in ids[full:].tolist()) + "\n").encode() if full < len(ids) else b""
    if f is not None:
        if full:
            _text.int_lines(ids[:full].reshape(-1, 16), [b", "] * 15 + [b"\n"], f)
        f.write(rest)
        return b""
    return (_text.int_lines(ids[:full].reshape(-1, 16), [b", "] * 15 + [b"\n"]) if full else b"") + rest


#: Abaqus/CalculiX C3D10 mid-edge nodes 5..10: the edges (1-2, 2-3, 3-1, 1-4, 2-4, 3-4).
C3D10_EDGES = np.array([[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]])


def _material_sets(f, mesh: TetMesh, nodes_of) -> None:
    """``*ELSET`` of each material's tets and ``*NSET`` of its nodes (``nodes_of``: a
    material's index -> its nodes, ascending)."""
    mats = distinct_ids(mesh.materials)
    for i, m in enumerate(mats):
        name = set_name(mesh.material_names.get(m, f"material_{m}"))
        sel = np.arange(mesh.n_tets) if len(mats) == 1 else np.flatnonzero(mesh.materials == m)
        f.write(f"*ELSET, ELSET={name}\n".encode())
        _id_lines(sel + 1, f)
        f.write(f"*NSET, NSET={name}_NODES\n".encode())
        _id_lines(nodes_of(i) + 1, f)


def _material_nodes(mesh: TetMesh) -> list[np.ndarray]:
    """Each material's nodes, ascending (by marking)."""
    mats = distinct_ids(mesh.materials)
    if len(mats) == 1:
        return [marked(mesh.tets, mesh.n_points)]
    return [marked(mesh.tets[mesh.materials == m], mesh.n_points) for m in mats]


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False, deck: bytes = b"", quadratic: tuple | None = None) -> list[Path]:
    """Write the mesh, sets and surfaces as an Abaqus/CalculiX input file, then ``deck``
    (model and step keywords) if given.

    ``quadratic = (edges (k, 2), tet_edges (n_tets, 6))`` writes C3D10 elements instead: node
    ``n_points + 1 + e`` at the midpoint of edge ``e``, each tet's mid-edge nodes in the order of
    :data:`C3D10_EDGES` (``tet_edges[t, j]`` the edge of its local pair ``C3D10_EDGES[j]``), and
    every tag's node set with the mid-edge nodes of its faces."""
    P, T, F = mesh.points, mesh.tets, mesh.boundary_faces
    if quadratic is not None:
        edges, tet_edges = quadratic
        P = np.vstack([P, 0.5 * (P[edges[:, 0]] + P[edges[:, 1]])])

    def owners():
        return face_owners(T, F, local=C3D4_FACES) if len(F) else (np.zeros(0, np.int64), np.zeros(0, np.int64))

    # (the faces' owners and the materials' nodes on a second thread while the nodes and
    # elements are formatted: NumPy's gathers and sorts run without the GIL)
    with ThreadPoolExecutor(1) as pool, atomic(path, overwrite) as tmp, open(tmp, "wb") as f:
        found = pool.submit(owners)
        material_nodes = pool.submit(_material_nodes, mesh)
        f.write(b"** terramesh: linear tetrahedral mesh (C3D4)\n")
        f.write(f"** CRS: {(crs_wkt(mesh) or 'unknown')[:200]}\n".encode())
        f.write(b"** terramesh-meta: " + meta_json(mesh).replace("\n", " ").encode("utf-8") + b"\n")
        f.write(b"*HEADING\nterramesh mesh\n*NODE, NSET=NALL\n")
        _node_lines(P, f)
        # (Abaqus allows at most 16 entries a line: id and 10 nodes fit on one)
        f.write(b"*ELEMENT, TYPE=C3D4, ELSET=EALL\n" if quadratic is None else b"*ELEMENT, TYPE=C3D10, ELSET=EALL\n")
        if quadratic is None:  # (numbered and 1-based by the kernel: no copy of the mesh)
            _text.int_lines(T, [b", "] * 4 + [b"\n"], f, first=1, add=1)
        for lo in range(0, len(T) if quadratic is not None else 0, _text.ROWS):  # (C3D10: a chunk at a time)
            hi = min(lo + _text.ROWS, len(T))
            _text.int_lines(np.hstack([T[lo:hi], mesh.n_points + tet_edges[lo:hi]]), [b", "] * 10 + [b"\n"], f, first=lo + 1, add=1)
        _material_sets(f, mesh, lambda i: material_nodes.result()[i])
        owner, side = found.result()
        split = bool(mesh.meta.get("split_faults"))  # each fault side a surface of its own tets
        for t in np.unique(mesh.face_tags).tolist():
            name = set_name(mesh.tag_names.get(t, f"tag_{t}"))
            sel = mesh.face_tags == t
            tag_nodes = marked(F[sel], len(P))
            if quadratic is not None:
                tag_nodes = np.concatenate([tag_nodes, mesh.n_points + _face_edges(edges, F[sel])])
            f.write(f"*NSET, NSET={name}\n".encode() + _id_lines(tag_nodes + 1))
            if t >= FAULT_TAG_BASE and not split:
                # An internal surface: both sides, for split nodes or cohesive elements.
                # NEG: the tets its normals point away from (read back as these faces).
                nt_, ns_, pt_, ps_ = face_sides(T, P, F[sel], local=C3D4_FACES)
                for suffix, tt, ss in (("NEG", nt_, ns_), ("POS", pt_, ps_)):
                    f.write(f"*ELSET, ELSET={name}_{suffix}_ELEMENTS\n".encode() + _id_lines(np.unique(tt) + 1))
                    f.write(f"*SURFACE, NAME={name}_{suffix}, TYPE=ELEMENT\n".encode())
                    f.write(_text.int_lines(np.column_stack([tt + 1, ss + 1]), [b", S", b"\n"]))
                continue
            f.write(f"*ELSET, ELSET={name}_ELEMENTS\n".encode() + _id_lines(marked(owner[sel], len(T)) + 1))
            f.write(f"*SURFACE, NAME={name}, TYPE=ELEMENT\n".encode())
            # One data line per face: element, S<k>.
            rows = np.column_stack([owner[sel] + 1, side[sel] + 1])
            f.write(_text.int_lines(rows, [b", S", b"\n"]))
        f.write(_tip_sets(mesh, quadratic))
        f.write(deck)
    return [path]


def read(path: Path) -> TetMesh:
    """Read an ``.inp`` written by :func:`write` or a CalculiX deck of ``export --calculix``
    (nodes, C3D4 or C3D10 — its corners —, material ELSETs, SURFACEs; the deck's steps and
    output requests are skipped)."""
    text = path.read_text(encoding="utf-8", errors="replace")
    if "*NODE" not in text.upper():
        raise InputError(f"expected an Abaqus/CalculiX .inp with *NODE at '{path}', found none")
    m = re.search(r"^\*\* terramesh-meta: (.*)$", text, re.M)
    names = parse_meta(m.group(1) if m else None)
    tag_names, mat_names = names["tag_names"], names["material_names"]
    nodes, elems, elsets, surfaces = _keyword_blocks(text, path)
    if nodes is None or elems is None:
        raise InputError(f"expected *NODE and *ELEMENT, TYPE=C3D4 in '{path}'")
    node_ids = nodes[:, 0].astype(np.int64)
    lookup = np.full(node_ids.max() + 1, -1, np.int64)
    lookup[node_ids] = np.arange(len(node_ids))
    tets = lookup[elems[:, 1:]]
    used = np.unique(tets)
    if len(used) < len(nodes):  # (the mid-edge nodes of a C3D10 deck: not vertices of the mesh)
        keep = np.full(len(nodes), -1, np.int64)
        keep[used] = np.arange(len(used))
        nodes, tets = nodes[used], keep[tets]
    elem_lookup = np.full(elems[:, 0].max() + 1, -1, np.int64)
    elem_lookup[elems[:, 0]] = np.arange(len(elems))
    mats = np.ones(len(tets), np.int32)
    for mid, name in mat_names.items():
        if set_name(name) in elsets:
            mats[elem_lookup[elsets[set_name(name)]]] = mid
    faces, ftags = [], []
    for tid, name in tag_names.items():
        key = set_name(name) if set_name(name) in surfaces else set_name(name) + "_NEG"
        if key in surfaces:
            el, s = surfaces[key]
            t = tets[elem_lookup[el]]
            # C3D4 faces are numbered with the normal into the tet: reverse them to outward.
            faces.append(np.take_along_axis(t, C3D4_FACES[s - 1][:, ::-1], axis=1))
            ftags.append(np.full(len(el), tid, np.int32))
    return TetMesh(
        nodes[:, 1:],
        tets,
        mats,
        np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
        np.concatenate(ftags) if ftags else np.zeros(0, np.int32),
        **names,
    )


def _keyword_blocks(text: str, path: Path):
    """The ``*NODE``, ``*ELEMENT, TYPE=C3D4``, ``*ELSET`` and ``*SURFACE`` data of a deck:
    (nodes (n, 4), elements (m, 5), {elset: ids}, {surface: (elements, sides)})."""
    blocks = re.split(r"^(\*[^*\n][^\n]*)\n", text, flags=re.M)
    nodes = elems = None
    elsets, surfaces = {}, {}
    for head, body in zip(blocks[1::2], blocks[2::2], strict=True):
        key = head.upper().replace(" ", "")
        data = "\n".join(ln for ln in body.splitlines() if not ln.startswith("**"))
        opts = dict(kv.split("=", 1) for kv in key.split(",")[1:] if "=" in kv)
        word = key.split(",")[0]  # (the keyword itself: *NODE, not *NODE PRINT or *NODE FILE)
        try:
            if word == "*NODE":
                nodes = np.array(data.replace(",", " ").split(), dtype=np.float64).reshape(-1, 4)
            elif word == "*ELEMENT" and opts.get("TYPE") in ("C3D4", "C3D10"):
                # (a C3D10 deck: its corners are the tet, the mid-edge nodes are dropped)
                width = 5 if opts["TYPE"] == "C3D4" else 11
                elems = np.array(data.replace(",", " ").split(), dtype=np.int64).reshape(-1, width)[:, :5]
            elif word == "*ELSET" and "ELSET" in opts:
                elsets[opts["ELSET"]] = np.array(data.replace(",", " ").split(), dtype=np.int64)
            elif word == "*SURFACE" and "NAME" in opts:
                parts = data.replace(",", " ").split()
                surfaces[opts["NAME"]] = (
                    np.array(parts[0::2], dtype=np.int64),
                    np.array([int(s[1:]) for s in parts[1::2]], dtype=np.int64),
                )
        except ValueError as exc:
            raise InputError(f"expected numbers in the {head.strip()} block of '{path}', found ({exc})") from None
    return nodes, elems, elsets, surfaces
