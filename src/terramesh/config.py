"""Run parameters: one frozen record, read from TOML and/or command-line flags.

Every flag of ``terramesh mesh`` is a key here with the same name (dashes become
underscores); unknown keys are rejected, and a flag given on the command line overrides the
TOML value. The explicit list of interface depths exists only in TOML (``layer_depths``).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from terramesh.errors import InputError
from terramesh.input.horizons import LayerSpec, parse_layers
from terramesh.names import DEFAULT_MATERIAL, LATTICE_KINDS

#: Default minimum layer thickness (m): thinner parts of a layer collapse to zero thickness there
#: (terramesh.volume.geology). One metre is below the accuracy of any DEM or horizon.
MIN_THICKNESS = 1.0


def _opt(default=None, help: str | None = None, *, flag: str | None = None, **argparse):
    """A config field that is also a ``terramesh mesh`` flag: ``--<name-with-dashes>`` (or
    ``flag``), with ``help`` and the argparse keywords (``type``, ``action``, ``nargs``, ...).
    The CLI's parser and the overrides it passes back are derived from these (cli/options.py)."""
    cli = {"help": help, **argparse}
    if flag is not None:
        cli["flag"] = flag
    return field(default=default, metadata={"cli": cli})


@dataclass(frozen=True)
class MeshConfig:
    """Everything that determines a mesh (and so goes into its provenance).

    Lengths in metres. Each field with ``cli`` metadata is a flag of ``terramesh mesh``
    (its help text is here); the others exist only in TOML (``layer_depths``).
    """

    dem: str | None = _opt(help="DEM raster (GeoTIFF, .hgt, .asc, .grd/.nc, .npz) or points (.csv/.xyz/.npy)", flag="dem", nargs="?")
    src_crs: str | None = _opt(help="CRS of the input when the file has none (e.g. EPSG:4326)")
    band: int | None = _opt(help="the DEM raster's band to read, 1-based (needed for a raster of several bands)", type=int)
    z_unit: str | None = _opt(
        help="unit of the DEM's elevations (m, ft, us-ft, km, ...), overriding the band's own (default: the band's, else the "
        "CRS's vertical unit, else m; refused in a CRS of feet without one)"
    )
    points: bool | None = _opt(help="read the input as scattered x, y, z control points (default: from the suffix)", action="store_true")
    bbox: tuple | None = _opt(help="crop box", nargs=4, type=float, metavar=("W", "S", "E", "N"))
    bbox_crs: str = _opt("EPSG:4326", "CRS of --bbox: default lon/lat EPSG:4326; 'raster' for the input's CRS")
    crs: str | None = _opt(help="mesh CRS (projected, metres); default UTM of the box centre for degrees")
    spacing: float | None = _opt(help="surface node spacing, m (default: native)", type=float)
    fill_nodata: bool = _opt(False, "fill nodata cells instead of refusing them", action="store_true")
    any_elevation: bool = _opt(False, "accept elevations outside Earth's range (-11 .. 9 km), e.g. a synthetic model", action="store_true")
    resampling: str = _opt("bilinear", "raster resampling: bilinear (default), cubic, cubic_spline, lanczos, average, nearest")
    method: str = _opt("linear", "control-point interpolation: linear (default), cubic, thin_plate")
    diagonal: str = _opt("alternating", "quad diagonal rule: alternating (default), shorter, best_fit")
    bottom: float | None = _opt(help="absolute elevation of the flat bottom, m", type=float)
    depth: float | None = _opt(help="depth of the bottom below the lowest topography, m (default 20000)", type=float)
    layers: int | None = _opt(help="uniform: number of layers (default 20)", type=int)
    first_layer: float | None = _opt(help="uniform: thickness of the top layer, m (default: the spacing)", type=float)
    growth: float | None = _opt(help="uniform: ratio of successive layer thicknesses", type=float)
    layer_depths: tuple | None = None  # TOML only: explicit interface depths (uniform lattice)
    flatten_depth: float | None = _opt(help="depth below which interfaces are flat, m (default: half the block)", type=float)
    material: str = _opt(DEFAULT_MATERIAL, f"material name of the block (default {DEFAULT_MATERIAL})")
    lattice: str | None = _opt(
        help="graded (default without faults): coarsen 2:1 with depth, elements near "
        "isotropic; hybrid (default with --faults): columns near the top, unstructured "
        "coarsening zone below; uniform: one column per surface node down to the bottom",
        choices=LATTICE_KINDS,
    )
    surface_layers: int | None = _opt(
        help="graded: layers of the surface spacing at the top (default 2); hybrid: column layers (default: as many, 1 to 4, "
        "as keep the column tets closest to isotropic)",
        type=int,
    )
    surface_zone: float | None = _opt(help="graded/hybrid: thickness of the surface layers, m", type=float)
    max_size: float | None = _opt(
        help="graded/hybrid: largest element size at depth, m (graded default: 8 x the surface spacing)", type=float
    )
    size_growth: float = _opt(0.5, "hybrid: element size added per metre of depth (default 0.5)", type=float)
    faults: str | None = _opt(help="fault traces (GeoJSON, Shapefile, GeoPackage, ...): conforming tagged surfaces")
    fault_crs: str | None = _opt(help="CRS of the trace file when it declares none")
    fault_layer: str | None = _opt(help="the trace file's layer to read, for a file of several (a GeoPackage's)")
    fault_name_field: str = _opt("name", "attribute with the fault names (default name)")
    fault_dip_field: str = _opt("average_dip", "attribute with the dips (default average_dip)")
    fault_dip_dir_field: str = _opt(
        "dip_dir", "attribute with the dip directions, degrees or N/SW/... (default dip_dir; absent: right-hand rule)"
    )
    fault_size: float = _opt(1000.0, "surface edge length on the traces, m (default 1000)", type=float)
    fault_influence: float = _opt(
        10000.0, "distance from the traces at which the size reaches --background-size, m (default 10000)", type=float
    )
    background_size: float | None = _opt(help="edge length far from faults, m (default: the grid spacing)", type=float)
    fault_depth: float | dict | None = _opt(
        help="depth extent of the faults below the surface, m (default: all; per fault in TOML: fault_depth = {NAME = M})", type=float
    )
    slope_size: float | None = _opt(help="also refine steep ground: surface edge length on 45° slopes, m", type=float)
    dip: dict | None = _opt(
        help="dip of a fault in degrees, overriding the file's (repeatable)", action="append", metavar="NAME=DEG", parse="dips"
    )
    vertical_faults: bool = _opt(False, "mesh every fault as vertical, whatever its dip", action="store_true")
    throw: dict | None = _opt(
        help="throw of a fault crossing the block, m: its hanging wall (the side it dips towards; right of the trace "
        "if vertical) lowers every horizon below the column zone by it (repeatable; needs --layer)",
        action="append",
        metavar="NAME=M",
        parse="throws",
    )
    layer: tuple | None = _opt(
        help="a geological layer, top to bottom (repeatable): NAME=BASE with BASE an elevation (m), a raster or "
        "points file (@CRS if it has none), depth:M below the surface or thickness:FILE|M; the last layer NAME "
        "reaches the bottom. In TOML: [[layer]] tables with name, base and optional layers (sub-layers)",
        action="append",
        metavar="NAME=BASE",
        parse="layers",
    )
    min_thickness: float = _opt(
        MIN_THICKNESS, f"layers thinner than this collapse to nothing there, m (default {MIN_THICKNESS:g})", type=float
    )
    strict_horizons: bool = _opt(False, "refuse crossing horizons instead of cutting the lower one", action="store_true")
    output: tuple = _opt(
        (),
        "output file; format from the suffix (.vtu .msh .inp .xdmf, or any meshio format); repeatable",
        flag="-o/--output",
        action="append",
    )
    vtu_compression: str = _opt("raw", "VTU binary encoding (default raw)", choices=("raw", "zlib"))
    partitions: int | None = _opt(None, "N METIS parts: OUT.pvtu pieces, OUT.msh partitioned entities (global node ids)", type=int)
    tiles: tuple | None = _opt(
        help="build in NX x NY tiles on Dask distributed, each worker reading its DEM window and writing its piece of "
        "OUT.pvtu and/or, gathered from them, of a partitioned OUT.msh (graded or uniform lattice, no faults or layers; "
        "a DEM to reproject or resample is gridded once first)",
        nargs=2,
        type=int,
        metavar=("NX", "NY"),
    )
    scheduler: str | None = _opt(help="with --tiles: a Dask scheduler's address (default: a local cluster)")
    workers: int | None = _opt(help="with --tiles and no --scheduler: local worker processes (default: one per core)", type=int)
    overwrite: bool = _opt(False, "replace existing outputs", action="store_true")
    validate: bool = _opt(True, "skip validation", flag="--no-validate", action="store_false")
    split_faults: bool = _opt(
        False,
        "duplicate each fault surface's nodes, one copy per side (tip edges stay shared), for contact or cohesive "
        "elements; the pairs go to OUT.fault_pairs.csv",
        action="store_true",
    )
    min_dihedral: float | None = _opt(
        help="refuse (exit 2, nothing written) a mesh whose smallest dihedral angle is below this, degrees", type=float
    )
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        if self.layer is not None and not all(isinstance(x, LayerSpec) for x in self.layer):
            object.__setattr__(self, "layer", parse_layers(self.layer) or None)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("extra")
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


FIELDS = {f.name for f in dataclasses.fields(MeshConfig)} - {"extra"}
_TYPES = {"bbox": tuple, "layer_depths": tuple, "output": tuple, "tiles": tuple}


def _coerce(key, value):
    if key in _TYPES:
        if isinstance(value, (str, bytes)):
            value = [value]
        return tuple(value)
    return value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_type(key: str, value, path: Path) -> None:
    """Refuse a TOML value of the wrong kind for its key (the key named, the value shown)."""
    if key == "layer":  # (checked by terramesh.input.horizons.parse_layers)
        return
    kind = str(next(f.type for f in fields(MeshConfig) if f.name == key))
    if key == "bbox":
        ok, want = isinstance(value, list) and len(value) == 4 and all(_is_number(v) for v in value), "a list of 4 numbers [W, S, E, N]"
    elif key == "output":
        ok = isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value))
        want = "a path or a list of paths"
    elif kind.startswith("tuple"):
        ok, want = isinstance(value, list) and all(_is_number(v) for v in value), "a list of numbers"
    elif kind.startswith("dict"):
        ok, want = isinstance(value, dict) and all(_is_number(v) for v in value.values()), "a table of NAME = number"
    elif kind.startswith("bool"):
        ok, want = isinstance(value, bool), "true or false"
    elif kind.startswith("int"):
        ok, want = isinstance(value, int) and not isinstance(value, bool), "a whole number"
    elif kind.startswith("float"):
        ok, want = _is_number(value), "a number"
    else:
        ok, want = isinstance(value, str), "a string"
    if not ok:
        raise InputError(f"expected '{key}' in '{path}' to be {want}, found {value!r} ({type(value).__name__})")


def read_toml(path: Path) -> dict:
    """A TOML file as a dict; a missing or malformed file is an InputError saying which."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"expected a TOML config at '{path}', found nothing") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"expected valid TOML in '{path}', found: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"expected a UTF-8 TOML text file at '{path}', found binary data") from None
    except IsADirectoryError:
        raise InputError(f"expected a TOML config file at '{path}', found a folder") from None


def _read_mesh_toml(path: Path) -> dict:
    """The mesh keys of a TOML file, its relative paths made relative to the file's folder."""
    data = read_toml(path)
    data.pop("fe", None)  # the [fe] table belongs to `terramesh fe` (terramesh.fem.config)
    if "mesh" in data and isinstance(data["mesh"], dict):
        data = {**{k: v for k, v in data.items() if k != "mesh"}, **data["mesh"]}
    unknown = sorted(set(data) - FIELDS)
    if unknown:
        import difflib

        near = {k: m[0] for k in unknown if (m := difflib.get_close_matches(k.replace("-", "_"), FIELDS, n=1, cutoff=0.75))}
        hint = "; did you mean " + ", ".join(f"{m!r} for {k!r}" for k, m in near.items()) if near else ""
        raise InputError(f"expected config keys among {sorted(FIELDS)}, found unknown {unknown} in '{path}'{hint}")
    for key, value in data.items():
        _check_type(key, value, path)
    here = path.resolve().parent
    if isinstance(data.get("dem"), str):  # (a subdataset or /vsi name: its file part)
        from terramesh.input.dem import raster_name_in

        data["dem"] = raster_name_in(data["dem"], here)
    if isinstance(data.get("faults"), str) and not Path(data["faults"]).is_absolute():
        data["faults"] = str(here / data["faults"])
    if "layer" in data:
        data["layer"] = parse_layers(data["layer"], base_dir=here) or None
    if "output" in data:
        outs = [data["output"]] if isinstance(data["output"], str) else data["output"]
        data["output"] = [o if Path(o).is_absolute() else str(here / o) for o in outs]
    return data


def load_config(path: str | Path | None, overrides: dict | None = None, base_dir: Path | None = None) -> MeshConfig:
    """Merge a TOML file and explicit overrides into a :class:`MeshConfig`.

    Parameters
    ----------
    path : str or Path, optional
        TOML file; keys at the top level or under a ``[mesh]`` table. Relative paths inside
        it (``dem``, ``output``) are relative to the TOML file's folder.
    overrides : dict
        Values given on the command line (None values are ignored).

    Raises
    ------
    InputError
        Unreadable TOML, unknown keys, or values of the wrong kind.
    """
    values: dict = _read_mesh_toml(Path(path)) if path is not None else {}
    for k, v in (overrides or {}).items():
        if k not in FIELDS:
            raise InputError(f"expected a known parameter, found {k!r}")
        if v is not None:
            values[k] = v
    values = {k: _coerce(k, v) for k, v in values.items()}
    if values.get("bottom") is not None and values.get("depth") is not None:  # refused before any work
        raise InputError(f"expected --bottom or --depth, found both (bottom {values['bottom']}, depth {values['depth']})")
    try:
        return MeshConfig(**values)
    except TypeError as exc:
        raise InputError(f"expected valid parameters, found {exc}") from None
