"""The run-length scan of the face census (:func:`terramesh.check.topology._analyse`) as one
numba loop: NumPy's version built five (n,) temporaries per block and took a third of the
census (0.65 s of 2 at 9.7 M tets); this reads the sorted keys once."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)  # (nogil: the census analyses its two sorted ranges on two threads)
def analyse_sorted(keys, single):
    """Counts of sorted non-negative face keys (``key >> 1`` the face, bit 0 its orientation):
    (runs, boundary, interior, non-manifold, misfit); ``single`` (n,) bool is set True at the
    faces of one tet. A run of two with equal keys is a misfit (same orientation twice)."""
    n = len(keys)
    runs = boundary = interior = nonmanifold = misfit = 0
    i = 0
    while i < n:
        j = i + 1
        while j < n and (keys[j] ^ keys[i]) < 2:
            j += 1
        length = j - i
        runs += 1
        if length == 1:
            boundary += 1
            single[i] = True
        elif length == 2:
            if keys[i + 1] == keys[i]:
                misfit += 1
            else:
                interior += 1
        else:
            nonmanifold += 1
        i = j
    return runs, boundary, interior, nonmanifold, misfit


@numba.njit(cache=True, inline="always")
def _sorted4(a, b, c, d):
    """The four ids ascending and the parity of the permutation (the five-comparator network
    of :func:`terramesh.check.topology.tet_face_keys`)."""
    par = False
    if a > b:
        a, b, par = b, a, not par
    if c > d:
        c, d, par = d, c, not par
    if a > c:
        a, c, par = c, a, not par
    if b > d:
        b, d, par = d, b, not par
    if b > c:
        b, c, par = c, b, not par
    return a, b, c, d, np.int64(1 if par else 0)


@numba.njit(cache=True, inline="always")
def _part(bounds, v):
    """The range of ``bounds`` (ascending, n + 1) holding ``v``."""
    lo, hi = 0, len(bounds) - 2
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if v >= bounds[mid]:
            lo = mid
        else:
            hi = mid - 1
    return lo


@numba.njit(cache=True, parallel=True)
def count_faces(tets, bounds, chunk, sizes, degenerate):
    """``sizes[c, p]``: the faces of chunk c (``chunk`` tets) whose lowest id lies in range p
    of ``bounds``; ``degenerate[c]``: its tets that repeat a node."""
    n_chunks = sizes.shape[0]
    for ci in numba.prange(n_chunks):
        dg = 0
        for t in range(ci * chunk, min((ci + 1) * chunk, tets.shape[0])):
            v0, v1, v2, v3, _ = _sorted4(tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3])
            if v0 == v1 or v1 == v2 or v2 == v3:
                dg += 1
            sizes[ci, _part(bounds, v1)] += 1  # (the face without v0)
            sizes[ci, _part(bounds, v0)] += 3
        degenerate[ci] = dg


@numba.njit(cache=True, parallel=True)
def fill_faces(tets, a, b, lo, hi, shift, chunk, offsets, out):
    """The keys ``a s0 + b s1 + 2 s2 + parity - shift`` (int64, wrapping) of the faces of
    lowest id in [lo, hi), chunk c's from ``out[offsets[c]]`` on — the same keys as
    :func:`terramesh.check.topology.tet_face_keys`, face by face."""
    for ci in numba.prange(len(offsets)):
        pos = offsets[ci]
        for t in range(ci * chunk, min((ci + 1) * chunk, tets.shape[0])):
            v0, v1, v2, v3, p = _sorted4(np.int64(tets[t, 0]), np.int64(tets[t, 1]), np.int64(tets[t, 2]), np.int64(tets[t, 3]))
            q = 1 - p
            if lo <= v1 < hi:
                out[pos] = a * v1 + b * v2 + 2 * v3 + p - shift
                pos += 1
            if lo <= v0 < hi:
                out[pos] = a * v0 + b * v2 + 2 * v3 + q - shift
                out[pos + 1] = a * v0 + b * v1 + 2 * v3 + p - shift
                out[pos + 2] = a * v0 + b * v1 + 2 * v2 + q - shift
                pos += 3


@numba.njit(cache=True, parallel=True)
def mark_used(tets, used):
    """``used[v] = True`` for every node of every tet (NumPy's scatter of 4 m indices was
    ~0.5 s at 31 M tets; racing threads all store True, so the result is the same)."""
    for t in numba.prange(tets.shape[0]):
        for j in range(4):
            used[tets[t, j]] = True


@numba.njit(cache=True, parallel=True)
def id_spread(tets, chunk):
    """The largest ``max - min`` of the four ids of one tet: per chunk of ``chunk`` tets on
    every core, then the largest (NumPy's min/max chains took ~0.2 s at 31 M tets)."""
    n = tets.shape[0]
    parts = (n + chunk - 1) // chunk
    best = np.zeros(max(parts, 1), np.int64)
    for c in numba.prange(parts):
        m = 0
        for t in range(c * chunk, min(n, (c + 1) * chunk)):
            a, b, d, e = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
            s = max(max(a, b), max(d, e)) - min(min(a, b), min(d, e))
            if s > m:
                m = s
        best[c] = m
    return best.max()
