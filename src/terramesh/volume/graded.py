"""Graded column lattice (the default): coarsen horizontally with depth.

Needs a structured surface (a grid); the uniform lattice is :mod:`terramesh.volume.uniform`.

Levels. Level 0 is the surface grid. Level l + 1 keeps every other node of level l in each
direction (the last interval takes 3 nodes when the count is odd; a direction with a single
interval is not coarsened), so coarse nodes are a subset of fine ones and every coarse quad
covers a x b fine quads, a, b in {1, 2, 3}.

Interfaces. Interface k has a reference depth d_k and a level; its nodes are the columns
of that level, at ``z = (1 - s_k) z_top + s_k z_ref - d_k`` as in :mod:`terramesh.volume.layering`
(the flattening is spread over the whole block by default, so relief adds the same small
fraction to every layer's thickness), with z_top as seen by the coarsest level the
interface touches (see :func:`_interfaces`). Between two interfaces of the same level: prisms, split
by the lowest-index rule. Between level l and l + 1: a *transition layer* of cells, one per
coarse quad, whose boundary is fixed — the fine triangles on top, the coarse quad's two
triangles below, and on each vertical side the fine nodes of the coarse edge joined to its
two coarse nodes by a fan (the rule depends only on the side's own nodes, so both cells
sharing a side triangulate it alike). Each cell is filled by coning its boundary triangles
to one node at its centre: conforming by construction, positive wherever the cell is
star-shaped from its centre (always for flat interfaces; checked by the validation).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from terramesh._version import __version__
from terramesh.check.geometry import signed_volumes
from terramesh.check.topology import distinct_rows
from terramesh.errors import InputError
from terramesh.records import DEFAULT_MATERIALS, TAG_IDS, TAGS, Lattice, TetMesh, index_dtype, one_material
from terramesh.resources import release_freed_memory
from terramesh.surface.record import Surface
from terramesh.volume.layering import MAX_LAYERS
from terramesh.volume.prisms import boundary_edges, merged_levels, side_tags, split_prisms, wall_faces

log = logging.getLogger(__name__)


def coarse_indices(n: int) -> np.ndarray:
    """Indices of the coarse nodes among ``n`` fine nodes (steps of 2, the last 3 if odd)."""
    m = n - 1
    if m < 2:
        return np.arange(n)
    steps = np.full(m // 2, 2)
    if m % 2:
        steps[-1] = 3
    return np.concatenate([[0], np.cumsum(steps)])


def coarser(xi: np.ndarray, yi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The next level's node indices (into the surface grid) of a level of nodes ``xi`` x ``yi``."""
    return xi[coarse_indices(len(xi))], yi[coarse_indices(len(yi))]


def plan_runs(plan: Plan) -> list:
    """The runs of consecutive interfaces on one level of ``plan``: a list of index arrays
    (prisms inside each run, a transition layer between two)."""
    return np.split(np.arange(len(plan.levels)), np.flatnonzero(np.diff(plan.levels)) + 1)


def structured_triangles(nx: int, ny: int, ac: np.ndarray | None = None) -> np.ndarray:
    """Triangles of an nx x ny node grid (node i * ny + j), two per quad, quad-major order,
    counter-clockwise from above; ``ac`` (nx - 1, ny - 1) picks the a-c diagonal (default
    alternating)."""
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    if ac is None:
        ac = (i + j) % 2 == 0
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1
    acr = np.asarray(ac).ravel()[:, None]
    t1 = np.where(acr, np.column_stack([a, b, c]), np.column_stack([a, b, d]))
    t2 = np.where(acr, np.column_stack([a, c, d]), np.column_stack([b, c, d]))
    return np.stack([t1, t2], axis=1).reshape(-1, 3)


#: Layers of each coarser spacing after its transition, and the default largest spacing as a
#: multiple of the surface spacing h. Chosen for P1 accuracy, not only for shape (measured in
#: bench/bench_fe_accuracy.py): with the spacing growing as fast as depth and no cap, the cells
#: at a given depth are the same whatever h, so refining the DEM stopped improving the solution
#: (Savage's ridge: the P1 crest stress stalled near -6 %); capped at 4 h the whole lattice
#: scales with h and the error falls at rate ~1; two layers per level keep the growth gentle.
LAYERS_PER_LEVEL = 2
MAX_SIZE_FACTOR = 4.0


@dataclass(frozen=True)
class Plan:
    """Vertical plan of a graded lattice.

    depths : (K + 1,) reference depths of the interfaces (m), 0 first
    levels : (K + 1,) grid level of each interface (non-decreasing, steps of 0 or 1)
    xi, yi : list of index arrays into the surface grid, one pair per level
    """

    depths: np.ndarray
    levels: np.ndarray
    xi: list
    yi: list


def make_plan(
    nx: int,
    ny: int,
    spacing: float,
    total: float,
    *,
    surface_layers: int = 2,
    layers_per_level: int = LAYERS_PER_LEVEL,
    max_size: float | None = None,
    fine_depth: float = 0.0,
    z_top: np.ndarray | None = None,
    bends=None,
    adapt_surface: bool = True,
) -> Plan:
    """Interfaces: ``surface_layers`` layers of the surface spacing, then a transition per
    doubling of the spacing (each followed by ``layers_per_level`` layers of that spacing)
    until ``max_size`` (default :data:`MAX_SIZE_FACTOR` x ``spacing``; ``inf`` for none) or
    no further coarsening, then layers of the last spacing to the bottom.

    With ``fine_depth`` (m) no coarsening starts above that depth: layers of the surface
    level, doubling at each, continue down to it, the last one ending on it (the geology's
    pinching layers need it, see :func:`graded_layered_lattice`).

    With the surface's elevations ``z_top`` (nx, ny) (m), a level keeps more layers where its
    interfaces must bend further to reach the next level's coarser shape (see
    :func:`_interfaces`): enough that no layer thins below :data:`MIN_BLEND_THICKNESS` of its
    own thickness, at most :data:`MAX_BLEND_LAYERS`; the surface level too unless
    ``adapt_surface`` is false (the user chose its layers). ``bends``, instead of ``z_top``:
    a function of the level l giving that largest difference between levels l and l + 1 (m)
    — a tiled run's, gathered from its tiles (:func:`level_bend`)."""
    if total <= 0:
        raise InputError(f"expected a positive block depth, found {total}")
    if max_size is None:
        max_size = MAX_SIZE_FACTOR * spacing
    if surface_layers > MAX_LAYERS:
        raise InputError(f"expected at most {MAX_LAYERS:,} surface layers, found {surface_layers:,}")
    xi, yi = [np.arange(nx)], [np.arange(ny)]
    if surface_layers * spacing >= total:
        # A block no deeper than its surface layers: equal layers as close to the spacing as a
        # whole number of them allows, down to the bottom asked for (never past it).
        n = max(1, int(round(total / spacing)))
        return Plan(total * np.arange(n + 1) / n, np.zeros(n + 1, np.int64), xi, yi)
    depths, levels = [0.0], [0]
    t = spacing
    if bends is None and z_top is not None:
        bends = functools.partial(_grid_bend, z_top)
    if bends is not None and adapt_surface:
        surface_layers = max(surface_layers, _blend_layers(bends, xi, yi, t))
    for _ in range(surface_layers):
        depths.append(depths[-1] + t)
        levels.append(0)
    g = spacing
    while depths[-1] < min(fine_depth, total):  # a few growing layers, not a fine zone of spacing-thick ones
        g *= 2.0
        depths.append(min(depths[-1] + g, fine_depth, total))
        levels.append(0)
    t = _coarsen(depths, levels, xi, yi, t, total, max_size, layers_per_level, bends)
    if 0 < total - depths[-1] < 0.5 * t and len(depths) > 1:
        depths[-1] = total  # less than half a layer left: the last layer absorbs it
    tail = _tail_layers(depths[-1], t, total, len(depths))
    depths += tail
    levels += [levels[-1]] * len(tail)
    d = np.array(depths)
    lv = np.array(levels)
    return Plan(d, lv, xi, yi)


def _coarsen(depths: list, levels: list, xi: list, yi: list, t: float, total: float, max_size: float, per_level: int, bends) -> float:
    """Append (in place) the transitions — one per doubling of the spacing while the grid can
    coarsen, ``max_size`` allows and the block is deep enough: a few dozen at most — each
    followed by ``per_level`` layers of its spacing (more where :func:`_blend_layers` asks);
    returns the last layer thickness (m)."""
    while depths[-1] < total:
        cx, cy = coarser(xi[-1], yi[-1])
        can = (len(cx) < len(xi[-1]) or len(cy) < len(yi[-1])) and 2 * t <= max_size
        if not (can and depths[-1] + 2 * t < total):
            break
        t *= 2
        xi.append(cx)
        yi.append(cy)
        depths.append(depths[-1] + t)
        levels.append(levels[-1] + 1)
        n_level = per_level if bends is None else max(per_level, _blend_layers(bends, xi, yi, t))
        for _ in range(n_level):
            if depths[-1] + t < total:
                depths.append(depths[-1] + t)
                levels.append(levels[-1])
    return t


#: Least thickness of a layer of a level's run where its interfaces bend from the level's
#: shape to the next one's, as a fraction of its reference thickness (the plan adds layers
#: to keep it), and the most layers a level is given for that.
MIN_BLEND_THICKNESS = 0.5
MAX_BLEND_LAYERS = 6


def level_lists(nx: int, ny: int, n_levels: int) -> tuple[list, list]:
    """The grid indices of every level's nodes, levels 0 .. n_levels - 1 (fewer where the grid
    stops coarsening): (xi list, yi list)."""
    xi, yi = [np.arange(nx)], [np.arange(ny)]
    while len(xi) < n_levels:
        cx, cy = coarser(xi[-1], yi[-1])
        if len(cx) == len(xi[-1]) and len(cy) == len(yi[-1]):
            break
        xi.append(cx)
        yi.append(cy)
    return xi, yi


def level_bend(z_top: np.ndarray, xi: np.ndarray, yi: np.ndarray, cx: np.ndarray, cy: np.ndarray, at=None) -> float:
    """The largest difference (m) between the terrain as the level of nodes ``xi`` x ``yi``
    sees it and as the next level's nodes ``cx`` x ``cy`` see it (each linear on its level's
    triangles; the coarse triangles are unions of the fine ones, so the difference is linear
    on the fine triangles and its largest value is at the fine level's nodes). ``at``
    ((p0, p1), (q0, q1)): only the nodes xi[p0..p1] x yi[q0..q1] (a tile of a window)."""
    nx, ny = z_top.shape
    fine = z_top[np.ix_(xi, yi)]
    coarse = _Prolongation(cx, cy, nx, ny, xi, yi)(z_top[np.ix_(cx, cy)])
    diff = np.abs(fine - coarse)
    if at is not None:
        (p0, p1), (q0, q1) = at
        diff = diff[p0 : p1 + 1, q0 : q1 + 1]
    return float(diff.max()) if diff.size else 0.0


def _grid_bend(z_top: np.ndarray, level: int) -> float:
    """:func:`level_bend` between ``level`` and the next on the whole grid (0 where it cannot coarsen)."""
    xi, yi = level_lists(*z_top.shape, level + 2)
    if len(xi) < level + 2:
        return 0.0
    return level_bend(z_top, xi[level], yi[level], xi[level + 1], yi[level + 1])


def _blend_layers(bends, xi: list, yi: list, t: float) -> int:
    """Layers (of thickness ``t``, m) the level last in ``xi``/``yi`` needs so that bending its
    interfaces from the terrain as this level sees it to the terrain as the next coarser level
    sees it (the largest difference e = ``bends(level)``, m, spread evenly over them) thins
    none below :data:`MIN_BLEND_THICKNESS`: ceil(e / ((1 - f) t)), at most
    :data:`MAX_BLEND_LAYERS`; 0 where the level cannot coarsen."""
    cx, cy = coarser(xi[-1], yi[-1])
    if len(cx) == len(xi[-1]) and len(cy) == len(yi[-1]):
        return 0
    e = float(bends(len(xi) - 1))
    return min(MAX_BLEND_LAYERS, int(np.ceil(e / ((1.0 - MIN_BLEND_THICKNESS) * t) - 1e-9)))


def _tail_layers(depth: float, t: float, total: float, count: int) -> list:
    """Interface depths below ``depth`` down to ``total``, the last one on it, in equal layers
    as close to ``t`` as a whole number of them allows (so no thin last layer: the layers
    absorb the remainder): counted before they are made (a block thousands of kilometres
    deep is refused, not looped over; ``count`` interfaces come before them)."""
    n = max(1, int(round((total - depth) / t))) if depth < total else 0
    if count + n > MAX_LAYERS:
        raise InputError(
            f"expected a block the graded lattice can layer in at most {MAX_LAYERS:,} layers, found {total:g} m "
            f"below the surface at {t:g} m a layer under the coarsening (~{count + n:,} layers); give a "
            "shallower --depth / --bottom or a larger --max-size"
        )
    if not n:
        return []
    tail = depth + (total - depth) * np.arange(1, n + 1) / n
    tail[-1] = total
    return tail.tolist()


def _fan(top: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Triangles of vertical sides with top nodes ``top`` (s, m + 1) along the side and bottom
    nodes ``b0`` under top[:, 0], ``b1`` under top[:, -1]; counter-clockwise when seen with
    the side's direction to the viewer's right (normal toward the viewer). (s, m + 1, 3)."""
    m = top.shape[1] - 1
    mid = m // 2
    tris = [np.column_stack([b0, b1, top[:, mid]])]
    for i in range(mid):
        tris.append(np.column_stack([b0, top[:, i + 1], top[:, i]]))
    for i in range(mid, m):
        tris.append(np.column_stack([b1, top[:, i + 1], top[:, i]]))
    return np.stack(tris, axis=1)


def _prolong(v: np.ndarray, xi: np.ndarray, yi: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """Piecewise-linear interpolation of ``v`` (len(xi), len(yi)), given at grid indices
    ``xi`` x ``yi``, onto every node of the nx x ny grid, on the triangles of
    :func:`structured_triangles` of the coarse grid (alternating diagonals; index space, the
    grid being uniform in each direction). Linear on each coarse triangle, hence also along
    every coarse edge and diagonal. (One call; :class:`_Prolongation` for many of one level.)"""
    return _Prolongation(xi, yi, nx, ny)(v)


class _Prolongation:
    """:func:`_prolong` from one level's nodes onto the nodes ``at_x`` x ``at_y`` of the grid
    (default every node of an nx x ny grid), its cells, corners and weights worked out once: a
    level's ~20 interfaces share them (that setup was half of each call). Each node is
    evaluated on its own coarse triangle only — the same arithmetic, node for node, as
    evaluating all four triangle formulas and selecting (bit-identical), a quarter of the work;
    and a node's value does not depend on which other nodes are evaluated (so evaluating a
    coarser level's nodes only gives, bit for bit, the full grid's values there)."""

    def __init__(self, xi: np.ndarray, yi: np.ndarray, nx, ny, at_x: np.ndarray | None = None, at_y: np.ndarray | None = None):
        def locate(c, at):
            k = np.clip(np.searchsorted(c, at, side="right") - 1, 0, max(len(c) - 2, 0))
            if len(c) == 1:
                return k, k, np.zeros(len(at))
            return k, k + 1, (at - c[k]) / (c[k + 1] - c[k])

        at_x = np.arange(nx) if at_x is None else np.asarray(at_x)
        at_y = np.arange(ny) if at_y is None else np.asarray(at_y)
        i0, i1, u = locate(xi, at_x)
        j0, j1, w = locate(yi, at_y)
        I0, J0 = np.meshgrid(i0, j0, indexing="ij")
        I1, J1 = np.meshgrid(i1, j1, indexing="ij")
        U, W = np.meshgrid(u, w, indexing="ij")
        m = len(yi)
        corners = (I0 * m + J0, I1 * m + J0, I1 * m + J1, I0 * m + J1)  # a b c d, ccw (flat)
        ac = (I0 + J0) % 2 == 0  # the coarse quad's a-c diagonal, as structured_triangles
        cases = (ac & (U >= W), ac & ~(U >= W), ~ac & (U + W <= 1), ~ac & ~(U + W <= 1))
        self.shape = (len(at_x), len(at_y))
        self.parts = []
        for case in cases:
            sel = np.flatnonzero(case)
            self.parts.append((sel, *(c.ravel()[sel] for c in corners), U.ravel()[sel], W.ravel()[sel]))

    def __call__(self, v: np.ndarray) -> np.ndarray:
        f = np.ravel(v)
        out = np.empty(self.shape[0] * self.shape[1])
        for case, (sel, a, b, c, d, U, W) in enumerate(self.parts):
            za, zb, zc, zd = f[a], f[b], f[c], f[d]
            if case == 0:  # triangle abc of an a-c quad
                out[sel] = za + U * (zb - za) + W * (zc - zb)
            elif case == 1:  # triangle acd of an a-c quad
                out[sel] = za + W * (zd - za) + U * (zc - zd)
            elif case == 2:  # triangle abd of a b-d quad
                out[sel] = za + U * (zb - za) + W * (zd - za)
            else:  # triangle bcd of a b-d quad
                out[sel] = zc + (1 - U) * (zd - zc) + (1 - W) * (zb - zc)
        return out.reshape(self.shape)


#: Least thickness of a layer, as a fraction of its reference thickness d_k - d_{k-1}.
MIN_THICKNESS = 0.3


def _star_min(B: np.ndarray, xi: np.ndarray, yi: np.ndarray) -> np.ndarray:
    """Minimum of ``B`` (nx, ny) over the star of each coarse node (xi[a], yi[b]): the fine
    nodes of the closed coarse quads around it. (len(xi), len(yi))."""

    def along(A, c, axis):
        if len(c) == 1:
            return A.min(axis=axis, keepdims=True)
        seg = np.minimum.reduceat(A, c[:-1], axis=axis)  # [c_a, c_{a+1}) ...
        seg = np.minimum(seg, np.take(A, c[1:], axis=axis))  # ... closed
        first = np.take(seg, [0], axis=axis)
        last = np.take(seg, [-1], axis=axis)
        lo = np.concatenate([first, seg], axis=axis)  # interval before each node (or after)
        hi = np.concatenate([seg, last], axis=axis)
        return np.minimum(lo, hi)

    return along(along(B, xi, 0), yi, 1)


def _interfaces(z_top: np.ndarray, plan: Plan, s: np.ndarray, z_ref: float) -> list:
    """Elevation of every interface at the nodes of its own level (m): a list of K + 1 arrays,
    interface k's (len(plan.xi[l]), len(plan.yi[l])) for its level l = ``plan.levels[k]``
    (:func:`on_grid` gives them on every surface node).

    Interface k is defined at the nodes of the coarsest level it touches (the level of the
    layer below it) by the terrain-following rule of :mod:`terramesh.volume.layering`, and
    interpolated linearly on that level's triangles in between. A transition cell then has a
    top made of two planes, those of its coarse quad's two triangles (straight top edges, so
    planar fanned sides), whatever the fine relief: it is the union of two convex prisms
    sharing the diagonal's vertical face, star-shaped from any point of that face however
    steep the terrain (exactly so where the fine triangles refine the coarse ones, as the
    alternating structured levels do; the DEM surface's best-fit diagonals need not).

    Layers never cross: where the rule would bring interface k closer than ``MIN_THICKNESS``
    of its reference thickness to interface k - 1, its coarse node values are lowered to the
    minimum of that bound over the node's star, so the linear interpolant stays under the
    bound everywhere and stays linear. The surface is the DEM; the flat bottom is never
    lowered (every bound stays above z_ref - d_K).

    Each interface is computed on its level's nodes only — the deep interfaces, most of them,
    on a sixteenth of the grid's nodes at the default plan — and the star's minimum is taken
    over the nodes the interface above is given at (its interpolant's minimum over the star
    is at one of them). Its values there are those of its interpolant onto the whole grid,
    bit for bit. A value at a node depends on the interface above within one star, so an
    interface's reach across the grid is bounded by the stars above it (the tiled runs' halo,
    :func:`interface_reach`)."""
    d, lv = plan.depths, plan.levels
    below = np.append(lv[1:], lv[-1])  # level of the layer under each interface
    w = _blend_weights(lv, len(plan.xi))
    nx, ny = z_top.shape
    onto = {}  # (from level, to level) -> its prolongation (the setup, once per pair)

    def prolong(src: int, dst: int) -> _Prolongation:
        if (src, dst) not in onto:
            onto[src, dst] = _Prolongation(plan.xi[src], plan.yi[src], nx, ny, plan.xi[dst], plan.yi[dst])
        return onto[src, dst]

    shapes = {}  # level -> the next level's terrain at its nodes (only the levels a blend needs)
    Z = [z_top]
    for k in range(1, len(d)):  # a loop over the interfaces, each vectorised over its level's nodes
        lb = int(below[k])
        xi, yi = plan.xi[lb], plan.yi[lb]
        bound = Z[k - 1] - MIN_THICKNESS * (d[k] - d[k - 1])  # (at interface k - 1's level's nodes)
        shape = z_top[np.ix_(xi, yi)]
        if 0 < w[k] < 1:
            nxt = int(lv[k]) + 1
            if lb not in shapes:
                shapes[lb] = prolong(nxt, lb)(z_top[np.ix_(plan.xi[nxt], plan.yi[nxt])])
            shape = (1.0 - w[k]) * shape + w[k] * shapes[lb]
        v = shape * (1.0 - s[k]) + (s[k] * z_ref - d[k])
        if lb == 0:
            Z.append(np.minimum(v, bound))
        else:
            up = int(lv[k - 1])
            star = _star_min(bound, np.searchsorted(plan.xi[up], xi), np.searchsorted(plan.yi[up], yi))
            Z.append(prolong(lb, int(lv[k]))(np.minimum(v, star)))
    return Z


def on_grid(Z: list, plan: Plan, shape: tuple) -> np.ndarray:
    """Interfaces given at their levels' nodes (:func:`_interfaces`) on every node of the
    ``shape`` (nx, ny) surface grid, each linear on its level's triangles: (K + 1, nx, ny)."""
    nx, ny = shape
    out = np.empty((len(Z), nx, ny))
    for k, z in enumerate(Z):
        lv = int(plan.levels[k])
        out[k] = z if lv == 0 else _prolong(z, plan.xi[lv], plan.yi[lv], nx, ny)
    return out


def at_levels(Zfull: np.ndarray, plan: Plan) -> list:
    """Interfaces given on every surface node (K + 1, nx, ny) at their own levels' nodes only."""
    return [Zfull[k][np.ix_(plan.xi[lv], plan.yi[lv])] for k, lv in enumerate(plan.levels.tolist())]


def interface_reach(plan: Plan) -> int:
    """How far (fine grid intervals) a change of the terrain can move the interfaces of
    ``plan``: each interface on a level l >= 1 takes a minimum over a star of the one above
    (up to 3 x 2^(l - 1) intervals each way) and a blend the next level's interpolated terrain
    (within one of its cells). A tile's interfaces computed on a window this much wider than
    the tile are the whole grid's on the tile (tiled runs)."""
    lv = plan.levels
    below = np.append(lv[1:], lv[-1])
    star = [3 * 2 ** (int(b) - 1) if b > 0 else 0 for b in below[1:]]
    return int(sum(star) + 3 * 2 ** int(lv.max()) + 2)


def _blend_weights(levels: np.ndarray, n_levels: int) -> np.ndarray:
    """For each interface, how far (0..1) its shape has gone from its level's terrain to the
    next level's: 0 at the first interface of a level's run, 1 at its last (the top of the
    transition, which must be linear on the coarse triangles), linear in between; 0 on the
    last level. (K + 1,)."""
    k = np.arange(len(levels))
    first = np.searchsorted(levels, levels, side="left")
    last = np.searchsorted(levels, levels, side="right") - 1
    w = np.where(last > first, (k - first) / np.maximum(last - first, 1), 0.0)
    return np.where(levels + 1 < n_levels, w, 0.0)


def _plane_z(P: np.ndarray, tri: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Elevation at ``xy`` (k, 2) of the planes of triangles ``tri`` (k, 3)."""
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    n = np.cross(b - a, c - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        return a[:, 2] - (n[:, 0] * (xy[:, 0] - a[:, 0]) + n[:, 1] * (xy[:, 1] - a[:, 1])) / n[:, 2]


def _feasible_z(P, top_f, top_owner, bot_f, bot_owner, cxy, n_cells):
    """Per cell: (max over bottom planes, min over top planes) at the cell centre's xy."""
    hi = np.full(n_cells, np.inf)
    lo = np.full(n_cells, -np.inf)
    np.minimum.at(hi, top_owner, _plane_z(P, top_f, cxy[top_owner]))
    np.maximum.at(lo, bot_owner, _plane_z(P, bot_f, cxy[bot_owner]))
    return lo, hi


@dataclass(frozen=True)
class Level:
    """One run of consecutive interfaces on one grid level, as numbered in the lattice.

    level : grid level; base : id of its first node; n : interfaces in the run; xi, yi :
    surface-grid indices of its columns; tri : (m, 3) its triangles (column ids); cols :
    surface node of each column. Node (i, j, k) — column (i, j), k-th interface of the
    run — is ``base + (i * len(yi) + j) * n + k``.
    """

    level: int
    base: int
    n: int
    xi: np.ndarray
    yi: np.ndarray
    tri: np.ndarray
    cols: np.ndarray

    def node(self, i, j, k):
        return self.base + (i * len(self.yi) + j) * self.n + k


def _level_prisms(lev: Level, xy: np.ndarray, top: bool, bottom: bool, idt=np.int64):
    """The tets of a run's first layer of prisms (split by the lowest-index rule; layer q's are
    these + q, see :func:`_fill_prisms`), its wall faces and, if it holds the first or last
    interface, its top or bottom faces: (layer-0 tets in ``idt``, [faces], [tags])."""
    n_r, tri, base = lev.n, lev.tri, lev.base
    layer0, faces, tags = np.zeros((0, 4), idt), [], []
    if n_r > 1:
        b = tri * n_r + base
        layer0 = split_prisms(np.concatenate([b + 1, b], axis=1)).astype(idt)
        edges = boundary_edges(tri, len(lev.cols))
        wc, wl, wt = wall_faces(edges, side_tags(xy, edges), n_r - 1)  # same rule as the shell
        faces.append(wc * n_r + wl + base)
        tags.append(wt)
    if top:
        faces.append(tri * n_r + base)
        tags.append(np.full(len(tri), TAG_IDS["top"], np.int32))
    if bottom:
        faces.append((tri * n_r + base + n_r - 1)[:, ::-1])
        tags.append(np.full(len(tri), TAG_IDS["bottom"], np.int32))
    return layer0, faces, tags


def _fill_prisms(out: np.ndarray, layer0: np.ndarray, n_layers: int) -> None:
    """Write a run's ``n_layers`` layers of prism tets into ``out`` (n_layers len(layer0), 4),
    layer-major: layer q is ``layer0 + q`` (ids of one column are consecutive). In place: the
    bulk of the lattice is made once, in its final index type."""
    view = out.reshape(n_layers, len(layer0), 4)
    np.add(layer0[None, :, :], np.arange(n_layers, dtype=out.dtype)[:, None, None], out=view)


def _transition_sides(f: Level, c: Level, fx, fy, horizontal: bool):
    """The vertical sides of a transition layer along x (``horizontal``) or y, fanned from
    their two coarse nodes, built facing -y (along x) or -x (along y): yields per span
    ``(faces (k, 3), first coarse index across, last index, I, J, k per side)``."""
    ncx, ncy = len(c.xi), len(c.yi)
    if horizontal:
        I, J = np.meshgrid(np.arange(ncx - 1), np.arange(ncy), indexing="ij")
        span = fx[I + 1] - fx[I]
    else:
        I, J = np.meshgrid(np.arange(ncx), np.arange(ncy - 1), indexing="ij")
        span = fy[J + 1] - fy[J]
    I, J, span = I.ravel(), J.ravel(), span.ravel()
    for m in np.unique(span):
        sel = span == m
        Is, Js = I[sel], J[sel]
        steps = np.arange(m + 1)
        if horizontal:
            top = f.node(fx[Is][:, None] + steps[None, :], fy[Js][:, None], f.n - 1)
            b0, b1 = c.node(Is, Js, 0), c.node(Is + 1, Js, 0)
        else:
            top = f.node(fx[Is][:, None], fy[Js][:, None] + steps[None, :], f.n - 1)
            b0, b1 = c.node(Is, Js, 0), c.node(Is, Js + 1, 0)
        tri = _fan(top, b0, b1)  # (s, m + 1, 3)
        if not horizontal:
            tri = tri[:, :, ::-1]  # along +y the construction faces +x: flip to -x
        yield tri.reshape(-1, 3), Is, Js, tri.shape[1]


def _transition_cells(f: Level, c: Level, P: np.ndarray, base: int):
    """The transition layer between the last interface of run ``f`` and the first of the
    coarser run ``c``: one cell per coarse quad, its boundary fixed (fine triangles on top,
    the coarse quad's two triangles below, fanned sides), filled by :func:`_template_tets`,
    or where that is not positive coned to a centre node (:func:`_coned_cells`).

    Returns (centres (k, 3) of the coned cells, tets (m, 4), wall faces [..], wall tags [..]);
    the centre nodes are numbered from ``base`` (the lattice's points ``P`` so far precede
    them)."""
    nfy = len(f.yi)
    ncx, ncy = len(c.xi), len(c.yi)
    fx, fy = np.searchsorted(f.xi, c.xi), np.searchsorted(f.yi, c.yi)
    n_cells = (ncx - 1) * (ncy - 1)

    def cell(I, J):
        return I * (ncy - 1) + J

    own_f, own_t = [], []  # (faces oriented outward for the owner cell), owner cells
    faces, tags = [], []
    # Top: the fine triangles; the owner is the coarse quad holding their fine quad.
    q = np.arange(len(f.tri)) // 2
    qi, qj = q // (nfy - 1), q % (nfy - 1)
    ci = np.searchsorted(fx, qi, side="right") - 1
    cj = np.searchsorted(fy, qj, side="right") - 1
    own_f.append(f.tri * f.n + f.base + f.n - 1)
    own_t.append(cell(ci, cj))
    # Bottom: the coarse triangles, reversed (outward down).
    own_f.append((c.tri * c.n + c.base)[:, ::-1])
    own_t.append(np.arange(len(c.tri)) // 2)
    for horizontal in (True, False):
        last = (ncy - 1) if horizontal else (ncx - 1)
        lo_tag, hi_tag = ("south", "north") if horizontal else ("west", "east")
        for flat, Is, Js, k in _transition_sides(f, c, fx, fy, horizontal):
            first = Js if horizontal else Is
            # The cell on the positive side has this side as its south/west face (outward
            # as built); the cell on the negative side sees it reversed.
            pos = np.repeat(first < last, k)
            neg = np.repeat(first > 0, k)
            owner_pos = np.repeat(cell(Is, Js), k)
            owner_neg = np.repeat(cell(Is, Js - 1) if horizontal else cell(Is - 1, Js), k)
            own_f += [flat[pos], flat[neg][:, ::-1]]
            own_t += [owner_pos[pos], owner_neg[neg]]
            wall_lo = np.repeat(first == 0, k)
            wall_hi = np.repeat(first == last, k)
            faces += [flat[wall_lo], flat[wall_hi][:, ::-1]]
            tags += [np.full(int(wall_lo.sum()), TAG_IDS[lo_tag], np.int32), np.full(int(wall_hi.sum()), TAG_IDS[hi_tag], np.int32)]
    tets, owner = _template_tets(f, c, fx, fy, own_f[0], own_t[0], own_f[1], own_t[1])
    # A cell whose template is not positive (steep relief over a thin layer) is coned to a
    # centre node instead: same boundary, so the choice is per cell and conforming.
    vol = signed_volumes(P, tets)
    low = np.full(n_cells, np.inf)
    np.minimum.at(low, owner, vol)
    bad = low <= 1e-9 * _cell_scale(f, c, fx, fy, P)
    centre, coned = _coned_cells(f, c, fx, fy, P, own_f, own_t, np.flatnonzero(bad), base)
    if not len(coned):  # (no cell coned: the template's tets as they are, no copy)
        return centre, tets, faces, tags
    keep = ~bad[owner]
    return centre, np.concatenate([tets[keep], coned]), faces, tags


def _cell_scale(f: Level, c: Level, fx, fy, P: np.ndarray) -> np.ndarray:
    """A volume scale of each transition cell (m³): the plan area of its coarse quad times the
    z-extent of its eight corners. A cell's own (not the layer's), so whether a cell is coned
    depends on that cell alone — as it must for a tile to decide it as the whole block does."""
    ncy = len(c.yi)
    n_cells = (len(c.xi) - 1) * (ncy - 1)
    Ic, Jc = np.divmod(np.arange(n_cells), ncy - 1)
    top = f.n - 1
    corner_ids = [f.node(fx[Ic + di], fy[Jc + dj], top) for di in (0, 1) for dj in (0, 1)]
    corner_ids += [c.node(Ic + di, Jc + dj, 0) for di in (0, 1) for dj in (0, 1)]
    z = np.stack([np.take(P[:, 2], ids) for ids in corner_ids])
    a, b = corner_ids[0], corner_ids[3]  # (the quad's south-west and north-east top corners)
    area = np.abs(np.take(P[:, 0], b) - np.take(P[:, 0], a)) * np.abs(np.take(P[:, 1], b) - np.take(P[:, 1], a))
    return area * np.ptp(z, axis=0)


def _template_tets(f: Level, c: Level, fx, fy, top_f, top_o, bot_f, bot_o):
    """The transition cells' tets without an interior node (every node on the two
    interfaces, so a field linear in depth between them stays in the P1 space; an interior
    node's hat sees the body force but not the layer's constant stress). For a coarse quad of
    a x b fine quads, with the split (mx, my) = (a // 2, b // 2) of its sides' fans:

    - each fine top triangle is coned to the bottom corner of its quarter (quads left of mx
      to the west corners, below my to the south ones): 2 a b tets;
    - along the top lines x = mx and y = my, each fine edge with the two bottom corners on
      its quarters' sides: a + b tets, ending on the sides' middle fan triangles;
    - the bottom quad's two triangles coned to the top node (mx, my): 2 tets.

    Returns (tets (k, 4), owner cell (k,))."""
    ncx, ncy = len(c.xi), len(c.yi)
    top = f.n - 1
    sx, sy = np.diff(fx), np.diff(fy)
    mx, my = sx // 2, sy // 2
    nfy = len(f.yi)
    # 1. Top triangles to their quarter's corner.
    q = np.arange(len(f.tri)) // 2
    ci, cj = top_o // (ncy - 1), top_o % (ncy - 1)
    di = (q // (nfy - 1) - fx[ci] >= mx[ci]).astype(np.int64)
    dj = (q % (nfy - 1) - fy[cj] >= my[cj]).astype(np.int64)
    tets = [np.column_stack([top_f[:, 0], top_f[:, 2], top_f[:, 1], c.node(ci + di, cj + dj, 0)])]
    owner = [top_o]
    I, J = np.meshgrid(np.arange(ncx - 1), np.arange(ncy - 1), indexing="ij")
    I, J = I.ravel(), J.ravel()
    cells = np.arange(len(I))
    xm, ym = fx[I] + mx[I], fy[J] + my[J]
    # 2. The edges of the lines x = mx (along y) and y = my (along x), cell groups by span.
    for span in np.unique(sy):
        g = sy[J] == span
        for j in range(int(span)):
            d = int(j >= span // 2)
            t0, t1 = f.node(xm[g], fy[J[g]] + j, top), f.node(xm[g], fy[J[g]] + j + 1, top)
            tets.append(np.column_stack([c.node(I[g], J[g] + d, 0), c.node(I[g] + 1, J[g] + d, 0), t1, t0]))
            owner.append(cells[g])
    for span in np.unique(sx):
        g = sx[I] == span
        for i in range(int(span)):
            d = int(i >= span // 2)
            t0, t1 = f.node(fx[I[g]] + i, ym[g], top), f.node(fx[I[g]] + i + 1, ym[g], top)
            tets.append(np.column_stack([c.node(I[g] + d, J[g], 0), c.node(I[g] + d, J[g] + 1, 0), t0, t1]))
            owner.append(cells[g])
    # 3. The bottom triangles (outward: down) to the top node (mx, my).
    tets.append(np.column_stack([bot_f[:, 0], bot_f[:, 2], bot_f[:, 1], f.node(xm[bot_o], ym[bot_o], top)]))
    owner.append(bot_o)
    return np.concatenate(tets), np.concatenate(owner)


def _coned_cells(f: Level, c: Level, fx, fy, P, own_f, own_t, which: np.ndarray, base: int):
    """Cells ``which`` coned from a centre node (numbered from ``base``): every boundary
    triangle (``own_f``, outward, with owner cells ``own_t``) to it. The centre: the coarse
    quad's centre in plan, in height the middle of the interval from which it sees every top
    triangle from below and every bottom triangle from above (star-shaped: positive).
    Returns (centres (len(which), 3), tets (k, 4))."""
    if not len(which):  # (the usual case: no face list to gather)
        return np.zeros((0, 3)), np.zeros((0, 4), np.int64)
    ncy = len(c.yi)
    n_cells = (len(c.xi) - 1) * (ncy - 1)
    Ic, Jc = which // (ncy - 1), which % (ncy - 1)
    top = f.n - 1
    corners = np.column_stack(
        [
            f.node(fx[Ic], fy[Jc], top),
            f.node(fx[Ic + 1], fy[Jc], top),
            f.node(fx[Ic + 1], fy[Jc + 1], top),
            f.node(fx[Ic], fy[Jc + 1], top),
            c.node(Ic, Jc, 0),
            c.node(Ic + 1, Jc, 0),
            c.node(Ic + 1, Jc + 1, 0),
            c.node(Ic, Jc + 1, 0),
        ]
    )
    centre = P[corners].mean(axis=1).reshape(-1, 3)
    slot = np.full(n_cells, -1, np.int64)
    slot[which] = np.arange(len(which))
    F = np.concatenate(own_f)
    O = slot[np.concatenate(own_t)]
    sel = O >= 0
    F, O = F[sel], O[sel]
    n_top, n_bot = len(own_f[0]), len(own_f[1])
    st, sb = sel[:n_top], sel[n_top : n_top + n_bot]
    lo_z, hi_z = _feasible_z(P, own_f[0][st], slot[own_t[0][st]], own_f[1][sb], slot[own_t[1][sb]], centre[:, :2], len(which))
    ok = lo_z < hi_z
    centre[ok, 2] = 0.5 * (lo_z[ok] + hi_z[ok])
    # Outward face (a, b, c) and an inside point e: (a, c, b, e) is positive.
    return centre, np.column_stack([F[:, 0], F[:, 2], F[:, 1], base + O])


def _cell_counts(centres: list) -> dict:
    """``transition_cells`` and ``coned_cells`` (the fallbacks) per transition, for the lattice info."""
    return {"transition_cells": [n for n, _ in centres], "coned_cells": [k for _, k in centres]}


def _graded_parts(surface: Surface, plan: Plan, Zlev: list, with_layer: bool = False):
    """The graded lattice's pieces for interface elevations ``Zlev`` (each at its own level's
    nodes, as :func:`_interfaces` gives them): points,
    tets (in the index type of an upper bound of the nodes: the bulk is never int64 when the
    ids fit 32 bits) with, if ``with_layer``, the plan layer of each (else None), faces and
    tags, the runs (``Level`` records) and the transition cells per transition."""
    nx, ny = surface.grid_shape
    d, lv = plan.depths, plan.levels
    runs = plan_runs(plan)
    sizes = [len(plan.xi[int(lv[ks[0]])]) * len(plan.yi[int(lv[ks[0]])]) for ks in runs]
    idt = index_dtype(sum(n * len(ks) for n, ks in zip(sizes, runs, strict=True)) + sum(sizes[1:]))  # (+ centres at most)
    pts, tets, layer, faces, tags, levels = [], [], [], [], [], []
    base = 0
    for ks in runs:
        level = int(lv[ks[0]])
        xi, yi = plan.xi[level], plan.yi[level]
        cols = (xi[:, None] * ny + yi[None, :]).ravel()  # surface node of each level column
        n_r = len(ks)
        Z = np.stack([Zlev[k] for k in ks]).reshape(n_r, -1).T  # (columns, interfaces)
        xy = surface.points[cols, :2]
        P = np.empty((len(cols) * n_r, 3))
        P[:, :2] = np.repeat(xy, n_r, axis=0)
        P[:, 2] = Z.ravel()
        pts.append(P)
        # (in the ids' own type: idt bounds every node id of the lattice, so no product below overflows)
        tri = (surface.triangles if level == 0 else structured_triangles(len(xi), len(yi))).astype(idt)
        lev = Level(level, base, n_r, xi, yi, tri, cols)
        levels.append(lev)
        layer0, f, g = _level_prisms(lev, xy, top=ks[0] == 0, bottom=ks[-1] == len(d) - 1, idt=idt)
        tets.append((layer0, max(n_r - 1, 0)))
        if with_layer:
            layer.append(ks[0] + np.repeat(np.arange(max(n_r - 1, 0)), 3 * len(tri)))  # prisms are layer-major
        faces += f
        tags += g
        base += len(P)
    centres = []
    del P, Z, xy  # (the last run's pieces: the lattice's peak is the tets' allocation below)
    pts = [np.concatenate(pts)]  # (the levels' nodes once: the transitions read them, not the centres)
    for r, (fine, coarse) in enumerate(zip(levels[:-1], levels[1:], strict=True)):
        centre, t, f, g = _transition_cells(fine, coarse, pts[0], base)
        pts.append(centre)
        base += len(centre)
        tets.append((t.astype(idt, copy=False), 1))
        if with_layer:
            layer.append(np.full(len(t), runs[r][-1]))  # the transition layer under the run's last interface
        faces += f
        tags += g
        centres.append(((len(coarse.xi) - 1) * (len(coarse.yi) - 1), len(centre)))
    layer = np.concatenate(layer) if with_layer else None
    t = f = g = None
    points = pts[0] if all(len(p) == 0 for p in pts[1:]) else np.concatenate(pts)
    del pts  # (before the bulk of the tets is made: the peak is the points once, not twice)
    release_freed_memory()  # (the runs' and transitions' temporaries, before the bulk)
    return points, _assemble(tets, idt), layer, faces, tags, levels, runs, centres


def _assemble(pieces: list, idt) -> np.ndarray:
    """The lattice's tets (m, 4) ``idt`` from ``pieces`` [(layer-0 tets, layers)], emptying the
    list: the prisms' layers written in place, the transitions copied, each piece let go (and
    the heap trimmed: glibc keeps freed blocks under its 32 MB mmap threshold resident) once
    copied, while the result's pages are touched as it fills — 47 of the 386 MB at 513²."""
    T = np.empty((sum(len(t) * n for t, n in pieces), 4), idt)
    at = 0
    pieces.reverse()
    while pieces:
        t, n = pieces.pop()
        _fill_prisms(T[at : at + len(t) * n], t, n)
        at += len(t) * n
        del t
        release_freed_memory()
    return T


def interfaces(z_top: np.ndarray, plan: Plan, *, z_ref: float, flatten_depth: float) -> list:
    """Every interface of ``plan`` under the terrain ``z_top`` (nx, ny) (m), each at its own
    level's nodes (see :func:`_interfaces`), for the layering's reference elevation and
    flattening depth (m)."""
    s = np.minimum(plan.depths / flatten_depth, 1.0)
    s[-1] = 1.0
    return _interfaces(z_top, plan, s, z_ref)


def graded_lattice(
    surface: Surface, plan: Plan, *, z_ref: float, flatten_depth: float, materials: dict | None = None, levels: list | None = None
) -> TetMesh:
    """Build the graded lattice of ``plan`` under a structured ``surface``.

    Parameters
    ----------
    surface : Surface
        Structured (``grid_shape`` set): level 0 of the plan.
    plan : Plan
        From :func:`make_plan`.
    z_ref, flatten_depth : float
        The layering's reference elevation and flattening depth (m).
    materials : dict[int, str], optional
        Material names (the block is material 1).
    levels : list of ndarray, optional
        The interfaces' elevations at their levels' nodes when already known (a tile's, cut
        from those of a wider window: :func:`interfaces`).
    """
    if surface.grid_shape is None:
        raise InputError("expected a structured surface (from a grid) for the graded lattice")
    nx, ny = surface.grid_shape
    d, lv = plan.depths, plan.levels
    if levels is None:
        levels = interfaces(surface.points[:, 2].reshape(nx, ny), plan, z_ref=z_ref, flatten_depth=flatten_depth)
    points, tets, _, faces, tags, _, _, centres = _graded_parts(surface, plan, levels)
    idt = index_dtype(len(points))
    T = tets.astype(idt, copy=False)
    info = {"depths": d.tolist(), "levels": lv.tolist(), "z_ref": z_ref, "flatten_depth": flatten_depth, **_cell_counts(centres)}
    lattice = Lattice("graded", info)
    mesh = TetMesh(
        points,
        T,
        one_material(len(T)),
        np.concatenate(faces).astype(idt),
        np.concatenate(tags),
        dict(TAGS),
        dict(materials or DEFAULT_MATERIALS),
        crs=surface.crs,
        lattice=lattice,
        meta={"terramesh_version": __version__},
    )
    log.info("graded lattice: %d nodes, %d tets, %d levels", mesh.n_points, mesh.n_tets, int(lv.max()) + 1)
    return mesh


# --------------------------------------------------------------------------------------------
# With a geological model: horizons as interfaces of the plan.


def plan_with_horizons(plan: Plan, depths: np.ndarray) -> tuple[Plan, np.ndarray]:
    """The plan with an interface for each horizon (mean depths ``depths`` below the surface,
    increasing): snapped to the nearest interface of a run when it is within 30 % of a layer
    of it, else inserted into the layer holding it — on that layer's level, or, inside a
    transition layer, snapped to the transition's top or bottom. Returns (plan, interface
    index of each horizon)."""
    d, lv = list(plan.depths), list(plan.levels)
    used: list[int] = []
    for D in np.asarray(depths, float).tolist():
        K = len(d) - 1
        D = min(max(D, 1e-6 * d[-1]), d[-1] * (1 - 1e-9))
        k = int(np.searchsorted(d, D))  # d[k - 1] < D <= d[k]
        lo, hi = k - 1, min(k, K)
        cands = [i for i in (lo, hi) if 0 < i < K and i not in used and (not used or i > used[-1])]
        near = min(cands, key=lambda i: abs(d[i] - D)) if cands else None
        transition = lv[hi] != lv[lo]
        if near is not None and (transition or abs(d[near] - D) <= 0.3 * (d[hi] - d[lo])):
            used.append(near)
            continue
        if used and k <= used[-1]:
            # (a horizon no deeper on average than the interface the last one snapped to — two
            # horizons close in depth — goes right under that interface: inserted above it, the
            # horizons' interfaces came out of order and the exact volume of the layer between
            # them went to the layer above)
            k, D = used[-1] + 1, max(D, d[used[-1]])
            lo, transition = k - 1, False
        if transition:
            raise InputError(
                f"expected room for a horizon at {D:.0f} m depth in the graded plan, found both interfaces of "
                "the coarsening transition there taken; use --lattice uniform"
            )
        d.insert(k, D)
        lv.insert(k, lv[lo])
        used = [u + 1 if u >= k else u for u in used]
        used.append(k)
    return Plan(np.array(d), np.array(lv), plan.xi, plan.yi), np.array(used, np.int64)


def _layered_interfaces(z_top: np.ndarray, plan: Plan, hk: np.ndarray, bases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elevations (K + 1, nx, ny) of the interfaces: the horizons' on their interfaces, the
    others blended linearly in reference depth between the anchors (topography, horizons,
    flat bottom) around them; each evaluated at the nodes of the coarsest level it touches and
    linear on that level's triangles (as :func:`_interfaces`), then kept from crossing the one
    above. Returns (Z, clipped: (K + 1,) where that keeping changed an interface)."""
    nx, ny = z_top.shape
    d, lv = plan.depths, plan.levels
    K = len(d) - 1
    below = np.append(lv[1:], lv[-1])
    anchors = [0, *hk.tolist(), K]
    values = [z_top, *bases[:-1], bases[-1]]
    Z = np.empty((K + 1, nx, ny))
    onto = {}  # level -> its prolongation onto the grid (the setup, once per level)
    clipped = np.zeros(K + 1, bool)
    Z[0] = z_top
    for k in range(1, K + 1):
        a = int(np.searchsorted(anchors, k, side="right")) - 1
        if anchors[a] == k:
            v = values[a]
        else:
            t = (d[k] - d[anchors[a]]) / (d[anchors[a + 1]] - d[anchors[a]])
            v = values[a] + t * (values[a + 1] - values[a])
        if below[k] > 0:
            xi, yi = plan.xi[below[k]], plan.yi[below[k]]
            if below[k] not in onto:
                onto[below[k]] = _Prolongation(xi, yi, nx, ny)
            v = onto[below[k]](v[np.ix_(xi, yi)])
        Z[k] = np.minimum(v, Z[k - 1])
        clipped[k] = bool(np.any(Z[k] < v))
    return Z, clipped


def graded_layered_lattice(surface: Surface, plan_for, bases: np.ndarray, names: tuple) -> tuple[TetMesh, dict]:
    """The graded lattice of a layered model under a structured surface.

    ``plan_for(fine_depth)`` makes the plan (:func:`make_plan` with no coarsening above
    ``fine_depth`` m). Each horizon is an interface of the plan (:func:`plan_with_horizons`),
    represented at the nodes of the coarsest level it touches and linear between them — its
    vertical misfit against the given horizon is measured and returned. Coarsening transitions
    stay inside one layer: none above the interface of the deepest base of a layer that pinches
    out (at its mean depth in the plan: the interfaces under it follow it, blended toward the
    next horizon), and a transition that still meets a layer boundary — its top crossed by the
    rough horizon above — moves one layer down (a few tries; then no coarsening at all, said
    in a warning: more tets, never a refusal).
    Where a layer is absent its levels merge in each column (no flat tets), as in the uniform
    layered lattice.

    Returns (mesh, info) with ``info['misfit_m']`` {layer: max |represented - given| (m)} and
    ``info['volumes']`` {material id: exact volume between its represented surfaces (m³)}.
    """
    from terramesh.volume.layered import HORIZON_TAG_BASE

    if surface.grid_shape is None:
        raise InputError("expected a structured surface (from a grid) for the graded lattice")
    nx, ny = surface.grid_shape
    z_top = surface.points[:, 2].reshape(nx, ny)
    B = bases.reshape(len(bases), nx, ny)
    mean_depth = np.maximum.accumulate([float(np.mean(z_top - b)) for b in B[:-1]]) if len(B) > 1 else np.zeros(0)
    tops = np.concatenate([z_top[None], B[:-1]])
    pinching = [k for k in range(len(B) - 1) if np.any(tops[k] - B[k] <= 0)]
    fine = max((float(mean_depth[k]) for k in pinching), default=0.0)
    if fine > 0:
        log.warning(
            "graded lattice: no coarsening above %.0f m, the mean depth of the deepest base of a layer that "
            "pinches out (coarsening transitions need a layer present everywhere)",
            fine,
        )
    for attempt in range(8):
        plan, hk = plan_with_horizons(plan_for(fine), mean_depth)
        Zfull, clipped = _layered_interfaces(z_top, plan, hk, B)
        mat_of_layer = 1 + np.searchsorted(hk, np.arange(len(plan.depths) - 1), side="right")
        try:
            _check_transitions(plan, Zfull, clipped, mat_of_layer, names)
            break
        except TransitionError as exc:  # coarsen below the layer boundary it met ...
            bottom = float(plan.depths[-1])
            if fine >= bottom:
                raise  # (a plan without transitions has none to fail: cannot happen)
            if exc.depth < bottom and attempt < 6:
                fine = exc.depth
            else:  # ... or, with no room left for it, not at all (more tets, never a refusal)
                log.warning("graded lattice: no room for a coarsening between the layers (%s): none made", exc)
                fine = bottom
    lv = plan.levels
    points, tets, layer, faces, tags, levels, runs, centres = _graded_parts(surface, plan, at_levels(Zfull, plan), with_layer=True)
    node, used = _merged_columns(points, levels)

    def mapped(a):
        a = node[np.asarray(a, np.int64)]
        ok = distinct_rows(a)
        return a[ok], ok

    T, ok = mapped(tets)
    M = mat_of_layer[layer[ok]].astype(np.int32)
    F, fok = mapped(np.concatenate(faces))
    G = np.concatenate(tags)[fok]
    hf, hm = _graded_horizon_faces(node, levels, runs, hk)
    tag_names = dict(TAGS)
    tag_names.update({HORIZON_TAG_BASE + j: f"horizon_{nm}" for j, nm in enumerate(names[:-1])})
    idt = index_dtype(len(used))
    faces_all = np.concatenate([F, hf]).astype(idt)
    tags_all = np.concatenate([G, HORIZON_TAG_BASE + hm - 1]).astype(np.int32)
    misfit = {names[j]: float(np.abs(Zfull[k] - np.minimum(B[j], z_top)).max()) for j, k in enumerate(hk.tolist())}
    info = {"misfit_m": misfit, "volumes": _layer_volumes_graded(surface, plan, Zfull, levels, runs, hk)}
    lattice = Lattice(
        "graded",
        {
            "depths": plan.depths.tolist(),
            "levels": lv.tolist(),
            **_cell_counts(centres),
            "horizon_interfaces": hk.tolist(),
            "horizon_misfit_m": misfit,
            "merged_nodes": int(len(points) - len(used)),
        },
    )
    mesh = TetMesh(
        points[used],
        T.astype(idt),
        M,
        faces_all,
        tags_all,
        tag_names,
        {k + 1: n for k, n in enumerate(names)},
        crs=surface.crs,
        lattice=lattice,
        meta={"terramesh_version": __version__},
    )
    log.info("graded layered lattice: %d nodes (%d merged), %d tets", mesh.n_points, len(points) - len(used), mesh.n_tets)
    return mesh, info


class TransitionError(InputError):
    """A coarsening transition of the graded lattice meets a layer boundary (``depth``: the
    transition's reference depth, m); the caller may retry with the coarsening deeper."""

    def __init__(self, message: str, depth: float):
        super().__init__(message)
        self.depth = depth


def _check_transitions(plan: Plan, Zfull: np.ndarray, clipped: np.ndarray, mat_of_layer: np.ndarray, names) -> None:
    """A transition cell needs its layer present everywhere and its top linear on the coarse
    triangles (not cut by the interface above): refuse otherwise, naming the layer."""
    for k in np.flatnonzero(np.diff(plan.levels)):  # the transition layers (k, k + 1)
        thin = Zfull[k] - Zfull[k + 1] <= 0
        if clipped[k] or thin.any():
            what = f"pinching out at {int(thin.sum())} nodes" if thin.any() else "its top crossed by the layer boundary above"
            raise TransitionError(
                f"expected the layer '{names[mat_of_layer[k] - 1]}' to be present everywhere around {plan.depths[k]:.0f} m "
                f"depth, where the graded lattice coarsens, found {what}; use --lattice uniform, or a --max-size that "
                "stops the coarsening above it",
                float(plan.depths[k + 1]),
            )


def _merged_columns(points: np.ndarray, levels) -> tuple[np.ndarray, np.ndarray]:
    """Merge the coincident levels of every run's columns (absent layers); centres stay.
    Returns (old id -> compact merged id, the old ids kept)."""
    node = np.arange(len(points))
    for lev in levels:
        Zr = points[lev.base : lev.base + len(lev.cols) * lev.n, 2].reshape(len(lev.cols), lev.n)
        first = merged_levels(Zr)
        node[lev.base : lev.base + Zr.size] = (lev.base + np.arange(len(lev.cols))[:, None] * lev.n + first).ravel()
    used = np.unique(node)
    compact = np.full(len(points), -1, np.int64)
    compact[used] = np.arange(len(used))
    return compact[node], used


def _graded_horizon_faces(node: np.ndarray, levels, runs, hk: np.ndarray):
    """The faces on each horizon's interface (its run's triangles there, oriented up), merged;
    dropped where degenerate, equal to the face a level up (the layer above absent over the
    triangle) or to the bottom face. Returns (faces (k, 3), upper material id per face)."""
    hf, hm = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.int32)]
    starts = [ks[0] for ks in runs]
    for j, k in enumerate(hk.tolist()):
        r = int(np.searchsorted(starts, k, side="right")) - 1
        lev = levels[r]
        q = k - runs[r][0]
        f = node[lev.tri * lev.n + lev.base + q]
        s = np.sort(f, axis=1)
        keep = distinct_rows(f)
        others = ([q - 1] if q > 0 else []) + ([lev.n - 1] if r == len(runs) - 1 and q != lev.n - 1 else [])
        for other in others:
            g = np.sort(node[lev.tri * lev.n + lev.base + other], axis=1)
            keep &= np.any(g != s, axis=1)
        hf.append(f[keep])
        hm.append(np.full(int(keep.sum()), j + 1, np.int32))
    return np.concatenate(hf), np.concatenate(hm)


def _layer_volumes_graded(surface, plan, Zfull, levels, runs, hk) -> dict[int, float]:
    """Exact volume between consecutive represented horizons: each interface is piecewise
    linear on the triangles of the run holding it, so its integral is a sum over them."""
    from terramesh.check.geometry import pl_integral

    def integral(k):
        r = int(np.searchsorted([ks[0] for ks in runs], k, side="right")) - 1
        lev = levels[r]
        z = Zfull[k][np.ix_(lev.xi, lev.yi)].ravel()
        return pl_integral(surface.points[lev.cols], lev.tri, z)

    anchors = [0, *hk.tolist(), len(plan.depths) - 1]
    ints = [integral(k) for k in anchors]
    return {i + 1: ints[i] - ints[i + 1] for i in range(len(anchors) - 1)}
