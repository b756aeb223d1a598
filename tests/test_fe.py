"""FE solver (issue 4): verified against exact solutions, and against CalculiX."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from pyproj import CRS

import terramesh as tm
from terramesh.errors import InputError
from terramesh.fem import FeConfig, lame, probe_stress, solve
from terramesh.fem.analytic import confined_column, ridge_invert, ridge_profile, savage_ridge
from terramesh.volume.graded import graded_lattice, make_plan

UTM = CRS.from_epsg(32638)
X0, Y0 = 5e5, 4e6
RHO, G, E, NU = 2700.0, 9.81, 50e9, 0.25


def column(n: int, layers: int, H: float = 1000.0, L: float = 250.0) -> tm.TetMesh:
    """A flat-topped block [0, L]² x [0, H] with n x n columns and equal layers."""
    x = np.linspace(0.0, L, n + 1)
    g = tm.Grid(X0 + x, Y0 + x, np.full((n + 1, n + 1), H), UTM)
    s = tm.triangulate_surface(g)
    lay = tm.make_layering(s.points[:, 2], bottom=0.0, layer_depths=np.linspace(0, H, layers + 1)[1:-1].tolist(), spacing=L / n)
    return tm.tetrahedralize(tm.close_shell(s, lay))


# Two materials in the column (upper half light and soft): the exact solution is piecewise
# quadratic with a kink at mid-height, which the gravity column the FE solves around (one
# mean density and modulus) does not hold, so P1 has an error to converge.
UPPER, LOWER = (2400.0, 20e9), (3000.0, 80e9)


def two_materials(m: tm.TetMesh, H: float) -> tm.TetMesh:
    from dataclasses import replace

    upper = m.points[m.tets].mean(axis=1)[:, 2] > H / 2
    return replace(m, materials=np.where(upper, 1, 2).astype(np.int32), material_names={1: "upper", 2: "lower"})


TWO = {"upper": {"density": UPPER[0], "young": UPPER[1]}, "lower": {"density": LOWER[0], "young": LOWER[1]}}


def two_material_column(z, H):
    """(uz, szz, M) of the confined two-material column (fixed base at 0, free top at H)."""
    z = np.asarray(z, float)
    (r1, e1), (r2, e2) = UPPER, LOWER
    M1, M2 = (sum(lame(e, NU)) + lame(e, NU)[1] for e in (e1, e2))
    h = H / 2
    szz = np.where(z >= h, -G * r1 * (H - z), -G * (r1 * h + r2 * (h - z)))
    M = np.where(z >= h, M1, M2)
    # uz = integral of szz / M from 0 to z, in closed form per layer.
    low = -G * (r1 * h * np.minimum(z, h) + r2 * (h * np.minimum(z, h) - 0.5 * np.minimum(z, h) ** 2)) / M2
    zu = np.maximum(z - h, 0.0)
    up = -G * r1 * ((H - h) * zu - 0.5 * zu**2) / M1
    return low + up, szz, M


def column_errors(res, H):
    """L2 norm of u - u_exact and energy norm of the error (4th-order quadrature) for the
    two-material column; the FE displacement is the DOF vector plus the gravity column."""
    import skfem
    from skfem.helpers import ddot

    lam_t, mu_t = res.lame
    eb = skfem.Basis(res.basis.mesh, res.basis.elem, intorder=4)
    uh = eb.interpolate(res.u)
    col = res.column
    nq = eb.dx.shape[1]

    @skfem.Functional
    def l2(w):
        uz, _, _ = two_material_column(w.x[2], H)
        u = np.asarray(w["uh"])
        return u[0] ** 2 + u[1] ** 2 + (u[2] + col.w(w.x[2]) - uz) ** 2

    @skfem.Functional
    def energy(w):
        _, szz, M = two_material_column(w.x[2], H)
        e = 0.5 * (w["uh"].grad + np.swapaxes(w["uh"].grad, 0, 1))
        e = e + np.einsum("ij,...->ij...", np.diag([0.0, 0.0, 1.0]), col.dw(w.x[2]) - szz / M)
        tr = e[0, 0] + e[1, 1] + e[2, 2]
        return w["lam"] * tr * tr + 2 * w["mu"] * ddot(e, e)

    kw = {"lam": lam_t[:, None] * np.ones(nq), "mu": mu_t[:, None] * np.ones(nq)}
    return np.sqrt(skfem.asm(l2, eb, uh=uh)), np.sqrt(skfem.asm(energy, eb, uh=uh, **kw))


def test_confined_column_is_exact_with_p1_on_every_lattice():
    # One material: the exact solution is the gravity column the FE solves around, so P1 is
    # exact on any mesh — the uniform lattice, and the graded one with its transitions.
    H = 1000.0
    lam, mu = lame(E, NU)
    x = np.linspace(0.0, 1200.0, 13)
    g = tm.Grid(X0 + x, Y0 + x, np.full((13, 13), H), UTM)
    graded = graded_lattice(tm.triangulate_surface(g), make_plan(13, 13, 100.0, H), z_ref=H, flatten_depth=H)
    assert sum(graded.lattice.info["transition_cells"]) > 0
    for m in (column(2, 4, H), graded):
        res = solve(m, FeConfig(density=RHO, gravity=G, young=E, poisson=NU))
        uz, sxx, szz = confined_column(m.points[:, 2], H=H, rho=RHO, g=G, lam=lam, mu=mu)
        assert np.abs(res.displacement[:, 2] - uz).max() <= 1e-9 * np.abs(uz).max()
        assert np.abs(res.displacement[:, :2]).max() <= 1e-9 * np.abs(uz).max()
        _, sxx_c, szz_c = confined_column(m.points[m.tets].mean(axis=1)[:, 2], H=H, rho=RHO, g=G, lam=lam, mu=mu)
        assert np.allclose(res.stress[:, 2, 2], szz_c, atol=1e-6 * RHO * G * H)
        assert np.allclose(res.stress[:, 0, 0], sxx_c, atol=1e-6 * RHO * G * H)


def test_two_material_column_p1_convergence_rates_and_mid_depth_stress():
    H = 1000.0
    l2, en = [], []
    for n, k in [(1, 4), (2, 8), (4, 16), (8, 32)]:
        res = solve(two_materials(column(n, k, H), H), FeConfig(density=RHO, gravity=G, young=E, poisson=NU, materials=TWO))
        a, b = column_errors(res, H)
        l2.append(a)
        en.append(b)
    rl2 = np.log2(np.array(l2[:-1]) / np.array(l2[1:]))
    ren = np.log2(np.array(en[:-1]) / np.array(en[1:]))
    # The asymptotic rates (the coarsest mesh, one column, is pre-asymptotic).
    assert np.all(np.abs(rl2[1:] - 2) <= 0.2) and rl2[0] > 1.5, rl2
    assert np.all(np.abs(ren[1:] - 1) <= 0.15), ren
    # σzz a quarter of the way down (inside the upper material) on the finest mesh.
    s = probe_stress(res, [[X0 + 125.0, Y0 + 125.0, 0.75 * H]])[0]
    _, szz, _ = two_material_column(0.75 * H, H)
    lam1 = lame(UPPER[1], NU)[0]
    assert abs(s[2, 2] / szz - 1) < 0.01
    sxx = lam1 / (lam1 + 2 * lame(UPPER[1], NU)[1]) * szz
    assert abs(s[0, 0] / sxx - 1) < 0.01 and abs(s[1, 1] / sxx - 1) < 0.01


def test_confined_column_p2_is_exact():
    # uz is quadratic in z: P2 holds it exactly, so the error is round-off.
    H = 1000.0
    res = solve(column(2, 4, H), FeConfig(degree=2, density=RHO, gravity=G, young=E, poisson=NU))
    lam, mu = lame(E, NU)
    uz, _, szz = confined_column(res.mesh.points[:, 2], H=H, rho=RHO, g=G, lam=lam, mu=mu)
    assert np.abs(res.displacement[:, 2] - uz).max() <= 1e-9 * np.abs(uz).max()
    assert np.abs(res.displacement[:, :2]).max() <= 1e-9 * np.abs(uz).max()


def test_recovered_stress_is_exact_for_linear_fields_on_graded_meshes():
    # Under a transition the tets below a node are far larger than those above: patch
    # recovery must still return the lithostatic σzz (P2 holds the exact solution).
    nx, ny = 13, 9
    g = tm.Grid(X0 + 100.0 * np.arange(nx), Y0 + 100.0 * np.arange(ny), np.full((nx, ny), 1000.0), UTM)
    m = graded_lattice(tm.triangulate_surface(g), make_plan(nx, ny, 100.0, 2000.0), z_ref=1000.0, flatten_depth=2000.0)
    assert m.lattice.info["transition_cells"]
    for degree, tol in ((2, 1e-6), (1, 0.01)):
        res = solve(m, FeConfig(degree=degree))
        for p in res.summary["sigma_zz_probes"]:
            assert abs(p["sigma_zz_Pa"] / p["lithostatic_Pa"] - 1) < tol, (degree, p)
        if degree == 2:
            # P2 holds the exact (linear) stress, so the recovered nodal stress is exact at every
            # node: sigma_zz = rho g (z - z_top), sigma_xx = sigma_yy = nu / (1 - nu) sigma_zz.
            # (Interior nodes: on the boundary a patch's centroids can be coplanar, and the
            # fit falls back to the volume-weighted mean.)
            inner = np.setdiff1d(np.arange(m.n_points), m.boundary_faces)
            nodal = tm.fem.recovered_stress(res)[inner]
            szz = RHO * G * (m.points[inner, 2] - 1000.0)
            scale = RHO * G * 2000.0
            assert len(inner) and np.abs(nodal[:, 2, 2] - szz).max() < 1e-6 * scale
            for i in (0, 1):
                assert np.abs(nodal[:, i, i] - 0.25 / 0.75 * szz).max() < 1e-6 * scale
            assert np.abs(nodal - nodal.transpose(0, 2, 1)).max() < 1e-9 * scale


def _relief_mesh(nx=17, ny=13, spacing=100.0):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    z = 1000 + 150 * np.sin(0.5 * i) * np.cos(0.4 * j) + 8 * i
    g = tm.Grid(X0 + spacing * np.arange(nx), Y0 + spacing * np.arange(ny), z, UTM)
    s = tm.triangulate_surface(g, diagonal="best_fit")
    plan = make_plan(nx, ny, spacing, 3000.0)
    return graded_lattice(s, plan, z_ref=float(z.min()), flatten_depth=3000.0)


@pytest.mark.parametrize("degree", [1, 2])
def test_patch_test_affine_field_on_a_distorted_graded_mesh(degree):
    # A pure-traction problem whose exact solution is affine (constant stress): the FE
    # solution reproduces it to round-off on a mesh with relief and transition cells.
    m = _relief_mesh()
    A = np.array([[2.0, 0.5, -0.3], [0.5, -1.0, 0.7], [-0.3, 0.7, 1.5]]) * 1e-4  # symmetric strain
    lam, mu = lame(E, NU)
    sigma = 2 * mu * A + lam * np.trace(A) * np.eye(3)
    traction = lambda x, n: np.einsum("ij,j...->i...", sigma, n)  # noqa: E731
    lo, hi = m.bounds()
    bottom = np.flatnonzero(np.isclose(m.points[:, 2], lo[2]))
    xy = m.points[bottom, :2]
    n0 = bottom[np.argmin(xy.sum(axis=1))]
    n1 = bottom[np.argmax(xy[:, 0] - xy[:, 1])]
    n2 = bottom[np.argmax(xy[:, 1] - xy[:, 0])]
    cfg = FeConfig(
        degree=degree, gravity=0.0, young=E, poisson=NU, boundary={k: "free" for k in ("bottom", "west", "east", "south", "north")}
    )
    res = solve(
        m,
        cfg,
        tractions={k: traction for k in ("top", "bottom", "west", "east", "south", "north")},
        pins={n0: (0, 1, 2), n1: (1, 2), n2: (2,)},
    )
    err = np.abs(res.stress - sigma).max() / np.abs(sigma).max()
    assert err < 1e-7, err
    # The displacement is the affine field up to the rigid motion the pins chose.
    d = res.displacement - m.points @ A.T
    grad, *_ = np.linalg.lstsq(np.column_stack([m.points - m.points.mean(0), np.ones(m.n_points)]), d, rcond=None)
    assert np.abs(grad[:3] + grad[:3].T).max() < 1e-9  # skew: a rotation, no strain


def _ridge_block(a, b, h, half=4.0, depth=4.0):
    n = int(round(2 * half * a / h)) + 1
    x = np.linspace(-half * a, half * a, n)
    y = np.arange(3) * h
    z = np.repeat(ridge_profile(x, a, b)[:, None], len(y), axis=1)
    grid = tm.Grid(X0 + x, Y0 + y, z, UTM)
    s = tm.triangulate_surface(grid)
    total = depth * a + float(z.min())
    return graded_lattice(s, make_plan(n, len(y), h, total), z_ref=float(z.min()), flatten_depth=total)


@pytest.mark.parametrize("b", [500.0, pytest.param(-250.0, marks=pytest.mark.slow)])
def test_savage_ridge_surface_parallel_stress_at_the_crest(b):
    # Savage, Swolfs & Powers (1985): b/a = 0.5, nu = 0.25 gives -0.4889 rho g b at the crest
    # of a ridge; a valley (b < 0) has a tensile floor under gravity alone (b/a = -0.25:
    # +0.8254 rho g |b|). The block is truncated at 4a each side and 4a deep; the exact
    # stresses are applied there as tractions (pins remove the rigid motions), so
    # truncation adds no error; rollers on the faces normal to the ridge give plane strain.
    a = 1000.0
    m = _ridge_block(a, b, 100.0 if b > 0 else 50.0)

    def exact(x, n):
        w = ridge_invert(x[0] - X0, x[2], a, b)
        _, _, sxx, syy, sxy = savage_ridge(w, a=a, b=b, nu=NU, rho_g=RHO * G)
        S = np.zeros((3, 3) + sxx.shape)
        S[0, 0], S[2, 2], S[0, 2], S[2, 0], S[1, 1] = sxx, syy, sxy, sxy, NU * (sxx + syy)
        return np.einsum("ij...,j...->i...", S, n)

    w_check = ridge_invert(np.array([0.0, 2500.0]), np.array([b, -1500.0]), a, b)
    assert np.allclose(tm.fem.analytic.ridge_map(w_check, a, b), [b * 1j, 2500 - 1500j])
    lo, _ = m.bounds()
    bot = np.flatnonzero(np.isclose(m.points[:, 2], lo[2]) & np.isclose(m.points[:, 1], lo[1]))
    pins = {bot[np.argmin(m.points[bot, 0])]: (0, 2), bot[np.argmax(m.points[bot, 0])]: (2,)}
    cfg = FeConfig(degree=2, density=RHO, gravity=G, young=E, poisson=NU, boundary={"bottom": "free", "west": "free", "east": "free"})
    res = solve(m, cfg, tractions={k: exact for k in ("west", "east", "bottom")}, pins=pins)
    crest = probe_stress(res, [[X0, Y0 + (100.0 if b > 0 else 50.0), b]])[0]
    ref = savage_ridge(np.array([0j]), a=a, b=b, nu=NU, rho_g=RHO * G)[2][0]
    if b > 0:
        assert abs(ref / (RHO * G * b) + 0.4889) < 1e-4  # the published reference value
    else:
        assert ref > 0  # tension in the valley floor
    # README: "crest stress within 0.2 % with P2" (ridge), the valley floor within 1.5 %.
    assert abs(crest[0, 0] / ref - 1) < (0.002 if b > 0 else 0.015), crest[0, 0] / ref


def test_cg_that_does_not_converge_is_an_error():
    # A system past the direct-solve size with an iteration limit it cannot meet.
    from terramesh.errors import MeshingError
    from terramesh.fem.solve import DIRECT_MAX_DOFS

    m = column(8, 12)
    assert 3 * m.n_points > DIRECT_MAX_DOFS
    with pytest.raises(MeshingError, match="expected CG to reach a relative residual of 1e-14 in 2 iterations"):
        solve(m, FeConfig(tol=1e-14, maxiter=2))


def test_fe_config_errors():
    with pytest.raises(InputError, match="degree"):
        FeConfig(degree=3)
    with pytest.raises(InputError, match="Poisson"):
        FeConfig(poisson=0.5)
    with pytest.raises(InputError, match="boundary 'top'"):
        FeConfig(boundary={"top": "clamped"})
    with pytest.raises(InputError, match="unknown"):
        solve(column(1, 2), FeConfig(boundary={"fault_x": "fixed"}))
    with pytest.raises(InputError, match="unknown \\['granite'\\]"):
        solve(column(1, 2), FeConfig(materials={"granite": {"density": 2600.0}}))
    with pytest.raises(InputError, match="hold the block"):
        solve(column(1, 2), FeConfig(boundary={k: "free" for k in ("bottom", "west", "east", "south", "north")}))


def test_cli_fe_writes_fields_vtk_reads_them(tmp_path, utm_tif, capsys):
    from terramesh.cli.main import main
    from terramesh.export.vtu import read_fields

    path, *_ = utm_tif
    mesh = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(mesh), "--depth", "2000", "-q", "--no-report"]) == 0
    out = tmp_path / "r.vtu"
    cfg = tmp_path / "fe.toml"
    cfg.write_text('[fe]\ndensity = 2500.0\npoisson = 0.3\n[fe.boundary]\nbottom = "fixed"\n')
    capsys.readouterr()
    assert main(["fe", str(mesh), "-o", str(out), "--config", str(cfg), "--json", "--no-report"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["relative_residual"] < 1e-8 and s["max_settlement_m"] > 0 and len(s["sigma_zz_probes"]) == 3
    for p in s["sigma_zz_probes"]:  # σzz near lithostatic (the relief is mild)
        assert p["sigma_zz_Pa"] < 0 and abs(p["sigma_zz_Pa"] / p["lithostatic_Pa"] - 1) < 0.02
    assert (tmp_path / "r.fe.json").is_file()
    point, cell = read_fields(out)
    m = tm.read_mesh(out)
    assert point["displacement"].shape == (m.n_points, 3)
    assert cell["stress"].shape == (m.n_tets, 6)
    vtk = pytest.importorskip("vtk")
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(out))
    r.Update()
    grid = r.GetOutput()
    from vtk.util.numpy_support import vtk_to_numpy

    assert np.allclose(vtk_to_numpy(grid.GetPointData().GetArray("displacement")), point["displacement"])
    st = vtk_to_numpy(grid.GetCellData().GetArray("stress"))
    assert st.shape == (m.n_tets, 6) and np.isfinite(st).all()
    # The surface-parallel stresses live on the faces, in the companion file (NaN off the top).
    r.SetFileName(str(tmp_path / "r_faces.vtu"))
    r.Update()
    top = vtk_to_numpy(r.GetOutput().GetCellData().GetArray("surface_stress_min"))
    on_top = m.face_tags == {v: k for k, v in m.tag_names.items()}["top"]
    assert len(top) == len(m.boundary_faces) and np.isfinite(top[on_top]).all() and np.isnan(top[~on_top]).all()
    # P2 from the command line: the same files, vertex displacements, a finer residual path.
    capsys.readouterr()
    assert main(["fe", str(mesh), "-o", str(tmp_path / "p2.vtu"), "--config", str(cfg), "--degree", "2", "--no-report"]) == 0
    printed = capsys.readouterr().out
    assert "P2" in printed and "σzz at" in printed and "lithostatic" in printed and "p2.fe.json" in printed
    p2, c2 = read_fields(tmp_path / "p2.vtu")
    s2 = json.loads((tmp_path / "p2.fe.json").read_text())
    assert s2["degree"] == 2 and s2["dofs"] > s["dofs"]
    # Same problem, richer space: the P2 vertex displacements agree with P1's to 2 % (mild
    # relief, 2 km block; the two discretisations are independent solves).
    u1, u2 = point["displacement"], p2["displacement"]
    assert np.linalg.norm(u2 - u1) < 0.02 * np.linalg.norm(u1)
    # The existing outputs are not replaced without --overwrite; bad FE input exits 2.
    assert main(["fe", str(mesh), "-o", str(out), "-q", "--no-report"]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("poisson = 0.7\n")
    assert main(["fe", str(mesh), "-o", str(tmp_path / "b.vtu"), "--config", str(bad), "-q", "--no-report"]) == 2
    assert main(["fe", str(mesh), "-o", str(tmp_path / "b.msh"), "-q", "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("terramesh: error: expected") for line in err)
    assert not (tmp_path / "b.vtu").exists() and not (tmp_path / "b.fe.json").exists()


needs_ccx = pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX (ccx) not installed: apt-get install calculix-ccx")


@needs_ccx
def test_calculix_runs_the_deck_and_agrees(tmp_path):
    from terramesh.cli.main import main
    from terramesh.fem.calculix import deck_column, read_dat

    # 1. The lithostatic column: CalculiX's σzz against the exact value.
    H = 1000.0
    col = column(2, 8, H)
    tm.write_mesh(col, tmp_path / "col.vtu")
    assert main(["export", str(tmp_path / "col.vtu"), str(tmp_path / "col.inp"), "--calculix", "-q"]) == 0
    p = subprocess.run(["ccx", "-i", "col"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "Job finished" in p.stdout, p.stdout[-2000:]
    u, s = read_dat(tmp_path / "col.dat", col.n_points, col.n_tets)
    zc = col.points[col.tets].mean(axis=1)[:, 2]
    layer = np.abs(zc - H / 2) < H / 8  # the layers around mid-depth
    lam, mu = lame(E, NU)
    _, _, szz = confined_column(H / 2, H=H, rho=RHO, g=G, lam=lam, mu=mu)
    assert abs(s[layer, 2, 2].mean() / szz - 1) < 0.01
    # 2. A mesh with relief and transition cells: CalculiX and terramesh's solver agree.
    m = _relief_mesh(9, 9)
    tm.write_mesh(m, tmp_path / "r.vtu")
    assert main(["export", str(tmp_path / "r.vtu"), str(tmp_path / "r.inp"), "--calculix", "-q"]) == 0
    p = subprocess.run(["ccx", "-i", "r"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:]
    u, s = read_dat(tmp_path / "r.dat", m.n_points, m.n_tets)
    res = solve(m, FeConfig())
    u[:, 2] += deck_column(m, FeConfig())[0].w(m.points[:, 2])  # U is relative to the gravity column
    scale = np.abs(res.stress).max()
    assert np.abs(s - res.stress).max() <= 1e-6 * scale, np.abs(s - res.stress).max() / scale
    assert np.abs(u - res.displacement).max() <= 1e-6 * np.abs(res.displacement).max()


def test_inp_numbers_fit_calculix_fields(tmp_path):
    # CalculiX reads at most 20 characters a field: coordinates near zero (round-off such as
    # -1.1368683772161603e-13, 23 characters in repr), small, negative and large ones are
    # written within that, exactly where 17 digits fit, and read back; ccx runs the deck.
    from terramesh.export.inp import FIELD_WIDTH, number

    for v in (-1.1368683772161603e-13, 1e-300, -0.00012345678901234567, 0.1234567890123456, -4024400.0000000005, 1e17, -9.87e20):
        t = number(v)
        assert len(t) <= FIELD_WIDTH and abs(float(t) - v) <= 1e-12 * abs(v), (v, t)
        if abs(v) >= 0.1 and abs(v) < 1e17:
            assert float(t) == v  # exact
    m = column(3, 4, H=1000.0)
    P = m.points.copy()
    P[:, 2] -= 500.0  # the block straddles z = 0
    P[np.abs(P[:, 2]) < 1e-9, 2] = -1.1368683772161603e-13  # sea level with round-off
    P[:, 0] -= X0 + 125.0  # x from -125 to 125 m: small and negative values
    P[1, 1] += 1e-9
    odd = tm.TetMesh(P, m.tets, m.materials, m.boundary_faces, m.face_tags, m.tag_names, m.material_names)
    out = tmp_path / "odd.inp"
    tm.write_mesh(odd, out)
    text = out.read_text()
    nodes = text.split("*NODE, NSET=NALL\n")[1].split("*")[0].splitlines()
    assert max(len(f.strip()) for line in nodes for f in line.split(",")) <= FIELD_WIDTH
    back = tm.read_mesh(out)
    np.testing.assert_allclose(back.points, P, rtol=0, atol=1e-12)
    if shutil.which("ccx"):
        from terramesh.cli.main import main

        tm.write_mesh(odd, tmp_path / "odd.vtu")
        assert main(["export", str(tmp_path / "odd.vtu"), str(tmp_path / "deck.inp"), "--calculix", "-q"]) == 0
        p = subprocess.run(["ccx", "-i", "deck"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0 and "Job finished" in p.stdout, p.stdout[-2000:]


@pytest.mark.parametrize("degree", [1, 2])
def test_stiffness_matrix_equals_scikit_fem_linear_elasticity(degree):
    import skfem
    from skfem.models.elasticity import linear_elasticity

    from terramesh.fem.assemble import stiffness_matrix

    m = skfem.MeshTet().refined(2)
    m = skfem.MeshTet(m.p + 0.05 * np.sin(7 * m.p[[1, 2, 0]]), m.t)  # distorted
    scalar = skfem.ElementTetP1() if degree == 1 else skfem.ElementTetP2()
    vb = skfem.Basis(m, skfem.ElementVector(scalar), intorder=2 * degree)
    lam, mu = lame(E, NU)
    reference = skfem.asm(linear_elasticity(lam, mu), vb)
    ours = stiffness_matrix(
        m, scalar, vb, np.full(m.t.shape[1], lam), np.full(m.t.shape[1], mu), 2 * (degree - 1), chunk=50
    )  # several chunks
    assert abs(reference - ours).max() <= 1e-12 * abs(reference).max()


def test_linear_basis_is_scikit_fems_p1_vector_basis():
    # The light P1 basis numbers DOFs, takes gradients and builds loads as scikit-fem does.
    import skfem
    from skfem.helpers import ddot, sym_grad

    from terramesh.fem.assemble import LinearBasis, stiffness_matrix
    from terramesh.fem.column import GravityColumn, column_load

    m = skfem.MeshTet().refined(2)
    m = skfem.MeshTet(m.p + 0.05 * np.sin(7 * m.p[[1, 2, 0]]), m.t)
    elem = skfem.ElementVector(skfem.ElementTetP1())
    vb, lb = skfem.Basis(m, elem, intorder=1), LinearBasis(m, elem)
    assert lb.N == vb.N and np.array_equal(lb.nodal_dofs, vb.nodal_dofs) and np.array_equal(lb.element_dofs, vb.element_dofs)
    assert np.allclose(lb.doflocs, vb.doflocs) and np.allclose(lb.dx, vb.dx)
    x = np.sin(np.arange(vb.N) * 0.37)
    assert np.allclose(lb.gradient(x), np.asarray(vb.interpolate(x).grad)[:, :, :, 0].transpose(2, 0, 1))
    lam, mu = np.full(m.t.shape[1], 3e10), np.full(m.t.shape[1], 2e10)
    assert (
        abs(stiffness_matrix(m, skfem.ElementTetP1(), lb, lam, mu, 0) - stiffness_matrix(m, skfem.ElementTetP1(), vb, lam, mu, 0)).max()
        == 0
    )

    @skfem.LinearForm
    def weight(v, w):
        return -9.81 * 2700.0 * v[2]

    assert np.allclose(lb.nodal_load(-9.81 * 2700.0 * lb.dx[:, 0], 2), skfem.asm(weight, vb))
    col = GravityColumn(1.0, 0.0, 1e-3)

    @skfem.LinearForm
    def pre(v, w):
        S = col.stress(np.moveaxis(np.asarray(w.x), 0, -1), 3e10, 2e10)  # (ne, nq, 3, 3)
        return ddot(np.moveaxis(S, (2, 3), (0, 1)), sym_grad(v))

    assert np.allclose(column_load(lb, col, lam, mu), skfem.asm(pre, vb))


@pytest.mark.parametrize("degree", [1, 2])
def test_boundary_dofs_are_scikit_fems(degree):
    import skfem

    from terramesh.fem.assemble import FacetIndex, _EdgeIndex, _face_dofs

    m = _relief_mesh(9, 7)
    fm = skfem.MeshTet(m.points.T.copy(), m.tets.T.astype(np.int64))
    b = skfem.Basis(fm, skfem.ElementVector(skfem.ElementTetP1() if degree == 1 else skfem.ElementTetP2()))
    for tag in ("bottom", "west", "top"):
        faces = m.boundary_faces[m.face_tags == {v: k for k, v in m.tag_names.items()}[tag]]
        ref = b.get_dofs(facets=FacetIndex(fm)(faces))
        assert np.array_equal(np.sort(_face_dofs(b, _EdgeIndex(fm), faces, [0, 1, 2])), np.sort(ref.all()))
        assert np.array_equal(np.sort(_face_dofs(b, _EdgeIndex(fm), faces, [2])), np.sort(ref.all("u^3")))


def test_an_fe_problem_too_big_for_the_memory_is_refused_before_assembly(tmp_path, utm_tif, capsys, monkeypatch):
    # The estimate (measured bytes per tet, P1 and P2) against the memory available, before
    # anything is assembled: one line, exit 2, nothing written.
    import importlib

    from terramesh.cli.main import main

    fs = importlib.import_module("terramesh.fem.solve")  # (the module: terramesh.fem.solve is also the function)
    path, *_ = utm_tif
    mesh = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "--depth", "2000", "-o", str(mesh), "-q", "--no-report"]) == 0
    with pytest.raises(InputError, match="--degree 1"):
        fs.check_memory(10**12, 2)
    monkeypatch.setitem(fs.FE_BYTES_PER_TET, 1, 10**12)
    assert main(["fe", str(mesh), "-q", "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fits in memory" in err[0] and not (tmp_path / "m.fe.vtu").exists()


def test_find_tets_in_batches_is_the_finder_and_bounds_its_fallback(monkeypatch):
    # Points on the vertical line through a node (as the σzz probes are) can miss the ten
    # nearest tets by round-off, and scikit-fem's finder then tries every tet for every point
    # of the call (4,000 samples x 124 k tets was 22 GB); in batches each is still found.
    import skfem

    from terramesh.fem import recovery

    m = skfem.MeshTet().refined(3)
    node = m.p[:, np.argmin(np.abs(m.p - 0.5).sum(axis=0))]
    pts = np.column_stack([np.full(200, node[0]), np.full(200, node[1]), np.linspace(0.001, 0.999, 200)])
    monkeypatch.setattr(recovery, "FINDER_BUDGET", 48 * m.t.shape[1] * 7)  # (batches of 7 points)
    finder, sizes = m.element_finder(), []
    monkeypatch.setattr(m, "element_finder", lambda: lambda x, y, z: sizes.append(len(x)) or finder(x, y, z))
    found = recovery.find_tets(m, pts)
    assert max(sizes) == 7 and sum(sizes) == len(pts)
    # each point in the tet found (on an edge several are right: any of them)
    X = m.mapping().invF(pts.T[:, :, None], tind=found)[:, :, 0]
    lam = np.vstack([1 - X.sum(axis=0), X])
    assert len(found) == len(pts) and lam.min() > -1e-12
    assert len(recovery.find_tets(m, np.zeros((0, 3)))) == 0


def test_fe_whose_report_fails_leaves_nothing(tmp_path, utm_tif, capsys, monkeypatch):
    """The FE result and its report are written together or not at all (as `mesh` writes
    its files): a report that fails after the result was written removed nothing before —
    the .vtu, its faces and the .fe.json stayed beside an exit 2."""
    import terramesh.report as report
    from terramesh.cli.main import main
    from terramesh.errors import InputError

    path, *_ = utm_tif
    mesh = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(mesh), "--depth", "2000", "-q", "--no-report"]) == 0
    before = sorted(p.name for p in tmp_path.iterdir())

    def fails(*a, **k):
        raise InputError("expected a figure, found none (a test)")

    monkeypatch.setattr(report, "make_report", fails)
    assert main(["fe", str(mesh), "-o", str(tmp_path / "r.vtu"), "-q"]) == 2
    assert "a test" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
