"""The gmsh plumbing the adaptive surface and the hybrid lattice share (gmsh is GPL: an
optional dependency, imported only here and only when a fault mesh is asked for)."""

from __future__ import annotations

import contextlib
import os
import tempfile

import numpy as np

from terramesh.errors import InputError, MeshingError, require


@contextlib.contextmanager
def session(name: str, threads: int = 1):
    """A gmsh model for the duration of a ``with`` block: gmsh initialised if it was not
    (and finalised after), silent, on ``threads`` threads; the model removed afterwards."""
    gmsh = require("gmsh", "gmsh")
    initialized = gmsh.isInitialized()
    if not initialized:
        gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", threads)
        gmsh.model.add(name)
        yield gmsh
    finally:
        if gmsh.isInitialized():
            gmsh.model.remove()
            if not initialized:
                gmsh.finalize()


def threshold_field(gmsh, curves, surfaces, *, size_min: float, size_max: float, distance: float, points=()) -> int:
    """Distance to ``curves``/``surfaces``/``points`` → Threshold: ``size_min`` within half of
    it, linear to ``size_max`` at ``distance``. Returns the field id."""
    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    if points:
        field.setNumbers(dist, "PointsList", list(points))
    field.setNumbers(dist, "CurvesList", list(curves))
    if surfaces:
        field.setNumbers(dist, "SurfacesList", list(surfaces))
    field.setNumber(dist, "Sampling", 200 if not surfaces else 20)
    thr = field.add("Threshold")
    field.setNumber(thr, "InField", dist)
    field.setNumber(thr, "SizeMin", size_min)
    field.setNumber(thr, "SizeMax", size_max)
    field.setNumber(thr, "DistMin", 0.5 * size_min)
    field.setNumber(thr, "DistMax", distance)
    return thr


@contextlib.contextmanager
def with_slope(gmsh, field_id: int, grid, slope_size: float | None, background: float, z_range: tuple):
    """``field_id``, or the minimum of it and the DEM-slope field (:func:`slope_sizes`) when
    ``slope_size`` is given; the field's data file lives as long as the ``with`` block
    (gmsh reads it while meshing)."""
    if slope_size is None:
        yield field_id
        return
    if not slope_size > 0:
        raise InputError(f"expected a positive --slope-size in metres, found {slope_size}")
    tmp = tempfile.NamedTemporaryFile(suffix=".txt", delete=False)
    tmp.close()
    try:
        slope = slope_field(gmsh, grid, slope_sizes(grid, slope_size, background), z_range, tmp.name)
        both = gmsh.model.mesh.field.add("Min")
        gmsh.model.mesh.field.setNumbers(both, "FieldsList", [field_id, slope])
        yield both
    finally:
        os.unlink(tmp.name)


def slope_sizes(grid, slope_size: float, background: float) -> np.ndarray:
    """Target edge length (nx, ny) from the DEM's slope: ``slope_size`` where the ground is
    at 45°, ``slope_size / tan(slope)`` elsewhere, between ``slope_size / 2`` and
    ``background`` (flat ground keeps the background size)."""
    gx, gy = np.gradient(grid.z, grid.x, grid.y)
    tan = np.hypot(gx, gy)
    with np.errstate(divide="ignore"):
        size = np.where(tan > 0, slope_size / tan, np.inf)
    return np.clip(size, 0.5 * slope_size, background)


def slope_field(gmsh, grid, sizes: np.ndarray, z_range: tuple, path) -> int:
    """A gmsh ``Structured`` size field of ``sizes`` on the grid (constant in z over
    ``z_range``), written to ``path`` (gmsh reads the field from a file)."""
    nx, ny = sizes.shape
    z0, z1 = z_range
    dx, dy = (grid.x[-1] - grid.x[0]) / (nx - 1), (grid.y[-1] - grid.y[0]) / (ny - 1)
    vals = np.repeat(sizes.reshape(nx, ny, 1), 2, axis=2)  # innermost index: z
    with open(path, "w") as f:
        f.write(
            f"{float(grid.x[0])!r} {float(grid.y[0])!r} {float(z0)!r}\n{float(dx)!r} {float(dy)!r} "
            f"{float(max(z1 - z0, 1.0))!r}\n{nx} {ny} 2\n"
        )
        np.savetxt(f, vals.reshape(-1, 1), fmt="%.6g")
    fid = gmsh.model.mesh.field.add("Structured")
    gmsh.model.mesh.field.setNumber(fid, "TextFormat", 1)  # before the file name: gmsh reads it then
    gmsh.model.mesh.field.setString(fid, "FileName", str(path))
    gmsh.model.mesh.field.setNumber(fid, "SetOutsideValue", 1)
    gmsh.model.mesh.field.setNumber(fid, "OutsideValue", float(sizes.max()))
    return fid


def structured_field(gmsh, origin, spacing, values: np.ndarray, path) -> int:
    """A gmsh ``Structured`` size field: ``values`` (nx, ny, nz) on the grid of ``origin``
    (3,) and ``spacing`` (3,), trilinear inside, no constraint (1e22) outside; written to
    ``path`` in gmsh's binary layout (3 doubles origin, 3 doubles spacing, 3 ints counts,
    the values with z innermost), which gmsh reads while meshing."""
    with open(path, "wb") as f:
        f.write(np.asarray(origin, "<f8").tobytes() + np.asarray(spacing, "<f8").tobytes())
        f.write(np.asarray(values.shape, "<i4").tobytes())
        f.write(np.ascontiguousarray(values, "<f8").tobytes())
    fid = gmsh.model.mesh.field.add("Structured")
    gmsh.model.mesh.field.setNumber(fid, "TextFormat", 0)
    gmsh.model.mesh.field.setString(fid, "FileName", str(path))
    gmsh.model.mesh.field.setNumber(fid, "SetOutsideValue", 1)
    gmsh.model.mesh.field.setNumber(fid, "OutsideValue", 1e22)
    return fid


def size_options(gmsh, **extra):
    """Sizes from the background field only, and the given algorithm options."""
    opts = {"Mesh.MeshSizeExtendFromBoundary": 0, "Mesh.MeshSizeFromPoints": 0, "Mesh.MeshSizeFromCurvature": 0}
    opts.update(extra)
    for name, v in opts.items():
        gmsh.option.setNumber(name, v)


def nodes(gmsh):
    """(coordinates (n, 3), index: gmsh node tag -> row)."""
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1, -1, np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    return xyz.reshape(-1, 3).copy(), index


def elements(gmsh, index, dim: int, tag: int, etype: int, k: int) -> np.ndarray:
    """Elements of gmsh type ``etype`` (k nodes) on entity (dim, tag), as node rows."""
    out = []
    ets, _, ens = gmsh.model.mesh.getElements(dim, tag)
    for et, en in zip(ets, ens, strict=True):
        if et != etype:
            raise MeshingError(f"expected linear simplices from gmsh, found element type {et}")
        out.append(index[np.asarray(en, np.int64).reshape(-1, k)])
    return np.concatenate(out) if out else np.zeros((0, k), np.int64)
