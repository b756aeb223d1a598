"""Stage 2: DEM or control points -> a structured grid of elevations in a metric CRS.

This is the only module that knows raster conventions: that row 0 of a north-up raster is
its northern edge, that a GDAL transform addresses pixel corners (pixel-is-area) and that a
sample belongs to the pixel centre. Everything downstream sees :class:`Grid`: ascending
``x`` and ``y`` node coordinates and ``z[i, j]`` at ``(x[i], y[j])`` (``indexing="ij"``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from affine import Affine
from pyproj import CRS

from terramesh.errors import InputError
from terramesh.input import crs as geo
from terramesh.input.dem import Dem, Points, lattice_dem, pixel_centres
from terramesh.records import readonly

log = logging.getLogger(__name__)

RESAMPLING = ("bilinear", "cubic", "cubic_spline", "lanczos", "average", "nearest")
POINT_METHODS = ("linear", "cubic", "thin_plate")
_SUPPORT = {"nearest": 1, "bilinear": 1, "average": 1, "cubic": 2, "cubic_spline": 2, "lanczos": 3}


@dataclass(frozen=True, eq=False)
class Grid:
    """Elevations on a structured, metric, node-registered grid.

    Attributes
    ----------
    x : ndarray, (nx,) float64
        Ascending easting of the grid columns, metres.
    y : ndarray, (ny,) float64
        Ascending northing of the grid rows, metres.
    z : ndarray, (nx, ny) float64
        Elevation (m, up positive) with ``z[i, j]`` at ``(x[i], y[j])``.
    crs : pyproj.CRS
        Projected CRS in metres.
    meta : dict
        Provenance: source file, its SHA-256, source CRS, method, spacing.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    crs: CRS
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        x, y, z = (np.asarray(a, dtype=np.float64) for a in (self.x, self.y, self.z))
        if x.ndim != 1 or y.ndim != 1 or len(x) < 2 or len(y) < 2:
            raise InputError(
                f"expected a grid of at least 2 x 2 nodes, found {x.size} x {y.size}; "
                "a DEM (or crop) of one row or column has no area to mesh"
            )
        if z.shape != (len(x), len(y)):
            raise InputError(f"expected z of shape (nx, ny) = ({len(x)}, {len(y)}), found {z.shape}")
        if np.any(np.diff(x) <= 0) or np.any(np.diff(y) <= 0):
            raise InputError("expected strictly ascending grid coordinates x and y")
        if not np.all(np.isfinite(z)):
            raise InputError(f"expected finite elevations on every grid node, found {int((~np.isfinite(z)).sum())} missing")
        object.__setattr__(self, "crs", geo.parse_crs(self.crs, "grid CRS"))  # "EPSG:32638" as well as a CRS
        geo.require_metric(self.crs, "grid CRS")
        for name, a in (("x", x), ("y", y), ("z", z)):
            object.__setattr__(self, name, readonly(a))

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    @property
    def spacing(self) -> tuple[float, float]:
        """Mean node spacing (dx, dy) in metres."""
        return float(np.mean(np.diff(self.x))), float(np.mean(np.diff(self.y)))

    def elevation(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear elevation (m) of the grid at points ``xy`` (k, 2); NaN outside the grid."""
        from scipy.interpolate import RegularGridInterpolator

        f = RegularGridInterpolator((self.x, self.y), self.z, method="linear", bounds_error=False, fill_value=np.nan)
        return f(xy)


# ---------------------------------------------------------------------------------------------


def _target_crs(src: CRS, crs, box_src: tuple, say: bool = True) -> CRS:
    """Mesh CRS: the user's; else UTM of the box centre for degrees or non-metre units
    (warned when the box reaches past what the zone was made for); else the source's own
    (projected, metres). ``box_src`` = (x0, y0, x1, y1) in ``src``."""
    if crs is not None:
        out = geo.parse_crs(crs, "--crs")
        geo.require_metric(out, "--crs")
        err = geo.scale_error(out, box_src, src) if say else 0.0
        if err > geo.MAX_SCALE_ERROR:  # (the user's choice, kept: said, as for the zone picked)
            log.warning(
                "in --crs %s lengths over the box are off by up to %.1f %% (its point scale); a projection made for the area "
                "(its UTM zone, a Lambert conformal conic centred on it) keeps true distances",
                out.name,
                100.0 * err,
            )
        return out
    metric = src.is_projected and abs(geo.metre_factor(src) - 1.0) < 1e-12
    if not metric:
        centre = ((box_src[0] + box_src[2]) / 2, (box_src[1] + box_src[3]) / 2)
        lon, lat = geo.transformer(src, CRS.from_epsg(4326)).transform(*centre)
        out = geo.utm_crs(float(lon), float(lat))
        why = "geographic input" if geo.is_geographic(src) else f"input in {src.axis_info[0].unit_name}"
        if not say:
            return out
        log.info("%s: reprojecting to %s (UTM zone of the box centre)", why, out.name)
        err = geo.scale_error(out, box_src, src)
        if err > geo.MAX_SCALE_ERROR:
            log.warning(
                "the input's box is wider than a UTM zone: in %s (the zone of its centre) lengths are off by up to %.1f %% "
                "at its edges (within %.1f %% inside the zone); pass --crs with a projection made for the area "
                "(e.g. a Lambert conformal conic) for true distances",
                out.name,
                100.0 * err,
                100.0 * geo.UTM_ZONE_SCALE_ERROR,
            )
        return out
    if say and src.to_epsg() in (3857, 900913):
        log.warning(
            "the input is in Web Mercator, whose metres are stretched by 1/cos(latitude); pass --crs (e.g. the UTM zone) for true distances"
        )
    return src


def _bbox_in(bbox, bbox_crs, src: CRS):
    """Validate a user box and return (bbox, its CRS)."""
    w, s, e, n = (float(v) for v in bbox)
    # (a CRS object is compared with the names as a string: pyproj's == would parse "raster" as a CRS, 0.1 s each)
    named = bbox_crs is None or (isinstance(bbox_crs, str) and bbox_crs in ("raster", "source"))
    bcrs = src if named else geo.parse_crs(bbox_crs, "--bbox-crs")
    if geo.is_geographic(bcrs) and e < w <= 180.0 and e >= -180.0:
        e += 360.0  # (W > E in degrees: a box across the antimeridian, as GeoJSON writes it)
    if not (w < e and s < n):
        raise InputError(f"expected --bbox W S E N with W < E and S < N, found {bbox}")
    if geo.is_geographic(bcrs) and not (-180 <= w and e <= 360 and -90 <= s and n <= 90):
        raise InputError(
            f"expected --bbox in degrees (lon -180..360, lat -90..90) for --bbox-crs {bcrs.name}, "
            f"found {bbox}; give --bbox-crs for a box in projected units"
        )
    return (w, s, e, n), bcrs


def _nodes(region, spacing: float, max_nodes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Node vectors filling ``region`` at ``spacing``, centred in it (metres); refused, before
    anything is allocated, past ``max_nodes`` nodes."""
    w, s, e, n = region
    counts = [math.floor((hi - lo) / spacing * (1 + 1e-12)) + 1 for lo, hi in ((w, e), (s, n))]
    if max_nodes is not None and counts[0] * counts[1] > max_nodes:
        raise InputError(
            f"expected a grid that can be meshed in the memory available (at most about {max_nodes:,} nodes), found "
            f"{counts[0]:,} x {counts[1]:,} = {counts[0] * counts[1]:,.0f} nodes at --spacing {spacing:g} m over "
            f"{e - w:.0f} x {n - s:.0f} m; give a coarser --spacing or a smaller --bbox"
        )
    out = []
    for lo, hi, name in ((w, e, "x"), (s, n, "y")):
        count = int(math.floor((hi - lo) / spacing * (1 + 1e-12))) + 1
        if count < 2:
            raise InputError(
                f"expected at least 2 grid nodes along {name}, found {count}: the box is "
                f"{hi - lo:.1f} m wide and the spacing {spacing:g} m; reduce --spacing or enlarge --bbox"
            )
        pad = ((hi - lo) - (count - 1) * spacing) / 2
        out.append(lo + pad + spacing * np.arange(count))
    return out[0], out[1]


def _native_spacing(dem: Dem, dst: CRS, centre) -> float:
    """:func:`_native_step` of the DEM."""
    return _native_step(dem.transform, dem.crs, dst, centre)


def _native_step(t: Affine, src: CRS, dst: CRS, centre) -> float:
    """Source pixel size expressed in metres of ``dst`` at ``centre`` (geometric mean of dx, dy):
    one pixel east and one north of it, whichever way the raster's rows and columns run (a
    south-up raster's own step is one south: in degrees a slightly different size, and the
    same DEM stored either way would be gridded at two spacings)."""
    tr = geo.transformer(src, dst)
    cx, cy = centre
    x0, y0 = tr.transform(cx, cy)
    x1, y1 = tr.transform(cx + abs(t.a), cy)
    x2, y2 = tr.transform(cx, cy + abs(t.e))
    return float(math.sqrt(math.hypot(x1 - x0, y1 - y0) * math.hypot(x2 - x0, y2 - y0)))


def _describe_cells(dem: Dem, mask: np.ndarray) -> str:
    rows, cols = np.nonzero(mask)
    xc, yc = dem.pixel_centres()
    xs, ys = xc[cols], yc[rows]
    unit, f = ("°", ".4f") if geo.is_geographic(dem.crs) else (" m", ".0f")  # (4.10265e+06 m told nobody where)
    return (
        f"{len(rows)} nodata cells in x {xs.min():{f}}..{xs.max():{f}}{unit}, "
        f"y {ys.min():{f}}..{ys.max():{f}}{unit} (rows {rows.min()}..{rows.max()}, cols {cols.min()}..{cols.max()})"
    )


def to_grid(
    source: Dem | Points,
    *,
    bbox=None,
    bbox_crs="EPSG:4326",
    crs=None,
    spacing: float | None = None,
    fill_nodata: bool = False,
    resampling: str = "bilinear",
    method: str = "linear",
    max_nodes: int | None = None,
) -> Grid:
    """Turn a DEM or control points into a metric structured :class:`Grid`.

    Parameters
    ----------
    source : Dem or Points
    bbox : (W, S, E, N), optional
        Crop box in ``bbox_crs``. The grid covers the largest axis-aligned rectangle of the mesh
        CRS inside the box's image. Default: the whole DEM (pixel centres) / the points' extent.
    bbox_crs : str
        CRS of ``bbox``: default lon/lat (EPSG:4326); ``"raster"`` for the source's CRS.
    crs : str, optional
        Mesh CRS (projected, metres). Default: UTM zone of the box centre for geographic input,
        the source's CRS otherwise.
    spacing : float, optional
        Node spacing in metres. Default for rasters: the native pixel spacing (and, when no
        reprojection is needed, the pixel centres themselves, unresampled). Required for points,
        unless they are every node of a regular lattice (a gridded XYZ: read as that raster,
        :func:`terramesh.input.dem.lattice_dem`).
    fill_nodata : bool
        Fill nodata cells of the raster (GDAL inverse-distance fill) instead of refusing them.
    resampling : str
        GDAL resampling for rasters, one of :data:`RESAMPLING`.
    method : str
        Interpolation of control points: ``linear`` (default), ``cubic`` (C1 Clough–Tocher)
        or ``thin_plate`` (RBF, smoothest).
    max_nodes : int, optional
        Refuse (before allocating) a resampled grid of more nodes: the caller's estimate of
        what the memory available can mesh.

    Returns
    -------
    Grid

    Raises
    ------
    InputError
        Box outside the data, nodata cells (unless filled), extrapolation, degrees as mesh CRS.
    """
    if spacing is not None and not (float(spacing) > 0 and math.isfinite(float(spacing))):
        raise InputError(f"expected --spacing as a positive number of metres, found {spacing}")
    if isinstance(source, Points) and spacing is None and (lattice := lattice_dem(source)) is not None:
        # (a gridded XYZ: the raster it is, its nodes the pixel centres — no spacing to ask for)
        log.info("control points: every node of a %d x %d lattice, read as the raster they are", *lattice.shape[::-1])
        source = lattice
    if isinstance(source, Points):
        return _points_to_grid(source, bbox, bbox_crs, crs, spacing, method, max_nodes)
    if resampling not in RESAMPLING:
        raise InputError(f"expected resampling one of {RESAMPLING}, found {resampling!r}")
    return _dem_to_grid(source, bbox, bbox_crs, crs, spacing, fill_nodata, resampling, max_nodes)


def crop_region(xc: np.ndarray, yc: np.ndarray, src: CRS, bbox, bbox_crs, crs, say: bool = True):
    """(box, its CRS, the mesh CRS, the region (W, S, E, N) in it, the box centre in ``src``) for a raster of pixel centres
    ``xc``, ``yc`` in ``src``: the whole raster, or the largest rectangle of the mesh CRS
    inside ``bbox``. ``say=False`` for a caller that only looks (the tiled run's plan, which
    grids through :func:`to_grid` after): the mesh CRS's warnings are then left to that.

    Raises
    ------
    InputError
        A box that does not overlap the raster.
    """
    extent = (float(xc.min()), float(yc.min()), float(xc.max()), float(yc.max()))  # pixel centres
    if bbox is None:
        box, bcrs = extent, src
    else:
        box, bcrs = _bbox_in(bbox, bbox_crs, src)
        if geo.is_geographic(bcrs) and geo.is_geographic(src):  # (a box in -180..180 on a raster in 0..360, or the other way)
            turn = 360.0 * round(((extent[0] + extent[2]) - (box[0] + box[2])) / 720.0)
            box = (box[0] + turn, box[1], box[2] + turn, box[3])
    box_src = geo.transform_bbox(box, bcrs, src)
    if box_src[2] <= extent[0] or box_src[0] >= extent[2] or box_src[3] <= extent[1] or box_src[1] >= extent[3]:
        raise InputError(
            f"expected the crop box to overlap the raster, found box {tuple(round(float(v), 6) for v in box_src)} "
            f"outside the raster's extent {tuple(round(float(v), 6) for v in extent)} (in {src.name})"
        )
    centre = ((box_src[0] + box_src[2]) / 2, (box_src[1] + box_src[3]) / 2)
    dst = _target_crs(src, crs, box_src, say)
    return box, bcrs, dst, geo.inner_bbox(box, bcrs, dst, say), centre


def pixel_span(xc: np.ndarray, yc: np.ndarray, region, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The column and row indices of the pixel centres inside ``region`` (to 1e-9 of the
    pixel ``step``): the grid of a DEM used as it is.

    Raises
    ------
    InputError
        Fewer than 2 x 2 of them.
    """
    tol = 1e-9 * step
    ci = np.nonzero((xc >= region[0] - tol) & (xc <= region[2] + tol))[0]
    ri = np.nonzero((yc >= region[1] - tol) & (yc <= region[3] + tol))[0]
    if len(ci) < 2 or len(ri) < 2:
        raise InputError(f"expected at least 2 x 2 DEM pixels inside the box, found {len(ci)} x {len(ri)}")
    return ci, ri


def _dem_to_grid(dem: Dem, bbox, bbox_crs, crs, spacing, fill_nodata, resampling, max_nodes=None) -> Grid:
    rows, cols = dem.shape
    xc, yc = dem.pixel_centres()
    if rows < 2 or cols < 2:
        raise InputError(f"expected a DEM of at least 2 x 2 pixels, found {rows} x {cols} in '{dem.source}'")
    box, bcrs, dst, region, centre = crop_region(xc, yc, dem.crs, bbox, bbox_crs, crs)
    same = dst.equals(dem.crs) if not geo.is_geographic(dem.crs) else False

    if same and spacing is None:
        # No reprojection, no resampling: the grid nodes are the DEM's pixel centres themselves.
        ci, ri = pixel_span(xc, yc, region, max(abs(dem.transform.a), abs(dem.transform.e)))
        need = np.zeros(dem.shape, bool)
        need[ri.min() : ri.max() + 1, ci.min() : ci.max() + 1] = True
        _check_extent_nodata(dem, need, None, fill_nodata)
        values = _filled(dem) if fill_nodata else dem.values
        block = values[ri.min() : ri.max() + 1, ci.min() : ci.max() + 1]
        x = xc[ci.min() : ci.max() + 1]
        y = yc[ri.min() : ri.max() + 1]
        z = block.T  # (cols, rows): z[i, j] at (x[i], y[j]) once y is ascending
        if y[0] > y[-1]:
            y, z = y[::-1], z[:, ::-1]
        if x[0] > x[-1]:
            x, z = x[::-1], z[::-1, :]
        meta = {"resampling": "none (pixel centres)"}
    else:
        if spacing is None:
            spacing = _native_spacing(dem, dst, centre)
            log.info("spacing not given: using the native pixel size, %.2f m", spacing)
        x, y = _nodes(region, float(spacing), max_nodes)
        z = _warp(dem, dst, x, y, resampling, fill_nodata)
        meta = {"resampling": resampling}
    meta.update(
        source=dem.source,
        sha256=dem.sha256,
        source_crs=dem.crs.to_wkt(),
        spacing=[float(np.mean(np.diff(x))), float(np.mean(np.diff(y)))],
        bbox=list(box) if bbox is not None else None,
        bbox_crs=bcrs.to_string() if bbox is not None else None,
    )
    grid = Grid(x, y, z, dst, meta)
    log.info(
        "grid: %d x %d nodes, spacing %.2f x %.2f m, z %.1f..%.1f m in %s", *grid.shape, *grid.spacing, grid.z.min(), grid.z.max(), dst.name
    )
    return grid


def _filled(dem: Dem) -> np.ndarray:
    """DEM values with nodata filled by GDAL's inverse-distance interpolation."""
    from rasterio.fill import fillnodata

    if not dem.nodata.any():
        return dem.values
    if dem.nodata.all():  # nothing to fill from: a made-up surface is not a DEM
        raise InputError(f"expected some elevations to fill the nodata cells from (--fill-nodata), found '{dem.source}' all nodata")
    v = np.where(dem.nodata, 0.0, dem.values)
    out = fillnodata(v, mask=(~dem.nodata).astype(np.uint8), max_search_distance=max(dem.shape))
    log.warning("filled %d nodata cells (--fill-nodata, GDAL inverse-distance)", int(dem.nodata.sum()))
    return out


def _check_extent_nodata(dem: Dem, need: np.ndarray, outside: int | None, fill_nodata: bool) -> None:
    if outside:
        raise InputError(
            f"expected the crop box inside the raster, found {outside} grid nodes beyond the outermost "
            f"pixel centres of '{dem.source}'; shrink --bbox to the raster's extent"
        )
    holes = need & dem.nodata
    if holes.any() and not fill_nodata:
        raise InputError(
            f"expected elevations in every DEM cell the mesh needs, found {_describe_cells(dem, holes)}; "
            "crop them out with --bbox or fill them explicitly with --fill-nodata"
        )


def pixel_coords(dem: Dem, crs: CRS, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fractional pixel-centre indices (col, row) in ``dem`` of points x, y (n,) in ``crs``.
    A geographic raster's longitudes are taken by whole turns to its own meridians: PROJ
    answers in -180..180, and a raster in 0..360 or across the antimeridian is on the same ones."""
    return _pixel_coords(dem.transform, dem.crs, dem.shape[1], crs, x, y)


def _pixel_coords(transform: Affine, src: CRS, cols: int, crs: CRS, x, y) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pixel_coords` of a raster known by its transform, CRS and width alone."""
    sx, sy = geo.transformer(crs, src).transform(x, y)
    if src.is_geographic:
        sx = geo.wrap_longitudes(np.asarray(sx), transform.c + transform.a * cols / 2)
    col, row = ~transform @ (np.asarray(sx), np.asarray(sy))
    return np.asarray(col) - 0.5, np.asarray(row) - 0.5


def crop_window(transform: Affine, src: CRS, shape: tuple, bbox, bbox_crs, crs, spacing, resampling: str) -> tuple | None:
    """The pixels (row0, row1, col0, col1) of a raster — known by its header alone — that
    gridding it over ``bbox`` can touch: the crop region's outline mapped into the raster,
    widened by the resampling kernel's reach at the grid's spacing and a margin. Reading only
    them gives the same grid as reading the whole raster (a test), and a small box of a large
    DEM no longer reads it all (a 60,000² GeoTIFF: 27 GB for a 500² window). None when the
    window is the whole raster, or when the box cannot be mapped (then the whole is read and
    :func:`to_grid` says what is wrong)."""
    rows, cols = shape
    _, _, dst, region, centre = crop_region(*pixel_centres(transform, shape), src, bbox, bbox_crs, crs, say=False)
    ring = geo.box_outline(region, 64)
    col, row = _pixel_coords(transform, src, cols, dst, ring[:, 0], ring[:, 1])
    if not (np.all(np.isfinite(col)) and np.all(np.isfinite(row))):
        return None
    step = 1.0 if spacing is None else float(spacing) / _native_step(transform, src, dst, centre)
    r = int(math.ceil(_SUPPORT.get(resampling, 3) * max(1.0, step))) + 4
    r0, r1 = max(int(math.floor(row.min())) - r, 0), min(int(math.ceil(row.max())) + r + 1, rows)
    c0, c1 = max(int(math.floor(col.min())) - r, 0), min(int(math.ceil(col.max())) + r + 1, cols)
    if r0 >= r1 or c0 >= c1 or (r0, r1, c0, c1) == (0, rows, 0, cols):
        return None
    return r0, r1, c0, c1


def raster_window(path, src_crs, bbox, bbox_crs, crs, spacing, resampling: str) -> tuple | None:
    """:func:`crop_window` of the raster at ``path`` from its header
    (:func:`terramesh.input.dem.raster_geometry`), or None where the header does not serve
    (not a GDAL raster, no geotransform: the reader then says why)."""
    from terramesh.input.dem import raster_geometry

    header = raster_geometry(path, src_crs)
    return None if header is None else crop_window(*header, bbox, bbox_crs, crs, spacing, resampling)


def _warp(dem: Dem, dst: CRS, x: np.ndarray, y: np.ndarray, resampling: str, fill_nodata: bool) -> np.ndarray:
    """Sample the DEM at the grid nodes with GDAL (rasterio.warp.reproject).

    Before warping, every node is mapped back into the raster to find exactly which source
    cells the resampling kernel touches: a node beyond the outermost pixel centres, or a
    touched nodata cell, is an error (GDAL would silently renormalise around holes).
    """
    from rasterio.enums import Resampling
    from scipy.ndimage import binary_dilation

    X, Y = np.meshgrid(x, y, indexing="ij")
    col, row = pixel_coords(dem, dst, X.ravel(), Y.ravel())
    rows, cols = dem.shape
    eps = 1e-6
    outside = int(np.count_nonzero((col < -eps) | (col > cols - 1 + eps) | (row < -eps) | (row > rows - 1 + eps)))
    need = np.zeros(dem.shape, bool)
    if not outside:
        ci = np.clip(np.floor(col).astype(np.int64), 0, cols - 1)
        ri = np.clip(np.floor(row).astype(np.int64), 0, rows - 1)
        need[ri, ci] = True
        # Kernel support in source pixels, widened when downsampling (GDAL scales the kernel).
        step = np.hypot(np.diff(col.reshape(X.shape), axis=0).mean(), np.diff(row.reshape(X.shape), axis=0).mean())
        r = int(math.ceil(_SUPPORT[resampling] * max(1.0, float(step)))) + 1
        need = binary_dilation(need, structure=np.ones((2 * r + 1, 2 * r + 1), bool))
    _check_extent_nodata(dem, need, outside, fill_nodata)
    src = _filled(dem) if fill_nodata else dem.values
    # Warp only the window the kernel touches (plus a margin), from an in-memory dataset.
    r_idx, c_idx = np.nonzero(need)
    r0, r1 = max(int(r_idx.min()) - 2, 0), min(int(r_idx.max()) + 3, rows)
    c0, c1 = max(int(c_idx.min()) - 2, 0), min(int(c_idx.max()) + 3, cols)
    window = np.ascontiguousarray(src[r0:r1, c0:c1], dtype=np.float64)
    win_crs, win_t = _wrapped(dem.crs, dem.transform @ Affine.translation(c0, r0), window.shape[1])
    sp_x, sp_y = float(np.mean(np.diff(x))), float(np.mean(np.diff(y)))
    # Destination pixels centred on the nodes; row 0 is the northern row.
    dst_t = Affine(sp_x, 0.0, x[0] - sp_x / 2, 0.0, -sp_y, y[-1] + sp_y / 2)
    from rasterio.io import MemoryFile
    from rasterio.vrt import WarpedVRT

    with MemoryFile() as mem:
        with mem.open(
            driver="GTiff",
            height=window.shape[0],
            width=window.shape[1],
            count=1,
            dtype="float64",
            crs=win_crs,
            transform=win_t,
            nodata=np.nan,
        ) as ds:
            ds.write(window, 1)
        # tolerance 1e-6 px: in effect the exact transformation (0 is rejected by rasterio 1.4); the default
        # approximates it to 1/8 source pixel, which shifts a 2′ DEM by up to ~400 m.
        with (
            mem.open() as ds,
            WarpedVRT(
                ds,
                crs=dst.to_wkt(),
                transform=dst_t,
                width=len(x),
                height=len(y),
                resampling=getattr(Resampling, resampling),
                tolerance=1e-6,
                src_nodata=np.nan,
                nodata=np.nan,
            ) as vrt,
        ):
            out = vrt.read(1)
    z = out[::-1, :].T  # rows north->south to j ascending; (ny, nx) -> (nx, ny)
    missing = ~np.isfinite(z)
    if missing.any():
        raise InputError(
            f"expected an elevation at every grid node, found {int(missing.sum())} nodes GDAL could not "
            f"sample from '{dem.source}'; shrink --bbox or use --fill-nodata"
        )
    return z


def _wrapped(crs: CRS, transform: Affine, cols: int) -> tuple[str, Affine]:
    """A raster window's CRS (WKT) and transform for GDAL's warper. A geographic window past
    ±180° (0..360 longitudes, or across the antimeridian) is given a prime meridian at its
    centre and its longitudes counted from there: the warper's longitudes, which PROJ gives in
    -180..180 about the prime meridian, then land on its pixels (a shift of whole degrees:
    the same points)."""
    lo, hi = sorted((transform.c, transform.c + transform.a * cols))
    if not crs.is_geographic or (lo >= -180.0 and hi <= 180.0):
        return crs.to_wkt(), transform
    pm = float(round((lo + hi) / 2))
    return geo.prime_meridian_at(crs, pm).to_wkt(), Affine.translation(-pm, 0.0) @ transform


def _points_to_grid(pts: Points, bbox, bbox_crs, crs, spacing, method, max_nodes=None) -> Grid:
    from scipy.interpolate import CloughTocher2DInterpolator, LinearNDInterpolator, RBFInterpolator
    from scipy.spatial import Delaunay, QhullError

    if method not in POINT_METHODS:
        raise InputError(f"expected a point interpolation method in {POINT_METHODS}, found {method!r}")
    if spacing is None:
        raise InputError("expected --spacing (metres) for control points, found none: scattered points have no native grid")
    lo, hi = pts.xyz[:, :2].min(axis=0), pts.xyz[:, :2].max(axis=0)
    if bbox is None:
        box, bcrs = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), pts.crs
    else:
        box, bcrs = _bbox_in(bbox, bbox_crs, pts.crs)
    box_src = geo.transform_bbox(box, bcrs, pts.crs)
    dst = _target_crs(pts.crs, crs, box_src)
    region = geo.inner_bbox(box, bcrs, dst)
    px, py = geo.transformer(pts.crs, dst).transform(pts.xyz[:, 0], pts.xyz[:, 1])
    xy = np.column_stack([px, py])
    if bbox is None:
        # Without a box: the largest axis-aligned rectangle inside the points' hull (nothing
        # extrapolated; said), not their bounding box, whose corners lie outside the hull.
        region = inner_rectangle(xy)
        log.warning(
            "grid box: the largest rectangle inside the control points' hull, x %.1f..%.1f, y %.1f..%.1f m (give --bbox to choose)",
            *region[::2],
            *region[1::2],
        )
    z = pts.xyz[:, 2]
    xy, z = _distinct_points(xy, z)
    x, y = _nodes(region, float(spacing), max_nodes)
    X, Y = np.meshgrid(x, y, indexing="ij")
    q = np.column_stack([X.ravel(), Y.ravel()])
    try:
        tri = Delaunay(xy)
    except QhullError as exc:
        raise InputError(f"expected control points spanning an area, found a degenerate set ({str(exc).splitlines()[0]})") from None
    outside = tri.find_simplex(q) < 0
    if outside.any():
        raise InputError(
            f"expected every grid node inside the convex hull of the control points, found {int(outside.sum())} "
            f"of {len(q)} outside (x {q[outside, 0].min():.1f}..{q[outside, 0].max():.1f}, "
            f"y {q[outside, 1].min():.1f}..{q[outside, 1].max():.1f} m); terramesh does not extrapolate: "
            "give a --bbox inside the points' hull"
        )
    if method == "linear":
        zz = LinearNDInterpolator(tri, z)(q)
    elif method == "cubic":
        zz = CloughTocher2DInterpolator(tri, z)(q)
    else:
        zz = RBFInterpolator(xy, z, kernel="thin_plate_spline", neighbors=min(len(z), 64))(q)
    meta = {
        "source": pts.source,
        "sha256": pts.sha256,
        "source_crs": pts.crs.to_wkt(),
        "method": method,
        "spacing": [float(spacing)] * 2,
        "bbox": list(box) if bbox is not None else None,
        "bbox_crs": bcrs.to_string() if bbox is not None else None,
    }
    grid = Grid(x, y, zz.reshape(X.shape), dst, meta)
    log.info("grid from %d points (%s): %d x %d nodes in %s", len(z), method, *grid.shape, dst.name)
    return grid


def _distinct_points(xy: np.ndarray, z: np.ndarray):
    """Control points with repeated locations kept once (refused if their z differ)."""
    uniq, inv = np.unique(xy, axis=0, return_inverse=True)
    if len(uniq) == len(xy):
        return xy, z
    zmin = np.full(len(uniq), np.inf)
    zmax = np.full(len(uniq), -np.inf)
    np.minimum.at(zmin, inv.ravel(), z)
    np.maximum.at(zmax, inv.ravel(), z)
    clash = int(np.count_nonzero(zmax > zmin))
    if clash:
        raise InputError(f"expected one elevation per control-point location, found {clash} locations with differing z")
    keep = np.unique(inv.ravel(), return_index=True)[1]
    return xy[keep], z[keep]


def inner_rectangle(xy: np.ndarray, samples: int = 257) -> tuple[float, float, float, float]:
    """The largest axis-aligned rectangle (W, S, E, N) inside the convex hull of points
    ``xy`` (k, 2) (:func:`terramesh.input.crs.largest_inner_rectangle` of the hull)."""
    import shapely

    return geo.largest_inner_rectangle(shapely.convex_hull(shapely.MultiPoint(xy)), samples)


def _describe_nodes(grid: Grid, mask: np.ndarray) -> str:
    """The nodes of ``mask`` (nx, ny): their count and bounding box in the mesh CRS and in lon/lat."""
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    xs, ys = X[mask], Y[mask]
    lon, lat = geo.transformer(grid.crs, CRS.from_epsg(4326)).transform(xs, ys)
    return (
        f"{int(mask.sum())} of {mask.size} nodes in x {xs.min():.0f}..{xs.max():.0f}, y {ys.min():.0f}..{ys.max():.0f} m "
        f"({geo.crs_label(grid.crs)}), lon {np.min(lon):.4f}..{np.max(lon):.4f}°, lat {np.min(lat):.4f}..{np.max(lat):.4f}°"
    )


def sample_onto(source: Dem | Points, grid: Grid, what: str) -> np.ndarray:
    """Values of a raster or of scattered points at every node of ``grid``, (nx, ny).

    A raster is reprojected and sampled bilinearly by GDAL, as the DEM is; points are
    interpolated linearly on their Delaunay triangulation in the grid's CRS. Nodes the source
    does not cover (beyond a raster's outermost pixel centres, next to a nodata cell, outside
    the points' convex hull) are an error naming ``what``, the file and the uncovered area.
    """
    if isinstance(source, Points):
        return _points_onto(source, grid, what)
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    col, row = pixel_coords(source, grid.crs, X.ravel(), Y.ravel())
    rows, cols = source.shape
    eps = 1e-6
    out = (col < -eps) | (col > cols - 1 + eps) | (row < -eps) | (row > rows - 1 + eps)
    ci = np.clip(np.floor(col).astype(np.int64), 0, max(cols - 2, 0))
    ri = np.clip(np.floor(row).astype(np.int64), 0, max(rows - 2, 0))
    nd = source.nodata
    hole = np.zeros(len(col), bool)
    for dr, dc in ((0, 0), (0, 1), (1, 0), (1, 1)):  # the 4 pixel centres around each node
        hole |= nd[np.minimum(ri + dr, rows - 1), np.minimum(ci + dc, cols - 1)]
    bad = (out | hole).reshape(X.shape)
    if bad.any():
        raise InputError(f"expected {what} to cover the block, found '{source.source}' missing {_describe_nodes(grid, bad)}")
    return _warp(source, grid.crs, grid.x, grid.y, "bilinear", False)


def _points_onto(pts: Points, grid: Grid, what: str) -> np.ndarray:
    from scipy.interpolate import LinearNDInterpolator
    from scipy.spatial import Delaunay, QhullError

    px, py = geo.transformer(pts.crs, grid.crs).transform(pts.xyz[:, 0], pts.xyz[:, 1])
    xy, keep = np.unique(np.column_stack([px, py]), axis=0, return_index=True)
    try:
        tri = Delaunay(xy)
    except QhullError as exc:
        raise InputError(f"expected {what} points spanning an area, found a degenerate set in '{pts.source}' ({exc})") from None
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    q = np.column_stack([X.ravel(), Y.ravel()])
    outside = (tri.find_simplex(q) < 0).reshape(X.shape)
    if outside.any():
        raise InputError(
            f"expected {what} to cover the block, found the points of '{pts.source}' missing {_describe_nodes(grid, outside)} "
            "(no extrapolation outside their convex hull)"
        )
    return LinearNDInterpolator(tri, pts.xyz[keep, 2])(q).reshape(X.shape)
