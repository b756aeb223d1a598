"""Assembly of static linear elasticity under gravity: materials, stiffness, loads and the
DOFs the boundary conditions hold (scikit-fem supplies mesh, bases, quadrature, DOF maps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terramesh.check.topology import row_view, triangle_edges
from terramesh.errors import InputError, MeshingError
from terramesh.fem.config import FeConfig
from terramesh.records import TetMesh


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
        if self.n**self.width < (1 << 63):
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
            raise MeshingError(f"expected every tagged {self.what} to be one of the mesh, found {int((~found).sum())} that are not")
        return self.order[pos]


class FacetIndex(_KeyIndex):
    """scikit-fem facet numbers of triangles (any orientation)."""

    what = "face"

    def __init__(self, fe_mesh):
        super().__init__(fe_mesh.facets.T, fe_mesh.p.shape[1])


def material_params(mesh: TetMesh, config: FeConfig):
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


@dataclass(frozen=True)
class System:
    """The assembled linear system before boundary conditions.

    K : (N, N) CSR stiffness matrix; f : (N,) load vector (N); basis : scikit-fem vector
    basis (DOF maps, locations); lam, mu : (n_tets,) Lamé parameters (Pa); edges : the P2
    edge index (None for P1).
    """

    K: object
    f: np.ndarray
    basis: object
    lam: np.ndarray
    mu: np.ndarray
    edges: object = None


def assemble(mesh: TetMesh, config: FeConfig, tractions: dict | None = None) -> System:
    """Stiffness matrix and load vector (gravity along -z, plus ``tractions``) of ``mesh``."""
    skfem = _skfem()
    from skfem.helpers import dot

    fe_mesh = skfem.MeshTet(np.ascontiguousarray(mesh.points.T, dtype=np.float64), np.ascontiguousarray(mesh.tets.T, dtype=np.int64))
    scalar = skfem.ElementTetP1() if config.degree == 1 else skfem.ElementTetP2()
    elem = skfem.ElementVector(scalar)
    # Quadrature exact for each form on straight tets: gradients are of degree p - 1.
    k_order, f_order = 2 * (config.degree - 1), config.degree
    basis = skfem.Basis(fe_mesh, elem, intorder=max(k_order, 1))
    lam_t = np.empty(mesh.n_tets)
    mu_t = np.empty(mesh.n_tets)
    rho_t = np.empty(mesh.n_tets)
    for mid, (_name, rho, lam, mu) in material_params(mesh, config).items():
        idx = mesh.materials == mid
        lam_t[idx], mu_t[idx], rho_t[idx] = lam, mu, rho
    K = stiffness_matrix(fe_mesh, scalar, basis, lam_t, mu_t, k_order)
    g = config.gravity

    @skfem.LinearForm
    def weight(v, w):
        return -g * w["rho"] * v[2]

    fbasis = basis if max(k_order, 1) == f_order else skfem.Basis(fe_mesh, elem, intorder=f_order)
    f = skfem.asm(weight, fbasis, rho=rho_t[:, None] * np.ones(fbasis.dx.shape[1]))  # density per tet
    names = mesh.tag_ids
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
    return System(K, f, basis, lam_t, mu_t, _EdgeIndex(fe_mesh) if config.degree == 2 else None)


def constrain(system: System, held: np.ndarray):
    """Symmetric in-place Dirichlet conditions: rows and columns of the ``held`` DOFs
    replaced by the identity (so the matrix keeps its 3 x 3 nodal blocks). Returns (A, b)."""
    import scipy.sparse as sp

    keep = np.ones(system.basis.N)
    keep[held] = 0.0
    S = sp.diags(keep)
    A = (S @ system.K @ S + sp.diags(1.0 - keep)).tocsr()
    return A, system.f * keep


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
        Ke += mu_t[lo:hi, None, None, None, None] * (W.transpose(0, 1, 4, 3, 2) + tr[:, :, None, :, None] * eye[None, None, :, None, :])
        Ke = Ke.reshape(ne, 3 * nl, 3 * nl)
        d = edofs[:, lo:hi].T.astype(itype)  # (ne, 3 nl)
        rows = np.broadcast_to(d[:, :, None], Ke.shape).ravel()
        cols = np.broadcast_to(d[:, None, :], Ke.shape).ravel()
        parts.append(sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(N, N)))
    while len(parts) > 1:  # pairwise sums: O(nnz log k) rather than O(nnz k)
        parts = [parts[i] + parts[i + 1] if i + 1 < len(parts) else parts[i] for i in range(0, len(parts), 2)]
    return parts[0]


def _face_dofs(basis, edges, faces: np.ndarray, comps) -> np.ndarray:
    """DOFs of components ``comps`` on the triangles ``faces``: their vertices' and, for P2,
    their edges' (the DOFs scikit-fem's ``get_dofs(facets=...)`` returns, found by key)."""
    nodes = np.unique(faces)
    out = [basis.nodal_dofs[comps][:, nodes].ravel()]
    if basis.edge_dofs.size:
        pairs = triangle_edges(faces)
        out.append(basis.edge_dofs[comps][:, np.unique(edges(pairs))].ravel())
    return np.concatenate(out)


class _EdgeIndex(_KeyIndex):
    """scikit-fem edge numbers of node pairs (any order)."""

    what = "edge"

    def __init__(self, fe_mesh):
        super().__init__(fe_mesh.edges.T, fe_mesh.p.shape[1])


def constrained_dofs(basis, edges, mesh: TetMesh, config: FeConfig, pins) -> np.ndarray:
    """DOFs held at zero by the boundary conditions of ``config`` (and ``pins``)."""
    names = mesh.tag_ids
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
        raise InputError(
            f"expected the '{tag}' faces to be perpendicular to a coordinate axis for a roller, "
            f"found normals off by up to {np.degrees(np.arccos(min(worst, 1.0))):.3f}°"
        )
    return axis
