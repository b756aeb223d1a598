"""The record of an FE solve (:func:`terramesh.fem.solve`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terramesh.fem.config import FeConfig
from terramesh.records import TetMesh


@dataclass(frozen=True)
class FeResult:
    """Solution of :func:`solve`.

    displacement : (n_points, 3) float64, m, at the mesh nodes
    stress, strain : (n_tets, 3, 3) float64, Pa and 1, mean over each tet (tension positive)
    principal : (n_tets, 3) principal stresses ascending (most compressive first), Pa
    top_faces : (n_top,) indices into ``mesh.boundary_faces`` of the ``top`` faces
    surface_stress : (n_top, 2) on those faces, the mean of their nodes' surface-parallel
        principal stresses (ascending), Pa
    summary : dict, the JSON summary (see :func:`summarise`)
    reference : (n_tets, 3, 3) or None, the reference state at the tet centroids (Pa) when
        ``config.reference`` is not "none"
    nodal_stress : (n_points, 3, 3), Pa — recovered (P1) or the P2 field averaged at the nodes
    column : the :class:`~terramesh.fem.column.GravityColumn` the DOF vector ``u`` is
        relative to (``displacement`` and the stresses include it)
    surface_nodes : (k,) the ``top`` nodes; surface_nodal : (k, 2) the surface-parallel
        principal stresses there (ascending, Pa); surface_azimuth : (k,) azimuth of the most
        compressive one (degrees clockwise from grid north, [0, 180))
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
    reference: np.ndarray | None = field(repr=False, default=None)
    nodal_stress: np.ndarray | None = field(repr=False, default=None)
    surface_nodes: np.ndarray | None = field(repr=False, default=None)
    surface_nodal: np.ndarray | None = field(repr=False, default=None)
    surface_azimuth: np.ndarray | None = field(repr=False, default=None)
    # The gravity column the DOF vector ``u`` is relative to (fem/column.py).
    column: object = field(repr=False, default=None)
