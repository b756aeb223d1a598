"""Stages 1-2: read what the user has (DEM raster, control points, fault traces) and put the
topography on a metric structured grid. :mod:`.crs` owns the geographic conventions."""

from terramesh.input.dem import Dem, Points, read_dem, read_points
from terramesh.input.grid import Grid, to_grid

__all__ = ["Dem", "Grid", "Points", "read_dem", "read_points", "to_grid"]
