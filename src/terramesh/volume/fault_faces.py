"""Faults as tagged internal faces of a column lattice: the vertical quads under trace edges."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from terramesh.errors import InputError, MeshingError
from terramesh.records import FAULT_TAG_BASE, FaultSurface, TetMesh
from terramesh.volume.prisms import wall_faces


def fault_tag_name(name: str) -> str:
    """Tag name of a fault: ``fault_<name>``, with characters other than letters, digits
    and ``_`` replaced by ``_`` (valid in every exported format)."""
    return "fault_" + re.sub(r"[^A-Za-z0-9_]", "_", name)


def tag_faults(mesh: TetMesh, surface, layering, faults) -> TetMesh:
    """Add each vertical fault as tagged internal faces of a uniform column lattice.

    Under every surface edge along a trace (``surface.fault_edges``) the lattice's vertical
    quads, split by the lowest-index rule exactly as the prisms on both sides split them, are
    internal faces of the mesh; those of the layers within the fault's depth extent are
    appended to ``boundary_faces`` with tag ``FAULT_TAG_BASE + i`` named
    :func:`fault_tag_name`. Each edge is oriented along the trace's overall strike (first to
    last point), so every face of a fault has its normal on the same side (to the right of
    the strike, GEM's dip side): ``+`` side = where the normals point.
    """
    L = layering.n_layers
    faces, tags = [mesh.boundary_faces], [mesh.face_tags]
    names = dict(mesh.tag_names)
    for i, f in enumerate(faults):
        e = oriented_trace_edges(surface, f)
        n_f = L if f.depth is None else max(1, int(np.searchsorted(layering.depths, f.depth, side="right")) - 1)
        n_f = min(n_f, L)
        tag = FAULT_TAG_BASE + i
        cols, levels, _ = wall_faces(e, np.full(len(e), tag, np.int32), n_f)
        faces.append((cols * (L + 1) + levels).astype(mesh.tets.dtype))
        tags.append(np.full(len(cols), tag, np.int32))
        names[tag] = fault_tag_name(f.name)
    return replace(
        mesh, boundary_faces=np.concatenate(faces), face_tags=np.concatenate(tags), tag_names=names, faults=fault_surfaces(faults)
    )


def oriented_trace_edges(surface, f) -> np.ndarray:
    """The surface edges along a vertical fault's trace, (k, 2), each oriented along the trace's
    overall strike (first to last point), so that every face under them has its normal on the
    same side (to the right of the strike, GEM's dip side)."""
    e = np.asarray(surface.fault_edges.get(f.name, np.zeros((0, 2))), np.int64)
    if f.dip != 90.0:
        raise InputError(f"expected vertical faults in the column lattice, found dip {f.dip:g}° for '{f.name}'")
    if len(e) == 0:
        raise MeshingError(f"expected surface edges along fault '{f.name}', found none")
    xy = surface.points[:, :2]
    strike = f.parts[0][-1] - f.parts[0][0]
    flip = (xy[e[:, 1]] - xy[e[:, 0]]) @ strike < 0
    return np.where(flip[:, None], e[:, ::-1], e)


def fault_surfaces(faults) -> tuple[FaultSurface, ...]:
    """The :class:`~terramesh.records.FaultSurface` record of each meshed fault."""
    return tuple(FaultSurface(f.name, fault_tag_name(f.name), f.dip, f.depth, f.length) for f in faults)
