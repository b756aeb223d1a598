"""Composition of the stages: resolve the options, run each stage in order, time it, record provenance.

The decisions about *which* stages run (lattice kind, surface kind, plan) are made once, up
front, by :func:`resolve_lattice` and :func:`graded_plan`; :func:`build_mesh` then only calls
the stages in order.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from terramesh._version import __version__
from terramesh.check import ValidationReport, validate
from terramesh.compiled import threads
from terramesh.config import MeshConfig
from terramesh.errors import InputError, OutputExistsError
from terramesh.export import PARTITIONED, check_partitions, check_writable, outputs_for, write_mesh
from terramesh.input.crs import sha256_file
from terramesh.input.dem import Dem, Points, is_points_file, read_dem, read_points
from terramesh.input.grid import Grid, to_grid
from terramesh.records import TetMesh
from terramesh.resources import HEADROOM, available_memory, medium_arrays_mapped, release_freed_memory, short_of
from terramesh.surface import Surface, triangulate_surface
from terramesh.volume import Layering, Shell, close_shell, make_layering, tetrahedralize
from terramesh.volume.geology import GeologicalModel, build_geology

log = logging.getLogger(__name__)

STAGES = ("read", "grid", "faults", "surface", "geology", "plan", "shell", "volume", "split", "validate", "write")
#: Peak bytes per tet of build + validate: the process's peak RSS through the CLI less ~0.2 GB of
#: interpreter and libraries (bench/README.md, issue 16: the graded default 59 / 64 / 65 B/tet at
#: 10.0 / 40.0 / 155 M tets since its tets are made in place in their final type; it was
#: 102-110), a quarter over the largest; the guard multiplies it by an upper bound of the tets
#: (3 per upper-level triangle of each layer: 11 % over at 2049²) and keeps 10 % free. The
#: uniform lattice measured 53-80 B/tet (55 at 31.5 M tets, 80 at 11.5 M). (It was 64 for the
#: graded one, from tracemalloc, which misses what the allocator keeps: a 2049² run needing 16.4 GB
#: passed the check as 10 GB.) The graded lattice with horizons maps every tet through its merged
#: columns (int64 copies): it keeps the earlier 2 x 112.
BYTES_PER_TET = 80
GRADED_LAYERED_BYTES_PER_TET = 224
UNIFORM_BYTES_PER_TET = 96
#: The finished mesh held while it is written (tets, points, faces and their tags).
MESH_BYTES_PER_TET = 28


@dataclass(frozen=True)
class Result:
    """What a run produced: the records of each stage, the report, timings and files.

    Attributes
    ----------
    grid : Grid
    surface : Surface
        The top surface (the adaptive one with faults, the hybrid lattice's own top).
    layering : Layering
    mesh : TetMesh
    shell : Shell, optional
        The uniform lattice's shell (None for the graded and hybrid lattices).
    faults : tuple of terramesh.input.faults.Fault
    report : ValidationReport, optional
        None with ``validate = False``.
    geology : GeologicalModel, optional
        The layer bases after the geology rules (with ``layer``).
    split_pairs : ndarray, optional
        With ``split_faults``: (k, 3) fault tag id, node, its copy on the other side
        (:func:`terramesh.volume.fault_split.split_faults`).
    seconds : dict[str, float]
        Wall time of each stage that ran.
    files : tuple of Path
        Files written (by :func:`run` and the CLI).
    """

    grid: Grid
    surface: Surface
    layering: Layering
    mesh: TetMesh
    shell: Shell | None = None
    faults: tuple = ()
    report: ValidationReport | None = None
    seconds: dict = field(default_factory=dict)
    files: tuple = ()
    geology: GeologicalModel | None = None
    split_pairs: object = None  # (k, 3) int ndarray

    def with_files(self, *files: Path) -> Result:
        """This result with ``files`` appended to :attr:`files`."""
        return replace(self, files=self.files + tuple(Path(f) for f in files))


#: Stages after which the heap's freed temporaries go back to the system (resources.py).
_TRIM_AFTER = ("volume", "validate")


class _Clock:
    """Runs a stage, reporting it to ``progress`` and recording its wall time."""

    def __init__(self, progress):
        self.progress, self.seconds = progress, {}

    def __call__(self, stage: str, fn, *args, **kw):
        if self.progress:
            self.progress(stage)
        t = time.perf_counter()
        out = fn(*args, **kw)
        if stage in _TRIM_AFTER:
            release_freed_memory()
        self.seconds[stage] = time.perf_counter() - t
        return out


def resolve_lattice(config: MeshConfig) -> str:
    """The lattice kind this config asks for, its option combinations checked.

    The graded lattice (default) needs a structured surface; with faults the surface is
    adaptive, so the default there is the hybrid one. Options of the uniform layering are
    refused with the others rather than ignored.

    Raises
    ------
    InputError
        An unknown kind, or options that do not belong to it.
    """
    lattice = config.lattice or ("hybrid" if config.faults else "graded")
    if lattice not in ("uniform", "graded", "hybrid"):
        raise InputError(f"expected lattice 'graded', 'hybrid' or 'uniform', found {lattice!r}")
    if config.faults and lattice == "graded":
        raise InputError(
            "expected --lattice hybrid or uniform with --faults (the graded lattice needs a structured "
            "grid surface; the fault surface is adaptive), found lattice graded"
        )
    if lattice == "hybrid" and not config.faults:
        raise InputError(
            "expected --faults with --lattice hybrid (without faults the graded lattice coarsens the structured grid), found none"
        )
    if config.throw and lattice != "hybrid":
        raise InputError(f"expected the hybrid lattice (--faults) with --throw, found the {lattice} lattice")
    if config.layer and lattice != "uniform" and (config.layers is not None or any(s.layers for s in config.layer)):
        raise InputError(
            "expected --lattice uniform with --layers or per-layer 'layers' (sub-layers of the uniform "
            f"lattice), found lattice {lattice}, whose layers follow the surface spacing"
        )
    if config.layer and (config.first_layer is not None or config.growth is not None or config.layer_depths is not None):
        raise InputError(
            "expected --layers (a total of sub-layers) or per-layer 'layers' with geological layers, found "
            "--first-layer, --growth or layer_depths, which set a single layer's grading"
        )
    layer_opts = [k for k in ("layers", "first_layer", "growth", "layer_depths") if getattr(config, k) is not None]
    if lattice in ("graded", "hybrid") and layer_opts:
        raise InputError(
            f"expected --lattice uniform with {', '.join(layer_opts)} (they set the uniform "
            f"lattice's layers), found lattice {lattice}, whose layers follow the surface spacing"
        )
    return lattice


def read_source(config: MeshConfig) -> Dem | Points:
    """The DEM raster or control points ``config.dem`` names."""
    if not config.dem:
        raise InputError("expected a DEM or control-point file, found none")
    points = config.points if config.points is not None else is_points_file(config.dem)
    if points:
        return read_points(config.dem, src_crs=config.src_crs, z_unit=config.z_unit)
    return read_dem(config.dem, src_crs=config.src_crs, band=config.band, z_unit=config.z_unit, window=_crop_window(config))


def _crop_window(config: MeshConfig) -> tuple | None:
    """The pixels of ``config.dem`` its ``--bbox`` needs (:func:`terramesh.input.grid.crop_window`),
    or None: no box, ``--fill-nodata`` (GDAL's fill reaches beyond any window), or a raster
    whose header does not serve (read whole, the reader saying why)."""
    from terramesh.input.grid import raster_window

    if config.bbox is None or config.fill_nodata:
        return None
    return raster_window(config.dem, config.src_crs, config.bbox, config.bbox_crs, config.crs, config.spacing, config.resampling)


def grid_for(config: MeshConfig, source: Dem | Points) -> Grid:
    """The run's :class:`~terramesh.input.grid.Grid` of ``source`` (crop, CRS, spacing,
    nodata and resampling as ``config`` asks; refused past what the memory can mesh)."""
    return to_grid(
        source,
        bbox=config.bbox,
        bbox_crs=config.bbox_crs,
        crs=config.crs,
        spacing=config.spacing,
        fill_nodata=config.fill_nodata,
        resampling=config.resampling,
        method=config.method,
        max_nodes=_max_grid_nodes(),
    )


def prepare_faults(config: MeshConfig, grid: Grid, lattice: str) -> tuple:
    """The fault traces in the grid's CRS and rectangle, dips as the lattice can mesh them."""
    from terramesh.input.faults import read_faults

    faults = read_faults(
        config.faults,
        grid.crs,
        (grid.x[0], grid.y[0], grid.x[-1], grid.y[-1]),
        name_field=config.fault_name_field,
        dip_field=config.fault_dip_field,
        dip_dir_field=config.fault_dip_dir_field,
        dips=config.dip,
        depth=config.fault_depth,
        src_crs=config.fault_crs,
        layer=config.fault_layer,
        as_vertical=config.vertical_faults,
    )
    dipping = [f.name for f in faults if f.dip != 90.0]
    if dipping and lattice == "uniform" and not config.vertical_faults:
        raise InputError(
            f"expected vertical faults in the uniform lattice (dipping surfaces need the hybrid "
            f"lattice), found dips < 90° for {dipping[:5]}{' ...' if len(dipping) > 5 else ''}; "
            + "use --lattice hybrid, or --vertical-faults to mesh them as vertical"
        )
    if dipping and config.vertical_faults:
        log.warning("faults meshed as vertical (--vertical-faults): %s", ", ".join(dipping))
        faults = tuple(replace(f, dip=90.0, dip_direction=None) for f in faults)
    return faults


def build_mesh(config: MeshConfig, *, progress=None, source: Dem | Points | None = None) -> Result:
    """Run read -> grid -> [faults] -> surface -> volume (graded, hybrid or shell + uniform)
    -> validate (no files written).

    Parameters
    ----------
    config : MeshConfig
    progress : callable(stage), optional
        Called as each stage starts.
    source : Dem or Points, optional
        Already-read input (skips ``read``; used by the demo).
    """
    res, clock, check = _built(config, progress, source)
    return res if check is None else replace(res, report=clock("validate", check))


def _built(config: MeshConfig, progress, source):
    """The stages of :func:`build_mesh` up to the validation: (the result without a report,
    the stage clock, a function that validates the mesh — None with ``validate`` off)."""
    lattice = resolve_lattice(config)
    _check_sizes(config)
    threads()  # (a TERRAMESH_THREADS that is not a count is refused before any work)
    clock = _Clock(progress)
    if source is None:
        source = clock("read", read_source, config)
    grid = clock("grid", grid_for, config, source)
    _check_elevations(grid, config)
    faults = clock("faults", prepare_faults, config, grid, lattice) if config.faults else ()
    surface = None
    if lattice == "uniform" and faults:
        from terramesh.surface.adaptive import adaptive_surface

        surface = clock(
            "surface",
            adaptive_surface,
            grid,
            faults,
            fault_size=config.fault_size,
            fault_influence=config.fault_influence,
            background_size=config.background_size,
            slope_size=config.slope_size,
        )
    elif lattice != "hybrid":  # (the hybrid lattice makes its surface with the volume)
        surface = clock("surface", triangulate_surface, grid, diagonal=config.diagonal)
    z_top = surface.points[:, 2] if surface is not None else grid.z.ravel()
    layering = layering_for(config, z_top, min(grid.spacing))
    shell = geology = None
    expected = None
    materials = {1: config.material}
    if config.layer:
        geology = clock(
            "geology",
            build_geology,
            config.layer,
            grid,
            layering.z_bottom,
            strict=config.strict_horizons,
            min_thickness=config.min_thickness,
        )
        if lattice == "graded":
            mesh, expected = clock("volume", _graded_layered, geology, grid, surface, layering, config)
        elif lattice == "hybrid":
            mesh, surface, expected = clock("volume", _hybrid, grid, layering, faults, config, geology)
        else:
            mesh, expected = clock("volume", _layered, geology, grid, surface, faults, config)
    elif lattice == "hybrid":
        mesh, surface, _ = clock("volume", _hybrid, grid, layering, faults, config)
    elif lattice == "graded":
        plan = clock("plan", graded_plan, config, grid, surface, layering)  # (the graded lattice's layers, from the terrain)
        _check_size(_graded_tets(plan, surface), len(surface.points) * (plan.levels == 0).sum(), config.output)
        mesh = clock("volume", _graded, surface, layering, plan, config)
    else:
        _check_size(
            3 * len(surface.triangles) * layering.n_layers,
            len(surface.points) * (layering.n_layers + 1),
            config.output,
            UNIFORM_BYTES_PER_TET,
        )
        shell = clock("shell", close_shell, surface, layering)
        mesh = clock("volume", tetrahedralize, shell, materials=materials)
        if faults:
            from terramesh.volume.fault_faces import tag_faults

            mesh = tag_faults(mesh, surface, layering, faults)
    mesh = _with_provenance(mesh, config, grid, surface, layering, lattice)
    pairs = None
    if config.split_faults:
        from terramesh.volume.fault_split import split_faults

        mesh, pairs = clock("split", split_faults, mesh)
    # The graded lattice's walls are not the uniform shell's: its boundary is checked by
    # the face census (boundary_tagged, boundary_closed, divergence) and the volume identity.
    check = functools.partial(validate, mesh, shell=shell, grid=grid, material_volumes=expected) if config.validate else None
    return Result(grid, surface, layering, mesh, shell, faults, None, clock.seconds, geology=geology, split_pairs=pairs), clock, check


def _check_sizes(config: MeshConfig) -> None:
    """Refuse sizes that cannot be lengths (before any work: gmsh would crash on them)."""
    for flag, v, optional in (
        ("--fault-size", config.fault_size, False),
        ("--fault-influence", config.fault_influence, False),
        ("--background-size", config.background_size, True),
        ("--slope-size", config.slope_size, True),
        ("--surface-zone", config.surface_zone, True),
        ("--max-size", config.max_size, True),
    ):
        ok = isinstance(v, (int, float)) and v > 0 and (math.isfinite(v) or flag == "--max-size")  # (max size inf: no cap)
        if (v is not None or not optional) and not ok:
            raise InputError(f"expected {flag} a positive length in metres, found {v!r}")
    if not (math.isfinite(config.size_growth) and config.size_growth >= 0):
        raise InputError(f"expected --size-growth a non-negative number (metres of size per metre of depth), found {config.size_growth!r}")


def _check_min_dihedral_option(config: MeshConfig) -> None:
    """Refuse, before any work, a ``min_dihedral`` that cannot be met or checked."""
    if config.min_dihedral is None:
        return
    if not 0 <= config.min_dihedral < 70.6:  # (the regular tet's dihedral is 70.53°)
        raise InputError(f"expected --min-dihedral between 0 and 70.5 degrees, found {config.min_dihedral:g}")
    if not config.validate:
        raise InputError("expected validation with --min-dihedral (it measures the angles), found --no-validate")


def _check_min_dihedral(res: Result, config: MeshConfig) -> None:
    """Refuse a mesh below ``config.min_dihedral`` (inside the run's transaction: nothing of it
    is left; the option itself checked before any work, :func:`_check_min_dihedral_option`)."""
    if config.min_dihedral is None:
        return
    q = res.report.stats.get("quality") or {}
    if q.get("min_dihedral_deg", float("inf")) < config.min_dihedral:
        from terramesh.check.quality import place_text, sliver_place

        place = q.get("sliver") or sliver_place(res.mesh, q)
        raise InputError(
            f"expected every tet's dihedral angles at least {config.min_dihedral:g}° (--min-dihedral), found "
            f"{q['min_dihedral_deg']:.2f}°: {place_text(place)}"
        )


def _check_elevations(grid: Grid, config: MeshConfig) -> None:
    """Refuse a grid beyond Earth's elevation range unless ``any_elevation``."""
    check_elevation_range(float(grid.z.min()), float(grid.z.max()), config)


def check_elevation_range(lo: float, hi: float, config: MeshConfig) -> None:
    """Refuse elevations ``lo`` .. ``hi`` (m) beyond Earth's range unless ``any_elevation``
    (a grid's, or a tiled run's gathered from its tiles)."""
    from terramesh.input.crs import EARTH_MAX_ELEVATION, EARTH_MIN_ELEVATION

    if not config.any_elevation and (lo < EARTH_MIN_ELEVATION or hi > EARTH_MAX_ELEVATION):
        raise InputError(
            f"expected elevations within Earth's range ({EARTH_MIN_ELEVATION:g} .. {EARTH_MAX_ELEVATION:g} m), found "
            f"{lo:g} .. {hi:g} m; check the units (feet, centimetres?) and the nodata value, or pass --any-elevation"
        )


def layering_for(config: MeshConfig, z_top, spacing: float):
    """The run's :class:`~terramesh.volume.layering.Layering` over elevations ``z_top`` (m, an
    array: :func:`~terramesh.volume.layering.make_layering` uses its range only) and the grid's
    ``spacing`` (m)."""
    return make_layering(
        z_top,
        bottom=_bottom(config),
        depth=config.depth,
        layers=None if config.layer else config.layers,
        first_layer=config.first_layer,
        growth=config.growth,
        layer_depths=config.layer_depths,
        flatten_depth=config.flatten_depth,
        spacing=spacing,
    )


def _bottom(config: MeshConfig) -> float | None:
    """``--bottom``, or the last geological layer's base when it is a constant elevation."""
    last = config.layer[-1].base if config.layer else None
    if last is None:
        return config.bottom
    if config.bottom is not None or config.depth is not None:
        raise InputError(f"expected the block bottom once, found --bottom/--depth and the last layer's base ({last.describe()}); drop one")
    return float(last.value)


def _graded_layered(geology, grid: Grid, surface: Surface, layering: Layering, config: MeshConfig):
    """The graded lattice of the geological model (horizons as plan interfaces); returns the
    mesh and each material's exact volume between its represented bounding surfaces."""
    from terramesh.volume.graded import graded_layered_lattice

    def plan_for(fine_depth: float):
        plan = graded_plan(config, grid, surface, layering, min_surface_depth=fine_depth, blend=False)
        _check_size(
            _graded_tets(plan, surface), 2 * len(surface.points) * (plan.levels == 0).sum(), config.output, GRADED_LAYERED_BYTES_PER_TET
        )
        return plan

    mesh, info = graded_layered_lattice(surface, plan_for, geology.bases.reshape(geology.n_layers, -1), geology.names)
    lat = mesh.lattice
    mesh = replace(
        mesh, lattice=replace(lat, info={**lat.info, "dropped_layers": list(geology.dropped), "min_thickness": geology.min_thickness})
    )
    return mesh, info["volumes"]


def _layered(geology, grid: Grid, surface: Surface, faults, config: MeshConfig):
    """The uniform lattice of the geological model (terramesh.volume.layered); returns the
    mesh and each material's exact volume between its piecewise-linear bounding surfaces."""
    from terramesh.volume.layered import layer_volumes, layered_lattice, sublayer_counts

    xy, z_top = surface.points[:, :2], surface.points[:, 2]
    if surface.grid_shape is not None:  # the surface nodes are the grid nodes: the bases exactly
        bases = geology.bases.reshape(geology.n_layers, -1)
    else:
        bases = geology.bases_at(grid, xy, z_top)
    counts = sublayer_counts(bases, z_top, geology.sublayers, config.layers or 20)
    _check_size(3 * len(surface.triangles) * sum(counts), len(surface.points) * (sum(counts) + 1), config.output, UNIFORM_BYTES_PER_TET)
    info = {"dropped_layers": list(geology.dropped), "min_thickness": geology.min_thickness}
    mesh = layered_lattice(surface, bases, counts, geology.names, faults=faults, info=info)
    return mesh, layer_volumes(surface, bases)


def _with_provenance(mesh: TetMesh, config: MeshConfig, grid: Grid, surface: Surface, layering: Layering, lattice: str) -> TetMesh:
    """The mesh with its CRS, the uniform-lattice comparison count and the run's provenance."""
    lat = mesh.lattice
    if lattice != "uniform":
        # What the uniform column lattice of this layering on the same surface would need
        # (the summary compares with it).
        lat = replace(lat, uniform_tets=3 * layering.n_layers * len(surface.triangles))
    meta = dict(mesh.meta)
    meta.update(
        source=grid.meta.get("source"),
        source_sha256=grid.meta.get("sha256"),
        parameters=config.to_dict(),
        grid=_grid_meta(grid),
        terramesh_version=__version__,
        surface={k: v for k, v in surface.meta.items() if isinstance(v, (int, float, str))},
    )
    if config.faults:
        meta.update(faults_source=str(config.faults), faults_sha256=sha256_file(config.faults))
    return replace(mesh, crs=grid.crs, lattice=lat, materials=mesh.materials, meta=meta)


def graded_plan(
    config: MeshConfig, grid: Grid, surface: Surface, layering: Layering, *, min_surface_depth: float = 0.0, blend: bool = True
):
    """The graded lattice's vertical plan for this surface, depth and the user's sizes; the
    surface-spacing zone reaches at least ``min_surface_depth`` (m) below the topography.
    With ``blend`` (the lattice without horizons, whose interfaces bend level to level) each
    level has as many layers as its bend needs (:func:`terramesh.volume.graded.make_plan`)."""
    z_top = surface.points[:, 2].reshape(surface.grid_shape) if blend else None
    return plan_graded(config, surface.grid_shape, min(grid.spacing), layering.depths[-1], z_top=z_top, min_surface_depth=min_surface_depth)


def plan_graded(config: MeshConfig, shape: tuple, h: float, total: float, *, z_top=None, bends=None, min_surface_depth: float = 0.0):
    """:func:`graded_plan` for a grid of ``shape`` (nx, ny) and spacing ``h`` (m), ``total`` m
    deep, its bends from the terrain ``z_top`` or given by level (``bends``: a tiled run's)."""
    from terramesh.volume.graded import make_plan

    n_surface = config.surface_layers if config.surface_layers is not None else 2
    if config.surface_zone is not None:
        if not config.surface_zone > 0:
            raise InputError(f"expected a positive --surface-zone in metres, found {config.surface_zone}")
        n_surface = max(1, int(round(config.surface_zone / h)))
    if n_surface < 1:
        raise InputError(f"expected at least 1 surface layer, found {n_surface}")
    if config.max_size is not None and not config.max_size >= h:
        raise InputError(f"expected --max-size at least the surface spacing {h:g} m, found {config.max_size}")
    return make_plan(
        *shape,
        h,
        total,
        surface_layers=n_surface,
        max_size=config.max_size,
        fine_depth=min_surface_depth,
        z_top=z_top,
        bends=bends,
        adapt_surface=config.surface_layers is None and config.surface_zone is None,
    )


#: The default hybrid zone thins while leaning columns squeeze a top triangle below this (°).
SQUEEZE_DEG = 5.0


def _hybrid(grid: Grid, layering: Layering, faults, config: MeshConfig, geology=None):
    """The hybrid lattice (terramesh.volume.hybrid): columns over gmsh's adaptive interface, an
    unstructured lower zone coarsening with depth, the geological model's horizons in both;
    returns the mesh, its top surface and the materials' exact volumes (None without geology)."""
    from terramesh.volume.hybrid import FoldError, hybrid_lattice

    zone = config.surface_zone if config.surface_zone is not None else 2.0 * config.fault_size
    if not zone > 0:
        raise InputError(f"expected a positive --surface-zone in metres, found {zone}")
    build = functools.partial(
        hybrid_lattice,
        grid,
        faults,
        z_ref=layering.z_ref,
        z_bottom=layering.z_bottom,
        surface_layers=config.surface_layers,
        fault_size=config.fault_size,
        fault_influence=config.fault_influence,
        background_size=config.background_size,
        max_size=config.max_size,
        slope_size=config.slope_size,
        growth=config.size_growth,
        materials={1: config.material},
        geology=geology,
        throws=config.throw,
    )
    default = zone
    while True:
        # Retries only with the default zone, and not with horizons: a thinner zone moves them
        # between the column levels and the unstructured zone, and on East Azerbaijan with
        # LITHO1.0 that left unused nodes (an invalid mesh) — refused as before.
        retry = config.surface_zone is None and zone / 2 >= config.fault_size / 4
        try:
            # Columns squeezed into slivers count as folded while the zone can still thin;
            # a quick probe of the interface alone finds most folds before the volume is
            # meshed, the real build the rest.
            if retry:
                build(surface_zone=zone, squeeze=SQUEEZE_DEG, probe=True)
            out = build(surface_zone=zone, squeeze=SQUEEZE_DEG if retry else None)
            break
        except FoldError:
            # Dipping faults that meet within the column zone fold its leaning columns; with
            # the default zone, thin it (the columns lean less, the dips are kept) down to a
            # quarter of the fault size. A zone the user chose is theirs: refused as it is.
            if not retry:
                raise
            zone /= 2
    if zone < default:
        log.warning(
            "the surface (column) zone is %g m instead of the default %g m: thicker, the leaning columns of the "
            "dipping faults that meet in it would fold or shear into slivers",
            zone,
            default,
        )
    return out


def _graded_tets(plan, surface: Surface) -> int:
    """Upper bound of the graded lattice's tets: 3 per triangle of each layer's upper level
    (a transition cell has fewer tets than the fine prisms it replaces)."""
    n = [2 * (len(x) - 1) * (len(y) - 1) for x, y in zip(plan.xi, plan.yi, strict=True)]
    n[0] = len(surface.triangles)
    return int(sum(3 * n[lv] for lv in plan.levels[:-1]))


def _graded(surface: Surface, layering: Layering, plan, config: MeshConfig) -> TetMesh:
    """The graded lattice (terramesh.volume.graded) of ``plan`` under the surface, same block."""
    from terramesh.volume.graded import graded_lattice

    return graded_lattice(
        surface, plan, z_ref=layering.z_ref, flatten_depth=config.flatten_depth or layering.depths[-1], materials={1: config.material}
    )


#: The least any lattice needs per surface node: two surface layers of two triangles per cell,
#: three tets each (the graded default; the uniform lattice needs more), and the grid itself.
MIN_BYTES_PER_GRID_NODE = 12 * BYTES_PER_TET + 64


def _max_grid_nodes() -> int | None:
    """The most grid nodes the memory available could mesh (None where it is unknown)."""
    avail = available_memory()
    return None if avail is None else int(HEADROOM * avail / MIN_BYTES_PER_GRID_NODE)


def _check_size(tets: int, nodes: int, outputs=(), per_tet: int = BYTES_PER_TET) -> None:
    """Refuse, before allocating, a lattice of ``tets`` tets and about ``nodes`` nodes that
    cannot fit in the memory available: the peak of building and validating it, or of the
    finished mesh plus the hungriest writer of ``outputs``, whichever is larger."""
    from terramesh.export import write_bytes

    need = max(tets * per_tet, tets * MESH_BYTES_PER_TET + write_bytes(outputs, tets)) + nodes * 24
    avail = short_of(need)
    if avail is not None:
        raise InputError(
            f"expected a mesh that fits in memory, found {tets:,} tets needing about {need / 1e9:.1f} GB "
            f"with {avail / 1e9:.1f} GB available; coarsen with --spacing, crop with --bbox or use fewer --layers"
        )


def _grid_meta(grid: Grid) -> dict:
    return {
        "nx": int(grid.shape[0]),
        "ny": int(grid.shape[1]),
        "spacing_m": list(grid.spacing),
        "x": [float(grid.x[0]), float(grid.x[-1])],
        "y": [float(grid.y[0]), float(grid.y[-1])],
        "z": [float(grid.z.min()), float(grid.z.max())],
        "resampling": grid.meta.get("resampling"),
        "method": grid.meta.get("method"),
    }


def run(config: MeshConfig, *, progress=None, source: Dem | Points | None = None) -> Result:
    """:func:`build_mesh`, then write every ``config.output`` (checked writable first)."""
    if not config.output:
        raise InputError("expected at least one output file (-o OUT.vtu), found none")
    outs = [Path(o) for o in config.output]
    seen = {}
    for o in outs:
        for f in outputs_for(o):  # (an .xdmf and an .xmf of one name would share the .h5)
            key = f.resolve()
            if key in seen:
                raise InputError(f"expected each output once, found '{f}' written by '{o}' and '{seen[key]}' both")
            seen[key] = o
    for o in outs:
        check_writable(o, config.overwrite)
    check_partitions(outs, config.partitions)
    pairs_csv = outs[0].with_suffix(".fault_pairs.csv")
    if config.split_faults and pairs_csv.exists() and not config.overwrite:  # (its folder: checked with outs[0])
        raise OutputExistsError(f"expected a new output file, found an existing '{pairs_csv}'; pass --overwrite to replace it")
    _check_min_dihedral_option(config)
    res, clock, check = _built(config, progress, source)
    from terramesh.export import check_write_memory

    check_write_memory(outs, res.mesh.n_tets)  # (what is free now, with the mesh held)
    return _validate_and_write(res, clock, check, outs, pairs_csv, config, progress)


def _validate_and_write(res: Result, clock, check, outs: list, pairs_csv: Path, config: MeshConfig, progress) -> Result:
    """Validate the mesh (``check``, None for none) and write every output, in one transaction:
    the writers on a thread beside the validation when memory holds both, else after it."""
    from terramesh.check.validate import VALIDATE_BYTES_PER_TET
    from terramesh.export import transaction, write_bytes

    avail = available_memory()
    # The writers run on a thread while the mesh is validated (the writing is mostly the
    # kernel's copying and NumPy, both outside the GIL) when memory holds both at once.
    need = write_bytes(outs, res.mesh.n_tets) + VALIDATE_BYTES_PER_TET * res.mesh.n_tets
    both = check is not None and (avail is None or need < HEADROOM * avail)
    # (all the outputs, or none: a file another run placed meanwhile stops this one; the
    # checks' and writers' medium arrays mmapped, so freed ones do not stay resident)
    with transaction(), medium_arrays_mapped():
        if both:
            writer = None
            try:
                writer = _Writer(res, outs, pairs_csv, config)
                res = replace(res, report=clock("validate", check))
            except BaseException:
                if writer is not None:
                    writer.stop()  # (then the transaction removes what it wrote)
                raise
            if progress:
                progress("write")
            files = writer.result()
            _check_min_dihedral(res, config)  # (raising here removes every file written)
        else:
            if check is not None:
                res = replace(res, report=clock("validate", check))
            _check_min_dihedral(res, config)
            if progress:
                progress("write")
            writer = _Writer(res, outs, pairs_csv, config)
            files = writer.result()
    return replace(res, seconds={**res.seconds, "write": writer.seconds}).with_files(*files)


class _Writer:
    """Every output of a run written on a thread of its own, in the caller's transaction."""

    def __init__(self, res: Result, outs: list, pairs_csv: Path, config: MeshConfig):
        import contextvars
        import threading

        self.files, self.error, self.seconds, self.cancelled = [], None, None, False
        # (its own "done", not Thread.join / is_alive: a join cut short by Ctrl-C or SIGTERM
        # leaves is_alive() False while the thread still runs — CPython 3.11's bpo-45274 fix)
        self.done = threading.Event()
        ctx = contextvars.copy_context()  # (the transaction the files are staged in)
        self.thread = threading.Thread(target=ctx.run, args=(self._write, res, outs, pairs_csv, config), name="terramesh-write")
        try:
            self.thread.start()
        except BaseException:  # (an interrupt while it starts: it writes nothing, and is waited for)
            self.stop()
            raise

    def _write(self, res, outs, pairs_csv, config):
        t = time.perf_counter()
        try:
            for o in outs:
                if self.cancelled:
                    return
                opts = (
                    {"compression": None if config.vtu_compression in ("raw", "none") else config.vtu_compression}
                    if o.suffix.lower() == ".vtu"
                    else {"partitions": config.partitions}
                    if o.suffix.lower() in PARTITIONED
                    else {}
                )
                self.files += write_mesh(res.mesh, o, overwrite=config.overwrite, **opts)
            if res.split_pairs is not None and not self.cancelled:
                from terramesh.export import write_pairs

                self.files.append(write_pairs(res.mesh, res.split_pairs, pairs_csv, overwrite=config.overwrite))
        except BaseException as exc:  # (raised again on the caller's thread)
            self.error = exc
        finally:
            self.seconds = time.perf_counter() - t
            self.done.set()

    def stop(self) -> None:
        """No more outputs started; wait for the one being written (a Ctrl-C or SIGTERM meanwhile
        does not cut the wait short: every temporary must be known to the transaction, which
        removes them, before the caller goes on); its error dropped for the caller's."""
        self.cancelled = True
        while not self.done.is_set():
            try:
                self.done.wait()
            except KeyboardInterrupt:
                continue

    def result(self) -> list:
        """The files written, once the thread is done; its exception raised here."""
        try:
            self.done.wait()
        except BaseException:
            self.stop()
            raise
        if self.error is not None:
            raise self.error
        return self.files
