"""The gravity column the FE solution is computed around.

Under gravity the displacement of a block is dominated by the laterally confined column's,
``u_c = (0, 0, w(z))`` with ``w'' = ρ g / M`` (``M = λ + 2μ``): quadratic in depth with a
curvature of ~4e-7 /m, which linear tets interpolate with an error of ``ρ g H² / (8 M)`` per
cell of height H — half a metre in a 3 km cell, and unless the cells are arranged in
translation-invariant columns that error feeds spurious horizontal strains (the topographic
signal is a few MPa against the hundreds of the column). The FE therefore solves for
``u - u_c`` (a shift of the unknown: the continuous problem and its solution are unchanged):

    a(u', v) = l(v) - ∫ σ_c : ε(v),     u = u_c + u',     σ = σ_c + C ε(u'),

with ``σ_c = C ε(u_c)`` integrated exactly (linear in z: one point per P1 tet, the P2 basis'
own rule) and the prescribed displacements shifted by ``u_c``. The discrete solution is the
Galerkin one in ``u_c + V_h``: exact on a flat laterally confined column whatever the mesh,
and on topography the approximation error is that of the topographic part only. In a
solver's terms ``σ_c`` is an initial stress (CalculiX ``*INITIAL CONDITIONS, TYPE=STRESS``)
and ``u'`` the displacement relative to the column.

The column: its top ``z0`` at the area-weighted mean elevation of the ``top`` faces, ``w = 0``
at the block's lowest point, one density and modulus (the mesh's volume-weighted means: exact
for one material, an approximation — still in the space shift — for layered ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GravityColumn:
    """``u_c = (0, 0, w(z))``, ``w(z) = -k ((z0 z - z²/2) - (z0 zb - zb²/2))``.

    z0 : top of the column (m); zb : elevation where w = 0 (m); k : ρ g / M (1/m), 0 without gravity.
    """

    z0: float
    zb: float
    k: float

    def w(self, z: np.ndarray) -> np.ndarray:
        """Vertical displacement (m) at elevations ``z``."""
        z = np.asarray(z, float)
        return -self.k * ((self.z0 * z - 0.5 * z * z) - (self.z0 * self.zb - 0.5 * self.zb * self.zb))

    def dw(self, z: np.ndarray) -> np.ndarray:
        """Vertical strain ``w'(z)`` (1) at elevations ``z``."""
        return -self.k * (self.z0 - np.asarray(z, float))

    def strain(self, x: np.ndarray) -> np.ndarray:
        """Strain tensors (..., 3, 3) at points ``x`` (..., 3)."""
        out = np.zeros((*np.shape(x)[:-1], 3, 3))
        out[..., 2, 2] = self.dw(np.asarray(x)[..., 2])
        return out

    def stress(self, x: np.ndarray, lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """Stress tensors (..., 3, 3) Pa at points ``x`` (..., 3) of Lamé parameters ``lam``,
        ``mu`` (Pa, broadcast against x[..., 0])."""
        e = self.dw(np.asarray(x)[..., 2])
        out = np.zeros((*e.shape, 3, 3))
        out[..., 0, 0] = out[..., 1, 1] = lam * e
        out[..., 2, 2] = (lam + 2 * mu) * e
        return out


def gravity_column(mesh, lam: np.ndarray, mu: np.ndarray, rho: np.ndarray, g: float) -> GravityColumn:
    """The column of ``mesh`` with per-tet Lamé parameters and densities (volume means)."""
    from terramesh.check.geometry import signed_volumes

    vol = signed_volumes(mesh.points, mesh.tets)
    p = mesh.points
    tid = mesh.tag_ids.get("top")
    z0 = float(p[:, 2].max())
    if tid is not None and np.any(mesh.face_tags == tid):
        f = mesh.boundary_faces[mesh.face_tags == tid]
        area = 0.5 * np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1)
        z0 = float(np.sum(area * p[f, 2].mean(axis=1)) / np.sum(area))
    V = float(vol.sum())
    rho_m = float(np.dot(vol, rho)) / V
    M = float(np.dot(vol, lam + 2 * mu)) / V
    return GravityColumn(z0, float(p[:, 2].min()), rho_m * g / M)


def column_load(basis, column: GravityColumn, lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``∫ σ_c : ε(v)`` (N,) for the vector ``basis`` (exact: its quadrature integrates a
    linear stress against the basis' strains), per-tet Lamé parameters ``lam``, ``mu``."""
    import skfem

    from terramesh.fem.assemble import LinearBasis

    if isinstance(basis, LinearBasis):  # P1: σ_c at the centroid (linear), ε(v) constant per tet
        c = basis.mesh.p.T[basis.mesh.t.T].mean(axis=1)
        S = column.stress(c, lam, mu) * basis.dx[:, :, None]  # (ne, 3, 3) x volume
        F = np.einsum("eij,eaj->eai", S, basis.grads)  # (ne, 4 nodes, 3 comps)
        return np.bincount(basis.element_dofs.T.ravel(), weights=F.ravel(), minlength=basis.N)

    @skfem.LinearForm
    def load(v, w):
        e = column.dw(w.x[2])
        div = v.grad[0][0] + v.grad[1][1] + v.grad[2][2]
        return e * (w["lam"] * div + 2 * w["mu"] * v.grad[2][2])

    nq = basis.dx.shape[1]
    return skfem.asm(load, basis, lam=lam[:, None] * np.ones(nq), mu=mu[:, None] * np.ones(nq))
