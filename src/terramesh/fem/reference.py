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


def _region_surfaces(mesh) -> dict:
    """Per material id: (upper faces, lower faces) of its region's boundary, near-vertical ones
    dropped. From the recorded faces (outer faces and the tagged horizons between materials,
    found in their tets by :func:`~terramesh.check.topology.face_owners`: no sort of every tet
    face) when they hold every interface — one material, or ``horizon_*`` tags —, else from
    all tet faces."""
    from terramesh.check.topology import face_owners

    points, tets, mats = mesh.points, mesh.tets, mesh.materials
    several = len(np.unique(mats)) > 1
    if several and not any(v.startswith("horizon_") for v in mesh.tag_names.values()):
        return _region_surfaces_all(points, tets, mats)
    F = mesh.boundary_faces
    t1, _, t2, _ = face_owners(tets, F, second=True)
    m1 = mats[t1]
    m2 = np.where(t2 >= 0, mats[np.maximum(t2, 0)], -1)
    out = {}
    p = points[F]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for m in np.unique(mats).tolist():
        side1, side2 = (m1 == m), (m2 == m)
        one = side1 ^ side2  # on the region's boundary (both sides m: an internal fault face)
        tet = np.where(side1, t1, t2)[one]
        f, nn = F[one], n[one]
        # The apex of the region's tet lies inside: the outward normal points away from it.
        apex = points[tets[tet]].mean(axis=1)
        sgn = -np.sign(np.einsum("ij,ij->i", nn, apex - points[f[:, 0]]))
        nz = sgn * nn[:, 2]
        out[int(m)] = (f[nz > 1e-9], f[nz < -1e-9])
    return out


def _region_surfaces_all(points: np.ndarray, tets: np.ndarray, mats: np.ndarray):
    """As :func:`_region_surfaces`, from every tet face (meshes whose material interfaces are
    not recorded)."""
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
            self.finder = tri.get_trifinder()
            self.interp = mtri.LinearTriInterpolator(tri, points[nodes, 2], trifinder=self.finder)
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
        surfaces = _region_surfaces(mesh)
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
        return self.assemble_tensor(*self.vertical(x), kind, tectonic)

    @staticmethod
    def assemble_tensor(sv: np.ndarray, k0: np.ndarray, kind: str, tectonic: dict | None = None) -> np.ndarray:
        """The state (k, 3, 3) of :meth:`tensor` from σv and K0 already evaluated."""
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


def _cells(lo: float, hi: float, size: float, reach: float, growth: float = 1.25) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres and widths along one axis: cells of ``size`` over [lo, hi], then cells
    growing by ``growth`` outwards on both sides until ``reach`` beyond it."""
    n = max(1, int(np.ceil((hi - lo) / size)))
    edges = list(np.linspace(lo, hi, n + 1))
    w, left, right = (hi - lo) / n, [lo], [hi]
    while left[-1] > lo - reach:
        w *= growth
        left.append(left[-1] - w)
        right.append(right[-1] + w)
    e = np.array(left[:0:-1] + edges + right[1:])
    return 0.5 * (e[1:] + e[:-1]), np.diff(e)


def boussinesq(P, dx, dy, d, nu) -> np.ndarray:
    """Stress (..., 3, 3), tension positive, z up, at depth ``d`` > 0 and horizontal offset
    ``(dx, dy)`` from a vertical point load ``P`` (N, downward positive) on the surface of an
    elastic half-space of Poisson's ratio ``nu`` (Boussinesq 1885; Timoshenko & Goodier,
    *Theory of Elasticity*, §138), from its polar form written stably on the load's axis
    (``(R - z) / r² = 1 / (R + z)``). Broadcasts over the arguments. (The far field sums it
    over its source cells in a compiled loop, :func:`_boussinesq_kernel`, the same formula.)"""
    P, dx, dy, d, nu = np.broadcast_arrays(*(np.asarray(v, float) for v in (P, dx, dy, d, nu)))
    r2 = dx * dx + dy * dy
    R2 = r2 + d * d
    R = np.sqrt(R2)
    R5 = R2 * R2 * R
    c = P / (2 * np.pi)
    k = 1 - 2 * nu
    s_r = c * (k / (R * (R + d)) - 3 * r2 * d / R5)
    s_t = c * k * (d / (R2 * R) - 1 / (R * (R + d)))
    A = s_r - s_t  # -> 0 as r² on the axis
    inv = np.where(r2 > 0, 1.0 / np.where(r2 > 0, r2, 1.0), 0.0)
    Ai = A * inv
    q = 3 * c * d * d / R5
    # tau_rz (depth down) = -3 c r d² / R⁵; with z up the shears on horizontal planes flip sign.
    xx, yy, xy, zz, xz, yz = s_t + Ai * dx * dx, s_t + Ai * dy * dy, Ai * dx * dy, -q * d, q * dx, q * dy
    S = np.empty(P.shape + (3, 3))
    S[..., 0, 0], S[..., 1, 1], S[..., 2, 2] = xx, yy, zz
    S[..., 0, 1] = S[..., 1, 0] = xy
    S[..., 0, 2] = S[..., 2, 0] = xz
    S[..., 1, 2] = S[..., 2, 1] = yz
    return S


class FarField:
    """The half-space far field of a block with topography: the laterally confined state
    under the local surface plus the elastic response of a half-space to the topography
    *relative to the local surface* (Boussinesq point loads, :func:`boussinesq`).

    At a point ``x`` under the local surface ``z_s(x)`` the topography elsewhere is a load
    ``ρ g (z_s(ξ) - z_s(x))`` on the plane ``z = z_s(x)``: its half-space stresses are added
    to the confined state (exact for a flat surface, where they vanish; a uniform load over
    the whole plane gives back exactly the confined increment, so only differences matter and
    no datum is chosen). The load is the DEM continued beyond the block by its edge values
    (clamped) — an infinitely long ridge for a block cut across one — on cells of about
    1/8 of the block's depth over the block, growing by 1.25 outwards to 1,000 km (the
    slowest term of the kernel falls off as 1/r²). This is what lets a block truncated at
    W = D = 15 half-widths behave like Savage's half-space (tests/test_fe_loads.py).
    """

    def __init__(self, mesh, state: ReferenceState, *, reach: float = 1.0e6):
        from terramesh.check.topology import face_owners

        self.state = state
        tid = mesh.tag_ids.get("top")
        if tid is None:
            raise MeshingError("expected a 'top' surface for the far field")
        faces = mesh.boundary_faces[mesh.face_tags == tid]
        self.top = _Graph(mesh.points, faces)
        owner, _ = face_owners(mesh.tets, faces)
        rho_of = dict(zip(state.ids, state.rho, strict=True))
        self.face_rho = np.array([rho_of[int(m)] for m in mesh.materials[owner]])
        lo, hi = mesh.bounds()
        depth = float(np.mean(mesh.points[np.unique(faces), 2]) - lo[2])
        size = max(depth / 8.0, 1e-3 * max(hi[0] - lo[0], hi[1] - lo[1]))
        cx, wx = _cells(float(lo[0]), float(hi[0]), size, reach)
        cy, wy = _cells(float(lo[1]), float(hi[1]), size, reach)
        X, Y = np.meshgrid(cx, cy, indexing="ij")
        self.sx, self.sy = X.ravel(), Y.ravel()
        self.area = np.outer(wx, wy).ravel()
        # Each cell's load is its mean height (5 x 5 samples), not the height at its centre: a
        # ridge narrower than a cell keeps its weight. The DEM is continued by its edge values
        # (samples clamped to the block's plan, just inside it).
        eps = 1e-9 * max(hi[0] - lo[0], hi[1] - lo[1])
        f = (np.arange(5) + 0.5) / 5 - 0.5
        WX, WY = np.meshgrid(wx, wy, indexing="ij")
        qx = (self.sx[:, None, None] + WX.ravel()[:, None, None] * f[None, :, None]) * np.ones((1, 1, 5))
        qy = (self.sy[:, None, None] + WY.ravel()[:, None, None] * f[None, None, :]) * np.ones((1, 5, 1))
        q = np.column_stack([np.clip(qx.ravel(), lo[0] + eps, hi[0] - eps), np.clip(qy.ravel(), lo[1] + eps, hi[1] - eps)])
        z = self.top(q)
        if not np.all(np.isfinite(z)):
            raise MeshingError("expected the top surface to cover the block's plan")
        rho = self._rho(q)
        # The load per cell: g times the mean of rho z and the mean of rho (for the local level).
        self.srz = (rho * z).reshape(len(self.sx), 25).mean(axis=1)
        self.srho = rho.reshape(len(self.sx), 25).mean(axis=1)
        self.g = state.g

    def _rho(self, xy: np.ndarray) -> np.ndarray:
        tri = self.top.finder(xy[:, 0] - self.top.origin[0], xy[:, 1] - self.top.origin[1])
        return np.where(tri >= 0, self.face_rho[np.maximum(tri, 0)], float(np.mean(self.face_rho)))

    def tensor(self, x: np.ndarray, tectonic: dict | None = None) -> np.ndarray:
        """The far-field stress (k, 3, 3) at points ``x`` (k, 3)."""
        x = np.asarray(x, float).reshape(-1, 3)
        sv, k0 = self.state.vertical(x)
        S = self.state.assemble_tensor(sv, k0, "confined", tectonic)
        nu = k0 / (1 + k0)
        zs = self.top(x[:, :2])
        zs = np.where(np.isfinite(zs), zs, x[:, 2])
        zc = self.srz / self.srho  # each cell's (density-weighted) mean height
        B = np.zeros((len(x), 6))
        # Every (point, cell) pair: a compiled loop, ~25x numpy's temporaries.
        _boussinesq(x, zs, nu, self.sx, self.sy, self.srz, self.srho, zc, self.area, self.g, B)
        for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2))):
            S[:, i, j] += B[:, k]
            if i != j:
                S[:, j, i] += B[:, k]
        return S


def _boussinesq(x, zs, nu, sx, sy, srz, srho, zc, area, g, out) -> None:
    """The far field's sum over source cells (``boussinesq`` in src/terramesh/_kernels.c, points
    on every core): the same formula as :func:`boussinesq`, each point's loads at the middle of
    the rock they stand for, summed into ``out`` (k, 6) as xx yy zz xy yz xz."""
    from terramesh import compiled as C

    x = np.ascontiguousarray(x, dtype=np.float64)
    cols = [np.ascontiguousarray(a, dtype=np.float64) for a in (zs, nu)]
    src = [np.ascontiguousarray(a, dtype=np.float64) for a in (sx, sy, srz, srho, zc, area)]
    if not (out.dtype == np.float64 and out.flags.c_contiguous and out.shape == (len(x), 6)):
        raise TypeError(f"_boussinesq: expected out ({len(x)}, 6) C-contiguous float64, found {out.dtype} {out.shape}")
    f = C.fn("boussinesq")
    px, pz, pn, po = C.ptr(x, np.float64), C.ptr(cols[0], np.float64), C.ptr(cols[1], np.float64), C.ptr(out, np.float64)
    ps = [C.ptr(a, np.float64) for a in src]
    C.parallel(lambda a, b: f(px, pz, pn, len(src[0]), *ps, float(g), a, b, po), len(x))
