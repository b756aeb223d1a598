"""Static linear elasticity under gravity on a terramesh mesh (P1 or P2 tets).

The weak form is assembled with scikit-fem, material by material (Lamé parameters are
constant per material); Dirichlet conditions are enforced symmetrically in place (rows and
columns of constrained DOFs replaced by the identity) so the matrix keeps its 3 x 3 nodal
blocks, and the system is solved by conjugate gradients preconditioned with pyamg smoothed
aggregation built on the six rigid-body modes. Only tiny systems are solved directly.
"""

from __future__ import annotations

import logging
import resource
import time
from dataclasses import dataclass, field

import numpy as np

from terramesh.check.geometry import signed_volumes
from terramesh.check.topology import face_owners, row_view
from terramesh.errors import InputError, MeshingError
from terramesh.fem.config import FeConfig
from terramesh.records import TetMesh

log = logging.getLogger(__name__)

#: Systems up to this many DOFs are solved by a sparse direct factorisation.
DIRECT_MAX_DOFS = 3000
#: Prolongation smoother of the AMG hierarchy (see bench/README.md for the choice).
SA_SMOOTH = ("jacobi", {"omega": 4.0 / 3.0})


@dataclass(frozen=True)
class FeResult:
    """Solution of :func:`solve`.

    displacement : (n_points, 3) float64, m, at the mesh nodes
    stress, strain : (n_tets, 3, 3) float64, Pa and 1, mean over each tet (tension positive)
    principal : (n_tets, 3) principal stresses ascending (most compressive first), Pa
    top_faces : (n_top,) indices into ``mesh.boundary_faces`` of the ``top`` faces
    surface_stress : (n_top, 2) in-plane principal stresses on those faces (ascending), Pa
    summary : dict, the JSON summary (see :func:`summarise`)
    """

    mesh: TetMesh
    config: FeConfig
    displacement: np.ndarray
    stress: np.ndarray
    strain: np.ndarray
    principal: np.ndarray
    top_faces: np.ndarray
    surface_stress: np.ndarray
    summary: dict
    # The discrete solution itself, for probing (scikit-fem basis and DOF vector; Lamé per tet).
    basis: object = field(repr=False, default=None)
    u: np.ndarray = field(repr=False, default=None)
    lame: tuple = field(repr=False, default=None)


def _skfem():
    import skfem  # a core dependency, imported late to keep `import terramesh` light

    return skfem


def lame(young: float, poisson: float) -> tuple[float, float]:
    """Lamé parameters (lambda, mu) in Pa from Young's modulus (Pa) and Poisson's ratio."""
    lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = young / (2 * (1 + poisson))
    return lam, mu


class _KeyIndex:
    """Find the entity numbers of node tuples (any order) among a mesh's entities (rows of
    node ids) by sorted keys: sorted ids packed into one int64 when ``n_nodes`` allows,
    compared as bytes otherwise; the entities are sorted once."""

    what = "entity"

    def __init__(self, rows: np.ndarray, n_nodes: int):
        self.n = int(n_nodes)
        self.width = rows.shape[1]
        keys = self._keys(rows)
        self.order = np.argsort(keys, kind="stable")
        self.sorted = keys[self.order]

    def _keys(self, rows):
        t = np.sort(np.asarray(rows, np.int64), axis=1)
        if self.n ** self.width < (1 << 63):
            k = t[:, 0]
            for c in range(1, self.width):
                k = k * self.n + t[:, c]
            return k
        return row_view(t)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        k = self._keys(rows)
        pos = np.minimum(np.searchsorted(self.sorted, k), len(self.sorted) - 1)
        found = self.sorted[pos] == k
        if not np.all(found):
            raise MeshingError(f"expected every tagged {self.what} to be one of the mesh, found {int((~found).sum())} "
                               "that are not")
        return self.order[pos]


class FacetIndex(_KeyIndex):
    """scikit-fem facet numbers of triangles (any orientation)."""

    what = "face"

    def __init__(self, fe_mesh):
        super().__init__(fe_mesh.facets.T, fe_mesh.p.shape[1])


def _material_params(mesh: TetMesh, config: FeConfig):
    """Per material id: (name, density, lam, mu)."""
    present = {mesh.material_names.get(int(m), str(m)) for m in np.unique(mesh.materials).tolist()}
    unknown = sorted(set(config.materials) - present)
    if unknown:
        raise InputError(f"expected material settings for the mesh's materials {sorted(present)}, found unknown {unknown}")
    out = {}
    for mid in np.unique(mesh.materials).tolist():
        name = mesh.material_names.get(int(mid), str(mid))
        rho, young, nu = config.material(name)
        out[int(mid)] = (name, rho, *lame(young, nu))
    return out


def _face_dofs(basis, edges, faces: np.ndarray, comps) -> np.ndarray:
    """DOFs of components ``comps`` on the triangles ``faces``: their vertices' and, for P2,
    their edges' (the DOFs scikit-fem's ``get_dofs(facets=...)`` returns, found by key)."""
    nodes = np.unique(faces)
    out = [basis.nodal_dofs[comps][:, nodes].ravel()]
    if basis.edge_dofs.size:
        pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        out.append(basis.edge_dofs[comps][:, np.unique(edges(pairs))].ravel())
    return np.concatenate(out)


class _EdgeIndex(_KeyIndex):
    """scikit-fem edge numbers of node pairs (any order)."""

    what = "edge"

    def __init__(self, fe_mesh):
        super().__init__(fe_mesh.edges.T, fe_mesh.p.shape[1])


def _constrained_dofs(basis, edges, mesh: TetMesh, config: FeConfig, pins) -> np.ndarray:
    """DOFs held at zero by the boundary conditions of ``config`` (and ``pins``)."""
    names = {v: k for k, v in mesh.tag_names.items()}
    fixed = []
    for tag, kind in config.boundary_for(mesh.tag_names.values()).items():
        if kind == "free" or not isinstance(kind, str):
            continue
        faces = mesh.boundary_faces[mesh.face_tags == names[tag]]
        if len(faces) == 0:
            continue
        comps = [0, 1, 2] if kind == "fixed" else [roller_axis(mesh.points, faces, tag)]
        fixed.append(_face_dofs(basis, edges, faces, comps))
    for node, comps in (pins or {}).items():
        for c in comps:
            fixed.append(np.array([basis.nodal_dofs[c, node]]))
    return np.unique(np.concatenate(fixed)) if fixed else np.zeros(0, np.int64)


def roller_axis(points: np.ndarray, faces: np.ndarray, tag: str) -> int:
    """The coordinate axis (0, 1, 2) normal to all of ``faces``, for a roller condition
    (zero normal displacement). terramesh's walls and bottom are axis-aligned; any other
    surface would need a rotated constraint, which is refused rather than approximated."""
    p = points
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    axis = int(np.argmax(np.abs(n).sum(axis=0)))
    worst = float(np.abs(n[:, axis]).min())
    if worst < 1 - 1e-9:
        raise InputError(f"expected the '{tag}' faces to be perpendicular to a coordinate axis for a roller, "
                         f"found normals off by up to {np.degrees(np.arccos(min(worst, 1.0))):.3f}°")
    return axis


def _rigid_modes(doflocs: np.ndarray) -> np.ndarray:
    """The six rigid-body modes at interleaved DOFs (x, y, z per location), (N, 6)."""
    x = doflocs[:, 0::3] - doflocs[:, 0::3].mean(axis=1, keepdims=True)
    n = x.shape[1]
    B = np.zeros((3 * n, 6))
    for c in range(3):
        B[c::3, c] = 1.0
    X, Y, Z = x
    B[0::3, 3], B[1::3, 3] = -Y, X  # about z
    B[1::3, 4], B[2::3, 4] = -Z, Y  # about x
    B[2::3, 5], B[0::3, 5] = -X, Z  # about y
    return B


def _peak_rss() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def solve(mesh: TetMesh, config: FeConfig | None = None, *, tractions: dict | None = None, pins: dict | None = None,
          progress=None) -> FeResult:
    """Solve static linear elasticity under gravity on ``mesh``.

    Parameters
    ----------
    mesh : TetMesh
        Coordinates in metres, z up; tags name the boundary conditions.
    config : FeConfig, optional
        Degree, materials, boundary condition per tag, solver tolerance.
    tractions : dict, optional
        ``{tag: t}`` surface tractions (Pa) on tagged faces, ``t`` a 3-vector or a callable
        ``t(x, n) -> (3, ...)`` of the points ``x`` (3, ...) and outward normals ``n``.
    pins : dict, optional
        ``{node: components}`` extra zero-displacement components (0 = x, 1 = y, 2 = z),
        e.g. to remove rigid-body motion in a pure traction problem.
    progress : callable(stage: str, info: dict), optional
        Called as ``assemble`` / ``precondition`` / ``solve`` start, and every iteration.
    """
    config = config or FeConfig()
    skfem = _skfem()
    import pyamg
    import scipy.sparse as sp
    from skfem.helpers import dot

    report = progress or (lambda stage, info: None)
    times = {}
    t0 = time.perf_counter()
    report("assemble", {})
    fe_mesh = skfem.MeshTet(np.ascontiguousarray(mesh.points.T, dtype=np.float64),
                            np.ascontiguousarray(mesh.tets.T, dtype=np.int64))
    scalar = skfem.ElementTetP1() if config.degree == 1 else skfem.ElementTetP2()
    elem = skfem.ElementVector(scalar)
    # Quadrature exact for each form on straight tets: gradients are of degree p - 1.
    k_order, f_order = 2 * (config.degree - 1), config.degree
    basis = skfem.Basis(fe_mesh, elem, intorder=max(k_order, 1))
    N = basis.N
    params = _material_params(mesh, config)
    lam_t = np.empty(mesh.n_tets)
    mu_t = np.empty(mesh.n_tets)
    rho_t = np.empty(mesh.n_tets)
    for mid, (name, rho, lam, mu) in params.items():
        idx = mesh.materials == mid
        lam_t[idx], mu_t[idx], rho_t[idx] = lam, mu, rho
    K = stiffness_matrix(fe_mesh, scalar, basis, lam_t, mu_t, k_order)
    g = config.gravity

    @skfem.LinearForm
    def weight(v, w):
        return -g * w["rho"] * v[2]

    fbasis = basis if max(k_order, 1) == f_order else skfem.Basis(fe_mesh, elem, intorder=f_order)
    f = skfem.asm(weight, fbasis, rho=rho_t[:, None] * np.ones(fbasis.dx.shape[1]))  # density per tet
    names = {v: k for k, v in mesh.tag_names.items()}
    facets = FacetIndex(fe_mesh) if tractions else None
    for tag, t in (tractions or {}).items():
        if tag not in names:
            raise InputError(f"expected a traction on one of the tags {sorted(names)}, found '{tag}'")
        faces = mesh.boundary_faces[mesh.face_tags == names[tag]]
        # Tractions may be any smooth function: quadrature beyond the basis' own degree.
        fb = skfem.FacetBasis(fe_mesh, elem, facets=facets(faces), intorder=2 * config.degree + 2)

        @skfem.LinearForm
        def load(v, w, t=t):
            tv = t(np.asarray(w.x), np.asarray(w.n)) if callable(t) else np.asarray(t, float)[:, None, None]
            return dot(tv, v)

        f += skfem.asm(load, fb)
    D = _constrained_dofs(basis, _EdgeIndex(fe_mesh) if config.degree == 2 else None, mesh, config, pins)
    if len(D) == 0:
        raise InputError("expected boundary conditions that hold the block (e.g. bottom = 'fixed'), found none")
    # Symmetric in-place Dirichlet: zero rows and columns of D, 1 on their diagonal.
    keep = np.ones(N)
    keep[D] = 0.0
    S = sp.diags(keep)
    A = (S @ K @ S + sp.diags(1.0 - keep)).tocsr()
    b = f * keep
    times["assemble"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    residuals = []
    if N <= DIRECT_MAX_DOFS:
        from scipy.sparse.linalg import splu

        x = splu(A.tocsc()).solve(b)
        iterations = 0
        times["precondition"] = 0.0
    else:
        report("precondition", {"dofs": N})
        B = _rigid_modes(basis.doflocs)
        B[D] = 0.0
        ml = pyamg.smoothed_aggregation_solver(A.tobsr(blocksize=(3, 3)), B=B, max_coarse=500,
                                               strength=("symmetric", {"theta": 0.0}),
                                               smooth=SA_SMOOTH)
        times["precondition"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        report("solve", {"dofs": N, "levels": len(ml.levels)})
        it = [0]
        bnorm = float(np.linalg.norm(b)) or 1.0

        def cb(xk):
            it[0] += 1
            if residuals:
                report("iteration", {"iteration": it[0], "residual": residuals[-1] / bnorm})

        x, info = pyamg.krylov.cg(A, b, tol=config.tol, maxiter=config.maxiter, M=ml.aspreconditioner(cycle="V"),
                                  callback=cb, residuals=residuals)
        iterations = it[0]
        if info != 0:
            raise MeshingError(f"expected CG to reach a relative residual of {config.tol:g} in {config.maxiter} "
                               f"iterations, found {residuals[-1] / bnorm:.3e}")
    x[D] = 0.0
    times["solve"] = time.perf_counter() - t1
    rel = float(np.linalg.norm(A @ x - b) / (np.linalg.norm(b) or 1.0))
    t2 = time.perf_counter()
    disp = x[basis.nodal_dofs.T]  # (n_points, 3): vertex DOFs
    stress, strain = _cell_stress(basis, x, lam_t, mu_t)
    principal = np.linalg.eigvalsh(stress)
    top_faces, surf = _surface_stress(mesh, stress)
    times["postprocess"] = time.perf_counter() - t2
    res = FeResult(mesh, config, disp, stress, strain, principal, top_faces, surf, {}, basis, x, (lam_t, mu_t))
    summary = summarise(res, times=times, iterations=iterations, residual=rel, dofs=N, constrained=len(D))
    object.__setattr__(res, "summary", summary)
    log.info("fe: %d DOFs, %d iterations, residual %.2e", N, iterations, rel)
    return res


def stiffness_matrix(fe_mesh, scalar, vbasis, lam_t: np.ndarray, mu_t: np.ndarray, intorder: int, chunk: int = 1 << 16):
    """Global stiffness matrix of isotropic linear elasticity, (N, N) CSR.

    The same weak form as ``skfem.models.elasticity.linear_elasticity`` (checked against it
    in the tests) with Lamé parameters per tet, evaluated from scikit-fem's scalar basis
    (shape-function gradients, quadrature weights, DOF maps) with one ``einsum`` per block
    of tets rather than scikit-fem's generic kernel, which evaluates the 3 x 3 symmetric
    gradients of every pair of the (3 n)² vector basis functions separately — 6–10x slower
    here and the bulk of the solve time (bench/README.md). Local vector DOF 3 a + i is
    component i of scalar function a, as scikit-fem's ElementVector numbers them.
    """
    import scipy.sparse as sp
    import skfem

    sb = skfem.Basis(fe_mesh, scalar, intorder=intorder)
    nl = len(sb.basis)
    G = np.stack([np.asarray(sb.basis[a][0].grad) for a in range(nl)])  # (nl, 3, ne, nq)
    dx = np.asarray(sb.dx)  # (ne, nq)
    edofs = vbasis.element_dofs  # (3 nl, ne)
    N = vbasis.N
    parts = []
    eye = np.eye(3)
    itype = np.int32 if N < np.iinfo(np.int32).max else np.int64
    for lo in range(0, fe_mesh.t.shape[1], chunk):
        hi = min(lo + chunk, fe_mesh.t.shape[1])
        ne = hi - lo
        # W[e, (a, i), (b, j)] = sum_q dx g_ai g_bj, a batched matrix product; then
        # K = lam W + mu W with i <-> j swapped + mu delta_ij sum_k W[(a, k), (b, k)].
        g = G[:, :, lo:hi].transpose(2, 3, 0, 1).reshape(ne, -1, 3 * nl)  # (ne, nq, 3 nl)
        W = np.zeros((ne, 3 * nl, 3 * nl))
        for q in range(g.shape[1]):  # 1 (P1) or 4 (P2) points: outer products, broadcast
            W += (g[:, q, :, None] * dx[lo:hi, q, None, None]) * g[:, q, None, :]
        W = W.reshape(ne, nl, 3, nl, 3)
        tr = np.einsum("eakbk->eab", W)
        Ke = lam_t[lo:hi, None, None, None, None] * W
        Ke += mu_t[lo:hi, None, None, None, None] * (W.transpose(0, 1, 4, 3, 2)
                                                    + tr[:, :, None, :, None] * eye[None, None, :, None, :])
        Ke = Ke.reshape(ne, 3 * nl, 3 * nl)
        d = edofs[:, lo:hi].T.astype(itype)  # (ne, 3 nl)
        rows = np.broadcast_to(d[:, :, None], Ke.shape).ravel()
        cols = np.broadcast_to(d[:, None, :], Ke.shape).ravel()
        parts.append(sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(N, N)))
    while len(parts) > 1:  # pairwise sums: O(nnz log k) rather than O(nnz k)
        parts = [parts[i] + parts[i + 1] if i + 1 < len(parts) else parts[i] for i in range(0, len(parts), 2)]
    K = parts[0]
    return K


def _cell_stress(basis, x, lam_t, mu_t):
    """Mean strain and stress over each tet, (n_tets, 3, 3) each."""
    grad = np.asarray(basis.interpolate(x).grad)  # (3, 3, n_tets, n_qp): du_i / dx_j
    w = np.asarray(basis.dx)  # (n_tets, n_qp) quadrature weights x |J|
    gm = np.einsum("ijeq,eq->eij", grad, w) / w.sum(axis=1)[:, None, None]
    eps = 0.5 * (gm + gm.transpose(0, 2, 1))
    tr = np.trace(eps, axis1=1, axis2=2)
    sig = 2 * mu_t[:, None, None] * eps + (lam_t * tr)[:, None, None] * np.eye(3)
    return sig, eps


def _surface_stress(mesh: TetMesh, stress: np.ndarray):
    """In-plane principal stresses on each ``top`` face, from the tet under it."""
    tid = {v: k for k, v in mesh.tag_names.items()}.get("top")
    if tid is None:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    sel = np.flatnonzero(mesh.face_tags == tid)
    faces = mesh.boundary_faces[sel]
    owner, _ = face_owners(mesh.tets, faces)
    p = mesh.points
    t1 = p[faces[:, 1]] - p[faces[:, 0]]
    n = np.cross(t1, p[faces[:, 2]] - p[faces[:, 0]])
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n / np.linalg.norm(n, axis=1, keepdims=True), t1)
    B = np.stack([t1, t2], axis=2)  # (k, 3, 2): an orthonormal basis of each face's plane
    return sel, np.linalg.eigvalsh(B.transpose(0, 2, 1) @ stress[owner] @ B)  # the 2 x 2 in-plane stress


def recovered_stress(res: FeResult) -> np.ndarray:
    """Nodal stress (n_points, 3, 3) by superconvergent patch recovery (Zienkiewicz–Zhu):
    at each node, the linear field fitted by least squares to the tet-mean stresses at the
    centroids of the tets around it, evaluated at the node.

    Exact for a linear stress field whatever the patch (a plain volume-weighted mean is
    not: under a graded lattice's transition, where tets below a node are much larger than
    above, it is biased by the patch's lopsided centroid). Nodes whose patch centroids are
    (nearly) coplanar fall back to the volume-weighted mean.
    """
    m = res.mesh
    n = m.n_points
    c = m.points[m.tets].mean(axis=1)  # (nt, 3) centroids
    vol = signed_volumes(m.points, m.tets)
    S = res.stress.reshape(-1, 9)
    # Patch scale per node (the largest tet edge around it would do; the RMS distance to
    # the centroids is cheaper) keeps the normal equations well conditioned in metres.
    nodes = m.tets.T.ravel()
    d2 = np.bincount(nodes, weights=((np.tile(c, (4, 1)) - m.points[nodes]) ** 2).sum(axis=1), minlength=n)
    cnt = np.bincount(nodes, minlength=n)
    scale = np.sqrt(d2 / np.maximum(cnt, 1)) + 1e-300
    node = m.tets.T.ravel()  # vertex k of every tet, k-major: (4 nt,)
    q = np.empty((len(node), 4))
    q[:, 0] = 1.0
    q[:, 1:] = (np.tile(c, (4, 1)) - m.points[node]) / scale[node][:, None]
    S4 = np.tile(S, (4, 1))
    v4 = np.tile(vol, 4)

    def acc(weights):  # sum of ``weights`` over the tets around each node (bincount, not add.at)
        return np.bincount(node, weights=weights, minlength=n)

    M = np.empty((n, 4, 4))
    for i in range(4):
        for j in range(i, 4):
            M[:, i, j] = M[:, j, i] = acc(q[:, i] * q[:, j])
    R = np.stack([np.stack([acc(q[:, i] * S4[:, k]) for k in range(9)], axis=1) for i in range(4)], axis=1)
    mean = np.stack([acc(S4[:, k] * v4) for k in range(9)], axis=1)
    wsum = acc(v4)
    out = mean / wsum[:, None]
    # Well-posed fits only: reciprocal condition number of the normal equations.
    ok = np.zeros(n, bool)
    sv = np.linalg.svd(M, compute_uv=False)
    ok = sv[:, -1] > 1e-8 * sv[:, 0]
    out[ok] = np.linalg.solve(M[ok], R[ok])[:, 0, :]
    return out.reshape(n, 3, 3)


def probe_stress(res: FeResult, points: np.ndarray, *, recovered: bool = True) -> np.ndarray:
    """Stress (k, 3, 3) at ``points`` (k, 3): linear interpolation of the recovered nodal
    stress in the tet holding each point (default), or the FE stress itself there."""
    skfem = _skfem()
    fe_mesh = res.basis.mesh
    pts = np.atleast_2d(np.asarray(points, float))
    elems = fe_mesh.element_finder()(*pts.T)
    if recovered:
        nodal = recovered_stress(res)
        X = fe_mesh.mapping().invF(pts.T[:, :, None], tind=elems)[:, :, 0]  # (3, k) reference coords
        lam = np.vstack([1 - X.sum(axis=0), X])  # P1 reference basis: 1 - x - y - z, x, y, z
        t = res.mesh.tets[elems]
        return np.einsum("ck,kcij->kij", lam, nodal[t])
    out = np.empty((len(pts), 3, 3))
    lam_t, mu_t = res.lame
    for k, (p, e) in enumerate(zip(pts, elems)):  # a loop over a few probe points
        X = fe_mesh.mapping().invF(p[:, None, None], tind=np.array([e]))[:, 0, :]
        sub = skfem.Basis(fe_mesh, res.basis.elem, elements=np.array([e]), quadrature=(X, np.ones(1)))
        gm = np.asarray(sub.interpolate(res.u).grad)[:, :, 0, 0]
        eps = 0.5 * (gm + gm.T)
        out[k] = 2 * mu_t[e] * eps + lam_t[e] * np.trace(eps) * np.eye(3)
    return out


def summarise(res: FeResult, *, times: dict, iterations: int, residual: float, dofs: int, constrained: int) -> dict:
    """The JSON summary: settlement, σzz against the lithostatic value at the probe depths
    under the block's centre, solver figures, times and peak memory."""
    m = res.mesh
    lo, hi = m.bounds()
    uz = res.displacement[:, 2]
    i_max = int(np.argmin(uz))
    centre = 0.5 * (lo[:2] + hi[:2])
    # Surface elevation at the centre: the top node nearest to it.
    tid = {v: k for k, v in m.tag_names.items()}.get("top")
    top_nodes = np.unique(m.boundary_faces[m.face_tags == tid]) if tid is not None else np.arange(m.n_points)
    c = top_nodes[np.argmin(np.hypot(*(m.points[top_nodes, :2] - centre).T))]
    z_top = float(m.points[c, 2])
    thickness = z_top - float(lo[2])
    depths = res.config.depths or tuple(f * thickness for f in (0.25, 0.5, 0.75))
    probes = []
    rho_mean = res.config.material(m.material_names.get(int(m.materials[0]), "rock"))[0]
    good = [d for d in depths if 0 < d < thickness]
    if good:
        pts = np.column_stack([np.full(len(good), m.points[c, 0]), np.full(len(good), m.points[c, 1]),
                               z_top - np.asarray(good)])
        try:
            s = probe_stress(res, pts)
            for d, sk in zip(good, s):
                probes.append({"depth_m": float(d), "x": float(pts[0, 0]), "y": float(pts[0, 1]),
                               "sigma_zz_Pa": float(sk[2, 2]), "lithostatic_Pa": float(-rho_mean * res.config.gravity * d)})
        except ValueError:  # a probe outside the mesh (scikit-fem's finder raises)
            pass
    return {
        "dofs": int(dofs), "constrained_dofs": int(constrained), "degree": res.config.degree,
        "n_points": m.n_points, "n_tets": m.n_tets,
        "max_settlement_m": float(-uz[i_max]), "max_settlement_at": m.points[i_max].tolist(),
        "sigma_zz_probes": probes,
        "surface_stress_min_Pa": float(res.surface_stress.min()) if len(res.surface_stress) else None,
        "surface_stress_max_Pa": float(res.surface_stress.max()) if len(res.surface_stress) else None,
        "iterations": int(iterations), "relative_residual": residual, "tolerance": res.config.tol,
        "seconds": {k: round(v, 4) for k, v in times.items()}, "peak_rss_bytes": _peak_rss(),
        "boundary": res.config.boundary_for(m.tag_names.values()),
        "materials": {name: dict(zip(("density", "young", "poisson"), res.config.material(name)))
                      for name in sorted({m.material_names.get(int(i), str(i)) for i in np.unique(m.materials).tolist()})},
    }
