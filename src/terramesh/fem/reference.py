"""The reference (far-field) stress states: lithostatic and laterally confined.

At a point ``(x, y, z)`` the vertical stress is the weight of the rock above it,
``σv = -g ∫_z^{z_s} ρ dz'`` (tension positive), integrated material by material along the
vertical: each material region is taken as vertically convex (between its upper and lower
boundary surfaces, both graphs over the plan — what terramesh's layered lattices give), so

    σv(x, y, z) = -g Σ_k ρ_k max(0, T_k(x, y) - max(B_k(x, y), z)),

with ``T_k`` / ``B_k`` the piecewise-linear upper / lower boundary of region ``k`` (its outer
faces facing up / down, located in the plan with matplotlib's trapezoid-map finder: exact on
the mesh's own triangles, no resampling). Where a region is absent above a point it adds
nothing. The *lithostatic* state is isotropic, ``σ = σv I``; the *laterally confined* one
(no horizontal strain in a flat layered column) is ``σxx = σyy = K0 σv``, ``σzz = σv`` with
``K0 = ν / (1 - ν)`` of the material at the point — plus a uniform horizontal tectonic stress
when given. These are the tractions of the ``confined`` boundary kind and the states
``reference = "lithostatic" | "confined"`` subtracts from the result.
"""

from __future__ import annotations

import numpy as np

from terramesh.check.topology import TET_FACES
from terramesh.errors import MeshingError


def _region_surfaces(points: np.ndarray, tets: np.ndarray, mats: np.ndarray):
    """Per material id: (upper faces, lower faces) of its region's boundary (faces of one of
    its tets, outward; near-vertical ones dropped)."""
    out = {}
    for m in np.unique(mats).tolist():
        T = tets[mats == m]
        F = T[:, TET_FACES].reshape(-1, 3)
        _, inv, cnt = np.unique(np.sort(F, axis=1), axis=0, return_inverse=True, return_counts=True)
        F = F[cnt[inv.ravel()] == 1]
        p = points[F]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        nz = n[:, 2] / np.linalg.norm(n, axis=1)
        out[int(m)] = (F[nz > 1e-9], F[nz < -1e-9])
    return out


class _Graph:
    """A piecewise-linear surface given by triangles, evaluated over the plan (NaN outside)."""

    def __init__(self, points: np.ndarray, faces: np.ndarray):
        import matplotlib.tri as mtri

        self.empty = len(faces) == 0
        if self.empty:
            return
        nodes, local = np.unique(faces, return_inverse=True)
        xy = points[nodes, :2]
        # Shift to the centroid: the finder's predicates lose digits on UTM-sized coordinates.
        self.origin = xy.mean(axis=0)
        q = xy - self.origin
        try:
            tri = mtri.Triangulation(q[:, 0], q[:, 1], local.reshape(-1, 3).astype(np.int32))
            self.interp = mtri.LinearTriInterpolator(tri, points[nodes, 2])
        except (ValueError, RuntimeError) as exc:  # overlapping projections: not a graph
            raise MeshingError(f"expected material boundaries that are graphs over the plan, found {exc}") from None

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        if self.empty:
            return np.full(len(xy), np.nan)
        q = xy - self.origin
        v = self.interp(q[:, 0], q[:, 1])
        return np.ma.filled(v.astype(np.float64), np.nan)


class ReferenceState:
    """The lithostatic / laterally confined stress of a mesh's materials under gravity ``g``.

    Parameters
    ----------
    mesh : TetMesh
    props : dict
        ``{material id: (density kg/m³, Poisson's ratio)}``.
    g : float
        Gravity (m/s²).
    """

    def __init__(self, mesh, props: dict, g: float):
        self.g = float(g)
        self.ids = sorted(props)
        self.rho = np.array([props[m][0] for m in self.ids])
        nu = np.array([props[m][1] for m in self.ids])
        self.k0 = nu / (1 - nu)
        surfaces = _region_surfaces(mesh.points, mesh.tets, mesh.materials)
        self.top = [_Graph(mesh.points, surfaces[m][0]) for m in self.ids]
        self.bottom = [_Graph(mesh.points, surfaces[m][1]) for m in self.ids]

    def vertical(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(σv (k,) Pa, K0 (k,)) at points ``x`` (k, 3): the overburden and the confined ratio
        of the material the point is in (the region whose span holds it; nearest span if none)."""
        x = np.asarray(x, float).reshape(-1, 3)
        sv = np.zeros(len(x))
        best = np.full(len(x), np.inf)
        k0 = np.full(len(x), self.k0[0])
        for r in range(len(self.ids)):
            T, B = self.top[r](x[:, :2]), self.bottom[r](x[:, :2])
            ok = np.isfinite(T) & np.isfinite(B)
            Tz, Bz = np.where(ok, T, 0.0), np.where(ok, B, 0.0)
            sv -= self.g * self.rho[r] * np.where(ok, np.maximum(0.0, Tz - np.maximum(Bz, x[:, 2])), 0.0)
            # Distance of z outside the region's span (0 inside): the material at the point.
            off = np.where(ok, np.maximum(Bz - x[:, 2], 0.0) + np.maximum(x[:, 2] - Tz, 0.0), np.inf)
            closer = off < best
            best[closer] = off[closer]
            k0[closer] = self.k0[r]
        return sv, k0

    def tensor(self, x: np.ndarray, kind: str, tectonic: dict | None = None) -> np.ndarray:
        """The reference stress (k, 3, 3) at points ``x`` (k, 3): ``kind`` "lithostatic"
        (σv I) or "confined" (K0 σv horizontally, σv vertically), plus the uniform
        horizontal ``tectonic`` stress {sxx, syy, sxy} (Pa) when given."""
        sv, k0 = self.vertical(x)
        S = np.zeros((len(sv), 3, 3))
        h = sv if kind == "lithostatic" else k0 * sv
        S[:, 0, 0] = h
        S[:, 1, 1] = h
        S[:, 2, 2] = sv
        if tectonic:
            S[:, 0, 0] += tectonic.get("sxx", 0.0)
            S[:, 1, 1] += tectonic.get("syy", 0.0)
            S[:, 0, 1] += tectonic.get("sxy", 0.0)
            S[:, 1, 0] += tectonic.get("sxy", 0.0)
        return S
