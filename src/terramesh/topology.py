"""Mesh topology by sort + unique: faces of tets, their counts and orientations, boundary edges.

A triangle is encoded as one int64 key: its sorted vertex ids ``s0 < s1 < s2`` packed as
``((s0 * W + (s1 - s0)) * W + (s2 - s0)) * 2 + p`` where ``W`` exceeds the largest
``s2 - s0`` and ``p`` is 0 when the face's vertex order is an even permutation of the sorted
one, 1 when odd (the orientation). Equal ``key >> 1`` means the same triangle; in a
conforming mesh of positive tets an interior face appears exactly twice with opposite
parities, a boundary face once. When the ids are too spread out for 63 bits (a badly
numbered huge mesh), rows are compared with :func:`numpy.lexsort` instead — same answer,
slower. Keys are built and sorted in partitions of ``s0`` to bound memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Faces of a positive tet (a, b, c, d), each oriented outward.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])

_CHUNK = 1 << 20  # tets per vectorised block


def sorted_faces(faces: np.ndarray):
    """Sort each face's ids; return (s0, s1, s2, parity) as int64, int64, int64, int8."""
    a, b, c = (faces[:, i].astype(np.int64) for i in range(3))
    s0 = np.minimum(np.minimum(a, b), c)
    s2 = np.maximum(np.maximum(a, b), c)
    s1 = a + b + c - s0 - s2
    # (a, b, c) is an even permutation of (s0, s1, s2) iff it is a rotation of it.
    even = ((a == s0) & (b == s1)) | ((b == s0) & (c == s1)) | ((c == s0) & (a == s1))
    return s0, s1, s2, (~even).astype(np.int8)


class FaceCodec:
    """Packs triangles into int64 keys for ``n`` nodes and id spread ``width``."""

    def __init__(self, n_points: int, width: int):
        self.width = int(width) + 1
        self.fits = (n_points * self.width * self.width * 2) < (1 << 62)

    def keys(self, faces: np.ndarray) -> np.ndarray:
        s0, s1, s2, p = sorted_faces(faces)
        w = np.int64(self.width)
        return ((s0 * w + (s1 - s0)) * w + (s2 - s0)) * 2 + p

    def decode(self, keys: np.ndarray) -> np.ndarray:
        """Rows ``s0, s1, s2, parity`` (k, 4) int64 of packed keys (order preserved)."""
        w = np.int64(self.width)
        t = keys >> 1
        s0, r = np.divmod(t, w * w)
        return np.column_stack([s0, s0 + r // w, s0 + r % w, keys & 1])


def tet_id_spread(tets: np.ndarray) -> int:
    """Largest ``max - min`` of the ids in one tet (bounds the spread of any face)."""
    spread = 0
    for lo in range(0, len(tets), _CHUNK):
        t = tets[lo:lo + _CHUNK]
        spread = max(spread, int((t.max(axis=1).astype(np.int64) - t.min(axis=1)).max(initial=0)))
    return spread


@dataclass(frozen=True)
class FaceCensus:
    """How the tets' faces pair up.

    Attributes
    ----------
    n_faces : int — distinct triangles
    n_boundary : int — triangles in exactly one tet
    n_interior : int — triangles in exactly two tets with opposite orientations
    n_nonmanifold : int — triangles in three or more tets
    n_misfit : int — triangles in two tets with the same orientation (overlap/inversion)
    boundary_rows : ndarray, (n_boundary, 4) int64
        ``s0, s1, s2, parity`` of each face in one tet, in lexicographic order; the parity is
        that of the tet's outward face.
    interior_rows : ndarray, (n_interior, 3) int64
        ``s0, s1, s2`` of the faces shared by two tets, in lexicographic order.
    """

    n_faces: int
    n_boundary: int
    n_interior: int
    n_nonmanifold: int
    n_misfit: int
    boundary_rows: np.ndarray
    interior_rows: np.ndarray


def _analyse(keys: np.ndarray):
    """Counts and boundary/interior keys of one sorted partition of face keys."""
    tri = keys >> 1
    start = np.flatnonzero(np.concatenate([[True], tri[1:] != tri[:-1]])) if len(tri) else np.zeros(0, np.int64)
    counts = np.diff(np.append(start, len(tri)))
    one = start[counts == 1]
    two = start[counts == 2]
    misfit = int(np.count_nonzero(keys[two] == keys[two + 1]))  # same parity twice
    return (len(start), len(one), len(two) - misfit, int(np.count_nonzero(counts > 2)), misfit,
            keys[one], tri[two])


def face_census(tets: np.ndarray, n_points: int, *, max_keys: int = 1 << 25) -> FaceCensus:
    """Count every triangular face of the tets, in bounded memory.

    Parameters
    ----------
    tets : ndarray, (m, 4)
        Positively oriented tets (outward faces from :data:`TET_FACES`).
    n_points : int
    max_keys : int
        Most keys held at once (8 bytes each); the faces are split into partitions of the
        lowest vertex id to stay under it (every copy of a face has the same lowest id).
    """
    spread = tet_id_spread(tets)
    codec = FaceCodec(n_points, spread)
    if not codec.fits:
        return _face_census_lexsort(tets)
    n_faces = 4 * len(tets)
    parts = max(1, -(-n_faces // max_keys))
    edges = np.linspace(0, n_points, parts + 1).astype(np.int64)
    totals = np.zeros(5, np.int64)
    bkeys, ikeys = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        chunks = []
        for t0 in range(0, len(tets), _CHUNK):
            t = tets[t0:t0 + _CHUNK]
            f = t[:, TET_FACES].reshape(-1, 3)
            k = codec.keys(f)
            if parts > 1:
                s0 = f.min(axis=1)
                k = k[(s0 >= lo) & (s0 < hi)]
            chunks.append(k)
        keys = np.concatenate(chunks) if chunks else np.zeros(0, np.int64)
        del chunks
        keys.sort()
        *counts, b, i = _analyse(keys)
        totals += counts
        bkeys.append(codec.decode(b))
        ikeys.append(codec.decode(i << 1)[:, :3])
        del keys
    return FaceCensus(*(int(v) for v in totals), np.concatenate(bkeys), np.concatenate(ikeys))


def _face_census_lexsort(tets: np.ndarray) -> FaceCensus:
    f = tets[:, TET_FACES].reshape(-1, 3)
    s0, s1, s2, p = sorted_faces(f)
    order = np.lexsort((p, s2, s1, s0))
    rows = np.column_stack([s0, s1, s2])[order]
    par = p[order].astype(np.int64)
    new = np.concatenate([[True], np.any(rows[1:] != rows[:-1], axis=1)])
    start = np.flatnonzero(new)
    counts = np.diff(np.append(start, len(rows)))
    one = start[counts == 1]
    two = start[counts == 2]
    misfit = int(np.count_nonzero(par[two] == par[two + 1]))
    return FaceCensus(len(start), len(one), len(two) - misfit, int((counts > 2).sum()), misfit,
                      np.column_stack([rows[one], par[one]]), rows[two])


def face_rows(faces: np.ndarray) -> np.ndarray:
    """Rows ``s0, s1, s2, parity`` (k, 4) int64 of faces, in lexicographic order."""
    s0, s1, s2, p = sorted_faces(faces)
    order = np.lexsort((p, s2, s1, s0))
    return np.column_stack([s0, s1, s2, p.astype(np.int64)])[order]


def edge_check(faces: np.ndarray):
    """Closed-manifold and consistent-orientation test of a triangulated surface.

    Returns
    -------
    n_edges : int — distinct undirected edges
    n_bad : int — undirected edges not used exactly once in each direction
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    n = int(e.max(initial=0)) + 1
    directed = e[:, 0] * n + e[:, 1]
    und = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    u, cu = np.unique(und, return_counts=True)
    d, cd = np.unique(directed, return_counts=True)
    # Closed and consistently oriented: every undirected edge twice, every directed edge once.
    bad = int(np.count_nonzero(cu != 2)) + int(np.count_nonzero(cd != 1))
    return len(u), bad


def euler_characteristic(faces: np.ndarray) -> int:
    """V - E + F of a triangulated surface (2 for the boundary of a ball)."""
    if len(faces) == 0:
        return 0
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    n = int(e.max()) + 1
    und = np.unique(np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1]))
    return len(np.unique(faces)) - len(und) + len(faces)
