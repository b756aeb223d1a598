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

from terramesh.errors import MeshingError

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


#: Packed keys stay below this (int64 with room for the partition bounds' arithmetic).
KEY_LIMIT = 1 << 62


class FaceCodec:
    """Packs triangles into int64 keys for ``n`` nodes and id spread ``width``; with
    ``relabel`` (n,), of the faces renumbered by it (the census's own numbering)."""

    def __init__(self, n_points: int, width: int, relabel: np.ndarray | None = None):
        self.width = int(width) + 1
        self.fits = (n_points * self.width * self.width * 2) < KEY_LIMIT
        self.relabel = relabel

    def keys(self, faces: np.ndarray) -> np.ndarray:
        if self.relabel is not None:
            faces = self.relabel[faces]
        s0, s1, s2, p = sorted_faces(faces)
        a, b = _coefficients(self.width)
        return a * s0 + b * s1 + 2 * s2 + p


def _coefficients(width: int) -> tuple[np.int64, np.int64]:
    """(A, B) of the packed key ``A s0 + B s1 + 2 s2 + parity``, which equals
    ``((s0 W + (s1 - s0)) W + (s2 - s0)) 2 + parity`` expanded: A = 2W² - 2W - 2, B = 2W."""
    w = np.int64(width)
    return 2 * w * w - 2 * w - 2, 2 * w


def tet_id_spread(tets: np.ndarray) -> int:
    """Largest ``max - min`` of the ids in one tet (bounds the spread of any face): a numba
    loop on every core for int32/int64 tets, else NumPy."""
    if tets.ndim == 2 and tets.shape[1] == 4 and tets.dtype in (np.int32, np.int64) and len(tets):
        from terramesh.check._census_kernel import id_spread

        return int(id_spread(np.ascontiguousarray(tets), _KCHUNK * 4))
    spread = 0
    for lo in range(0, len(tets), _KCHUNK * 4):
        t = tets[lo : lo + _KCHUNK * 4]
        a, b, c, d = t[:, 0], t[:, 1], t[:, 2], t[:, 3]
        hi = np.maximum(np.maximum(a, b), np.maximum(c, d))
        lo_ = np.minimum(np.minimum(a, b), np.minimum(c, d))
        spread = max(spread, int((hi - lo_).max(initial=0)))
    return spread


def tet_face_keys(tets: np.ndarray, width: int) -> tuple[np.ndarray, int]:
    """Packed keys (4 m,) of the four outward faces of each tet, and the count of tets
    that repeat a node: the NumPy statement of the census kernels' keys
    (:mod:`._census_kernel`, which a test holds to it).

    The four ids are sorted once per tet by a five-comparator network that tracks the
    permutation's parity ``sigma``; the faces of the sorted tet ``v0 < v1 < v2 < v3`` are then
    already sorted triples, and each one's orientation parity is its parity in
    :data:`TET_FACES` (0, 1, 0, 1) xor ``sigma``. The packed key is linear in the sorted
    ids, ``A s0 + B s1 + C s2 + parity`` (A = 2W² - 2W - 2, B = 2W, C = 2), so the four
    keys share most of their terms. Five times faster than sorting 4 m faces. The arithmetic
    is int64 and wraps where the ids do not pack: the keys are then right modulo 2**64, which
    :func:`_census` relies on (its numba loops make the same keys).
    """
    v = [tets[:, i] for i in range(4)]  # network in the index dtype (int32: half the traffic)
    par = np.zeros(len(tets), bool)
    for i, j in ((0, 1), (2, 3), (0, 2), (1, 3), (1, 2)):
        par ^= v[i] > v[j]
        v[i], v[j] = np.minimum(v[i], v[j]), np.maximum(v[i], v[j])
    degenerate = int(np.count_nonzero((v[0] == v[1]) | (v[1] == v[2]) | (v[2] == v[3])))
    v0, v1, v2, v3 = (x.astype(np.int64) for x in v)
    a, b = _coefficients(width)
    p = par.astype(np.int64)
    q = 1 - p
    a0 = a * v0
    t23 = b * v2 + 2 * v3
    t01 = a0 + b * v1
    out = np.empty((len(tets), 4), np.int64)
    out[:, 0] = a * v1 + t23 + p
    out[:, 1] = a0 + t23 + q
    out[:, 2] = t01 + 2 * v3 + p
    out[:, 3] = t01 + 2 * v2 + q
    return out.reshape(-1), degenerate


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
    boundary : ndarray — sorted codes (with orientation) of the faces in one tet, as seen
        from that tet (outward for a positive tet)
    query_counts : ndarray or None — for each face passed as ``query``, how many tets hold it
    codec : FaceCodec or None — None when codes are row records (see :meth:`codes`)
    """

    n_faces: int
    n_boundary: int
    n_interior: int
    n_nonmanifold: int
    n_misfit: int
    n_degenerate: int
    boundary: np.ndarray
    query_counts: np.ndarray | None
    codec: FaceCodec | None

    def codes(self, faces: np.ndarray) -> np.ndarray:
        """Oriented codes of given faces, comparable with :attr:`boundary`."""
        if self.codec is not None:
            return self.codec.keys(faces)
        s0, s1, s2, p = sorted_faces(faces)
        return row_view(np.column_stack([s0, s1, s2, p.astype(np.int64)]))


def row_view(rows: np.ndarray) -> np.ndarray:
    """Each row of an int64 array (k, w) as one opaque record (k,), for sort / unique /
    searchsorted on whole rows (records compare bytewise: equal rows, equal records)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    return rows.view(np.dtype((np.void, 8 * rows.shape[1]))).ravel()


def _analyse(keys: np.ndarray):
    """Counts and boundary codes of one sorted partition of packed face keys.

    Runs of equal ``key >> 1`` are the copies of one face: length 1 boundary, 2 interior (a
    misfit when both copies have the same orientation), 3+ non-manifold. One pass of a numba
    loop (:mod:`._census_kernel`); :func:`_runs` is the NumPy statement of the same rule (the
    row-record census uses it)."""
    from terramesh.check._census_kernel import analyse_sorted

    single = np.zeros(len(keys), bool)
    counts = analyse_sorted(keys, single)
    return (*(int(v) for v in counts), keys[single])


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
    tets: np.ndarray,
    n_points: int,
    *,
    query: np.ndarray | None = None,
    max_keys: int | None = None,
    workers: int = 2,
    order: np.ndarray | None = None,
) -> FaceCensus:
    """Count every triangular face of the tets, in bounded memory.

    Parameters
    ----------
    tets : ndarray, (m, 4)
        Tets; a positive tet's outward faces are :data:`TET_FACES`.
    n_points : int
    query : ndarray, (k, 3), optional
        Faces to look up: :attr:`FaceCensus.query_counts` says in how many tets each lies
        (0 = not a face of the mesh, 1 = on its boundary, 2 = internal).
    max_keys : int, optional
        Most keys held at once (8 bytes each). Default: all ``4 m`` up to 2**25, beyond
        that ``m`` (8 bytes per tet: the uniform lattice at 513² peaks at 46.5 B/tet through
        the CLI with it, 54.6 with ``2 m``, in the same time). The faces are then split into partitions of their
        lowest vertex id (every copy of a face has the same lowest id): one pass counts the
        partitions, one more per partition fills and sorts it.
    workers : int
        Unused (kept for callers): the numba loops that build the keys use every core.
    order : ndarray, (n_points,), optional
        Node values to renumber by when the ids are too spread out to pack (e.g. the x
        coordinates: a tet's nodes are then close in the new numbering, so the keys fit and
        the census stays a sort of int64 — not the row-record fallback, 10x slower). Counts
        are unchanged by a renumbering; boundary codes are in the new one, and
        :meth:`FaceCensus.codes` renumbers the faces it is given alike.
    """
    tets, codec = _packable(tets, n_points, order)
    return _census(tets, n_points, codec, query, max_keys)


def _packable(tets: np.ndarray, n_points: int, order: np.ndarray | None):
    """(tets, codec): as given when their keys pack, else renumbered by ``order`` if that
    makes them pack (the codec then renumbers the faces it encodes alike)."""
    codec = FaceCodec(n_points, tet_id_spread(tets))
    if not codec.fits and order is not None:
        rank = np.empty(n_points, tets.dtype)
        rank[np.argsort(order, kind="stable")] = np.arange(n_points, dtype=tets.dtype)
        renumbered = rank[tets]
        relabelled = FaceCodec(n_points, tet_id_spread(renumbered), relabel=rank)
        if relabelled.fits:
            return renumbered, relabelled
    return tets, codec


def _wrapped(v: int) -> np.int64:
    """A Python integer as the int64 it is modulo 2**64."""
    v %= 1 << 64
    return np.int64(v - (1 << 64) if v >= 1 << 63 else v)


def _census(tets, n_points: int, codec: FaceCodec, query, max_keys) -> FaceCensus:
    """The census proper (see :func:`face_census`), in ranges of the faces' lowest id.

    Keys are ``A s0 + B s1 + 2 s2 + parity`` (:func:`tet_face_keys`), made by numba loops
    on every core (:mod:`._census_kernel`: a count pass, then one fill per range into one
    reused buffer) and sorted range by range. When the ids are too spread out to pack
    (``codec.fits`` False: from ~4 M lattice nodes on) the ranges are also narrow enough that
    the key relative to the range's start, ``key - lo 2 W²``, packs: exact, since the wrapped
    int64 arithmetic is right modulo 2**64 and the relative key lies in [0, 2**62). (The
    row-record lexsort this replaced took 98 s of 105 at 22 M tets.) The boundary codes then
    come back as (s0, s1, s2, parity) records, as :meth:`FaceCensus.codes` gives them
    without a codec."""
    from concurrent.futures import ThreadPoolExecutor

    from terramesh.check._census_kernel import count_faces, fill_faces

    w = int(codec.width)
    span = 2 * w * w
    a, b = _coefficients(w)
    local = not codec.fits
    n_faces = 4 * len(tets)
    if max_keys is None:
        max_keys = n_faces if n_faces <= (1 << 25) else max(1 << 25, len(tets))
    parts = max(1, -(-n_faces // max_keys))
    if local:
        parts = max(parts, -(-int(n_points) // max(1, KEY_LIMIT // span)))
    # Each partition is two ranges filled into one buffer and sorted on two threads (NumPy's
    # sort releases the GIL): the memory of one partition, half its sort time.
    ranges = 2 * parts
    top = max(int(n_points), int(tets.max(initial=-1)) + 1)
    bounds = np.linspace(0, top, ranges + 1).astype(np.int64)
    bounds[-1] = top
    chunk = _KCHUNK
    n_chunks = max(1, -(-len(tets) // chunk))
    sizes = np.zeros((n_chunks, ranges), np.int64)
    degenerate = np.zeros(n_chunks, np.int64)
    if len(tets):
        count_faces(tets, bounds, chunk, sizes, degenerate)
    qcounts = np.zeros(len(query), np.int64) if query is not None else None
    prep = _query_prep(query, codec, local, w) if query is not None and len(query) else None
    totals, bnd = np.zeros(5, np.int64), []
    per_range = sizes.sum(axis=0)
    buffer = np.empty(int(max(per_range[r : r + 2].sum() for r in range(0, ranges, 2))), np.int64)  # (one, reused)
    with ThreadPoolExecutor(max_workers=2) as pool:
        for r0 in range(0, ranges, 2):
            views, at = [], 0
            for r in (r0, r0 + 1):
                lo, hi = int(bounds[r]), int(bounds[r + 1])
                offsets = at + np.concatenate([[0], np.cumsum(sizes[:, r])])
                if len(tets):
                    fill_faces(tets, a, b, lo, hi, _wrapped(lo * span) if local else np.int64(0), chunk, offsets[:-1], buffer)
                views.append((lo, hi, buffer[at : int(offsets[-1])]))
                at = int(offsets[-1])
            # (each range on a thread of its own: the sort, the run scan and the searches leave the GIL)
            for counts, bkeys, found in pool.map(lambda v: _sorted_range(v, prep, w, local), views):  # (in range order)
                totals += counts
                bnd.append(bkeys)
                if found is not None:
                    qcounts[found[0]] = found[1]
            del views
    del buffer
    n_dg = int(degenerate.sum())
    if local:
        rows = np.concatenate(bnd) if bnd else np.zeros((0, 4), np.int64)
        return FaceCensus(*(int(v) for v in totals), n_dg, np.sort(row_view(rows)), qcounts, None)
    return FaceCensus(*(int(v) for v in totals), n_dg, np.concatenate(bnd), qcounts, codec)


def _sorted_range(view, prep, w: int, local: bool):
    """One range of the census: its keys sorted in place and scanned — (counts, boundary codes
    (decoded if ``local``), (query selection, their counts) or None)."""
    lo, hi, keys = view
    keys.sort()
    *counts, bkeys = _analyse(keys)
    found = None
    if prep is not None:
        sel, q = _query_keys(prep, lo, hi, w)
        found = (sel, np.searchsorted(keys, q + 2, side="left") - np.searchsorted(keys, q, side="left"))
    return counts, (_decode_local(bkeys, lo, w) if local else bkeys), found


def _query_prep(query, codec: FaceCodec, local: bool, w: int):
    """What :func:`_query_keys` needs of the query faces: their sorted ids (relative keys),
    or their packed keys without the orientation bit."""
    if local:
        q0, q1, q2, _ = sorted_faces(query)
        return ("local", q0, q1, q2, q2 - q0 < w)  # (a wider face is on no tet: its relative key would alias)
    return ("packed", codec.keys(query) & ~np.int64(1))


def _query_keys(prep, lo: int, hi: int, w: int):
    """(indices, keys) of the query faces of lowest id in [lo, hi), as that range's keys."""
    if prep[0] == "packed":
        k = prep[1]
        sel = np.flatnonzero((k >= lo * 2 * w * w) & (k < hi * 2 * w * w))
        return sel, k[sel]
    _, q0, q1, q2, ok = prep
    sel = np.flatnonzero(ok & (q0 >= lo) & (q0 < hi))
    return sel, (((q0[sel] - lo) * w + (q1[sel] - q0[sel])) * w + (q2[sel] - q0[sel])) * 2


def _decode_local(keys: np.ndarray, lo: int, w: int) -> np.ndarray:
    """(s0, s1, s2, parity) rows (k, 4) of relative keys ``((s0 - lo) W + d1) W + d2) 2 + p``."""
    p = keys & 1
    t = keys >> 1
    d2 = t % w
    t //= w
    d1 = t % w
    s0 = t // w + lo
    return np.column_stack([s0, s0 + d1, s0 + d2, p])


def _face_census_lexsort(tets: np.ndarray, query: np.ndarray | None = None) -> FaceCensus:
    """The same census on row records (lexsort): the plain NumPy statement the tests hold the
    keyed census to (it was the fallback for ids that do not pack, ~10x slower)."""
    f = tets[:, TET_FACES].reshape(-1, 3)
    s0, s1, s2, p = sorted_faces(f)
    order = np.lexsort((p, s2, s1, s0))
    rows = np.column_stack([s0, s1, s2, p.astype(np.int64)])[order]
    eq = np.all(rows[1:, :3] == rows[:-1, :3], axis=1)
    same = eq & (rows[1:, 3] == rows[:-1, 3])
    counts, single = _runs(eq, same, len(rows))
    b = rows[single]
    st = np.sort(tets, axis=1)
    degenerate = int(np.count_nonzero(np.any(st[:, 1:] == st[:, :-1], axis=1)))
    qcounts = None
    if query is not None:
        tri = row_view(rows[:, :3])
        q0, q1, q2, _ = sorted_faces(query)
        qv = row_view(np.column_stack([q0, q1, q2]))
        uniq, cnt = np.unique(tri, return_counts=True)
        pos = np.minimum(np.searchsorted(uniq, qv), len(uniq) - 1)
        qcounts = np.where(uniq[pos] == qv, cnt[pos], 0)
    # Void records sort bytewise, not numerically: re-sort so codes() results compare alike.
    return FaceCensus(*(int(v) for v in counts), degenerate, np.sort(row_view(b)), qcounts, None)


def marked(ids: np.ndarray, n: int) -> np.ndarray:
    """The distinct values of ``ids`` (0 <= id < n), ascending: by marking, not sorting
    (``np.unique`` of millions of node ids was seconds)."""
    seen = np.zeros(n, bool)
    seen[ids] = True
    return np.flatnonzero(seen)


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
    order = np.argsort(av, kind="stable")
    pos = np.searchsorted(av[order], bv)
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
        key = (S[:, 0] * w + (S[:, 1] - S[:, 0])) * w + (S[:, 2] - S[:, 0])
        order = np.argsort(key, kind="stable")
        k = key[order]
        first = np.flatnonzero(k[1:] == k[:-1])
    else:
        order = np.lexsort((S[:, 2], S[:, 1], S[:, 0]))
        k = S[order]
        first = np.flatnonzero(np.all(k[1:] == k[:-1], axis=1))
    return order, first


def face_rows(faces: np.ndarray) -> np.ndarray:
    """Rows ``s0, s1, s2, parity`` (k, 4) int64 of faces, in lexicographic order."""
    s0, s1, s2, p = sorted_faces(faces)
    n = int(s2.max(initial=0)) + 1
    if n * n < KEY_LIMIT and s0.min(initial=0) >= 0:  # (two sort keys of (s0, s1) and (s2, p) packed: the same order, half the lexsort)
        order = np.lexsort((s2 * 2 + p, s0 * n + s1))
    else:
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
    e = triangle_edges(faces)
    n = int(e.max()) + 1
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    # Undirected key * 2 + direction bit: a good edge appears as exactly (k*2, k*2 + 1).
    key = np.sort((lo * n + hi) * 2 + (e[:, 0] > e[:, 1]))
    und = key >> 1
    new = np.empty(len(key), bool)
    new[0] = True
    np.not_equal(und[1:], und[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(key)))
    good = (counts == 2) & ((key[starts] & 1) == 0) & ((key[np.minimum(starts + 1, len(key) - 1)] & 1) == 1)
    n_vertices = int(np.count_nonzero(np.bincount(faces.ravel().astype(np.int64), minlength=n)))
    return len(starts), int(np.count_nonzero(~good)), n_vertices - len(starts) + len(faces)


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
