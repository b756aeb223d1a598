"""A complete CalculiX (Abaqus-syntax) deck for gravity loading, and its results read back.

The deck is the mesh of :mod:`terramesh.export.inp` (nodes, C3D4 elements — C3D10 with their
mid-edge nodes for ``degree = 2`` —, material element
sets, tag node sets and surfaces) followed by one ``*MATERIAL`` (``*ELASTIC``, ``*DENSITY``)
and ``*SOLID SECTION`` per material, the gravity column terramesh solves around as an initial
stress (``*INITIAL CONDITIONS, TYPE=STRESS`` at every integration point: see
:mod:`terramesh.fem.column`), ``*BOUNDARY`` node by node (every DOF terramesh holds, with its
value relative to the column), and one ``*STATIC`` step with the tractions as ``*CLOAD`` nodal forces
(terramesh's consistent loads) and ``*DLOAD`` ``GRAV`` on every element, writing displacements and stresses to the ``.frd`` (``*NODE FILE``,
``*EL FILE``) and to the ``.dat`` (``*NODE PRINT``, ``*EL PRINT``), which :func:`read_dat`
parses. Units are SI (m, Pa, kg/m³), as the mesh. CalculiX's stresses ``S`` are then the total
stress and its displacements ``U`` are relative to the column: add ``w(z)`` (the deck's header
comment gives it; :func:`deck_column`) for the total displacement.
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
    terramesh assembles for them (``*CLOAD``: the same consistent loads, a pinned block's basal
    balance included, so the two solvers solve the same discrete problem), and gravity
    (``*DLOAD GRAV``)."""
    from terramesh.fem.assemble import _EdgeIndex, balancing_load, constraints, gravity_load, material_arrays, traction_load
    from terramesh.fem.solve import column_shifted, config_tractions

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
    fe_mesh, basis, elem, edges = _fe_space(mesh, config)
    index = _EdgeIndex(fe_mesh) if edges is not None else None
    held, values = constraints(basis, index, mesh, config)
    column, lam, mu = deck_column(mesh, config)
    values = column_shifted(basis, column, held, values)  # displacements relative to the column
    lines += [
        "** Initial stress: the gravity column terramesh solves around (terramesh.fem.column); S is the",
        "** total stress, U the displacement relative to the column: add (0, 0, w(z)) with",
        f"** w(z) = -k ((z0 z - z^2 / 2) - (z0 zb - zb^2 / 2)), k = {column.k:.17g} /m, z0 = {column.z0:.17g} m, zb = {column.zb:.17g} m",
        *_initial_stress(mesh, config, column, lam, mu),
    ]
    node_of = np.empty(basis.N, np.int64)
    comp_of = np.empty(basis.N, np.int64)
    for c in range(3):
        node_of[basis.nodal_dofs[c]] = np.arange(mesh.n_points)
        comp_of[basis.nodal_dofs[c]] = c
        if edges is not None:  # P2: the mid-edge nodes follow the vertices, in skfem's edge order
            node_of[basis.edge_dofs[c]] = mesh.n_points + np.arange(basis.edge_dofs.shape[1])
            comp_of[basis.edge_dofs[c]] = c
    lines.append("*BOUNDARY")
    lines += [f"{n + 1}, {c + 1}, {c + 1}, {inp.number(v)}" for n, c, v in zip(node_of[held], comp_of[held], values, strict=True)]
    lines.append("*STEP")
    lines.append("*STATIC")
    f = traction_load(mesh, config, config_tractions(mesh, config), basis)
    # A pinned block's basal balance, as terramesh's solve adds it (fem.assemble.balancing_load)
    weight = gravity_load(basis, material_arrays(mesh, config)[2], config.gravity)
    extra, _ = balancing_load(mesh, config, basis, index, f + weight)
    f = f + extra if extra is not None else f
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


def deck_column(mesh: TetMesh, config: FeConfig):
    """(the :class:`~terramesh.fem.column.GravityColumn` the deck's displacements are relative
    to, per-tet lambda, mu): the same as ``terramesh fe`` solves around."""
    from terramesh.fem.assemble import material_arrays
    from terramesh.fem.column import gravity_column

    lam, mu, rho = material_arrays(mesh, config)
    return gravity_column(mesh, lam, mu, rho, config.gravity), lam, mu


#: CalculiX's integration points of C3D10 (its 4-point rule, natural coordinates of nodes 2, 3, 4).
C3D10_POINTS = np.array(
    [
        [0.138196601125011] * 3,
        [0.585410196624968, 0.138196601125011, 0.138196601125011],
        [0.138196601125011, 0.585410196624968, 0.138196601125011],
        [0.138196601125011, 0.138196601125011, 0.585410196624968],
    ]
)


def _initial_stress(mesh: TetMesh, config: FeConfig, column, lam, mu) -> list[str]:
    """``*INITIAL CONDITIONS, TYPE=STRESS``: the gravity column's stress at every integration
    point (C3D4: the centroid; C3D10: its four points), sxx syy szz sxy sxz syz."""
    if column.k == 0:
        return []
    P = mesh.points[mesh.tets]  # (n, 4, 3)
    if config.degree == 1:
        X = P.mean(axis=1)[:, None]
    else:
        L = np.column_stack([1 - C3D10_POINTS.sum(axis=1), C3D10_POINTS])  # (4 points, 4 nodes)
        X = np.einsum("qa,tai->tqi", L, P)
    S = column.stress(X, lam[:, None], mu[:, None])  # (n, q, 3, 3)
    e = np.repeat(np.arange(1, mesh.n_tets + 1), X.shape[1])
    q = np.tile(np.arange(1, X.shape[1] + 1), mesh.n_tets)
    S = S.reshape(-1, 3, 3)
    lines = ["*INITIAL CONDITIONS, TYPE=STRESS"]
    lines += [
        f"{a}, {b}, {inp.number(x)}, {inp.number(y)}, {inp.number(z)}, 0., 0., 0."
        for a, b, x, y, z in zip(e, q, S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], strict=True)
    ]
    return lines


def _fe_space(mesh: TetMesh, config: FeConfig):
    """(scikit-fem mesh, vector basis, element, edges (k, 2) or None) of the deck's degree."""
    from terramesh.fem.assemble import fe_space

    fe_mesh, _, basis = fe_space(mesh, config.degree)
    return fe_mesh, basis, basis.elem, (fe_mesh.edges.T.copy() if config.degree == 2 else None)


def _tet_edges(fe_mesh, tets: np.ndarray) -> np.ndarray:
    """(n_tets, 6): scikit-fem's edge number of each tet's C3D10 edge pair."""
    from terramesh.export.inp import C3D10_EDGES
    from terramesh.fem.assemble import _EdgeIndex

    index = _EdgeIndex(fe_mesh)
    pairs = tets[:, C3D10_EDGES].reshape(-1, 2)
    return index(pairs).reshape(len(tets), 6)


def write_deck(mesh: TetMesh, path: str | Path, config: FeConfig | None = None, *, overwrite: bool = False) -> list[Path]:
    """Write a runnable CalculiX deck (``ccx -i <stem>``) for gravity loading of ``mesh``."""
    path = Path(path)
    if path.suffix.lower() != ".inp":
        raise InputError(f"expected a CalculiX deck ending in .inp, found '{path.name}'")
    check_writable(path, overwrite)
    config = config or FeConfig()
    deck = deck_keywords(mesh, config)
    quadratic = None
    if config.degree == 2:  # C3D10: the mid-edge nodes, numbered as the deck's P2 DOFs are
        fe_mesh, _, _, edges = _fe_space(mesh, config)
        quadratic = (edges, _tet_edges(fe_mesh, np.asarray(mesh.tets)))
    return inp.write(mesh, path, overwrite=overwrite, deck=deck.encode("ascii"), quadratic=quadratic)


def read_dat(path: str | Path, n_points: int, n_tets: int) -> tuple[np.ndarray, np.ndarray]:
    """Displacements (n_points, 3) and element stresses (n_tets, 3, 3) from CalculiX's
    ``.dat`` of a deck by :func:`write_deck` (the last step's values; the mean over each
    element's integration points: one for C3D4, four of equal weight for C3D10 — the element's
    mean stress, as terramesh's). ``n_points`` counts the mid-edge nodes of a C3D10 deck.
    CalculiX orders stress sxx, syy, szz, sxy, sxz, syz."""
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
            cnt = np.bincount(e, minlength=n_tets)
            mean = np.stack([np.bincount(e, weights=a[:, 2 + k], minlength=n_tets) for k in range(6)], axis=1) / np.maximum(cnt, 1)[:, None]
            sxx, syy, szz, sxy, sxz, syz = mean.T
            got = cnt > 0
            full = np.stack([np.stack([sxx, sxy, sxz], -1), np.stack([sxy, syy, syz], -1), np.stack([sxz, syz, szz], -1)], -2)
            s[got] = full[got]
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
