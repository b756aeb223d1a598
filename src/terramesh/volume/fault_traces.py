"""Fault traces on the hybrid lattice's interface, and the lean of its columns.

The hybrid lattice (:mod:`.hybrid`) meshes the faults of its lower zone as surfaces swept
down from traces on the flat interface ``z = z_i``, and its column zone with columns from
each interface node up to its top node. A fault is a set of *strips*: under each segment
``[A, B]`` of the surface trace, the quad whose column edges go from ``A`` and ``B`` (at the
DEM's elevation) down to ``z_i`` along directions in the segment's fault plane — the plane
through the 3D segment that dips at the fault's dip towards its dip direction. A column
edge at vertex ``V`` is ``V + H_V (w_V, -1)`` per metre of height ``H_V = z(V) - z_i``;
``w_V`` (the vertex's *lean*, (2,)) satisfies ``n . (-w, 1) = 0`` for the normal ``n`` of
every plane the column must lie in:

- a vertex of one fault: the fault's own lean ``u = cot(dip) (sin az, cos az)``;
- where two traces cross, or one ends on another (a splay): the lean of the two planes'
  intersection line, so the column lies in both faults and both interface traces pass
  through the same interface point (inserted as a vertex of both);
- where a trace meets a wall: the lean of the fault plane's intersection with the wall (the
  column stays in the wall, and the fault meets the wall at its dip). Its interface trace
  is extended past the wall so the swept surface cuts the wall transversally (the pieces
  outside are dropped after the fragment).

Between the vertices of a trace the lean is linear in arc length, so every column over a
trace lies in its strip. Off the traces, :func:`column_shift` interpolates the shift
harmonically (zero far away, tangent to the walls).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from terramesh.errors import InputError

log = logging.getLogger(__name__)

#: A trace end this close to another fault's trace (m) ends on it (a splay, a junction).
JUNCTION_TOL = 1.0
#: Below this |sin| of the angle between two planes' horizontal normals their intersection
#: line is too flat to follow: the faults share the mean of their leans there instead.
MIN_JOINT_SIN = 0.2


@dataclass(frozen=True, eq=False)
class InterfaceTraces:
    """Each fault's trace on the interface.

    Attributes
    ----------
    leans : list of ndarray (2,)
        Per fault, the horizontal shift per metre of depth of its swept surface (zero for
        vertical faults).
    parts : list of list of ndarray (k, 2)
        Per fault, its interface polylines inside the box (m), joints included as vertices.
    offsets : list of list of ndarray (k, 2)
        For each vertex of ``parts``, the interface point minus the surface point above it
        (m): a column's horizontal shift.
    sweeps : list of list of ndarray (k, 2)
        The polylines the lower zone sweeps: ``parts`` with the ends on a wall extended
        past it (dipping faults only).
    joints : tuple of (str, str, ndarray (2,))
        Where two faults' traces cross or one ends on another: their names and the surface
        point.
    ends_on : list of set
        Per fault, the faults one of its trace ends lies on (a splay on its main fault): it
        ends on them at depth too, whichever is longer.
    """

    leans: list
    parts: list
    offsets: list
    sweeps: list
    joints: tuple
    ends_on: list


def lean(f) -> np.ndarray:
    """A fault's horizontal shift per metre of depth (2,): ``cot(dip)`` towards its dip direction."""
    if f.dip == 90.0:
        return np.zeros(2)
    az = np.radians(f.dip_direction)
    return np.array([np.sin(az), np.cos(az)]) / np.tan(np.radians(f.dip))


def _plane(a3: np.ndarray, b3: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Normal (3,) of the plane through the 3D segment ``[a3, b3]`` containing the direction
    ``(u, -1)`` (the fault's down-dip column direction)."""
    return np.cross(b3 - a3, np.array([u[0], u[1], -1.0]))


def _joint_lean(n1: np.ndarray, n2: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """The lean ``w`` of the line common to the planes of normals ``n1``, ``n2``:
    ``n_xy . w = n_z`` for both; ``fallback`` where the planes are nearly parallel in plan."""
    A = np.array([n1[:2], n2[:2]])
    det = np.linalg.det(A)
    if abs(det) < MIN_JOINT_SIN * np.linalg.norm(n1[:2]) * np.linalg.norm(n2[:2]):
        return fallback
    return np.linalg.solve(A, np.array([n1[2], n2[2]]))


def _segment_at(line: np.ndarray, p: np.ndarray) -> int:
    """Index of the segment of polyline ``line`` (k, 2) nearest to point ``p``."""
    a, b = line[:-1], line[1:]
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    return int(np.argmin(np.hypot(*(a + t[:, None] * d - p).T)))


def _insert(line: np.ndarray, lean_v: np.ndarray, p: np.ndarray, w: np.ndarray, tol: float):
    """``line`` with ``p`` a vertex of lean ``w`` (an existing vertex within ``tol`` takes it)."""
    near = np.flatnonzero(np.hypot(*(line - p).T) <= tol)
    if len(near):
        lean_v = lean_v.copy()
        lean_v[near[0]] = w
        line = line.copy()
        line[near[0]] = p
        return line, lean_v
    s = _segment_at(line, p)
    return np.insert(line, s + 1, p, axis=0), np.insert(lean_v, s + 1, w, axis=0)


def densified(line: np.ndarray, step: float) -> np.ndarray:
    """``line`` (k, 2) with every segment longer than ``step`` split evenly."""
    seg = line[1:] - line[:-1]
    n = np.maximum(1, np.ceil(np.hypot(*seg.T) / step)).astype(int)
    t = np.concatenate([np.arange(k) / k for k in n])
    start = np.repeat(np.arange(len(seg)), n)
    return np.vstack([line[start] + t[:, None] * seg[start], line[-1:]])


def interface_traces(
    faults, grid, z_i: float, box, reach: float, step: float = np.inf, margin: float = 0.0, through: frozenset = frozenset()
) -> InterfaceTraces:
    """Each fault's trace moved down its columns onto the interface ``z = z_i``.

    Parameters
    ----------
    faults : sequence of terramesh.input.faults.Fault
    grid : Grid
        The DEM (the traces' elevations, bilinear).
    z_i : float
        The interface's elevation (m).
    box : tuple of float
        ``(x0, y0, x1, y1)`` of the block (m).
    reach : float
        How far below the interface the faults are swept (m): how far past a wall a dipping
        trace is extended.
    step : float
        Longest trace segment (m). Each segment's strip has one dip measured from its end
        points' elevations, so relief along a long straight segment tilts its columns; a
        strip much narrower than the elements at depth would force slivers there (the lower
        zone's largest size is the right step).
    margin : float
        How far past a wall or the fault it ends on a trace's sweep reaches beyond what the
        dips need (m; the pieces past it are dropped).
    through : frozenset of int
        Faults swept past the walls even when vertical (those with a throw: they must cut the
        horizons, which reach past the walls, in two).
    """
    x0, y0, x1, y1 = box
    v = _Vertices(faults, grid, box, step, through)
    v.crossings()
    v.ends()
    v.taper(z_i)
    parts, offsets, sweeps = [], [], []
    for fi, f in enumerate(faults):
        parts_i, parts_o, parts_s = [], [], []
        for top, w in zip(v.tops[fi], v.W[fi], strict=True):
            off = (v.z(top) - z_i)[:, None] * w
            moved = top + off
            # Where the down-dip image leaves the block (a trace dipping out of it within the
            # surface zone), it slides along the wall instead: said, not hidden.
            clipped = np.clip(moved, [x0, y0], [x1, y1])
            if np.any(clipped != moved):
                log.warning(
                    "fault '%s': %d trace points would dip out of the block within the surface zone; held on the wall there",
                    f.name,
                    int(np.any(clipped != moved, axis=1).sum()),
                )
                moved = clipped
                off = moved - top
            parts_i.append(moved)
            parts_o.append(off)
            parts_s.append(_extended(moved, v.stops[fi][len(parts_s)], v.leans[fi], reach, margin))
        parts.append(parts_i)
        offsets.append(parts_o)
        sweeps.append(parts_s)
    return InterfaceTraces(v.leans, parts, offsets, sweeps, tuple(v.joints), v.ends_on)


class _Vertices:
    """Working state of :func:`interface_traces`: each fault's surface polylines (``tops``)
    and their vertices' leans (``W``), joints inserted as vertices of both faults."""

    def __init__(self, faults, grid, box, step, through=frozenset()):
        self.faults, self.grid, self.box, self.through = faults, grid, box, through
        self.leans = [lean(f) for f in faults]
        self.tops = [[densified(np.asarray(p, float), step) for p in f.parts] for f in faults]
        self.W = [[np.repeat(u[None], len(p), axis=0) for p in parts] for u, parts in zip(self.leans, self.tops, strict=True)]
        self.joints = []
        self.tol = 1e-9 * max(box[2] - box[0], box[3] - box[1])
        # per part, {end (0 or -1): (outward normal (2,), lean of what it stops on (2,))} for
        # ends on a wall or on another fault: the sweep goes on past it
        self.stops = [[{} for _ in parts] for parts in self.tops]
        self.ends_on = [set() for _ in faults]

    def z(self, p):
        return self.grid.elevation(np.atleast_2d(p))

    def plane(self, fi, pi, p):
        """The fault plane of the segment of part ``pi`` of fault ``fi`` nearest to ``p``."""
        line = self.tops[fi][pi]
        s = _segment_at(line, p)
        a, b = line[s : s + 2]
        za, zb = self.z(np.array([a, b]))
        return _plane(np.array([*a, za]), np.array([*b, zb]), self.leans[fi])

    def join(self, fi, pi, fj, pj, p):
        """Make ``p`` a vertex of both faults, leaning along both planes; a trace that ends
        there (and not the other) stops on the other fault."""
        w = _joint_lean(self.plane(fi, pi, p), self.plane(fj, pj, p), 0.5 * (self.leans[fi] + self.leans[fj]))
        for f, k in ((fi, pi), (fj, pj)):
            self.tops[f][k], self.W[f][k] = _insert(self.tops[f][k], self.W[f][k], p, w, self.tol)
        self.joints.append((self.faults[fi].name, self.faults[fj].name, p))
        ends = {f: [e for e in (0, -1) if np.hypot(*(self.tops[f][k][e] - p)) <= self.tol] for f, k in ((fi, pi), (fj, pj))}
        for (f, k), (g, h) in (((fi, pi), (fj, pj)), ((fj, pj), (fi, pi))):
            if ends[f] and not ends[g]:  # f ends on g: its sweep goes on past g's plane
                line = self.tops[g][h]
                sg = _segment_at(line, p)
                t = line[sg + 1] - line[sg]
                n = np.array([t[1], -t[0]]) / np.hypot(*t)
                e = ends[f][0]
                inward = self.tops[f][k][1 if e == 0 else -2] - p
                self.stops[f][k][e] = (n if n @ inward < 0 else -n, self.leans[g])
                self.ends_on[f].add(g)

    def taper(self, z_i: float):
        """Spread each joint's lean over the trace around it: a vertex within
        ``L = 2 H |w - u|`` (arc length) of a joint of lean ``w`` (``u`` the fault's own,
        ``H`` the column's height there) takes ``u + (w - u)(1 - d / L)``. Otherwise a vertex
        close to the joint (a data vertex, a densified one) would be overtaken by the
        joint's interface point, and the interface trace would fold back on itself."""
        for fi in range(len(self.faults)):
            u = self.leans[fi]
            for pi, (line, W) in enumerate(zip(self.tops[fi], self.W[fi], strict=True)):
                dev = np.hypot(*(W - u).T)
                joints = np.flatnonzero(dev > 1e-12)
                if not len(joints):
                    continue
                s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
                H = np.maximum(self.z(line) - z_i, 0.0)
                out = W.copy()
                strength = np.zeros(len(line))
                for j in joints:
                    L = 2.0 * H[j] * dev[j]
                    if not L > 0:
                        continue
                    f = np.clip(1.0 - np.abs(s - s[j]) / L, 0.0, 1.0)
                    take = (f > strength) & (dev <= 1e-12)  # the strongest joint nearby; joints keep their own
                    out[take] = u + f[take, None] * (W[j] - u)
                    strength = np.maximum(strength, np.where(dev <= 1e-12, f, 0.0))
                self.W[fi][pi] = out

    def crossings(self):
        """Traces that cross (or touch): the point a vertex of both."""
        import shapely

        lines = [shapely.MultiLineString(parts) for parts in self.tops]
        for i in range(len(self.faults)):
            for j in range(i + 1, len(self.faults)):
                if not shapely.intersects(lines[i], lines[j]):
                    continue
                x = shapely.intersection(lines[i], lines[j])
                geoms = list(getattr(x, "geoms", [x]))
                if any(g.geom_type != "Point" for g in geoms):
                    raise InputError(
                        f"expected fault traces that cross at points, found '{self.faults[i].name}' and "
                        f"'{self.faults[j].name}' overlapping along a line"
                    )
                for g in geoms:
                    pi = int(np.argmin([shapely.distance(shapely.LineString(q), g) for q in self.tops[i]]))
                    pj = int(np.argmin([shapely.distance(shapely.LineString(q), g) for q in self.tops[j]]))
                    self.join(i, pi, j, pj, np.array([g.x, g.y]))

    def ends(self):
        """Trace ends on a wall lean along the wall; ends within :data:`JUNCTION_TOL` of
        another trace (a splay short of its main fault) are moved onto it and joined."""
        import shapely

        x0, y0, x1, y1 = self.box
        walls = (((0, x0), (1.0, 0.0, 0.0)), ((0, x1), (1.0, 0.0, 0.0)), ((1, y0), (0.0, 1.0, 0.0)), ((1, y1), (0.0, 1.0, 0.0)))
        for fi, f in enumerate(self.faults):
            for pi in range(len(self.tops[fi])):
                for end in (0, -1):
                    p = self.tops[fi][pi][end]
                    wall = [np.array(n) for (axis, at), n in walls if abs(p[axis] - at) <= self.tol]
                    if wall:
                        if self.leans[fi].any() or fi in self.through:
                            inward = self.tops[fi][pi][1 if end == 0 else -2] - p
                            n = wall[0][:2] * (-1.0 if wall[0][:2] @ inward > 0 else 1.0)
                            self.stops[fi][pi][end] = (n, np.zeros(2))
                            self.W[fi][pi][end] = _joint_lean(self.plane(fi, pi, p), wall[0], np.zeros(2))
                            if self.leans[fi].any() and not self.W[fi][pi][end].any():
                                log.warning("fault '%s' meets a wall almost along its dip direction: it turns vertical there", f.name)
                        continue
                    if any(np.hypot(*(p - jp)) <= JUNCTION_TOL for _, _, jp in self.joints):
                        continue
                    for fj in range(len(self.faults)):
                        lines = [shapely.LineString(q) for q in self.tops[fj]] if fj != fi else []
                        d = [shapely.distance(ln, shapely.Point(p)) for ln in lines]
                        if d and min(d) <= JUNCTION_TOL:
                            pj = int(np.argmin(d))
                            q = shapely.line_interpolate_point(lines[pj], shapely.line_locate_point(lines[pj], shapely.Point(p)))
                            self.tops[fi][pi] = self.tops[fi][pi].copy()
                            self.tops[fi][pi][end] = (q.x, q.y)
                            self.join(fi, pi, fj, pj, np.array([q.x, q.y]))
                            break


def _extended(moved: np.ndarray, stops: dict, u: np.ndarray, reach: float, margin: float) -> np.ndarray:
    """``moved`` with each end that stops on a wall or another fault (``stops``: end ->
    (outward normal (2,), that surface's lean (2,))) moved straight on past it, far enough
    that the extension swept ``reach`` metres down along ``u`` stays ``margin`` past it.
    The end is moved, not kept: a vertex there would start a strip edge along ``u``, which
    leaves the wall at a grazing angle (slivers all down the wall)."""
    out = moved.copy()
    for end, (n, other) in stops.items():
        if len(moved) < 2:
            continue
        s = moved[end] - moved[1 if end == 0 else -2]
        s /= np.linalg.norm(s)
        across = float(s @ n)
        if across <= 1e-3:  # along the wall or back into the block: nothing to extend
            continue
        length = (reach * max(0.0, float((other - u) @ n)) + margin) / across
        out[end] = moved[end] + length * s
    return out


def column_shift(xy, tri, faults, fault_edges, traces: InterfaceTraces, box, influence):
    """Horizontal shift (n, 2) from each top node to its interface node.

    On a fault's interface trace: the offset of the trace point it sits on (linear along the
    trace between its vertices, so top nodes fall on the surface trace and columns in the
    fault's strips); zero beyond 3 x ``influence`` from every dipping trace; the
    wall-normal component zero on the walls (columns there slide along the wall only).
    Between: the discrete harmonic interpolant (cotangent weights; a sparse solve in 2D),
    which stays within the offsets' range — then, where its singularities would let one
    column's top overtake its neighbours', held (:func:`_coned_tips` around trace ends
    inside the block, :func:`_held_walls` along the walls) and solved again with those
    values fixed.
    """
    import scipy.sparse.linalg as spla
    import shapely

    n = len(xy)
    shift = np.zeros((n, 2))
    fixed = np.zeros((n, 2), bool)
    dipping = [fi for fi in range(len(faults)) if traces.leans[fi].any()]
    if not dipping:
        return shift
    for fi, f in enumerate(faults):
        nodes = np.unique(fault_edges.get(f.name, np.zeros((0, 2), np.int64)))
        if not len(nodes):
            continue
        for line, off in zip(traces.parts[fi], traces.offsets[fi], strict=True):
            ls = shapely.LineString(line)
            on = nodes[shapely.distance(ls, shapely.points(xy[nodes])) < 1e-6 * max(1.0, ls.length)]
            s_node = shapely.line_locate_point(ls, shapely.points(xy[on]))
            s_vert = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
            shift[on, 0] = np.interp(s_node, s_vert, off[:, 0])
            shift[on, 1] = np.interp(s_node, s_vert, off[:, 1])
            fixed[on] = True
    lines = shapely.MultiLineString([ln for fi in dipping for ln in traces.parts[fi]])
    far = shapely.distance(lines, shapely.points(xy)) >= 3.0 * influence
    fixed[far] = True
    # Columns on the walls stay in the walls (walls stay the planes the other lattices give):
    # the wall-normal component is held at zero, the tangential one is free.
    x0, y0, x1, y1 = box
    on_x = (xy[:, 0] == x0) | (xy[:, 0] == x1)
    on_y = (xy[:, 1] == y0) | (xy[:, 1] == y1)
    fixed[on_x, 0] = True
    shift[on_x & ~far, 0] = 0.0
    fixed[on_y, 1] = True
    shift[on_y & ~far, 1] = 0.0
    Lap = _cot_laplacian(xy, tri)

    def solve(shift, fixed):
        for c in range(2):
            free = ~fixed[:, c]
            if free.any():
                rhs = -Lap[free][:, ~free] @ shift[~free, c]
                shift[free, c] = spla.spsolve(Lap[free][:, free].tocsc(), rhs)
        return shift

    shift = solve(shift, fixed)
    # Where a dipping trace meets a wall obliquely, its end slides far along the wall, and
    # the harmonic shift rises towards it from the wide side too steeply for the columns
    # there (a singularity of the mixed wall condition at that corner): their tops would
    # overtake the end's and fold a wall triangle, at any zone thickness when the ground
    # is high. The wall's slide is held to rise at most SLIDE_SLOPE a metre along the wall.
    # A trace's free end inside the block is the tip of a slit of fixed values, where the
    # harmonic shift's gradient is singular: the nodes around it are held in the cone
    # |s - s_tip| <= SLIDE_SLOPE r about the tip's shift, so its top overtakes none of theirs.
    # With either held, the interior is solved again with the held values fixed.
    coned = _coned_tips(xy, shift, fixed, traces, box)
    held = _held_walls(xy, *(coned or (shift, fixed)), box)
    if held is not None or coned is not None:
        shift = solve(*(held or coned))
    return shift


def _cot_laplacian(xy, tri):
    """The cotangent Laplacian (n, n) CSR of the plan-view triangles ``tri`` over ``xy``.

    The P1 stiffness of -div grad: a harmonic shift in physical space, so it varies as
    slowly in the fine triangles near faults as in the coarse ones (unit graph weights would
    crowd its change where triangles are small). Weights clipped at zero keep the maximum
    principle."""
    import scipy.sparse as sp

    n = len(xy)
    p = xy[tri]
    rows, cols, wts = [], [], []
    for k in range(3):
        i, j, o = tri[:, (k + 1) % 3], tri[:, (k + 2) % 3], k
        a = p[:, (k + 1) % 3] - p[:, o]
        b = p[:, (k + 2) % 3] - p[:, o]
        cot = np.sum(a * b, axis=1) / np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        rows += [i, j]
        cols += [j, i]
        wts += [0.5 * cot, 0.5 * cot]
    A = sp.coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    A.data = np.maximum(A.data, 0.0)
    return sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A


def _coned_tips(xy, shift, fixed, traces: InterfaceTraces, box):
    """``(shift, fixed)`` with the free nodes around each trace end inside the block (not on
    a wall) held in the cone ``|s - s_end| <= SLIDE_SLOPE r`` (``r`` their distance from the
    end; the harmonic value scaled towards the end's, its direction kept) and fixed; None
    where no node needed it."""
    import shapely
    from scipy.spatial import cKDTree

    x0, y0, x1, y1 = box
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    tree = cKDTree(xy)
    out, hold, changed = shift.copy(), fixed.copy(), False
    lines = [ln for parts in traces.parts for ln in parts]
    for li, line in enumerate(lines):
        others = shapely.MultiLineString([ln for lj, ln in enumerate(lines) if lj != li])
        for p in (line[0], line[-1]):
            if min(abs(p[0] - x0), abs(p[0] - x1), abs(p[1] - y0), abs(p[1] - y1)) <= tol:
                continue
            d, tip = tree.query(p)
            if d > tol or not fixed[tip].all():
                continue
            s_tip = out[tip]
            near = np.asarray(tree.query_ball_point(p, np.hypot(*s_tip) / SLIDE_SLOPE + tol), np.int64)
            near = near[~fixed[near].any(axis=1) & (near != tip)]
            r = np.hypot(*(xy[near] - p).T)
            # only the nodes nearer the tip than any other trace: those nearer another follow it
            if not others.is_empty:
                keep = r < shapely.distance(others, shapely.points(xy[near]))
                near, r = near[keep], r[keep]
            v = out[near] - s_tip
            most = SLIDE_SLOPE * r
            over = np.hypot(*v.T) > most
            if over.any():
                k = near[over]
                out[k] = s_tip + v[over] * (most[over] / np.hypot(*v[over].T))[:, None]
                hold[k] = True
                changed = True
    return (out, hold) if changed else None


#: The most the columns' shift may change per metre (of the interface) where it is held: along
#: a wall (the tops then keep their order, at least 0.3 times as far apart as below) and
#: outwards from a trace's end inside the block. A smaller bound changes more of the harmonic
#: shift: on the GEM faults of the whole East Azerbaijan DEM 0.5 folded the columns of the
#: 9° IR139 inside the block.
SLIDE_SLOPE = 0.7


def _held_walls(xy, shift, fixed, box):
    """``(shift, fixed)`` with every wall's free tangential slide limited to change by at
    most :data:`SLIDE_SLOPE` a metre towards where it is larger (each top node staying behind
    the next along the wall) and held (fixed); None where no wall needs it.

    Along a wall of parameter ``t`` (its tangential coordinate), a top lies at ``t - s(t)``:
    they keep their order while ``g = s - SLIDE_SLOPE t`` does not increase. Between fixed
    nodes (trace ends, corners, the far zone) free values are raised to the largest ``g``
    after them and then lowered to the smallest before them: the least change that does it.
    """
    x0, y0, x1, y1 = box
    out, hold, changed = shift.copy(), fixed.copy(), False
    for c, at in ((1, xy[:, 0] == x0), (1, xy[:, 0] == x1), (0, xy[:, 1] == y0), (0, xy[:, 1] == y1)):
        nodes = np.flatnonzero(at)
        if len(nodes) < 3:
            continue
        nodes = nodes[np.argsort(xy[nodes, c], kind="stable")]
        g = out[nodes, c] - SLIDE_SLOPE * xy[nodes, c]
        free = ~fixed[nodes, c]
        g2 = _run_cummin(_run_cummax(g[::-1], free[::-1])[::-1], free)
        # (the running extremes carry a rounding of ~1e-8 m: only the free values they move
        # by more are taken, and every other value stays exactly what it was)
        move = free & (np.abs(g2 - g) > 1e-6)
        if move.any():
            out[nodes[move], c] = g2[move] + SLIDE_SLOPE * xy[nodes[move], c]
            hold[nodes, c] = True
            changed = True
    return (out, hold) if changed else None


def _run_cummax(g: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Running maximum of ``g`` (k,) restarted at each fixed (not ``free``) entry, which
    keeps its own value."""
    seg = np.cumsum(~free)
    span = float(g.max() - g.min()) + 1.0
    return np.maximum.accumulate(g + seg * span) - seg * span


def _run_cummin(g: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Running minimum of ``g`` (k,) restarted at each fixed entry (see :func:`_run_cummax`)."""
    return -_run_cummax(-g, free)


def surface_samples(traces: InterfaceTraces, fi: int, z_i: float, bottom: float, box, step: float) -> np.ndarray:
    """Points (k, 3) every ``step`` metres (along strike and dip) on fault ``fi``'s swept
    surface inside the box ``(x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = box
    h = z_i - bottom
    depths = np.linspace(0.0, h, max(2, int(np.ceil(h / step)) + 1))
    pts = []
    for line in traces.sweeps[fi]:
        seg = np.hypot(*np.diff(line, axis=0).T)
        s = np.linspace(0.0, seg.sum(), max(2, int(np.ceil(seg.sum() / step)) + 1))
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        xy = np.column_stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])])
        p = xy[None] + depths[:, None, None] * traces.leans[fi][None, None, :]
        z = np.broadcast_to((z_i - depths)[:, None], p.shape[:2])
        pts.append(np.column_stack([p.reshape(-1, 2), z.reshape(-1)]))
    p = np.concatenate(pts) if pts else np.zeros((0, 3))
    return p[(p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)]


def gap_sizes(clouds: dict, pairs, *, size: float, growth: float, within: float, max_nodes: int = 2_000_000):
    """Size fields between faults that come close: for each pair ``(i, j)`` of ``pairs``
    whose point clouds (``clouds[f]``, (k, 3)) come within ``within`` metres, a structured
    grid ``(origin (3,), spacing (3,), values (nx, ny, nz))`` over where they are that close,
    of ``size + growth (d_i + d_j)``: the distances to both faults sum to the gap between
    them, so the elements there stay a fraction of the gap whatever the depth. Grid spacing
    ``size`` (coarser if the grid would pass ``max_nodes``): the field is Lipschitz, its
    trilinear interpolant within ``growth * size`` of it."""
    from scipy.spatial import cKDTree

    trees = {f: cKDTree(c) for f, c in clouds.items() if len(c)}
    out = []
    for i, j in pairs:
        if i not in trees or j not in trees:
            continue
        d_ij = trees[j].query(clouds[i], distance_upper_bound=within)[0]
        d_ji = trees[i].query(clouds[j], distance_upper_bound=within)[0]
        near = np.concatenate([clouds[i][d_ij < within], clouds[j][d_ji < within]])
        if not len(near):
            continue
        lo, hi = near.min(axis=0) - within, near.max(axis=0) + within
        step = size
        while np.prod(np.ceil((hi - lo) / step) + 1) > max_nodes:
            step *= 1.5
        n = (np.ceil((hi - lo) / step) + 1).astype(int)
        axes = [lo[k] + step * np.arange(n[k]) for k in range(3)]
        X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        a = trees[i].query(X, distance_upper_bound=within, workers=-1)[0]
        b = np.full(len(X), np.inf)
        ok = a < within  # only there can the sum be small
        b[ok] = trees[j].query(X[ok], distance_upper_bound=within, workers=-1)[0]
        v = np.minimum(size + growth * (a + b), 1e22)
        out.append((lo, np.full(3, step), v.reshape(n)))
    return out


def hanging(traces: InterfaceTraces, fi: int, points: np.ndarray, z_i: float) -> np.ndarray:
    """Whether each point (k, 3) is on fault ``fi``'s hanging wall: the side its surface dips
    towards (for a vertical fault, the right of its trace's direction, GEM's dip side),
    judged where the point's depth meets the fault: the point moved up-dip to the interface
    and compared with the interface trace (the nearest segment's side)."""
    u = traces.leans[fi]
    xy = points[:, :2] - (z_i - points[:, 2])[:, None] * u[None, :]
    best = np.full(len(points), np.inf)
    side = np.zeros(len(points), bool)
    for line in traces.sweeps[fi]:
        a, b = line[:-1], line[1:]
        d = b - a
        t = np.clip(np.einsum("kij,ij->ki", xy[:, None, :] - a[None], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
        foot = a[None] + t[..., None] * d[None]
        dist = np.hypot(*(xy[:, None, :] - foot).transpose(2, 0, 1))
        k = np.argmin(dist, axis=1)
        r = np.arange(len(points))
        dk = d[k]
        right = np.column_stack([dk[:, 1], -dk[:, 0]])  # the right normal of the segment
        if u.any():
            right *= np.sign(np.einsum("ij,j->i", right, u))[:, None] + (np.einsum("ij,j->i", right, u) == 0)[:, None]
        s = np.einsum("ij,ij->i", xy - foot[r, k], right) > 0
        closer = dist[r, k] < best
        best = np.where(closer, dist[r, k], best)
        side = np.where(closer, s, side)
    return side
