"""terramesh: a real DEM in, a validated, tagged, FE-ready tetrahedral mesh of the block out.

The pipeline is a chain of pure functions, one subpackage per stage::

    dem = read_dem("srtm.tif")                                   # input/
    grid = to_grid(dem, bbox=(...), spacing=100.0)               # input/
    surface = triangulate_surface(grid)                          # surface/
    layering = make_layering(surface.points[:, 2], depth=20e3)   # volume/
    shell = close_shell(surface, layering)                       # volume/
    mesh = tetrahedralize(shell)                                 # volume/ (uniform lattice)
    report = validate(mesh, shell=shell, grid=grid)              # check/
    write_mesh(mesh, "block.vtu")                                # export/

:func:`terramesh.pipeline.build_mesh` composes them (with the graded and hybrid lattices);
:mod:`terramesh.fem` solves gravity loading on the result, :mod:`terramesh.report` draws it.
"""

from __future__ import annotations

from importlib import import_module

from terramesh._version import __version__
from terramesh.errors import (
    InputError,
    MeshingError,
    MissingDependencyError,
    OutputExistsError,
    TerrameshError,
    ValidationError,
)

#: The public names and the module each lives in, imported on first use (PEP 562): the CLI's
#: start-up stays light (``terramesh --version`` need not import SciPy, PyProj, rasterio).
_LAZY = {
    "fem": "terramesh.fem",
    "ValidationReport": "terramesh.check",
    "validate": "terramesh.check",
    "MeshConfig": "terramesh.config",
    "read_mesh": "terramesh.export",
    "write_mesh": "terramesh.export",
    "Dem": "terramesh.input",
    "Grid": "terramesh.input",
    "Points": "terramesh.input",
    "read_dem": "terramesh.input",
    "read_points": "terramesh.input",
    "to_grid": "terramesh.input",
    "build_mesh": "terramesh.pipeline",
    "Lattice": "terramesh.records",
    "TetMesh": "terramesh.records",
    "Surface": "terramesh.surface",
    "triangulate_surface": "terramesh.surface",
    "Layering": "terramesh.volume",
    "Shell": "terramesh.volume",
    "close_shell": "terramesh.volume",
    "make_layering": "terramesh.volume",
    "tetrahedralize": "terramesh.volume",
}


def __getattr__(name: str):
    if name in _LAZY:
        module = import_module(_LAZY[name])
        value = module if name == "fem" else getattr(module, name)
        globals()[name] = value  # (once: later lookups are plain attributes)
        return value
    if name in ("check", "export", "input", "surface", "volume", "report", "records", "pipeline", "config"):
        return import_module(f"terramesh.{name}")
    raise AttributeError(f"module 'terramesh' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__",
    "TerrameshError",
    "InputError",
    "OutputExistsError",
    "MeshingError",
    "ValidationError",
    "MissingDependencyError",
    "Dem",
    "Points",
    "read_dem",
    "read_points",
    "Grid",
    "to_grid",
    "Layering",
    "make_layering",
    "Surface",
    "triangulate_surface",
    "Shell",
    "close_shell",
    "TetMesh",
    "Lattice",
    "tetrahedralize",
    "ValidationReport",
    "validate",
    "read_mesh",
    "write_mesh",
    "MeshConfig",
    "build_mesh",
    "fem",
]
