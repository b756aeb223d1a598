"""Peers run side by side with terramesh in the benchmarks (bench only: gmsh is GPL).

``hxt_block`` meshes the same block as terramesh — the DEM's structured top surface (the
same nodes and triangles), a flat bottom and four vertical walls — with Gmsh's HXT 3-D
mesher, a mesh size of the surface spacing at the top growing linearly with depth. The top
is the DEM's triangulation as a discrete surface, reparametrised and remeshed by gmsh at the
top size (the gmsh "terrain" pattern of its tutorial x2: discrete entities plus built-in
geometry for the walls and bottom).
"""

from __future__ import annotations

import time

import numpy as np


def hxt_block(
    surface_points: np.ndarray, nx: int, ny: int, z_bottom: float, size_top: float, size_growth: float, size_max: float, threads: int = 2
):
    """Mesh the block with HXT.

    Parameters
    ----------
    surface_points : (nx * ny, 3) — node i * ny + j at grid (i, j), x and y ascending
    z_bottom : float — elevation of the flat bottom
    size_top : float — target size at the top (m)
    size_growth : float — size increase per metre of depth below the lowest topography
    size_max : float — cap on the size

    Returns
    -------
    points (n, 3), tets (m, 4) (0-based), seconds (dict: geometry, mesh)
    """
    import gmsh

    t0 = time.perf_counter()
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", threads)
        gmsh.model.add("block")
        P = surface_points.reshape(nx, ny, 3)
        corners = [(0, 0), (nx - 1, 0), (nx - 1, ny - 1), (0, ny - 1)]  # SW SE NE NW
        tag = lambda i, j: i * ny + j + 1  # noqa: E731
        for k, (i, j) in enumerate(corners):
            gmsh.model.addDiscreteEntity(0, k + 1)
            gmsh.model.setCoordinates(k + 1, *P[i, j].tolist())  # the geometric point itself
            gmsh.model.mesh.addNodes(0, k + 1, [tag(i, j)], P[i, j].tolist())
            gmsh.model.mesh.addElementsByType(k + 1, 15, [], [tag(i, j)])  # point element
        # Boundary curves of the top: south and north run west to east, east and west run
        # south to north (element order gives a discrete curve its direction).
        paths = [
            [(i, 0) for i in range(nx)],
            [(nx - 1, j) for j in range(ny)],
            [(i, ny - 1) for i in range(nx)],
            [(0, j) for j in range(ny)],
        ]
        for c, path in enumerate(paths):
            gmsh.model.addDiscreteEntity(1, c + 1, [c + 1, (c + 1) % 4 + 1])
            inner = path[1:-1]
            gmsh.model.mesh.addNodes(1, c + 1, [tag(i, j) for i, j in inner], np.array([P[i, j] for i, j in inner]).ravel().tolist())
            ids = [tag(i, j) for i, j in path]
            gmsh.model.mesh.addElementsByType(c + 1, 1, [], np.column_stack([ids[:-1], ids[1:]]).ravel().tolist())
        gmsh.model.addDiscreteEntity(2, 1, [1, 2, -3, -4])
        I, J = np.meshgrid(np.arange(1, nx - 1), np.arange(1, ny - 1), indexing="ij")
        inner = (I * ny + J).ravel()
        gmsh.model.mesh.addNodes(2, 1, (inner + 1).tolist(), surface_points[inner].ravel().tolist())
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        a = (i * ny + j).ravel()
        tris = np.concatenate([np.column_stack([a, a + ny, a + ny + 1]), np.column_stack([a, a + ny + 1, a + 1])]) + 1
        gmsh.model.mesh.addElementsByType(1, 2, [], tris.ravel().tolist())
        gmsh.model.mesh.reclassifyNodes()
        # Parametrise the discrete entities so built-in CAD walls can hang on them (required
        # for hybrid models); gmsh then remeshes the top at the size field's 'size_top'.
        gmsh.model.mesh.createGeometry()
        geo = gmsh.model.geo
        # Explicit tags above the discrete entities' (1..4) so the two never clash.
        bottom = [geo.addPoint(*P[i, j, :2], z_bottom, tag=101 + k) for k, (i, j) in enumerate(corners)]
        verticals = [geo.addLine(bottom[k], k + 1, tag=101 + k) for k in range(4)]
        lines = [geo.addLine(bottom[k], bottom[(k + 1) % 4], tag=111 + k) for k in range(4)]
        walls = []
        for k, sign in enumerate((-1, -1, 1, 1)):  # south, east, north, west walls
            loop = geo.addCurveLoop([lines[k], verticals[(k + 1) % 4], sign * (k + 1), -verticals[k]], tag=101 + k)
            walls.append(geo.addPlaneSurface([loop], tag=101 + k))
        base = geo.addPlaneSurface([geo.addCurveLoop(lines, tag=111)], tag=111)
        vol = geo.addVolume([geo.addSurfaceLoop([1] + walls + [base], tag=101)], tag=101)
        geo.synchronize()
        # size_top everywhere above the lowest point of the topography, growing below it.
        z_ref = float(surface_points[:, 2].min())
        f = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(f, "F", f"Min({size_top} + {size_growth} * Max({z_ref} - z, 0), {size_max})")
        gmsh.model.mesh.field.setAsBackgroundMesh(f)
        for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
            gmsh.option.setNumber(opt, 0)
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)  # HXT
        gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay for walls and bottom
        t1 = time.perf_counter()
        gmsh.model.mesh.generate(3)
        t2 = time.perf_counter()
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        order = np.argsort(node_tags)
        points = coords.reshape(-1, 3)[order]
        lookup = np.empty(int(node_tags.max()) + 1, np.int64)
        lookup[node_tags[order]] = np.arange(len(order))
        _, _, enodes = gmsh.model.mesh.getElements(3, vol)
        tets = lookup[np.asarray(enodes[0], np.int64).reshape(-1, 4)]
    finally:
        gmsh.finalize()
    return points, tets, {"geometry": t1 - t0, "mesh": t2 - t1}
