"""Partitions for MPI solvers, shared by the partitioned writers (:mod:`.pvtu`, :mod:`.msh`):
a leaf module, as a format module never imports its package."""

from __future__ import annotations

import numpy as np

from terramesh.check.geometry import axis_bounds
from terramesh.errors import InputError
from terramesh.records import TetMesh

#: Up to this many tets METIS partitions the tets' own dual graph; beyond, a graph of spatial
#: bins (the dual graph of 5.6 M tets took METIS 6 s and ~640 B/tet).
DUAL_MAX_TETS = 200_000
#: Bins per part of the binned graph: a bin holds far less than 1 % of a part, so balancing
#: the bins' weights balances the tets.
BINS_PER_PART = 2000


def partition(mesh: TetMesh, n: int, *, method: str | None = None) -> np.ndarray:
    """Part of each tet (n_tets,) int64 in 0..n-1, by METIS (pymetis).

    ``method`` "dual": the tets' face-sharing graph; "bins": the 6-neighbour graph of a grid of
    near-cubic bins over the block, each weighted by the tets whose first node lies in it, the
    tets taking their bin's part — METIS' 3 % imbalance on the bins, a tiny fraction of a part
    each, is the tets' too, and the cuts run along bin faces (vertical walls for a block wider
    than deep, which is what a layered model's solver wants). Default: "dual" up to
    :data:`DUAL_MAX_TETS` tets, "bins" beyond.
    """
    import pymetis

    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= max(1, mesh.n_tets)):
        raise InputError(f"expected --partitions between 1 and the {mesh.n_tets:,} tets, found {n}")
    if n == 1:
        return np.zeros(mesh.n_tets, np.int64)
    method = method or ("dual" if mesh.n_tets <= DUAL_MAX_TETS else "bins")
    if method == "dual":
        res = pymetis.part_mesh(n, np.asarray(mesh.tets), gtype=pymetis.GType.DUAL, ncommon=3)
        return np.asarray(res.element_part, np.int64)
    bins, shape = _bins(mesh, max(BINS_PER_PART * n, 20_000))
    weights = np.bincount(bins, minlength=int(np.prod(shape)))
    _, part = pymetis.part_graph(n, adjacency=_grid_graph(shape), vweights=weights)
    return np.asarray(part, np.int64)[bins]


def given_parts(parts, n_tets: int) -> np.ndarray:
    """A caller's parts (one per tet, 0..n-1, every part used) as int64, checked."""
    parts = np.asarray(parts)
    if parts.shape != (n_tets,) or not np.issubdtype(parts.dtype, np.integer) or (len(parts) and parts.min() < 0):
        raise InputError(f"expected one part id >= 0 per tet ({n_tets:,}), found {parts.shape} {parts.dtype}")
    parts = parts.astype(np.int64)
    n = int(parts.max(initial=-1)) + 1
    if n and np.count_nonzero(np.bincount(parts, minlength=n)) != n:
        raise InputError(f"expected every part 0..{n - 1} to hold tets, found empty parts")
    return parts


def _bins(mesh: TetMesh, target: int):
    """The bin of each tet (its first node's) in a grid of about ``target`` near-cubic bins,
    and the grid's shape (nx, ny, nz)."""
    P = np.asarray(mesh.points)
    lo, hi = axis_bounds(P)
    ext = np.where(hi > lo, hi - lo, 1.0)
    h = float(np.prod(ext) / target) ** (1 / 3)
    shape = np.maximum(1, np.ceil(ext / h).astype(np.int64))
    node_bin = np.zeros(len(P), np.int64)
    for ax, stride in enumerate((shape[1] * shape[2], shape[2], 1)):  # (a column at a time: no (n, 3) temporaries)
        i = ((P[:, ax] - lo[ax]) * (shape[ax] / ext[ax])).astype(np.int64)
        node_bin += np.minimum(i, shape[ax] - 1) * stride
    return node_bin[mesh.tets[:, 0]], tuple(int(v) for v in shape)


def _grid_graph(shape):
    """The 6-neighbour graph of a grid of bins, as pymetis' CSR adjacency."""
    import pymetis

    idx = np.arange(int(np.prod(shape))).reshape(shape)
    pairs = []
    for ax in range(3):
        a = np.take(idx, np.arange(shape[ax] - 1), axis=ax).ravel()
        b = np.take(idx, np.arange(1, shape[ax]), axis=ax).ravel()
        pairs += [np.column_stack([a, b]), np.column_stack([b, a])]
    e = np.concatenate(pairs)
    e = e[np.lexsort((e[:, 1], e[:, 0]))]
    xadj = np.r_[0, np.cumsum(np.bincount(e[:, 0], minlength=idx.size))]
    return pymetis.CSRAdjacency(xadj, e[:, 1])


def part_cells(parts: np.ndarray, n: int) -> list[np.ndarray]:
    """The tets of each part (or the items of each small key, 0..n-1), ascending: one stable
    sort instead of ``n`` scans."""
    # (a stable sort of 16-bit keys is numpy's radix sort: linear)
    order = np.argsort(parts.astype(np.int16) if n < 1 << 15 else parts, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(parts, minlength=n))]
    return [order[bounds[k] : bounds[k + 1]] for k in range(n)]


def node_parts(tets: np.ndarray, parts: np.ndarray, n_points: int, cells: list | None = None, pool=None):
    """The interfaces: (set id (n_points,), sets, home (n_points,)).

    ``sets`` lists the distinct sets of two or more parts that share nodes, as sorted tuples;
    ``set id`` is a node's index in it, or -1 for a node inside one part; ``home`` is a node's
    highest part (its only one off the interfaces). Each part's nodes are marked (no sort of
    the tets' ids, no ``ufunc.at``: on ``pool``'s threads too if given, a
    ``concurrent.futures`` executor); a node marked by two parts is shared. ``cells``: the tets
    of each part (:func:`part_cells`), or of its pieces (a tuple of arrays per part)."""
    n = int(parts.max(initial=0)) + 1
    cells = part_cells(parts, n) if cells is None else cells

    def nodes(k):
        used = np.zeros(n_points, bool)
        for c in cells[k] if isinstance(cells[k], tuple) else (cells[k],):
            used[np.take(tets, c, axis=0)] = True  # (take: 4-7x a fancy index of rows)
        return np.flatnonzero(used)

    nodes_of = list(pool.map(nodes, range(n)) if pool is not None else map(nodes, range(n)))
    home = np.full(n_points, -1, np.int64)
    shared = np.zeros(n_points, bool)
    for k, v in enumerate(nodes_of):
        shared[v[home[v] >= 0]] = True
        home[v] = k
    set_id = np.full(n_points, -1, np.int64)
    if not shared.any():
        return set_id, [], home
    node = np.concatenate([v[shared[v]] for v in nodes_of])
    part = np.concatenate([np.full(int(shared[v].sum()), k, np.int64) for k, v in enumerate(nodes_of)])
    order = np.lexsort((part, node))  # (by node, then part: each node's parts ascending)
    node, part = node[order], part[order]
    start = np.searchsorted(node, node, side="left")
    rank = np.arange(len(node)) - start
    ids = np.unique(node)
    rows = np.full((len(ids), int(rank.max()) + 1), -1, np.int64)
    rows[np.searchsorted(ids, node), rank] = part
    uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
    set_id[ids] = inverse.ravel()
    return set_id, [tuple(int(p) for p in r if p >= 0) for r in uniq], home
