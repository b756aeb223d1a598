"""Static linear elasticity under gravity on a terramesh mesh (P1 or P2 tets).

:func:`solve` runs the four steps: :func:`~terramesh.fem.assemble.assemble` (scikit-fem bases,
our stiffness kernel, gravity and traction loads), :func:`~terramesh.fem.assemble.constrain`
(symmetric in-place Dirichlet conditions, keeping the 3 x 3 nodal blocks),
:func:`linear_solve` (CG preconditioned with pyamg smoothed aggregation on the six rigid-body
modes; tiny systems directly) and recovery (:mod:`terramesh.fem.recovery`). Lamé parameters
are per tet, from each tet's material.
"""

from __future__ import annotations

import logging
import resource
import time
from dataclasses import replace

import numpy as np

from terramesh.errors import InputError, MeshingError
from terramesh.fem.assemble import (
    assemble,
    balancing_load,
    boundary_tractions,
    constrain,
    constraints,
    material_params,
    rigid_modes,
    tags_with_faces,
)
from terramesh.fem.column import column_load, gravity_column
from terramesh.fem.config import FeConfig
from terramesh.fem.recovery import cell_stress, find_tets, nodal_stress, probe_stress, surface_nodal_stress
from terramesh.fem.result import FeResult
from terramesh.records import DEFAULT_MATERIAL, TetMesh

log = logging.getLogger(__name__)

#: Systems up to this many DOFs are solved by a sparse direct factorisation.
DIRECT_MAX_DOFS = 3000
#: Prolongation smoother of the AMG hierarchy (see bench/README.md for the choice).
SA_SMOOTH = ("jacobi", {"omega": 4.0 / 3.0})


def _peak_rss() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def solve(
    mesh: TetMesh, config: FeConfig | None = None, *, tractions: dict | None = None, pins: dict | None = None, progress=None
) -> FeResult:
    """Solve static linear elasticity under gravity on ``mesh``: assemble, constrain, solve, recover.

    Parameters
    ----------
    mesh : TetMesh
        Coordinates in metres, z up; tags name the boundary conditions.
    config : FeConfig, optional
        Degree, materials, boundary condition per tag, solver tolerance.
    tractions : dict, optional
        ``{tag: t}`` surface tractions (Pa) on tagged faces, ``t`` a 3-vector or a callable
        ``t(x, n) -> (3, ...)`` of the points ``x`` (3, ...) and outward normals ``n``.
    pins : dict, optional
        ``{node: components}`` extra zero-displacement components (0 = x, 1 = y, 2 = z),
        e.g. to remove rigid-body motion in a pure traction problem.
    progress : callable(stage: str, info: dict), optional
        Called as ``assemble`` / ``precondition`` / ``solve`` start, and every iteration.

    Raises
    ------
    InputError
        Unknown materials or tags, no boundary condition holding the block.
    MeshingError
        CG did not reach the tolerance within ``config.maxiter`` iterations.
    """
    config = config or FeConfig()
    report = progress or (lambda stage, info: None)
    times = {}
    t0 = time.perf_counter()
    check_memory(mesh.n_tets, config.degree)
    # The config against the mesh first (unknown tags or materials, tectonic loads on walls
    # that cannot carry them), before any progress is reported.
    material_params(mesh, config)
    reference = reference_state(mesh, config) if config.uses_confined() or config.reference != "none" else None
    loads = config_tractions(mesh, config, reference)  # also checks the tectonic loads' walls
    report("assemble", {})
    loads.update(tractions or {})
    system = assemble(mesh, config, loads)
    extra, balance = balancing_load(mesh, config, system.basis, system.edges, system.f, pins)
    system = replace(system, f=system.f + extra) if extra is not None else system  # (a pinned block: on the bottom, not the pins)
    # Solve for the displacement relative to the gravity column (fem/column.py): same
    # continuous problem, the column's quadratic part exact instead of interpolated.
    column = gravity_column(mesh, system.lam, system.mu, system.rho, config.gravity)
    system = replace(system, f=system.f - column_load(system.basis, column, system.lam, system.mu))
    held, values = constraints(system.basis, system.edges, mesh, config, pins)
    values = column_shifted(system.basis, column, held, values)
    A, b = constrain(system, held, values, in_place=True)
    system = replace(system, K=None)  # A is K, constrained in place: one matrix in memory
    times["assemble"] = time.perf_counter() - t0
    x, iterations, t_pre, t_solve = linear_solve(A, b, system.basis, held, config, report, values)
    times["precondition"], times["solve"] = t_pre, t_solve
    rel = float(np.linalg.norm(A @ x - b) / (np.linalg.norm(b) or 1.0))
    t2 = time.perf_counter()
    basis = system.basis
    disp = x[basis.nodal_dofs.T]  # (n_points, 3): vertex DOFs, relative to the column
    disp[:, 2] += column.w(mesh.points[:, 2])
    stress, strain = cell_stress(basis, x, system.lam, system.mu)
    centroids = mesh.points[mesh.tets].mean(axis=1)
    stress += column.stress(centroids, system.lam, system.mu)  # linear: its tet mean
    strain += column.strain(centroids)
    principal = np.linalg.eigvalsh(stress)
    tid = mesh.tag_ids.get("top")
    top_faces = np.flatnonzero(mesh.face_tags == tid) if tid is not None else np.zeros(0, np.int64)
    ref = None
    if config.reference != "none":
        ref = reference.tensor(centroids, config.reference)
    res = FeResult(
        mesh,
        config,
        disp,
        stress,
        strain,
        principal,
        top_faces,
        np.zeros((0, 2)),
        {},
        basis,
        x,
        (system.lam, system.mu),
        reference=ref,
        column=column,
    )
    nodal = nodal_stress(res)
    snodes, stensor, snodal, saz = surface_nodal_stress(res, nodal)
    nodal[snodes] = stensor  # the surface nodes' tensors recovered with the surface's traction
    # Each top face: the mean of its nodes' surface-parallel stresses (at the surface itself).
    at = np.full((mesh.n_points, 2), np.nan)
    at[snodes] = snodal
    surf = at[mesh.boundary_faces[top_faces]].mean(axis=1) if len(top_faces) else np.zeros((0, 2))
    res = replace(res, nodal_stress=nodal, surface_nodes=snodes, surface_nodal=snodal, surface_azimuth=saz, surface_stress=surf)
    times["postprocess"] = time.perf_counter() - t2
    summary = summarise(res, times=times, iterations=iterations, residual=rel, dofs=basis.N, constrained=len(held)) | (
        {"basal_balance": balance} if balance else {}
    )
    log.info("fe: %d DOFs, %d iterations, residual %.2e", basis.N, iterations, rel)
    return replace(res, summary=summary)


def column_shifted(basis, column, held: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Prescribed values of the ``held`` DOFs for the displacement relative to ``column``:
    minus the column's ``w`` at the vertical ones."""
    vertical = np.zeros(basis.N, bool)
    vertical[basis.nodal_dofs[2]] = True
    if basis.edge_dofs.size:
        vertical[basis.edge_dofs[2]] = True
    out = np.asarray(values, float).copy()
    z = held[vertical[held]]
    out[vertical[held]] -= column.w(basis.doflocs[2, z])
    return out


def config_tractions(mesh: TetMesh, config: FeConfig, reference=None) -> dict:
    """The tractions the config's boundary tables and ``confined`` tags put on the mesh (the
    far field built on ``reference``, or on the mesh's own reference state)."""
    far = None
    if config.uses_confined():
        from terramesh.fem.reference import FarField

        far = FarField(mesh, reference if reference is not None else reference_state(mesh, config))
    return boundary_tractions(mesh, config, far)


def reference_state(mesh: TetMesh, config: FeConfig):
    """The :class:`~terramesh.fem.reference.ReferenceState` of the mesh's materials."""
    from terramesh.fem.reference import ReferenceState

    props = {}
    for mid, (name, rho, _lam, _mu) in material_params(mesh, config).items():
        props[mid] = (rho, config.material(name)[2])
    return ReferenceState(mesh, props, config.gravity)


def linear_solve(A, b: np.ndarray, basis, held: np.ndarray, config: FeConfig, report, values: np.ndarray | None = None):
    """Solve ``A x = b``: sparse LU up to :data:`DIRECT_MAX_DOFS`, else CG preconditioned by
    a pyamg smoothed-aggregation V-cycle on the rigid-body modes; the ``held`` DOFs come out
    exactly as ``values`` (default 0). Returns (x, iterations, seconds preconditioning,
    seconds solving)."""
    hv = 0.0 if values is None else values
    import pyamg

    N = len(b)
    t1 = time.perf_counter()
    if N <= DIRECT_MAX_DOFS:
        from scipy.sparse.linalg import splu

        x = splu(A.tocsc()).solve(b)
        x[held] = hv
        return x, 0, 0.0, time.perf_counter() - t1
    report("precondition", {"dofs": N})
    B = rigid_modes(basis.doflocs)
    B[held] = 0.0
    ml = pyamg.smoothed_aggregation_solver(
        A.tobsr(blocksize=(3, 3), copy=False), B=B, max_coarse=500, strength=("symmetric", {"theta": 0.0}), smooth=SA_SMOOTH
    )
    t_pre = time.perf_counter() - t1
    t1 = time.perf_counter()
    report("solve", {"dofs": N, "levels": len(ml.levels)})
    residuals = []
    it = [0]
    bnorm = float(np.linalg.norm(b)) or 1.0

    def cb(xk):
        it[0] += 1
        if residuals:
            report("iteration", {"iteration": it[0], "residual": residuals[-1] / bnorm})

    x, info = pyamg.krylov.cg(
        A, b, tol=config.tol, maxiter=config.maxiter, M=ml.aspreconditioner(cycle="V"), callback=cb, residuals=residuals
    )
    if info != 0:
        raise MeshingError(
            f"expected CG to reach a relative residual of {config.tol:g} in {config.maxiter} iterations, found {residuals[-1] / bnorm:.3e}"
        )
    x[held] = hv
    return x, it[0], t_pre, time.perf_counter() - t1


#: Midpoint samples per probe column for the layered overburden (error ~ thickness / n per interface).
OVERBURDEN_SAMPLES = 4000


def overburden(res: FeResult, x: float, y: float, z_top: float, depths: np.ndarray) -> np.ndarray:
    """The lithostatic σzz (Pa, negative) at ``depths`` below ``(x, y, z_top)``: -g times the
    density integrated down the vertical through the mesh, material by material (the layered
    overburden; the midpoint rule on :data:`OVERBURDEN_SAMPLES` steps per column)."""
    m = res.mesh
    rho = np.zeros(int(m.materials.max()) + 1)
    for mid in np.unique(m.materials).tolist():
        rho[mid] = res.config.material(m.material_names.get(int(mid), DEFAULT_MATERIAL))[0]
    dmax = float(np.max(depths))
    edges = np.linspace(0.0, dmax, OVERBURDEN_SAMPLES + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    tets = find_tets(res.basis.mesh, np.column_stack([np.full(len(mid), x), np.full(len(mid), y), z_top - mid]))
    dp = rho[m.materials[tets]] * np.diff(edges)  # kg/m² per step
    cum = np.concatenate([[0.0], np.cumsum(dp)])
    return -res.config.gravity * np.interp(depths, edges, cum)


#: Peak bytes per tet of a solve (assembly, AMG preconditioner, CG, recovery), measured on
#: 0.3 M tets (P1 2.05 kB, P2 19.7 kB with the process's 0.3 GB) and 10 M (P1 1.42 kB), with margin.
FE_BYTES_PER_TET = {1: 1_800, 2: 20_000}
FE_BASE_BYTES = 400e6


def check_memory(n_tets: int, degree: int) -> None:
    """Refuse, before assembling, a solve that cannot fit in the memory available."""
    from terramesh.resources import short_of

    need = FE_BASE_BYTES + n_tets * FE_BYTES_PER_TET.get(degree, FE_BYTES_PER_TET[2])
    avail = short_of(need)
    if avail is not None:
        raise InputError(
            f"expected an FE problem that fits in memory, found {n_tets:,} tets at degree {degree} needing about "
            f"{need / 1e9:.1f} GB with {avail / 1e9:.1f} GB available; mesh coarser"
            + (" or use --degree 1 (a tenth of the memory)" if degree == 2 else "")
        )


def centre_column(m) -> tuple[int, float, float]:
    """The top node nearest the block's centre, its elevation and the block's thickness
    under it (m): where the σzz probes are."""
    lo, hi = m.bounds()
    centre = 0.5 * (lo[:2] + hi[:2])
    tid = m.tag_ids.get("top")
    top_nodes = np.unique(m.boundary_faces[m.face_tags == tid]) if tid is not None else np.arange(m.n_points)
    c = int(top_nodes[np.argmin(np.hypot(*(m.points[top_nodes, :2] - centre).T))])
    z_top = float(m.points[c, 2])
    return c, z_top, z_top - float(lo[2])


def check_depths(m, depths) -> None:
    """Refuse probe depths outside the block under its centre (before any solving)."""
    if not depths:
        return
    _, _, thickness = centre_column(m)
    bad = [d for d in depths if not 0 < d < thickness]
    if bad:
        raise InputError(f"expected --depths between 0 and {thickness:.0f} m (the block under its centre), found {bad}")


def summarise(res: FeResult, *, times: dict, iterations: int, residual: float, dofs: int, constrained: int) -> dict:
    """The JSON summary: settlement, σzz against the lithostatic value at the probe depths
    under the block's centre, solver figures, times and peak memory."""
    m = res.mesh
    uz = res.displacement[:, 2]
    i_max = int(np.argmin(uz))
    c, z_top, thickness = centre_column(m)  # (the surface at the centre: the top node nearest to it)
    depths = res.config.depths or tuple(f * thickness for f in (0.25, 0.5, 0.75))
    probes = []
    good = [d for d in depths if 0 < d < thickness]
    if good:
        pts = np.column_stack([np.full(len(good), m.points[c, 0]), np.full(len(good), m.points[c, 1]), z_top - np.asarray(good)])
        try:
            s = probe_stress(res, pts)
            litho = overburden(res, m.points[c, 0], m.points[c, 1], z_top, np.asarray(good))
            for d, sk, sv in zip(good, s, litho, strict=True):
                probes.append(
                    {
                        "depth_m": float(d),
                        "x": float(pts[0, 0]),
                        "y": float(pts[0, 1]),
                        "sigma_zz_Pa": float(sk[2, 2]),
                        "sigma_xx_Pa": float(sk[0, 0]),
                        "sigma_yy_Pa": float(sk[1, 1]),
                        "lithostatic_Pa": float(sv),
                    }
                )
        except ValueError:  # a probe outside the mesh (scikit-fem's finder raises): said, not hidden
            log.warning("the σzz probes under the block's centre fall outside the mesh: none reported")
    return {
        "dofs": int(dofs),
        "constrained_dofs": int(constrained),
        "degree": res.config.degree,
        "n_points": m.n_points,
        "n_tets": m.n_tets,
        "max_settlement_m": float(-uz[i_max]),
        "max_settlement_at": m.points[i_max].tolist(),
        "sigma_zz_probes": probes,
        "surface_stress_min_Pa": float(res.surface_nodal.min()) if res.surface_nodal is not None and len(res.surface_nodal) else None,
        "surface_stress_max_Pa": float(res.surface_nodal.max()) if res.surface_nodal is not None and len(res.surface_nodal) else None,
        "iterations": int(iterations),
        "relative_residual": residual,
        "tolerance": res.config.tol,
        "seconds": {k: round(v, 4) for k, v in times.items()},
        "peak_rss_bytes": _peak_rss(),
        "boundary": res.config.boundary_for(tags_with_faces(m)),
        "reference": res.config.reference,
        "tectonic_strain": res.config.tectonic_strain,
        "tectonic_stress_Pa": res.config.tectonic_stress,
        "gravity": res.config.gravity,
        "materials": {
            name: dict(zip(("density", "young", "poisson"), res.config.material(name), strict=True))
            for name in sorted({m.material_names.get(int(i), str(i)) for i in np.unique(m.materials).tolist()})
        },
    }
