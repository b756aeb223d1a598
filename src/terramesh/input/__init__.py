"""Stages 1-2: read what the user has (DEM raster, control points, fault traces) and put the
topography on a metric structured grid. :mod:`.crs` owns the geographic conventions.

The names below are imported on first use (PEP 562), so that a sibling such as
:mod:`.horizons` (the CLI's options need its layer syntax) does not bring in pyproj and
rasterio with it."""

from importlib import import_module

_LAZY = {
    "Dem": "terramesh.input.dem",
    "Points": "terramesh.input.dem",
    "read_dem": "terramesh.input.dem",
    "read_points": "terramesh.input.dem",
    "Grid": "terramesh.input.grid",
    "to_grid": "terramesh.input.grid",
}
__all__ = ["Dem", "Grid", "Points", "read_dem", "read_points", "to_grid"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'terramesh.input' has no attribute {name!r}")
