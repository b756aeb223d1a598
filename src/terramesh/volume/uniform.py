"""The uniform column lattice (the paper's): fill the shell with linear tetrahedra on node columns.

Every surface node ``c`` owns a column of ``L + 1`` nodes, one per interface of the
:class:`~terramesh.volume.layering.Layering`, numbered ``c * (L + 1) + k`` (k = 0 at the top).
Each surface triangle and layer make a prism, split into three tetrahedra by the
lowest-global-index rule (:func:`terramesh.volume.prisms.split_prisms`).

Why every tet is positive by construction: each tet of a column prism has two vertices on one
vertical column edge and one on each of the other two columns, so its volume is
``area_xy(triangle) * h / 3`` with ``h`` the vertical layer thickness on that edge. Surface
triangles are counter-clockwise from above and layer thicknesses are positive
(:mod:`terramesh.volume.layering`), so every volume is positive — on any relief.
"""

from __future__ import annotations

import logging

import numpy as np

from terramesh._version import __version__
from terramesh.errors import MeshingError
from terramesh.records import DEFAULT_MATERIALS, Lattice, TetMesh, index_dtype, one_material
from terramesh.volume.prisms import split_prisms
from terramesh.volume.shell import Shell, shell_faces

log = logging.getLogger(__name__)


def tetrahedralize(shell: Shell, *, materials: dict | None = None) -> TetMesh:
    """Fill a shell with the column lattice.

    Parameters
    ----------
    shell : Shell
        From :func:`terramesh.volume.shell.close_shell`; its surface and layering define the lattice.
    materials : dict[int, str], optional
        Material names; the whole block is material ``1`` (default name ``rock``).

    Returns
    -------
    TetMesh
        ``n_top * (L + 1)`` nodes and ``3 * L * m_top`` tets; boundary faces are exactly the
        shell's triangles (same geometry, same tags, outward).
    """
    surface, lay = shell.surface, shell.layering
    L = lay.n_layers
    n = len(surface.points)
    n_nodes = n * (L + 1)
    idt = index_dtype(n_nodes)
    Z = lay.elevations(surface.points[:, 2])  # (n, L + 1)
    if np.any(np.diff(Z, axis=1) >= 0):
        raise MeshingError("expected layer interfaces strictly decreasing down every column")
    points = np.empty((n_nodes, 3))
    points[:, :2] = np.repeat(surface.points[:, :2], L + 1, axis=0)
    points[:, 2] = Z.ravel()

    # The split depends only on the order of a prism's six ids. Prism (t, k) is prism (t, 0)
    # with every id + k, and since ids of different columns differ by at least L + 1, adding
    # k never changes their order: the tets of layer k are exactly those of layer 0 plus k.
    # So the rule is applied once, to layer 0, and the other layers are shifted copies.
    base = surface.triangles.astype(idt) * (L + 1)  # column base ids, (m, 3)
    m = len(base)
    layer0 = split_prisms(np.concatenate([base + 1, base], axis=1))  # (3 m, 4)
    tets = np.empty((L, 3 * m, 4), dtype=idt)
    for k in range(L):  # L shifted copies (a loop over layers, not cells)
        np.add(layer0, idt.type(k), out=tets[k])
    tets = tets.reshape(-1, 4)

    cols, levels, tags = shell_faces(surface, L)
    faces = (cols * (L + 1) + levels).astype(idt)
    mat_names = dict(materials or DEFAULT_MATERIALS)
    lattice = Lattice(
        "uniform",
        {
            "layers": L,
            "depths": lay.depths.tolist(),
            "flatten_depth": lay.flatten_depth,
            "z_ref": lay.z_ref,
            "z_bottom": lay.z_bottom,
            "columns": n,
        },
    )
    mesh = TetMesh(
        points,
        tets,
        one_material(len(tets)),
        faces,
        tags,
        dict(shell.tag_names),
        mat_names,
        crs=surface.crs,
        lattice=lattice,
        meta={"terramesh_version": __version__},
    )
    log.info("lattice: %d nodes, %d tets (%d columns x %d layers)", mesh.n_points, mesh.n_tets, n, L)
    return mesh
