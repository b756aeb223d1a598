"""The structured top surface: the grid's quads, each split into two triangles.

Node ``c = i * ny + j`` sits at grid node ``(x[i], y[j])`` with elevation ``z[i, j]``; quad
``(i, j)`` has corners ``a = (i, j)``, ``b = (i+1, j)``, ``c = (i+1, j+1)``, ``d = (i, j+1)``,
counter-clockwise seen from above. Its diagonal is chosen by one of three rules:

``alternating``
    ``a–c`` where ``i + j`` is even, ``b–d`` where odd: a symmetric "union jack" pattern with
    no directional bias.
``shorter``
    the diagonal that is shorter in 3-D (ties: ``a–c``), the classic rule that avoids long,
    thin triangles across valleys.
``best_fit``
    the data-dependent rule of Dyn, Levin & Rippa (1990): the diagonal whose two triangles
    have the smaller angle between their normals, i.e. the split that best follows a ridge or
    valley running through the quad (ties: ``a–c``).

Triangles are counter-clockwise seen from above, so their normals point up (outward on top).
"""

from __future__ import annotations

import logging

import numpy as np

from terramesh.errors import InputError
from terramesh.input.grid import Grid
from terramesh.records import index_dtype
from terramesh.surface.record import TAG_TOP, Surface

log = logging.getLogger(__name__)

DIAGONALS = ("alternating", "shorter", "best_fit")


def quad_split(z: np.ndarray, dx: np.ndarray, dy: np.ndarray, rule: str) -> np.ndarray:
    """Which quads take the ``a–c`` diagonal.

    Parameters
    ----------
    z : ndarray, (nx, ny)
    dx : ndarray, (nx - 1,)  — quad widths (m)
    dy : ndarray, (ny - 1,)  — quad heights (m)
    rule : str, one of :data:`DIAGONALS`

    Returns
    -------
    ndarray, (nx - 1, ny - 1) bool — True where the quad is split along ``a–c``.
    """
    za, zb, zc, zd = z[:-1, :-1], z[1:, :-1], z[1:, 1:], z[:-1, 1:]
    nx, ny = za.shape
    if rule == "alternating":
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        return (i + j) % 2 == 0
    DX, DY = np.meshgrid(dx, dy, indexing="ij")
    if rule == "shorter":
        ac = DX**2 + DY**2 + (zc - za) ** 2
        bd = DX**2 + DY**2 + (zd - zb) ** 2
        return ac <= bd
    if rule == "best_fit":
        # Upward normals (unnormalised) of the two triangles of each split, then cos of the
        # angle between them; the larger cosine is the flatter (better fitting) split.
        def cosang(n1, n2):
            return np.sum(n1 * n2, axis=0) / np.sqrt(np.sum(n1 * n1, axis=0) * np.sum(n2 * n2, axis=0))

        one = np.ones_like(za)
        # a-c split: triangles (a, b, c) and (a, c, d); normals from the planes' gradients.
        n_abc = np.stack([-(zb - za) / DX, -(zc - zb) / DY, one])
        n_acd = np.stack([-(zc - zd) / DX, -(zd - za) / DY, one])
        # b-d split: triangles (a, b, d) and (b, c, d).
        n_abd = np.stack([-(zb - za) / DX, -(zd - za) / DY, one])
        n_bcd = np.stack([-(zc - zd) / DX, -(zc - zb) / DY, one])
        return cosang(n_abc, n_acd) >= cosang(n_abd, n_bcd)
    raise InputError(f"expected a diagonal rule in {DIAGONALS}, found {rule!r}")


def triangulate_surface(grid: Grid, *, diagonal: str = "alternating") -> Surface:
    """Mesh the grid with structured quads, each split into two triangles.

    Parameters
    ----------
    grid : Grid
    diagonal : str
        Diagonal rule, one of :data:`DIAGONALS` (see the module docstring).

    Returns
    -------
    Surface
        ``nx * ny`` nodes (node ``i * ny + j`` = grid node ``(i, j)``, exactly), and
        ``2 (nx - 1)(ny - 1)`` triangles tagged ``top``.
    """
    nx, ny = grid.shape
    idt = index_dtype(nx * ny)
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel(), grid.z.ravel()])
    ac = quad_split(grid.z, np.diff(grid.x), np.diff(grid.y), diagonal).ravel()
    i, j = np.meshgrid(np.arange(nx - 1, dtype=idt), np.arange(ny - 1, dtype=idt), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1
    # Two triangles per quad, kept next to each other; both counter-clockwise from above.
    t1 = np.where(ac[:, None], np.column_stack([a, b, c]), np.column_stack([a, b, d]))
    t2 = np.where(ac[:, None], np.column_stack([a, c, d]), np.column_stack([b, c, d]))
    tris = np.stack([t1, t2], axis=1).reshape(-1, 3).astype(idt)
    return Surface(points, tris, np.full(len(tris), TAG_TOP, dtype=np.int32), (nx, ny), {"diagonal": diagonal}, crs=grid.crs)
