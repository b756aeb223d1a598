"""The lattice's shared rules: prisms split into 3 tets, and vertical faces under edges.

Every column lattice (:mod:`.uniform`, :mod:`.graded`, :mod:`.hybrid`) splits its prisms and
triangulates its vertical faces (walls, faults) by the same lowest-global-index rule of
Dompierre et al. (1999, "How to subdivide pyramids, prisms and hexahedra into tetrahedra"):
every quadrilateral side face is cut along the diagonal through its lowest global index.
Two prisms sharing a side face see the same four indices, so they cut it the same way — the
mesh conforms with no search — and the lowest-index vertex of a prism always carries two
diagonals, so the three cuts never form the cycle that would make a prism unsplittable.
"""

from __future__ import annotations

import numpy as np

from terramesh.check.topology import triangle_edges
from terramesh.compiled import argsort
from terramesh.errors import MeshingError
from terramesh.records import TAG_IDS

# Prism vertices: V0 V1 V2 the lower triangle (counter-clockwise from above), V3 V4 V5 the
# upper one, V(i+3) straight above V(i). ROTATIONS[r] brings vertex r to position 0 while
# keeping the prism's handedness (a flip of top and bottom comes with a mirror).
_ROTATIONS = np.array(
    [
        [0, 1, 2, 3, 4, 5],
        [1, 2, 0, 4, 5, 3],
        [2, 0, 1, 5, 3, 4],
        [3, 5, 4, 0, 2, 1],
        [4, 3, 5, 1, 0, 2],
        [5, 4, 3, 2, 1, 0],
    ]
)
# With the lowest index at V0: the face V1 V2 V5 V4 is cut along V1-V5 or V2-V4.
_SPLIT_15 = np.array([[0, 1, 2, 5], [0, 1, 5, 4], [0, 4, 5, 3]])
_SPLIT_24 = np.array([[0, 1, 2, 4], [0, 4, 2, 5], [0, 4, 5, 3]])


def split_prisms(prisms: np.ndarray) -> np.ndarray:
    """Split prisms into 3 tets each by the lowest-global-index rule.

    Parameters
    ----------
    prisms : ndarray, (m, 6) int
        ``V0 V1 V2`` lower triangle counter-clockwise from above, ``V3 V4 V5`` above them.

    Returns
    -------
    ndarray, (3 m, 4)
        Positively oriented when the prism is (see module docstring); the three tets of
        prism ``p`` are rows ``3p .. 3p + 2``.
    """
    rot = _ROTATIONS[np.argmin(prisms, axis=1)]
    v = np.take_along_axis(prisms, rot, axis=1)
    use15 = np.minimum(v[:, 1], v[:, 5]) < np.minimum(v[:, 2], v[:, 4])
    out = np.empty((len(v), 3, 4), dtype=prisms.dtype)
    for t in range(3):  # three template rows, each a vectorised gather over all prisms
        out[:, t] = np.where(use15[:, None], v[:, _SPLIT_15[t]], v[:, _SPLIT_24[t]])
    return out.reshape(-1, 4)


def boundary_edges(triangles: np.ndarray, n_points: int) -> np.ndarray:
    """Directed boundary edges of a triangulation, interior on their left (k, 2).

    Topology by sort + unique: an undirected edge used by one triangle only is on the border.

    Raises
    ------
    MeshingError
        If an edge is shared by more than two triangles (not a 2-manifold).
    """
    e = triangle_edges(triangles)
    key = np.minimum(e[:, 0], e[:, 1]) * n_points + np.maximum(e[:, 0], e[:, 1])
    order = argsort(key, stable=False)  # (key sorted in place: any order that sorts will do)
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    if counts.max(initial=0) > 2:
        raise MeshingError(f"expected a manifold surface, found {int((counts > 2).sum())} edges in 3+ triangles")
    once = np.empty(len(key), bool)
    once[order] = np.repeat(counts == 1, counts)
    return e[once]


def side_tags(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Wall tag of each directed boundary edge from its outward normal (west/east/south/north)."""
    d = points[edges[:, 1], :2] - points[edges[:, 0], :2]
    nx, ny = d[:, 1], -d[:, 0]  # outward normal: right of the edge
    tags = np.where(
        np.abs(nx) >= np.abs(ny), np.where(nx < 0, TAG_IDS["west"], TAG_IDS["east"]), np.where(ny < 0, TAG_IDS["south"], TAG_IDS["north"])
    )
    return tags.astype(np.int32)


def wall_faces(edges: np.ndarray, edge_tags: np.ndarray, n_layers: int):
    """Wall triangles under directed boundary edges, as (column, level) pairs.

    Quad (a_k, a_k+1, b_k+1, b_k) is outward in this cyclic order; its diagonal starts at the
    upper node of the lower-numbered column (a_k if a < b, else b_k) — the lattice's
    lowest-index rule for numberings ``column * (levels) + level``.

    Returns
    -------
    cols, levels : ndarray, (2 * n_edges * n_layers, 3) ; tags : ndarray, (2 * n_edges * n_layers,)
    """
    L = n_layers
    a = np.repeat(edges[:, 0], L)
    b = np.repeat(edges[:, 1], L)
    k = np.tile(np.arange(L, dtype=np.int64), len(edges))
    tg = np.repeat(edge_tags, L)
    low = (a < b)[:, None]
    c1 = np.where(low, np.column_stack([a, a, b]), np.column_stack([a, b, b]))
    l1 = np.where(low, np.column_stack([k, k + 1, k + 1]), np.column_stack([k + 1, k + 1, k]))
    c2 = np.where(low, np.column_stack([a, b, b]), np.column_stack([a, b, a]))
    l2 = np.where(low, np.column_stack([k, k + 1, k]), np.column_stack([k + 1, k, k]))
    return np.concatenate([c1, c2]), np.concatenate([l1, l2]), np.concatenate([tg, tg])


def merged_levels(Z: np.ndarray) -> np.ndarray:
    """For columns of levels with elevations ``Z`` (n, levels), non-increasing down each column:
    the first level of the run of equal elevations each level belongs to, (n, levels) — where
    a layer is absent its levels are one node."""
    new = np.ones(Z.shape, bool)
    new[:, 1:] = Z[:, 1:] != Z[:, :-1]
    return np.maximum.accumulate(np.where(new, np.arange(Z.shape[1])[None, :], 0), axis=1)
