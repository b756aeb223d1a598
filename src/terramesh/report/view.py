"""What the plan-view figures share: the top faces, the top resampled with its hillshade, the
fault traces — computed once per report (:func:`plan_view`)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from terramesh.check.topology import outer_faces, triangle_edges
from terramesh.errors import InputError
from terramesh.records import FAULT_TAG_BASE, TetMesh

log = logging.getLogger(__name__)


def top_faces(mesh: TetMesh):
    """The ``top`` faces; for a mesh without tags (e.g. from another mesher), its outer faces
    facing upwards (outward normal within 78° of +z)."""
    top = mesh.boundary_faces[mesh.face_tags == mesh.tag_ids.get("top", -1)]  # (by name, as the file gives it)
    if len(top):
        return top
    outer = outer_faces(mesh.tets)
    p = mesh.points[outer]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    up = outer[n[:, 2] > 0.2 * np.linalg.norm(n, axis=1)]
    if not len(up):
        raise InputError("expected a mesh with a 'top' surface (tagged, or outer faces facing up), found none")
    log.warning("no 'top' tag in the mesh: its upward-facing outer faces are shown as the top")
    return up


def _fault_traces(mesh: TetMesh, top: np.ndarray) -> dict:
    """Top edges of each fault surface: {name: (k, 2, 2) segments in xy}."""
    top_nodes = np.zeros(mesh.n_points, bool)
    top_nodes[top.ravel()] = True
    out = {}
    for tag, name in mesh.tag_names.items():
        if tag < FAULT_TAG_BASE:
            continue
        F = mesh.boundary_faces[mesh.face_tags == tag]
        e = triangle_edges(F)
        e = e[top_nodes[e].all(axis=1)]
        out[name] = mesh.points[e][:, :, :2]
    return out


@dataclass(frozen=True)
class PlanView:
    """What the plan-view figures share, computed once per report.

    top : (m, 3) top faces; x, y : grid axes (km); Z : (ny, nx) elevation (m, NaN outside);
    shade : (ny, nx) hillshade; traces : {fault tag name: (k, 2, 2) xy segments (m)}
    """

    top: np.ndarray
    x: np.ndarray
    y: np.ndarray
    Z: np.ndarray
    shade: np.ndarray
    traces: dict


def plan_view(mesh: TetMesh) -> PlanView:
    top = top_faces(mesh)
    return PlanView(top, *_hillshade_grid(mesh.points, top), _fault_traces(mesh, top))


def _hillshade_grid(P, top, n=400):
    """The top surface resampled on a regular grid (km), with its hillshade."""
    import matplotlib.tri as mtri
    from matplotlib.colors import LightSource

    x = np.linspace(P[:, 0].min() / 1e3, P[:, 0].max() / 1e3, n)
    y = np.linspace(P[:, 1].min() / 1e3, P[:, 1].max() / 1e3, max(2, int(n * np.ptp(P[:, 1]) / max(np.ptp(P[:, 0]), 1))))
    X, Y = np.meshgrid(x, y)
    if len(top) > X.size / 4:
        # Triangles smaller than two pixels: each pixel takes its nearest top node (a KD-tree
        # query; matplotlib's triangle finder took seconds on a few hundred thousand), none
        # farther than two typical edges (outside the surface: NaN).
        from scipy.spatial import cKDTree

        nodes = np.unique(top)
        dist, near = cKDTree(P[nodes, :2] / 1e3).query(np.column_stack([X.ravel(), Y.ravel()]))
        edge = float(np.median(np.linalg.norm(P[top[:, 1], :2] - P[top[:, 0], :2], axis=1))) / 1e3
        Z = np.where(dist <= 2.0 * edge, P[nodes[near], 2], np.nan).reshape(X.shape)
    else:
        tri = mtri.Triangulation(P[:, 0] / 1e3, P[:, 1] / 1e3, top)
        Z = mtri.LinearTriInterpolator(tri, P[:, 2])(X, Y).filled(np.nan)
    dx = (x[1] - x[0]) * 1e3
    ls = LightSource(azdeg=315, altdeg=45)
    shade = ls.hillshade(np.nan_to_num(Z, nan=np.nanmean(Z)), vert_exag=2.0, dx=dx, dy=dx)
    return x, y, Z, shade
