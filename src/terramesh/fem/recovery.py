"""From the DOF vector to stresses: tet means, the in-plane stress on the topography,
superconvergent nodal recovery and point probes."""

from __future__ import annotations

import numpy as np

from terramesh.check.geometry import signed_volumes
from terramesh.check.topology import face_owners
from terramesh.fem.assemble import _skfem
from terramesh.fem.result import FeResult
from terramesh.records import TetMesh


def cell_stress(basis, x, lam_t, mu_t):
    """Mean strain and stress over each tet, (n_tets, 3, 3) each."""
    grad = np.asarray(basis.interpolate(x).grad)  # (3, 3, n_tets, n_qp): du_i / dx_j
    w = np.asarray(basis.dx)  # (n_tets, n_qp) quadrature weights x |J|
    gm = np.einsum("ijeq,eq->eij", grad, w) / w.sum(axis=1)[:, None, None]
    eps = 0.5 * (gm + gm.transpose(0, 2, 1))
    tr = np.trace(eps, axis1=1, axis2=2)
    sig = 2 * mu_t[:, None, None] * eps + (lam_t * tr)[:, None, None] * np.eye(3)
    return sig, eps


def surface_stress(mesh: TetMesh, stress: np.ndarray):
    """In-plane principal stresses on each ``top`` face, from the tet under it."""
    tid = mesh.tag_ids.get("top")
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
    node = m.tets.T.ravel()  # vertex k of every tet, k-major: (4 nt,)
    offset = np.tile(c, (4, 1)) - m.points[node]  # centroid of each tet around each of its nodes
    d2 = np.bincount(node, weights=(offset**2).sum(axis=1), minlength=n)
    cnt = np.bincount(node, minlength=n)
    scale = np.sqrt(d2 / np.maximum(cnt, 1)) + 1e-300
    q = np.empty((len(node), 4))
    q[:, 0] = 1.0
    q[:, 1:] = offset / scale[node][:, None]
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
    for k, (p, e) in enumerate(zip(pts, elems, strict=True)):  # a loop over a few probe points
        X = fe_mesh.mapping().invF(p[:, None, None], tind=np.array([e]))[:, 0, :]
        sub = skfem.Basis(fe_mesh, res.basis.elem, elements=np.array([e]), quadrature=(X, np.ones(1)))
        gm = np.asarray(sub.interpolate(res.u).grad)[:, :, 0, 0]
        eps = 0.5 * (gm + gm.T)
        out[k] = 2 * mu_t[e] * eps + lam_t[e] * np.trace(eps) * np.eye(3)
    return out
