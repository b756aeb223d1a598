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

from terramesh import fem  # scikit-fem and pyamg are imported only when solving
from terramesh._version import __version__
from terramesh.check import ValidationReport, validate
from terramesh.config import MeshConfig
from terramesh.errors import (
    InputError,
    MeshingError,
    MissingDependencyError,
    OutputExistsError,
    TerrameshError,
    ValidationError,
)
from terramesh.export import read_mesh, write_mesh
from terramesh.input import Dem, Grid, Points, read_dem, read_points, to_grid
from terramesh.pipeline import build_mesh
from terramesh.records import Lattice, TetMesh
from terramesh.surface import Surface, triangulate_surface
from terramesh.volume import Layering, Shell, close_shell, make_layering, tetrahedralize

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
