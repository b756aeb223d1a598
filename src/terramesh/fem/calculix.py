"""A complete CalculiX (Abaqus-syntax) deck for gravity loading, and its results read back.

The deck is the mesh of :mod:`terramesh.export.inp` (nodes, C3D4 elements, material element
sets, tag node sets and surfaces) followed by one ``*MATERIAL`` (``*ELASTIC``, ``*DENSITY``)
and ``*SOLID SECTION`` per material, ``*BOUNDARY`` node by node (every DOF terramesh holds,
with its value), and one ``*STATIC`` step with the tractions as ``*CLOAD`` nodal forces
(terramesh's consistent loads) and ``*DLOAD`` ``GRAV`` on every element, writing displacements and stresses to the ``.frd`` (``*NODE FILE``,
``*EL FILE``) and to the ``.dat`` (``*NODE PRINT``, ``*EL PRINT``), which :func:`read_dat`
parses. Units are SI (m, Pa, kg/m³), as the mesh.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from terramesh.errors import InputError
from terramesh.export import check_writable, inp
from terramesh.fem.config import FeConfig
from terramesh.records import TetMesh


def deck_keywords(mesh: TetMesh, config: FeConfig) -> str:
    """The model and step keywords that follow the mesh part of the deck: materials and
    sections, every held DOF with its value (``*BOUNDARY``: fixed, rollers, prescribed
    displacements, the tectonic strain's wall displacements, the pins of a confined block),
    the tractions of the boundary tables and of ``confined`` tags as the nodal forces
    terramesh assembles for them (``*CLOAD``: the same consistent loads, so the two solvers
    solve the same discrete problem), and gravity (``*DLOAD GRAV``)."""
    if config.degree != 1:
        raise InputError(f"expected degree 1 for a C3D4 CalculiX deck, found {config.degree}")
    import skfem

    from terramesh.fem.assemble import constraints, traction_load
    from terramesh.fem.solve import config_tractions

    lines = []
    for mid in np.unique(mesh.materials).tolist():
        name = mesh.material_names.get(int(mid), f"material_{mid}")
        rho, young, nu = config.material(name)
        sname = inp.set_name(name)
        lines += [
            f"*MATERIAL, NAME={sname}",
            "*ELASTIC",
            f"{young:.10g}, {nu:.10g}",
            "*DENSITY",
            f"{rho:.10g}",
            f"*SOLID SECTION, ELSET={sname}, MATERIAL={sname}",
        ]
    fe_mesh = skfem.MeshTet(np.ascontiguousarray(mesh.points.T, dtype=np.float64), np.ascontiguousarray(mesh.tets.T, dtype=np.int64))
    elem = skfem.ElementVector(skfem.ElementTetP1())
    basis = skfem.Basis(fe_mesh, elem, intorder=1)
    held, values = constraints(basis, None, mesh, config)
    node_of = np.empty(basis.N, np.int64)
    comp_of = np.empty(basis.N, np.int64)
    for c in range(3):
        node_of[basis.nodal_dofs[c]] = np.arange(mesh.n_points)
        comp_of[basis.nodal_dofs[c]] = c
    lines.append("*BOUNDARY")
    lines += [f"{n + 1}, {c + 1}, {c + 1}, {inp.number(v)}" for n, c, v in zip(node_of[held], comp_of[held], values, strict=True)]
    lines.append("*STEP")
    lines.append("*STATIC")
    f = traction_load(mesh, config, config_tractions(mesh, config), fe_mesh, elem)
    if np.ndim(f) and np.any(f):
        lines.append("*CLOAD")
        nz = np.flatnonzero(f)
        lines += [f"{n + 1}, {c + 1}, {inp.number(v)}" for n, c, v in zip(node_of[nz], comp_of[nz], f[nz], strict=True)]
    if config.gravity > 0:
        lines += ["*DLOAD", f"EALL, GRAV, {config.gravity:.10g}, 0., 0., -1."]
    lines += [
        "*NODE FILE",
        "U",
        "*EL FILE",
        "S, E",
        "*NODE PRINT, NSET=NALL",
        "U",
        "*EL PRINT, ELSET=EALL",
        "S",
        "*END STEP",
        "",
    ]
    return "\n".join(lines)


def write_deck(mesh: TetMesh, path: str | Path, config: FeConfig | None = None, *, overwrite: bool = False) -> list[Path]:
    """Write a runnable CalculiX deck (``ccx -i <stem>``) for gravity loading of ``mesh``."""
    path = Path(path)
    if path.suffix.lower() != ".inp":
        raise InputError(f"expected a CalculiX deck ending in .inp, found '{path.name}'")
    check_writable(path, overwrite)
    deck = deck_keywords(mesh, config or FeConfig())
    return inp.write(mesh, path, overwrite=overwrite, deck=deck.encode("ascii"))


def read_dat(path: str | Path, n_points: int, n_tets: int) -> tuple[np.ndarray, np.ndarray]:
    """Displacements (n_points, 3) and element stresses (n_tets, 3, 3) from CalculiX's
    ``.dat`` of a deck by :func:`write_deck` (the last step's values; C3D4 has one
    integration point). CalculiX orders stress sxx, syy, szz, sxy, sxz, syz."""
    text = Path(path).read_text(errors="replace")
    blocks = re.split(r"\n\s*(displacements|stresses) \(", text)
    u = np.full((n_points, 3), np.nan)
    s = np.full((n_tets, 3, 3), np.nan)
    for kind, body in zip(blocks[1::2], blocks[2::2], strict=True):
        rows = [ln.split() for ln in body.splitlines()[1:] if ln.strip()]
        rows = [r for r in rows if _numeric(r)]
        a = np.array(rows, float) if rows else np.zeros((0, 8))
        if kind == "displacements" and len(a):
            u[a[:, 0].astype(int) - 1] = a[:, 1:4]
        elif len(a):
            e = a[:, 0].astype(int) - 1
            sxx, syy, szz, sxy, sxz, syz = a[:, 2:8].T
            s[e] = np.stack([np.stack([sxx, sxy, sxz], -1), np.stack([sxy, syy, syz], -1), np.stack([sxz, syz, szz], -1)], -2)
    if np.isnan(u).any() or np.isnan(s).any():
        raise InputError(
            f"expected displacements of all {n_points} nodes and stresses of all {n_tets} elements in "
            f"'{path}', found {int(np.isnan(u[:, 0]).sum())} nodes and {int(np.isnan(s[:, 0, 0]).sum())} "
            "elements missing"
        )
    return u, s


def _numeric(row) -> bool:
    try:
        [float(v) for v in row]
        return True
    except ValueError:
        return False
