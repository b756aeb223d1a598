"""Stage 3: the top surface — structured quads of the grid split in two (:mod:`.structured`),
or with faults an adaptive triangulation containing the traces as edges (:mod:`.adaptive`)."""

from terramesh.surface.record import TAG_TOP, Surface
from terramesh.surface.structured import DIAGONALS, triangulate_surface

__all__ = ["DIAGONALS", "TAG_TOP", "Surface", "triangulate_surface"]
