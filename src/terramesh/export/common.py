"""Helpers shared by the format modules: provenance as JSON, meshio conversion."""

from __future__ import annotations

import json

import numpy as np

from ..errors import InputError
from ..mesh import TAGS, TetMesh


def meta_json(mesh: TetMesh) -> str:
    """Provenance and names as one JSON document (stored in every format that can hold it)."""
    return json.dumps({"meta": mesh.meta, "tag_names": mesh.tag_names, "material_names": mesh.material_names},
                      sort_keys=True, default=_default)


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    return str(o)


def parse_meta(text: str | None) -> tuple[dict, dict, dict]:
    """(meta, tag_names, material_names) from :func:`meta_json` output (defaults if absent)."""
    if not text:
        return {}, dict(TAGS), {1: "rock"}
    d = json.loads(text)
    return (d.get("meta", {}), {int(k): v for k, v in d.get("tag_names", TAGS).items()},
            {int(k): v for k, v in d.get("material_names", {1: "rock"}).items()})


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
    meta, tag_names, mat_names = parse_meta(meta_text)
    return TetMesh(np.asarray(m.points, dtype=np.float64), np.concatenate(tets), np.concatenate(mats).astype(np.int32),
                   np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
                   np.concatenate(ftags).astype(np.int32) if ftags else np.zeros(0, np.int32),
                   tag_names, mat_names, meta)
