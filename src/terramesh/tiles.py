"""Tiled meshing on Dask distributed: ``terramesh mesh DEM --tiles NX NY [--scheduler ADDRESS]``.

The block is cut into NX x NY tiles of the surface grid's node index space, neighbours sharing
their boundary node line. Each tile is one task on a Dask worker, which reads only its DEM
window (rasterio windows; the shared line is the only halo the uniform column lattice needs),
builds the tile's surface, shell and lattice, validates the tile as a block of its own, and
writes its piece ``OUT/OUT_<k>.vtu``. Global ids come from the lattice's index arithmetic (no
gather of points): surface node (i, j) is column ``i ny + j``, its node k is
``column (L + 1) + k``, and tet ``s`` of layer k's prism under triangle h of quad (i, j) is
``(k m + 2 (i (ny - 1) + j) + h) 3 + s`` (m the surface's triangles) — exactly the numbering of
the single-machine lattice (:mod:`terramesh.volume.uniform`). A tile's local numbering is
monotone in the global one, so the lowest-index prism split picks the same tets, and tile
origins at even indices keep the alternating diagonals: pieces conform across tiles by
construction, and the assembled mesh *is* the single-machine mesh, array for array.

Two passes over the tiles: the first (not needed when the driver made the grid) reads each window for the elevations' range (the
layering's reference, the lowest topography, is a global minimum) and refuses nodata; the
second builds. The driver then checks the tiles together ("distributed validation"): every
tile valid, neighbours' interface walls the same triangles in opposite orientation on nodes of
identical coordinates, every global tet and node present once (counts), the union's volume
equal to the exact volume under the whole surface, and the boundary faces (top, bottom, the
block's four walls) gathered into ``OUT/OUT_faces.vtu``. The pieces go into a temporary folder
beside OUT that becomes ``OUT/`` only when every tile and check has passed: a lost worker's tile
is retried by Dask (a piece is written whole or not at all), and a failed run leaves nothing.

The graded lattice (the default) is tiled too: tile bounds are nodes of every level its
plan can reach, pass 1 also gathers each level's bend (the global plan needs their maximum),
and each tile computes the interfaces on a window wider than it by their reach (each one is
bounded over a coarse star by the one above) and cuts them to it — DESIGN.md, "The graded
lattice in tiles".

Scope (refused with a one-line error otherwise): no --faults, --layer, --split-faults or
--points; the outputs a ``.pvtu`` (the workers' pieces) and/or a ``.msh``, gmsh's partitioned
format with each tile a partition, gathered from the pieces on the driver at the end (as
``terramesh export OUT.pvtu OUT.msh --keep-partitions`` writes it: one file needs the whole
mesh on one machine, refused up front if it would not fit). A projected DEM used at its pixel
centres (whole or cropped by ``--bbox``) is read by the workers in windows of the file itself;
a DEM that must be reprojected, resampled or filled (degrees, ``--crs``, ``--spacing``,
``--fill-nodata``) is gridded once by the driver with the
single-machine functions and written to a float64 GeoTIFF beside the output (removed at the
end) whose windows the workers read — a warp of windows would not be bit-identical to the warp
of the whole, and the driver then holds the grid (8 B a node).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import socket
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from terramesh.errors import InputError, MeshingError

log = logging.getLogger(__name__)

#: Seconds to wait for a scheduler given by address before refusing it.
CONNECT_TIMEOUT = 3.0
#: Least quads a tile spans along each axis (tile origins sit at even node indices).
MIN_TILE_CELLS = 2


@dataclass(frozen=True, eq=False)
class TilePlan:
    """What every tile task needs: the DEM window arithmetic and the global layering.

    dem, band, src_crs, z_unit : the raster the workers read (the DEM, or the driver's grid)
    crs_wkt : the mesh CRS (the raster's own, projected)
    col0, row0 : DEM column and row of grid node (0, 0); ``col_step``, ``row_step`` (+1 or -1)
        the DEM step per grid index (grid y ascends, a north-up DEM's rows descend)
    x, y : (nx,), (ny,) grid node coordinates (m), ascending
    ix, iy : (NX + 1,), (NY + 1,) tile boundaries: tile (a, b) holds nodes ix[a]..ix[a+1] x
        iy[b]..iy[b+1] (inclusive; neighbours share the line)
    layering : the global :class:`~terramesh.volume.layering.Layering` (None before pass 1)
    diagonal : the surface's diagonal rule
    folder : where pieces are written (the run's temporary folder), ``name`` their stem
    meta : provenance for every piece
    z_range : (lowest, highest) elevation (m) when the driver knows it (its own grid): pass 1 is
        then not run
    lattice : "uniform" or "graded"
    level_x, level_y : the graded levels' node indices on the whole grid, the deepest level the
        plan can reach and the one below it (for its bend); tile bounds are nodes of them all
    bends : per level, the largest difference between its terrain and the next level's (m),
        gathered in pass 1 (or from the driver's grid); ``graded`` the global
        :class:`~terramesh.volume.graded.Plan` made from them, ``flatten_depth`` its flattening (m)
    """

    dem: str
    band: int
    src_crs: str | None
    z_unit: str | None
    crs_wkt: str
    col0: int
    row0: int
    col_step: int
    row_step: int
    x: np.ndarray
    y: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    diagonal: str = "alternating"
    layering: object = None
    folder: str = ""
    name: str = ""
    material: str = "rock"
    meta: dict | None = None
    z_range: tuple | None = None
    lattice: str = "uniform"
    level_x: tuple = ()
    level_y: tuple = ()
    bends: tuple | None = None
    graded: object = None
    flatten_depth: float | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.x), len(self.y)

    @property
    def spacing(self) -> float:
        """The grid's smaller mean node spacing (m), as the single-machine run takes it."""
        return _spacing(self.x, self.y)

    @property
    def tiles(self) -> list[tuple[int, int]]:
        """(a, b) of every tile, piece order (k = a NY + b)."""
        return [(a, b) for a in range(len(self.ix) - 1) for b in range(len(self.iy) - 1)]


def tile_bounds(n_nodes: int, n_tiles: int, axis: str, step: int = MIN_TILE_CELLS) -> np.ndarray:
    """Node index bounds of ``n_tiles`` tiles along an axis of ``n_nodes`` nodes: near-equal,
    every inner bound a multiple of ``step`` (even: the alternating diagonals' parity; for the
    graded lattice a node of its coarsest level of even parity), each tile at least
    max(:data:`MIN_TILE_CELLS`, ``step``) quads wide.

    Raises
    ------
    InputError
        More tiles than the axis has room for.
    """
    cells = n_nodes - 1
    least = max(MIN_TILE_CELLS, step)
    most = cells // least
    why = "whole coarse cells of the graded lattice" if step > MIN_TILE_CELLS else "as the shared node line its neighbours need"
    if not (isinstance(n_tiles, int) and 1 <= n_tiles <= most):
        raise InputError(
            f"expected between 1 and {max(most, 1)} tiles along {axis} for a grid of {n_nodes} nodes (each tile at least "
            f"{least} cells wide, {why}), found {n_tiles}"
        )
    inner = step * np.round(np.arange(1, n_tiles) * cells / n_tiles / step).astype(np.int64)
    bounds = np.r_[0, inner, cells]
    if np.any(np.diff(bounds) < least):
        raise InputError(f"expected tiles at least {least} cells wide along {axis}, found {n_tiles} tiles on {cells} cells")
    return bounds


def plan_tiles(config, tiles: tuple[int, int], folder: Path, name: str, grid_file: Path) -> TilePlan:
    """Check the run can be tiled and lay out the tiles: from the DEM's header alone when its
    pixel centres are the grid (a projected DEM, no --spacing, --crs of another CRS or
    --fill-nodata), else from the grid the driver makes once (:func:`_warped_plan`)."""
    from rasterio.errors import RasterioError

    from terramesh.input.crs import horizontal, parse_crs
    from terramesh.input.dem import (
        contained,
        georeferenced,
        heights_unit,
        is_points_file,
        open_raster,
        pixel_centres,
        raster_band,
        raster_file,
        source_crs,
    )
    from terramesh.input.grid import crop_region, pixel_span

    refused = [
        (config.faults, "--faults"),
        (config.layer, "--layer"),
        (config.split_faults, "--split-faults"),
        (config.points if config.points is not None else is_points_file(config.dem or ""), "control points"),
        (not config.validate, "--no-validate"),  # (each tile's validation is part of the distributed checks)
    ]
    given = [flag for on, flag in refused if on]
    if given:
        raise InputError(
            f"expected --tiles without {', '.join(given)} (tiled runs mesh a DEM on the graded or uniform lattice, without "
            "faults or layers yet), found them together"
        )
    from terramesh.pipeline import resolve_lattice

    resolve_lattice(config)  # (the lattice's own option checks, as on one machine)
    path = Path(config.dem or "")
    if raster_file(config.dem or "") is None:
        raise InputError(f"expected a DEM file, found nothing at '{path}'")
    try:
        with open_raster(str(config.dem)) as ds:
            contained(ds, path)
            georeferenced(ds.transform, path)
            transform, rows, cols = ds.transform, ds.height, ds.width
            crs = source_crs(ds.crs, config.src_crs, path)
            band = raster_band(ds.count, config.band, path)
            band_unit = ds.units[band - 1] if ds.units else None
    except RasterioError as exc:
        raise InputError(f"expected a raster GDAL can read at '{path}', found an unreadable file ({exc})") from None
    if transform.b != 0 or transform.d != 0:
        raise InputError(f"expected a north-up raster without rotation, found transform {tuple(transform)[:6]}")
    if rows < 2 or cols < 2:
        raise InputError(f"expected a DEM of at least 2 x 2 pixels, found {rows} x {cols} in '{path}'")
    xc, yc = pixel_centres(transform, (rows, cols))
    # The pixels the single-machine grid keeps (the whole DEM, or --bbox's), by its own rule.
    _, _, dst, region, _ = crop_region(xc, yc, crs, config.bbox, config.bbox_crs, config.crs, say=False)
    if crs.is_geographic or not dst.equals(crs) or config.spacing is not None or config.fill_nodata:
        return _warped_plan(config, tiles, folder, name, grid_file)  # (its gridding says what the CRS needs)
    crop_region(xc, yc, crs, config.bbox, config.bbox_crs, config.crs)  # (said here: the DEM's own CRS, e.g. Web Mercator's stretch)
    _, z_unit = heights_unit(band_unit, path, config.z_unit, crs)  # (settled and said here, once: each worker reads in it)
    ci, ri = pixel_span(xc, yc, region, max(abs(transform.a), abs(transform.e)))
    c_lo, c_hi, r_lo, r_hi = int(ci.min()), int(ci.max()), int(ri.min()), int(ri.max())
    col_step, row_step = (1 if transform.a > 0 else -1), (1 if transform.e > 0 else -1)
    x, y = xc[c_lo : c_hi + 1], yc[r_lo : r_hi + 1]
    x = x if col_step > 0 else x[::-1]
    y = y if row_step > 0 else y[::-1]
    return _layout(
        config, tiles, folder, name, dem=str(path), band=band, src_crs=config.src_crs, z_unit=z_unit,
        crs_wkt=horizontal(parse_crs(crs)).to_wkt(),
        col0=c_lo if col_step > 0 else c_hi, row0=r_lo if row_step > 0 else r_hi, col_step=col_step, row_step=row_step, x=x, y=y,
    )  # fmt: skip


def _layout(config, tiles, folder: Path, name: str, **raster) -> TilePlan:
    """The plan of ``tiles`` over a raster's grid (``raster``: the :class:`TilePlan` fields of
    the file the workers read and of its grid). For the graded lattice every tile bound is a
    node of each level the plan can reach, of even parity on the deepest (so a tile's levels,
    diagonals and transition cells are the whole grid's)."""
    nx, ny = len(raster["x"]), len(raster["y"])
    lattice = config.lattice or "graded"  # (no faults here: the single-machine default)
    step, level_x, level_y = MIN_TILE_CELLS, (), ()
    if lattice == "graded":
        from terramesh.volume.graded import level_lists

        deepest = _deepest_level(config, raster["x"], raster["y"])
        level_x, level_y = (tuple(a) for a in level_lists(nx, ny, deepest + 2))
        step = 2 ** (min(deepest, len(level_x) - 1) + 1)
    ix = tile_bounds(nx, int(tiles[0]), "x", step)
    iy = tile_bounds(ny, int(tiles[1]), "y", step)
    for bounds, lists, axis in ((ix, level_x, "x"), (iy, level_y, "y")):
        off = [int(b) for b in bounds if not all(np.isin(b, lv) for lv in lists)]
        if off:
            raise InputError(
                f"expected tile bounds on the graded lattice's coarse nodes along {axis}, found {off} in the grid's irregular "
                "last cells; give fewer --tiles"
            )
    return TilePlan(
        ix=ix, iy=iy, diagonal=config.diagonal, folder=str(folder), name=name, material=config.material,
        lattice=lattice, level_x=level_x, level_y=level_y, **raster,
    )  # fmt: skip


def _spacing(x: np.ndarray, y: np.ndarray) -> float:
    """min(Grid.spacing) of a grid of node coordinates ``x``, ``y`` (m)."""
    return min(float(np.mean(np.diff(x))), float(np.mean(np.diff(y))))


def _deepest_level(config, x: np.ndarray, y: np.ndarray) -> int:
    """The deepest level the graded plan can reach under ``--max-size`` (its rule: the spacing
    doubles while twice it is at most the largest size)."""
    from terramesh.volume.graded import MAX_SIZE_FACTOR

    h = _spacing(x, y)
    largest = MAX_SIZE_FACTOR * h if config.max_size is None else config.max_size
    t, level = h, 0
    while 2 * t <= largest and level < 62:
        t, level = 2 * t, level + 1
    return level


def _warped_plan(config, tiles, folder: Path, name: str, grid_file: Path) -> TilePlan:
    """The tiles of a grid the driver makes with the single-machine functions — reprojected,
    resampled or filled as ``config`` asks (``pipeline.grid_for``) — written to ``grid_file``
    (float64 GeoTIFF, row j = grid row j, so nothing is flipped) for the workers to read in
    windows. A warp of windows would not be bit-identical to the warp of the whole; this grid is
    the single-machine run's own, exactly."""
    import rasterio
    from affine import Affine

    from terramesh.pipeline import grid_for, read_source

    grid = grid_for(config, read_source(config))
    nx, ny = grid.shape
    dx, dy = grid.spacing
    transform = Affine(dx, 0.0, float(grid.x[0]) - dx / 2, 0.0, dy, float(grid.y[0]) - dy / 2)  # (south-up: row j is y[j])
    profile = dict(driver="GTiff", width=nx, height=ny, count=1, dtype="float64", crs=grid.crs.to_wkt(), transform=transform)
    with rasterio.open(grid_file, "w", **profile) as dst:
        dst.write(np.ascontiguousarray(grid.z.T), 1)  # (rows y, columns x)
    plan = _layout(
        config, tiles, folder, name, dem=str(grid_file), band=1, src_crs=grid.crs.to_wkt(), z_unit="m", crs_wkt=grid.crs.to_wkt(),
        col0=0, row0=0, col_step=1, row_step=1, x=np.asarray(grid.x), y=np.asarray(grid.y),
        z_range=(float(grid.z.min()), float(grid.z.max())),  # (the grid is here: no pass over it)
    )  # fmt: skip
    if plan.lattice == "graded":
        from terramesh.volume.graded import level_bend

        lx, ly = plan.level_x, plan.level_y
        plan = replace(plan, bends=tuple(level_bend(grid.z, lx[k], ly[k], lx[k + 1], ly[k + 1]) for k in range(len(lx) - 1)))
    return plan


def read_tile(plan: TilePlan, a: int, b: int) -> np.ndarray:
    """The elevations (m) of tile (a, b)'s nodes, (ni, nj), from its DEM window only.

    Raises
    ------
    InputError
        Nodata in the window (named by its grid rows and columns).
    """
    return read_window(plan, int(plan.ix[a]), int(plan.ix[a + 1]), int(plan.iy[b]), int(plan.iy[b + 1]), (a, b))


def read_window(plan: TilePlan, i0: int, i1: int, j0: int, j1: int, tile: tuple) -> np.ndarray:
    """The elevations (m) of grid nodes i0..i1 x j0..j1, (i1 - i0 + 1, j1 - j0 + 1), read
    from that window of the raster only (``tile``: whose window, for the error)."""
    import rasterio
    from rasterio.windows import Window

    from terramesh.input.dem import read_band, z_scale

    c_lo = min(plan.col0 + plan.col_step * i0, plan.col0 + plan.col_step * i1)
    r_lo = min(plan.row0 + plan.row_step * j0, plan.row0 + plan.row_step * j1)
    with rasterio.open(plan.dem) as ds:
        values, _ = read_band(ds, plan.band, Window(c_lo, r_lo, i1 - i0 + 1, j1 - j0 + 1))
    scale, _ = z_scale(None, plan.dem, plan.z_unit)  # (plan.z_unit: the unit the driver settled on, from the band or the CRS)
    values = values * scale
    z = values.T  # (cols, rows) as the grid's (x, y)
    if plan.col_step < 0:
        z = z[::-1, :]
    if plan.row_step < 0:
        z = z[:, ::-1]
    bad = ~np.isfinite(z)
    if bad.any():
        i, j = np.nonzero(bad)
        raise InputError(
            f"expected elevations in every DEM cell the mesh needs, found {int(bad.sum())} nodata cells in tile {tuple(tile)}'s "
            f"window (grid columns {i0 + i.min()}..{i0 + i.max()}, rows {j0 + j.min()}..{j0 + j.max()}); crop them out or fill them first"
        )
    return np.ascontiguousarray(z)


def _window(lo: int, hi: int, n: int, halo: int, step: int, lists: tuple) -> tuple[int, int]:
    """Node bounds of a window reaching ``halo`` intervals beyond lo..hi on an axis of ``n``
    nodes, its ends multiples of ``step`` on every level of ``lists`` (else the axis's ends)."""
    e0 = max(0, (lo - halo) // step * step)
    e1 = min(-(-(hi + halo) // step) * step, n - 1)
    if not all(np.isin(e0, lv) for lv in lists):
        e0 = 0
    if not all(np.isin(e1, lv) for lv in lists):
        e1 = n - 1
    return int(e0), int(e1)


def _within(lists: tuple, lo: int, hi: int) -> list:
    """Each level's node indices within lo..hi, from lo."""
    return [lv[(lv >= lo) & (lv <= hi)] - lo for lv in map(np.asarray, lists)]


def tile_survey(plan: TilePlan, a: int, b: int) -> tuple[float, float, tuple]:
    """Pass 1 of a graded run: tile (a, b)'s lowest and highest elevation (m) and, per level,
    the largest difference on its nodes between the terrain as that level and the next see it
    (m), from a window one coarse cell of the next level wider (the interpolation's reach)."""
    from terramesh.volume.graded import level_bend

    i0, i1, j0, j1 = int(plan.ix[a]), int(plan.ix[a + 1]), int(plan.iy[b]), int(plan.iy[b + 1])
    lx, ly = plan.level_x, plan.level_y
    halo = 2 ** (len(lx) + 1)
    e0, e1 = _window(i0, i1, len(plan.x), halo, halo, lx)
    f0, f1 = _window(j0, j1, len(plan.y), halo, halo, ly)
    z = read_window(plan, e0, e1, f0, f1, (a, b))
    wx, wy = _within(lx, e0, e1), _within(ly, f0, f1)
    bends = []
    for k in range(len(lx) - 1):
        at = (np.searchsorted(wx[k], [i0 - e0, i1 - e0]), np.searchsorted(wy[k], [j0 - f0, j1 - f0]))
        bends.append(level_bend(z, wx[k], wy[k], wx[k + 1], wy[k + 1], at=at))
    tile = z[i0 - e0 : i1 - e0 + 1, j0 - f0 : j1 - f0 + 1]
    return float(tile.min()), float(tile.max()), tuple(bends)


def tile_range(plan: TilePlan, a: int, b: int) -> tuple[float, float]:
    """Pass 1: the lowest and highest elevation of tile (a, b) (m)."""
    z = read_tile(plan, a, b)
    return float(z.min()), float(z.max())


def _global_ids(plan: TilePlan, a: int, b: int, L: int, n_tets: int):
    """The global node ids of a tile's nodes (local order) and of its tets (local order)."""
    nx, ny = plan.shape
    i0, j0 = int(plan.ix[a]), int(plan.iy[b])
    ni, nj = int(plan.ix[a + 1]) - i0 + 1, int(plan.iy[b + 1]) - j0 + 1
    _, _, column = _columns(ni, nj, i0, j0, ny)
    nodes = (column[:, None] * (L + 1) + np.arange(L + 1)).ravel()
    tets = _prism_ids(0, _triangle_ids(ni, nj, i0, j0, ny), 2 * (nx - 1) * (ny - 1), L)
    if len(tets) != n_tets:
        raise MeshingError(f"expected {len(tets)} tets in tile ({a}, {b}), found {n_tets}")
    return nodes, tets


def _columns(ni: int, nj: int, i0: int, j0: int, ny: int):
    """Grid indices (I, J) and global column ``I ny + J`` of the nodes of an ni x nj sub-grid
    whose first node is (i0, j0) of a grid ``ny`` nodes along y, in the sub-grid's order."""
    il, jl = np.divmod(np.arange(ni * nj, dtype=np.int64), nj)
    I, J = il + i0, jl + j0
    return I, J, I * ny + J


def _triangle_ids(ni: int, nj: int, i0: int, j0: int, ny: int) -> np.ndarray:
    """Global index ``2 (i (ny - 1) + j) + h`` of each triangle of that sub-grid (two a quad,
    quad-major: the structured triangulations' order, local and global alike)."""
    _, _, q = _columns(ni - 1, nj - 1, i0, j0, ny - 1)
    return (2 * q[:, None] + np.arange(2)).ravel()


def _prism_ids(first: int, p: np.ndarray, m: int, layers: int) -> np.ndarray:
    """Global ids of the split prisms' tets over triangles ``p`` (global indices among ``m``)
    in ``layers`` layers, layer-major, three a prism: ``first + (k m + p) 3 + s``."""
    k = np.arange(layers, dtype=np.int64)[:, None]
    return (first + ((k * m + p[None, :])[:, :, None] * 3 + np.arange(3))).ravel()


def _owner_piece(plan: TilePlan, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The lowest piece holding grid node (i, j): a node on a tile line belongs to both sides."""
    a = np.maximum(np.searchsorted(plan.ix, i, side="left") - 1, 0)
    b = np.maximum(np.searchsorted(plan.iy, j, side="left") - 1, 0)
    return a * (len(plan.iy) - 1) + b


def build_tile(plan: TilePlan, a: int, b: int) -> dict:
    """Pass 2 on a worker: tile (a, b)'s lattice, validated, written as its piece.

    Returns the tile's summary for the driver: sizes, validation, volume, quality, its
    interface walls and its share of the block's boundary faces (global ids), peak memory."""
    import resource

    from terramesh.check import validate
    from terramesh.check.geometry import volume_under
    from terramesh.check.topology import marked
    from terramesh.records import TAG_IDS

    t0 = time.perf_counter()
    i0, i1, j0, j1 = int(plan.ix[a]), int(plan.ix[a + 1]), int(plan.iy[b]), int(plan.iy[b + 1])
    if plan.lattice == "graded":
        mesh, grid, surface, gn, gt, ci, cj = _graded_tile(plan, a, b)
        shell = None  # (the graded lattice's walls are not the uniform shell's)
    else:
        mesh, grid, surface, shell, gn, gt, ci, cj = _uniform_tile(plan, a, b)
    stages = {"build": time.perf_counter() - t0}
    k = a * (len(plan.iy) - 1) + b
    # Ghosts: nodes a lower piece holds too (its copy is the owner's).
    ghost = (_owner_piece(plan, ci, cj) < k).astype(np.uint8)
    piece = replace(mesh, boundary_faces=np.zeros((0, 3), np.int64), face_tags=np.zeros(0, np.int32), meta=dict(plan.meta or {}))
    name = f"{plan.name}_{k}.vtu"
    # The piece is written on a thread while the tile is validated (past the worker's page
    # cache, export._direct: the thread mostly waits for the device, so the core is the
    # validation's), as a single-machine run writes beside its validation; vtu.write places
    # the piece whole, so a retried tile replaces it and never mixes with it, and a tile that
    # fails takes the run's folder with it.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="terramesh-piece") as pool:
        writing = pool.submit(_write_piece, piece, Path(plan.folder) / name, {"GlobalNodeId": gn, "vtkGhostType": ghost}, gt)
        report = validate(mesh, shell=shell, grid=grid)
        stages["validate"] = report.stats["seconds"]
        # Faces: the tile's walls on the block's walls, top and bottom go to the faces file;
        # the walls on tile lines are the interfaces its neighbours must match.
        F, tags = np.asarray(mesh.boundary_faces), np.asarray(mesh.face_tags)
        inner = {
            TAG_IDS["west"]: i0 > 0,
            TAG_IDS["east"]: i1 < len(plan.x) - 1,
            TAG_IDS["south"]: j0 > 0,
            TAG_IDS["north"]: j1 < len(plan.y) - 1,
        }
        on_line = np.zeros(len(F), bool)
        interfaces = {}
        for tag, is_inner in inner.items():
            sel = tags == tag
            if is_inner:
                on_line |= sel
                nodes = marked(F[sel], mesh.n_points)
                interfaces[int(tag)] = {"faces": gn[F[sel]], "nodes": gn[nodes], "xyz": np.take(mesh.points, nodes, axis=0)}
        keep = ~on_line
        outer = F[keep]
        used = marked(outer, mesh.n_points)
        stages["write"] = writing.result()
    q = report.stats.get("quality", {})
    return {
        "tile": (a, b),
        "piece": k,
        "name": name,
        "nodes": mesh.n_points,
        "owned_nodes": int(np.count_nonzero(ghost == 0)),
        "tets": mesh.n_tets,
        "valid": report.valid,
        "failed": [c for c, v in report.checks.items() if not v.passed],
        "volume": float(report.stats["volume"]),
        "exact_volume": volume_under(surface.points, surface.triangles, plan.layering.z_bottom),
        "min_dihedral_deg": q.get("min_dihedral_deg"),
        "below": {d: f * mesh.n_tets for d, f in q.get("fraction_below_deg", {}).items()},
        "faces": gn[outer],
        "face_tags": tags[keep],
        "face_nodes": gn[used],
        "face_xyz": np.take(mesh.points, used, axis=0),
        "interfaces": interfaces,
        "seconds": time.perf_counter() - t0,
        "stages": stages,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def _write_piece(piece, path: Path, point_data: dict, cell_ids: np.ndarray) -> float:
    """A tile's piece (the volume only, its ids as VTK's global ids), past the page cache; its
    seconds."""
    from terramesh.export import vtu

    t = time.perf_counter()
    vtu.write(piece, path, overwrite=True, point_data=point_data, cell_data={"GlobalCellId": cell_ids}, faces=False, direct=True)
    return time.perf_counter() - t


def _uniform_tile(plan: TilePlan, a: int, b: int):
    """Tile (a, b)'s uniform lattice: (mesh, grid, surface, shell, global node ids, global tet
    ids, grid column i and j of each node)."""
    from terramesh.input.grid import Grid
    from terramesh.surface import triangulate_surface
    from terramesh.volume.shell import close_shell
    from terramesh.volume.uniform import tetrahedralize

    i0, i1, j0, j1 = int(plan.ix[a]), int(plan.ix[a + 1]), int(plan.iy[b]), int(plan.iy[b + 1])
    z = read_tile(plan, a, b)
    grid = Grid(plan.x[i0 : i1 + 1], plan.y[j0 : j1 + 1], z, plan.crs_wkt, {"resampling": "none (pixel centres)"})
    surface = triangulate_surface(grid, diagonal=plan.diagonal)
    shell = close_shell(surface, plan.layering)
    mesh = tetrahedralize(shell, materials={1: plan.material})
    L = plan.layering.n_layers
    gn, gt = _global_ids(plan, a, b, L, mesh.n_tets)
    ci, cj = np.divmod(np.arange(mesh.n_points) // (L + 1), j1 - j0 + 1)
    return mesh, grid, surface, shell, gn, gt, ci + i0, cj + j0


def _graded_tile(plan: TilePlan, a: int, b: int):
    """Tile (a, b)'s graded lattice: the interfaces computed on a window wider than the tile by
    their reach (:func:`~terramesh.volume.graded.interface_reach`, each interface's minimum
    over a star of the one above) and cut to the tile, so they are the whole grid's there bit
    for bit; the lattice built on the tile's levels (its bounds are nodes of every level).

    Returns (mesh, grid, surface, global node ids, global tet ids, grid column i and j of
    each node).

    Raises
    ------
    InputError
        A transition cell of the tile needs the cone fallback (its centre node's global id
        would depend on every tile's fallbacks: not numbered in tiles yet).
    """
    from terramesh.input.grid import Grid
    from terramesh.surface import triangulate_surface
    from terramesh.volume.graded import Plan, graded_lattice, interface_reach, interfaces

    gp = plan.graded
    i0, i1, j0, j1 = int(plan.ix[a]), int(plan.ix[a + 1]), int(plan.iy[b]), int(plan.iy[b + 1])
    step = 2 ** (int(gp.levels.max()) + 1)  # (window ends of even parity on the deepest level)
    halo = interface_reach(gp)
    e0, e1 = _window(i0, i1, len(plan.x), halo, step, tuple(gp.xi))
    f0, f1 = _window(j0, j1, len(plan.y), halo, step, tuple(gp.yi))
    z = read_window(plan, e0, e1, f0, f1, (a, b))
    wx, wy = _within(gp.xi, e0, e1), _within(gp.yi, f0, f1)
    Zw = interfaces(z, Plan(gp.depths, gp.levels, wx, wy), z_ref=plan.layering.z_ref, flatten_depth=plan.flatten_depth)
    tx, ty = _within(gp.xi, i0, i1), _within(gp.yi, j0, j1)
    cut = []
    for k, lv in enumerate(gp.levels.tolist()):
        p0 = int(np.searchsorted(wx[lv], i0 - e0))
        q0 = int(np.searchsorted(wy[lv], j0 - f0))
        cut.append(Zw[k][p0 : p0 + len(tx[lv]), q0 : q0 + len(ty[lv])])
    grid = Grid(plan.x[i0 : i1 + 1], plan.y[j0 : j1 + 1], cut[0], plan.crs_wkt, {"resampling": "none (pixel centres)"})
    surface = triangulate_surface(grid, diagonal=plan.diagonal)
    tplan = Plan(gp.depths, gp.levels, tx, ty)
    mesh = graded_lattice(
        surface, tplan, z_ref=plan.layering.z_ref, flatten_depth=plan.flatten_depth, materials={1: plan.material}, levels=cut
    )
    coned = int(sum(mesh.lattice.info["coned_cells"]))
    if coned:
        raise InputError(
            f"expected transition cells the graded template fills, found {coned} in tile ({a}, {b}) needing the cone fallback "
            "(steep relief over a thin layer), which tiled runs do not number yet; mesh this DEM on one machine or with "
            "--lattice uniform"
        )
    gn, gt, ci, cj = _graded_ids(gp, tx, ty, i0, j0, mesh.n_tets)
    return mesh, grid, surface, gn, gt, ci, cj


def _runs(gp) -> list:
    """(level, interfaces) of each run of consecutive interfaces on one level."""
    from terramesh.volume.graded import plan_runs

    return [(int(gp.levels[ks[0]]), len(ks)) for ks in plan_runs(gp)]


def _graded_counts(gp) -> dict:
    """The whole graded lattice's nodes, tets and boundary faces (no cone fallback), and each
    run's first node and tet and each transition's first tet, by the numbering of
    :func:`terramesh.volume.graded.graded_lattice`: runs' nodes, then runs' prisms, then the
    transitions' tets."""
    runs = _runs(gp)
    N = [(len(gp.xi[lv]), len(gp.yi[lv])) for lv, _ in runs]
    tri = [2 * (nx - 1) * (ny - 1) for nx, ny in N]
    node0 = np.cumsum([0] + [nx * ny * n for (nx, ny), (_, n) in zip(N, runs, strict=True)]).tolist()
    tet0 = np.cumsum([0] + [3 * m * (n - 1) for m, (_, n) in zip(tri, runs, strict=True)]).tolist()
    trans0 = [tet0[-1]]
    faces = tri[0] + tri[-1] + sum(4 * ((nx - 1) + (ny - 1)) * (n - 1) for (nx, ny), (_, n) in zip(N, runs, strict=True))
    for r in range(len(runs) - 1):
        (fx, fy), (cx, cy) = N[r], N[r + 1]
        trans0.append(trans0[-1] + tri[r] + (cx - 1) * (fy - 1) + (cy - 1) * (fx - 1) + 2 * (cx - 1) * (cy - 1))
        faces += 2 * ((fx - 1) + (fy - 1)) + 2 * ((cx - 1) + (cy - 1))
    return {"nodes": node0[-1], "tets": trans0[-1], "faces": faces, "node0": node0, "tet0": tet0, "trans0": trans0, "runs": runs}


def _graded_ids(gp, tx: list, ty: list, i0: int, j0: int, n_tets: int):
    """Global ids of a graded tile's nodes and tets (local order), and the grid column of each
    node: index arithmetic on the whole lattice's levels, mirroring its construction order
    (:func:`terramesh.volume.graded._graded_parts`: runs' nodes; runs' prisms, layer-major;
    each transition's template — one tet per fine top triangle, then per span and step the
    edges of the lines x = mx, then of y = my, then two per coarse quad's bottom)."""
    c = _graded_counts(gp)
    runs = c["runs"]
    nodes, ci, cj, tets = [], [], [], []
    off = [(int(np.searchsorted(gp.xi[lv], i0)), int(np.searchsorted(gp.yi[lv], j0))) for lv, _ in runs]

    def tri_ids(r):  # global index of each of the tile's triangles of run r's level
        lv = runs[r][0]
        return _triangle_ids(len(tx[lv]), len(ty[lv]), *off[r], len(gp.yi[lv]))

    for r, (lv, n) in enumerate(runs):
        I, J, col = _columns(len(tx[lv]), len(ty[lv]), *off[r], len(gp.yi[lv]))
        nodes.append(c["node0"][r] + (col[:, None] * n + np.arange(n)).ravel())
        ci.append(np.repeat(np.asarray(gp.xi[lv])[I], n))
        cj.append(np.repeat(np.asarray(gp.yi[lv])[J], n))
        if n > 1:
            tets.append(_prism_ids(c["tet0"][r], tri_ids(r), 2 * (len(gp.xi[lv]) - 1) * (len(gp.yi[lv]) - 1), n - 1))
    for r in range(len(runs) - 1):
        tets += _transition_ids(gp, runs[r][0], tx, ty, off[r + 1], c["trans0"][r], tri_ids(r))
    tets = np.concatenate(tets) if tets else np.zeros(0, np.int64)
    if len(tets) != n_tets:
        raise MeshingError(f"expected {len(tets)} tets in the tile at ({i0}, {j0}), found {n_tets}")
    return np.concatenate(nodes), tets, np.concatenate(ci), np.concatenate(cj)


def _transition_ids(gp, lv: int, tx: list, ty: list, coff: tuple, base: int, top: np.ndarray) -> list:
    """Global ids of a tile's tets of the transition under level ``lv`` (first tet ``base``;
    ``top``: the global ids of the tile's fine triangles; ``coff``: the tile's first coarse
    node), in :func:`terramesh.volume.graded._template_tets`'s order."""
    fxg, fyg = np.searchsorted(gp.xi[lv], gp.xi[lv + 1]), np.searchsorted(gp.yi[lv], gp.yi[lv + 1])
    sxg, syg = np.diff(fxg), np.diff(fyg)
    NCx, NCy = len(sxg), len(syg)
    ncx, ncy = len(tx[lv + 1]) - 1, len(ty[lv + 1]) - 1
    sx, sy = sxg[coff[0] : coff[0] + ncx], syg[coff[1] : coff[1] + ncy]
    Il, Jl = np.divmod(np.arange(ncx * ncy, dtype=np.int64), ncy)
    I, J = Il + coff[0], Jl + coff[1]
    m = 2 * (len(gp.xi[lv]) - 1) * (len(gp.yi[lv]) - 1)
    out = [base + top]
    start = base + m
    for spans_g, spans_t, along_y in ((syg, sy, True), (sxg, sx, False)):
        first = start
        for span in np.unique(spans_t):
            same = spans_g == span
            rank = np.cumsum(same) - same  # (cells of this span before each index)
            count = int(same.sum())
            before = int(sum(int(u) * int((spans_g == u).sum()) for u in np.unique(spans_g) if u < span))
            g = (spans_t[Jl] if along_y else spans_t[Il]) == span
            if along_y:
                pos, block, per = I[g] * count + rank[J[g]], NCx * count, NCx
            else:
                pos, block, per = rank[I[g]] * NCy + J[g], NCy * count, NCy
            for j in range(int(span)):
                out.append(first + before * per + j * block + pos)
        start += (NCx * int(syg.sum())) if along_y else (NCy * int(sxg.sum()))
    out.append(start + _triangle_ids(ncx + 1, ncy + 1, *coff, NCy + 1))  # (the coarse quads' two bottom triangles)
    return out


class _Client:
    """A Dask client on the scheduler at ``address`` (refused within :data:`CONNECT_TIMEOUT`
    if none answers), or on a :class:`distributed.LocalCluster` of ``workers`` single-threaded
    processes (default: one per core); closed, with its cluster, on exit."""

    def __init__(self, address: str | None, workers: int | None):
        self.address, self.workers = address, workers
        self.client = self.cluster = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        if self.address:
            try:
                self.client = Client(self.address, timeout=f"{CONNECT_TIMEOUT}s")
            except (OSError, TimeoutError) as exc:
                raise InputError(
                    f"expected a Dask scheduler at '{self.address}', found none answering within {CONNECT_TIMEOUT:g} s "
                    f"({type(exc).__name__}); start one (dask scheduler) or drop --scheduler for a local cluster"
                ) from None
            return self.client
        n = (os.cpu_count() or 1) if self.workers is None else self.workers
        import dask

        # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536 (against fragmentation in
        # long-lived workers): glibc then hands every freed block back to the kernel and the next
        # stage faults it in again — 2.4 of a tile's 3.4 s were system time at 15 M tets. With
        # glibc's own thresholds, as a single-machine run has them (the stages still trim:
        # resources.release_freed_memory), the same tile takes 2.1 s, 0.05 GB more a worker.
        unset = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
        with dask.config.set(unset):  # (read when the workers' processes are spawned: here)
            # One thread a worker, its kernels too: the workers share the cores.
            self.cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # (any free port: a second run beside this one says nothing)
                silence_logs=logging.CRITICAL,  # (a tile's error reaches the user once, as one line)
                env={"TERRAMESH_THREADS": "1", "OMP_NUM_THREADS": "1"},
            )
        self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


@dataclass(frozen=True, eq=False)
class TiledResult:
    """A tiled run: the global sizes, the distributed checks and the tiles' summaries."""

    files: list
    nodes: int
    tets: int
    checks: dict
    tiles: list
    seconds: dict
    min_dihedral_deg: float
    below: dict
    workers: int

    @property
    def valid(self) -> bool:
        return all(c["passed"] for c in self.checks.values())


def _canonical(faces: np.ndarray, flip: bool = False) -> np.ndarray:
    """Oriented triangles (k, 3) as rows starting at their lowest id (orientation kept, or
    reversed with ``flip``), sorted: equal arrays mean the same oriented faces."""
    f = np.asarray(faces, np.int64)
    if flip:
        f = f[:, [0, 2, 1]]
    r = np.argmin(f, axis=1)
    idx = (r[:, None] + np.arange(3)) % 3
    f = np.take_along_axis(f, idx, axis=1)
    return f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))] if len(f) else f


def _interfaces_match(plan: TilePlan, results: list) -> tuple[bool, str]:
    """Every tile line: the two sides' walls the same triangles, opposite orientation, on
    the same nodes at bitwise-identical coordinates."""
    from terramesh.records import TAG_IDS

    by_tile = {tuple(r["tile"]): r for r in results}
    pairs = [((a, b), (a + 1, b), TAG_IDS["east"], TAG_IDS["west"]) for a, b in plan.tiles if a + 1 < len(plan.ix) - 1]
    pairs += [((a, b), (a, b + 1), TAG_IDS["north"], TAG_IDS["south"]) for a, b in plan.tiles if b + 1 < len(plan.iy) - 1]
    bad = []
    n_faces = 0
    for t, u, side_t, side_u in pairs:
        ft, fu = by_tile[t]["interfaces"][side_t], by_tile[u]["interfaces"][side_u]
        same_faces = np.array_equal(_canonical(ft["faces"]), _canonical(fu["faces"], flip=True))
        ot, ou = np.argsort(ft["nodes"]), np.argsort(fu["nodes"])
        same_nodes = np.array_equal(ft["nodes"][ot], fu["nodes"][ou]) and np.array_equal(ft["xyz"][ot], fu["xyz"][ou])
        n_faces += len(ft["faces"])
        if not (same_faces and same_nodes):
            bad.append(f"{t}-{u}" + ("" if same_faces else " faces differ") + ("" if same_nodes else " nodes differ"))
    msg = f"{len(pairs)} tile lines, {n_faces} interface faces: " + ("every one matched" if not bad else "; ".join(bad))
    return not bad, msg


def _want(plan: TilePlan) -> dict:
    """The whole lattice's nodes, tets and boundary faces, by arithmetic."""
    if plan.graded is not None:
        return _graded_counts(plan.graded)
    nx, ny = plan.shape
    L = plan.layering.n_layers
    return {
        "tets": 3 * L * 2 * (nx - 1) * (ny - 1),
        "nodes": nx * ny * (L + 1),
        "faces": 2 * 2 * (nx - 1) * (ny - 1) + 2 * L * 2 * ((nx - 1) + (ny - 1)),
    }


def _checks(plan: TilePlan, results: list) -> dict:
    """The distributed validation (see the module docstring), as {name: {passed, message}}."""
    from terramesh.check.validate import VOLUME_RTOL

    want = _want(plan)
    want_tets, want_nodes, want_faces = want["tets"], want["nodes"], want["faces"]
    tets, owned = sum(r["tets"] for r in results), sum(r["owned_nodes"] for r in results)
    vol = math.fsum(r["volume"] for r in results)
    exact = math.fsum(r["exact_volume"] for r in results)
    err = abs(vol - exact) / abs(exact) if exact else float("inf")
    invalid = [f"{tuple(r['tile'])}: {', '.join(r['failed'])}" for r in results if not r["valid"]]
    same, msg = _interfaces_match(plan, results)
    faces = sum(len(r["faces"]) for r in results)
    return {
        "tiles_valid": {
            "passed": not invalid,
            "message": f"{len(results)} tiles, each validated as a block" + (": " + "; ".join(invalid) if invalid else ""),
        },
        "interfaces_conform": {"passed": same, "message": msg},
        "every_tet_once": {"passed": tets == want_tets, "message": f"{tets:,} tets in the pieces, {want_tets:,} in the lattice"},
        "every_node_once": {
            "passed": owned == want_nodes,
            "message": f"{owned:,} nodes owned by the pieces, {want_nodes:,} in the lattice",
        },
        "union_volume": {
            "passed": err <= VOLUME_RTOL,
            "message": f"tets {vol:.15g} m³ vs exact {exact:.15g} m³ under the whole surface (rel. error {err:.2e})",
        },
        "boundary_faces": {"passed": faces == want_faces, "message": f"{faces:,} boundary faces gathered, {want_faces:,} on the block"},
    }


def _provenance(config, plan: TilePlan, layering, zmin: float, zmax: float) -> dict:
    from terramesh._version import __version__
    from terramesh.input.crs import sha256_file
    from terramesh.input.dem import raster_file

    nx, ny = plan.shape
    return {
        "terramesh_version": __version__,
        "source": str(config.dem),
        "source_sha256": sha256_file(raster_file(config.dem)),
        "parameters": config.to_dict(),
        "grid": {
            "nx": nx,
            "ny": ny,
            "spacing_m": [float(np.mean(np.diff(plan.x))), float(np.mean(np.diff(plan.y)))],
            "x": [float(plan.x[0]), float(plan.x[-1])],
            "y": [float(plan.y[0]), float(plan.y[-1])],
            "z": [zmin, zmax],
            "resampling": "none (pixel centres)" if Path(plan.dem) == Path(config.dem) else config.resampling,
        },
        "tiles": {"nx": len(plan.ix) - 1, "ny": len(plan.iy) - 1, "x_bounds": plan.ix.tolist(), "y_bounds": plan.iy.tolist()},
        "layering": {"depths": layering.depths.tolist(), "z_ref": layering.z_ref, "z_bottom": layering.z_bottom},
        **({"graded": {"depths": plan.graded.depths.tolist(), "levels": plan.graded.levels.tolist()}} if plan.graded is not None else {}),
    }


def _check_tile_memory(plan: TilePlan, client) -> None:
    """Refuse, before any tile runs, tiles too big for the smallest worker's memory."""
    from terramesh.pipeline import BYTES_PER_TET, UNIFORM_BYTES_PER_TET
    from terramesh.resources import HEADROOM

    cells = max(int(np.diff(plan.ix).max()) * int(np.diff(plan.iy).max()), 1)
    if plan.graded is not None:  # (3 tets per triangle of each layer's level: an upper bound)
        tets = sum(6 * max(cells // 4 ** int(lv), 1) for lv in plan.graded.levels[:-1])
        need = tets * BYTES_PER_TET
    else:
        tets = 6 * plan.layering.n_layers * cells
        need = tets * UNIFORM_BYTES_PER_TET
    limits = [w.get("memory_limit") or 0 for w in client.scheduler_info()["workers"].values()]
    limit = min((v for v in limits if v), default=0)
    if limit and need > HEADROOM * limit:
        raise InputError(
            f"expected tiles that fit a worker's memory, found tiles of {tets:,} tets needing about {need / 1e9:.1f} GB "
            f"with {limit / 1e9:.1f} GB a worker; give more --tiles"
        )


def run_tiled(config, *, progress=None) -> TiledResult:
    """Mesh ``config.dem`` in ``config.tiles`` tiles on Dask and write ``config.output`` (one
    ``.pvtu``): pass 1 (elevation range), the global layering, pass 2 (tiles built, validated,
    written by the workers), the distributed checks, the faces file and the ``.pvtu``.

    Raises
    ------
    InputError
        A run that cannot be tiled (see the module docstring), an unreachable scheduler, tiles
        too small or too big, nodata.
    MeshingError
        A tile that failed on every retry (no output is left).
    """
    from terramesh.export import check_writable, pvtu

    outs = [Path(o) for o in config.output]
    pv = [o for o in outs if o.suffix.lower() == ".pvtu"]
    msh = [o for o in outs if o.suffix.lower() == ".msh"]
    if not outs or len(pv) > 1 or len(pv) + len(msh) != len(outs):
        raise InputError(
            "expected -o OUT.pvtu (each worker writes its piece) and/or -o OUT.msh (gmsh's partitioned, gathered from the "
            f"pieces) with --tiles, found {', '.join(map(str, outs)) or 'none'}; convert the .pvtu afterwards with terramesh export"
        )
    if config.workers is not None and not (isinstance(config.workers, int) and config.workers >= 1):
        raise InputError(f"expected --workers as a positive number of processes, found {config.workers}")
    for o in outs:
        check_writable(o, config.overwrite)
    # Without a .pvtu asked for, the pieces go to a scratch folder beside the .msh, removed at the end.
    scratch = None if pv else Path(tempfile.mkdtemp(prefix=f".{msh[0].stem}.tiles.", dir=msh[0].resolve().parent))
    out = pv[0] if pv else scratch / f"{msh[0].stem}.pvtu"
    folder = pvtu.pieces_folder(out)
    fd, grid_file = tempfile.mkstemp(prefix=f".{out.stem}.grid.", suffix=".tif", dir=out.resolve().parent)
    os.close(fd)
    try:
        res = _run(config, out, folder, Path(grid_file), progress, msh)
        if msh:
            t = time.perf_counter()
            files = _gathered(out, msh, config.overwrite, bool(pv))
            res = replace(res, files=([out, folder] if pv else []) + files, seconds={**res.seconds, "gather": time.perf_counter() - t})
        return res
    finally:
        Path(grid_file).unlink(missing_ok=True)  # (the driver's grid, when it made one: never left behind)
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def _gathered(out: Path, msh: list, overwrite: bool, keep: bool) -> list:
    """The ``.msh`` outputs from the pieces of ``out`` (read back and assembled on the driver,
    each tile a partition); when one fails, the ``.pvtu`` and its pieces (``keep``: asked for
    too) go with it: a run's outputs are all there or none."""
    from terramesh.export import pvtu, read_partitions, transaction, write_mesh

    try:
        mesh, parts = read_partitions(out)
        with transaction():
            return [f for o in msh for f in write_mesh(mesh, o, overwrite=overwrite, partitions=parts)]
    except BaseException:
        if keep:
            out.unlink(missing_ok=True)
            shutil.rmtree(pvtu.pieces_folder(out), ignore_errors=True)
        raise


def _check_gather_memory(msh: list, tets: int) -> None:
    """Refuse, before any tile runs, ``.msh`` outputs whose gathering would not fit here."""
    from terramesh.export import pvtu, write_bytes
    from terramesh.resources import short_of

    need = max(pvtu.READ_BYTES_PER_TET * tets, write_bytes(msh, tets))
    avail = short_of(need)
    if avail is not None:
        raise InputError(
            f"expected a .msh of the tiles that this machine can gather, found {tets:,} tets needing about {need / 1e9:.1f} GB "
            f"with {avail / 1e9:.1f} GB available; write the .pvtu alone (the workers' pieces) or coarsen"
        )


def _run(config, out: Path, folder: Path, grid_file: Path, progress, msh: list) -> TiledResult:
    from terramesh.export import atomic, atomic_dir, pvtu, transaction

    plan = plan_tiles(config, tuple(config.tiles), folder, folder.name, grid_file)
    seconds = {}
    t = time.perf_counter()
    with _Client(config.scheduler, config.workers) as client:
        seconds["cluster"] = time.perf_counter() - t
        n_workers = len(client.scheduler_info()["workers"])
        if progress:
            progress("range")
        t = time.perf_counter()
        plan = _first_pass(config, plan, client)
        seconds["range"] = time.perf_counter() - t
        if msh:
            _check_gather_memory(msh, _want(plan)["tets"])
        with transaction(), atomic_dir(folder, config.overwrite) as tmp:
            plan = replace(plan, folder=str(tmp))
            if progress:
                progress("tiles")
            t = time.perf_counter()
            futures = client.map(build_tile, [plan] * len(plan.tiles), *zip(*plan.tiles, strict=True), pure=False)
            try:
                results = _summaries(futures)
            except (InputError, MeshingError):
                raise
            except Exception as exc:  # (a worker lost past Dask's retries, a tile's own failure)
                raise MeshingError(
                    f"expected every tile built, found a tile failed on the cluster ({type(exc).__name__}: {exc}); nothing written"
                ) from None
            seconds["tiles"] = time.perf_counter() - t
            if progress:
                progress("check")
            t = time.perf_counter()
            checks = _checks(plan, results)
            _faces_file(config, plan, results, tmp / pvtu.faces_name(folder), out.name)
            seconds["check"] = time.perf_counter() - t
            results.sort(key=lambda r: r["piece"])
            with atomic(out, config.overwrite) as tmp_out:
                tmp_out.write_text(pvtu.pvtu_xml(folder.name, [r["name"] for r in results]), encoding="utf-8")
    return _result(out, folder, plan, checks, results, seconds, n_workers)


def _summaries(futures: list) -> list:
    """The tiles' summaries, in the futures' order, each fetched as its tile finishes (while
    the others still run): ``client.gather`` waits for every tile and only then moves their
    summaries — the block's boundary faces among them, ~80 MB a 15 M-tet tile — all after the
    last tile. A tile's error is raised as it arrives."""
    from distributed import as_completed

    where = {f.key: k for k, f in enumerate(futures)}
    results = [None] * len(futures)
    for future, summary in as_completed(futures, with_results=True):
        results[where[future.key]] = summary
        future.release()  # (the worker lets go of its copy: a worker's tiles' summaries added up)
    return results


def _first_pass(config, plan: TilePlan, client) -> TilePlan:
    """Pass 1: the elevations' range (and, for the graded lattice, each level's bend) from
    every tile's window unless the plan knows them, checked; the plan with the global layering
    (and graded plan) and the provenance, its tiles checked against the workers' memory."""
    from terramesh.pipeline import check_elevation_range, layering_for, plan_graded

    graded = plan.lattice == "graded"
    tiles = [[plan] * len(plan.tiles), *zip(*plan.tiles, strict=True)]
    if plan.z_range is None or (graded and plan.bends is None):
        results = client.gather(client.map(tile_survey if graded else tile_range, *tiles, pure=False))
        zmin, zmax = min(r[0] for r in results), max(r[1] for r in results)
        if graded:
            plan = replace(plan, bends=tuple(max(r[2][k] for r in results) for k in range(len(plan.level_x) - 1)))
    else:
        zmin, zmax = plan.z_range
    check_elevation_range(zmin, zmax, config)
    layering = layering_for(config, np.array([zmin, zmax]), plan.spacing)  # (the range is all it uses)
    if graded:
        bends = plan.bends
        gp = plan_graded(config, plan.shape, plan.spacing, layering.depths[-1], bends=lambda level: bends[level])
        plan = replace(plan, graded=gp, flatten_depth=config.flatten_depth or layering.depths[-1])
    plan = replace(plan, layering=layering, meta=_provenance(config, plan, layering, zmin, zmax))
    _check_tile_memory(plan, client)
    return plan


def _faces_file(config, plan: TilePlan, results: list, path: Path, volume: str) -> None:
    """``OUT/OUT_faces.vtu``: the block's boundary faces gathered from the tiles, on global
    node ids, each with the piece of its tet."""
    from terramesh.export import vtu
    from terramesh.records import TAGS, TetMesh

    names = TetMesh(
        np.zeros((1, 3)),
        np.zeros((0, 4), np.int64),
        np.zeros(0, np.int32),
        np.zeros((0, 3), np.int64),
        np.zeros(0, np.int32),
        dict(TAGS),
        {1: config.material},
        crs=plan.crs_wkt,
        meta=plan.meta,
    )  # (names, CRS and provenance only)
    ids, first = np.unique(np.concatenate([r["face_nodes"] for r in results]), return_index=True)
    xyz = np.concatenate([r["face_xyz"] for r in results])[first]
    vtu.write_faces(
        names,
        path,
        faces=np.concatenate([r["faces"] for r in results]),
        tags=np.concatenate([r["face_tags"] for r in results]),
        points=(ids, xyz),
        face_data={"partition": np.concatenate([np.full(len(r["faces"]), r["piece"], np.int32) for r in results])},
        volume=volume,
    )


def _result(out: Path, folder: Path, plan: TilePlan, checks: dict, results: list, seconds: dict, n_workers: int) -> TiledResult:
    tets = sum(r["tets"] for r in results)
    below = {}
    for r in results:
        for d, v in r["below"].items():
            below[d] = below.get(d, 0.0) + v
    keys = ("tile", "piece", "nodes", "tets", "valid", "failed", "seconds", "stages", "worker", "peak_rss", "min_dihedral_deg")
    return TiledResult(
        [out, folder],
        _want(plan)["nodes"],
        tets,
        checks,
        [{k: r[k] for k in keys} for r in results],
        seconds,
        min(r["min_dihedral_deg"] for r in results),
        {d: v / max(tets, 1) for d, v in below.items()},
        n_workers,
    )
