"""The top surface record, shared by the structured and the adaptive surface."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from terramesh.errors import InputError
from terramesh.records import readonly

if TYPE_CHECKING:
    from pyproj import CRS

#: Tag id of the top surface (``TAGS[1]``).
TAG_TOP = 1


@dataclass(frozen=True, eq=False)
class Surface:
    """A triangulated top surface.

    Attributes
    ----------
    points : ndarray, (n, 3) float64
        Node coordinates (m).
    triangles : ndarray, (m, 3) int
        Node indices, counter-clockwise seen from above.
    tags : ndarray, (m,) int
        Tag per triangle (``1`` = top).
    grid_shape : tuple of int or None
        ``(nx, ny)`` when the surface is the structured grid (node ``i * ny + j``).
    meta : dict
    fault_edges : dict
        ``{fault name: (k, 2) node pairs}``: the surface edges along each fault trace, in
        trace order (adaptive surfaces only).
    crs : pyproj.CRS, optional
        The grid's CRS, carried through the shell to the mesh.
    """

    points: np.ndarray
    triangles: np.ndarray
    tags: np.ndarray
    grid_shape: tuple | None = None
    meta: dict = field(default_factory=dict)
    fault_edges: dict = field(default_factory=dict)
    crs: CRS | None = None

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64)
        t = np.asarray(self.triangles)
        g = np.asarray(self.tags)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"expected surface points (n, 3), found {p.shape}")
        if t.ndim != 2 or t.shape[1] != 3 or g.shape != (len(t),):
            raise InputError(f"expected triangles (m, 3) and tags (m,), found {t.shape} and {g.shape}")
        if t.size and (t.min() < 0 or t.max() >= len(p)):
            raise InputError("expected triangle indices inside the point array")
        for name, a in (("points", p), ("triangles", t), ("tags", g)):
            object.__setattr__(self, name, readonly(a))
