"""Stage 6: prove the mesh — topology (:mod:`.topology`), geometry (:mod:`.geometry`), quality
(:mod:`.quality`), composed into the named checks of a :class:`Report` (:mod:`.validate`)."""

from terramesh.check.info import mesh_info
from terramesh.check.validate import Check, Report, validate

__all__ = ["Check", "Report", "mesh_info", "validate"]
