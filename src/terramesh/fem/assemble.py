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


def material_arrays(mesh: TetMesh, config: FeConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tet: Lamé lambda and mu (Pa) and density (kg/m³), (n_tets,) each."""
    lam_t, mu_t, rho_t = (np.empty(mesh.n_tets) for _ in range(3))
    for mid, (_name, rho, lam, mu) in material_params(mesh, config).items():
        idx = mesh.materials == mid
        lam_t[idx], mu_t[idx], rho_t[idx] = lam, mu, rho
    return lam_t, mu_t, rho_t


@dataclass(frozen=True)
class System:
    """The assembled linear system before boundary conditions.

    K : (N, N) CSR stiffness matrix; f : (N,) load vector (N); basis : scikit-fem vector
    basis (DOF maps, locations); lam, mu : (n_tets,) Lamé parameters (Pa); rho : (n_tets,)
    densities (kg/m³); edges : the P2 edge index (None for P1).
    """

    K: object
    f: np.ndarray
    basis: object
    lam: np.ndarray
    mu: np.ndarray
    rho: np.ndarray
    edges: object = None


class LinearBasis:
    """What the solver uses of scikit-fem's P1 vector basis, without its per-element tables of
    every basis function's values and gradients (12 functions x 12 numbers: 1.4 kB per tet,
    the largest array of a P1 solve). DOF ``3 n + i`` is component i at node n, as
    scikit-fem's ``ElementVector(ElementTetP1())`` numbers them (a test checks).

    mesh : the scikit-fem ``MeshTet``; elem : the vector element (for facet and sub-bases);
    grads : (n_tets, 4, 3) gradients of the barycentric coordinates (1/m); dx : (n_tets, 1)
    volumes (m³, the one-point rule's weights).
    """

    def __init__(self, fe_mesh, elem):
        self.mesh, self.elem = fe_mesh, elem
        P = fe_mesh.p.T[fe_mesh.t.T]  # (ne, 4, 3)
        J = (P[:, 1:] - P[:, :1]).transpose(0, 2, 1)  # columns x_a - x_0
        inv = np.linalg.inv(J)  # rows: gradients of the barycentric coordinates 1..3
        self.grads = np.concatenate([-inv.sum(axis=1, keepdims=True), inv], axis=1)
        self.dx = (np.abs(np.linalg.det(J)) / 6.0)[:, None]
        n = fe_mesh.p.shape[1]
        self.N = 3 * n
        self.nodal_dofs = 3 * np.arange(n)[None, :] + np.arange(3)[:, None]
        self.edge_dofs = np.zeros((3, 0), np.int64)

    @property
    def element_dofs(self) -> np.ndarray:
        """(12, n_tets): local DOF 3 a + i is component i at the tet's node a."""
        return (3 * self.mesh.t[:, None, :] + np.arange(3)[None, :, None]).reshape(12, -1)

    @property
    def doflocs(self) -> np.ndarray:
        return np.repeat(self.mesh.p, 3, axis=1)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """Displacement gradient (n_tets, 3, 3), du_i / dx_j, of the DOF vector ``x``."""
        U = x.reshape(-1, 3)[self.mesh.t.T]  # (ne, 4, 3)
        return np.einsum("eai,eaj->eij", U, self.grads)

    def nodal_load(self, per_tet: np.ndarray, comp: int) -> np.ndarray:
        """(N,): ``per_tet`` (n_tets,) shared equally by each tet's four nodes, on component ``comp``."""
        out = np.zeros(self.N)
        out[comp::3] = np.bincount(self.mesh.t.ravel(), weights=np.repeat(per_tet[None, :] / 4, 4, axis=0).ravel(), minlength=self.N // 3)
        return out


def fe_space(mesh: TetMesh, degree: int):
    """(scikit-fem mesh, scalar element, vector basis) of ``degree``: :class:`LinearBasis` for
    P1, scikit-fem's own P2 basis (order-2 quadrature: exact for the P2 forms)."""
    skfem = _skfem()
    fe_mesh = skfem.MeshTet(np.ascontiguousarray(mesh.points.T, dtype=np.float64), np.ascontiguousarray(mesh.tets.T, dtype=np.int64))
    scalar = skfem.ElementTetP1() if degree == 1 else skfem.ElementTetP2()
    elem = skfem.ElementVector(scalar)
    basis = LinearBasis(fe_mesh, elem) if degree == 1 else skfem.Basis(fe_mesh, elem, intorder=2)
    return fe_mesh, scalar, basis


def assemble(mesh: TetMesh, config: FeConfig, tractions: dict | None = None) -> System:
    """Stiffness matrix and load vector (gravity along -z, plus ``tractions``) of ``mesh``."""
    fe_mesh, scalar, basis = fe_space(mesh, config.degree)
    # Quadrature exact for the stiffness on straight tets (gradients of degree p - 1); the P2
    # basis' order-2 rule is exact for the gravity load too.
    k_order = 2 * (config.degree - 1)
    lam_t, mu_t, rho_t = material_arrays(mesh, config)
    K = stiffness_matrix(fe_mesh, scalar, basis, lam_t, mu_t, k_order)
    f = gravity_load(basis, rho_t, config.gravity)
    f += traction_load(mesh, config, tractions, basis)
    return System(K, f, basis, lam_t, mu_t, rho_t, _EdgeIndex(fe_mesh) if config.degree == 2 else None)


def gravity_load(basis, rho_t: np.ndarray, g: float) -> np.ndarray:
    """The load vector (N,) of gravity (``g`` m/s² along -z) on tets of density ``rho_t``."""
    if isinstance(basis, LinearBasis):  # P1: each node carries a quarter of each tet's weight
        return basis.nodal_load(-g * rho_t * basis.dx[:, 0], 2)
    skfem = _skfem()

    @skfem.LinearForm
    def weight(v, w):
        return -g * w["rho"] * v[2]

    return skfem.asm(weight, basis, rho=rho_t[:, None] * np.ones(basis.dx.shape[1]))  # density per tet


def balancing_load(mesh: TetMesh, config: FeConfig, basis, edges, f: np.ndarray, pins=None) -> tuple[np.ndarray | None, dict]:
    """For a block whose bottom is ``confined`` and that pins hold (:func:`minimal_pins`): the
    load vector (N,) of the basal traction, linear over the bottom, that takes the net force
    and moment of the loads ``f`` (N,: gravity and tractions) along the rigid motions the
    other conditions leave to the pins, and what it took (``{"force_N", "moment_Nm"}`` about
    the bottom's centre, ``"of_weight"`` — None without gravity —, ``"max_traction_Pa"``).

    Why: the half-space far field on the confined faces — the confined state under the local
    surface plus the topography's Boussinesq stresses — is not in equilibrium with the block's
    weight where the ground slopes (it lacks part of the regional slope's shear on the bottom:
    1.3e-3 of the weight on a 0.3 % slope, 7e-4 on the case-study box), and the pins carried
    the difference as point forces (13.6 m of settlement at a pinned corner where the column
    settles 2 m). The traction is the least one (three uniform components, the vertical one
    tilted in x and y, a twist about z) that leaves the pins nothing. ``(None, {})`` when the
    block is held otherwise (its supports' reactions take any net load)."""
    names = mesh.tag_ids
    if config.boundary_for(tags_with_faces(mesh)).get("bottom") != "confined":
        return None, {}
    held, _ = prescribed_dofs(basis, edges, mesh, config, pins)
    modes = rigid_modes(basis.doflocs)
    modes /= np.linalg.norm(modes, axis=0)
    free = np.eye(6)
    if len(held):  # (the rigid motions the prescribed DOFs do not see: the pins' to stop)
        _, sv, vt = np.linalg.svd(modes[held], full_matrices=False)
        free = vt[int(np.count_nonzero(sv > 1e-9 * sv.max())) :].T
    faces = mesh.boundary_faces[mesh.face_tags == names["bottom"]]
    if free.shape[1] == 0 or not len(faces):
        return None, {}
    p = mesh.points[np.unique(faces)]
    c = p.mean(axis=0)
    span = float(np.ptp(p[:, :2], axis=0).max()) or 1.0

    def unit(j):  # (σ with σ n = φ_j on the bottom, n = -e_z: σ = -φ_j ⊗ e_z)
        def field(x):
            u, v = (x[:, 0] - c[0]) / span, (x[:, 1] - c[1]) / span
            phi = np.zeros((len(x), 3))
            if j < 3:
                phi[:, j] = 1.0
            elif j < 5:
                phi[:, 2] = u if j == 3 else v
            else:
                phi[:, 0], phi[:, 1] = -v, u
            S = np.zeros((len(x), 3, 3))
            S[:, :, 2] = -phi
            return S

        return NodalStress(field)

    G = np.stack([traction_load(mesh, config, {"bottom": unit(j)}, basis) for j in range(6)])  # (6, N)
    motions = modes @ free  # (N, k)
    coef = np.linalg.lstsq(motions.T @ G.T, -(motions.T @ f), rcond=None)[0]
    extra = G.T @ coef
    r = basis.doflocs.T - c  # (N, 3) each DOF's location about the bottom's centre
    comp = np.arange(basis.N) % 3
    force = np.array([extra[comp == k].sum() for k in range(3)])
    fz = np.where(comp == 2, extra, 0.0)
    fx, fy = np.where(comp == 0, extra, 0.0), np.where(comp == 1, extra, 0.0)
    moment = np.array([(r[:, 1] * fz - r[:, 2] * fy).sum(), (r[:, 2] * fx - r[:, 0] * fz).sum(), (r[:, 0] * fy - r[:, 1] * fx).sum()])
    P, T = mesh.points, mesh.tets
    vol = np.abs(np.einsum("ij,ij->i", P[T[:, 1]] - P[T[:, 0]], np.cross(P[T[:, 2]] - P[T[:, 0]], P[T[:, 3]] - P[T[:, 0]]))) / 6
    weight = float(config.gravity * (material_arrays(mesh, config)[2] @ vol))
    t = sum(coef[j] * -unit(j).field(p)[:, :, 2] for j in range(6))  # (nodes, 3): the traction at the bottom's nodes
    return extra, {
        "force_N": (-force).tolist(),
        "moment_Nm": (-moment).tolist(),
        "of_weight": float(np.linalg.norm(force) / weight) if weight > 0 else None,  # (None without gravity)
        "max_traction_Pa": float(np.linalg.norm(t, axis=1).max()),
    }


def traction_load(mesh: TetMesh, config: FeConfig, tractions: dict | None, basis) -> np.ndarray:
    """The load vector (N,) of surface tractions ``{tag: t}`` (a 3-vector, a callable
    ``t(x, n)`` of quadrature points and outward normals, or a :class:`NodalStress`) for the
    vector ``basis``. P1 with a constant or :class:`NodalStress` traction (linear over each
    face) is integrated in closed form on the recorded faces — ``A / 12 (2 t_i + t_j + t_k)``
    at vertex ``i``, what the quadrature gives — without building scikit-fem's facets."""
    skfem = _skfem()
    from skfem.helpers import dot

    fe_mesh, elem = basis.mesh, basis.elem
    names = mesh.tag_ids
    facets = None
    f = None
    # Tags sharing one traction object (the far field on every confined tag) are assembled
    # together: one facet basis, one evaluation of the field.
    groups: dict[int, tuple] = {}
    for tag, t in (tractions or {}).items():
        if tag not in names:
            raise InputError(f"expected a traction on one of the tags {sorted(names)}, found '{tag}'")
        key = id(t) if isinstance(t, NodalStress) or callable(t) else id(tag)
        groups.setdefault(key, (t, []))[1].append(tag)
    for t, tags in groups.values():
        faces = mesh.boundary_faces[np.isin(mesh.face_tags, [names[tag] for tag in tags])]
        if config.degree == 1 and (isinstance(t, NodalStress) or not callable(t)):
            part = _linear_face_load(mesh.points, mesh.tets, faces, t, basis)
            f = part if f is None else f + part
            continue
        # Tractions may be any smooth function: quadrature beyond the basis' own degree.
        facets = facets or FacetIndex(fe_mesh)
        fids = facets(faces)
        fb = skfem.FacetBasis(fe_mesh, elem, facets=fids, intorder=2 * config.degree + 2)
        if isinstance(t, NodalStress):
            t = t.on_facets(fe_mesh, fids)

        @skfem.LinearForm
        def load(v, w, t=t):
            tv = t(np.asarray(w.x), np.asarray(w.n)) if callable(t) else np.asarray(t, float)[:, None, None]
            return dot(tv, v)

        part = skfem.asm(load, fb)
        f = part if f is None else f + part
    return f if f is not None else 0.0


def _linear_face_load(points: np.ndarray, tets: np.ndarray, faces: np.ndarray, t, basis) -> np.ndarray:
    """Consistent P1 nodal forces (N,) of a traction linear over each of ``faces``: ``t`` a
    3-vector or a :class:`NodalStress` (``σ n`` at the vertices, ``n`` the normal pointing out
    of the face's tet whatever the recorded orientation)."""
    from terramesh.check.topology import face_owners

    p = points[faces]
    cr = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    n = cr / (2 * area)[:, None]
    owner, _ = face_owners(tets, faces)
    inward = np.einsum("ij,ij->i", n, points[tets[owner]].mean(axis=1) - p[:, 0]) > 0
    n[inward] *= -1
    if isinstance(t, NodalStress):
        nodes, inv = np.unique(faces, return_inverse=True)
        S = t.field(points[nodes])[inv.reshape(faces.shape)]  # (k, 3, 3, 3): face, vertex, tensor
        tv = np.einsum("kvij,kj->kvi", S, n)
    else:
        tv = np.broadcast_to(np.asarray(t, float), (len(faces), 3, 3))
    total = tv.sum(axis=1)  # (k, 3)
    out = np.zeros(basis.N)
    for v in range(3):
        fv = (area / 12.0)[:, None] * (tv[:, v] + total)  # 2 t_v + the other two
        for c in range(3):
            out += np.bincount(basis.nodal_dofs[c, faces[:, v]], weights=fv[:, c], minlength=basis.N)
    return out


class NodalStress:
    """A traction ``σ n`` from a stress field evaluated once at the faces' vertices and
    interpolated linearly over each face (for fields costly to evaluate, like the far field:
    a few values per node instead of twelve per quadrature point). ``field(x)`` maps points
    (k, 3) to stresses (k, 3, 3)."""

    def __init__(self, field):
        self.field = field

    def on_facets(self, fe_mesh, fids: np.ndarray):
        """The traction callable for scikit-fem's quadrature points on facets ``fids``."""
        tri = fe_mesh.facets[:, fids]  # (3, nf) vertex ids of each facet, in scikit-fem's order
        nodes, inv = np.unique(tri, return_inverse=True)
        S = self.field(fe_mesh.p[:, nodes].T)[inv.reshape(tri.shape)]  # (3, nf, 3, 3)
        p = fe_mesh.p[:, tri]  # (3 xyz, 3 vertices, nf)

        def traction(x, n):
            # Barycentric coordinates of the quadrature points in their facet (least squares
            # on the facet's plane: exact for points on it).
            a, b, c = p[:, 0], p[:, 1], p[:, 2]  # (3, nf)
            e1, e2, r = b - a, c - a, x - a[:, :, None]
            g11, g12, g22 = (e1 * e1).sum(0), (e1 * e2).sum(0), (e2 * e2).sum(0)
            r1, r2 = (r * e1[:, :, None]).sum(0), (r * e2[:, :, None]).sum(0)
            det = g11 * g22 - g12 * g12
            l1 = (g22[:, None] * r1 - g12[:, None] * r2) / det[:, None]
            l2 = (g11[:, None] * r2 - g12[:, None] * r1) / det[:, None]
            l0 = 1 - l1 - l2
            Sq = l0[..., None, None] * S[0][:, None] + l1[..., None, None] * S[1][:, None] + l2[..., None, None] * S[2][:, None]
            return np.einsum("fqij,jfq->ifq", Sq, n)

        return traction


def constrain(system: System, held: np.ndarray, values: np.ndarray | None = None, *, in_place: bool = False):
    """Symmetric Dirichlet conditions: rows and columns of the ``held`` DOFs replaced by the
    identity (so the matrix keeps its 3 x 3 nodal blocks and its pattern), the prescribed
    ``values`` (default zero) lifted into the right-hand side. Returns (A, b). With
    ``in_place`` the values of ``system.K`` itself are overwritten (no copy of the matrix:
    for a caller that does not use K again)."""
    K = system.K if in_place else system.K.copy()
    N = system.basis.N
    keep = np.ones(N)
    keep[held] = 0.0
    if values is not None and np.any(values):
        g = np.zeros(N)
        g[held] = values
        b = (system.f - K @ g) * keep  # before K's held rows and columns are cleared
        b[held] = values
    else:
        b = system.f * keep
    rows = np.repeat(np.arange(N), np.diff(K.indptr))
    K.data *= keep[rows] * keep[K.indices]
    K.data[(rows == K.indices) & (keep[rows] == 0)] = 1.0  # every DOF has its diagonal entry
    return K, b


def stiffness_matrix(fe_mesh, scalar, vbasis, lam_t: np.ndarray, mu_t: np.ndarray, intorder: int, chunk: int = 1 << 14):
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
        # Pairwise sums as the chunks come (a binary counter): O(nnz log k) time, and only
        # O(log k) partial matrices alive (each holds an (N + 1) row index).
        M, level = sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(N, N)), 0
        while parts and parts[-1][0] == level:
            M = parts.pop()[1] + M
            level += 1
        parts.append((level, M))
    K = parts.pop()[1]
    while parts:
        K = parts.pop()[1] + K
    return K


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


def rigid_modes(doflocs: np.ndarray) -> np.ndarray:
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


WALLS = ("west", "east", "south", "north")
#: The six rigid motions, in the column order of :func:`rigid_modes`.
RIGID_MOTIONS = ("translation x", "translation y", "translation z", "rotation about z", "rotation about x", "rotation about y")


def prescribed_dofs(basis, edges, mesh: TetMesh, config: FeConfig, pins) -> tuple[np.ndarray, np.ndarray]:
    """DOFs the boundary conditions prescribe and their values (m): zero for ``fixed``
    and ``roller``, the table's components, the tectonic strain's wall displacements, and
    ``pins`` (zero). Where tags share DOFs (edges between faces), non-zero prescriptions are
    applied after the zero ones and win; among them the later tag in the mesh's tag order."""
    names = mesh.tag_ids
    kinds = config.boundary_for(tags_with_faces(mesh))
    E = config.tectonic_strain  # its walls are checked with the loads (boundary_tractions)
    zero, given = [], []  # [dofs], [(dofs, values)]
    for tag, kind in kinds.items():
        faces = mesh.boundary_faces[mesh.face_tags == names[tag]]
        if len(faces) == 0 or kind in ("free", "confined"):
            continue
        if isinstance(kind, dict):
            given += _table_values(basis, edges, mesh.points, faces, tag, kind)
        else:
            z, g = _kind_values(basis, edges, mesh, faces, tag, kind, E)
            zero += z
            given += g
    for node, comps in (pins or {}).items():
        zero += [np.array([basis.nodal_dofs[c, node]]) for c in comps]
    values = np.zeros(basis.N)
    held = np.zeros(basis.N, bool)
    for d in zero:
        held[d] = True
    for d, v in given:
        held[d] = True
        values[d] = v
    idx = np.flatnonzero(held)
    return idx, values[idx]


def check_tectonic_walls(mesh: TetMesh, config: FeConfig) -> None:
    """Refuse a tectonic strain on walls that are not rollers or fixed (their displacement is
    prescribed) and a tectonic stress on walls it acts on that are not confined."""
    kinds = config.boundary_for(tags_with_faces(mesh))
    if config.tectonic_strain is not None:
        bad = {w: kinds[w] for w in WALLS if w in kinds and kinds[w] not in ("roller", "fixed")}
        if bad:
            raise InputError(
                f"expected the walls as rollers or fixed with a tectonic strain (their displacement is prescribed), found {bad}"
            )
    ts = config.tectonic_stress
    if ts is not None:
        # Each component needs the walls it acts on confined: sxx the x-walls, syy the y-walls,
        # sxy both.
        need = set()
        if ts.get("sxx", 0.0) or ts.get("sxy", 0.0):
            need |= {"west", "east"}
        if ts.get("syy", 0.0) or ts.get("sxy", 0.0):
            need |= {"south", "north"}
        bad = {w: kinds.get(w, "absent") for w in sorted(need) if kinds.get(w) != "confined"}
        if bad:
            raise InputError(f"expected the walls the tectonic stress acts on with boundary 'confined', found {bad}")


def _table_values(basis, edges, points, faces, tag: str, kind: dict) -> list:
    """(dofs, value) of a boundary table's displacement components."""
    out = [(_face_dofs(basis, edges, faces, [c]), float(kind[k])) for c, k in enumerate(("ux", "uy", "uz")) if k in kind]
    if "un" in kind:
        axis, sign = normal_axis(points, faces, tag)
        out.append((_face_dofs(basis, edges, faces, [axis]), sign * float(kind["un"])))
    return out


def _kind_values(basis, edges, mesh: TetMesh, faces, tag: str, kind: str, E: dict | None):
    """([zero dofs], [(dofs, values)]) of a fixed or roller tag; with a tectonic strain the
    walls' normal components (both horizontal ones when fixed or with shear) and a fixed
    bottom's horizontal ones follow ``u = E (x - centre)``."""
    comps = [0, 1, 2] if kind == "fixed" else [roller_axis(mesh.points, faces, tag)]
    horizontal = []
    if E is not None and tag in (*WALLS, "bottom"):
        if kind == "fixed":
            horizontal = [0, 1]
        elif tag != "bottom":
            horizontal = [0, 1] if E.get("exy", 0.0) != 0.0 else comps
    lo, hi = mesh.bounds()
    centre = 0.5 * (lo[:2] + hi[:2])
    given = []
    for c in horizontal:
        d = _face_dofs(basis, edges, faces, [c])
        dx, dy = basis.doflocs[0, d] - centre[0], basis.doflocs[1, d] - centre[1]
        v = E.get("exx", 0.0) * dx + E.get("exy", 0.0) * dy if c == 0 else E.get("exy", 0.0) * dx + E.get("eyy", 0.0) * dy
        given.append((d, v))
    rest = [c for c in comps if c not in horizontal]
    return ([_face_dofs(basis, edges, faces, rest)] if rest else []), given


def constraints(basis, edges, mesh: TetMesh, config: FeConfig, pins=None) -> tuple[np.ndarray, np.ndarray]:
    """The held DOFs and their values: :func:`prescribed_dofs`, plus — for a block held by
    ``confined`` far-field tractions — the :func:`minimal_pins` that stop its rigid motions.

    Raises
    ------
    InputError
        Rigid motions left free (named).
    """
    held, values = prescribed_dofs(basis, edges, mesh, config, pins)
    modes = rigid_modes(basis.doflocs)
    modes /= np.linalg.norm(modes, axis=0)  # unit columns: ranks compare motions fairly
    rank, free = rigid_rank(modes, held)
    if rank < 6 and config.uses_confined():
        extra = minimal_pins(basis, mesh, modes, held)
        both = np.concatenate([held, extra])
        order = np.argsort(both)
        held, values = both[order], np.concatenate([values, np.zeros(len(extra))])[order]
        rank, free = rigid_rank(modes, held)
    if rank < 6:
        named = tags_with_faces(mesh)
        held_by = sorted(t for t, k in config.boundary_for(named).items() if k != "free")
        why = (
            "; no face of the mesh carries a named tag (a file from elsewhere that keeps no tags?) for a condition to act on"
            if not named
            else f"; of the mesh's tags ({', '.join(sorted(named))}) {', '.join(held_by) or 'none'} held"
        )
        raise InputError(
            "expected boundary conditions that hold the block against rigid motion (e.g. bottom = 'fixed', or "
            f"'confined' walls and bottom, which pin it), found these motions free: {', '.join(free)}{why}"
        )
    return held, values


def tags_with_faces(mesh) -> list[str]:
    """The names of the mesh's tags that some recorded face carries (a name a file declares
    with no face — or terramesh's defaults for a file that keeps no names — holds nothing; a
    face whose tag has no name, none either: conditions are set by name)."""
    return [mesh.tag_names[t] for t in np.unique(mesh.face_tags).tolist() if t in mesh.tag_names]


def rigid_rank(modes: np.ndarray, held: np.ndarray) -> tuple[int, list[str]]:
    """How many of the six rigid motions (``modes`` (N, 6), unit columns) the held DOFs stop,
    and the names of those left free (the ones whose pure motion the held DOFs do not see;
    "combinations" otherwise)."""
    Bn = modes[held]
    if len(Bn) == 0:
        return 0, list(RIGID_MOTIONS)
    sv = np.linalg.svd(Bn, compute_uv=False)
    rank = int(np.count_nonzero(sv > 1e-9 * sv.max()))
    free = [RIGID_MOTIONS[i] for i in range(6) if np.linalg.norm(Bn[:, i]) <= 1e-9 * sv.max()]
    if rank < 6 and len(free) < 6 - rank:
        free.append(f"{6 - rank - len(free)} combination(s) of rigid motions")
    return rank, free


def minimal_pins(basis, mesh: TetMesh, modes: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Extra zero DOFs that stop the rigid motions ``held`` leaves free, and nothing more:
    from three far-apart nodes of the bottom (or of the whole boundary), their components
    taken one by one while each still stops a new motion (the classic 3-2-1 when none is held)."""
    tid = mesh.tag_ids.get("bottom")
    faces = mesh.boundary_faces[mesh.face_tags == tid] if tid is not None else mesh.boundary_faces
    nodes = np.unique(faces)
    p = mesh.points[nodes]
    c = p.mean(axis=0)
    a = nodes[np.argmin(np.linalg.norm(p - c, axis=1))]
    b = nodes[np.argmax(np.linalg.norm(p - mesh.points[a], axis=1))]
    ab = mesh.points[b] - mesh.points[a]
    ab /= np.linalg.norm(ab) or 1.0
    r = p - mesh.points[a]
    off = np.linalg.norm(r - np.outer(r @ ab, ab), axis=1)
    cc = nodes[np.argmax(off)]
    current = modes[held]
    rank = np.linalg.matrix_rank(current, tol=1e-9) if len(current) else 0
    extra = []
    for node in (a, b, cc):
        for comp in range(3):
            dof = int(basis.nodal_dofs[comp, node])
            trial = np.vstack([current, modes[dof]])
            r_ = np.linalg.matrix_rank(trial, tol=1e-9)
            if r_ > rank:
                current, rank = trial, r_
                extra.append(dof)
            if rank == 6:
                return np.array(extra, np.int64)
    return np.array(extra, np.int64)


def boundary_tractions(mesh: TetMesh, config: FeConfig, reference=None) -> dict:
    """``{tag: traction}`` from the boundary tables (vector, components, pressure) and the
    ``confined`` kind (``σ n`` of the far field ``reference``, a
    :class:`~terramesh.fem.reference.FarField`, with the tectonic stress)."""
    out = {}
    far = None
    for tag, kind in config.boundary_for(tags_with_faces(mesh)).items():
        if kind == "confined":
            if reference is None:
                raise MeshingError("expected a reference state for the confined boundary")
            if far is None:  # one object for every confined tag: assembled together
                far = NodalStress(lambda x, ref=reference: ref.tensor(x, config.tectonic_stress))
            out[tag] = far
        elif (table := table_traction(kind)) is not None:
            what, v = table
            if what == "vector":
                out[tag] = v
            else:  # t = -p n: the stress -p I
                out[tag] = NodalStress(lambda x, p=v: np.broadcast_to(-p * np.eye(3), (len(x), 3, 3)).copy())
    check_tectonic_walls(mesh, config)  # the one check of the tectonic loads' walls
    return out


def table_traction(kind) -> tuple[str, object] | None:
    """The traction a boundary table prescribes: ``("vector", t (3,) Pa)`` for ``traction`` /
    ``tx ty tz``, ``("pressure", p Pa)`` for ``pressure`` (the config refuses both at once), or
    None (a kind name, or a table of displacements only)."""
    if not isinstance(kind, dict):
        return None
    if "pressure" in kind:
        return "pressure", float(kind["pressure"])
    if "traction" in kind or any(f"t{c}" in kind for c in "xyz"):
        return "vector", np.array(kind.get("traction", [kind.get("tx", 0.0), kind.get("ty", 0.0), kind.get("tz", 0.0)]), float)
    return None


def normal_axis(points: np.ndarray, faces: np.ndarray, tag: str) -> tuple[int, float]:
    """The axis normal to the axis-aligned ``faces`` and the sign of their outward normal
    along it (+1 or -1), from the side of the block they are on."""
    axis = roller_axis(points, faces, tag)
    mid = 0.5 * (points[:, axis].min() + points[:, axis].max())
    return axis, (1.0 if points[faces, axis].mean() > mid else -1.0)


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
