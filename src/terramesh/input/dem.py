"""Stage 1: elevation data in, as read — rasters (:class:`Dem`) or control points (:class:`Points`).

Nothing is resampled or reprojected here; that is :mod:`terramesh.input.grid`'s job. Rasters are
read through rasterio/GDAL, so every GDAL raster format works (GeoTIFF, SRTM ``.hgt``, ESRI
ASCII grid, netCDF / GMT ``.grd``, ...). NumPy files must carry explicit coordinates.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from affine import Affine
from pyproj import CRS

from terramesh.errors import InputError
from terramesh.input.crs import can_be_degrees, horizontal, metre_factor, parse_crs, sha256_file, vertical_unit
from terramesh.records import readonly

log = logging.getLogger(__name__)

POINT_SUFFIXES = (".csv", ".xyz", ".txt", ".dat")


@dataclass(frozen=True, eq=False)
class Dem:
    """A raster band as read.

    Attributes
    ----------
    values : ndarray, (rows, cols) float64
        Elevations in metres; row 0 is the row at the transform's origin (north for north-up).
        Nodata cells hold NaN.
    transform : affine.Affine
        Pixel-is-area transform: ``transform * (col, row)`` is the corner of pixel (row, col);
        its centre is at ``(col + 0.5, row + 0.5)``.
    crs : pyproj.CRS
        Horizontal CRS of the raster.
    nodata : ndarray, (rows, cols) bool
        True where the raster has no value.
    source : str
        Path it was read from (``"<memory>"`` otherwise).
    sha256 : str
        SHA-256 of the source file ("" when not read from a file).
    """

    values: np.ndarray
    transform: Affine
    crs: CRS
    nodata: np.ndarray
    source: str = "<memory>"
    sha256: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 2:
            raise InputError(f"expected a 2-D elevation band, found an array of shape {v.shape}")
        m = np.asarray(self.nodata, dtype=bool)
        if m.shape != v.shape:
            raise InputError(f"expected a nodata mask of shape {v.shape}, found {m.shape}")
        if self.transform.b != 0 or self.transform.d != 0:
            raise InputError(
                f"expected a north-up raster without rotation, found transform {tuple(self.transform)[:6]}; "
                "warp it first (gdalwarp) or pass a product without rotation"
            )
        m = m | ~np.isfinite(v)
        v = np.where(m, np.nan, v)
        object.__setattr__(self, "values", readonly(v))
        object.__setattr__(self, "nodata", readonly(m))

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre coordinates of columns (cols,) and rows (rows,) in the raster CRS."""
        return pixel_centres(self.transform, self.shape)


def pixel_centres(t: Affine, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Centre coordinates of the columns (cols,) and rows (rows,) of a raster of ``shape``
    (rows, cols) and transform ``t``, in its CRS (a header is enough: no pixel read)."""
    rows, cols = shape
    return t.c + t.a * (np.arange(cols) + 0.5), t.f + t.e * (np.arange(rows) + 0.5)


@dataclass(frozen=True, eq=False)
class Points:
    """Scattered elevation control points as read.

    Attributes
    ----------
    xyz : ndarray, (n, 3) float64
        x, y in the CRS's units, z elevation in metres.
    crs : pyproj.CRS
    source, sha256 : str
    """

    xyz: np.ndarray
    crs: CRS
    source: str = "<memory>"
    sha256: str = ""

    def __post_init__(self):
        p = np.asarray(self.xyz, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"expected control points as an (n, 3) x, y, z array, found shape {p.shape}")
        if len(p) < 3:
            raise InputError(f"expected at least 3 control points to interpolate, found {len(p)}")
        bad = ~np.all(np.isfinite(p), axis=1)
        if bad.any():
            raise InputError(
                f"expected finite x, y, z in every control point, found {int(bad.sum())} non-finite (first at point {int(np.argmax(bad))})"
            )
        object.__setattr__(self, "xyz", readonly(p))


# ---------------------------------------------------------------------------------------------


def source_crs(found, src_crs, path) -> CRS:
    """The raster's CRS; ``src_crs`` fills a missing one and must agree with a present one."""
    if src_crs is not None:
        user = parse_crs(src_crs, "--src-crs")
        if found is not None and not parse_crs(found).equals(user, ignore_axis_order=True):
            raise InputError(
                f"expected --src-crs to agree with the CRS stored in '{path}', found --src-crs {user.to_string()} "
                f"against the file's {parse_crs(found).name}; drop --src-crs or fix the file"
            )
        return user
    if found is None:
        raise InputError(
            f"expected a CRS in '{path}', found none; pass the CRS the coordinates are in, e.g. --src-crs EPSG:4326 for longitude/latitude"
        )
    return parse_crs(found)


#: Length units GDAL writes for a band (lower case), in metres. A band without a unit is in metres.
Z_UNITS = {
    "": 1.0, "m": 1.0, "metre": 1.0, "metres": 1.0, "meter": 1.0, "meters": 1.0,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048, "international foot": 0.3048,
    "us survey foot": 1200.0 / 3937.0, "us-ft": 1200.0 / 3937.0, "ftus": 1200.0 / 3937.0,
    "km": 1000.0, "cm": 0.01, "dm": 0.1, "mm": 0.001,
}  # fmt: skip


def z_scale(unit: str | None, path, given: str | None = None, crs: CRS | None = None) -> tuple[float, str]:
    """Metres per unit of the band's elevations: ``given`` (--z-unit) first, else the band's
    own unit, else that of the vertical axis of ``crs`` (a compound CRS: e.g. NAVD88 height
    (ftUS)), else metres; an unknown unit is refused, and so is a band that names none in a
    CRS of feet without a vertical axis (nothing guessed: such a DEM's heights are feet as a
    rule, and read as metres they would stretch the relief 3.28 times)."""
    name = (given if given is not None else unit or "").strip().lower()
    if not name and crs is not None:
        name = _crs_z_unit(crs, path)
    if name not in Z_UNITS:
        what = f"--z-unit {given!r}" if given is not None else f"the band unit {unit!r} of '{path}'"
        raise InputError(
            f"expected elevations in a length unit ({', '.join(sorted(k for k in Z_UNITS if k))}), found {what}; give --z-unit"
        )
    return Z_UNITS[name], name or "m"


def read_band(ds, band: int, window=None) -> tuple[np.ndarray, np.ndarray]:
    """Band ``band`` of an open rasterio dataset (or its ``window``): the values, float64 with
    NaN where masked, GDAL's scale and offset applied (a packed DEM's ``raw * scale + offset``:
    read raw, a uint16 of decimetres above -500 m passed as 10 times its heights), and the
    mask (rows, cols)."""
    data = ds.read(band, window=window, masked=True)
    values = np.ma.filled(data.astype(np.float64), np.nan)
    scale, offset = float(ds.scales[band - 1]), float(ds.offsets[band - 1])
    if scale != 1.0 or offset != 0.0:
        values = values * scale + offset
    return values, np.ma.getmaskarray(data)


def heights_unit(band_unit: str | None, path, given: str | None, crs: CRS) -> tuple[float, str]:
    """:func:`z_scale` of a raster's band, said in a warning when it is not metres."""
    scale, unit = z_scale(band_unit, path, given, crs)
    if scale != 1.0:
        log.warning("%s: elevations in %s, converted to metres (x %.10g)", Path(path).name, unit, scale)
    return scale, unit


def _crs_z_unit(crs: CRS, path) -> str:
    """The elevations' unit a raster's CRS gives when its band names none ('' for metres)."""
    if (unit := vertical_unit(crs)) is not None:
        return unit
    if crs.is_projected and abs(metre_factor(crs) - 1.0) > 1e-12:
        horizontal = crs.axis_info[0].unit_name
        raise InputError(
            f"expected the unit of the elevations in '{path}', found none: its band names no unit and its CRS "
            f"'{crs.name}' is in {horizontal} with no vertical axis; pass --z-unit (e.g. us-ft, ft or m)"
        )
    return ""


class SeveralBands(InputError):
    """A raster of several bands read without saying which (``count``: how many)."""

    def __init__(self, message: str, count: int):
        super().__init__(message)
        self.count = count


def raster_band(count: int, band: int | None, path) -> int:
    """The band (1-based) to read of a raster of ``count``: ``band`` (--band), else its only
    one; a raster of several without ``band`` is refused (:class:`SeveralBands`)."""
    if band is None:
        if count > 1:
            raise SeveralBands(f"expected a one-band elevation raster at '{path}', found {count} bands: pass --band N (1..{count})", count)
        return 1
    if not 1 <= band <= count:
        raise InputError(f"expected band 1..{count} of '{path}', found band {band}")
    return band


#: A GDAL subdataset name — ``DRIVER:"file":part`` or ``DRIVER:file:part`` — one variable of a
#: netCDF (``NETCDF:"etopo.nc":z``), one dataset of an HDF5 file.
_SUBDATASET = re.compile(r'^(?P<driver>[A-Za-z][A-Za-z0-9_]*):(?P<q>"?)(?P<file>.+?)(?P=q):(?P<part>[^:"]+)$')
#: GDAL's virtual file systems whose next path component names a file on disk.
_VSI = ("/vsizip/", "/vsigzip/", "/vsitar/")


def raster_file(name: str | Path) -> Path | None:
    """The file on disk a raster name refers to (for its existence and its SHA-256): the path
    itself, the file of a GDAL subdataset name (``NETCDF:"etopo.nc":z``) or of a ``/vsizip/``,
    ``/vsigzip/``, ``/vsitar/`` path (``/vsizip/srtm.zip/N38E046.hgt``); None when there is
    none."""
    if Path(name).is_file():
        return Path(name)
    s = str(name)
    m = _SUBDATASET.match(s)
    if m and Path(m["file"]).is_file():
        return Path(m["file"])
    for v in _VSI:
        if s.startswith(v):
            parts = s[len(v) :].split("/")
            for k in range(1, len(parts) + 1):
                head = "/".join(parts[:k]) or "/"
                if Path(head).is_file():
                    return Path(head)
    return None


def raster_name_in(name: str, folder: Path) -> str:
    """``name`` (a path, a subdataset name or a ``/vsi`` path) with its file relative to
    ``folder`` (a TOML file's) when it is relative."""
    m = _SUBDATASET.match(name)
    if m and not Path(name).exists() and not Path(m["file"]).is_absolute():
        return f'{m["driver"]}:"{folder / m["file"]}":{m["part"]}'
    for v in _VSI:
        if name.startswith(v):
            rest = name[len(v) :]
            return name if rest.startswith("/") else v + str(folder / rest)
    return name if Path(name).is_absolute() else str(folder / name)


def open_raster(path):
    """``rasterio.open(path)`` with its NotGeoreferencedWarning silenced: a raster without a
    geotransform is refused in one line (:func:`georeferenced`), not with rasterio's warning
    and its source line on the user's terminal first."""
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        return rasterio.open(path)


def contained(ds, path) -> None:
    """Refuse a container of rasters (a netCDF of several variables, an HDF5 file) opened
    whole: it has no band of its own; the message names its subdatasets, one of which is the
    DEM to pass."""
    if ds.count == 0 and ds.subdatasets:
        names = ", ".join(ds.subdatasets[:8]) + (", ..." if len(ds.subdatasets) > 8 else "")
        raise InputError(
            f"expected a raster of elevations at '{path}', found a container of {len(ds.subdatasets)} rasters ({names}): "
            "pass the one that holds the elevations as the DEM, e.g. " + ds.subdatasets[0]
        )


def georeferenced(transform: Affine, path) -> None:
    """Refuse a raster whose pixels have no place (GDAL's identity geotransform: a plain
    image, a GeoTIFF written without one)."""
    if transform.is_identity:
        raise InputError(
            f"expected georeferenced pixels in '{path}', found no geotransform (an image without coordinates); "
            "georeference it first (gdal_translate -a_ullr / -a_srs, or a world file)"
        )


def raster_geometry(path: str | Path, src_crs=None) -> tuple[Affine, CRS, tuple[int, int]] | None:
    """(transform, horizontal CRS, (rows, cols)) of a GDAL raster from its header alone (for
    :func:`terramesh.input.grid.crop_window`); None for what is not one (a ``.npz``, a file
    that does not open: :func:`read_dem` then says what it is)."""
    from rasterio.errors import RasterioError

    if raster_file(path) is None or Path(path).suffix.lower() in (".npz", ".npy"):
        return None
    try:
        with open_raster(str(path)) as ds:
            if ds.count == 0 or ds.transform.is_identity:
                return None
            return ds.transform, horizontal(source_crs(ds.crs, src_crs, path)), (ds.height, ds.width)
    except RasterioError:
        return None


#: Bytes a raster pixel takes while it is read (the band's own type, its mask, the float64
#: values and the copy NumPy makes filling the mask): what is checked against the memory.
READ_BYTES_PER_PIXEL = 8 + 1 + 8 + 8


def read_dem(path: str | Path, *, src_crs=None, band: int | None = None, z_unit: str | None = None, window: tuple | None = None) -> Dem:
    """Read a DEM raster.

    Parameters
    ----------
    path : str or Path
        Any GDAL raster (GeoTIFF, ``.hgt``, ``.asc``, netCDF/GMT ``.grd``, ...), or ``.npz``
        with explicit coordinates: either ``x`` (cols,), ``y`` (rows,) pixel-centre vectors and
        ``z`` (rows, cols) (optional ``crs`` string), or matplotlib's sample layout
        (``elevation``, ``xmin``, ``xmax``, ``ymin``, ``ymax``, ``dx``, ``dy``; edges).
    src_crs : str, optional
        CRS of the file when the file does not say (GMT grids, ``.npz`` without ``crs``).
    z_unit : str, optional
        Unit of the elevations (``ft``, ``m``, ...) overriding the band's own (GDAL
        ``units``); elevations are converted to metres (logged).
    band : int, optional
        Raster band, 1-based; needed for a raster of several bands (refused without it: its
        first band may be anything — an RGB hillshade's red), else the one band.
    window : (row0, row1, col0, col1), optional
        Read only these pixels (:func:`terramesh.input.grid.crop_window`); the Dem's
        transform is theirs. What is read is checked against the memory available first.

    Returns
    -------
    Dem

    Raises
    ------
    InputError
        Missing or unreadable file, unknown CRS, unsupported layout.
    """
    name, path = str(path), Path(path)
    file = raster_file(name)
    if file is None:
        raise InputError(f"expected a DEM file, found {'a folder' if path.is_dir() else 'nothing'} at '{path}'")
    if path.suffix.lower() == ".npz":
        return _read_npz(path, src_crs, z_unit)
    if path.suffix.lower() == ".npy":
        raise InputError(
            f"expected a raster with coordinates, found a bare .npy '{path.name}'; a .npy is read "
            "as (n, 3) control points (use read_points / a points file), a gridded DEM needs a "
            ".npz with x, y, z arrays"
        )
    from rasterio.errors import RasterioError
    from rasterio.windows import Window

    try:
        with open_raster(name) as ds:
            contained(ds, path)
            georeferenced(ds.transform, path)  # (before the CRS: one the user gave would not help)
            band = raster_band(ds.count, band, path)
            win = None if window is None else Window(window[2], window[0], window[3] - window[2], window[1] - window[0])
            _fits(win.height if win else ds.height, win.width if win else ds.width, path, window is not None)
            values, mask = read_band(ds, band, win)
            # (the window's own transform; rasterio's window_transform uses Affine's deprecated `*`)
            transform = ds.transform if win is None else ds.transform @ Affine.translation(window[2], window[0])
            crs = source_crs(ds.crs, src_crs, path)
            meta = {"driver": ds.driver, "dtype": ds.dtypes[band - 1], "nodata": ds.nodata, "window": list(window) if window else None}
            band_unit = ds.units[band - 1] if ds.units else None
    except RasterioError as exc:
        raise InputError(f"expected a raster GDAL can read at '{path}', found an unreadable file ({exc})") from None
    scale, unit = heights_unit(band_unit, path, z_unit, crs)
    crs = horizontal(crs)
    values = values * scale
    meta["z_unit"] = unit
    _check_units(transform, values.shape, crs, path)
    _check_relief(values, transform, crs, path, unit)
    dem = Dem(values, transform, crs, mask, name, sha256_file(file), meta)
    log.info("read %s: %d x %d %s, CRS %s", path.name, *dem.shape, meta["driver"], crs.name)
    return dem


def _fits(rows: int, cols: int, path, windowed: bool) -> None:
    """Refuse, before reading, a raster (or the window of it a crop needs) that cannot be
    held in the memory available (:data:`READ_BYTES_PER_PIXEL`)."""
    from terramesh.resources import short_of

    need = rows * cols * READ_BYTES_PER_PIXEL
    avail = short_of(need)
    if avail is not None:
        what = "the window of it the crop box needs" if windowed else "the whole raster: no --bbox"
        raise InputError(
            f"expected a DEM that fits in memory, found {rows:,} x {cols:,} pixels to read in '{Path(path).name}' ({what}) "
            f"needing about {_size(need)} with {_size(avail)} available; crop with --bbox or coarsen the raster first "
            "(gdal_translate -r average -tr ...)"
        )


def _size(n: float) -> str:
    """Bytes as GB, or MB under one GB."""
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.2g} MB"


def _check_relief(z: np.ndarray, transform, crs: CRS, path, unit: str) -> None:
    """Warn when the relief exceeds the horizontal extent (a mean slope over 45° across the
    whole DEM): most likely elevations in another unit than the one read."""
    from terramesh.input.crs import EARTH_MAX_ELEVATION, EARTH_MIN_ELEVATION

    if crs.is_geographic or not np.isfinite(z).any():
        return
    if np.nanmax(z) > EARTH_MAX_ELEVATION or np.nanmin(z) < EARTH_MIN_ELEVATION:
        return  # (refused with the range found, unless --any-elevation: one message, not two)
    rows, cols = z.shape
    extent = max(abs(transform.a) * cols, abs(transform.e) * rows)
    relief = float(np.nanmax(z) - np.nanmin(z))
    if relief > extent:
        log.warning(
            "%s: %.0f m of relief over %.0f m across (elevations read in %s): check their unit (--z-unit)",
            Path(path).name,
            relief,
            extent,
            unit,
        )


#: Finer than this (m) no DEM is sampled: such a spacing in a metric CRS is degrees mistaken for metres.
MIN_METRIC_SPACING = 0.05


def _check_units(transform, shape, crs: CRS, path) -> None:
    """Refuse coordinates that cannot be in the CRS's units, naming the likely cause: a
    metric CRS with a spacing under :data:`MIN_METRIC_SPACING` inside ±180° / ±90° (degrees
    declared as metres), or a geographic CRS with coordinates past ±360° / ±90° (metres
    declared as degrees)."""
    rows, cols = shape
    xs = [transform.c, transform.c + transform.a * cols]
    ys = [transform.f, transform.f + transform.e * rows]
    step = min(abs(transform.a), abs(transform.e))
    in_degrees = max(map(abs, xs)) <= 180.0 and max(map(abs, ys)) <= 90.0
    if not crs.is_geographic and step < MIN_METRIC_SPACING and in_degrees:
        raise InputError(
            f"expected a DEM in the metres of {crs.name}, found a {step:.3g} m spacing and coordinates within "
            f"±180 / ±90 in '{path}': they look like longitude/latitude — pass --src-crs EPSG:4326 (or the file's real CRS)"
        )
    if crs.is_geographic and not can_be_degrees(max(map(abs, xs)), max(map(abs, ys))):
        raise InputError(
            f"expected longitudes and latitudes for {crs.name}, found x {min(xs):.6g} .. {max(xs):.6g}, "
            f"y {min(ys):.6g} .. {max(ys):.6g} in '{path}': they look like projected metres — pass the file's real CRS with --src-crs"
        )


def _uniform_step(v: np.ndarray, name: str, path) -> float:
    if v.ndim != 1 or len(v) < 2:
        raise InputError(f"expected '{name}' in '{path}' as a 1-D vector of at least 2 values, found shape {v.shape}")
    d = np.diff(v)
    step = float(np.mean(d))
    if step == 0 or np.max(np.abs(d - step)) > 1e-6 * abs(step):
        raise InputError(f"expected uniformly spaced '{name}' coordinates in '{path}', found steps {d.min()}..{d.max()}")
    return step


def _read_npz(path: Path, src_crs, z_unit: str | None = None) -> Dem:
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as exc:  # numpy raises several unrelated types for a corrupt zip
        raise InputError(f"expected a readable .npz at '{path}', found a corrupt file ({exc})") from None
    stored = str(arrays["crs"]) if "crs" in arrays else None
    crs = source_crs(stored, src_crs, path)
    if {"x", "y", "z"} <= arrays.keys():
        x, y, z = (np.asarray(arrays[k], dtype=np.float64) for k in ("x", "y", "z"))
        if z.ndim == 1:
            raise InputError(f"'{path}' holds 1-D x, y, z: that is control points; read it with read_points")
        if z.shape != (len(y), len(x)):
            raise InputError(f"expected z of shape (len(y), len(x)) = ({len(y)}, {len(x)}) in '{path}', found {z.shape}")
        dx, dy = _uniform_step(x, "x", path), _uniform_step(y, "y", path)
        transform = Affine(dx, 0.0, x[0] - dx / 2, 0.0, dy, y[0] - dy / 2)
    elif {"elevation", "xmin", "xmax", "ymin", "ymax", "dx", "dy"} <= arrays.keys():
        # matplotlib's sample layout: edges, and ymin is the edge of row 0 (north when ymin > ymax).
        z = np.asarray(arrays["elevation"], dtype=np.float64)
        x0, x1, y0, y1 = (float(arrays[k]) for k in ("xmin", "xmax", "ymin", "ymax"))
        dx, dy = float(arrays["dx"]), float(arrays["dy"])
        rows, cols = z.shape
        for lo, hi, step, n, name in ((x0, x1, dx, cols, "x"), (y0, y1, dy, rows, "y")):
            if abs(abs(hi - lo) - n * step) > 1e-3 * step:
                raise InputError(f"expected the {name} extent of '{path}' to span {n} cells of {step}, found {abs(hi - lo)}")
        transform = Affine(np.sign(x1 - x0) * dx, 0.0, x0, 0.0, np.sign(y1 - y0) * dy, y0)
    else:
        raise InputError(f"expected arrays x, y, z (or matplotlib's elevation/xmin/.../dy) in '{path}', found {sorted(arrays)}")
    if transform.a < 0:  # columns must run east: flip so the transform is north-up convention
        z = z[:, ::-1]
        transform = Affine(-transform.a, 0.0, transform.c + transform.a * z.shape[1], 0.0, transform.e, transform.f)
    if transform.e > 0:  # rows run north: flip so row 0 is north
        z = z[::-1, :]
        transform = Affine(transform.a, 0.0, transform.c, 0.0, -transform.e, transform.f + transform.e * z.shape[0])
    scale, unit = heights_unit(None, path, z_unit, crs)
    z, crs = z * scale, horizontal(crs)
    _check_units(transform, z.shape, crs, path)
    dem = Dem(z, transform, crs, ~np.isfinite(z), str(path), sha256_file(path), {"driver": "npz", "z_unit": unit})
    log.info("read %s: %d x %d npz, CRS %s", path.name, *dem.shape, crs.name)
    return dem


def _read_table(path: Path) -> np.ndarray:
    text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    rows = [(i + 1, ln.strip()) for i, ln in enumerate(text) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(f"expected x, y, z rows in '{path}', found an empty file")
    # The separator from the first row: semicolons (then a comma is the decimal mark, as in
    # the CSV of locales that write 46,5), else commas, else whitespace. Any of them at once
    # read "46,5;38,2;1200" as 46, 5, 38: coordinates that were not in the file.
    head = rows[0][1]
    sep = r"\s*;\s*" if ";" in head else r"\s*,\s*" if "," in head else r"\s+"
    comma = ";" in head
    split = re.compile(sep)
    cols = (0, 1, 2)
    first = [v.replace(",", ".") if comma else v for v in split.split(head)]
    try:
        [float(v) for v in first]
    except ValueError:  # a header: pick columns by name
        if not all(any(ch.isalpha() for ch in h) for h in first):  # (numbers that do not parse: not a header)
            raise InputError(
                f"expected three numbers x, y, z on line {rows[0][0]} of '{path}' (separated by semicolons, commas or "
                f"whitespace), found {head!r}"
            ) from None
        names = [h.strip().strip('"').lower() for h in first]
        aliases = (
            ("x", "lon", "longitude", "easting", "e"),
            ("y", "lat", "latitude", "northing", "n"),
            ("z", "elev", "elevation", "height", "alt", "altitude", "h"),
        )
        # (no next() over a generator here: a StopIteration inside one is a RuntimeError)
        missing = [group[0] for group in aliases if not any(a in names for a in group)]
        if missing:
            raise InputError(
                f"expected a header naming x (lon, easting), y (lat, northing) and z (elevation, height) columns in '{path}', "
                f"found columns {names}"
            ) from None
        cols = tuple(names.index([a for a in group if a in names][0]) for group in aliases)
        rows = rows[1:]
    else:
        if len(first) != 3:  # (without a header, which three of four or more columns is a guess)
            raise InputError(f"expected three columns x y z in '{path}' (or a header naming them), found {len(first)} on line {rows[0][0]}")
    out = np.empty((len(rows), 3))
    for k, (lineno, ln) in enumerate(rows):  # text parsing; not a loop over mesh cells
        parts = split.split(ln)
        try:
            out[k] = [float(parts[c].replace(",", ".") if comma else parts[c]) for c in cols]
        except (ValueError, IndexError):
            raise InputError(f"expected three numbers x, y, z on line {lineno} of '{path}', found {ln!r}") from None
    return out


def read_points(path: str | Path, *, src_crs=None, z_unit: str | None = None) -> Points:
    """Read scattered elevation control points.

    Parameters
    ----------
    path : str or Path
        CSV / XYZ text (comma, semicolon — with decimal commas or points — or whitespace
        separated, as its first row is; an optional header naming
        x/lon/easting, y/lat/northing, z/elevation columns; ``#`` comments), ``.npy`` holding an
        (n, 3) array, or ``.npz`` with 1-D ``x``, ``y``, ``z`` (optional ``crs``).
    src_crs : str
        CRS of x, y. Required unless the file stores one: a text file cannot say.
    z_unit : str, optional
        Unit of z (``ft``, ``us-ft``, ``m``, ...; converted to metres, said): by default that
        of a compound CRS's vertical axis, else metres — refused in a CRS of feet without one
        (as for a raster band that names no unit: :func:`z_scale`).

    Returns
    -------
    Points
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a control-point file, found {'a folder' if path.is_dir() else 'nothing'} at '{path}'")
    suffix = path.suffix.lower()
    stored = None
    if suffix == ".npy":
        try:
            xyz = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise InputError(f"expected a readable .npy at '{path}', found a corrupt file ({exc})") from None
        if xyz.dtype.names:
            xyz = np.column_stack([xyz[k] for k in ("x", "y", "z")])
    elif suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as f:
                xyz = np.column_stack([np.ravel(f[k]) for k in ("x", "y", "z")])
                stored = str(f["crs"]) if "crs" in f.files else None
        except KeyError:
            raise InputError(f"expected 1-D arrays x, y, z in '{path}'") from None
        except Exception as exc:
            raise InputError(f"expected a readable .npz at '{path}', found a corrupt file ({exc})") from None
    else:
        xyz = _read_table(path)
    crs = source_crs(stored, src_crs, path)
    if crs.is_geographic and len(xyz) and not can_be_degrees(np.abs(xyz[:, 0]).max(), np.abs(xyz[:, 1]).max()):
        raise InputError(
            f"expected longitudes and latitudes for {crs.name} in '{path}', found x {xyz[:, 0].min():.6g} .. {xyz[:, 0].max():.6g}, "
            f"y {xyz[:, 1].min():.6g} .. {xyz[:, 1].max():.6g}: the columns or the CRS are not what they seem (--src-crs, a header)"
        )
    scale, _ = heights_unit(None, path, z_unit, crs)
    pts = Points(xyz, horizontal(crs), str(path), sha256_file(path))
    if scale != 1.0:  # (after the record has checked the shape)
        pts = replace(pts, xyz=pts.xyz * np.array([1.0, 1.0, scale]))
    log.info("read %s: %d control points, CRS %s", path.name, len(pts.xyz), crs.name)
    return pts


#: How far (a fraction of the step) a control point may lie from its lattice node and still be
#: read as on it: text rounds coordinates (ETOPO2's 2′ printed to six decimals is 1.5e-5 of
#: the step off), a scattered set is nowhere near.
LATTICE_TOL = 1e-3


def lattice_dem(pts: Points) -> Dem | None:
    """The raster that control points are when they are one: every node of a regular
    lattice — x and y each at one step, each point within :data:`LATTICE_TOL` of the step of
    its node — exactly once, in any order (a gridded XYZ from GDAL, GMT's ``grd2xyz``, a
    GEBCO or EMODnet download). None for anything else: scattered points, a lattice with a
    node missing or repeated (nothing is filled or dropped to make one).

    Returns
    -------
    Dem or None
        North-up, its pixel centres the lattice's nodes, in the points' CRS and metres.
    """
    xyz = pts.xyz
    if len(xyz) < 4:
        return None
    nodes = [_lattice_axis(xyz[:, k]) for k in (0, 1)]
    if any(a is None for a in nodes):
        return None
    (ix, nx, x0, dx), (iy, ny, y0, dy) = nodes
    if nx * ny != len(xyz):
        return None
    key = iy * nx + ix
    if np.count_nonzero(np.bincount(key, minlength=nx * ny)) != nx * ny:  # (a node twice, so another never)
        return None
    values = np.empty((ny, nx))
    values[ny - 1 - iy, ix] = xyz[:, 2]  # (row 0 north)
    transform = Affine(dx, 0.0, x0 - dx / 2, 0.0, -dy, y0 + dy * (ny - 0.5))
    return Dem(values, transform, pts.crs, np.zeros(values.shape, bool), pts.source, pts.sha256, {"driver": "control-point lattice"})


def _lattice_axis(v: np.ndarray):
    """(each value's node index, node count, first node, step) when the values ``v`` lie on
    nodes of one step (to :data:`LATTICE_TOL` of it), every node used; else None."""
    u = np.unique(v)
    if len(u) < 2:
        return None
    gaps = np.diff(u)
    # (values of one node, a few ulps or a rounded digit apart, against the step between nodes)
    new = gaps > 0.5 * gaps.max()
    n = int(np.count_nonzero(new)) + 1
    step = (u[-1] - u[0]) / (n - 1)
    idx = np.rint((v - u[0]) / step).astype(np.int64)
    if np.max(np.abs(v - (u[0] + step * idx))) > LATTICE_TOL * step or idx.max() != n - 1:
        return None
    return idx, n, float(u[0]), float(step)


def is_points_file(path: str | Path) -> bool:
    """True when ``path`` is read as control points rather than a raster (by suffix/layout)."""
    path = Path(path)
    s = path.suffix.lower()
    if s in POINT_SUFFIXES or s == ".npy":
        return True
    if s == ".npz" and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as f:
                return "z" in f.files and np.ndim(f["z"]) == 1
        except Exception:
            return False
    return False
