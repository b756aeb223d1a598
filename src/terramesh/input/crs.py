"""The one module that owns geographic conventions.

Conventions (see DESIGN.md): metres; x easting, y northing, z elevation up; geographic
(degree) coordinates are reprojected before meshing and meshing in degrees is an error.
Every CRS handed around inside terramesh is a :class:`pyproj.CRS`; axis order is always
(x, y) = (easting/longitude, northing/latitude), whatever the CRS's authority says.
"""

from __future__ import annotations

import hashlib
import logging
import math
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from terramesh.errors import InputError

log = logging.getLogger(__name__)

BBox = tuple[float, float, float, float]  # (west, south, east, north) = (xmin, ymin, xmax, ymax)

#: Earth's elevation range (m): the deepest trench (Challenger Deep, -10,935 m) and the highest
#: summit (8,849 m), rounded out. Elevations beyond it are refused unless the user says so
#: (--any-elevation): they are usually feet, centimetres or an unmasked nodata value.
EARTH_MIN_ELEVATION = -11_000.0
EARTH_MAX_ELEVATION = 9_000.0


def parse_crs(value, what: str = "CRS") -> CRS:
    """Parse a user CRS (``"EPSG:32638"``, WKT, PROJ string, int EPSG code or CRS).

    Raises
    ------
    InputError
        If pyproj cannot interpret it.
    """
    if isinstance(value, CRS):
        return value
    try:
        if hasattr(value, "to_wkt"):  # rasterio CRS
            return CRS.from_wkt(value.to_wkt())
        return CRS.from_user_input(value)
    except (CRSError, TypeError, ValueError) as exc:
        raise InputError(f"expected a {what} such as 'EPSG:32638', found {value!r} ({exc})") from None


def crs_label(crs: CRS) -> str:
    """A short name of ``crs`` for people: its authority code ('EPSG:32638'; a compound CRS's
    codes joined, 'EPSG:32610+5703'), else its PROJ string, else its name — never a WKT (a
    GeoTIFF's CRS without a code printed whole as its ``to_string``)."""
    auth = crs.to_authority()
    if auth:
        return ":".join(auth)
    parts = [c.to_authority() for c in crs.sub_crs_list] if crs.is_compound else []
    if parts and all(parts) and len({a for a, _ in parts}) == 1:
        return parts[0][0] + ":" + "+".join(code for _, code in parts)
    text = crs.to_string()
    return text if text.startswith("+") or len(text) <= 40 else crs.name


def can_be_degrees(x_abs: float, y_abs: float) -> bool:
    """Whether coordinates of largest magnitudes ``x_abs``, ``y_abs`` can be longitudes and
    latitudes (|x| <= 360, |y| <= 90): past them they are metres declared as degrees."""
    return x_abs <= 360.0 and y_abs <= 90.0 + 1e-6


def horizontal(crs: CRS) -> CRS:
    """The horizontal part of a compound CRS (``crs`` itself otherwise): heights are metres
    once read, so a vertical CRS (e.g. NAVD88 height (ftUS)) does not go with the mesh."""
    if not crs.is_compound:
        return crs
    return next((c for c in crs.sub_crs_list if not c.is_vertical), crs)


def vertical_unit(crs: CRS) -> str | None:
    """The unit name (lower case) of a compound CRS's vertical axis, or None without one."""
    vertical = [c for c in crs.sub_crs_list if c.is_vertical] if crs.is_compound else []
    return vertical[0].axis_info[0].unit_name.strip().lower() if vertical else None


def wrap_longitudes(lon: np.ndarray, centre: float) -> np.ndarray:
    """Longitudes (degrees) moved by whole turns into ``centre`` ± 180."""
    return centre + (lon - centre + 180.0) % 360.0 - 180.0


def prime_meridian_at(crs: CRS, pm: float) -> CRS:
    """The geographic ``crs`` with its longitudes counted from ``pm`` degrees east of
    Greenwich (same datum, same points: a raster's longitudes shifted by -pm lie on it)."""
    import warnings

    with warnings.catch_warnings():  # (pyproj's "you may lose information": a geographic CRS keeps its datum)
        warnings.simplefilter("ignore", UserWarning)
        return CRS.from_proj4(f"{crs.to_proj4()} +pm={pm:g}")


def is_geographic(crs: CRS) -> bool:
    """True when the CRS's horizontal axes are angles (degrees), not lengths."""
    return bool(crs.is_geographic)


def metre_factor(crs: CRS) -> float:
    """Metres per horizontal unit of a projected CRS (1.0 for metres, 0.3048 for feet)."""
    axes = [a for a in crs.axis_info if a.direction.lower() in ("east", "north", "west", "south")]
    if not axes:
        axes = crs.axis_info[:2]
    factors = {round(a.unit_conversion_factor, 12) for a in axes}
    if len(factors) != 1:
        raise InputError(f"expected a CRS with the same unit on both horizontal axes, found {factors}")
    return float(factors.pop())


def require_metric(crs: CRS, what: str = "mesh CRS") -> None:
    """Refuse to mesh in anything but a projected CRS in metres.

    Raises
    ------
    InputError
        If ``crs`` is geographic or its unit is not the metre.
    """
    if is_geographic(crs):
        raise InputError(
            f"expected a projected {what} in metres, found geographic '{crs.name}' (degrees); "
            "terramesh never meshes in degrees: reproject (the default picks the UTM zone of "
            "the box centre) or pass a metric --crs such as EPSG:32638"
        )
    if not crs.is_projected:
        raise InputError(f"expected a projected {what} in metres, found '{crs.name}' ({crs.type_name})")
    f = metre_factor(crs)
    if abs(f - 1.0) > 1e-12:
        raise InputError(
            f"expected a {what} whose unit is the metre, found '{crs.name}' with a unit of {f} m; "
            "pass a metric --crs (e.g. the UTM zone) to reproject"
        )


def utm_crs(lon: float, lat: float) -> CRS:
    """The WGS 84 / UTM zone CRS containing a point (EPSG:326zz north, 327zz south).

    Norway's and Svalbard's zone exceptions are not applied: the standard 6° zones keep
    the choice predictable from the coordinates alone.
    """
    if -540.0 <= lon <= 540.0:  # (a raster in 0..360 longitudes, or past the antimeridian: the same meridians)
        lon = (lon + 180.0) % 360.0 - 180.0
    if not (-180.0 <= lon <= 180.0 and -80.0 <= lat <= 84.0):
        polar = " (e.g. EPSG:5041, UPS North)" if lat > 84.0 else " (e.g. EPSG:5042, UPS South)" if lat < -80.0 else ""
        raise InputError(
            f"expected a box centre inside the UTM domain (lon -180..180, lat -80..84), "
            f"found lon {lon:.4f}, lat {lat:.4f}; pass a metric --crs explicitly{polar}"
        )
    zone = min(int(math.floor((lon + 180.0) / 6.0)) + 1, 60)
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


#: The most |k - 1| UTM's point scale k reaches inside its own 6° zone is ~0.1 % (0.9996 on
#: the central meridian, 1.001 at the zone's edge on the equator): an input whose box reaches
#: past this in the zone picked for it is stretched over more than the zone was made for.
MAX_SCALE_ERROR = 0.0015
#: UTM's own largest |k - 1| inside its zone (1.001 at the zone's edge on the equator).
UTM_ZONE_SCALE_ERROR = 0.001


def scale_error(crs: CRS, box: BBox, src: CRS) -> float:
    """The largest ``|k - 1|`` of the projection ``crs``'s point scales ``k`` — along the
    meridian and along the parallel, equal in a conformal one — over the box ``box`` =
    (x0, y0, x1, y1) in ``src``: its edges (21 points a side) and centre."""
    from pyproj import Proj

    x0, y0, x1, y1 = box
    t = np.linspace(0.0, 1.0, 21)
    xs = np.concatenate([x0 + t * (x1 - x0), np.full(21, x1), x1 - t * (x1 - x0), np.full(21, x0), [(x0 + x1) / 2]])
    ys = np.concatenate([np.full(21, y0), y0 + t * (y1 - y0), np.full(21, y1), y1 - t * (y1 - y0), [(y0 + y1) / 2]])
    lon, lat = transformer(src, CRS.from_epsg(4326)).transform(xs, ys)
    f = Proj(crs).get_factors(lon, lat)
    return float(np.nanmax(np.abs(np.concatenate([np.asarray(f.meridional_scale), np.asarray(f.parallel_scale)]) - 1.0)))


def transformer(src: CRS, dst: CRS) -> Transformer:
    """A pyproj transformer with (x, y) = (easting/lon, northing/lat) axis order."""
    return Transformer.from_crs(src, dst, always_xy=True)


def transform_bbox(bbox: BBox, src: CRS, dst: CRS) -> BBox:
    """The bounding box, in ``dst``, of a box given in ``src`` (edges densified).

    The result encloses the reprojected box; use :func:`inner_bbox` for the largest
    axis-aligned box inside it.
    """
    if src == dst:
        return tuple(float(v) for v in bbox)
    return tuple(float(v) for v in transformer(src, dst).transform_bounds(*bbox, densify_pts=101))


def box_outline(bbox: BBox, n: int = 101) -> np.ndarray:
    """Densified outline of a box, (4n, 2), counter-clockwise from the south-west corner."""
    w, s, e, nn = bbox
    t = np.linspace(0.0, 1.0, n, endpoint=False)
    south = np.column_stack([w + (e - w) * t, np.full(n, s)])
    east = np.column_stack([np.full(n, e), s + (nn - s) * t])
    north = np.column_stack([e - (e - w) * t, np.full(n, nn)])
    west = np.column_stack([np.full(n, w), nn - (nn - s) * t])
    return np.vstack([south, east, north, west])


def inner_bbox(bbox: BBox, src: CRS, dst: CRS, say: bool = True) -> BBox:
    """The largest axis-aligned box in ``dst`` whose edges stay inside the image of ``bbox``.

    A lon/lat box becomes a curved quadrilateral in UTM; meshing its enclosing rectangle would
    need data from outside the box, so the mesh covers the inner rectangle instead: the
    innermost x of the west edge, the innermost y of the south edge, and so on — or, where
    that keeps under :data:`INNER_FRACTION` of the box (turned in ``dst``), the largest
    rectangle inside it (:func:`largest_inner_rectangle`), warned unless ``say`` is False.
    """
    if src == dst:
        return tuple(float(v) for v in bbox)
    n = 101
    ring = box_outline(bbox, n)
    x, y = transformer(src, dst).transform(ring[:, 0], ring[:, 1])
    x, y = np.asarray(x), np.asarray(y)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InputError(f"the box {bbox} cannot be projected to '{dst.name}' (non-finite coordinates)")
    south, east, north, west = (slice(k * n, (k + 1) * n + (1 if k < 3 else 0)) for k in range(4))
    box = (float(np.max(x[west])), float(np.max(y[south])), float(np.min(x[east])), float(np.min(y[north])))
    import shapely

    outline = shapely.Polygon(np.column_stack([x, y]))
    if box[0] < box[2] and box[1] < box[3] and (box[2] - box[0]) * (box[3] - box[1]) >= INNER_FRACTION * outline.area:
        return box
    # Turned in ``dst`` (a CRS made for elsewhere: a continent's Lambert far from its central
    # meridian), the edges' innermost values leave a sliver or nothing: the largest rectangle
    # inside the outline instead, said with the share of the box it covers.
    inner = largest_inner_rectangle(outline)
    turn = math.degrees(math.atan2(y[n - 1] - y[0], x[n - 1] - x[0]))
    share = (inner[2] - inner[0]) * (inner[3] - inner[1]) / outline.area
    if say:
        log.warning(
            "the box is turned %.0f° in %s: the mesh covers the largest rectangle inside it, %.0f %% of its area "
            "(a CRS made for the area, e.g. its UTM zone, keeps nearly all of it)",
            turn,
            dst.name,
            100 * share,
        )
    return inner


#: Below this share of the projected box's area the edges' innermost values are not the box's
#: inner rectangle (a UTM box keeps ~99 %).
INNER_FRACTION = 0.9


def largest_inner_rectangle(polygon, samples: int = 257) -> BBox:
    """The largest axis-aligned rectangle (W, S, E, N) inside ``polygon`` (a shapely polygon
    whose vertical cuts are single segments, convex or not): over pairs of ``samples``
    abscissae a < b, the tallest rectangle on [a, b] spans the lowest top and the highest
    bottom of the cuts between them; the pair of largest area wins, shrunk until inside (by
    1e-9 of the polygon's size, then more where a bulging edge dips between two cuts).

    Raises
    ------
    InputError
        A polygon with no area.
    """
    import shapely

    x0, y0, x1, y1 = polygon.bounds
    xs = np.linspace(x0, x1, samples)[1:-1]
    cuts = shapely.intersection(shapely.linestrings([[[v, y0 - 1.0], [v, y1 + 1.0]] for v in xs]), polygon)
    b = shapely.bounds(cuts)  # (n, 4): x, lo, x, hi per vertical cut
    lo, hi = np.nan_to_num(b[:, 1], nan=np.inf), np.nan_to_num(b[:, 3], nan=-np.inf)
    best, pick = 0.0, None
    for a in range(len(xs) - 1):  # (255 rows of running extremes: no pair left out)
        top = np.minimum.accumulate(hi[a:])[1:]
        bottom = np.maximum.accumulate(lo[a:])[1:]
        area = (xs[a + 1 :] - xs[a]) * np.maximum(top - bottom, 0.0)
        k = int(np.argmax(area))
        if area[k] > best:
            best, pick = float(area[k]), (float(xs[a]), float(bottom[k]), float(xs[a + 1 + k]), float(top[k]))
    if pick is None:
        raise InputError(f"expected a box with an area, found none inside {polygon.wkt[:80]}")
    pad = 1e-9 * max(x1 - x0, y1 - y0)
    for _ in range(60):
        rect = (pick[0] + pad, pick[1] + pad, pick[2] - pad, pick[3] - pad)
        if polygon.contains(shapely.box(*rect)):
            return rect
        pad *= 4.0
    raise InputError(f"expected a rectangle inside the box, found none inside {polygon.wkt[:80]}")


def sha256_file(path: str | Path) -> str:
    """SHA-256 hex digest of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
