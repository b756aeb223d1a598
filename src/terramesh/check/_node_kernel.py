"""Per-node and per-face passes of the validation (C loops, ``_kernels.c``, through
:mod:`terramesh.compiled`): the bounding box and the used-node marks on every core, the coincident-node
hashes, the packed keys of face rows and of surface edges on one (a few milliseconds a million
rows). Each replaces a chain of NumPy temporaries over millions of rows (the bounding box of
5.5 M points: 0.17 s column by column in NumPy, 0.01 s here).

Hashes: one uint64 of three columns ``a, b, c`` with splitmix64's finaliser folded in per
column (the bit patterns of round coordinates end in long runs of zeros, which a plain
multiply-xor keeps): ``h = a M0; h ^= h >> 31; h = (h ^ b) M1; h ^= h >> 31; h = (h ^ c) M2;
h ^= h >> 29`` with the odd multipliers of the golden ratio, xxHash and splitmix64.
"""

from __future__ import annotations

import numpy as np

from terramesh import compiled as C

#: Points or faces per chunk of :func:`bounds` and :func:`face_spread`.
_CHUNK = 1 << 16


def bounds(points, out) -> None:
    """``out[c]`` = (min x, min y, min z, max x, max y, max z) of chunk ``c`` of the points
    (n, 3) float64."""
    f, pp, po = C.fn("point_bounds"), C.ptr(points, np.float64), C.ptr(out, np.float64)
    C.parallel(lambda lo, hi: f(pp, len(points), lo, hi, po), len(out))


def quantised_hashes(points, lo, step: float, out) -> None:
    """``out[i]`` = the hash of point ``i``'s coordinates rounded (half to even) to
    multiples of ``step`` from ``lo`` (3,): equal rounded points hash alike."""
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    C.fn("quantised_hashes")(C.ptr(points, np.float64), len(points), C.ptr(lo, np.float64), float(step), C.ptr(out, np.int64))


def point_hashes(points, at, out) -> None:
    """``out[i]`` = the hash of the coordinates' bit patterns of point ``at[i]`` of ``points``
    (n, 3) float64 (of point ``i`` with ``at`` None), -0.0 as 0.0: equal points, equal hashes."""
    pa = C.ptr(at, np.int64) if at is not None else None
    C.fn("point_hashes")(C.ptr(points, np.float64), pa, len(out), C.ptr(out, np.int64))


def run_firsts(keys, order, rep) -> None:
    """``rep[order[i]] = order[j]``, ``j`` the first of ``i``'s run of equal ``keys`` (sorted):
    each member of a run named by one of them."""
    C.fn("run_firsts")(C.ptr(keys, np.int64), C.ptr(order, np.int64), len(keys), C.ptr(rep, np.int64))


def rows_differ(points, at, more, rep) -> int:
    """How many points' coordinates differ from their representative's (``rep``, (k + s,)):
    point ``i`` is ``points[at[i]]`` for ``i < k = len(at)``, else ``more[i - k]``."""
    res = np.zeros(1, np.int64)
    pp, pa, pm = C.ptr(points, np.float64), C.ptr(at, np.int64), C.ptr(more, np.float64)
    C.fn("rows_differ")(pp, pa, len(at), pm, len(rep), C.ptr(rep, np.int64), C.ptr(res, np.int64))
    return int(res[0])


def face_spread(faces, out) -> None:
    """``out[c]`` = (smallest id, largest id, largest ``s2 - s0``) of chunk ``c`` of faces
    (k, 3), each face's ids sorted ``s0 <= s1 <= s2``."""
    C.fn("face_spread_", faces)(C.ptr(faces, faces.dtype), len(faces), C.ptr(out, np.int64))


def face_keys(faces, w: int, out) -> None:
    """``out[i]`` = ``((s0 W + s1 - s0) W + s2 - s0) 2 + parity`` of face ``i`` (parity 1
    if sorting its ids is an odd permutation)."""
    C.fn("face_keys_", faces)(C.ptr(faces, faces.dtype), len(faces), int(w), C.ptr(out, np.int64))


def unpack_rows(keys, w: int, rows) -> None:
    """The rows (s0, s1, s2, parity) of :func:`face_keys`' keys, into ``rows`` (k, 4) int32 or
    int64."""
    C.fn("unpack_rows_", rows)(C.ptr(keys, np.int64), len(keys), int(w), C.ptr(rows, rows.dtype))


def edge_keys(faces, n: int, out) -> None:
    """The three directed edges of each triangle as ``(lo n + hi) 2 + (from > to)``, face
    ``i``'s at ``out[3 i : 3 i + 3]``."""
    C.fn("edge_keys_", faces)(C.ptr(faces, faces.dtype), len(faces), int(n), C.ptr(out, np.int64))


def edge_runs(keys) -> tuple[int, int]:
    """(distinct undirected edges, those not used exactly once in each direction) of sorted
    :func:`edge_keys`."""
    res = np.zeros(2, np.int64)
    C.fn("edge_runs")(C.ptr(keys, np.int64), len(keys), C.ptr(res, np.int64))
    return int(res[0]), int(res[1])


def mark_used(tets, used) -> None:
    """``used[v] = True`` for every node of every tet (m, 4) (NumPy's scatter of 4 m indices
    was ~0.5 s at 31 M tets; racing threads all store True, so the result is the same)."""
    if tets.ndim != 2 or tets.shape[1] != 4:
        raise TypeError(f"mark_used: expected tets (m, 4), found {tets.shape}")
    f, pt, pu = C.fn("mark_used_", tets), C.ptr(tets, tets.dtype), C.ptr(used, np.bool_)
    C.parallel(lambda lo, hi: f(pt, lo, hi, pu), len(tets))
