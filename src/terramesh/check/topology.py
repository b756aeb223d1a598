"""Mesh topology by sort + unique: faces of tets, their counts and orientations, boundary edges.

A triangle is a row ``(s0, s1, s2, p)``: its sorted vertex ids ``s0 < s1 < s2`` and ``p``,
0 when the face's vertex order is an even permutation of the sorted one, 1 when odd (the
orientation). In a conforming mesh of positive tets an interior face appears exactly twice
with opposite parities, a boundary face once. The face census (:func:`face_census`) counts
them by a bucket sort on ``s0`` (every copy of a face has the same lowest id), in ranges of
``s0`` to bound memory; the other helpers pack rows into int64 keys where they fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terramesh.compiled import argsort, ids, sort
from terramesh.compiled import threads as threads_of_kernels
from terramesh.errors import MeshingError

#: Faces of a positive tet (a, b, c, d), each oriented outward.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])

#: Tets per chunk of the census's reads: each thread reads the chunks whose lowest ids reach its
#: node range, and a chunk of a deep graded level (50 ids a column, layer-major) spans ~140 k ids
#: at 2**14 tets — the fill then read 7.3x the tets at 513²; 1.7x at 2**10 (census 0.26 -> 0.20 s
#: there, 0.066 -> 0.047 s at 257²; 2**8 is slower again, its chunks' bounds outweigh the reads).
_KCHUNK = 1 << 10


def sorted_faces(faces: np.ndarray):
    """Sort each face's ids; return (s0, s1, s2, parity) as int64, int64, int64, int8."""
    a, b, c = (faces[:, i].astype(np.int64) for i in range(3))
    s0 = np.minimum(np.minimum(a, b), c)
    s2 = np.maximum(np.maximum(a, b), c)
    s1 = a + b + c - s0 - s2
    # (a, b, c) is an even permutation of (s0, s1, s2) iff it is a rotation of it.
    even = ((a == s0) & (b == s1)) | ((b == s0) & (c == s1)) | ((c == s0) & (a == s1))
    return s0, s1, s2, (~even).astype(np.int8)


#: Packed keys stay below this (int64 with room to spare).
KEY_LIMIT = 1 << 62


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
    n_degenerate : int — tets that repeat a node
    boundary : ndarray, (n_boundary, 4) int32 (ids < 2**31) or int64 — the faces in one tet as rows (s0, s1, s2,
        parity) in lexicographic order (:func:`face_rows`' form), the orientation as seen
        from that tet (outward for a positive tet)
    query_counts : ndarray or None — for each face passed as ``query``, how many tets hold it
    """

    n_faces: int
    n_boundary: int
    n_interior: int
    n_nonmanifold: int
    n_misfit: int
    n_degenerate: int
    boundary: np.ndarray
    query_counts: np.ndarray | None


def row_view(rows: np.ndarray) -> np.ndarray:
    """Each row of an int64 array (k, w) as one opaque record (k,), for sort / unique /
    searchsorted on whole rows (records compare bytewise: equal rows, equal records)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    return rows.view(np.dtype((np.void, 8 * rows.shape[1]))).ravel()


def _run_lengths(eq: np.ndarray, n: int) -> np.ndarray:
    """Length of the run each element starts (0 where it does not start one), (n,)."""
    first = np.ones(n, bool)
    first[1:] = ~eq
    starts = np.flatnonzero(first)
    out = np.zeros(n, np.int64)
    out[starts] = np.diff(np.append(starts, n))
    return out


def _runs(eq: np.ndarray, same: np.ndarray, n: int):
    """Run-length census of ``n`` sorted codes from ``eq`` (next is the same face) and
    ``same`` (... with the same orientation): (runs, boundary, interior, non-manifold,
    misfit) and the mask of elements in no run (the boundary faces)."""
    lengths = _run_lengths(eq, n)
    starts = lengths > 0
    pair = lengths == 2
    same_full = np.append(same, False)
    misfit = int(np.count_nonzero(pair & same_full))
    single = lengths == 1
    counts = (
        int(np.count_nonzero(starts)),
        int(np.count_nonzero(single)),
        int(np.count_nonzero(pair)) - misfit,
        int(np.count_nonzero(lengths >= 3)),
        misfit,
    )
    return counts, single


def face_census(
    tets: np.ndarray, n_points: int, *, query: np.ndarray | None = None, max_keys: int | None = None, expect: int | None = None
) -> FaceCensus:
    """Count every triangular face of the tets, in bounded memory, in time linear in the faces.

    Parameters
    ----------
    tets : ndarray, (m, 4)
        Tets; a positive tet's outward faces are :data:`TET_FACES`.
    n_points : int
    query : ndarray, (k, 3), optional
        Faces to look up: :attr:`FaceCensus.query_counts` says in how many tets each lies
        (0 = not a face of the mesh, 1 = on its boundary, 2 = internal).
    max_keys : int, optional
        Most face keys (8 bytes each) held at once. Default: ``m / 8``, at least 2**20 (1
        byte per tet, at least 8 MB; within 0-15 % of the time of all at once: each range
        reads only the tets that reach it). The nodes are then split into ranges of about equal key counts
        (every copy of a face has the same lowest id), filled and sorted one by one.
    expect : int, optional
        Boundary faces expected (its rows are placed in one array of that size, not joined
        from pieces: twice their size at once); default the queries' count.

    Notes
    -----
    A bucket sort by each face's lowest id (:mod:`._census_kernel`), the buckets filled and
    scanned on every core: no id packing, so no limit on the mesh's size or numbering. Ids
    that are negative or tets spanning 2**31 ids go to the row-record lexsort
    (:func:`_face_census_lexsort`), the plain NumPy statement of the same census.
    """
    from terramesh.check import _census_kernel as K

    T = ids(tets)
    m = len(T)
    n_chunks = max(1, -(-m // _KCHUNK))
    clo, chi = np.zeros(n_chunks, np.int64), np.full(n_chunks, -1, np.int64)
    info = np.zeros((n_chunks, 3), np.int64)
    if m:
        K.tet_scan(T, _KCHUNK, clo, chi, info)
    spread, lowest, highest = int(info[:, 1].max()), int(clo.min()), int(info[:, 2].max())
    if m and (lowest < 0 or spread >= 1 << 31):
        return _face_census_lexsort(tets, query)
    top = max(int(n_points), highest + 1)
    threads = 2 * threads_of_kernels()
    cnt = np.zeros(top, np.uint32)  # (the faces of lowest id v)
    if m:
        K.count_faces(T, _KCHUNK, clo, chi, np.linspace(0, top, threads + 1).astype(np.int64), cnt)
    # A count past 2**32 would have wrapped (a node in a billion tets), and the fill's cursors
    # are int32 within a node range (at most 2**30 keys and one bucket): such meshes go to the
    # row records' census.
    if int(cnt.sum(dtype=np.int64)) != 4 * m or (top and int(cnt.max()) >= 1 << 30):
        return _face_census_lexsort(tets, query)
    # offs[v] .. offs[v + 1]: node v's bucket among all the keys
    offs = np.zeros(top + 1, np.int64)
    np.cumsum(cnt, dtype=np.int64, out=offs[1:])
    del cnt
    total = int(offs[-1])
    if max_keys is None:
        max_keys = max(1 << 20, m // 8)
    per_part = max(1, min(int(max_keys), 1 << 30))
    # Node ranges of about equal key counts, at most per_part each (a bucket bigger than
    # that on its own).
    cuts = np.unique(_even(offs, 0, top, max(1, -(-total // per_part))))
    expect = expect if expect is not None else len(query) if query is not None else 0
    totals, rows, qcounts = _census_ranges(T, (clo, chi), offs, cuts, threads, query, expect)
    return FaceCensus(*(int(v) for v in totals), int(info[:, 0].sum()), rows, qcounts)


def _census_ranges(T, chunks, offs, cuts, threads: int, query, expect: int):
    """The census's fill, sort and scan, node range by node range, each range's nodes split
    among ``threads`` pieces of equal key counts: (counts, boundary rows, query counts or
    None). ``offs`` as :func:`face_census` makes it (node v's keys at ``offs[v] :
    offs[v + 1]``). The keys are one
    int64 each, ``(v1 - v0) << 32 | (v2 - v0) << 1 | parity`` (int32 keys where tets span
    < 2**15 ids were 5 % quicker as numba loops, a second kernel variant for that)."""
    from terramesh.check import _census_kernel as K

    clo, chi = chunks
    buffer = np.empty(int(np.max(offs[cuts[1:]] - offs[cuts[:-1]], initial=0)), np.int64)  # (one, reused)
    qcounts = None
    if query is not None:
        # The queries grouped by the node range of their lowest id, so that each range looks
        # up only its own (each range had sorted all of them to skip the others: 32 ranges x
        # 1.1 M queries at 31 M tets); the counts go back to the queries' order at the end.
        # (Group p + 1 is range p's; group 0 and the last, ids below 0 and past the nodes, on
        # no tet. A stable sort of the small group numbers is a radix sort: 4 ms at 1.1 M
        # queries, where sorting their lowest ids had been 20.)
        q = ids(np.asarray(query).reshape(-1, 3))
        group = np.searchsorted(cuts, np.minimum(np.minimum(q[:, 0], q[:, 1]), q[:, 2]), side="right")
        by_group = np.argsort(group.astype(np.int16) if len(cuts) < 1 << 15 else group, kind="stable")
        q = np.ascontiguousarray(q[by_group])
        qstart = np.r_[0, np.cumsum(np.bincount(group, minlength=len(cuts) + 1))]
        del group
        qcounts = np.zeros(len(q), np.int64)
    totals, rows = np.zeros(5, np.int64), []
    rdt = np.int32 if len(offs) - 1 <= np.iinfo(np.int32).max else np.int64  # (the rows' ids: 16 B a face while they fit)
    # The rows go straight into one array of the expected size — the recorded faces, as many
    # as the boundary's in a valid mesh — so they are not joined from pieces (twice their size
    # at once); past it (a mesh with untagged boundary faces) the pieces are kept and joined.
    joined = np.empty((expect, 4), rdt)
    filled = 0
    for i in range(len(cuts) - 1):
        a, b = int(cuts[i]), int(cuts[i + 1])
        base = int(offs[a])
        keys = buffer[: int(offs[b]) - base]
        pieces = _even(offs, a, b, threads)  # (a thread's nodes each)
        if len(T):
            K.fill_faces(T, _KCHUNK, clo, chi, pieces, a, (offs[a:b] - base).astype(np.int32), keys)
        counts = np.zeros((threads, 5), np.int64)
        K.scan_buckets(keys, offs, base, pieces, counts)
        totals += counts.sum(axis=0)
        at = np.r_[0, np.cumsum(counts[:, 1])].astype(np.int64)
        k = int(at[-1])
        if not rows and filled + k <= len(joined):
            part_rows, filled = joined[filled : filled + k], filled + k
        else:
            if not rows:
                rows, joined = [joined[:filled]], joined[:0]
            part_rows = np.empty((k, 4), rdt)
            rows.append(part_rows)
        K.boundary_rows(keys, offs, base, pieces, at, part_rows)
        if query is not None and len(q):
            K.query_counts(keys, offs, base, a, b, q, qcounts, int(qstart[i + 1]), int(qstart[i + 2]))
    del buffer, keys  # (before the rows are joined: the keys are done with)
    if query is not None:
        qcounts[by_group] = qcounts.copy()
    if not rows:
        return totals, (joined[:filled] if 2 * filled >= len(joined) else joined[:filled].copy()), qcounts
    return totals, np.concatenate(rows), qcounts


def _even(offs: np.ndarray, a: int, b: int, k: int) -> np.ndarray:
    """Node bounds (k + 1,) int64 from ``a`` to ``b`` cutting nodes ``a .. b - 1`` into ``k``
    ranges of about equal key counts (``offs[v]`` the start of node v's keys; a range may
    be empty)."""
    starts = offs[a : b + 1]
    base = int(starts[0])
    aims = base + (np.arange(k + 1, dtype=np.int64) * (int(starts[-1]) - base)) // k  # (int64: float aims would copy offs to float)
    cuts = a + np.searchsorted(starts, aims, side="left").astype(np.int64)
    cuts[0], cuts[-1] = a, b
    return np.maximum.accumulate(np.minimum(cuts, b))


def _face_census_lexsort(tets: np.ndarray, query: np.ndarray | None = None) -> FaceCensus:
    """The same census on row records (lexsort): the plain NumPy statement the tests hold the
    bucket census to, and its fallback for ids it cannot key (negative, or spanning 2**31)."""
    f = tets[:, TET_FACES].reshape(-1, 3)
    s0, s1, s2, p = sorted_faces(f)
    order = np.lexsort((p, s2, s1, s0))
    rows = np.column_stack([s0, s1, s2, p.astype(np.int64)])[order]
    eq = np.all(rows[1:, :3] == rows[:-1, :3], axis=1)
    same = eq & (rows[1:, 3] == rows[:-1, 3])
    counts, single = _runs(eq, same, len(rows))
    st = np.sort(tets, axis=1)
    degenerate = int(np.count_nonzero(np.any(st[:, 1:] == st[:, :-1], axis=1)))
    qcounts = None
    if query is not None:
        tri = row_view(rows[:, :3])
        q0, q1, q2, _ = sorted_faces(query)
        qv = row_view(np.column_stack([q0, q1, q2]))
        uniq, cnt = np.unique(tri, return_counts=True)
        pos = np.minimum(np.searchsorted(uniq, qv), len(uniq) - 1)
        qcounts = np.where(uniq[pos] == qv, cnt[pos], 0) if len(uniq) else np.zeros(len(qv), np.int64)
    return FaceCensus(*(int(v) for v in counts), degenerate, rows[single], qcounts)


def marked(ids: np.ndarray, n: int) -> np.ndarray:
    """The distinct values of ``ids`` (0 <= id < n), ascending: by marking, not sorting
    (``np.unique`` of millions of node ids was seconds)."""
    seen = np.zeros(n, bool)
    seen[ids] = True
    return np.flatnonzero(seen)


def row_faces(rows: np.ndarray) -> np.ndarray:
    """Oriented faces (k, 3) of rows ``s0, s1, s2, parity`` (the inverse of :func:`face_rows`,
    up to rotation: an odd row is ``s0, s2, s1``)."""
    faces = rows[:, :3].copy()
    odd = rows[:, 3] == 1
    faces[odd, 1], faces[odd, 2] = rows[odd, 2], rows[odd, 1]
    return faces


def outer_faces(tets: np.ndarray) -> np.ndarray:
    """The faces of exactly one tet, outward for positive tets (TET_FACES order), (k, 3).

    A plain sort + unique: for building boundaries (the hybrid lattice, meshes without tags),
    where the census's counts and misfit checks are not needed."""
    F = tets[:, TET_FACES].reshape(-1, 3)
    _, inv, cnt = np.unique(np.sort(F, axis=1), axis=0, return_inverse=True, return_counts=True)
    return F[cnt[inv.ravel()] == 1]


def triangle_edges(triangles: np.ndarray) -> np.ndarray:
    """The three directed edges of every triangle, (3 m, 2) int64: all (0, 1) edges, then
    all (1, 2), then all (2, 0) (each triangle's interior on the edges' left when it is
    counter-clockwise)."""
    t = np.asarray(triangles)
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]).astype(np.int64)


def face_owners(tets: np.ndarray, faces: np.ndarray, *, local: np.ndarray = TET_FACES, second: bool = False):
    """For each face, the tet holding it and its local face number (0..3, the row of
    ``local``, (4, 3) local node triples: :data:`TET_FACES`, or a format's numbering); with
    ``second``, also the second tet and face number (-1 where the face is on one tet only).

    Only the faces of tets whose three nodes all lie on the given faces are candidates, and
    the nodes are renumbered among those on the faces, so the keys pack into one int64 (two
    for more than ~1.6 M face nodes) and the sort stays small.

    Raises
    ------
    MeshingError
        If a face belongs to no tet.
    """
    on = np.zeros(int(max(tets.max(initial=0), faces.max(initial=0))) + 1, bool)
    on[faces.ravel()] = True
    relabel = np.cumsum(on) - 1  # (a node's index among the face nodes)
    n_on = int(on.sum())
    # A tet with three nodes on the faces has node 0 or node 1 among them: two columns first,
    # then the bytes' sum of all four on the few that pass (twice as fast as a bool sum).
    u = on.view(np.uint8)
    pre = np.flatnonzero(u[tets[:, 0]] | u[tets[:, 1]])
    g = u[np.take(tets, pre, axis=0)]  # (take: 4-7x a fancy index of rows)
    cand = pre[g[:, 0] + g[:, 1] + g[:, 2] + g[:, 3] >= 3]
    del g, pre
    tf = np.take(tets, cand, axis=0)[:, local]  # (c, 4, 3)
    whole = on[tf].all(axis=2)
    slot = np.flatnonzero(whole.ravel())  # (candidate tet * 4 + local face)
    av = _triple_keys(relabel[tf.reshape(-1, 3)[slot]], n_on)
    bv = _triple_keys(relabel[faces], n_on)
    if av.dtype == np.int64:
        ranked = av.copy()
        order = argsort(ranked)
    else:
        order = np.argsort(av, kind="stable")
        ranked = av[order]
    pos = np.searchsorted(ranked, bv)
    pos = np.minimum(pos, len(av) - 1)
    hit = order[pos] if len(av) else np.zeros(len(bv), np.int64)
    if not len(av) or not np.all(av[hit] == bv):
        missing = len(bv) if not len(av) else int((av[hit] != bv).sum())
        raise MeshingError(f"expected every boundary face on a tet, found {missing} faces on none")
    hit_slot = slot[hit]
    if not second:
        # A face in two tets (internal surfaces) takes the first; callers pass outer faces.
        return cand[hit_slot // 4], hit_slot % 4
    nxt = order[np.minimum(pos + 1, len(av) - 1)]
    has2 = (pos + 1 < len(av)) & (av[nxt] == bv)
    nxt_slot = slot[nxt]
    t1, s1 = cand[hit_slot // 4], hit_slot % 4
    t2, s2 = np.where(has2, cand[nxt_slot // 4], -1), np.where(has2, nxt_slot % 4, -1)
    return t1, s1, t2, s2


def _triple_keys(faces: np.ndarray, n: int) -> np.ndarray:
    """One sortable key per face (k, 3), equal for the same three nodes in any order: a
    packed int64 when ``n``³ fits, else a 16-byte record of (s0, s1 n + s2)."""
    s0, s1, s2, _ = sorted_faces(faces)
    n = max(int(n), 1)
    if n**3 < KEY_LIMIT:
        return (s0 * n + s1) * n + s2
    return row_view(np.column_stack([s0, s1 * n + s2]))


def face_sides(tets: np.ndarray, points: np.ndarray, faces: np.ndarray, *, local: np.ndarray = TET_FACES, strict: bool = True):
    """For internal faces: the tet and local face number (a row of ``local``) on the side each
    face's normal points away from (``neg``) and towards (``pos``): (neg_tet, neg_side,
    pos_tet, pos_side). With ``strict=False`` a face on one tet only has that tet as ``neg``
    and -1 as ``pos``.

    Raises
    ------
    MeshingError
        With ``strict``, if a face is not shared by two tets.
    """
    t1, s1, t2, s2 = face_owners(tets, faces, second=True, local=local)
    one = t2 < 0
    if strict and one.any():
        raise MeshingError(f"expected internal faces in two tets, found {int(one.sum())} on one")
    a, b, c = (points[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    # The node of tet 1 not on the face: on the normal's side means tet 1 is the + side.
    apex_local = np.array([({0, 1, 2, 3} - set(row.tolist())).pop() for row in np.asarray(local)])
    other = tets[t1, apex_local[s1]]
    plus1 = (np.einsum("ij,ij->i", points[other] - a, n) > 0) & ~one
    neg_t, neg_s = np.where(plus1, t2, t1), np.where(plus1, s2, s1)
    pos_t, pos_s = np.where(plus1, t1, t2), np.where(plus1, s1, s2)
    return neg_t, neg_s, pos_t, pos_s


def distinct_rows(rows: np.ndarray) -> np.ndarray:
    """True for each row (k, w) whose ids are all different — the faces or tets a node merge
    left whole (w(w - 1)/2 comparisons, no sort)."""
    rows = np.asarray(rows)
    ok = np.ones(len(rows), bool)
    for i in range(rows.shape[1]):  # a loop over the row's few columns
        for j in range(i + 1, rows.shape[1]):
            ok &= rows[:, i] != rows[:, j]
    return ok


def pair_faces(faces: np.ndarray, n_points: int):
    """Group equal triangles (any vertex order): returns (order, first) — ``order`` sorts the
    faces so that equal ones are adjacent, ``first`` (k,) indexes (into the sorted order) the
    first of each adjacent equal pair. Packed int64 keys ``(s0 W + s1 - s0) W + s2 - s0`` (W
    the largest id spread of a face, plus one) while they fit, rows else."""
    S = np.sort(np.asarray(faces, np.int64), axis=1)
    w = int((S[:, 2] - S[:, 0]).max(initial=0)) + 1
    if n_points * w * w < KEY_LIMIT:
        k = (S[:, 0] * w + (S[:, 1] - S[:, 0])) * w + (S[:, 2] - S[:, 0])
        order = argsort(k)  # (k sorted in place)
        first = np.flatnonzero(k[1:] == k[:-1])
    else:
        order = np.lexsort((S[:, 2], S[:, 1], S[:, 0]))
        k = S[order]
        first = np.flatnonzero(np.all(k[1:] == k[:-1], axis=1))
    return order, first


def face_rows(faces: np.ndarray) -> np.ndarray:
    """Rows ``s0, s1, s2, parity`` (k, 4) of faces, in lexicographic order (the form of
    :attr:`FaceCensus.boundary`): int32 while the ids fit, else int64.

    Packed into one int64 ``((s0 W + s1 - s0) W + s2 - s0) 2 + parity`` (``W`` the faces' own
    largest spread, plus one) by compiled loops (:mod:`._node_kernel`) and sorted while that
    fits, else a lexsort of the columns."""
    from terramesh.check import _node_kernel as K

    F = ids(faces)
    if not len(F):
        return np.zeros((0, 4), np.int64)
    spread = np.empty((-(-len(F) // K._CHUNK), 3), np.int64)
    K.face_spread(F, spread)
    lo, hi, w = int(spread[:, 0].min()), int(spread[:, 1].max()), int(spread[:, 2].max()) + 1
    if lo >= 0 and (hi + 1) * w * w * 2 < KEY_LIMIT:
        key = np.empty(len(F), np.int64)
        K.face_keys(F, w, key)
        sort(key)
        out = np.empty((len(F), 4), np.int32 if hi <= np.iinfo(np.int32).max else np.int64)
        K.unpack_rows(key, w, out)
        return out
    s0, s1, s2, p = sorted_faces(F)
    order = np.lexsort((p, s2, s1, s0))
    return np.column_stack([s0, s1, s2, p.astype(np.int64)])[order]


def surface_topology(faces: np.ndarray) -> tuple[int, int, int]:
    """Closed-manifold, orientation and Euler test of a triangulated surface, one sort.

    Returns
    -------
    n_edges : int — distinct undirected edges
    n_bad : int — undirected edges not used exactly once in each direction (a closed,
        consistently oriented 2-manifold has none)
    euler : int — V - E + F (2 for the boundary of a ball)
    """
    if len(faces) == 0:
        return 0, 0, 0
    from terramesh.check import _node_kernel as K

    F = ids(faces)
    lo, n = int(F.min()), int(F.max()) + 1
    if lo < 0 or n * n * 2 >= KEY_LIMIT:  # (ids no surface of ours has: the undirected edges as rows)
        e = triangle_edges(F)
        und = np.sort(e, axis=1)
        u, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
        fwd = np.bincount(inv.ravel(), weights=(e[:, 0] < e[:, 1]).astype(float), minlength=len(u))
        bad = int(np.count_nonzero((cnt != 2) | (fwd != 1)))
        return len(u), bad, len(np.unique(F)) - len(u) + len(F)
    # Undirected key * 2 + direction bit: a good edge appears as exactly (k*2, k*2 + 1).
    key = np.empty(3 * len(F), np.int64)
    K.edge_keys(F, n, key)
    sort(key)
    n_edges, bad = K.edge_runs(key)
    n_vertices = len(marked(F.ravel(), n))  # (marks, 1 B a node: bincount's counts were 8)
    return int(n_edges), int(bad), n_vertices - int(n_edges) + len(F)


def fault_tip_edges(mesh) -> dict[int, np.ndarray]:
    """Each fault's tip edges: the edges (k, 2), each sorted, where its surface ends inside
    the block — at its depth extent, under a trace end away from the walls, or on another
    fault it ends on — i.e. the edges of one of its faces only that lie on no outer face
    (where a fault reaches the top, a wall or the bottom, its edge is not a tip). What
    cohesive-cell solvers (PyLith) need to close a buried rupture. ``{fault tag id: edges}``,
    faults with no tip edge left out. Derived from the faces each time (no state to go
    stale)."""
    from terramesh.records import TAG_IDS

    if not mesh.faults:
        return {}

    def edges(faces):
        return np.sort(triangle_edges(faces), axis=1)

    outer = mesh.boundary_faces[np.isin(mesh.face_tags, list(TAG_IDS.values()))]
    known = np.unique(row_view(edges(outer)))
    out = {}
    for f in mesh.faults:
        tid = mesh.tag_ids.get(f.tag)
        if tid is None:
            continue
        u, c = np.unique(edges(mesh.boundary_faces[mesh.face_tags == tid]), axis=0, return_counts=True)
        rim = u[c == 1]
        if len(rim) and len(known):
            keys = row_view(rim)
            at = np.minimum(np.searchsorted(known, keys), len(known) - 1)
            rim = rim[known[at] != keys]
        if len(rim):
            out[tid] = rim
    return out
