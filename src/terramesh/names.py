"""The names every record, format and option shares: boundary tags, the default material,
the lattice kinds. Plain Python — the CLI's options and the config read them at start-up
without importing NumPy (:mod:`terramesh.records` re-exports them)."""

from __future__ import annotations

#: Boundary tag ids and names, the same in every format (DESIGN.md).
TAGS = {1: "top", 2: "bottom", 3: "west", 4: "east", 5: "south", 6: "north"}
TAG_IDS = {v: k for k, v in TAGS.items()}
#: First id of internal fault surfaces ``fault_<name>``.
FAULT_TAG_BASE = 100
#: The material of a block whose config names none.
DEFAULT_MATERIAL = "rock"
DEFAULT_MATERIALS = {1: DEFAULT_MATERIAL}
#: Lattice kinds (:mod:`terramesh.volume`).
LATTICE_KINDS = ("uniform", "graded", "hybrid")
