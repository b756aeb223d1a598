"""The face census of :func:`terramesh.check.topology.face_census` as numba loops: a bucket
sort by each face's lowest node id, with no global sort.

Every copy of a face has the same lowest id ``v0``, so the faces are counted per ``v0``
(:func:`bucket_faces`), placed in ``v0``'s bucket (the same, filling) as a key of the
other two ids relative to it, ``(v1 - v0) << 32 | (v2 - v0) << 1 | parity``, and each bucket
— a few dozen keys on a lattice — is sorted on its own and scanned (:func:`scan_buckets`).
Linear in the faces however the nodes are numbered; the buckets stay in cache. (The packed
int64 sort this replaced took 2.6 s at 31 M tets: 126 M keys through NumPy's sort; this
0.9-1.1 s.) The tets are read in chunks of consecutive tets whose lowest ids span a range
(:func:`tet_scan`): each thread owns a range of ``v0`` and reads only the chunks that reach
it — on a lattice numbered column by column, about its share of the tets.

A tet's four ids are sorted by a five-comparator network that tracks the permutation's
parity ``sigma``; the faces of the sorted tet ``v0 < v1 < v2 < v3`` are sorted triples, each
one's orientation its parity in :data:`terramesh.check.topology.TET_FACES` (0, 1, 0, 1)
xor ``sigma``.
"""

from __future__ import annotations

import numba
import numpy as np

from terramesh.check._node_kernel import _sorted3


@numba.njit(cache=True, inline="always")
def _sorted4(a, b, c, d):
    """The four ids ascending and the parity of the permutation (five comparators)."""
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
def _tet(tets, t):
    return _sorted4(np.int64(tets[t, 0]), np.int64(tets[t, 1]), np.int64(tets[t, 2]), np.int64(tets[t, 3]))


@numba.njit(cache=True, parallel=True, nogil=True)
def tet_scan(tets, chunk, clo, chi, info):
    """Per chunk ``c`` of ``chunk`` tets: ``clo[c]``, ``chi[c]`` the smallest and largest
    lowest id of its faces (a tet's ``v0`` and ``v1``; ``clo[c]`` is its smallest id too);
    ``info[c]`` = (tets repeating a node, largest ``v3 - v0``, largest id)."""
    n = tets.shape[0]
    for c in numba.prange(len(clo)):
        lo, hi, dg, spread, vmax = np.int64(1) << 62, np.int64(-1), 0, np.int64(0), np.int64(-1)
        for t in range(c * chunk, min(n, (c + 1) * chunk)):
            v0, v1, v2, v3, _ = _tet(tets, t)
            if v0 == v1 or v1 == v2 or v2 == v3:
                dg += 1
            lo = min(lo, v0)
            hi = max(hi, v1)
            spread = max(spread, v3 - v0)
            vmax = max(vmax, v3)
        clo[c], chi[c] = lo, hi
        info[c, 0], info[c, 1], info[c, 2] = dg, spread, vmax


@numba.njit(cache=True, parallel=True, nogil=True)
def bucket_faces(tets, chunk, clo, chi, bounds, offs, base, out, fill):
    """The faces of lowest id ``v`` in range ``p`` of ``bounds`` (node ids, ascending; each on a
    thread of its own, reading the chunks that reach it), into node ``v``'s bucket.

    Without ``fill``, counted: ``offs[v + 2]`` += their number (a prefix sum then makes
    ``offs[v + 1]`` the bucket's start). With ``fill``, placed at ``out[offs[v + 1] - base]``,
    the cursor ``offs[v + 1]`` advancing — so that afterwards ``offs[v + 1]`` is its end, and
    bucket ``v`` is ``offs[v] : offs[v + 1]`` (a counting sort's cursors in place: no array per
    node). The key: ``(v1 - v) << 32 | (v2 - v) << 1 | parity``."""
    n = tets.shape[0]
    for p in numba.prange(len(bounds) - 1):
        a, b = bounds[p], bounds[p + 1]
        for c in range(len(clo)):
            if clo[c] >= b or chi[c] < a:
                continue
            for t in range(c * chunk, min(n, (c + 1) * chunk)):
                v0, v1, v2, v3, par = _tet(tets, t)
                if not fill:
                    if a <= v0 < b:
                        offs[v0 + 2] += 3  # (three faces hold v0)
                    if a <= v1 < b:
                        offs[v1 + 2] += 1  # (the face without v0)
                    continue
                q = 1 - par
                if a <= v1 < b:
                    k = offs[v1 + 1]
                    out[k - base] = ((v2 - v1) << 32) | ((v3 - v1) << 1) | par
                    offs[v1 + 1] = k + 1
                if a <= v0 < b:
                    k = offs[v0 + 1] - base
                    out[k] = ((v2 - v0) << 32) | ((v3 - v0) << 1) | q
                    out[k + 1] = ((v1 - v0) << 32) | ((v3 - v0) << 1) | par
                    out[k + 2] = ((v1 - v0) << 32) | ((v2 - v0) << 1) | q
                    offs[v0 + 1] += 3


@numba.njit(cache=True, inline="always")
def _sort_into(out, s, e, loc):
    """``out[s:e]`` sorted into ``loc[:e - s]``: by insertion up to 48 keys, else by heapsort
    (a node in many tets, e.g. a fan's centre: no quadratic sort; not NumPy's sort, whose
    quicksort machinery tripled the kernel's one-time compilation)."""
    k = e - s
    if k > 48:
        for i in range(k):
            loc[i] = out[s + i]
        for top in range(k // 2 - 1, -1, -1):
            _sift(loc, top, k)
        for end in range(k - 1, 0, -1):
            loc[0], loc[end] = loc[end], loc[0]
            _sift(loc, 0, end)
        return
    for i in range(k):
        x = out[s + i]
        j = i
        while j > 0 and loc[j - 1] > x:
            loc[j] = loc[j - 1]
            j -= 1
        loc[j] = x


@numba.njit(cache=True, inline="always")
def _sift(a, i, n):
    """Sift ``a[i]`` down the max-heap ``a[:n]``."""
    while True:
        c = 2 * i + 1
        if c >= n:
            return
        if c + 1 < n and a[c + 1] > a[c]:
            c += 1
        if a[i] >= a[c]:
            return
        a[i], a[c] = a[c], a[i]
        i = c


@numba.njit(cache=True, parallel=True, nogil=True)
def scan_buckets(out, offs, base, bounds, counts):
    """Sort each bucket ``v``, ``out[offs[v] - base : offs[v + 1] - base]`` (nodes
    ``bounds[p]:bounds[p + 1]`` on thread ``p``), and count its runs of equal ``key >> 1`` — the copies of one face: 1 a
    boundary face (its key stored as ``~key``, negative, to be picked out), 2 interior (a
    misfit when both have the same orientation), 3+ non-manifold. ``counts[p]`` = (faces,
    boundary, interior, non-manifold, misfit)."""
    for p in numba.prange(len(bounds) - 1):
        longest = 1
        for v in range(bounds[p], bounds[p + 1]):
            longest = max(longest, offs[v + 1] - offs[v])
        loc = np.empty(longest, out.dtype)  # (a bucket sorted in a buffer of its own: 2.5x in place)
        runs = boundary = interior = nonmanifold = misfit = 0
        for v in range(bounds[p], bounds[p + 1]):
            s, e = offs[v] - base, offs[v + 1] - base
            k = e - s
            _sort_into(out, s, e, loc)
            i = 0
            while i < k:
                j = i + 1
                while j < k and (loc[j] ^ loc[i]) < 2:
                    j += 1
                runs += 1
                if j - i == 1:
                    boundary += 1
                    loc[i] = ~loc[i]
                elif j - i == 2:
                    if loc[i + 1] == loc[i]:
                        misfit += 1
                    else:
                        interior += 1
                else:
                    nonmanifold += 1
                i = j
            for i in range(k):
                out[s + i] = loc[i]
        counts[p, 0], counts[p, 1], counts[p, 2], counts[p, 3], counts[p, 4] = runs, boundary, interior, nonmanifold, misfit


@numba.njit(cache=True, parallel=True, nogil=True)
def boundary_rows(out, offs, base, bounds, at, rows):
    """The boundary faces marked by :func:`scan_buckets` as rows (s0, s1, s2, parity), thread
    ``p``'s from ``rows[at[p]]`` on: in lexicographic order (buckets in id order, each sorted)."""
    mask = (np.int64(1) << 32) - 1
    for p in numba.prange(len(bounds) - 1):
        r = at[p]
        for v in range(bounds[p], bounds[p + 1]):
            for i in range(offs[v] - base, offs[v + 1] - base):
                if out[i] < 0:
                    k = np.int64(~out[i])
                    rows[r, 0] = v
                    rows[r, 1] = v + (k >> 32)
                    rows[r, 2] = v + ((k & mask) >> 1)
                    rows[r, 3] = k & 1
                    r += 1


@numba.njit(cache=True, parallel=True, nogil=True)
def query_counts(out, offs, base, lo, hi, q, res):
    """``res[i]`` = the copies of face ``q[i]`` (k, 3) among the keys, for each face whose
    lowest id is in ``[lo, hi)`` (the nodes whose buckets ``out`` holds); a face wider than
    the keys can hold is on no tet."""
    limit = np.int64(1) << 31
    for i in numba.prange(q.shape[0]):
        v0, v1, v2, _ = _sorted3(np.int64(q[i, 0]), np.int64(q[i, 1]), np.int64(q[i, 2]))
        if v0 < lo or v0 >= hi:
            continue
        if v2 - v0 >= limit:
            res[i] = 0
            continue
        key = ((v1 - v0) << 32) | ((v2 - v0) << 1)
        c = 0
        for s in range(offs[v0] - base, offs[v0 + 1] - base):
            k = np.int64(out[s])
            if k < 0:
                k = ~k
            if (k >> 1) == (key >> 1):
                c += 1
        res[i] = c
