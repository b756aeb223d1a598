"""The face census of :func:`terramesh.check.topology.face_census`: a bucket sort by each
face's lowest node id, with no global sort (the loops are C, ``_kernels.c``; this module
states them and runs them on every core, :mod:`terramesh.compiled`).

Every copy of a face has the same lowest id ``v0``, so the faces are counted per ``v0``
(:func:`count_faces`), placed in ``v0``'s bucket (:func:`fill_faces`) as a key of the
other two ids relative to it, ``(v1 - v0) << 32 | (v2 - v0) << 1 | parity``, and each bucket
— a few dozen keys on a lattice — is sorted on its own and scanned (:func:`scan_buckets`).
Linear in the faces however the nodes are numbered; the buckets stay in cache. (The packed
int64 sort this replaced took 2.6 s at 31 M tets: 126 M keys through NumPy's sort; this
0.55-0.65 s in C, 0.9-1.1 s as numba loops.) The tets are read in chunks of consecutive tets whose lowest ids span a range
(:func:`tet_scan`): each thread owns a range of ``v0`` and reads only the chunks that reach
it — on a lattice numbered column by column, about its share of the tets.

A tet's four ids are sorted by a five-comparator network that tracks the permutation's
parity ``sigma``; the faces of the sorted tet ``v0 < v1 < v2 < v3`` are sorted triples, each
one's orientation its parity in :data:`terramesh.check.topology.TET_FACES` (0, 1, 0, 1)
xor ``sigma``.
"""

from __future__ import annotations

import numpy as np

from terramesh import compiled as C


def tet_scan(tets, chunk: int, clo, chi, info) -> None:
    """Per chunk ``c`` of ``chunk`` tets: ``clo[c]``, ``chi[c]`` the smallest and largest
    lowest id of its faces (a tet's ``v0`` and ``v1``; ``clo[c]`` is its smallest id too);
    ``info[c]`` = (tets repeating a node, largest ``v3 - v0``, largest id). ``tets`` (m, 4)
    int32 or int64, C-contiguous; the rest int64."""
    f, t = C.fn("tet_scan_", tets), C.ptr(tets, tets.dtype)
    a, b, c = C.ptr(clo, np.int64), C.ptr(chi, np.int64), C.ptr(info, np.int64)
    C.parallel(lambda lo, hi: f(t, len(tets), chunk, lo, hi, a, b, c), len(clo))


def count_faces(tets, chunk: int, clo, chi, bounds, cnt) -> None:
    """``cnt[v]`` += the number of faces of lowest id ``v`` (uint32, one a node), the nodes of
    range ``p`` of ``bounds`` (node ids, ascending) counted on a thread of its own, reading the
    chunks that reach it: a tet ``v0 < v1 < v2 < v3`` gives ``v0`` three faces and ``v1`` one,
    (v1, v2, v3). (A count past 2**32 wraps: :func:`~terramesh.check.topology.face_census`
    holds the counts' sum to four a tet.)"""
    f, t = C.fn("bucket_faces_", tets), C.ptr(tets, tets.dtype)
    pc, ph, pb, pn = C.ptr(clo, np.int64), C.ptr(chi, np.int64), C.ptr(bounds, np.int64), C.ptr(cnt, np.uint32)
    n = len(bounds) - 1
    C.parallel(lambda lo, hi: f(t, len(tets), chunk, len(clo), pc, ph, pb, lo, hi, pn, 0, 0, 0), n, pieces=n)


def fill_faces(tets, chunk: int, clo, chi, bounds, a0: int, cur, out) -> None:
    """The faces of lowest id ``v`` in range ``p`` of ``bounds`` (each range on a thread of its
    own) placed in node ``v``'s bucket: at ``out[cur[v - a0]]``, the cursor (int32) advancing.
    The key: ``(v1 - v) << 32 | (v2 - v) << 1 | parity``; a tet ``v0 < v1 < v2 < v3`` of parity
    ``par`` gives ``v1``'s bucket the face (v1, v2, v3) of orientation ``par`` and ``v0``'s the
    faces (v1, v2), (v1, v3), (v2, v3) of ``1 - par``, ``par``, ``1 - par`` (in that order,
    ascending keys, so that the bucket's insertion sort moves fewer: the scan 0.20 → 0.17 s at
    31.5 M tets)."""
    f, t = C.fn("bucket_faces_", tets), C.ptr(tets, tets.dtype)
    pc, ph, pb = C.ptr(clo, np.int64), C.ptr(chi, np.int64), C.ptr(bounds, np.int64)
    pu, pk = C.ptr(cur, np.int32), C.ptr(out, np.int64)
    n = len(bounds) - 1
    C.parallel(lambda lo, hi: f(t, len(tets), chunk, len(clo), pc, ph, pb, lo, hi, 0, a0, pu, pk), n, pieces=n)


def scan_buckets(out, offs, base: int, bounds, counts, *, network: bool = True) -> None:
    """Sort each bucket ``v``, ``out[offs[v] - base : offs[v + 1] - base]`` (nodes
    ``bounds[p]:bounds[p + 1]`` on thread ``p``) in place — up to 36 keys by sorting networks
    in AVX-512 registers where the CPU has them (and ``network``), else by insertion up to 48
    keys, else by heapsort (a node in many tets, e.g. a fan's centre: no quadratic sort) —
    and count its runs of equal ``key >> 1``, the copies of one face: 1 a boundary face (its
    key stored as ``~key``, negative, to be picked out), 2 interior (a misfit when both have
    the same orientation), 3+ non-manifold. ``counts[p]`` = (faces, boundary, interior,
    non-manifold, misfit). (The networks: the scan 0.24 → 0.20 s at 31.5 M tets on two cores,
    the insertion sort's mispredicted ends gone.)"""
    f = C.fn("scan_buckets")
    pk, po, pb, pc = C.ptr(out, np.int64), C.ptr(offs, np.int64), C.ptr(bounds, np.int64), C.ptr(counts, np.int64)
    n = len(bounds) - 1
    C.parallel(lambda lo, hi: f(pk, po, base, pb, lo, hi, pc, int(network)), n, pieces=n)


def boundary_rows(out, offs, base: int, bounds, at, rows) -> None:
    """The boundary faces marked by :func:`scan_buckets` as rows (s0, s1, s2, parity) of
    ``rows``' type (int32 or int64), thread ``p``'s from ``rows[at[p]]`` on: in lexicographic
    order (buckets in id order, each sorted)."""
    f = C.fn("boundary_rows_", rows)
    pk, po, pb, pa = (C.ptr(a, np.int64) for a in (out, offs, bounds, at))
    pr = C.ptr(rows, rows.dtype)
    n = len(bounds) - 1
    C.parallel(lambda lo, hi: f(pk, po, base, pb, lo, hi, pa, pr), n, pieces=n)


def query_counts(out, offs, base: int, lo: int, hi: int, q, res, i0: int = 0, i1: int | None = None) -> None:
    """``res[i]`` = the copies of face ``q[i]`` (k, 3) among the keys, for each face ``i0 <= i <
    i1`` (default all) whose lowest id is in ``[lo, hi)`` (the nodes whose buckets ``out``
    holds; the others are left as they are); a face wider than the keys can hold is on no tet."""
    f = C.fn("query_counts_", q)
    pk, po, pq, pr = C.ptr(out, np.int64), C.ptr(offs, np.int64), C.ptr(q, q.dtype), C.ptr(res, np.int64)
    i1 = len(q) if i1 is None else i1
    C.parallel(lambda a, b: f(pk, po, base, lo, hi, pq, i0 + a, i0 + b, pr), i1 - i0)
