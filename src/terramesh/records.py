"""The record every later stage works on: :class:`TetMesh`, its tags, its lattice, the index-dtype rule.

Provenance in files. Every format that can hold text stores :meth:`TetMesh.provenance`, one
flat dict: the free-form ``meta`` plus the typed fields (``crs_wkt`` / ``crs`` from
:attr:`TetMesh.crs`, ``lattice`` from :attr:`TetMesh.lattice`, ``faults``).
:func:`from_provenance` is its inverse, used by every reader, so a mesh read back has the
same typed fields it was written with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from terramesh.errors import InputError

# (the names every record and format shares — tags, the default material, the lattice kinds —
# defined without NumPy in terramesh.names: the CLI's options and the config read them at
# start-up without importing it)
from terramesh.names import DEFAULT_MATERIAL, DEFAULT_MATERIALS, FAULT_TAG_BASE, LATTICE_KINDS, TAG_IDS, TAGS

if TYPE_CHECKING:
    from pyproj import CRS


def index_dtype(n: int) -> np.dtype:
    """The one place that chooses the index dtype: int32 while ``n`` nodes fit, else int64."""
    return np.dtype(np.int32) if n < np.iinfo(np.int32).max else np.dtype(np.int64)


def readonly(a) -> np.ndarray:
    """``a`` as a C-contiguous array that cannot be written (records hold only these)."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def one_material(n: int, material: int = 1) -> np.ndarray:
    """The materials (n,) int32 of a mesh of one material: a read-only broadcast of its id,
    no memory (an int32 a tet held 4 B/tet of a graded run's 46, the same number n times)."""
    return np.broadcast_to(np.int32(material), (n,))


def _materials(m: np.ndarray) -> np.ndarray:
    """``m`` as a record holds it: a broadcast of one id (:func:`one_material`) as it is, any
    other array read-only and C-contiguous."""
    if m.ndim == 1 and len(m) > 1 and m.strides == (0,):
        return np.broadcast_to(m[0], m.shape)  # (read-only, whatever view it came as)
    return readonly(m)


def tag_ids(tag_names: Mapping[int, str]) -> dict[str, int]:
    """The inverse of a ``{id: name}`` tag (or material) map: ``{name: id}``."""
    return {v: k for k, v in tag_names.items()}


@dataclass(frozen=True)
class Lattice:
    """How the volume was built: the kind (always set) and its kind-specific numbers.

    Attributes
    ----------
    kind : str
        ``"uniform"``, ``"graded"`` or ``"hybrid"``.
    info : dict
        JSON-ready numbers of that kind (layer depths, levels, transition cells, ...).
    uniform_tets : int, optional
        Tets of the uniform column lattice of the same layering on the same surface (the
        summary compares with it); None for the uniform lattice itself.
    """

    kind: str
    info: dict = field(default_factory=dict)
    uniform_tets: int | None = None

    def __post_init__(self):
        if self.kind not in LATTICE_KINDS:
            raise InputError(f"expected a lattice kind among {LATTICE_KINDS}, found {self.kind!r}")

    def to_dict(self) -> dict:
        d = {**self.info, "kind": self.kind}
        if self.uniform_tets is not None:
            d["uniform_tets"] = int(self.uniform_tets)
        return d

    @classmethod
    def from_dict(cls, d: Mapping | None) -> Lattice | None:
        if not d or d.get("kind", "uniform") not in LATTICE_KINDS:
            return None
        info = {k: v for k, v in d.items() if k not in ("kind", "uniform_tets")}
        # Files written before the kind was recorded for the uniform lattice carry its layers.
        return cls(d.get("kind", "uniform"), info, d.get("uniform_tets"))


@dataclass(frozen=True)
class FaultSurface:
    """A fault meshed as tagged internal faces.

    Attributes
    ----------
    name : str
        The fault's name in the trace file.
    tag : str
        Its tag name, ``fault_<name>`` (see :func:`terramesh.volume.fault_faces.fault_tag_name`).
    dip : float
        Dip in degrees (90 = vertical).
    depth : float, optional
        Depth extent below the surface (m); None = to the bottom.
    length_m : float
        Trace length inside the block (m).
    """

    name: str
    tag: str
    dip: float
    depth: float | None
    length_m: float

    def to_dict(self) -> dict:
        return {"name": self.name, "tag": self.tag, "dip": self.dip, "depth": self.depth, "length_m": self.length_m}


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
        Material id per tet (names in ``material_names``). One material's is a read-only
        broadcast of its id (stride 0: :func:`one_material`), every other array C-contiguous.
    boundary_faces : ndarray, (k, 3)
        Tagged faces (outer boundary, outward; internal faces such as faults, if any).
    face_tags : ndarray, (k,) int32
        Tag id per face (names in ``tag_names``).
    tag_names : dict[int, str]
        ``{1: "top", 2: "bottom", 3: "west", 4: "east", 5: "south", 6: "north", ...}``.
    material_names : dict[int, str]
    crs : pyproj.CRS, optional
        The coordinates' CRS (projected, metres) when known.
    lattice : Lattice, optional
        How the volume was built; None for a mesh from elsewhere.
    faults : tuple of FaultSurface
        Faults meshed as tagged internal faces.
    meta : dict
        Free-form provenance: source file and SHA-256, parameters, grid, terramesh version.

    Derive a changed mesh with :func:`dataclasses.replace` (arrays are read-only).
    """

    points: np.ndarray
    tets: np.ndarray
    materials: np.ndarray
    boundary_faces: np.ndarray
    face_tags: np.ndarray
    tag_names: dict = field(default_factory=lambda: dict(TAGS))
    material_names: dict = field(default_factory=lambda: dict(DEFAULT_MATERIALS))
    crs: CRS | None = None
    lattice: Lattice | None = None
    faults: tuple = ()
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64)
        t = np.asarray(self.tets)
        f = np.asarray(self.boundary_faces)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"expected points (n, 3), found {p.shape}")
        if t.ndim != 2 or t.shape[1] != 4 or not np.issubdtype(t.dtype, np.integer):
            raise InputError(f"expected integer tets (m, 4), found {t.shape} {t.dtype}")
        if f.size == 0:
            f = f.reshape(-1, 3)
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
        if self.crs is not None:
            from pyproj import CRS  # late: `terramesh --help` should not pay for PROJ

            if not isinstance(self.crs, CRS):
                object.__setattr__(self, "crs", CRS.from_user_input(self.crs))
        idt = index_dtype(len(p))
        object.__setattr__(self, "points", readonly(p))
        object.__setattr__(self, "tets", readonly(t.astype(idt, copy=False)))
        object.__setattr__(self, "boundary_faces", readonly(f.astype(idt, copy=False)))
        object.__setattr__(self, "materials", _materials(m))
        object.__setattr__(self, "face_tags", readonly(g))
        object.__setattr__(self, "tag_names", {int(k): str(v) for k, v in self.tag_names.items()})
        object.__setattr__(self, "material_names", {int(k): str(v) for k, v in self.material_names.items()})
        object.__setattr__(self, "faults", tuple(self.faults))

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    @property
    def tag_ids(self) -> dict[str, int]:
        """``{tag name: id}``."""
        return tag_ids(self.tag_names)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners (3,) of the bounding box (m)."""
        from terramesh.check.geometry import axis_bounds  # (NumPy's axis-0 min of (n, 3) was 0.2 s at 5.5 M nodes)

        return axis_bounds(self.points)

    def provenance(self) -> dict:
        """The typed fields and ``meta`` as one JSON-ready dict (what files store)."""
        d = dict(self.meta)
        if self.crs is not None:
            d.update(crs_wkt=self.crs.to_wkt(), crs=self.crs.to_string())
        if self.lattice is not None:
            d["lattice"] = self.lattice.to_dict()
        if self.faults:
            d["faults"] = [f.to_dict() for f in self.faults]
        return d


def from_provenance(meta: Mapping | None) -> dict:
    """Keyword arguments ``crs``, ``lattice``, ``faults``, ``meta`` of :class:`TetMesh` from a
    provenance dict read from a file (the inverse of :meth:`TetMesh.provenance`)."""
    meta = dict(meta or {})
    wkt = meta.pop("crs_wkt", None)
    meta.pop("crs", None)
    crs = None
    if wkt:
        from pyproj import CRS

        try:
            crs = CRS.from_wkt(wkt)
        except Exception as exc:  # pyproj raises CRSError, but a hand-edited file may hold anything
            raise InputError(f"expected a CRS as WKT in the file's provenance, found {wkt[:60]!r}: {exc}") from None
    lattice = Lattice.from_dict(meta.pop("lattice", None))
    faults = tuple(FaultSurface(**f) for f in meta.pop("faults", []) if isinstance(f, Mapping))
    return {"crs": crs, "lattice": lattice, "faults": faults, "meta": meta}


__all__ = [
    "DEFAULT_MATERIAL",
    "DEFAULT_MATERIALS",
    "FAULT_TAG_BASE",
    "FaultSurface",
    "Lattice",
    "TAGS",
    "TAG_IDS",
    "TetMesh",
    "from_provenance",
    "index_dtype",
    "readonly",
    "tag_ids",
]
