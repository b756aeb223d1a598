"""The record every later stage works on: :class:`TetMesh`, plus the index-dtype rule."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .dem import _readonly
from .errors import InputError

#: Boundary tag ids and names, the same in every format (DESIGN.md).
TAGS = {1: "top", 2: "bottom", 3: "west", 4: "east", 5: "south", 6: "north"}
TAG_IDS = {v: k for k, v in TAGS.items()}
#: First id of internal fault surfaces ``fault_<name>``.
FAULT_TAG_BASE = 100
DEFAULT_MATERIALS = {1: "rock"}


def index_dtype(n: int) -> np.dtype:
    """The one place that chooses the index dtype: int32 while ``n`` nodes fit, else int64."""
    return np.dtype(np.int32) if n < np.iinfo(np.int32).max else np.dtype(np.int64)


@dataclass(frozen=True, eq=False)
class TetMesh:
    """A linear tetrahedral mesh with tagged boundary faces.

    Attributes
    ----------
    points : ndarray, (n, 3) float64
        Node coordinates (m): x easting, y northing, z elevation.
    tets : ndarray, (m, 4) int32 or int64
        Node indices, positively oriented: ``dot(b - a, cross(c - a, d - a)) > 0``.
    materials : ndarray, (m,) int32
        Material id per tet (names in ``material_names``).
    boundary_faces : ndarray, (k, 3)
        Tagged faces (outer boundary, outward; internal faces such as faults, if any).
    face_tags : ndarray, (k,) int32
        Tag id per face (names in ``tag_names``).
    tag_names : dict[int, str]
        ``{1: "top", 2: "bottom", 3: "west", 4: "east", 5: "south", 6: "north", ...}``.
    material_names : dict[int, str]
    meta : dict
        CRS as WKT (``crs_wkt``), source file and SHA-256, parameters, terramesh version.
    """

    points: np.ndarray
    tets: np.ndarray
    materials: np.ndarray
    boundary_faces: np.ndarray
    face_tags: np.ndarray
    tag_names: dict = field(default_factory=lambda: dict(TAGS))
    material_names: dict = field(default_factory=lambda: dict(DEFAULT_MATERIALS))
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64)
        t = np.asarray(self.tets)
        f = np.asarray(self.boundary_faces)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"expected points (n, 3), found {p.shape}")
        if t.ndim != 2 or t.shape[1] != 4 or not np.issubdtype(t.dtype, np.integer):
            raise InputError(f"expected integer tets (m, 4), found {t.shape} {t.dtype}")
        if f.ndim != 2 or f.shape[1] != 3:
            f = f.reshape(-1, 3) if f.size == 0 else f
            if f.ndim != 2 or f.shape[1] != 3:
                raise InputError(f"expected boundary faces (k, 3), found {f.shape}")
        m = np.asarray(self.materials, dtype=np.int32)
        g = np.asarray(self.face_tags, dtype=np.int32)
        if m.shape != (len(t),):
            raise InputError(f"expected one material per tet ({len(t)}), found {m.shape}")
        if g.shape != (len(f),):
            raise InputError(f"expected one tag per boundary face ({len(f)}), found {g.shape}")
        for name, a in (("tets", t), ("boundary faces", f)):
            if a.size and (a.min() < 0 or a.max() >= len(p)):
                raise InputError(f"expected {name} to index the {len(p)} points, found {a.min()}..{a.max()}")
        idt = index_dtype(len(p))
        object.__setattr__(self, "points", _readonly(p))
        object.__setattr__(self, "tets", _readonly(t.astype(idt, copy=False)))
        object.__setattr__(self, "boundary_faces", _readonly(f.astype(idt, copy=False)))
        object.__setattr__(self, "materials", _readonly(m))
        object.__setattr__(self, "face_tags", _readonly(g))
        object.__setattr__(self, "tag_names", {int(k): str(v) for k, v in self.tag_names.items()})
        object.__setattr__(self, "material_names", {int(k): str(v) for k, v in self.material_names.items()})

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners (3,) of the bounding box (m)."""
        return self.points.min(axis=0), self.points.max(axis=0)
