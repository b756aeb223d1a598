"""Batched geometry of tets and triangles, chunked to bound memory.

Coordinates are differenced before any product (``b - a`` etc.), so UTM-sized absolute
coordinates (1e5–1e7 m) do not cost precision in volumes.
"""

from __future__ import annotations

import math

import numpy as np

CHUNK = 1 << 20
#: Rows whose temporaries are made at once within a CHUNK (the sums stay those of CHUNK
#: blocks, so the results do not depend on it): 1.5 MB an (k, 3) float64 temporary.
SUBCHUNK = 1 << 16


def tet_edges(points: np.ndarray, tets: np.ndarray):
    """Edge vectors ``b - a``, ``c - a``, ``d - a`` of each tet, each (m, 3) float64."""
    # (np.take of rows: NumPy's fancy index of an (n, 3) array takes several times as long)
    a = np.take(points, tets[:, 0], axis=0)
    return tuple(np.take(points, tets[:, k], axis=0) - a for k in (1, 2, 3))


def axis_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min (3,), max (3,)) of points (n, 3) per axis: a compiled pass on every core for float64
    (:func:`._node_kernel.bounds`), else a column at a time (NumPy's axis-0 reduction of an
    (n, 3) array is ~10x slower)."""
    P = np.asarray(points)
    if P.dtype == np.float64 and P.ndim == 2 and P.shape[1] == 3 and len(P) >= 1 << 16:
        from terramesh.check._node_kernel import _CHUNK, bounds

        out = np.empty((-(-len(P) // _CHUNK), 6))
        bounds(np.ascontiguousarray(P), out)
        return out[:, :3].min(axis=0), out[:, 3:].max(axis=0)
    return np.array([P[:, k].min() for k in range(3)]), np.array([P[:, k].max() for k in range(3)])


def volume6(e1: np.ndarray, e2: np.ndarray, e3: np.ndarray) -> np.ndarray:
    """Six times the signed volume, ``dot(e1, cross(e2, e3))`` (m,)."""
    return (
        e1[:, 0] * (e2[:, 1] * e3[:, 2] - e2[:, 2] * e3[:, 1])
        + e1[:, 1] * (e2[:, 2] * e3[:, 0] - e2[:, 0] * e3[:, 2])
        + e1[:, 2] * (e2[:, 0] * e3[:, 1] - e2[:, 1] * e3[:, 0])
    )


def signed_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume of each tet (m³), positive for ``dot(b-a, cross(c-a, d-a)) > 0``: a
    compiled pass on every core (:func:`volume6`'s arithmetic, no temporaries; NumPy's chunks
    of edge vectors held ~100 MB a million tets)."""
    from terramesh import compiled as C

    P, T = np.ascontiguousarray(points, dtype=np.float64), C.ids(tets)
    if T.ndim != 2 or T.shape[1] != 4:
        raise TypeError(f"signed_volumes: expected tets (m, 4), found {T.shape}")
    out = np.empty(len(T))
    f, pp, pt, po = C.fn("tet_volumes_", T), C.ptr(P, np.float64), C.ptr(T, T.dtype), C.ptr(out, np.float64)
    C.parallel(lambda a, b: f(pp, pt, a, b, po), len(T))
    return out


def enclosed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed, outward triangulated surface (divergence theorem).

    ``V = (1/6) * sum((a - o) . ((b - o) x (c - o)))`` with ``o`` the bounding-box centre,
    which keeps the terms small for UTM coordinates.
    """
    if len(faces) == 0:
        return 0.0
    lo, hi = axis_bounds(points)
    o = 0.5 * (lo + hi)
    v = np.empty(len(faces))
    for s in range(0, len(faces), SUBCHUNK):
        f = faces[s : s + SUBCHUNK]
        v[s : s + SUBCHUNK] = volume6(*(np.take(points, f[:, k], axis=0) - o for k in range(3)))
    return math.fsum(float(np.sum(v[lo : lo + CHUNK])) for lo in range(0, len(v), CHUNK)) / 6.0


def triangle_areas_xy(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Signed area of each triangle's horizontal projection (m², > 0 counter-clockwise)."""
    a, b, c = (np.take(points, faces[:, k], axis=0)[:, :2] for k in range(3))
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def pl_integral(points: np.ndarray, faces: np.ndarray, values: np.ndarray | None = None, *, z_minus: float | None = None) -> float:
    """Exact integral over the horizontal projection of triangles ``faces`` of the piecewise-
    linear function with ``values`` (n,) at the ``points`` (or, with ``z_minus``, the points'
    height above that elevation, taken per face: no (n,) array): each triangle's projected
    area times the mean of its three corner values, the block sums added exactly (math.fsum)."""
    values = None if values is None else np.asarray(values)
    ah = np.empty(len(faces))
    for s in range(0, len(faces), SUBCHUNK):
        f = faces[s : s + SUBCHUNK]
        corner = values[f] if values is not None else points[f, 2] - z_minus  # (not np.take of the column: it copies it whole)
        ah[s : s + SUBCHUNK] = triangle_areas_xy(points, f) * corner.mean(axis=1)
    return math.fsum(np.add.reduceat(ah, np.arange(0, len(ah), CHUNK)).tolist()) if len(ah) else 0.0


def volume_under(points: np.ndarray, top_faces: np.ndarray, z_bottom: float) -> float:
    """Exact volume between a piecewise-linear top surface and the plane ``z = z_bottom``
    (the integral of the height above the bottom over the surface)."""
    return pl_integral(points, top_faces, z_minus=z_bottom)


def total_volume(points: np.ndarray, tets: np.ndarray) -> tuple[float, float, int]:
    """(sum of signed volumes, smallest signed volume, count of tets with volume <= 0)."""
    parts, vmin, nonpos = [], math.inf, 0
    points = np.ascontiguousarray(points, dtype=np.float64)  # (once, not per chunk)
    for lo in range(0, len(tets), CHUNK):
        v = signed_volumes(points, tets[lo : lo + CHUNK])
        parts.append(float(np.sum(v)))
        vmin = min(vmin, float(v.min(initial=math.inf)))
        nonpos += int(np.count_nonzero(v <= 0))
    return math.fsum(parts), vmin, nonpos


def plan_angles(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Interior angles (degrees) of each triangle seen from above, (m, 3)."""
    p = points[:, :2][triangles]
    out = np.empty((len(triangles), 3))
    for k in range(3):
        u = p[:, (k + 1) % 3] - p[:, k]
        v = p[:, (k + 2) % 3] - p[:, k]
        cos = np.sum(u * v, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        out[:, k] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out
