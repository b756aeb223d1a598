"""Stages 4-5: from the top surface to linear tetrahedra.

:mod:`.layering` (interface depths) -> :mod:`.shell` (the closed boundary) -> a lattice:
:mod:`.uniform` (one column per surface node), :mod:`.graded` (2:1 coarsening with depth, the
default) or :mod:`.hybrid` (columns over an unstructured zone, with faults). :mod:`.prisms`
holds the index rules they share, :mod:`.fault_faces` the tagging of fault surfaces.
"""

from terramesh.volume.layering import Layering, make_layering
from terramesh.volume.shell import Shell, close_shell
from terramesh.volume.uniform import tetrahedralize

__all__ = ["Layering", "Shell", "close_shell", "make_layering", "tetrahedralize"]
