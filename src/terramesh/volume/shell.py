"""Stage 4: the closed shell — topography on top, a flat bottom, four vertical walls.

The walls are the surface's edge nodes projected straight down. Their vertical
discretisation is the layering's (:mod:`terramesh.volume.layering`), so the shell is exactly the
boundary the volume mesh will have: each wall quad between two edge columns is split along
the diagonal that starts at the *upper node of the lower-numbered column* — the same rule
the lattice's prisms apply on their side faces (lowest global index, :mod:`terramesh.volume.prisms`).

Faces are described once, by (column, level) pairs (:func:`shell_faces`), and mapped to the
shell's own point numbering here and to the lattice's in :mod:`terramesh.volume.uniform`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terramesh.errors import InputError
from terramesh.records import TAG_IDS, TAGS, index_dtype, readonly
from terramesh.surface.record import Surface
from terramesh.volume.layering import Layering
from terramesh.volume.prisms import boundary_edges, side_tags, wall_faces


@dataclass(frozen=True, eq=False)
class Shell:
    """A closed, outward-oriented, tagged triangulated surface around the block.

    Attributes
    ----------
    points : ndarray, (n, 3) float64
        ``points[:n_top]`` are the top-surface nodes (in surface order), then the wall
        nodes, then the bottom nodes.
    triangles : ndarray, (m, 3)
        Outward-oriented faces.
    tags : ndarray, (m,) int32
        Boundary tag ids (``tag_names``).
    tag_names : dict[int, str]
    surface : Surface
        The top surface the shell closes.
    layering : Layering
        Interface rule shared with the volume.
    """

    points: np.ndarray
    triangles: np.ndarray
    tags: np.ndarray
    tag_names: dict
    surface: Surface
    layering: Layering
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("points", "triangles", "tags"):
            object.__setattr__(self, name, readonly(np.asarray(getattr(self, name))))

    @property
    def n_top(self) -> int:
        return len(self.surface.points)


def shell_faces(surface: Surface, n_layers: int):
    """Every shell face as (column, level) pairs.

    Parameters
    ----------
    surface : Surface
    n_layers : int
        ``L``; level 0 is the top, ``L`` the bottom.

    Returns
    -------
    cols : ndarray, (f, 3) int64 — surface node (column) of each face vertex
    levels : ndarray, (f, 3) int64 — interface level of each face vertex
    tags : ndarray, (f,) int32
    """
    tri = surface.triangles.astype(np.int64)
    L = n_layers
    m = len(tri)
    cols = [tri, tri[:, ::-1]]
    levels = [np.zeros((m, 3), np.int64), np.full((m, 3), L, np.int64)]
    tags = [np.full(m, TAG_IDS["top"], np.int32), np.full(m, TAG_IDS["bottom"], np.int32)]
    edges = boundary_edges(tri, len(surface.points))
    c, lv, tg = wall_faces(edges, side_tags(surface.points, edges), L)
    cols.append(c)
    levels.append(lv)
    tags.append(tg)
    return np.concatenate(cols), np.concatenate(levels), np.concatenate(tags)


def close_shell(surface: Surface, layering: Layering) -> Shell:
    """Close the top surface into a shell: flat bottom and vertical walls.

    Parameters
    ----------
    surface : Surface
        Top surface; its boundary must be one closed loop.
    layering : Layering
        Interfaces (bottom elevation and the wall nodes' levels).

    Returns
    -------
    Shell
        Outward-oriented, tagged ``top bottom west east south north``.
    """
    z_top = surface.points[:, 2]
    if np.any(z_top < layering.z_ref):
        raise InputError("expected the layering's reference at or below every surface node")
    if layering.z_bottom >= z_top.min():
        raise InputError(f"expected the bottom ({layering.z_bottom:.1f} m) below the topography (min {z_top.min():.1f} m)")
    L = layering.n_layers
    n = len(surface.points)
    cols, levels, tags = shell_faces(surface, L)
    wall_nodes = np.unique(cols[(levels > 0) & (levels < L)]) if L > 1 else np.zeros(0, np.int64)
    rank = np.full(n, -1, np.int64)
    rank[wall_nodes] = np.arange(len(wall_nodes))
    n_wall = len(wall_nodes) * (L - 1)
    ids = np.where(levels == 0, cols, np.where(levels == L, n + n_wall + cols, n + rank[cols] * (L - 1) + levels - 1))
    Z = layering.elevations(z_top[wall_nodes])
    xy = surface.points[:, :2]
    wall_pts = np.column_stack([np.repeat(xy[wall_nodes], L - 1, axis=0), Z[:, 1:L].ravel()])
    bottom_pts = np.column_stack([xy, np.full(n, layering.z_bottom)])
    points = np.vstack([surface.points, wall_pts.reshape(-1, 3), bottom_pts])
    idt = index_dtype(len(points))
    return Shell(points, ids.astype(idt), tags, dict(TAGS), surface, layering, {"n_wall_columns": int(len(wall_nodes))})
