"""Vertical cross-sections of a mesh: the cut polygons of every tet the plane crosses (they
tile the section exactly) and the lines where fault surfaces cross it."""

from __future__ import annotations

import numpy as np

from terramesh.records import FAULT_TAG_BASE, TetMesh


def section_polygons(mesh: TetMesh, a: np.ndarray, b: np.ndarray):
    """The tets cut by the vertical plane through xy points ``a`` and ``b``, between them
    (the endpoints honoured, not the line extended to the walls): their indices and polygons
    (k, 4, 2) in (distance along a→b, z) — triangles repeat their last vertex."""
    P, T = mesh.points, mesh.tets
    length = float(np.linalg.norm(b - a))
    d = (b - a) / length
    nrm = np.array([-d[1], d[0]])
    side = (P[:, :2] - a) @ nrm
    along = (P[:, :2] - a) @ d
    cut = np.flatnonzero(_straddles(side, T, 0.0, 0.0) & _straddles(along, T, length, 0.0, closed=True))
    s = side[T[cut]]
    pts = P[T[cut]]
    polys = np.full((len(cut), 4, 2), np.nan)
    count = np.zeros(len(cut), int)
    for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):  # the 6 edges of every cut tet
        cross = (s[:, i] < 0) != (s[:, j] < 0)
        t = np.where(cross, s[:, i] / np.where(cross, s[:, i] - s[:, j], 1.0), 0.0)
        q = pts[:, i] + t[:, None] * (pts[:, j] - pts[:, i])
        k = np.flatnonzero(cross)
        polys[k, count[k], 0] = (q[k, :2] - a) @ d
        polys[k, count[k], 1] = q[k, 2]
        count[k] += 1
    tri = count == 3
    polys[tri, 3] = polys[tri, 2]
    # Order the 4-point sections around their centre (a convex quadrilateral).
    c = np.nanmean(polys, axis=1)
    ang = np.arctan2(polys[:, :, 1] - c[:, None, 1], (polys[:, :, 0] - c[:, None, 0]) * 1e-3)
    order = np.argsort(ang, axis=1)
    polys = np.take_along_axis(polys, order[:, :, None], axis=1)
    return cut, polys


def _straddles(v: np.ndarray, cells: np.ndarray, hi: float, lo: float, closed: bool = False) -> np.ndarray:
    """Whether each cell's node values ``v[cells]`` reach below ``hi`` and above ``lo`` (strictly,
    or not with ``closed``): elementwise over the columns (numpy's row reductions over rows of
    four were most of a large mesh's section time)."""
    vals = v[cells]  # (one gather over the contiguous cells)
    cols = [vals[:, i] for i in range(cells.shape[1])]
    vmin, vmax = cols[0].copy(), cols[0].copy()
    for c in cols[1:]:
        np.minimum(vmin, c, out=vmin)
        np.maximum(vmax, c, out=vmax)
    return ((vmin <= hi) & (vmax >= lo)) if closed else ((vmin < hi) & (vmax > lo))


def section_faults(mesh: TetMesh, a: np.ndarray, b: np.ndarray) -> dict:
    """Where each fault surface crosses the vertical plane through ``a``, ``b``:
    {name: (k, 2, 2) segments in (distance along a→b, z)}."""
    length = float(np.linalg.norm(b - a))
    d = (b - a) / length
    nrm = np.array([-d[1], d[0]])
    side = (mesh.points[:, :2] - a) @ nrm
    along = (mesh.points[:, :2] - a) @ d
    out = {}
    for tag, name in mesh.tag_names.items():
        if tag < FAULT_TAG_BASE:
            continue
        F = mesh.boundary_faces[mesh.face_tags == tag]
        sv, tv = side[F], along[F]
        F = F[(sv.min(axis=1) < 0) & (sv.max(axis=1) > 0) & (tv.max(axis=1) >= 0) & (tv.min(axis=1) <= length)]
        if not len(F):
            continue
        sv = side[F]
        pts = mesh.points[F]
        seg = np.full((len(F), 2, 2), np.nan)
        count = np.zeros(len(F), int)
        for i, j in ((0, 1), (1, 2), (2, 0)):
            cross = (sv[:, i] < 0) != (sv[:, j] < 0)
            k = np.flatnonzero(cross & (count < 2))
            t = sv[k, i] / (sv[k, i] - sv[k, j])
            q = pts[k, i] + t[:, None] * (pts[k, j] - pts[k, i])
            seg[k, count[k], 0] = (q[:, :2] - a) @ d
            seg[k, count[k], 1] = q[:, 2]
            count[k] += 1
        out[name] = seg[count == 2]
    return out


def default_section(mesh: TetMesh, top: np.ndarray):
    """East–west through the highest node of ``top`` (faces), across the block (kept 2 %
    inside the north/south walls, and off the node rows by a hair so tets are cut, not grazed)."""
    top = np.unique(top)
    peak = mesh.points[top[np.argmax(mesh.points[top, 2])]]
    lo, hi = mesh.bounds()
    span = hi[1] - lo[1]
    y = float(np.clip(peak[1], lo[1] + 0.02 * span, hi[1] - 0.02 * span)) + 1e-7 * span
    return np.array([lo[0], y]), np.array([hi[0], y])
