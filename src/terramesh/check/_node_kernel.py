"""Per-node and per-face passes of the validation as numba loops: the bounding box and the
used-node marks on every core, the coincident-node hashes, the packed keys of face rows and of
surface edges on one (a few milliseconds a million rows; parallel loops cost a second each of
one-time compilation). Each replaces a chain of NumPy temporaries over millions of rows (the
bounding box of 5.5 M points: 0.17 s column by column in NumPy, 0.01 s here).
"""

from __future__ import annotations

import numba
import numpy as np

_CHUNK = 1 << 16

# Odd 64-bit multipliers (the golden ratio's, xxHash's and splitmix64's).
_M0, _M1, _M2 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0xBF58476D1CE4E5B9)


@numba.njit(cache=True, parallel=True, nogil=True)
def bounds(points, out):
    """``out[c]`` = (min x, min y, min z, max x, max y, max z) of chunk ``c`` of the points."""
    n = points.shape[0]
    for c in numba.prange(out.shape[0]):
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            lo0, lo1, lo2 = min(lo0, x), min(lo1, y), min(lo2, z)
            hi0, hi1, hi2 = max(hi0, x), max(hi1, y), max(hi2, z)
        out[c, 0], out[c, 1], out[c, 2], out[c, 3], out[c, 4], out[c, 5] = lo0, lo1, lo2, hi0, hi1, hi2


@numba.njit(cache=True, inline="always")
def _mix(a, b, c):
    """One uint64 of three (splitmix64's finaliser folded in per column: the bit patterns of
    round coordinates end in long runs of zeros, which a plain multiply-xor keeps)."""
    h = a * _M0
    h ^= h >> np.uint64(31)
    h = (h ^ b) * _M1
    h ^= h >> np.uint64(31)
    h = (h ^ c) * _M2
    h ^= h >> np.uint64(29)
    return h


@numba.njit(cache=True, nogil=True)
def quantised_hashes(points, lo, step, out):
    """``out[i]`` = the hash of point ``i``'s coordinates rounded (half to even) to
    multiples of ``step`` from ``lo`` (3,): equal rounded points hash alike."""
    for i in range(points.shape[0]):
        a = np.int64(np.rint((points[i, 0] - lo[0]) / step))
        b = np.int64(np.rint((points[i, 1] - lo[1]) / step))
        c = np.int64(np.rint((points[i, 2] - lo[2]) / step))
        out[i] = np.int64(_mix(np.uint64(a), np.uint64(b), np.uint64(c)))


@numba.njit(cache=True, nogil=True)
def bit_hashes(bits, out):
    """``out[i]`` = the hash of row ``i`` of ``bits`` (k, 3) uint64 (e.g. coordinates' bit
    patterns)."""
    for i in range(bits.shape[0]):
        out[i] = np.int64(_mix(bits[i, 0], bits[i, 1], bits[i, 2]))


@numba.njit(cache=True, inline="always")
def _sorted3(a, b, c):
    """(s0, s1, s2, parity): the ids ascending, parity 1 if that is an odd permutation."""
    par = 0
    if a > b:
        a, b, par = b, a, 1 - par
    if b > c:
        b, c, par = c, b, 1 - par
    if a > b:
        a, b, par = b, a, 1 - par
    return a, b, c, par


@numba.njit(cache=True, nogil=True)
def face_spread(faces, out):
    """``out[c]`` = (smallest id, largest id, largest ``s2 - s0``) of chunk ``c`` of faces."""
    n = faces.shape[0]
    for c in range(out.shape[0]):
        lo, hi, w = np.int64(1) << 62, np.int64(-(1 << 62)), np.int64(0)
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            s0, _, s2, _ = _sorted3(np.int64(faces[i, 0]), np.int64(faces[i, 1]), np.int64(faces[i, 2]))
            lo, hi, w = min(lo, s0), max(hi, s2), max(w, s2 - s0)
        out[c, 0], out[c, 1], out[c, 2] = lo, hi, w


@numba.njit(cache=True, nogil=True)
def face_keys(faces, w, out):
    """``out[i]`` = ``((s0 W + s1 - s0) W + s2 - s0) 2 + parity`` of face ``i``."""
    for i in range(faces.shape[0]):
        s0, s1, s2, p = _sorted3(np.int64(faces[i, 0]), np.int64(faces[i, 1]), np.int64(faces[i, 2]))
        out[i] = ((s0 * w + (s1 - s0)) * w + (s2 - s0)) * 2 + p


@numba.njit(cache=True, nogil=True)
def unpack_rows(keys, w, rows):
    """The rows (s0, s1, s2, parity) of :func:`face_keys`' keys."""
    for i in range(keys.shape[0]):
        k = keys[i]
        rows[i, 3] = k & 1
        t = k >> 1
        d2 = t % w
        t //= w
        d1 = t % w
        s0 = t // w
        rows[i, 0], rows[i, 1], rows[i, 2] = s0, s0 + d1, s0 + d2


@numba.njit(cache=True, nogil=True)
def edge_keys(faces, n, out):
    """The three directed edges of each triangle as ``(lo n + hi) 2 + (from > to)``, face
    ``i``'s at ``out[3 i : 3 i + 3]``."""
    for i in range(faces.shape[0]):
        a, b, c = np.int64(faces[i, 0]), np.int64(faces[i, 1]), np.int64(faces[i, 2])
        out[3 * i] = (min(a, b) * n + max(a, b)) * 2 + (1 if a > b else 0)
        out[3 * i + 1] = (min(b, c) * n + max(b, c)) * 2 + (1 if b > c else 0)
        out[3 * i + 2] = (min(c, a) * n + max(c, a)) * 2 + (1 if c > a else 0)


@numba.njit(cache=True, nogil=True)
def edge_runs(keys):
    """(distinct undirected edges, those not used exactly once in each direction) of sorted
    :func:`edge_keys`."""
    n = len(keys)
    runs = bad = 0
    i = 0
    while i < n:
        j = i + 1
        while j < n and (keys[j] >> 1) == (keys[i] >> 1):
            j += 1
        runs += 1
        if not (j - i == 2 and (keys[i] & 1) == 0 and (keys[i + 1] & 1) == 1):
            bad += 1
        i = j
    return runs, bad


@numba.njit(cache=True, parallel=True, nogil=True)
def mark_used(tets, used):
    """``used[v] = True`` for every node of every tet (NumPy's scatter of 4 m indices was
    ~0.5 s at 31 M tets; racing threads all store True, so the result is the same)."""
    for t in numba.prange(tets.shape[0]):
        for j in range(tets.shape[1]):
            used[tets[t, j]] = True
