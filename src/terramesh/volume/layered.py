"""The uniform column lattice of a layered model: node levels on every horizon, pinch-outs merged.

Every surface node owns a column of ``L + 1`` nodes; layer ``i`` of the model owns the levels
``K_{i-1} .. K_i`` (``n_i = K_i - K_{i-1}`` sub-layers of equal thickness in each column), so
level ``K_i`` lies exactly on the base of layer ``i`` in every column and the level structure
is the same everywhere — the lowest-index prism split of the plain lattice still conforms
with no search (:func:`terramesh.volume.prisms.split_prisms`).

Where a layer is absent (outcrop, pinch-out, collapse below the minimum thickness) its levels
coincide in that column and are merged into one node. The split is made on the unmerged ids
and then mapped: a prism with one collapsed vertical edge loses the tets holding both ends of
it and keeps the two tets of the pyramid it has become, with two collapsed edges the one tet,
with three none. Neighbours see the same merged ids on their shared faces, so the mesh still
conforms, and every tet left is positive (its doubled vertical edge has positive length:
volume = area_xy h / 3). Faces between two materials — read off the horizon levels, no search
— are tagged ``horizon_<upper layer>``, oriented up (their normal points into the layer above).
"""

from __future__ import annotations

import logging

import numpy as np

from terramesh._version import __version__
from terramesh.check.geometry import pl_integral
from terramesh.check.topology import distinct_rows
from terramesh.errors import MeshingError
from terramesh.records import FAULT_TAG_BASE, Lattice, TetMesh, index_dtype
from terramesh.surface.record import Surface
from terramesh.volume.fault_faces import fault_surfaces, fault_tag_name, oriented_trace_edges
from terramesh.volume.prisms import merged_levels, split_prisms, wall_faces
from terramesh.volume.shell import shell_faces

log = logging.getLogger(__name__)

#: First tag id of the horizons (``horizon_<name>``), after the walls and before the faults.
HORIZON_TAG_BASE = 50


def sublayer_counts(bases: np.ndarray, z_top: np.ndarray, asked: tuple, total: int) -> list[int]:
    """Sub-layers per layer: as asked (``asked[k]``), else about ``total`` in all shared in
    proportion to the layers' mean thickness, at least 1 each."""
    tops = np.vstack([z_top[None, :], bases[:-1]])
    mean = np.maximum((tops - bases).mean(axis=1), 0.0)
    free = [k for k, a in enumerate(asked) if a is None]
    left = max(total - sum(a for a in asked if a is not None), len(free))
    share = mean[free] / max(mean[free].sum(), 1e-300) * left if free else []
    out = list(asked)
    for k, s in zip(free, share, strict=True):
        out[k] = max(1, int(round(s)))
    return [int(n) for n in out]


def layer_volumes(surface: Surface, bases: np.ndarray) -> dict[int, float]:
    """Exact volume (m³) of each layer between its piecewise-linear top and base on the
    surface's triangles: area_xy times the mean of the three vertex thicknesses, summed."""
    tops = np.vstack([surface.points[None, :, 2], bases[:-1]])
    t = tops - bases  # (layers, nodes)
    return {k + 1: pl_integral(surface.points, surface.triangles, t[k]) for k in range(len(bases))}


def column_levels(z_top: np.ndarray, bases: np.ndarray, counts: list[int]) -> np.ndarray:
    """Elevations (n, L + 1) of every column's levels: each layer split into equal parts."""
    n = len(z_top)
    Z = np.empty((n, sum(counts) + 1))
    top = z_top
    k = 0
    for b, m in zip(bases, counts, strict=True):
        f = np.arange(m) / m
        Z[:, k : k + m] = top[:, None] - f[None, :] * (top - b)[:, None]
        k += m
        top = b
    Z[:, -1] = bases[-1]
    return Z


def horizon_faces(tri: np.ndarray, node: np.ndarray, counts: list[int], L: int):
    """The faces between materials, read off the lattice: on each horizon level ``K_j`` the
    surface's triangles (counter-clockwise from above: oriented up), merged. A face that is
    degenerate, or the same as the one a level up (the layer between is absent over the whole
    triangle: the face is the base of a layer higher up, or the top), or the bottom face, is
    dropped; what remains is the base of layer ``j`` with layer ``j``'s tets above it and the
    first layer present below. Returns (faces (k, 3), upper material id per face)."""
    base = tri.astype(np.int64) * (L + 1)
    levels = np.cumsum(counts)[:-1]
    up = node[base]  # the top faces
    bottom = np.sort(node[base + L], axis=1)
    faces, mats = [], []
    for j, K in enumerate(levels.tolist()):  # a loop over the horizons, each vectorised over triangles
        f = node[base + K]
        keep = distinct_rows(f) & np.any(f != up, axis=1) & np.any(np.sort(f, axis=1) != bottom, axis=1)
        faces.append(f[keep])
        mats.append(np.full(int(keep.sum()), j + 1, np.int32))
        up = f
    if not faces:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int32)
    return np.concatenate(faces), np.concatenate(mats)


def _fault_faces(surface: Surface, faults, L: int, node: np.ndarray, points: np.ndarray, tag_names: dict):
    """Each fault's quads under its trace edges in every sub-layer, merged like the tets, those
    within its depth extent; adds the tag names. Returns (faces (k, 3), tags (k,))."""
    faces, tags = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.int32)]
    for i, f in enumerate(faults):
        e = oriented_trace_edges(surface, f)
        tag = FAULT_TAG_BASE + i
        cols, levels, _ = wall_faces(e, np.full(len(e), tag, np.int32), L)
        ids = node[cols * (L + 1) + levels]
        ok = distinct_rows(ids)
        if f.depth is not None:  # faces wholly within the extent below the local surface
            depth = surface.points[cols, 2] - points[ids, 2]
            ok &= np.all(depth <= f.depth * (1 + 1e-12), axis=1)
        faces.append(ids[ok])
        tags.append(np.full(int(ok.sum()), tag, np.int32))
        tag_names[tag] = fault_tag_name(f.name)
    return np.concatenate(faces), np.concatenate(tags)


def layered_lattice(
    surface: Surface, bases: np.ndarray, counts: list[int], names: tuple, *, faults=(), info: dict | None = None
) -> TetMesh:
    """The uniform column lattice of a layered model under ``surface``.

    Parameters
    ----------
    surface : Surface
        The top surface (structured or adaptive).
    bases : ndarray, (n_layers, n_nodes)
        Base elevation of each layer under each surface node (m), non-increasing down the
        list, at most the topography, the last one the flat bottom (see
        :meth:`terramesh.volume.geology.GeologicalModel.bases_at`).
    counts : list of int
        Sub-layers per layer.
    names : tuple of str
        Layer (material) names, top to bottom: material ``k + 1`` is ``names[k]``.
    faults : sequence of terramesh.input.faults.Fault, optional
        Vertical faults whose traces are edges of ``surface`` (adaptive): their quads, split by
        the prisms' rule and merged like them, are tagged ``fault_<name>`` down to each fault's
        depth extent below the surface; they cut the horizons conformingly (same lattice).
    info : dict, optional
        Extra lattice numbers recorded in ``mesh.lattice.info``.
    """
    z_top = surface.points[:, 2]
    n, L = len(z_top), int(sum(counts))
    if np.any(np.diff(np.vstack([z_top[None, :], bases]), axis=0) > 0):
        raise MeshingError("expected layer bases non-increasing down every column and under the topography")
    Z = column_levels(z_top, bases, counts)  # (n, L + 1)
    if np.any(Z[:, -1] >= z_top):
        raise MeshingError("expected the block bottom under the topography in every column")
    # Merge coincident levels of a column into the first node of their run.
    first = merged_levels(Z)
    new_run = first == np.arange(L + 1)[None, :]
    rep = (np.arange(n)[:, None] * (L + 1) + first).ravel()
    used = np.flatnonzero(new_run.ravel())
    idt = index_dtype(len(used))
    remap = np.full(n * (L + 1), -1, np.int64)
    remap[used] = np.arange(len(used))
    node = remap[rep]  # lattice id (c (L + 1) + k) -> merged, compact id
    points = np.empty((len(used), 3))
    points[:, :2] = np.repeat(surface.points[:, :2], L + 1, axis=0)[used]
    points[:, 2] = Z.ravel()[used]
    # Split layer 0 once on the unmerged ids, shift it to every layer (as the plain lattice),
    # map through the merge and drop the tets that lost a vertex.
    base = surface.triangles.astype(np.int64) * (L + 1)
    layer0 = split_prisms(np.concatenate([base + 1, base], axis=1))  # (3 m, 4)
    unit = np.repeat(np.arange(len(counts)), counts)  # layer of each sub-layer
    # A tet can only lose a vertex where a column has a merged level: check just those.
    merged_col = ~new_run.all(axis=1)  # columns with a merged level
    col0 = layer0 // (L + 1)  # the column of each vertex (the same in every sub-layer)
    maybe = merged_col[col0].any(axis=1)
    tets, mats = [], []
    for k in range(L):  # a loop over sub-layers, each vectorised over prisms
        t = node[layer0 + k]
        ok = np.ones(len(t), bool)
        ok[maybe] = distinct_rows(t[maybe])
        tets.append(t if ok.all() else t[ok])
        mats.append(np.full(int(ok.sum()), unit[k] + 1, np.int32))
    T = np.concatenate(tets).astype(idt)
    M = np.concatenate(mats)
    cols, levels, tags = shell_faces(surface, L)
    F = node[cols * (L + 1) + levels]
    keep = distinct_rows(F)
    hf, hm = horizon_faces(surface.triangles, node, counts, L)
    tag_names = {1: "top", 2: "bottom", 3: "west", 4: "east", 5: "south", 6: "north"}
    tag_names.update({HORIZON_TAG_BASE + k: f"horizon_{nm}" for k, nm in enumerate(names[:-1])})
    ff, ft = _fault_faces(surface, faults, L, node, points, tag_names)
    faces = np.concatenate([F[keep], hf, ff]).astype(idt)
    ftags = np.concatenate([tags[keep], HORIZON_TAG_BASE + hm - 1, ft]).astype(np.int32)
    lattice = Lattice(
        "uniform",
        {
            "layers": L,
            "sublayers": list(counts),
            "columns": n,
            "z_bottom": float(Z[0, -1]),
            "merged_nodes": int(n * (L + 1) - len(used)),
            **(info or {}),
        },
    )
    mesh = TetMesh(
        points,
        T,
        M,
        faces,
        ftags,
        tag_names,
        {k + 1: nm for k, nm in enumerate(names)},
        crs=surface.crs,
        lattice=lattice,
        faults=fault_surfaces(faults),
        meta={"terramesh_version": __version__},
    )
    log.info("layered lattice: %d nodes (%d merged), %d tets in %d layers", mesh.n_points, n * (L + 1) - len(used), mesh.n_tets, len(names))
    return mesh
