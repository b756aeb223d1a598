"""Helpers shared by the format modules: provenance as JSON, meshio conversion."""

from __future__ import annotations

import json

import numpy as np

from terramesh.errors import InputError
from terramesh.records import DEFAULT_MATERIALS, TAGS, TetMesh, from_provenance


def meta_json(mesh: TetMesh) -> str:
    """Provenance and names as one JSON document (stored in every format that can hold it)."""
    return json.dumps(
        {"meta": mesh.provenance(), "tag_names": mesh.tag_names, "material_names": mesh.material_names}, sort_keys=True, default=_default
    )


def crs_wkt(mesh: TetMesh) -> str:
    """The mesh's CRS as WKT, or "" when unknown."""
    return mesh.crs.to_wkt() if mesh.crs is not None else ""


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    return str(o)


def parse_meta(text: str | None) -> dict:
    """Keyword arguments of :class:`TetMesh` (``tag_names``, ``material_names``, ``crs``,
    ``lattice``, ``faults``, ``meta``) from :func:`meta_json` output (defaults if absent)."""
    if not text:
        return {"tag_names": dict(TAGS), "material_names": dict(DEFAULT_MATERIALS), **from_provenance(None)}
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"expected terramesh provenance as JSON in the file, found invalid JSON ({exc})") from None
    return {
        "tag_names": {int(k): v for k, v in d.get("tag_names", TAGS).items()},
        "material_names": {int(k): v for k, v in d.get("material_names", DEFAULT_MATERIALS).items()},
        **from_provenance(d.get("meta")),
    }


def from_meshio(m, path, tag_key=None, mat_key=None, meta_text=None) -> TetMesh:
    """Build a TetMesh from a meshio Mesh holding ``tetra`` and (optionally) ``triangle`` blocks."""
    tets, mats, faces, ftags = [], [], [], []
    for i, block in enumerate(m.cells):
        data = {k: np.asarray(v[i]).ravel() for k, v in m.cell_data.items()}
        if block.type == "tetra":
            tets.append(block.data)
            mats.append(data.get(mat_key, np.ones(len(block.data))) if mat_key else np.ones(len(block.data)))
        elif block.type == "triangle":
            faces.append(block.data)
            ftags.append(data.get(tag_key, np.zeros(len(block.data))) if tag_key else np.zeros(len(block.data)))
    if not tets:
        raise InputError(f"expected linear tetrahedra in '{path}', found cell types {[c.type for c in m.cells]}")
    return TetMesh(
        np.asarray(m.points, dtype=np.float64),
        np.concatenate(tets),
        np.concatenate(mats).astype(np.int32),
        np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
        np.concatenate(ftags).astype(np.int32) if ftags else np.zeros(0, np.int32),
        **parse_meta(meta_text),
    )


def distinct_ids(values: np.ndarray) -> list[int]:
    """The distinct ids in ``values``, ascending: a count, not a sort of every tet's id (a
    sort of millions of material ids was a third of a .msh write)."""
    if not len(values):
        return []
    lo, hi = int(values.min()), int(values.max())
    if lo == hi:  # (one material: the common case, two reductions)
        return [lo]
    if lo >= 0:
        return np.flatnonzero(np.bincount(values)).tolist()
    return np.unique(values).tolist()
