"""FE results as fields of the mesh's ``.vtu`` and its ``_faces.vtu`` (ParaView-ready) and as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from terramesh.errors import InputError, OutputExistsError
from terramesh.export import atomic, check_writable, vtu
from terramesh.fem.result import FeResult

#: ParaView's order of a symmetric tensor's six components.
VOIGT = ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2))


def to_voigt(t: np.ndarray) -> np.ndarray:
    """(k, 3, 3) symmetric tensors -> (k, 6) in ParaView's order XX, YY, ZZ, XY, YZ, XZ."""
    return np.stack([t[:, i, j] for i, j in VOIGT], axis=1)


def fields(res: FeResult) -> tuple[dict, dict, dict]:
    """(point_data, cell_data, face_data) of a result: displacement (m) at nodes; per tet
    stress and strain (6 components), principal stresses (ascending), mean stress and von
    Mises equivalent stress (Pa); on the ``top`` faces the in-plane principal stresses (Pa,
    NaN on the other faces)."""
    m = res.mesh
    nf = len(m.boundary_faces)
    s = res.stress
    mean = np.trace(s, axis1=1, axis2=2) / 3.0
    dev = s - mean[:, None, None] * np.eye(3)
    von_mises = np.sqrt(1.5 * np.einsum("kij,kij->k", dev, dev))
    surf = np.full((nf, 2), np.nan)
    surf[res.top_faces] = res.surface_stress
    point = {"displacement": res.displacement}
    if res.surface_nodal is not None:
        # On the surface, at the surface: the top faces carry the mean of their nodes' values.
        at = np.full((m.n_points, 2), np.nan)
        at[res.surface_nodes] = res.surface_nodal
        az = np.full(m.n_points, np.nan)
        az[res.surface_nodes] = res.surface_azimuth
        point.update(
            stress_nodal=to_voigt(res.nodal_stress),
            surface_parallel_stress_min=at[:, 0],
            surface_parallel_stress_max=at[:, 1],
            surface_parallel_stress_min_azimuth=az,
        )
    cell = {
        "stress": to_voigt(s),
        "strain": to_voigt(res.strain),
        "principal_stress": res.principal,
        "mean_stress": mean,
        "von_mises_stress": von_mises,
    }
    face = {"surface_stress_min": surf[:, 0], "surface_stress_max": surf[:, 1]}
    if res.reference is not None:
        # Named for what it is: the total stress minus the reference state (gravity's far field).
        cell[f"stress_minus_{res.config.reference}"] = to_voigt(s - res.reference)
        cell[f"reference_stress_{res.config.reference}"] = to_voigt(res.reference)
    return point, cell, face


def default_summary_path(path: Path) -> Path:
    """The JSON summary beside a result: r.vtu -> r.fe.json; jacksboro.fe.vtu -> jacksboro.fe.json."""
    path = Path(path)
    return path.with_suffix(".json") if path.stem.endswith(".fe") else path.with_suffix(".fe.json")


def check_outputs(path: str | Path, summary_path: str | Path | None = None, *, overwrite: bool = False) -> Path:
    """Fail before solving if the result files cannot be written; returns the summary path."""
    path = Path(path)
    if path.suffix.lower() != ".vtu":
        raise InputError(f"expected an FE output ending in .vtu, found '{path.name}'")
    summary_path = Path(summary_path) if summary_path is not None else default_summary_path(path)
    check_writable(path, overwrite)
    if summary_path.exists() and not overwrite:
        raise OutputExistsError(f"expected a new output file, found an existing '{summary_path}'; pass --overwrite to replace it")
    return summary_path


def write_result(res: FeResult, path: str | Path, *, overwrite: bool = False, summary_path: str | Path | None = None):
    """Write the mesh with the result fields to ``path`` (.vtu) and the summary to
    ``summary_path`` (default: ``path`` with ``.fe.json``). Returns the files written."""
    path = Path(path)
    summary_path = check_outputs(path, summary_path, overwrite=overwrite)
    point, cell, face = fields(res)
    files = vtu.write(res.mesh, path, overwrite=overwrite, point_data=point, cell_data=cell, face_data=face)
    with atomic(summary_path, overwrite) as tmp:
        Path(tmp).write_text(json.dumps(res.summary, indent=2) + "\n", encoding="utf-8")
    return files + [summary_path]
