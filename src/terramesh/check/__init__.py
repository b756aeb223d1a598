"""Stage 6: prove the mesh — topology (:mod:`.topology`), geometry (:mod:`.geometry`), quality
(:mod:`.quality`), composed into the named checks of a :class:`ValidationReport` (:mod:`.validate`)."""

from terramesh.check.info import mesh_info
from terramesh.check.validate import Check, ValidationReport, validate

__all__ = ["Check", "ValidationReport", "mesh_info", "validate"]
