"""A mesh described in numbers: counts, bounds, volume, tags, materials, CRS, provenance."""

from __future__ import annotations

import numpy as np

from terramesh.check.geometry import total_volume
from terramesh.records import TetMesh


def partition_info(parts: np.ndarray | None) -> dict | None:
    """Tets per part and the imbalance (largest part over the mean, minus 1) of a partition."""
    if parts is None:
        return None
    sizes = np.bincount(np.asarray(parts))
    return {"count": int(len(sizes)), "tets": sizes.tolist(), "imbalance": float(sizes.max() / sizes.mean() - 1) if len(sizes) else 0.0}


def partition_line(info: dict | None) -> list[str]:
    """The summary line of :func:`partition_info` (none for a whole mesh)."""
    if not info:
        return []
    t = info["tets"]
    return [f"  partitions {info['count']}: {min(t):,} .. {max(t):,} tets per part ({100 * info['imbalance']:.1f} % over the mean)"]


def mesh_info(mesh: TetMesh, parts: np.ndarray | None = None) -> dict:
    """Counts, bounds, volume, tags and CRS of a mesh (and its partition, if given), JSON-ready."""
    lo, hi = mesh.bounds()
    vol, _, _ = total_volume(mesh.points, mesh.tets)
    tags, counts = np.unique(mesh.face_tags, return_counts=True)
    mats, mcounts = np.unique(mesh.materials, return_counts=True)
    return {
        "nodes": mesh.n_points,
        "tets": mesh.n_tets,
        "boundary_faces": int(len(mesh.boundary_faces)),
        "bounds": {"min": lo.tolist(), "max": hi.tolist()},
        "volume_m3": vol,
        "tags": {mesh.tag_names.get(int(t), str(t)): {"id": int(t), "faces": int(c)} for t, c in zip(tags, counts, strict=True)},
        "materials": {mesh.material_names.get(int(m), str(m)): {"id": int(m), "tets": int(c)} for m, c in zip(mats, mcounts, strict=True)},
        "crs": mesh.crs.to_string() if mesh.crs is not None else None,
        "crs_wkt": mesh.crs.to_wkt() if mesh.crs is not None else None,
        "lattice": mesh.lattice.kind if mesh.lattice is not None else None,
        "faults": [f.name for f in mesh.faults],
        "source": mesh.meta.get("source"),
        "source_sha256": mesh.meta.get("source_sha256"),
        "terramesh_version": mesh.meta.get("terramesh_version"),
        "parameters": mesh.meta.get("parameters"),
        "partitions": partition_info(parts),
    }
