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

_CHUNK = 1 << 20  # tets per vectorised block (cheap reductions)
_KCHUNK = 1 << 14  # tets per key block (cache-sized temporaries)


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


def tet_face_keys(tets: np.ndarray, width: int) -> np.ndarray:
    """Packed keys (4 m,) of the four outward faces of each tet.

    The four ids are sorted once per tet by a five-comparator network that tracks the
    permutation's parity ``sigma``; the faces of the sorted tet ``v0 < v1 < v2 < v3`` are then
    already sorted triples, and each one's orientation parity is its parity in
    :data:`TET_FACES` (0, 1, 0, 1) xor ``sigma``. Five times faster than sorting 4 m faces.
    """
    v = [tets[:, i].astype(np.int64) for i in range(4)]
    par = np.zeros(len(tets), np.int64)
    for i, j in ((0, 1), (2, 3), (0, 2), (1, 3), (1, 2)):
        par ^= v[i] > v[j]
        v[i], v[j] = np.minimum(v[i], v[j]), np.maximum(v[i], v[j])
    v0, v1, v2, v3 = v
    w = np.int64(width)
    out = np.empty((len(tets), 4), np.int64)
    out[:, 0] = ((v1 * w + (v2 - v1)) * w + (v3 - v1)) * 2 + par
    out[:, 1] = ((v0 * w + (v2 - v0)) * w + (v3 - v0)) * 2 + (par ^ 1)
    out[:, 2] = ((v0 * w + (v1 - v0)) * w + (v3 - v0)) * 2 + par
    out[:, 3] = ((v0 * w + (v1 - v0)) * w + (v2 - v0)) * 2 + (par ^ 1)
    return out.reshape(-1)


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
    boundary : ndarray — sorted codes (with orientation) of the faces in one tet, as seen
        from that tet (outward for a positive tet)
    interior : ndarray — sorted codes (without orientation) of the faces in two tets
    codec : FaceCodec or None — None when codes are row records (see :meth:`codes`)
    """

    n_faces: int
    n_boundary: int
    n_interior: int
    n_nonmanifold: int
    n_misfit: int
    boundary: np.ndarray
    interior: np.ndarray
    codec: FaceCodec | None

    def codes(self, faces: np.ndarray, oriented: bool = True) -> np.ndarray:
        """Codes of given faces comparable with :attr:`boundary` (oriented) or :attr:`interior`."""
        if self.codec is not None:
            k = self.codec.keys(faces)
            return k if oriented else k >> 1
        s0, s1, s2, p = sorted_faces(faces)
        cols = [s0, s1, s2] + ([p.astype(np.int64)] if oriented else [])
        return _void(np.column_stack(cols))


def _void(rows: np.ndarray) -> np.ndarray:
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    return rows.view(np.dtype((np.void, 8 * rows.shape[1]))).ravel()


def _analyse(keys: np.ndarray, tri: np.ndarray):
    """Counts and boundary/interior codes of sorted face codes (``tri``: codes sans orientation).

    Runs of equal ``tri`` are the copies of one face: length 1 boundary, 2 interior (a misfit
    when both copies have the same orientation), 3+ non-manifold.
    """
    n = len(tri)
    if n == 0:
        return 0, 0, 0, 0, 0, keys, tri
    eq = tri[1:] == tri[:-1]                        # (n - 1,) next copy of the same face
    in_run = np.zeros(n, bool)
    in_run[1:] |= eq
    in_run[:-1] |= eq
    triple = eq[1:] & eq[:-1]                       # 3+ copies
    n_runs = n - int(np.count_nonzero(eq))
    n_non = int(np.count_nonzero(triple[1:] < triple[:-1])) + int(triple[-1]) if len(triple) else 0
    pair = eq.copy()                                # pair starts: eq with no eq just before/after
    if len(eq) > 1:
        pair[1:] &= ~eq[:-1]
        pair[:-1] &= ~eq[1:]
    idx = np.flatnonzero(pair)
    misfit = int(np.count_nonzero(keys[idx] == keys[idx + 1]))
    return (n_runs, n - int(np.count_nonzero(in_run)), len(idx) - misfit, n_non, misfit, keys[~in_run], tri[idx])


def face_census(tets: np.ndarray, n_points: int, *, max_keys: int | None = None, workers: int = 2) -> FaceCensus:
    """Count every triangular face of the tets, in bounded memory.

    Parameters
    ----------
    tets : ndarray, (m, 4)
        Tets; a positive tet's outward faces are :data:`TET_FACES`.
    n_points : int
    max_keys : int, optional
        Most keys held at once (8 bytes each). Default: all ``4 m`` up to 2**24, beyond that
        ``2 m`` (16 bytes per tet). Faces are split into partitions of their lowest vertex id
        (every copy of a face has the same lowest id), one sort per partition.
    workers : int
        Threads building keys (NumPy releases the GIL).
    """
    from concurrent.futures import ThreadPoolExecutor

    codec = FaceCodec(n_points, tet_id_spread(tets))
    if not codec.fits:
        return _face_census_lexsort(tets)
    n_faces = 4 * len(tets)
    if max_keys is None:
        max_keys = n_faces if n_faces <= (1 << 24) else max(1 << 24, 2 * len(tets))
    parts = max(1, -(-n_faces // max_keys))
    bounds = np.linspace(0, n_points, parts + 1).astype(np.int64) * (np.int64(codec.width) ** 2 * 2)
    starts = range(0, len(tets), _KCHUNK)
    totals = np.zeros(5, np.int64)
    bnd, inner = [], []
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if parts == 1:
                keys = np.empty(n_faces, np.int64)

                def fill(t0):
                    keys[4 * t0:4 * (t0 + _KCHUNK)] = tet_face_keys(tets[t0:t0 + _KCHUNK], codec.width)

                list(pool.map(fill, starts))
            else:
                def part(t0, lo=lo, hi=hi):
                    k = tet_face_keys(tets[t0:t0 + _KCHUNK], codec.width)
                    return k[(k >= lo) & (k < hi)]

                keys = np.concatenate(list(pool.map(part, starts)))
            keys.sort()
            *counts, b, i = _analyse(keys, keys >> 1)
            del keys
            totals += counts
            bnd.append(b)
            inner.append(i)
    return FaceCensus(*(int(v) for v in totals), np.concatenate(bnd), np.concatenate(inner), codec)


def _face_census_lexsort(tets: np.ndarray) -> FaceCensus:
    """The same census on row records, for meshes whose ids do not pack into 63 bits."""
    f = tets[:, TET_FACES].reshape(-1, 3)
    s0, s1, s2, p = sorted_faces(f)
    order = np.lexsort((p, s2, s1, s0))
    keys = _void(np.column_stack([s0, s1, s2, p.astype(np.int64)])[order])
    tri = _void(np.column_stack([s0, s1, s2])[order])
    *counts, b, i = _analyse(keys, tri)
    # Void records sort bytewise, not numerically: re-sort so codes() results compare alike.
    return FaceCensus(*(int(v) for v in counts), np.sort(b), np.sort(i), None)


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
