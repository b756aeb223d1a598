"""The layered model as the user gives it: layers top to bottom, each with the surface of its base.

A layer's ``base`` is one of (TOML value, or ``--layer NAME=BASE`` text):

=====================================  ==========================================================
``-20000`` / ``{elevation = -20000}``  a constant elevation (m above sea level; a constant depth
                                       below sea level is a negative elevation)
``{depth = 500}`` / ``depth:500``      a constant depth below the topography (m)
``"base.tif"`` / ``{raster = PATH}``   a raster of elevations, any GDAL format and CRS
``"picks.csv"`` / ``{points = PATH}``  scattered x, y, z picks (CSV/XYZ), any CRS
``{thickness = PATH or M}``            a thickness (raster or constant, m) measured down from
/ ``thickness:PATH``                   the base of the layer above (or the topography)
=====================================  ==========================================================

Files without a CRS take ``crs = "EPSG:..."`` in the table (``--layer NAME=PATH@EPSG:4326`` on the
command line). The last layer reaches the block bottom: its base is omitted, or a constant
elevation that then is the bottom. Reading and sampling onto the DEM's grid happens here;
what the bases do to each other (truncation, crossing, pinch-out) is :mod:`terramesh.volume.geology`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from terramesh.errors import InputError

if TYPE_CHECKING:
    import numpy

#: Kinds of layer base.
BASE_KINDS = ("elevation", "depth", "raster", "points", "thickness")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class Base:
    """The base surface of a layer.

    kind : one of :data:`BASE_KINDS`; value : metres (elevation, depth, constant thickness) or a
    file path (raster, points, thickness raster); crs : the file's CRS when it declares none.
    """

    kind: str
    value: float | str
    crs: str | None = None

    @property
    def is_file(self) -> bool:
        return isinstance(self.value, str)

    def describe(self) -> str:
        return f"{self.kind} {self.value}" if not self.is_file else f"{self.kind} '{self.value}'"


@dataclass(frozen=True)
class LayerSpec:
    """One layer of the model: its name (the material's), its base (None = the block bottom)
    and, for the uniform lattice, how many sub-layers it gets (None = by its thickness)."""

    name: str
    base: Base | None = None
    layers: int | None = None

    def to_dict(self) -> dict:
        b = self.base
        return {"name": self.name, "layers": self.layers, "base": None if b is None else {"kind": b.kind, "value": b.value, "crs": b.crs}}


def _number(v, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(f"expected a number of metres for {what}, found {v!r}") from None
    if not math.isfinite(x):
        raise InputError(f"expected a finite number of metres for {what}, found {v!r}")
    return x


def _file_kind(path: str) -> str:
    from terramesh.input.dem import is_points_file

    return "points" if is_points_file(path) else "raster"


def parse_base(value, name: str, base_dir: Path | None = None) -> Base:
    """A :class:`Base` from a TOML value (number, path string or one-key table + ``crs``)."""
    what = f"the base of layer '{name}'"

    def path_of(p) -> str:
        if not isinstance(p, str) or not p:
            raise InputError(f"expected a file path for {what}, found {p!r}")
        return str(base_dir / p) if base_dir is not None and not Path(p).is_absolute() else p

    if isinstance(value, bool):
        raise InputError(f"expected an elevation, a file or a table for {what}, found {value!r}")
    if isinstance(value, (int, float)):
        return Base("elevation", _number(value, what))
    if isinstance(value, str):
        p = path_of(value)
        return Base(_file_kind(p), p)
    if isinstance(value, Mapping):
        d = dict(value)
        crs = d.pop("crs", None)
        if len(d) != 1 or next(iter(d)) not in BASE_KINDS:
            raise InputError(f"expected {what} as one of {list(BASE_KINDS)} (plus an optional crs), found keys {sorted(value)}")
        kind, v = next(iter(d.items()))
        if kind in ("elevation", "depth"):
            x = _number(v, what)
            if kind == "depth" and not x > 0:
                raise InputError(f"expected a positive depth for {what}, found {x:g}")
            return Base(kind, x)
        if kind == "thickness" and not isinstance(v, str):
            x = _number(v, what)
            if not x > 0:
                raise InputError(f"expected a positive thickness for {what}, found {x:g}")
            return Base(kind, x)
        return Base(kind, path_of(v), crs)
    raise InputError(f"expected an elevation, a file or a table for {what}, found {value!r}")


def parse_cli_layer(text: str) -> dict:
    """``NAME``, ``NAME=-20000``, ``NAME=base.tif``, ``NAME=base.grd@EPSG:4326``,
    ``NAME=depth:500``, ``NAME=thickness:sed.tif`` -> a TOML-like layer table."""
    name, sep, base = text.partition("=")
    name = name.strip()
    if not sep:
        return {"name": name}
    base = base.strip()
    kind, colon, rest = base.partition(":")
    if colon and kind in ("elevation", "depth", "thickness", "raster", "points") and not re.match(r"^[A-Za-z]:[\\/]", base):
        value: object = rest
        try:
            value = float(rest)
        except ValueError:
            if "@" in rest:  # FILE@CRS
                path, _, crs = rest.rpartition("@")
                return {"name": name, "base": {kind: path, "crs": crs}}
        return {"name": name, "base": {kind: value}}
    try:
        return {"name": name, "base": float(base)}
    except ValueError:
        pass
    path, at, crs = base.rpartition("@") if "@" in base else (base, "", "")
    if at:
        return {"name": name, "base": {_file_kind(path): path, "crs": crs}}
    return {"name": name, "base": base}


def parse_layers(items, base_dir: Path | None = None) -> tuple[LayerSpec, ...]:
    """The layer list (TOML tables or :func:`parse_cli_layer` results), checked.

    Raises
    ------
    InputError
        No layer, a bad or repeated name, a missing base above the last layer, unknown keys, or
        a last base that is not a constant elevation.
    """
    items = list(items or ())
    if not items:
        return ()
    specs = []
    for k, item in enumerate(items):
        if not isinstance(item, Mapping):
            raise InputError(f"expected each layer as a table with name and base, found {item!r}")
        unknown = sorted(set(item) - {"name", "base", "layers"})
        if unknown:
            raise InputError(f"expected layer keys among ['base', 'layers', 'name'], found unknown {unknown}")
        name = item.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise InputError(f"expected a layer name of letters, digits, '_' or '-' (starting with a letter), found {name!r}")
        last = k == len(items) - 1
        if "base" not in item and not last:
            raise InputError(f"expected a base for layer '{name}' (only the last layer reaches the block bottom), found none")
        base = parse_base(item["base"], name, base_dir) if "base" in item else None
        if last and base is not None and base.kind != "elevation":
            raise InputError(
                f"expected the last layer '{name}' to reach the block bottom (no base, or a constant elevation that is the "
                f"bottom), found its base as {base.describe()}"
            )
        n = item.get("layers")
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise InputError(f"expected a positive integer number of sub-layers for layer '{name}', found {n!r}")
        specs.append(LayerSpec(name, base, n))
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"expected every layer name once, found {dup} more than once")
    return tuple(specs)


def _block_window(base: Base, grid) -> tuple | None:
    """The pixels of a base raster that sampling it onto ``grid`` can touch
    (:func:`terramesh.input.grid.crop_window` of the grid's box), or None — the whole raster
    read — when its header does not give them (no CRS, no overlap: the reading and the
    sampling then say what is wrong, as without a window)."""
    from terramesh.input.grid import raster_window

    box = (float(grid.x[0]), float(grid.y[0]), float(grid.x[-1]), float(grid.y[-1]))
    try:
        return raster_window(base.value, base.crs, box, grid.crs, grid.crs, float(max(grid.spacing)), "bilinear")
    except InputError:
        return None


def sample_base(base: Base, grid, name: str) -> numpy.ndarray | float:
    """The base's raw values on the grid: an (nx, ny) array for files, the number otherwise
    (elevation m, depth m, or constant thickness m, per ``base.kind``)."""
    import numpy as np

    from terramesh.input.dem import SeveralBands, raster_file, read_dem, read_points
    from terramesh.input.grid import sample_onto

    if not base.is_file:
        return float(base.value)
    what = f"the base of layer '{name}' ({base.kind})"
    path = Path(base.value)
    if (raster_file(base.value) if base.kind != "points" else path if path.is_file() else None) is None:
        raise InputError(f"expected {what} at '{path}', found nothing")
    try:
        if base.kind == "points":
            source = read_points(path, src_crs=base.crs)
        else:  # (only the pixels over the block: a regional horizon grid need not fit in memory)
            source = read_dem(path, src_crs=base.crs, window=_block_window(base, grid))
    except InputError as exc:
        if isinstance(exc, SeveralBands):  # (the DEM's --band is not this raster's)
            raise InputError(
                f"expected a one-band raster for {what} at '{path}', found {exc.count} bands: "
                "write the band out first (gdal_translate -b N)"
            ) from None
        if "--src-crs" not in str(exc):
            raise
        raise InputError(
            f"expected a CRS for {what} in '{path}', found none; give it as {name}=FILE@EPSG:... on the "
            'command line or crs = "EPSG:..." in its [[layer]] base table'
        ) from None
    values = sample_onto(source, grid, what)
    if base.kind == "thickness" and np.nanmin(values) < 0:
        bad = values < 0
        raise InputError(
            f"expected a thickness of zero or more for layer '{name}', found {int(bad.sum())} negative nodes "
            f"in '{path}' (min {values.min():.1f} m)"
        )
    return values
