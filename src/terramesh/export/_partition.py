"""Partitions for MPI solvers, shared by the partitioned writers (:mod:`.pvtu`, :mod:`.msh`):
a leaf module, as a format module never imports its package."""

from __future__ import annotations

import numpy as np

from terramesh.errors import InputError
from terramesh.records import TetMesh


def partition(mesh: TetMesh, n: int) -> np.ndarray:
    """Part of each tet (n_tets,) int64 in 0..n-1: METIS on the tets' face-sharing graph."""
    import pymetis

    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= max(1, mesh.n_tets)):
        raise InputError(f"expected --partitions between 1 and the {mesh.n_tets:,} tets, found {n}")
    if n == 1:
        return np.zeros(mesh.n_tets, np.int64)
    res = pymetis.part_mesh(n, np.asarray(mesh.tets), gtype=pymetis.GType.DUAL, ncommon=3)
    return np.asarray(res.element_part, np.int64)


def node_parts(tets: np.ndarray, parts: np.ndarray, n_points: int):
    """Where each node lies: (lowest part (n_points,), set id (n_points,), sets).

    ``sets`` lists the distinct sets of two or more parts that share nodes (the interfaces),
    as sorted tuples; ``set id`` is a node's index in it, or -1 for a node inside one part.
    Only the tets touching an interface node are looked at twice."""
    lo = np.full(n_points, np.iinfo(np.int64).max)
    hi = np.full(n_points, -1, np.int64)
    rep = np.repeat(parts, 4)
    np.minimum.at(lo, tets.ravel(), rep)
    np.maximum.at(hi, tets.ravel(), rep)
    shared = lo != hi
    set_id = np.full(n_points, -1, np.int64)
    if not shared.any():
        return lo, set_id, []
    touch = np.flatnonzero(shared[tets].any(axis=1))
    k = int(parts.max()) + 1
    pairs = np.unique(tets[touch].astype(np.int64).ravel() * k + np.repeat(parts[touch], 4))
    node, part = pairs // k, pairs % k
    keep = shared[node]
    node, part = node[keep], part[keep]
    start = np.searchsorted(node, node, side="left")
    rank = np.arange(len(node)) - start
    ids = np.unique(node)
    width = int(rank.max()) + 1
    rows = np.full((len(ids), width), -1, np.int64)
    rows[np.searchsorted(ids, node), rank] = part
    uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
    set_id[ids] = inverse.ravel()
    sets = [tuple(int(p) for p in r if p >= 0) for r in uniq]
    return lo, set_id, sets
