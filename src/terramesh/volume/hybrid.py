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

import numpy as np

from terramesh import gmshtools
from terramesh._version import __version__
from terramesh.check.geometry import plan_angles, signed_volumes, triangle_areas_xy
from terramesh.check.topology import outer_faces
from terramesh.errors import InputError, MeshingError
from terramesh.records import DEFAULT_MATERIALS, FAULT_TAG_BASE, TAG_IDS, TAGS, Lattice, TetMesh, index_dtype
from terramesh.surface.record import TAG_TOP, Surface
from terramesh.volume.fault_faces import fault_surfaces, fault_tag_name
from terramesh.volume.prisms import split_prisms

log = logging.getLogger(__name__)


def _lower_zone(
    box, z_i, traces, sweeps, *, fault_size, fault_influence, background, growth, max_size, fault_bottoms, grid=None, slope_size=None
):
    """gmsh mesh of the lower box with the fault surfaces: ``traces[f]`` the fault's parts on
    the interface (lists of (k, 2) arrays), swept down along ``sweeps[f]`` (horizontal shift
    per metre of depth, (2,); zero for vertical faults) to ``fault_bottoms[f]``.
    Returns (points, tets, interface triangles, {fault: triangles}, {fault: interface edges})."""
    x0, y0, x1, y1, zb = box
    # One thread: HXT on several threads does not give the same mesh twice, and the same
    # input must give the same files (DESIGN.md).
    with gmshtools.session("terramesh_lower", threads=1) as gmsh:
        occ = gmsh.model.occ
        vol = occ.addBox(x0, y0, zb, x1 - x0, y1 - y0, z_i - zb)
        owners = []  # (fault index, dim, tag) of the fault entities given to the fragment
        for fi, parts in enumerate(traces):
            h = z_i - fault_bottoms[fi]
            sx, sy = (float(v) * h for v in sweeps[fi])
            for part in parts:
                pts = [occ.addPoint(float(x), float(y), z_i) for x, y in part]
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    line = occ.addLine(a, b)
                    owners.append((fi, 1, line))
                    for d, t in occ.extrude([(1, line)], sx, sy, -h):
                        if d == 2:
                            owners.append((fi, 2, t))
        tools = [(d, t) for _, d, t in owners]
        _, out_map = occ.fragment([(3, vol)], tools)
        occ.synchronize()

        # A dipping surface leaving the box through a wall: the pieces outside are dropped
        # (judged by their centroids; OpenCASCADE's bounding boxes are padded).
        def outside_box(t):
            c = occ.getCenterOfMass(2, t)
            return not (x0 <= c[0] <= x1 and y0 <= c[1] <= y1 and zb <= c[2] <= z_i)

        outside = [(2, t) for d, t in gmsh.model.getEntities(2) if outside_box(t)]
        if outside:
            gmsh.model.removeEntities(outside, recursive=True)
        fault_surfs, fault_curves = {}, {}
        kept = {t for _, t in gmsh.model.getEntities(2)}
        for (fi, d, _), pieces in zip(owners, out_map[1:], strict=True):
            target = fault_surfs if d == 2 else fault_curves
            target.setdefault(fi, set()).update(t for dd, t in pieces if dd == d and (d == 1 or t in kept))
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
        with gmshtools.with_slope(gmsh, thr, grid, slope_size, background, (zb - 1.0, z_i + 1.0)) as top_size:
            field = gmsh.model.mesh.field
            grow = field.add("MathEval")
            field.setString(grow, "F", f"min({max_size}, F{top_size} + {growth} * ({z_i} - z))")
            field.setAsBackgroundMesh(grow)
            gmshtools.size_options(gmsh, **{"Mesh.Algorithm": 6, "Mesh.Algorithm3D": 10, "Mesh.Optimize": 1})
            gmsh.model.mesh.generate(3)
        P, index = gmshtools.nodes(gmsh)

        def elements(dim, tag, etype, k):
            return gmshtools.elements(gmsh, index, dim, tag, etype, k)

        T = np.concatenate([elements(3, t, 4, 4) for _, t in gmsh.model.getEntities(3)])
        interface = np.concatenate([elements(2, t, 2, 3) for t in tops])
        ftri = {fi: np.concatenate([elements(2, t, 2, 3) for t in sorted(ss)]) for fi, ss in fault_surfs.items()}
        fedge = {fi: np.concatenate([elements(1, t, 1, 2) for t in sorted(cs)]) for fi, cs in fault_curves.items()}
    return P, T, interface, ftri, fedge


def hybrid_lattice(
    grid,
    faults,
    *,
    z_ref: float,
    z_bottom: float,
    surface_zone: float,
    surface_layers: int,
    fault_size: float,
    fault_influence: float,
    background_size: float | None = None,
    growth: float = 0.5,
    max_size: float | None = None,
    slope_size: float | None = None,
    materials: dict | None = None,
):
    """Build the hybrid lattice; returns (TetMesh, Surface) — the top surface it used.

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
    surface_layers : int
        Column layers between the topography and the interface.
    fault_size, fault_influence, background_size : float
        Surface size field (as :func:`terramesh.surface.adaptive.adaptive_surface`).
    growth : float
        Increase of the element size per metre of depth below the interface.
    max_size : float, optional
        Largest element size (default: a quarter of the lower zone's thickness).
    """
    z_i = z_ref - surface_zone
    if not surface_zone > 0 or not z_i > z_bottom:
        raise InputError(f"expected a surface zone between 0 and the block depth ({z_ref - z_bottom:g} m), found {surface_zone}")
    if surface_layers < 1:
        raise InputError(f"expected at least 1 surface layer, found {surface_layers}")
    if not growth >= 0:
        raise InputError(f"expected a non-negative size growth with depth, found {growth}")
    h = float(max(grid.spacing))
    background = float(background_size) if background_size is not None else max(h, fault_size)
    max_size = float(max_size) if max_size is not None else max(background, 0.25 * (z_i - z_bottom))
    box = (float(grid.x[0]), float(grid.y[0]), float(grid.x[-1]), float(grid.y[-1]))
    sweeps, traces, offsets = _interface_traces(faults, grid, z_i, box)
    # Fault bottoms: a depth extent below the surface, at least through the column zone.
    bottoms = [z_bottom if f.depth is None else max(z_bottom, min(z_i - fault_size, z_ref - f.depth)) for f in faults]
    P, T, itri, ftri, fedge = _lower_zone(
        (*box, z_bottom),
        z_i,
        traces,
        sweeps,
        fault_size=fault_size,
        fault_influence=fault_influence,
        background=background,
        growth=growth,
        max_size=max_size,
        fault_bottoms=bottoms,
        grid=grid,
        slope_size=slope_size,
    )
    P, T = _snapped(P, T, box, z_bottom, z_i)
    surface, inodes = _top_surface(
        P,
        itri,
        fedge,
        grid,
        faults,
        traces,
        offsets,
        box,
        fault_influence,
        {
            "kind": "adaptive",
            "fault_size": fault_size,
            "fault_influence": fault_influence,
            "background_size": background,
            "slope_size": slope_size,
        },
    )
    L = int(surface_layers)
    base = len(P)
    col_pts, Tc = _column_zone(surface, P[inodes, :2], inodes, base, L, z_i)
    points = np.vstack([P, col_pts])
    # Column prisms come out of split_prisms positive when their columns are vertical
    # (volume/uniform.py); leaning ones are left as split, and the validation measures them.
    tets = np.vstack([T, Tc])

    def node(c, k):  # node id of (column c, level k): level L is gmsh's interface node
        return np.where(k < L, base + c * L + np.minimum(k, L - 1), inodes[c])

    faces, ftags, names = _tagged_faces(points, tets, (*box, z_bottom), faults, ftri, surface, L, node)
    idt = index_dtype(len(points))
    lattice = Lattice(
        "hybrid",
        {
            "surface_zone": surface_zone,
            "surface_layers": L,
            "z_interface": z_i,
            "growth": growth,
            "max_size": max_size,
            "lower_tets": int(len(T)),
            "column_tets": int(len(Tc)),
        },
    )
    mesh = TetMesh(
        points,
        tets.astype(idt),
        np.ones(len(tets), np.int32),
        faces.astype(idt),
        ftags,
        names,
        dict(materials or DEFAULT_MATERIALS),
        crs=grid.crs,
        lattice=lattice,
        faults=fault_surfaces(faults),
        meta={"terramesh_version": __version__},
    )
    log.info("hybrid lattice: %d nodes, %d tets (%d in the column zone)", mesh.n_points, mesh.n_tets, len(Tc))
    return mesh, surface


def _interface_traces(faults, grid, z_i: float, box):
    """Each fault on the interface: (sweeps, traces, offsets) — per fault its horizontal shift
    per metre of depth (2,), its parts moved down-dip to ``z = z_i``, and the shifts (k, 2)
    of those parts' vertices from the surface trace.

    The trace's vertices move down-dip by (z_top - z_i) cot(dip). The trace is not densified:
    every vertex makes a strip of the swept surface, and strips much narrower than the
    elements at depth would force slivers there; between vertices the shift is linear."""
    x0, y0, x1, y1 = box
    sweeps, traces, offsets = [], [], []
    for f in faults:
        if f.dip == 90.0:
            u = np.zeros(2)
        else:
            az = np.radians(f.dip_direction)
            u = np.array([np.sin(az), np.cos(az)]) / np.tan(np.radians(f.dip))
        parts_i, parts_o = [], []
        for part in f.parts:
            top = np.asarray(part, float)
            off = (grid.elevation(top) - z_i)[:, None] * u[None, :]
            # A trace ending on a wall turns vertical there (columns on walls stay vertical),
            # tapering linearly from its next vertex: said, not hidden.
            on_wall = (top[:, 0] == x0) | (top[:, 0] == x1) | (top[:, 1] == y0) | (top[:, 1] == y1)
            if u.any() and on_wall.any():
                log.warning("fault '%s' meets a wall: its surface turns vertical there", f.name)
                off[on_wall] = 0.0
            moved = top + off
            # Where the down-dip image leaves the block (a trace clipped at a wall, dipping
            # out of it), it slides along the wall instead: said, not hidden.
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
        sweeps.append(u)
        traces.append(parts_i)
        offsets.append(parts_o)
    return sweeps, traces, offsets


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


def _top_surface(P, itri, fedge, grid, faults, traces, offsets, box, influence, meta: dict):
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
    shift = _column_shift(xy, stri, faults, fault_edges, traces, offsets, box, influence)
    xy_top = xy - shift
    _refuse_folds(xy, xy_top, stri, faults, traces)
    z_top = grid.elevation(np.clip(xy_top, [x0, y0], [x1, y1]))
    angles = plan_angles(np.column_stack([xy_top, z_top]), stri)
    meta = {**meta, "min_angle_deg": float(angles.min()), "angle_p1_deg": float(np.percentile(angles.min(axis=1), 1))}
    surface = Surface(np.column_stack([xy_top, z_top]), stri, np.full(len(stri), TAG_TOP, np.int32), None, meta, fault_edges, crs=grid.crs)
    return surface, inodes


def _refuse_folds(xy, xy_top, stri, faults, traces) -> None:
    """Refuse leaning columns that fold a surface triangle, naming the faults nearest to them."""
    area2 = triangle_areas_xy(xy_top, stri)
    if not np.any(area2 <= 0):
        return
    import shapely

    bad = np.flatnonzero(area2 <= 0)
    where = shapely.points(xy[stri[bad]].mean(axis=1))
    near = sorted({faults[int(np.argmin([shapely.distance(shapely.MultiLineString(list(t)), w) for t in traces]))].name for w in where})
    raise InputError(
        f"expected dipping faults whose surfaces do not meet within the surface zone, found the "
        f"leaning columns folding {len(bad)} surface triangles near {near}; give those faults other "
        f"dips (--dip NAME=DEG), a thinner --surface-zone, or --vertical-faults"
    )


def _column_zone(surface: Surface, xy: np.ndarray, inodes: np.ndarray, base: int, L: int, z_i: float):
    """The column zone: ``L`` layers of prisms from each top node straight down to its
    interface node (``xy``). Returns (points (n L, 3) numbered ``base + c L + k``, tets)."""
    xy_top, z_top = surface.points[:, :2], surface.points[:, 2]
    s = np.linspace(0.0, 1.0, L + 1)
    Z = z_top[:, None] * (1 - s)[None, :] + z_i * s[None, :]  # straight to the flat interface
    if np.any(np.diff(Z, axis=1) >= 0):
        raise MeshingError("expected the column zone's layers to decrease down every column")
    n = len(inodes)
    col_pts = np.empty((n * L, 3))  # levels 0 .. L - 1 (level L is gmsh's node)
    frac = s[:L]  # straight columns from the top node to the interface node
    col_pts[:, :2] = (xy_top[:, None, :] * (1 - frac)[None, :, None] + xy[:, None, :] * frac[None, :, None]).reshape(-1, 2)
    col_pts[:, 2] = Z[:, :L].ravel()
    # Every prism is split explicitly by the lowest-index rule (the shifted-copy shortcut of
    # the uniform lattice needs ids growing down each column; gmsh's interface ids do not).
    tri = surface.triangles.astype(np.int64)
    prisms = []
    for k in range(L):  # a loop over the few surface layers, each vectorised over triangles
        top = base + tri * L + k
        bot = base + tri * L + k + 1 if k + 1 < L else inodes[tri]
        prisms.append(np.concatenate([bot, top], axis=1))  # lower triangle first, as split_prisms wants
    return col_pts, split_prisms(np.concatenate(prisms))


def _tagged_faces(points, tets, box, faults, ftri, surface: Surface, L: int, node):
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
            # as the prisms on both sides split them: along the diagonal through the lowest id.
            parts.append(_quad_faces(e, L, node))
        faces.append(np.concatenate(parts))
        ftags.append(np.full(sum(len(x) for x in parts), tag, np.int32))
    return np.concatenate(faces), np.concatenate(ftags), names


def _column_shift(xy, tri, faults, fault_edges, traces, offsets, box, influence):
    """Horizontal shift (n, 2) from each top node to its interface node.

    On a dipping fault's interface trace: the down-dip offset of the trace point it sits on
    (linear along the trace, so top nodes fall on the surface trace exactly); zero beyond
    3 x ``influence`` from every dipping trace and on vertical faults; the wall-normal
    component zero on the walls. Between: the discrete harmonic interpolant (cotangent
    weights; a sparse solve in 2D), which stays within the offsets' range.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    import shapely

    n = len(xy)
    shift = np.zeros((n, 2))
    fixed = np.zeros((n, 2), bool)
    dipping = [fi for fi, f in enumerate(faults) if f.dip != 90.0]
    if not dipping:
        return shift
    node_sets = {fi: np.unique(fault_edges[f.name]) for fi, f in enumerate(faults) if len(fault_edges.get(f.name, ()))}
    for fi in dipping:
        for fj, other in node_sets.items():
            if fj != fi and fi in node_sets and np.intersect1d(node_sets[fi], other).size:
                raise InputError(
                    f"expected dipping fault '{faults[fi].name}' not to cross another fault, found it "
                    f"crossing '{faults[fj].name}' (crossing dipping faults are not supported)"
                )
    for fi, f in enumerate(faults):
        if fi not in node_sets:
            continue
        nodes = node_sets[fi]
        if f.dip != 90.0:
            for line, off in zip(traces[fi], offsets[fi], strict=True):
                ls = shapely.LineString(line)
                on = nodes[shapely.distance(ls, shapely.points(xy[nodes])) < 1e-6 * max(1.0, ls.length)]
                s_node = shapely.line_locate_point(ls, shapely.points(xy[on]))
                s_vert = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
                shift[on, 0] = np.interp(s_node, s_vert, off[:, 0])
                shift[on, 1] = np.interp(s_node, s_vert, off[:, 1])
                fixed[on] = True
        else:
            fixed[nodes] = True  # vertical faults stay vertical
    lines = shapely.MultiLineString([ln for fi in dipping for ln in traces[fi]])
    far = shapely.distance(lines, shapely.points(xy)) >= 3.0 * influence
    fixed[far] = True
    # Columns on the walls stay vertical (walls stay the planes the other lattices give): a
    # trace ending on a wall turns vertical there, which is said.
    x0, y0, x1, y1 = box
    wall = (xy[:, 0] == x0) | (xy[:, 0] == x1) | (xy[:, 1] == y0) | (xy[:, 1] == y1)
    fixed[wall] = True
    shift[wall] = 0.0
    # Cotangent Laplacian (the P1 stiffness of -div grad on the plan-view triangles): a
    # harmonic shift in physical space, so it varies as slowly in the fine triangles near
    # faults as in the coarse ones (unit graph weights would crowd its change where
    # triangles are small). Weights clipped at zero keep the maximum principle.
    p = xy[tri]
    rows, cols, w = [], [], []
    for k in range(3):
        i, j, o = tri[:, (k + 1) % 3], tri[:, (k + 2) % 3], k
        u = p[:, (k + 1) % 3] - p[:, o]
        v = p[:, (k + 2) % 3] - p[:, o]
        cot = np.sum(u * v, axis=1) / np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        rows += [i, j]
        cols += [j, i]
        w += [0.5 * cot, 0.5 * cot]
    A = sp.coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    A.data = np.maximum(A.data, 0.0)
    Lap = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    for c in range(2):
        free = ~fixed[:, c]
        if free.any():
            rhs = -Lap[free][:, ~free] @ shift[~free, c]
            shift[free, c] = spla.spsolve(Lap[free][:, free].tocsc(), rhs)
    return shift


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
