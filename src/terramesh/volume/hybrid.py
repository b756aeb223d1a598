"""Hybrid lattice for adaptive (unstructured) surfaces: terrain-following columns near the
top, an unstructured lower zone coarsening with depth below (``lattice = "hybrid"``).

The graded lattice (graded.py) needs a structured grid; under the adaptive surface of the
faults it cannot coarsen by templates. Here the block splits at a flat interface
``z_i = z_ref - surface_zone`` (``z_ref`` the lowest topography):

- the lower zone, the box ``[x0, x1] x [y0, y1] x [z_bottom, z_i]``, is meshed by gmsh
  (OpenCASCADE geometry, fragmented by the fault surfaces — vertical, or swept along their
  dip — so they are conforming internal surfaces; 3D HXT) with a size field that is the faults' distance threshold on
  the interface and grows linearly with depth (``growth`` metres of size per metre of depth,
  up to ``max_size``) so tets stay near isotropic;
- gmsh's triangulation of the interface face is also the triangulation of the top surface:
  its nodes, lifted to the DEM (bilinear), are the columns of a terrain-following column
  lattice (``surface_layers`` layers flattening exactly onto ``z_i``, split by the
  lowest-index rule), so the two zones share every interface node and face by construction.

Fault traces lie on the interface as chains of edges (a dipping fault's trace moved down-dip
to the interface, its columns leaning up-dip to the surface trace): under them the columns'
vertical or leaning quads and gmsh's fault surfaces are tagged ``fault_<name>``. Boundary faces are the faces of one tet
(sort + unique over all tet faces), tagged by the plane they lie on (walls, bottom) or
``top``. gmsh is GPL: an optional dependency, as for the adaptive surface.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from terramesh import gmshtools
from terramesh._version import __version__
from terramesh.check.geometry import pl_integral, plan_angles, signed_volumes, triangle_areas_xy
from terramesh.check.topology import distinct_rows, outer_faces
from terramesh.errors import InputError, MeshingError
from terramesh.records import DEFAULT_MATERIALS, FAULT_TAG_BASE, TAG_IDS, TAGS, Lattice, TetMesh, index_dtype, one_material
from terramesh.surface.record import TAG_TOP, Surface
from terramesh.volume.fault_faces import fault_surfaces, fault_tag_name
from terramesh.volume.fault_traces import column_shift, gap_sizes, hanging, interface_traces, surface_samples
from terramesh.volume.geology import settle
from terramesh.volume.layered import HORIZON_TAG_BASE, column_levels, horizon_faces, sublayer_counts
from terramesh.volume.prisms import merged_levels, split_prisms

log = logging.getLogger(__name__)


def _lower_zone(
    box,
    z_i,
    traces,
    *,
    fault_size,
    fault_influence,
    background,
    growth,
    max_size,
    fault_bottoms,
    lengths,
    grid=None,
    slope_size=None,
    horizons=(),
    precheck=None,
    sides=None,
):
    """gmsh mesh of the lower box with the fault surfaces: ``traces.sweeps[f]`` the fault's
    polylines on the interface, swept down along ``traces.leans[f]`` (horizontal shift per
    metre of depth, (2,); zero for vertical faults) to ``fault_bottoms[f]``, a fault that
    meets a longer one at depth ending on it (``lengths``: the traces' lengths); and the
    horizons (:func:`_horizon_spline` records), fragmented with the faults so each cuts the
    other along their intersection line.
    ``precheck(points, interface triangles, {fault: interface edges})`` runs on the surface
    mesh, before the volume is meshed. With ``sides`` (points (k, 3) -> (k, n) hanging-wall
    flags of the faults with a throw), each horizon is a list of (spline, flags) variants,
    each kept only on its own side of those faults (:func:`_offset_horizons`).
    Returns (points, tets, interface triangles, {fault: triangles}, {fault: interface edges},
    [triangles of each horizon], [gmsh volume of each tet])."""
    x0, y0, x1, y1, zb = box
    # One thread: HXT on several threads does not give the same mesh twice, and the same
    # input must give the same files (DESIGN.md).
    with gmshtools.session("terramesh_lower", threads=1) as gmsh:
        occ = gmsh.model.occ
        vol = occ.addBox(x0, y0, zb, x1 - x0, y1 - y0, z_i - zb)
        owners = _swept_faults(occ, traces, z_i, fault_bottoms)
        if len(traces.sweeps) > 1:
            owners = _ended_on_longer(gmsh, owners, lengths, traces)
        if sides is None:
            hsurf = [[_add_spline_surface(occ, h)] for h in horizons]
        else:
            hsurf, owners = _offset_horizons(gmsh, horizons, owners, sides)
        flat = [t for hs in hsurf for t in hs]
        tools = [(d, t) for _, d, t in owners] + [(2, t) for t in flat]
        _, out_map = occ.fragment([(3, vol)], tools)
        occ.synchronize()

        _drop_outside(gmsh, box, z_i)
        fault_surfs, fault_curves = {}, {}
        kept = {d: {t for _, t in gmsh.model.getEntities(d)} for d in (1, 2)}
        for (fi, d, _), pieces in zip(owners, out_map[1 : 1 + len(owners)], strict=True):
            target = fault_surfs if d == 2 else fault_curves
            target.setdefault(fi, set()).update(t for dd, t in pieces if dd == d and t in kept[d])
        hpieces = out_map[1 + len(owners) :]
        starts = np.cumsum([0] + [len(hs) for hs in hsurf])
        horizon_surfs = [
            sorted({t for pieces in hpieces[a:b] for dd, t in pieces if dd == 2 and t in kept[2]})
            for a, b in zip(starts[:-1], starts[1:], strict=True)
        ]
        # The interface face: the surface at z = z_i (may be split by the traces).
        tol = 1e-6 * (1 + abs(z_i))
        tops = [
            t
            for d, t in gmsh.model.getEntities(2)
            if abs(gmsh.model.getBoundingBox(d, t)[2] - z_i) < tol and abs(gmsh.model.getBoundingBox(d, t)[5] - z_i) < tol
        ]
        curves = sorted(set().union(*fault_curves.values())) if fault_curves else []
        surfs = sorted(set().union(*fault_surfs.values())) if fault_surfs else []
        thr = gmshtools.threshold_field(gmsh, curves, surfs, size_min=fault_size, size_max=background, distance=fault_influence)
        with (
            gmshtools.with_slope(gmsh, thr, grid, slope_size, background, (zb - 1.0, z_i + 1.0)) as top_size,
            tempfile.TemporaryDirectory() as tmp,
        ):
            sizes = _depth_sizes(gmsh, top_size, traces, fault_surfs, z_i, fault_bottoms, box, fault_size, growth, max_size, tmp)
            gmsh.model.mesh.field.setAsBackgroundMesh(sizes)
            gmshtools.size_options(gmsh, **{"Mesh.Algorithm": 6, "Mesh.Algorithm3D": 10, "Mesh.Optimize": 1})
            gmsh.model.mesh.generate(2)
            if precheck is not None:  # (before the costly volume mesh: a fold is found on the interface)
                P, index = gmshtools.nodes(gmsh)
                precheck(
                    P,
                    np.concatenate([gmshtools.elements(gmsh, index, 2, t, 2, 3) for t in tops]),
                    {
                        fi: np.concatenate([gmshtools.elements(gmsh, index, 1, t, 1, 2) for t in sorted(cs)])
                        for fi, cs in fault_curves.items()
                    },
                )
            gmsh.model.mesh.generate(3)
        P, index = gmshtools.nodes(gmsh)

        def elements(dim, tag, etype, k):
            return gmshtools.elements(gmsh, index, dim, tag, etype, k)

        blocks = [elements(3, t, 4, 4) for _, t in gmsh.model.getEntities(3)]
        T = np.concatenate(blocks)
        region = np.repeat(np.arange(len(blocks)), [len(b) for b in blocks])
        interface = np.concatenate([elements(2, t, 2, 3) for t in tops])
        ftri = {fi: np.concatenate([elements(2, t, 2, 3) for t in sorted(ss)]) for fi, ss in fault_surfs.items()}
        fedge = {fi: np.concatenate([elements(1, t, 1, 2) for t in sorted(cs)]) for fi, cs in fault_curves.items()}
        htri = [np.concatenate([elements(2, t, 2, 3) for t in ss] or [np.zeros((0, 3), np.int64)]) for ss in horizon_surfs]
    return P, T, interface, ftri, fedge, htri, region


def _probe_interface(box, z_i, traces, fault_size, background, influence, grid, slope_size):
    """A quick gmsh triangulation of the interface alone (the box's top face with the
    faults' interface traces, the lower zone's size field there): (points, triangles,
    {fault: trace edges}) as :func:`_lower_zone` gives them, for :func:`hybrid_lattice`'s
    probe."""
    x0, y0, x1, y1 = box
    with gmshtools.session("terramesh_probe", threads=1) as gmsh:
        occ = gmsh.model.occ
        face = occ.addRectangle(x0, y0, z_i, x1 - x0, y1 - y0)
        owners = []
        for fi, parts in enumerate(traces.parts):
            for part in parts:
                pts = [occ.addPoint(float(x), float(y), z_i) for x, y in part]
                owners += [(fi, occ.addLine(a, b)) for a, b in zip(pts[:-1], pts[1:], strict=True)]
        _, out_map = occ.fragment([(2, face)], [(1, t) for _, t in owners])
        occ.synchronize()
        curves = {}
        for (fi, _), pieces in zip(owners, out_map[1:], strict=True):
            curves.setdefault(fi, set()).update(t for d, t in pieces if d == 1)
        every = sorted(set().union(*curves.values())) if curves else []
        thr = gmshtools.threshold_field(gmsh, every, [], size_min=fault_size, size_max=background, distance=influence)
        with gmshtools.with_slope(gmsh, thr, grid, slope_size, background, (z_i - 1.0, z_i + 1.0)) as size:
            gmsh.model.mesh.field.setAsBackgroundMesh(size)
            gmshtools.size_options(gmsh, **{"Mesh.Algorithm": 6})
            gmsh.model.mesh.generate(2)
        P, index = gmshtools.nodes(gmsh)
        tri = np.concatenate([gmshtools.elements(gmsh, index, 2, t, 2, 3) for _, t in gmsh.model.getEntities(2)])
        edges = {fi: np.concatenate([gmshtools.elements(gmsh, index, 1, t, 1, 2) for t in sorted(cs)]) for fi, cs in curves.items()}
    return P, tri, edges


def _depth_sizes(gmsh, top_size, traces, fault_surfs, z_i, bottoms, box, fault_size, growth, max_size, folder) -> int:
    """The lower zone's size field: ``top_size`` (the interface's) grown by ``growth`` per
    metre of depth, up to ``max_size``; finer between faults that come close and around
    corners that nearly touch another curve. Returns the field id."""
    field = gmsh.model.mesh.field
    grow = field.add("MathEval")
    field.setString(grow, "F", f"min({max_size}, F{top_size} + {growth} * ({z_i} - z))")
    sizes = [grow]
    # Between two faults that come close (or meet) the size grows with the sum of the
    # distances to both, not with depth: a gap narrower than the size at depth would
    # otherwise be bridged by slivers.
    sizes += _gap_fields(gmsh, traces, fault_surfs, z_i, bottoms, box, fault_size, growth, max_size, folder)
    # A corner closer to a curve than the size (one fault's edge passing by another fault's
    # edge): sizes down to that gap around it, or the faces there get caps. A Ball field
    # each (analytic, cheaper at every evaluation than a distance query): the gap's size
    # within the gap, growing to the largest size over that distance.
    for p, gap in _near_misses(gmsh, 0.5 * fault_size):
        ball = field.add("Ball")
        for k, v in zip(("XCenter", "YCenter", "ZCenter"), gmsh.model.getValue(0, p, []), strict=True):
            field.setNumber(ball, k, float(v))
        field.setNumber(ball, "Radius", gap)
        field.setNumber(ball, "Thickness", max_size)
        field.setNumber(ball, "VIn", gap)
        field.setNumber(ball, "VOut", max_size)
        sizes.append(ball)
    if len(sizes) == 1:
        return grow
    both = field.add("Min")
    field.setNumbers(both, "FieldsList", sizes)
    return both


def _near_misses(gmsh, within: float, floor: float = 0.02) -> list[tuple[int, float]]:
    """Model points closer than ``within`` to a curve they are not on (a fault's corner by
    another fault's edge): (point, distance), the distance no less than ``floor`` times
    ``within``."""
    occ = gmsh.model.occ
    curves = [t for _, t in gmsh.model.getEntities(1)]
    boxes = np.array([gmsh.model.getBoundingBox(1, c) for c in curves]).reshape(-1, 6)
    out = []
    for _, p in gmsh.model.getEntities(0):
        x = np.array(gmsh.model.getValue(0, p, []))
        own = {abs(c) for c in gmsh.model.getAdjacencies(0, p)[0]}
        gap = np.maximum(0.0, np.maximum(boxes[:, :3] - x, x - boxes[:, 3:]))
        near = [c for c, g in zip(curves, np.linalg.norm(gap, axis=1), strict=True) if g < within and c not in own]
        d = min((occ.getDistance(0, p, 1, c)[0] for c in near), default=np.inf)
        if d < within:
            out.append((p, max(float(d), floor * within)))
    return out


def _gap_fields(gmsh, traces, fault_surfs, z_i, bottoms, box, fault_size, growth, max_size, folder) -> list[int]:
    """Structured size fields (:func:`fault_traces.gap_sizes`) between the faults that come
    within ``max_size`` of each other; their files in ``folder``."""
    step = 0.5 * fault_size
    clouds = {}
    for fi, ss in fault_surfs.items():
        if not ss:
            continue
        # sampled on the swept strips, within the box of what is left of them (a fault that
        # ends on another keeps no samples past it)
        bb = np.array([gmsh.model.getBoundingBox(2, t) for t in sorted(ss)])
        lo, hi = bb[:, :3].min(axis=0) - step, bb[:, 3:].max(axis=0) + step
        p = surface_samples(traces, fi, z_i, bottoms[fi], box[:4], step)
        clouds[fi] = p[np.all((p >= lo) & (p <= hi), axis=1)]
    pairs = [(i, j) for i in sorted(clouds) for j in sorted(clouds) if i < j]
    grids = gap_sizes(clouds, pairs, size=fault_size, growth=growth, within=max_size)
    return [gmshtools.structured_field(gmsh, o, d, v, os.path.join(folder, f"gap{k}.bin")) for k, (o, d, v) in enumerate(grids)]


def _offset_horizons(gmsh, variants, owners, sides):
    """Horizons offset across faults: every variant spline (one per combination of
    hanging-wall flags found in the block, shifted by its throws) fragmented with the fault
    surfaces, each piece kept only where its centroid's flags are the variant's. Returns
    (per horizon the kept piece tags, the fault owners after the fragment)."""
    occ = gmsh.model.occ
    tags = [[_add_spline_surface(occ, rec) for rec, _ in hv] for hv in variants]
    flat = [t for ts in tags for t in ts]
    faults = [(d, t) for _, d, t in owners]
    _, pieces = occ.fragment([(2, t) for t in flat] + faults, [])
    occ.synchronize()
    out, drop, k = [], [], 0
    for hv, ts in zip(variants, tags, strict=True):
        keep = []
        for (_, combo), _t in zip(hv, ts, strict=True):
            for d, t in pieces[k]:
                c = np.asarray(occ.getCenterOfMass(d, t))[None]
                (keep if tuple(bool(v) for v in sides(c)[0]) == tuple(combo) else drop).append(t)
            k += 1
        out.append(sorted(set(keep)))
    if drop:
        occ.remove([(2, t) for t in sorted(set(drop))], recursive=True)
        occ.synchronize()
    new = sorted({(fi, dd, t) for (fi, d, _), got in zip(owners, pieces[len(flat) :], strict=True) for dd, t in got if dd == d})
    return out, new


def _swept_faults(occ, traces, z_i: float, bottoms) -> list:
    """Each fault's interface polylines (``traces.sweeps``) as OpenCASCADE lines at ``z_i``,
    each swept down along the fault's lean to its bottom. Returns (fault, dim, tag) of every
    line and surface."""
    owners = []
    for fi, parts in enumerate(traces.sweeps):
        h = z_i - bottoms[fi]
        sx, sy = (float(v) * h for v in traces.leans[fi])
        for part in parts:
            pts = [occ.addPoint(float(x), float(y), z_i) for x, y in part]
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                line = occ.addLine(a, b)
                owners.append((fi, 1, line))
                owners += [(fi, 2, t) for d, t in occ.extrude([(1, line)], sx, sy, -h) if d == 2]
    return owners


def _drop_outside(gmsh, box, z_i: float) -> None:
    """Remove what the fragment left outside the box ``(x0, y0, x1, y1, z_bottom)``.

    A dipping surface leaving the box through a wall (or extended past it), a horizon's rim
    past the walls: the pieces outside are dropped, judged by their centroids and those of
    their boundary curves (a rim around the box has its centroid inside it; OpenCASCADE's
    bounding boxes are padded); then the curves and points left outside (two dropped
    pieces' common curve, say), which gmsh would mesh as free nodes."""
    x0, y0, x1, y1, zb = box
    occ = gmsh.model.occ
    tol = 1e-6 * max(x1 - x0, y1 - y0, z_i - zb)

    def out(d, t):
        c = occ.getCenterOfMass(d, t)
        return not (x0 - tol <= c[0] <= x1 + tol and y0 - tol <= c[1] <= y1 + tol and zb - tol <= c[2] <= z_i + tol)

    def outside_box(t):
        return out(2, t) or any(out(1, abs(c)) for _, c in gmsh.model.getBoundary([(2, t)], oriented=False))

    outside = [(2, t) for d, t in gmsh.model.getEntities(2) if outside_box(t)]
    if outside:
        gmsh.model.removeEntities(outside, recursive=True)
    for dim in (1, 0):
        loose = [(dim, t) for _, t in gmsh.model.getEntities(dim) if out(dim, t)]
        if loose:
            gmsh.model.removeEntities(loose, recursive=True)


def _ended_on_longer(gmsh, owners: list, lengths, traces) -> list:
    """The fault entities ``owners`` ((fault, dim, tag)) fragmented with each other, each
    fault ending on the longer faults it meets at depth (traces' lengths to the metre; of two
    as long, the later in the file ends on the earlier) and on those its trace ends on
    (``traces.ends_on``, whose sweeps go on past them): of a fault's surface pieces, only
    those connected to its interface trace (``traces.parts``, not the extensions) without
    crossing a curve that lies on such a fault are kept (a splay ends on its main fault;
    faults whose traces cross keep both halves, each reaching the interface). Returns the
    new owners."""
    import shapely

    occ = gmsh.model.occ
    _, pieces = occ.fragment([(d, t) for _, d, t in owners], [])
    occ.synchronize()
    new = sorted({(fi, dd, t) for (fi, d, _), out in zip(owners, pieces, strict=True) for dd, t in out if dd == d})
    surfs = {fi: sorted(t for f, d, t in new if f == fi and d == 2) for fi in {f for f, _, _ in new}}
    bound = {t: {abs(c) for _, c in gmsh.model.getBoundary([(2, t)], oriented=False)} for ss in surfs.values() for t in ss}
    x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(-1, -1)
    tol = 1e-7 * max(x1 - x0, y1 - y0, z1 - z0)

    def midpoint(curve):
        a, b = gmsh.model.getParametrizationBounds(1, curve)
        return gmsh.model.getValue(1, curve, [0.5 * (a[0] + b[0])])

    def on_trace(fi, curve):  # (partly) a piece of the fault's own interface trace, not only an extension past a wall or fault
        a, b = gmsh.model.getParametrizationBounds(1, curve)
        xyz = np.reshape(gmsh.model.getValue(1, curve, list(np.linspace(a[0], b[0], 7)[1:-1])), (-1, 3))
        return bool(np.any(shapely.distance(shapely.MultiLineString(traces.parts[fi]), shapely.points(xyz[:, :2])) <= max(tol, 1e-3)))

    lines = {fi: {t for f, d, t in new if f == fi and d == 1 and on_trace(fi, t)} for fi in surfs}

    def on_any(curve, faces) -> bool:  # the curve's midpoint lies on one of the faces
        p = occ.addPoint(*midpoint(curve))
        hit = any(0 <= occ.getDistance(0, p, 2, f)[0] <= tol for f in faces)
        occ.remove([(0, p)])
        return hit

    drop = set()
    rank = {f: (round(lengths[f]), -f) for f in surfs}  # to the metre; a tie: the earlier in the file is the longer
    for fi in sorted(surfs, key=lambda f: rank[f], reverse=True):  # longest first: what blocks a fault is final
        if len(surfs[fi]) < 2:
            continue
        longer = [t for f in surfs if rank[f] > rank[fi] or f in traces.ends_on[fi] for t in surfs[f] if t not in drop]
        # The curves between two of its pieces that lie on a longer fault: where it ends.
        inner = {c for i, t in enumerate(surfs[fi]) for u in surfs[fi][i + 1 :] for c in bound[t] & bound[u]}
        blocking = {c for c in inner if on_any(c, longer)}
        keep = {t for t in surfs[fi] if bound[t] & lines[fi]}
        grow = True
        while grow:
            more = {t for t in surfs[fi] if t not in keep and any((bound[t] & bound[k]) - blocking for k in keep)}
            keep |= more
            grow = bool(more)
        drop |= set(surfs[fi]) - keep
    if drop:
        log.info("hybrid lattice: %d fault surface pieces past a longer fault dropped", len(drop))
        occ.remove([(2, t) for t in sorted(drop)], recursive=True)
    occ.synchronize()
    alive = {d: {t for _, t in gmsh.model.getEntities(d)} for d in (1, 2)}
    return [(fi, d, t) for fi, d, t in new if t in alive[d] and not (d == 2 and t in drop)]


def _horizon_spline(grid, values: np.ndarray, box, grow: float, n_max: int = 48) -> dict:
    """A horizon as a bicubic tensor B-spline surface over the box grown by ``grow`` (m) on
    every side, so that it cuts the walls (OpenCASCADE fragments transversal surfaces
    robustly, not ones that end on a face): the least-squares fit to a sample of the
    horizon's bilinear interpolant on the grid (extrapolated linearly past it), with up to
    ``n_max`` poles a way. Exact for planes; its misfit to the horizon is measured on the
    mesh's nodes. Returns poles (nu nv, 3) (u fastest), their count along u, and the knots
    with multiplicities along u and v."""
    from scipy.interpolate import RegularGridInterpolator, make_lsq_spline

    x0, y0, x1, y1 = box
    f = RegularGridInterpolator((grid.x, grid.y), values, bounds_error=False, fill_value=None)
    k = 3
    axes, knots = [], []
    for a, b, nodes in ((x0 - grow, x1 + grow, len(grid.x)), (y0 - grow, y1 + grow, len(grid.y))):
        n = int(np.clip(nodes, k + 1, n_max))
        t = np.concatenate([[a] * k, np.linspace(a, b, n - k + 1), [b] * k])
        axes.append(np.linspace(a, b, 3 * n))  # three samples a pole: a well-posed fit
        knots.append(t)
    X, Y = np.meshgrid(*axes, indexing="ij")
    Z = f(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
    cx = make_lsq_spline(axes[0], Z, knots[0], k).c  # (nu, samples in y)
    c = make_lsq_spline(axes[1], cx.T, knots[1], k).c  # (nv, nu)
    # Poles at the knots' Greville abscissae: x(u), y(v) are then the identity (linear
    # precision), so the surface is the graph z = s(x, y) of the fitted spline.
    gu, gv = (np.array([t[i + 1 : i + k + 1].mean() for i in range(len(t) - k - 1)]) for t in knots)
    G = np.meshgrid(gu, gv, indexing="xy")  # (nv, nu): u fastest when raveled
    poles = np.column_stack([G[0].ravel(), G[1].ravel(), c.ravel()])
    (ku, mu), (kv, mv) = (np.unique(t, return_counts=True) for t in knots)
    return {"poles": poles, "nu": len(gu), "knots_u": ku, "mult_u": mu, "knots_v": kv, "mult_v": mv}


def _add_spline_surface(occ, h: dict) -> int:
    """The OpenCASCADE B-spline surface of a :func:`_horizon_spline` record; its tag."""
    pts = [occ.addPoint(*map(float, p)) for p in h["poles"]]
    tag = occ.addBSplineSurface(
        pts,
        h["nu"],
        knotsU=h["knots_u"].tolist(),
        knotsV=h["knots_v"].tolist(),
        multiplicitiesU=h["mult_u"].astype(int).tolist(),
        multiplicitiesV=h["mult_v"].astype(int).tolist(),
    )
    occ.remove([(0, p) for p in pts])  # the poles are no model points (gmsh would mesh them as nodes)
    return tag


def hybrid_lattice(
    grid,
    faults,
    *,
    z_ref: float,
    z_bottom: float,
    surface_zone: float,
    surface_layers: int | None,
    fault_size: float,
    fault_influence: float,
    background_size: float | None = None,
    growth: float = 0.5,
    max_size: float | None = None,
    slope_size: float | None = None,
    materials: dict | None = None,
    geology=None,
    squeeze: float | None = None,
    probe: bool = False,
    throws: dict | None = None,
):
    """Build the hybrid lattice; returns (TetMesh, Surface, material volumes) — the top surface
    it used and, with ``geology``, each material's exact volume between its represented
    bounding surfaces (else None).

    Parameters
    ----------
    grid : Grid
        The DEM (elevations of the top nodes, bilinear).
    faults : sequence of terramesh.input.faults.Fault
        Faults, vertical or dipping (may be empty).
    z_ref, z_bottom : float
        Lowest topography and the flat bottom (m).
    surface_zone : float
        Depth of the flat interface below ``z_ref`` (m); the column zone lies above it.
    surface_layers : int, optional
        Column layers between the topography and the interface (one more for each horizon
        in the column zone); None: from 1 to 4, whichever gives the best 1st percentile of
        the column tets' predicted dihedral angle (:func:`_column_layers`).
    fault_size, fault_influence, background_size : float
        Surface size field (as :func:`terramesh.surface.adaptive.adaptive_surface`).
    growth : float
        Increase of the element size per metre of depth below the interface.
    max_size : float, optional
        Largest element size (default: a quarter of the lower zone's thickness).
    materials : dict, optional
        Material names without ``geology`` (default ``{1: "rock"}``).
    geology : terramesh.volume.geology.GeologicalModel, optional
        Layers: the horizons near the surface (those that crop out, pinch out, or come within
        ``background_size`` of the interface or of each other) are column levels — exact on
        the columns' nodes, merged where a layer is absent, as in the uniform lattice — and the
        interface is lowered under them if need be; the deeper ones are B-spline surfaces of
        the lower zone, fragmented with the faults (each cuts the other along their
        intersection line) and clipped exactly by the walls and the bottom.
    squeeze : float, optional
        Refuse (:class:`FoldError`) leaning columns that squeeze a top triangle to a
        smallest angle below this (degrees) as well as those that fold one.
    throws : dict, optional
        ``{fault name: metres}``: the fault offsets every horizon of the unstructured zone,
        its hanging wall (the side it dips towards; right of the trace for a vertical fault)
        that much lower (a negative throw: higher). Each such horizon is then two (or more)
        surfaces, one per fault block, meeting the fault on either side; the fault faces
        between them separate two materials. The fault must cross the block wall to wall.
    probe : bool
        Only try the column zone over a quick triangulation of the interface (its traces
        and size field, no volume): raises :class:`FoldError` where the real one would most
        likely fold, returns None otherwise — a cheap way to pick the zone.
    """
    z_i = z_ref - surface_zone
    _check_params(surface_zone, z_ref, z_bottom, surface_layers, growth)
    background = float(background_size) if background_size is not None else max(float(max(grid.spacing)), fault_size)
    box = (float(grid.x[0]), float(grid.y[0]), float(grid.x[-1]), float(grid.y[-1]))
    m, deep = 0, []
    if geology is not None:
        m, z_i = _split_horizons(geology, z_i, z_bottom, background, surface_zone / (surface_layers or 2))
        grow = 0.05 * max(box[2] - box[0], box[3] - box[1])
        deep = [_horizon_spline(grid, geology.extended[j], box, grow) for j in range(m, geology.n_layers - 1)]
    max_size = float(max_size) if max_size is not None else max(background, 0.25 * (z_i - z_bottom))
    thrown = _thrown(faults, throws, geology, box, m)
    # (faults with a throw are swept past the walls by more than the horizons reach past them)
    margin = max_size + (0.05 * max(box[2] - box[0], box[3] - box[1]) if thrown else 0.0)
    traces = interface_traces(faults, grid, z_i, box, z_i - z_bottom, step=max_size, margin=margin, through=frozenset(thrown))
    sides, offset = _offsets(traces, thrown, z_i)
    if thrown:
        deep = _horizon_variants(deep, grid, geology, m, sides, [thrown[fi] for fi in sorted(thrown)])
    # Fault bottoms: a depth extent below the surface, at least through the column zone.
    bottoms = [z_bottom if f.depth is None else max(z_bottom, min(z_i - fault_size, z_ref - f.depth)) for f in faults]
    surface_meta = {
        "kind": "adaptive",
        "fault_size": fault_size,
        "fault_influence": fault_influence,
        "background_size": background,
        "slope_size": slope_size,
    }

    def columns(P, itri, fedge):
        """The top surface and the column zone over gmsh's interface (P, itri, fedge);
        with ``squeeze``, leaning columns that make slivers are refused (FoldError)."""
        surface, inodes = _top_surface(P, itri, fedge, grid, faults, traces, box, fault_influence, surface_meta, squeeze)
        layers = int(surface_layers) if surface_layers is not None else _column_layers(surface, z_i)
        col = _column_zone(surface, P[inodes, :2], inodes, len(P), layers, z_i, grid, geology, m)
        points = np.vstack([P, col.points])
        _refuse_inverted(points, col, faults, traces.parts)
        if squeeze is not None:
            _refuse_slivers(points, col, squeeze, faults, traces.parts, surface.points[:, :2], P[inodes, :2])
        return surface, inodes, col

    if probe:
        columns(*_probe_interface(box, z_i, traces, fault_size, background, fault_influence, grid, slope_size))
        return None
    P, T, itri, ftri, fedge, htri, region = _lower_zone(
        (*box, z_bottom),
        z_i,
        traces,
        fault_size=fault_size,
        fault_influence=fault_influence,
        background=background,
        growth=growth,
        max_size=max_size,
        fault_bottoms=bottoms,
        lengths=[f.length for f in faults],
        grid=grid,
        slope_size=slope_size,
        horizons=deep,
        precheck=columns,
        sides=sides,
    )
    P, T = _snapped(P, T, box, z_bottom, z_i)
    surface, inodes, col = columns(P, itri, fedge)
    points = np.vstack([P, col.points])
    # Column prisms come out of split_prisms positive when their columns are vertical
    # (volume/uniform.py); leaning ones are left as split, and the validation measures them.
    tets = np.vstack([T, col.tets])
    if geology is not None:
        lower_mat = _lower_materials(P, T, region, grid, geology.extended[m:], m, offset)
        mats = np.concatenate([lower_mat, col.materials]).astype(np.int32)
        material_names = geology.materials
    else:
        mats = one_material(len(tets))
        material_names = dict(materials or DEFAULT_MATERIALS)
    faces, ftags, tag_names = _tagged_faces(points, tets, (*box, z_bottom), faults, ftri, surface, col)
    info = {
        "surface_zone": z_ref - z_i,
        "surface_layers": col.n_levels - 1,
        "z_interface": z_i,
        "growth": growth,
        "max_size": max_size,
        "lower_tets": int(len(T)),
        "column_tets": int(len(col.tets)),
    }
    volumes = None
    if geology is not None:
        faces, ftags, volumes = _geology_faces(
            P,
            T,
            htri,
            ftri,
            col,
            surface,
            (*box, z_bottom),
            grid,
            geology,
            m,
            offset,
            lower_mat if thrown else None,
            faces,
            ftags,
            tag_names,
            info,
        )
    idt = index_dtype(len(points))
    mesh = TetMesh(
        points,
        tets.astype(idt),
        mats,
        faces.astype(idt),
        ftags.astype(np.int32),
        tag_names,
        material_names,
        crs=grid.crs,
        lattice=Lattice("hybrid", info),
        faults=fault_surfaces(faults),
        meta={"terramesh_version": __version__},
    )
    log.info("hybrid lattice: %d nodes, %d tets (%d in the column zone)", mesh.n_points, mesh.n_tets, len(col.tets))
    return mesh, surface, volumes


def _check_params(surface_zone, z_ref, z_bottom, surface_layers, growth) -> None:
    if not surface_zone > 0 or not z_ref - surface_zone > z_bottom:
        raise InputError(f"expected a surface zone between 0 and the block depth ({z_ref - z_bottom:g} m), found {surface_zone}")
    if surface_layers is not None and surface_layers < 1:
        raise InputError(f"expected at least 1 surface layer, found {surface_layers}")
    if not growth >= 0:
        raise InputError(f"expected a non-negative size growth with depth, found {growth}")


def _thrown(faults, throws, geology, box, m: int) -> dict[int, float]:
    """``{fault index: throw (m)}`` of ``throws`` (``{name: metres}``), checked: known faults,
    a geological model, traces that cross the block wall to wall."""
    if not throws:
        return {}
    names = {f.name: i for i, f in enumerate(faults)}
    unknown = sorted(set(throws) - set(names))
    if unknown:
        raise InputError(f"expected --throw for faults of the file inside the block ({', '.join(sorted(names))}), found {unknown}")
    if geology is None or geology.n_layers < 2:
        raise InputError("expected layers (--layer) with --throw (a throw offsets the horizons), found none")
    x0, y0, x1, y1 = box
    tol = 1e-6 * max(x1 - x0, y1 - y0)
    for name in throws:
        for part in faults[names[name]].parts:
            for p in (part[0], part[-1]):
                if min(abs(p[0] - x0), abs(p[0] - x1), abs(p[1] - y0), abs(p[1] - y1)) > tol:
                    raise InputError(
                        f"expected fault '{name}' with a throw to cross the block wall to wall (a horizon offset by a "
                        f"fault that ends inside has no closed step), found its trace ending inside at ({p[0]:.0f}, {p[1]:.0f})"
                    )
    if m:
        log.warning("--throw offsets the horizons of the unstructured zone only: not %s (column levels)", ", ".join(geology.names[:m]))
    return {names[n]: float(t) for n, t in throws.items() if float(t) != 0.0}


def _geology_faces(P, T, htri, ftri, col, surface, box, grid, geology, m, offset, thrown_mats, faces, ftags, tag_names, info):
    """The horizon faces appended to (faces, ftags), their names to ``tag_names``, the
    horizons' misfits and the merge counts to ``info``; and each material's exact volume
    (with the step faces of the faults with a throw, whose lower-zone materials are
    ``thrown_mats``)."""
    names = tuple(geology.names)
    hf, ht, misfit = _deep_horizon_faces(P, htri, grid, geology, m, offset)
    faces = np.concatenate([faces, col.horizon_faces, hf])
    ftags = np.concatenate([ftags, HORIZON_TAG_BASE + col.horizon_upper - 1, ht])
    tag_names.update({HORIZON_TAG_BASE + k: f"horizon_{nm}" for k, nm in enumerate(names[:-1])})
    misfit.update(col.misfit)
    steps = _steps(P, T, ftri, thrown_mats, m, len(htri)) if thrown_mats is not None else None
    volumes = _material_volumes(col, P, htri, surface, box, geology.n_layers, m, steps)
    info.update(
        horizon_misfit_m={n: misfit[n] for n in names[:-1]},
        column_horizons=list(names[:m]),
        merged_nodes=col.merged,
        dropped_layers=list(geology.dropped),
        min_thickness=geology.min_thickness,
    )
    return faces, ftags, volumes


def _offsets(traces, thrown: dict, z_i: float):
    """(sides, offset) for the faults with a throw: ``sides(points (k, 3))`` their
    hanging-wall flags (k, n), ``offset(points)`` the horizons' offset there (k,), down by the
    throws of the hanging walls they are on; (None, None) without throws."""
    if not thrown:
        return None, None
    order = sorted(thrown)
    throws = np.array([thrown[fi] for fi in order])

    def sides(pts):
        return np.column_stack([hanging(traces, fi, pts, z_i) for fi in order])

    def offset(pts):
        return -(sides(pts) * throws).sum(axis=1)

    return sides, offset


def _horizon_variants(deep, grid, geology, m: int, sides, throws) -> list:
    """Each deep horizon's variants: ``(spline, flags)`` for every combination of
    hanging-wall flags its grid nodes show, the spline moved by those throws."""
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    out = []
    for j, rec in enumerate(deep):
        pts = np.column_stack([X.ravel(), Y.ravel(), geology.extended[m + j].ravel()])
        combos = np.unique(sides(pts), axis=0)
        hv = []
        for c in combos:
            shift = -float(np.dot(c, throws))
            poles = rec["poles"].copy()
            poles[:, 2] += shift
            hv.append(({**rec, "poles": poles}, tuple(bool(v) for v in c)))
        out.append(hv)
    return out


def _split_horizons(geology, z_i: float, z_bottom: float, gap: float, layer: float) -> tuple[int, float]:
    """How many horizons (from the top) are column levels, and the interface under them.

    The lower zone's surfaces must be well apart — from the interface and from each other by
    at least ``gap`` (m, the elements' size there) wherever they are inside the block — or
    gmsh would need slivers between them; a horizon that crops out, pinches out or is cut by
    the one above (rules 1, 2, 4) is therefore a column level, where the lattice merges its
    nodes instead. The first ``m`` horizons for the smallest ``m`` that leaves the rest apart,
    the interface lowered to a column ``layer`` (m) under the lowest of them if need be."""
    E, B, names = geology.extended, geology.bases, geology.names
    for m in range(len(E) + 1):
        zi = z_i if m == 0 else min(z_i, float(B[m - 1].min()) - layer)
        if not zi > z_bottom + gap:
            break
        deep = E[m:]
        ok = all(float(d.max()) < zi - gap for d in deep)
        ok = ok and all(np.all((deep[j - 1] - deep[j] >= gap) | (deep[j - 1] <= z_bottom)) for j in range(1, len(deep)))
        if ok:
            if zi < z_i:
                log.warning("hybrid lattice: surface zone lowered to %.0f m to hold the horizon of '%s' in its columns", zi, names[m - 1])
            return m, zi
    raise InputError(
        f"expected the horizons of the hybrid lattice either in its column zone or {gap:g} m apart below it, found "
        f"'{names[m - 1] if m else names[0]}' reaching within {gap:g} m of the block bottom (z = {z_bottom:g} m) where "
        "the horizons above it crop out or pinch out; use a deeper bottom, a smaller --background-size, or --vertical-faults"
    )


def _lower_materials(P, T, region, grid, horizons: np.ndarray, m: int, offset=None) -> np.ndarray:
    """Material of each lower-zone tet: one per gmsh volume (its tets vote by their centroids
    against the bilinear horizons, offset by ``offset(points)`` across faults with a throw),
    ``m + 1`` above the first deep horizon."""
    from scipy.interpolate import RegularGridInterpolator

    c = P[T].mean(axis=1)
    below = np.zeros(len(T), np.int64)
    shift = offset(c) if offset is not None else 0.0
    for hz in horizons:
        f = RegularGridInterpolator((grid.x, grid.y), hz, bounds_error=False, fill_value=None)
        below += c[:, 2] < f(c[:, :2]) + shift
    votes = np.zeros((int(region.max()) + 1 if len(region) else 0, len(horizons) + 1), np.int64)
    np.add.at(votes, (region, below), 1)
    share = votes.max(axis=1) / np.maximum(votes.sum(axis=1), 1)
    if len(share) and share.min() < 0.9:
        raise MeshingError(f"expected each region of the lower zone between two horizons, found one whose tets split {share.min():.2f}")
    return m + 1 + np.argmax(votes, axis=1)[region]


def _deep_horizon_faces(P, htri, grid, geology, m: int, offset=None):
    """The lower zone's horizon triangles oriented up, their tags, and each horizon's misfit
    (max |z - horizon| at its nodes, m; the horizon offset by ``offset`` on the side of each
    triangle's centroid)."""
    from scipy.interpolate import RegularGridInterpolator

    faces, tags, misfit = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.int32)], {}
    for j, tri in enumerate(htri):
        k = m + j
        tri = np.where((triangle_areas_xy(P, tri) < 0)[:, None], tri[:, ::-1], tri)
        faces.append(tri)
        tags.append(np.full(len(tri), HORIZON_TAG_BASE + k, np.int32))
        f = RegularGridInterpolator((grid.x, grid.y), geology.extended[k], bounds_error=False, fill_value=None)
        if not len(tri):
            misfit[geology.names[k]] = 0.0
            continue
        shift = np.repeat(offset(P[tri].mean(axis=1)), 3) if offset is not None else 0.0
        nodes = tri.ravel()
        misfit[geology.names[k]] = float(np.abs(P[nodes, 2] - f(P[nodes, :2]) - shift).max())
    return np.concatenate(faces), np.concatenate(tags), misfit


def _snapped(P: np.ndarray, T: np.ndarray, box, z_bottom: float, z_i: float):
    """gmsh's tets oriented positive (our convention), nodes snapped exactly onto the walls,
    the bottom and the interface (OCC round-off would tilt them)."""
    x0, y0, x1, y1 = box
    T = np.where((signed_volumes(P, T) < 0)[:, None], T[:, [0, 2, 1, 3]], T)
    for axis, planes in ((0, (x0, x1)), (1, (y0, y1)), (2, (z_bottom, z_i))):
        for v in planes:
            tol = 1e-9 * max(1.0, abs(v), x1 - x0, y1 - y0)
            P[np.abs(P[:, axis] - v) <= tol, axis] = v
    return P, T


def _top_surface(P, itri, fedge, grid, faults, traces, box, influence, meta: dict, squeeze=None):
    """The top surface: gmsh's interface triangles, each node moved up-dip where faults dip
    and lifted to the DEM. Returns (Surface, interface node ids)."""
    x0, y0, x1, y1 = box
    inodes = np.unique(itri)
    rank = np.full(len(P), -1, np.int64)
    rank[inodes] = np.arange(len(inodes))
    stri = rank[itri]
    xy = P[inodes, :2]
    stri = np.where((triangle_areas_xy(xy, stri) < 0)[:, None], stri[:, ::-1], stri)
    fault_edges = {faults[fi].name: rank[e] for fi, e in fedge.items()}
    # Columns lean where faults dip: each interface node's top node is up-dip of it by the
    # shift d, exact on the traces and harmonic in between (zero far from dipping faults,
    # tangent to the walls), so the top surface keeps the interface's triangles.
    shift = column_shift(xy, stri, faults, fault_edges, traces, box, influence)
    xy_top = xy - shift
    _refuse_folds(xy, xy_top, stri, faults, traces.parts, squeeze)
    z_top = grid.elevation(np.clip(xy_top, [x0, y0], [x1, y1]))
    angles = plan_angles(np.column_stack([xy_top, z_top]), stri)
    meta = {**meta, "min_angle_deg": float(angles.min()), "angle_p1_deg": float(np.percentile(angles.min(axis=1), 1))}
    surface = Surface(np.column_stack([xy_top, z_top]), stri, np.full(len(stri), TAG_TOP, np.int32), None, meta, fault_edges, crs=grid.crs)
    return surface, inodes


# Smallest dihedral angle (degrees) of a right prism over an equilateral triangle split
# into three tets, against height / edge (computed with split_prisms and tet_quality):
# flat prisms give flat tets, tall ones needles.
_PRISM_RATIO = np.array([0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0])
_PRISM_DIHEDRAL = np.array([6.6, 12.9, 18.8, 29.0, 36.6, 40.9, 30.0, 23.4, 16.1, 9.8])


def _column_layers(surface: Surface, z_i: float, most: int = 4) -> int:
    """The number of column layers (1 to ``most``) whose prisms are closest to isotropic:
    the one with the best 1st percentile of the predicted smallest dihedral angle (from each
    prism's height over its triangle's mean edge; :data:`_PRISM_RATIO`)."""
    p, t = surface.points, surface.triangles
    q = p[t]
    edge = (
        np.linalg.norm(q[:, 1] - q[:, 0], axis=1) + np.linalg.norm(q[:, 2] - q[:, 1], axis=1) + np.linalg.norm(q[:, 0] - q[:, 2], axis=1)
    ) / 3
    height = q[:, :, 2].mean(axis=1) - z_i
    best, score = 1, -np.inf
    for k in range(1, most + 1):
        r = np.log(np.maximum(height / k / edge, 1e-6))
        angle = np.interp(r, np.log(_PRISM_RATIO), _PRISM_DIHEDRAL)
        if (s := float(np.percentile(angle, 1))) > score + 1e-9:
            best, score = k, s
    return best


class FoldError(InputError):
    """Leaning columns of dipping faults fold a surface triangle within the column zone; the
    caller may retry with a thinner zone (the columns then lean less)."""


def _nearest_faults(xy: np.ndarray, faults, traces) -> list[str]:
    """The names (sorted) of the faults whose interface traces (``traces[f]``: polylines) are
    nearest to the points ``xy`` (k, 2)."""
    import shapely

    pts = shapely.points(xy)
    d = np.column_stack([shapely.distance(shapely.MultiLineString(list(t)), pts) for t in traces])
    return sorted({faults[int(i)].name for i in np.argmin(d, axis=1)})


def _refuse_folds(xy, xy_top, stri, faults, traces, squeeze: float | None = None) -> None:
    """Refuse leaning columns that fold a surface triangle — or, with ``squeeze`` (degrees),
    squeeze one to a smallest angle below it from a larger one on the interface (its prisms
    would be slivers) — naming the faults nearest to them."""
    area2 = triangle_areas_xy(xy_top, stri)
    folded = area2 <= 0
    squeezed = np.zeros_like(folded)
    if squeeze is not None:
        top, below = (
            plan_angles(np.column_stack([xy_top, np.zeros(len(xy))]), stri).min(axis=1),
            plan_angles(np.column_stack([xy, np.zeros(len(xy))]), stri).min(axis=1),
        )
        squeezed = (top < squeeze) & (below >= squeeze) & ~folded
    if not np.any(folded | squeezed):
        return
    bad = np.flatnonzero(folded | squeezed)
    near = _nearest_faults(xy[stri[bad]].mean(axis=1), faults, traces)
    what = f"folding {int(folded.sum())} surface triangles" + (
        f" and squeezing {int(squeezed.sum())} below {squeeze:g}°" if squeezed.any() else ""
    )
    raise FoldError(
        f"expected dipping faults whose surfaces do not meet within the surface zone, found the "
        f"leaning columns {what} near {near}; give those faults other "
        f"dips (--dip NAME=DEG), a thinner --surface-zone, or --vertical-faults"
    )


def _refuse_inverted(points, col, faults, traces) -> None:
    """Refuse (FoldError) column tets of no or negative volume: leaning columns twisted past
    their triangle's prism though its top and interface triangles both keep their sense (the
    caller thins the zone, or the run is refused naming the faults nearest)."""
    bad = np.flatnonzero(signed_volumes(points, col.tets) <= 0)
    if len(bad):
        names = _nearest_faults(points[col.tets[bad]].mean(axis=1)[:, :2], faults, traces)
        raise FoldError(
            f"expected leaning columns that keep every tet's volume positive, found {len(bad)} inverted near {names}; "
            f"give those faults other dips (--dip NAME=DEG), a thinner --surface-zone, or --vertical-faults"
        )


def _refuse_slivers(points, col, squeeze: float, faults, traces, tops, bottoms) -> None:
    """Refuse (FoldError) column tets (``col.tets``) whose smallest dihedral angle is below
    ``squeeze`` (degrees) where the columns lean (from ``tops`` to ``bottoms``, (n, 2)):
    columns sheared by faults that dip towards each other, or that lean hard at a trace's
    end. The caller thins the zone. Slivers of vertical columns (steep ground) are not the
    zone's doing: thinning would not help, they are left to the quality report."""
    from scipy.spatial import cKDTree

    from terramesh.check.quality import tet_quality

    lean = np.hypot(*(bottoms - tops).T)
    q = points[col.tets]
    d = tet_quality(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0], q[:, 3] - q[:, 0])[0]
    bad = np.flatnonzero(d < squeeze)
    if not len(bad):
        return
    c = q[bad].mean(axis=1)
    _, near = cKDTree(tops).query(c[:, :2], k=3)
    leaning = (lean[near] > 1.0).any(axis=1)
    if not leaning.any():
        return
    names = _nearest_faults(c[leaning, :2], faults, traces)
    raise FoldError(
        f"expected column tets of at least {squeeze:g}°, found {int(leaning.sum())} below ({d[bad][leaning].min():.2f}°) near {names}"
    )


@dataclass(frozen=True, eq=False)
class _Columns:
    """The column zone: ``n`` columns of ``n_levels`` levels (the last one gmsh's interface
    node); ``node[c * n_levels + k]`` the mesh id of level ``k`` of column ``c`` after merging,
    ``unmerged(c, k)`` the id before it (what the lowest-index split rule is decided on)."""

    points: np.ndarray  # (new nodes, 3), numbered from ``base``
    tets: np.ndarray
    materials: np.ndarray
    node: np.ndarray
    final: np.ndarray  # unmerged id -> mesh id
    base: int
    inodes: np.ndarray
    n_levels: int
    levels: np.ndarray  # (n, n_levels, 3) every level's point, merged or not
    units: np.ndarray  # first level of each geological unit in the columns, and the last level
    horizon_faces: np.ndarray
    horizon_upper: np.ndarray
    misfit: dict
    merged: int

    def unmerged(self, c, k):
        L = self.n_levels - 1
        return np.where(k < L, self.base + c * L + np.minimum(k, L - 1), self.inodes[c])


def _column_horizons(xy_top, z_top, xy_i, z_i: float, grid, geology, m: int):
    """Where each column (straight from its top node to its interface node) meets each of the
    first ``m`` horizons: a fixed point of "the horizon under the point the level is at", exact
    on vertical columns. Returns the unit bases (m + 1, n) — the last the interface — and each
    horizon's misfit (m) on the leaning columns."""
    n = len(z_top)
    depth = z_top - z_i

    def horizons(s):  # the horizons (m, n) under the points at fractions s (m, n) down the columns
        xy = xy_top[None] + s[..., None] * (xy_i - xy_top)[None]
        b = np.array([geology.bases_at(grid, xy[k], z_top)[k] for k in range(m)])
        return settle(np.vstack([b, np.full((1, n), z_i)]), z_top, geology.min_thickness)[:m]

    s = np.zeros((m, n))
    for _ in range(4):
        s = (z_top - horizons(s)) / depth
    b = horizons(s)
    misfit = {geology.names[k]: float(np.abs(b[k] - (z_top - s[k] * depth)).max()) for k in range(m)}
    return np.vstack([z_top - s * depth, np.full((1, n), z_i)]), misfit


def _column_zone(surface: Surface, xy_i, inodes, base: int, layers: int, z_i: float, grid, geology, m: int) -> _Columns:
    """The column zone: layers of prisms from each top node straight down to its interface
    node (``xy_i``), the first ``m`` horizons of ``geology`` on its levels.

    Each column goes straight from its top node to its interface node (leaning where faults
    dip). A horizon's level lies where the column meets it (a fixed point, exact on vertical
    columns); each geological unit is split into equal sub-layers (``layers`` in all, one
    more per horizon, shared by thickness), levels that coincide (a layer absent) are merged
    and the prisms split on the unmerged ids, as in :mod:`terramesh.volume.layered`."""
    xy_top, z_top = surface.points[:, :2], surface.points[:, 2]
    n = len(z_top)
    depth = z_top - z_i
    if np.any(depth <= 0):
        raise MeshingError("expected the column zone's layers to decrease down every column")
    if m:
        B, misfit = _column_horizons(xy_top, z_top, xy_i, z_i, grid, geology, m)
        counts = sublayer_counts(B, z_top, (None,) * (m + 1), layers + m)
    else:
        B, counts, misfit = np.full((1, n), z_i), [layers], {}
    Z = column_levels(z_top, B, counts)  # (n, L + 1)
    L = int(sum(counts))
    Z[:, -1] = z_i
    frac = (z_top[:, None] - Z) / depth[:, None]
    levels = np.empty((n, L + 1, 3))
    # (as top + f (bottom - top): exact on vertical columns, so the walls stay planes)
    levels[..., :2] = xy_top[:, None, :] + frac[..., None] * (xy_i - xy_top)[:, None, :]
    levels[..., 2] = Z
    levels[:, -1, :2] = xy_i
    # Merge coincident levels into the first of their run (never the interface: the horizons
    # of the column zone keep clear of it).
    first = merged_levels(Z)
    new_run = first == np.arange(L + 1)[None, :]
    used = np.flatnonzero(new_run[:, :L].ravel())  # as c L + k
    comp = np.full(n * L, -1, np.int64)
    comp[used] = base + np.arange(len(used))
    c_idx = np.repeat(np.arange(n), L + 1)
    k_idx = np.tile(np.arange(L + 1), n)
    f = first.ravel()
    node = np.where(k_idx < L, comp[c_idx * L + np.minimum(f, L - 1)], inodes[c_idx])
    final = np.concatenate([np.arange(base), node.reshape(n, L + 1)[:, :L].ravel()])
    points = levels[:, :L].reshape(-1, 3)[used]
    # Prisms on the unmerged ids, split by the lowest-index rule, mapped through the merge.
    tri = surface.triangles.astype(np.int64)
    unit = np.repeat(np.arange(len(counts)), counts)
    tets, mats = [], []
    for k in range(L):  # a loop over the few column layers, each vectorised over triangles
        top = base + tri * L + k
        bot = base + tri * L + k + 1 if k + 1 < L else inodes[tri]
        t = final[split_prisms(np.concatenate([bot, top], axis=1))]  # lower triangle first
        ok = distinct_rows(t)
        tets.append(t[ok])
        mats.append(np.full(int(ok.sum()), unit[k] + 1, np.int32))
    hf, hm = horizon_faces(tri, node, counts, L) if m else (np.zeros((0, 3), np.int64), np.zeros(0, np.int32))
    return _Columns(
        points,
        np.concatenate(tets),
        np.concatenate(mats),
        node,
        final,
        base,
        inodes,
        L + 1,
        levels,
        np.concatenate([[0], np.cumsum(counts)]),
        hf,
        hm,
        misfit,
        int(n * L - len(used)),
    )


def _steps(P, T, ftri: dict, mats, m: int, n: int) -> list:
    """For each deep horizon j (material ``m + 1 + j`` above it), the lower zone's fault
    triangles between a material at or above it and one below, oriented towards the upper
    one: the step of a horizon offset across a fault."""
    from terramesh.check.topology import face_sides

    faces = np.concatenate([f for f in ftri.values()] or [np.zeros((0, 3), np.int64)])
    if not len(faces):
        return [faces] * n
    neg, _, pos, _ = face_sides(T, P, faces, strict=False)
    inner = pos >= 0
    faces, a, b = faces[inner], mats[neg[inner]], mats[pos[inner]]  # b: the side the normal points to
    out = []
    for j in range(n):
        top = m + 1 + j  # the material right above horizon j
        sel = ((a <= top) & (b > top)) | ((b <= top) & (a > top))
        towards = b[sel] <= top  # the normal points into the upper material
        f = faces[sel]
        out.append(np.where(towards[:, None], f, f[:, ::-1]))
    return out


def _material_volumes(col: _Columns, P, htri, surface: Surface, box, n_layers: int, m: int, steps=None) -> dict[int, float]:
    """Each material's exact volume between its represented bounding surfaces: the integrals
    over the plan of the column levels on the horizons (each on its own, leaning points) and
    of the lower zone's horizon triangles (the bottom where a horizon has left the block),
    differenced — no tet involved. ``steps[j]``: the fault triangles that close horizon j's
    step across a fault with a throw, oriented towards the material above it (their signed
    plan areas fill the gap, or cancel the overlap, between the two levels)."""
    x0, y0, x1, y1, zb = box
    tri = surface.triangles

    def level(k):
        q = col.levels[:, k]
        return pl_integral(q, tri, q[:, 2])

    plan = (x1 - x0) * (y1 - y0)

    def deep(t, step):
        t = np.where((triangle_areas_xy(P, t) < 0)[:, None], t[:, ::-1], t)
        t = np.concatenate([t, step])  # (the step faces keep their orientation: signed)
        covered = math.fsum(triangle_areas_xy(P, t).tolist())
        return pl_integral(P, t, P[:, 2]) + zb * (plan - covered)

    vol = dict.fromkeys(range(1, n_layers + 1), 0.0)
    for u in range(m + 1):
        vol[u + 1] += level(col.units[u]) - level(col.units[u + 1])
    steps = steps or [np.zeros((0, 3), np.int64)] * len(htri)
    surfaces = [level(col.units[-1])] + [deep(t, st) for t, st in zip(htri, steps, strict=True)] + [zb * plan]
    for r in range(len(surfaces) - 1):
        vol[m + 1 + r] += surfaces[r] - surfaces[r + 1]
    return vol


def _tagged_faces(points, tets, box, faults, ftri, surface: Surface, col: _Columns):
    """Boundary faces (the faces of one tet, outward, tagged by the plane they lie on) and
    each fault's faces (gmsh's below, the columns' quads under its trace edges above).
    Returns (faces (k, 3), tags (k,), tag names)."""
    x0, y0, x1, y1, z_bottom = box
    outer = outer_faces(tets)
    q = points[outer]
    tags = np.full(len(outer), TAG_IDS["top"], np.int32)
    for name, axis, v in (("bottom", 2, z_bottom), ("west", 0, x0), ("east", 0, x1), ("south", 1, y0), ("north", 1, y1)):
        tags[np.all(q[:, :, axis] == v, axis=1)] = TAG_IDS[name]
    faces, ftags = [outer], [tags]
    names = dict(TAGS)
    for fi, f in enumerate(faults):
        tag = FAULT_TAG_BASE + fi
        names[tag] = fault_tag_name(f.name)
        parts = [ftri.get(fi, np.zeros((0, 3), np.int64))]
        e = surface.fault_edges.get(f.name)
        if e is not None and len(e):
            # The quads under the trace edges (vertical, or leaning under a dipping fault), split
            # as the prisms on both sides split them (on the unmerged ids), merged like them.
            quads = col.final[_quad_faces(e, col.n_levels - 1, col.unmerged)]
            parts.append(quads[distinct_rows(quads)])
        faces.append(np.concatenate(parts))
        ftags.append(np.full(sum(len(x) for x in parts), tag, np.int32))
    return np.concatenate(faces), np.concatenate(ftags), names


def _quad_faces(edges: np.ndarray, L: int, node) -> np.ndarray:
    """The two triangles of each (vertical or leaning) quad under ``edges`` in each column layer, split
    by the diagonal the prisms' lowest-index rule chose: from the lowest id of the quad."""
    a = np.repeat(edges[:, 0].astype(np.int64), L)
    b = np.repeat(edges[:, 1].astype(np.int64), L)
    k = np.tile(np.arange(L), len(edges))
    q = np.stack([node(a, k), node(b, k), node(b, k + 1), node(a, k + 1)], axis=1)  # cyclic
    # split_prisms uses the diagonal through the quad's lowest id (Dompierre et al.).
    lo = np.argmin(q, axis=1)
    r = np.arange(len(q))
    v0, v1, v2, v3 = (q[r, (lo + j) % 4] for j in range(4))
    return np.concatenate([np.column_stack([v0, v1, v2]), np.column_stack([v0, v2, v3])])
