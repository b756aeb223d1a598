"""From the DOF vector to stresses: tet means, nodal stress by superconvergent patch
recovery, the surface-parallel stress at the surface nodes, and point probes."""

from __future__ import annotations

import numpy as np

from terramesh.check.geometry import signed_volumes
from terramesh.fem.assemble import _skfem
from terramesh.fem.result import FeResult


def cell_stress(basis, x, lam_t, mu_t):
    """Mean strain and stress over each tet, (n_tets, 3, 3) each."""
    from terramesh.fem.assemble import LinearBasis

    if isinstance(basis, LinearBasis):
        gm = basis.gradient(x)
    else:
        grad = np.asarray(basis.interpolate(x).grad)  # (3, 3, n_tets, n_qp): du_i / dx_j
        w = np.asarray(basis.dx)  # (n_tets, n_qp) quadrature weights x |J|
        gm = np.einsum("ijeq,eq->eij", grad, w) / w.sum(axis=1)[:, None, None]
    eps = 0.5 * (gm + gm.transpose(0, 2, 1))
    tr = np.trace(eps, axis1=1, axis2=2)
    sig = 2 * mu_t[:, None, None] * eps + (lam_t * tr)[:, None, None] * np.eye(3)
    return sig, eps


def recovered_stress(res: FeResult, samples=None) -> np.ndarray:
    """Nodal stress (n_points, 3, 3) by superconvergent patch recovery (Zienkiewicz–Zhu):
    at each node, the linear field fitted by least squares to stress samples of the tets
    around it, evaluated at the node. Samples: ``(positions (nt, ns, 3), stresses (nt, ns,
    3, 3), weights (nt, ns))``; default one per tet, its mean at its centroid (P1).

    Exact for a linear stress field whatever the patch (a plain volume-weighted mean is
    not: under a graded lattice's transition, where tets below a node are much larger than
    above, it is biased by the patch's lopsided centroid). A node whose own patch is small or
    flat (a surface node over one or two thin layers: the fit would extrapolate wildly) takes
    the patch of its neighbours too; one whose samples are still (nearly) coplanar falls back
    to the weighted mean.
    """
    import scipy.sparse as sp

    m = res.mesh
    n = m.n_points
    if samples is None:
        vol = signed_volumes(m.points, m.tets)
        samples = (m.points[m.tets].mean(axis=1)[:, None], res.stress[:, None], vol[:, None])
    pos, val, wts = samples
    ns = pos.shape[1]
    origin = m.points.mean(axis=0)
    nt = len(m.tets)
    c = pos - origin  # (nt, ns, 3)
    S = val.reshape(nt, ns, 9)
    w = wts.reshape(nt, ns)
    # Every sample of a tet goes to the same four nodes: sum the sample terms per tet, then
    # add them up at the nodes with the (nodes x tets) incidence matrix — one sparse product
    # per group of terms instead of a bincount per term over every (vertex, sample) pair.
    # CSC built directly (each tet's column holds its four nodes): no COO sort.
    inc = sp.csc_matrix((np.ones(4 * nt), m.tets.ravel().astype(np.int64), np.arange(0, 4 * nt + 1, 4)), shape=(n, nt))

    def at_nodes(per_tet):  # (nt, k) -> (n, k)
        return np.asarray(inc @ per_tet)

    g1 = at_nodes(np.concatenate([np.full((nt, 1), float(ns)), c.sum(axis=1), np.einsum("tsi,tsj->tij", c, c).reshape(nt, 9)], axis=1))
    A0, A1, A2 = g1[:, 0], g1[:, 1:4], g1[:, 4:13].reshape(n, 3, 3)
    g2 = at_nodes(np.concatenate([S.sum(axis=1), w.sum(axis=1)[:, None], np.einsum("ts,tsk->tk", w, S)], axis=1))
    B0, W0, WS = g2[:, :9], g2[:, 9], g2[:, 10:19]
    B1 = at_nodes(np.einsum("tsi,tsk->tik", c, S).reshape(nt, 27)).reshape(n, 3, 9)
    moments = (A0, A1, A2, B0, B1)
    p = m.points - origin
    M, R, rc = _patch_fit(p, *moments)
    small = np.flatnonzero(rc < 1e-3)
    if len(small):
        # Neighbours' patches summed in (raw moments add): the nodes sharing a tet with it,
        # from the tets around the few nodes concerned only.
        pos_of = np.full(n, -1, np.int64)
        pos_of[small] = np.arange(len(small))
        touching = np.flatnonzero((pos_of[m.tets] >= 0).any(axis=1))
        t = m.tets[touching].astype(np.int64)
        rows = np.repeat(pos_of[t], 4, axis=1).ravel()  # (small node of corner a) x (corner b)
        cols = np.tile(t, (1, 4)).ravel()
        keep = rows >= 0
        adj = sp.coo_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(len(small), n)).tocsr()
        adj.data[:] = 1.0  # each neighbour once (itself included: a tet holds both)
        ring = [np.asarray(adj @ v.reshape(n, -1)).reshape((len(small), *v.shape[1:])) for v in moments]
        M[small], R[small], rc[small] = _patch_fit(p[small], *ring)
    out = WS / np.maximum(W0, 1e-300)[:, None]
    ok = rc > 1e-8
    out[ok] = np.linalg.solve(M[ok], R[ok])[:, 0, :]
    return out.reshape(m.n_points, 3, 3)


def _patch_fit(p, A0, A1, A2, B0, B1):
    """Normal equations (k, 4, 4), right-hand sides (k, 4, 9) and reciprocal condition numbers
    (k,) of the linear fit about each of the nodes ``p`` (k, 3), from raw moments of their
    patches' samples: counts A0, sums of positions A1 (k, 3), of their outer products A2
    (k, 3, 3), of the stresses B0 (k, 9) and of positions times stresses B1 (k, 3, 9).
    Offsets are scaled by the patch's RMS radius (well conditioned in metres)."""
    d2 = np.einsum("kii->k", A2) - 2 * np.einsum("ki,ki->k", A1, p) + A0 * np.einsum("ki,ki->k", p, p)
    sc = np.sqrt(np.maximum(d2, 0) / np.maximum(A0, 1)) + 1e-300
    C1 = (A1 - A0[:, None] * p) / sc[:, None]
    C2 = A2 - A1[:, :, None] * p[:, None, :] - p[:, :, None] * A1[:, None, :] + A0[:, None, None] * p[:, :, None] * p[:, None, :]
    M = np.empty((len(p), 4, 4))
    M[:, 0, 0] = A0
    M[:, 0, 1:] = C1
    M[:, 1:, 0] = C1
    M[:, 1:, 1:] = C2 / (sc * sc)[:, None, None]
    R = np.empty((len(p), 4, 9))
    R[:, 0] = B0
    R[:, 1:] = (B1 - p[:, :, None] * B0[:, None, :]) / sc[:, None, None]
    sv = np.linalg.svd(M, compute_uv=False)
    return M, R, sv[:, -1] / np.maximum(sv[:, 0], 1e-300)


def nodal_stress(res: FeResult) -> np.ndarray:
    """Nodal stress (n_points, 3, 3), the field written to the ``.vtu`` and read at the surface:
    patch recovery (:func:`recovered_stress`) of the tet means (P1) or of the FE stress at each
    tet's four Gauss points (P2, where the stress is linear in each tet: its accuracy kept,
    not reduced to tet means)."""
    if res.config.degree == 1:
        return recovered_stress(res)
    basis = res.basis  # P2 vector basis, intorder 2: four Gauss points per tet
    grad = np.asarray(basis.interpolate(res.u).grad)  # (3, 3, nt, nq)
    eps = 0.5 * (grad + grad.transpose(1, 0, 2, 3))
    lam_t, mu_t = res.lame
    tr = np.trace(eps)  # (nt, nq)
    sig = 2 * mu_t[None, None, :, None] * eps + (lam_t[:, None] * tr)[None, None] * np.eye(3)[:, :, None, None]
    pos = np.asarray(basis.global_coordinates()).transpose(1, 2, 0)  # (nt, nq, 3)
    sig = sig.transpose(2, 3, 0, 1)  # (nt, nq, 3, 3)
    if res.column is not None:
        sig = sig + res.column.stress(pos, lam_t[:, None], mu_t[:, None])
    return recovered_stress(res, (pos, sig, np.asarray(basis.dx)))


def surface_nodal_stress(res: FeResult, nodal: np.ndarray):
    """The stress at the ``top`` nodes and its surface-parallel principal values.

    Where the surface's traction is known (``free``: zero; a traction or pressure table), the
    tensor at a top node is recovered with that condition. P1 (:func:`_surface_tensors`): the
    tangential strain of the surface itself, which the FE displacement gives to full accuracy,
    plus the known traction — not extrapolated from tets below (P1 tets in a layer of prisms
    zig-zag through its depth, and a linear fit to them turns that into a gradient). P2: the
    patch-recovered ``nodal`` tensor (a fit to Gauss-point stresses, already accurate) with its
    normal part replaced by the known traction. Elsewhere (a top held by displacements) the
    patch-recovered tensor as it is.

    Returns (nodes (k,), tensors (k, 3, 3) Pa, principal (k, 2) ascending Pa, azimuth (k,)
    of the most compressive one, degrees clockwise from grid north, in [0, 180)), the
    principal values from the tensor rotated into the plane normal to the node's
    area-weighted normal."""
    mesh = res.mesh
    tid = mesh.tag_ids.get("top")
    if tid is None:
        return np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros((0, 2)), np.zeros(0)
    faces = mesh.boundary_faces[mesh.face_tags == tid]
    p = mesh.points
    fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])  # 2 x area, outward
    nodes, inv = np.unique(faces, return_inverse=True)
    inv = inv.reshape(-1, 3)
    k = len(nodes)
    n = np.zeros((k, 3))
    for c in range(3):
        np.add.at(n, inv[:, c], fn)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    tensors = nodal[nodes]
    per_face = _surface_tensors(res, faces, fn) if res.config.degree == 1 else None
    if res.config.degree > 1 and (t := _top_traction(res.config, n)) is not None:
        # P2: the patch-recovered tensor (its Gauss-point fit keeps P2's accuracy), with the
        # known traction imposed on its normal part: σ n = t, the tangential block kept.
        sn = np.einsum("kij,kj->ki", tensors, n)
        nn = np.einsum("ki,kj->kij", n, n)
        outer = np.einsum("ki,kj->kij", n, t - sn)
        tensors = tensors + outer + outer.transpose(0, 2, 1) - np.einsum("ki,ki->k", n, t - sn)[:, None, None] * nn
    if per_face is not None:
        # Area-weighted mean of the faces' tensors at each node's corners.
        area = 0.5 * np.linalg.norm(fn, axis=1)
        acc = np.zeros((k, 9))
        wsum = np.zeros(k)
        for c in range(3):
            np.add.at(acc, inv[:, c], area[:, None] * per_face[:, c].reshape(-1, 9))
            np.add.at(wsum, inv[:, c], area)
        tensors = (acc / wsum[:, None]).reshape(k, 3, 3)
    B = _tangent_frame(n)
    vals, vecs = np.linalg.eigh(B.transpose(0, 2, 1) @ tensors @ B)
    v = np.einsum("kij,kj->ki", B, vecs[:, :, 0])  # the most compressive direction, in 3D
    az = np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 180.0
    return nodes, tensors, vals, az


def _tangent_frame(n: np.ndarray) -> np.ndarray:
    """(k, 3, 2) unit tangents (east-most, then n x it) of the planes normal to ``n`` (k, 3)."""
    east = np.array([1.0, 0.0, 0.0])
    t1 = east - (n @ east)[:, None] * n
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, np.cross(n, t1)], axis=2)


def _top_traction(config, n: np.ndarray) -> np.ndarray | None:
    """The traction (k, 3) Pa on top faces of unit outward normals ``n`` when the top's
    condition fixes it (free, or a traction / pressure table without displacements), else None."""
    from terramesh.fem.assemble import table_traction

    kind = config.boundary.get("top", "free")
    if kind == "free":
        return np.zeros_like(n)
    table = table_traction(kind)
    if table is None or any(c in kind for c in ("ux", "uy", "uz", "un")):
        return None
    what, v = table
    return np.broadcast_to(v, n.shape).copy() if what == "vector" else -v * n


def _surface_tensors(res: FeResult, faces: np.ndarray, fn: np.ndarray) -> np.ndarray | None:
    """P1 stress tensors (m, 3, 3, 3) Pa at the three corners of each top face from the surface
    condition: in the face's frame (t1, t2, n) the normal and shear parts are the known
    traction ``t``, and the tangential block follows from the tangential strain with
    ``σ_nn`` given (eliminating ε_nn from Hooke's law):
    ``σ_ab = 2 μ ε_ab + (2 λ μ / (λ + 2 μ)) (ε_11 + ε_22) δ_ab + λ / (λ + 2 μ) σ_nn δ_ab``.
    The tangential strain is that of the FE displacement along the face (its tet's constant
    strain, with the gravity column's own at the corner), continuous across faces.
    None when the top's traction is not prescribed."""
    from terramesh.check.topology import face_owners

    n = fn / np.linalg.norm(fn, axis=1, keepdims=True)
    t = _top_traction(res.config, n)
    if t is None:
        return None
    mesh = res.mesh
    owner, _ = face_owners(mesh.tets, faces)
    eps = np.repeat(res.strain[owner][:, None], 3, axis=1)  # (m, 3, 3, 3): P1, constant per tet
    if res.column is not None:  # the column's part at the corners themselves, not the tet mean
        c = mesh.points[mesh.tets[owner]].mean(axis=1)
        eps = eps - res.column.strain(c)[:, None] + res.column.strain(mesh.points[faces])
    lam, mu = res.lame[0][owner], res.lame[1][owner]
    B = _tangent_frame(n)  # (m, 3, 2)
    es = np.einsum("mia,mcij,mjb->mcab", B, eps, B)  # (m, 3, 2, 2)
    s_nn = np.einsum("mi,mi->m", t, n)
    s_na = np.einsum("mi,mia->ma", t, B)
    tr = es[:, :, 0, 0] + es[:, :, 1, 1]
    iso = (2 * lam * mu / (lam + 2 * mu))[:, None] * tr + (lam / (lam + 2 * mu) * s_nn)[:, None]
    ss = 2 * mu[:, None, None, None] * es + iso[:, :, None, None] * np.eye(2)
    out = np.einsum("mia,mcab,mjb->mcij", B, ss, B)
    shear = np.einsum("ma,mia->mi", s_na, B)  # the tangential traction as a 3-vector
    normal = np.einsum("mi,mj->mij", shear, n)
    out += (normal + normal.transpose(0, 2, 1) + s_nn[:, None, None] * np.einsum("mi,mj->mij", n, n))[:, None]
    return out


#: Bytes a batch of :func:`find_tets` may spend when scikit-fem's finder falls back to every
#: element (its reference coordinates of each point in each tet, 3 doubles, and a copy).
FINDER_BUDGET = 1 << 28


def find_tets(fe_mesh, points: np.ndarray) -> np.ndarray:
    """The tet holding each of ``points`` (k, 3), by scikit-fem's element finder, in batches.

    Why batches: when a point is in none of the tets nearest it (a point on an edge or face,
    as a probe column through a node is, can miss all ten by round-off), the finder tries every
    tet for *every* point of the call — 4,000 overburden samples on a 124 k-tet mesh were 2 ×
    11 GB, which crashed an 8 GB machine and filled a 24 GB one. Batches keep that to
    :data:`FINDER_BUDGET`. Raises ValueError for a point outside the mesh (as the finder does)."""
    pts = np.atleast_2d(np.asarray(points, float))
    finder = fe_mesh.element_finder()
    step = max(1, FINDER_BUDGET // (48 * max(1, fe_mesh.t.shape[1])))
    return np.concatenate([finder(*pts[lo : lo + step].T) for lo in range(0, len(pts), step)]) if len(pts) else np.zeros(0, np.int64)


def probe_stress(res: FeResult, points: np.ndarray, *, recovered: bool = True) -> np.ndarray:
    """Stress (k, 3, 3) at ``points`` (k, 3): linear interpolation of the nodal stress
    (:func:`nodal_stress`, the result's own when it has one) in the tet holding each point
    (default), or the FE stress itself there."""
    skfem = _skfem()
    fe_mesh = res.basis.mesh
    pts = np.atleast_2d(np.asarray(points, float))
    elems = find_tets(fe_mesh, pts)
    if recovered:
        nodal = res.nodal_stress if res.nodal_stress is not None else nodal_stress(res)
        X = fe_mesh.mapping().invF(pts.T[:, :, None], tind=elems)[:, :, 0]  # (3, k) reference coords
        lam = np.vstack([1 - X.sum(axis=0), X])  # P1 reference basis: 1 - x - y - z, x, y, z
        t = res.mesh.tets[elems]
        return np.einsum("ck,kcij->kij", lam, nodal[t])
    out = np.empty((len(pts), 3, 3))
    lam_t, mu_t = res.lame
    for k, (p, e) in enumerate(zip(pts, elems, strict=True)):  # a loop over a few probe points
        X = fe_mesh.mapping().invF(p[:, None, None], tind=np.array([e]))[:, 0, :]
        sub = skfem.Basis(fe_mesh, res.basis.elem, elements=np.array([e]), quadrature=(X, np.ones(1)))
        gm = np.asarray(sub.interpolate(res.u).grad)[:, :, 0, 0]
        eps = 0.5 * (gm + gm.T)
        out[k] = 2 * mu_t[e] * eps + lam_t[e] * np.trace(eps) * np.eye(3)
    if res.column is not None:
        out += res.column.stress(pts, lam_t[elems], mu_t[elems])
    return out
