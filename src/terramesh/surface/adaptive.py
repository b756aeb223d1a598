"""The adaptive top surface (with faults): an unstructured triangulation by gmsh that contains
every fault trace as edges, refined near them (and optionally on steep ground)."""

from __future__ import annotations

import logging

import numpy as np

from terramesh import gmshtools
from terramesh.check.geometry import plan_angles, triangle_areas_xy
from terramesh.errors import InputError
from terramesh.input.grid import Grid
from terramesh.records import index_dtype
from terramesh.surface.record import TAG_TOP, Surface

log = logging.getLogger(__name__)


def adaptive_surface(
    grid: Grid, faults, *, fault_size: float, fault_influence: float, background_size: float | None = None, slope_size: float | None = None
) -> Surface:
    """An unstructured triangulation of the grid's rectangle that contains every fault trace
    as a chain of edges, sized by distance to the faults; elevations bilinear from the DEM.

    gmsh (GPL, the optional extra ``terramesh[gmsh]``) meshes it through its API: the
    rectangle is fragmented by the trace polylines with the OpenCASCADE kernel (so traces
    crossing each other or the border split them conformingly), a Distance field on the
    traces feeds a Threshold field (``fault_size`` on the traces, growing linearly to
    ``background_size`` at ``fault_influence`` from them) and the 2D Frontal-Delaunay
    algorithm fills it.

    Parameters
    ----------
    grid : Grid
    faults : sequence of terramesh.input.faults.Fault
        Traces in the grid's CRS, inside its rectangle.
    fault_size : float
        Edge length on the traces (m).
    fault_influence : float
        Distance from the traces at which the size reaches ``background_size`` (m).
    background_size : float, optional
        Edge length far from the faults (default: the larger of the grid spacing and
        ``fault_size``).
    slope_size : float, optional
        Also refine steep ground: the edge length where the DEM slope is 45°
        (:func:`terramesh.gmshtools.slope_sizes`); the smaller of the two fields applies.
    """
    h_grid = float(max(grid.spacing))
    if not fault_size > 0:
        raise InputError(f"expected a positive --fault-size in metres, found {fault_size}")
    if not fault_influence > 0:
        raise InputError(f"expected a positive --fault-influence in metres, found {fault_influence}")
    big = float(background_size) if background_size is not None else max(h_grid, fault_size)
    if big < fault_size:
        raise InputError(f"expected --background-size >= --fault-size ({fault_size:g} m), found {big:g}")
    x0, x1, y0, y1 = float(grid.x[0]), float(grid.x[-1]), float(grid.y[0]), float(grid.y[-1])
    with gmshtools.session("terramesh_surface") as gmsh:
        occ = gmsh.model.occ
        rect = occ.addRectangle(x0, y0, 0.0, x1 - x0, y1 - y0)
        owners = []  # (fault index, line tag) of every input segment
        for fi, f in enumerate(faults):
            for part in f.parts:
                pts = [occ.addPoint(float(x), float(y), 0.0) for x, y in part]
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    owners.append((fi, occ.addLine(a, b)))
        _, out_map = occ.fragment([(2, rect)], [(1, t) for _, t in owners])
        occ.synchronize()
        curves = {}  # fault index -> set of resulting curve tags
        for (fi, _), pieces in zip(owners, out_map[1:], strict=True):
            curves.setdefault(fi, set()).update(t for d, t in pieces if d == 1)
        all_curves = sorted(set().union(*curves.values())) if curves else []
        thr = gmshtools.threshold_field(gmsh, all_curves, [], size_min=fault_size, size_max=big, distance=fault_influence)
        with gmshtools.with_slope(gmsh, thr, grid, slope_size, big, (-1.0, 1.0)) as size:
            gmsh.model.mesh.field.setAsBackgroundMesh(size)
            gmshtools.size_options(gmsh, **{"Mesh.Algorithm": 6})
            gmsh.model.mesh.generate(2)
        P, index = gmshtools.nodes(gmsh)
        xy = P[:, :2]
        tri = np.concatenate([gmshtools.elements(gmsh, index, 2, t, 2, 3) for _, t in gmsh.model.getEntities(2)])
        edges = {
            faults[fi].name: np.concatenate([gmshtools.elements(gmsh, index, 1, c, 1, 2) for c in sorted(cs)]) for fi, cs in curves.items()
        }
    # Compact (gmsh may keep unused geometry nodes), orient counter-clockwise from above.
    used = np.unique(tri)
    remap = np.full(len(xy), -1, np.int64)
    remap[used] = np.arange(len(used))
    tri = remap[tri]
    xy = xy[used]
    edges = {k: remap[v] for k, v in edges.items()}
    # Snap the border nodes exactly onto the rectangle (OCC round-off would tilt the walls).
    for v, lo, hi in ((xy[:, 0], x0, x1), (xy[:, 1], y0, y1)):
        tol = 1e-9 * max(abs(lo), abs(hi), hi - lo)
        v[np.abs(v - lo) <= tol] = lo
        v[np.abs(v - hi) <= tol] = hi
    tri = np.where((triangle_areas_xy(xy, tri) < 0)[:, None], tri[:, ::-1], tri)
    z = grid.elevation(np.clip(xy, [x0, y0], [x1, y1]))
    idt = index_dtype(len(xy))
    angles = plan_angles(np.column_stack([xy, z]), tri)
    meta = {
        "kind": "adaptive",
        "fault_size": fault_size,
        "fault_influence": fault_influence,
        "background_size": big,
        "slope_size": slope_size,
        "min_angle_deg": float(angles.min()),
        "angle_p1_deg": float(np.percentile(angles.min(axis=1), 1)),
    }
    log.info("adaptive surface: %d nodes, %d triangles, min angle %.1f°", len(xy), len(tri), angles.min())
    return Surface(
        np.column_stack([xy, z]),
        tri.astype(idt),
        np.full(len(tri), TAG_TOP, np.int32),
        None,
        meta,
        {k: v.astype(idt) for k, v in edges.items()},
        crs=grid.crs,
    )
