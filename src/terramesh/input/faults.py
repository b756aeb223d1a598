"""Fault traces: read (GeoJSON, Shapefile, GeoPackage, … via pyogrio), reproject, clip, check.

A trace is a LineString or MultiLineString in any CRS the file declares; it is reprojected to
the mesh CRS and clipped to the block's rectangle. Each fault carries a name (the attribute
``name_field``; a feature without one is named ``feature_<index>``), a dip in
degrees (``--dip NAME=DEG`` first, else the attribute ``dip_field`` — GEM's ``average_dip`` is
a number or a ``"(preferred,min,max)"`` string — else vertical, said in one warning), the dip direction
(the attribute ``dip_dir_field``, degrees or a compass point, else GEM's convention: to the
right of the trace's direction, right-hand rule) and a depth extent
(m below the surface; default the whole block). Features sharing a name are one fault of
several parts.

Only what reaches the block is checked, so a global catalogue works as it is: refused with an
error naming the fault are traces in the block that are no lines, have no length or cross
themselves there, and no fault left inside the block. Features outside the block, and those
without a geometry, are dropped, each kind counted in one warning (the unnamed ones kept, in
another). A stretch of trace on the block's walls is the wall itself: dropped, warned. A stretch
of trace that an earlier fault in the file already has (merged catalogues repeat faults: GEM's
SHARE copy of EMME's ``TRCS103`` in East Azerbaijan) is kept once, in the earlier fault, with
a warning giving its length; the later fault keeps the rest of its trace (a splay where it
leaves the shared stretch) and is dropped, with a warning, when nothing is left.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from terramesh.errors import InputError, require
from terramesh.input.crs import can_be_degrees, parse_crs, transformer

log = logging.getLogger(__name__)

#: Traces within this distance (m, the mesh CRS) of each other are one line where they run
#: together: reprojection leaves shared vertices apart by far less.
SHARED_TOL = 1.0


@dataclass(frozen=True, eq=False)
class Fault:
    """One fault in the mesh CRS.

    name : str
    parts : tuple of (k, 2) float64 arrays — the clipped trace(s), metres
    dip : float — degrees from horizontal (90 = vertical)
    dip_direction : float or None — azimuth (degrees clockwise from north) of the dip,
        None for vertical faults
    depth : float or None — depth extent below the surface (m), None = to the bottom
    attributes : dict — the source feature's attributes (first part's)
    """

    name: str
    parts: tuple
    dip: float = 90.0
    dip_direction: float | None = None
    depth: float | None = None
    attributes: dict = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(sum(np.hypot(*np.diff(p, axis=0).T).sum() for p in self.parts))


def parse_dip(value) -> float | None:
    """A dip in degrees from a number or GEM's ``"(preferred,min,max)"`` string; None if absent."""
    if value is None:
        return None
    if isinstance(value, (int, float, np.floating, np.integer)):
        v = float(value)
    else:
        text = str(value).strip()
        if text in ("", "None", "nan", "NaN", "null"):
            return None
        m = re.match(r"^\(?\s*([-+0-9.eE]+)", text)
        if not m:
            raise InputError(f"expected a dip in degrees or '(preferred,min,max)', found {value!r}")
        v = float(m.group(1))
    if not np.isfinite(v):
        return None
    if not 0 < v <= 90:
        raise InputError(f"expected a dip in (0, 90] degrees, found {v}")
    return v


_COMPASS = {name: 22.5 * i for i, name in enumerate("N NNE NE ENE E ESE SE SSE S SSW SW WSW W WNW NW NNW".split())}


def parse_azimuth(value) -> float | None:
    """A dip direction in degrees clockwise from north from a number or a compass point
    (``N``, ``SW``, ``NNE``, …); None if absent."""
    if value is None:
        return None
    if isinstance(value, (int, float, np.floating, np.integer)):
        v = float(value)
        return None if not np.isfinite(v) else v % 360.0
    text = str(value).strip().upper()
    if text in ("", "NONE", "NAN", "NULL"):
        return None
    if text in _COMPASS:
        return _COMPASS[text]
    try:
        return float(text) % 360.0
    except ValueError:
        raise InputError(f"expected a dip direction in degrees or a compass point (N, SW, ...), found {value!r}") from None


def _strike_azimuth(part: np.ndarray) -> float:
    """Mean direction of a trace from its first to its last point (degrees from north)."""
    d = part[-1] - part[0]
    return float(np.degrees(np.arctan2(d[0], d[1])) % 360.0)


def read_faults(
    path: str | Path,
    crs,
    bbox: tuple,
    *,
    name_field: str = "name",
    dip_field: str = "average_dip",
    dip_dir_field: str = "dip_dir",
    dips: dict | None = None,
    depth: float | None = None,
    src_crs=None,
    layer: str | None = None,
    as_vertical: bool = False,
) -> tuple[Fault, ...]:
    """Read fault traces, in the mesh CRS, clipped to ``bbox`` = (x0, y0, x1, y1) (m).

    Parameters
    ----------
    path : str or Path
        Any vector file GDAL/OGR reads (GeoJSON, Shapefile, GeoPackage, …).
    crs : pyproj.CRS
        The mesh CRS.
    name_field, dip_field, dip_dir_field : str
        Attributes holding the fault name, dip and dip direction (the last optional: absent
        or empty, GEM's right-hand rule applies).
    dips : dict, optional
        ``{name: degrees}`` overriding the file's dips.
    depth : float or dict, optional
        Depth extent (m below the surface) of every fault, or ``{name: depth}`` per fault;
        default (and for faults not named) the whole block.
    src_crs : optional
        CRS of the file when it declares none.
    layer : str, optional
        The layer to read from a file of several (a GeoPackage's); a file of several layers
        without it is refused, naming them (not read from its first).
    as_vertical : bool
        The faults will be meshed vertical whatever their dips (``--vertical-faults``): the
        sections of one name need not agree on theirs.
    """
    require("pyogrio")
    require("shapely")
    import shapely

    path = Path(path)
    if not path.exists():
        raise InputError(f"expected a fault trace file at '{path}', found nothing")
    if path.is_file() and path.stat().st_size == 0:  # (GDAL's own words for it: "not recognized as ... a supported file format")
        raise InputError(f"expected a fault trace file at '{path}', found an empty file")
    meta, geoms, values = _read_layer(path, layer)
    fields = list(meta.get("fields", []))
    shapes = shapely.from_wkb(geoms)  # (None where a feature has no geometry)
    file_crs = _trace_crs(meta, shapes, src_crs, path)
    name_field, dip_field, dip_dir_field = (_field(fields, f, path) for f in (name_field, dip_field, dip_dir_field))
    if name_field not in fields:
        raise InputError(f"expected a name attribute '{name_field}' in '{path}', found attributes {fields}")
    depths = depth if isinstance(depth, dict) else {}
    for v in list(depths.values()) if isinstance(depth, dict) else [depth]:
        if v is not None and not (isinstance(v, (int, float)) and v > 0):
            raise InputError(f"expected a positive fault depth in metres, found {v!r}")
    col = {f: values[i] for i, f in enumerate(fields)}
    found, attrs, every = _clipped_traces(shapes, col, name_field, transformer(file_crs, crs), bbox)
    found = _shared_kept_once(_off_the_walls(found, bbox))
    if not found:
        x0, y0, x1, y1 = bbox
        raise InputError(
            f"expected at least one fault trace inside the block ({x0:.0f}, {y0:.0f}, {x1:.0f}, {y1:.0f}) m, found none in '{path}'"
        )
    dips = dict(dips or {})
    for what, given in (("--dip", dips), ("fault_depth", depths)):
        unknown = sorted(set(given) - set(found))
        if unknown:
            raise InputError(f"expected {what} names among the faults {sorted(found)}, found unknown {unknown}")
    out, vertical = [], []
    for name, parts in found.items():
        a = attrs[name]
        dip = _dip(name, dips.get(name), a, dip_field)
        sections = [] if as_vertical else [{f: _plain(col[f][k]) for f in col} for k in every[name]]  # (dips unused: none to agree)
        _one_dip(name, dip, dips.get(name), sections, (dip_field, dip_dir_field))
        if dip is None:
            dip = 90.0
            vertical.append(name)
        ddir = None if dip == 90.0 else _dip_direction(name, parts[0], a, dip_dir_field)
        extent = depths.get(name) if isinstance(depth, dict) else depth
        out.append(Fault(name, tuple(parts), dip, ddir, None if extent is None else float(extent), a))
    if vertical:  # (a dip filled in: said, once)
        log.warning(
            "%s with no dip in '%s': meshed as vertical (%s); give a dip with --dip NAME=DEG, or --vertical-faults to mesh all so",
            _features(len(vertical), "fault"),
            dip_field,
            _listed(vertical),
        )
    log.info("faults: %d in the block (%s)", len(out), ", ".join(f.name for f in out))
    return tuple(out)


def _read_layer(path: Path, layer: str | None):
    """(meta, WKB geometries, attribute columns) of the file's one layer, or ``layer``; a
    file of several layers without ``layer`` is refused, naming them (not read from its
    first, as OGR would)."""
    import pyogrio

    try:
        layers = [str(n) for n in pyogrio.list_layers(path)[:, 0]]
    except Exception as exc:  # pyogrio raises its own DataSourceError etc.
        raise InputError(f"expected a vector file of fault traces at '{path}', found: {exc}") from None
    if layer is None and len(layers) > 1:
        raise InputError(
            f"expected one layer of fault traces in '{path}', found {len(layers)} ({', '.join(layers)}): pass --fault-layer NAME"
        )
    if layer is not None and layer not in layers:
        raise InputError(f"expected --fault-layer among the layers of '{path}' ({', '.join(layers)}), found '{layer}'")
    try:
        meta, _, geoms, values = pyogrio.raw.read(path, layer=layer)
    except Exception as exc:
        raise InputError(f"expected a vector file of fault traces at '{path}', found: {exc}") from None
    return meta, geoms, values


#: A dBase field name's most characters: a Shapefile's attributes are cut to them (GEM's
#: shapefile of the active faults has ``average_di`` for ``average_dip``).
DBF_NAME_LENGTH = 10


def _field(fields: list, wanted: str, path) -> str:
    """The attribute of ``fields`` that ``wanted`` names: itself, else the one field equal to
    it but for case, else to its first :data:`DBF_NAME_LENGTH` characters (a Shapefile's
    cut name; said); ``wanted`` as it is when none is (the caller decides what missing
    means)."""
    if wanted in fields:
        return wanted
    for key in (wanted.lower(), wanted[:DBF_NAME_LENGTH].lower()):
        same = [f for f in fields if f.lower() == key]
        if len(same) == 1:
            if same[0].lower() != wanted.lower():
                log.info(
                    "%s: attribute '%s' read for '%s' (a Shapefile cuts names to %d characters)",
                    Path(path).name,
                    same[0],
                    wanted,
                    DBF_NAME_LENGTH,
                )
            return same[0]
    return wanted


def _trace_crs(meta: dict, shapes, src_crs, path):
    """The traces' CRS: the file's; ``src_crs`` (--fault-crs) fills a missing one and must
    agree with a declared one — except a geographic CRS the coordinates cannot be in (past
    ±360° / ±90°): a GeoJSON that declares nothing reads as CRS84 (RFC 7946), so metres
    written without a CRS come in so; --fault-crs then names the real one (else it is asked
    for)."""
    import shapely

    stored = parse_crs(meta["crs"]) if meta.get("crs") else None
    b = shapely.bounds(shapes)
    with np.errstate(invalid="ignore"):
        x, y = np.nanmax(np.abs(b[:, [0, 2]]), initial=0.0), np.nanmax(np.abs(b[:, [1, 3]]), initial=0.0)
    not_degrees = not can_be_degrees(x, y)
    default = stored is not None and stored.is_geographic and not_degrees  # (a CRS the coordinates cannot be in)
    if src_crs is not None:
        user = parse_crs(src_crs, "--fault-crs")
        if stored is not None and not default and not stored.equals(user, ignore_axis_order=True):
            raise InputError(
                f"expected --fault-crs to agree with the CRS stored in '{path}', found --fault-crs {user.to_string()} "
                f"against the file's {stored.name}; drop --fault-crs or fix the file"
            )
        return user
    if stored is None:
        raise InputError(f"expected a CRS in '{path}' (or --fault-crs), found none")
    if stored.is_geographic and not_degrees:
        raise InputError(
            f"expected longitudes and latitudes for {stored.name} in '{path}', found coordinates up to |x| {x:.6g}, "
            f"|y| {y:.6g}: they look like projected metres — pass the file's real CRS with --fault-crs"
        )
    return stored


def _clipped_traces(shapes, col: dict, name_field: str, tr, bbox):
    """Each feature's trace reprojected with ``tr``, clipped to ``bbox`` and checked; parts
    of features sharing a name joined. Returns ({name: [(k, 2) parts]}, {name: attributes}).

    Only what reaches the block is checked (a global catalogue's defects far away do not
    stop a run); the features outside it are dropped and counted in one warning, the
    unnamed ones kept named in one more.
    """

    x0, y0, x1, y1 = bbox
    found: dict[str, list] = {}
    attrs: dict[str, dict] = {}
    every: dict[str, list] = {}  # (each name's features, for their attributes to agree)
    outside, unnamed, empty = [], [], 0
    for k, g in enumerate(shapes):
        raw_name = col[name_field][k]
        name = str(raw_name).strip() if raw_name is not None else ""
        if name in ("", "None", "nan"):
            name = f"feature_{k}"
        if g is None or g.is_empty:
            empty += 1
            continue
        lines = _in_block(g, tr, (x0, y0, x1, y1))
        if lines is None:
            outside.append(name)
            continue
        _refuse_bad_trace(g, lines, name)
        if name == f"feature_{k}":
            unnamed.append(name)
        found.setdefault(name, []).extend(np.asarray(p.coords)[:, :2] for p in lines)
        attrs.setdefault(name, {f: _plain(col[f][k]) for f in col})
        every.setdefault(name, []).append(k)
    if unnamed:
        log.warning("%s in the block without a '%s': named by their index (%s)", _features(len(unnamed)), name_field, _listed(unnamed))
    if outside:
        log.warning("%s outside the block: dropped (%s)", _features(len(outside)), _listed(outside))
    if empty:
        log.warning("%s without a geometry: skipped", _features(empty))
    return found, attrs, every


def _refuse_bad_trace(g, lines: list, name: str) -> None:
    """Refuse a trace that reaches the block but is no line, has no length or crosses itself
    there (``lines``: its pieces in the block)."""
    import shapely

    if g.geom_type not in ("LineString", "MultiLineString"):
        raise InputError(f"expected LineString or MultiLineString traces, found {g.geom_type} for fault '{name}'")
    if g.length == 0:
        raise InputError(f"expected a trace of non-zero length for fault '{name}', found zero length")
    if not shapely.MultiLineString(lines).is_simple:
        raise InputError(f"expected a trace that does not cross itself for fault '{name}', found a self-intersection in the block")


def _in_block(g, tr, box):
    """The line pieces (shapely LineStrings) of geometry ``g`` inside ``box`` once reprojected
    with ``tr``; None when nothing of it is (points, polygons and zero-length lines count as
    lines there, for the caller to refuse)."""
    import shapely

    x0, y0, x1, y1 = box
    try:
        moved = shapely.transform(g, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))
    except Exception:  # pyproj: a point the transformation cannot take (past the CRS's area)
        return None
    if not np.all(np.isfinite(shapely.get_coordinates(moved))):
        return None  # (some points cannot be taken into the mesh CRS: far from the block)
    if not shapely.intersects(moved, shapely.box(x0, y0, x1, y1)):
        return None
    clipped = shapely.clip_by_rect(moved, x0, y0, x1, y1)
    lines = [p for p in getattr(clipped, "geoms", [clipped]) if p.geom_type == "LineString" and p.length > 0]
    if lines or g.geom_type not in ("LineString", "MultiLineString") or g.length == 0:
        return lines or [moved]
    return None


def _features(n: int, what: str = "fault feature") -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _pieces(g) -> list:
    """The LineStrings longer than :data:`SHARED_TOL` of geometry ``g``, merged end to end
    where they join (what is left of a trace once stretches are taken out of it)."""
    import shapely

    lines = shapely.line_merge(g, directed=True) if not g.is_empty else g
    return [p for p in getattr(lines, "geoms", [lines]) if p.geom_type == "LineString" and p.length > SHARED_TOL]


def _listed(names: list, most: int = 8) -> str:
    """Names for a message: the first ``most`` and how many more."""
    shown = ", ".join(names[:most])
    return shown + (f", ... {len(names) - most} more" if len(names) > most else "")


def _off_the_walls(found: dict, bbox) -> dict:
    """Each fault's parts less the stretches that lie on the block's walls (within
    :data:`SHARED_TOL`): there the fault's surface would be the wall itself. Warned with the
    length; a fault with nothing left is dropped. ``{name: [(k, 2) parts]}`` in and out (m)."""
    import shapely

    x0, y0, x1, y1 = bbox
    ring = shapely.box(*bbox).boundary
    out: dict[str, list] = {}
    for name, parts in found.items():
        # (vertices within SHARED_TOL of a wall put on it: reprojection leaves them a hair off)
        on_wall = []
        for p in parts:
            q = p.copy()
            for axis, at in ((0, x0), (0, x1), (1, y0), (1, y1)):
                q[np.abs(q[:, axis] - at) <= SHARED_TOL, axis] = at
            on_wall.append(q)
        snapped = shapely.MultiLineString(on_wall)
        on = _linear_length(shapely.intersection(snapped, ring))
        if on <= SHARED_TOL:
            out[name] = parts
            continue
        pieces = _pieces(shapely.difference(snapped, ring))
        if not pieces:
            log.warning("fault '%s' runs along the block's walls over its whole trace in the block (%.1f km): dropped", name, on / 1e3)
            continue
        log.warning("fault '%s' runs along the block's walls for %.1f km: that stretch is the wall itself, dropped", name, on / 1e3)
        out[name] = [np.asarray(p.coords)[:, :2] for p in pieces]
    return out


def _shared_kept_once(found: dict) -> dict:
    """Each fault's parts less the stretches of trace an earlier fault (in file order)
    already has; a fault with nothing left is dropped. Both with a warning.

    The traces of two faults must otherwise meet at points (the lattice joins them there);
    a stretch they share is one fault surface, so it is kept once. Input and output are
    ``{name: [(k, 2) parts]}`` in file order (m).
    """
    import shapely

    out: dict[str, list] = {}
    kept: list = []  # (name, MultiLineString) of the faults already kept
    for name, parts in found.items():
        g = shapely.MultiLineString(parts)
        shares = []  # the earlier faults it shares stretches with, and the km
        for other, h in kept:
            # Snapped onto the earlier trace first, so vertices that reprojection left a
            # hair apart make a shared stretch and not a ribbon of crossings.
            snapped = shapely.snap(g, h, SHARED_TOL)
            shared = _linear_length(shapely.intersection(snapped, h))
            if shared > SHARED_TOL:
                g = shapely.difference(snapped, h)
                shares.append(f"'{other}' ({shared / 1e3:.1f} km)")
        pieces = _pieces(g)
        if shares and not pieces:
            log.warning("fault '%s' runs along %s over its whole trace in the block: dropped as a repeat", name, ", ".join(shares))
            continue
        if shares:
            log.warning(
                "fault '%s' shares stretches of trace with %s: kept once, in the earlier; '%s' keeps its other %.1f km",
                name,
                ", ".join(shares),
                name,
                sum(p.length for p in pieces) / 1e3,
            )
        out[name] = [np.asarray(p.coords)[:, :2] for p in pieces]
        kept.append((name, shapely.MultiLineString(pieces)))
    return out


def _linear_length(g) -> float:
    """Total length (m) of the line pieces of a geometry (its points count nothing)."""
    return float(sum(p.length for p in getattr(g, "geoms", [g]) if p.geom_type in ("LineString", "MultiLineString")))


def _one_dip(name: str, dip, given, features: list, fields: tuple) -> None:
    """Refuse the features joined under one name (their traces one fault) whose dips or dip
    directions differ: which would the fault take? (GEM's catalogue names sections of a fault
    alike, dipping apart: its 'Nekor Fault' 65° NW and 80° N). ``given``: a --dip, which sets the
    dip of every section; ``fields``: the dip and dip-direction attributes."""
    if len(features) < 2:
        return
    dip_field, dir_field = fields
    seen = {(dip if given is not None else _dip(name, None, f, dip_field), _direction_said(f.get(dir_field))) for f in features}
    if len(seen) > 1:
        said = sorted(("no dip" if d is None else f"{d:g}°") + _towards(w) for d, w in seen)
        one_direction = len({w for _, w in seen}) == 1  # (then a --dip settles it)
        fix = "name the sections apart in the file" + (f", or give their dip with --dip '{name}=DEG'" if one_direction else "")
        raise InputError(
            f"expected one dip and dip direction for the {len(features)} features named '{name}' (their traces are joined as one "
            f"fault), found {', '.join(said)}: {fix}"
        )


def _towards(w) -> str:
    """' towards 135°' for a dip direction read, the value as it is otherwise, '' for none."""
    return f" towards {w:g}°" if isinstance(w, float) else f" {w}" if w else ""


def _direction_said(value):
    """A dip direction as :func:`parse_azimuth` reads it (degrees; 'N' and 0 alike), or the
    value itself where it reads none (None, '', or what is refused later naming its fault)."""
    try:
        return parse_azimuth(value) if value not in (None, "") else None
    except InputError:
        return value


def _dip(name: str, given, attrs: dict, dip_field: str) -> float | None:
    """The fault's dip (degrees): ``--dip``, else the file's attribute, else None (none
    given); a value that is no dip is refused, naming the fault."""
    try:
        if given is not None:
            return parse_dip(given)
        return parse_dip(attrs.get(dip_field)) if dip_field in attrs else None
    except InputError as exc:
        where = "--dip" if given is not None else f"'{dip_field}'"
        raise InputError(f"{exc} for fault '{name}' ({where})") from None


def _dip_direction(name: str, part: np.ndarray, attrs: dict, dip_dir_field: str) -> float:
    """The dip direction (degrees from north): the file's attribute, else GEM's right-hand
    rule (strike + 90°); refused within 10° of the strike (the sweep would fold the trace)."""
    ddir = parse_azimuth(attrs.get(dip_dir_field)) if dip_dir_field in attrs else None
    strike = _strike_azimuth(part)
    if ddir is None:
        return (strike + 90.0) % 360.0  # right-hand rule
    off = abs(((ddir - strike) + 180.0) % 360.0 - 180.0)
    if min(off, 180.0 - off) < 10.0:
        raise InputError(
            f"expected the dip direction of fault '{name}' across its strike, found {ddir:g}° within 10° of the strike {strike:.0f}°"
        )
    return ddir


def _plain(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return v if isinstance(v, (str, int, float, bool, type(None))) else str(v)
