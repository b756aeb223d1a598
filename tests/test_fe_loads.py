"""FE loads a geoscientist needs (issue 12): prescribed displacements and tractions, the
laterally confined far field as boundary tractions, tectonic strain and stress, reference states."""

from __future__ import annotations

import numpy as np
import pytest

import terramesh as tm
from terramesh.errors import InputError
from terramesh.fem import FeConfig, solve
from terramesh.fem.assemble import lame

UTM = "EPSG:32638"
X0, Y0 = 500_000.0, 4_100_000.0
RHO, G, E, NU = 2700.0, 9.81, 50e9, 0.25
LAM, MU = lame(E, NU)
K0 = NU / (1 - NU)


def block(n: int = 3, layers: int = 4, H: float = 1000.0, L: float = 600.0) -> tm.TetMesh:
    """A flat-topped block [0, L]² x [0, H] (UTM), n x n columns, equal layers."""
    x = np.linspace(0.0, L, n + 1)
    g = tm.Grid(X0 + x, Y0 + x, np.full((n + 1, n + 1), H), UTM)
    s = tm.triangulate_surface(g)
    lay = tm.make_layering(s.points[:, 2], bottom=0.0, layer_depths=np.linspace(0, H, layers + 1)[1:-1].tolist(), spacing=L / n)
    return tm.tetrahedralize(tm.close_shell(s, lay))


def cfg(**kw) -> FeConfig:
    return FeConfig(degree=2, density=RHO, gravity=G, young=E, poisson=NU, **kw)


def centroids(m):
    return m.points[m.tets].mean(axis=1)


def test_tectonic_strain_on_a_flat_block_is_exact_with_p2():
    # Gravity plus a uniform horizontal shortening applied as wall (and fixed-bottom)
    # displacements: the exact field is the confined column plus the uniform strain, with the
    # vertical strain the free top allows: P2 reproduces it (stress quadratic at most).
    m = block()
    exx, eyy = -1e-4, 2e-5
    res = solve(m, cfg(tectonic_strain={"exx": exx, "eyy": eyy}))
    z = centroids(m)[:, 2]
    szz = -RHO * G * (1000.0 - z)
    ezz = (szz - LAM * (exx + eyy)) / (LAM + 2 * MU)
    sxx = (LAM + 2 * MU) * exx + LAM * (eyy + ezz)
    syy = (LAM + 2 * MU) * eyy + LAM * (exx + ezz)
    scale = RHO * G * 1000.0
    assert np.abs(res.stress[:, 2, 2] - szz).max() < 1e-6 * scale
    assert np.abs(res.stress[:, 0, 0] - sxx).max() < 1e-6 * scale
    assert np.abs(res.stress[:, 1, 1] - syy).max() < 1e-6 * scale
    # The walls moved as prescribed: u_x = exx (x - centre) on the east wall.
    east = np.unique(m.boundary_faces[m.face_tags == m.tag_ids["east"]])
    cx = 0.5 * (m.points[:, 0].min() + m.points[:, 0].max())
    np.testing.assert_allclose(res.displacement[east, 0], exx * (m.points[east, 0] - cx), rtol=1e-9, atol=1e-12)


def test_confined_boundaries_carry_the_far_field_and_pins_only_stop_rigid_motion():
    # Walls and bottom 'confined': the far-field state (K0 sigma_v horizontally) is the exact
    # solution of a flat block, so the FE stress equals the reference and the stress minus
    # the confined reference vanishes; minimal pins (6 DOFs) hold it. A tectonic stress on
    # the confined walls adds uniformly to the horizontal stresses.
    m = block()
    walls = {k: "confined" for k in ("bottom", "west", "east", "south", "north")}
    sxx = -10e6
    res = solve(m, cfg(boundary=walls, reference="confined", tectonic_stress={"sxx": sxx}))
    z = centroids(m)[:, 2]
    sv = -RHO * G * (1000.0 - z)
    scale = RHO * G * 1000.0
    assert res.summary["constrained_dofs"] == 6
    assert np.abs(res.stress[:, 2, 2] - sv).max() < 1e-6 * scale
    assert np.abs(res.stress[:, 0, 0] - (K0 * sv + sxx)).max() < 1e-6 * scale
    assert np.abs(res.stress[:, 1, 1] - K0 * sv).max() < 1e-6 * scale
    np.testing.assert_allclose(res.reference[:, 2, 2], sv, rtol=1e-12, atol=1e-6)
    minus = res.stress - res.reference
    assert np.abs(minus[:, 0, 0] - sxx).max() < 1e-6 * scale and np.abs(minus[:, 2, 2]).max() < 1e-6 * scale
    from terramesh.fem.output import fields

    point, cell, face = fields(res)
    assert "stress_minus_confined" in cell and "reference_stress_confined" in cell


def test_prescribed_displacement_and_pressure_tables():
    # A pressure on the east wall against a fixed west wall, rollers elsewhere, no gravity:
    # uniaxial-strain-like compression; sigma_xx = -p everywhere. Then the east wall pushed
    # by a prescribed normal displacement gives the same state for the matching value.
    m = block()
    p = 5e6
    base = {"bottom": "roller", "west": "roller", "south": "roller", "north": "roller", "top": "free"}
    res = solve(m, FeConfig(degree=2, gravity=0.0, young=E, poisson=NU, boundary={**base, "east": {"pressure": p}}))
    assert np.abs(res.stress[:, 0, 0] + p).max() < 1e-6 * p
    ux_east = res.displacement[np.unique(m.boundary_faces[m.face_tags == m.tag_ids["east"]]), 0]
    un = float(ux_east.mean())
    assert un < 0 and np.ptp(ux_east) < 1e-9 * abs(un)
    res2 = solve(m, FeConfig(degree=2, gravity=0.0, young=E, poisson=NU, boundary={**base, "east": {"un": un}}))
    assert np.abs(res2.stress[:, 0, 0] + p).max() < 1e-6 * p
    # A traction vector, and per-component tables: shear on the top with the bottom fixed.
    res3 = solve(m, FeConfig(degree=1, gravity=0.0, young=E, poisson=NU, boundary={"top": {"traction": [1e6, 0, 0]}}))
    assert res3.displacement[:, 0].max() > 0


@pytest.mark.parametrize(
    ("boundary", "extra", "needle"),
    [
        ({"east": {"ux": 0.0, "tx": 1e6}}, {}, "displacement or a traction on component x of 'east', found both"),
        ({"east": {"ux": 0.0, "traction": [0, 0, 1]}}, {}, "found both"),
        ({"east": {"un": 0.0, "pressure": 1.0}}, {}, "normal displacement or a pressure"),
        ({"east": {"ux": float("nan")}}, {}, "finite number"),
        ({"east": {"speed": 1.0}}, {}, "a table of"),
        ({"east": "glued"}, {}, "one of"),
        ({}, {"reference": "hydrostatic"}, "reference"),
        ({}, {"tectonic_strain": {"ezz": 1e-4}}, "tectonic_strain"),
    ],
)
def test_bad_loads_are_refused(boundary, extra, needle):
    with pytest.raises(InputError, match=needle):
        FeConfig(boundary=boundary, **extra)


def test_unconstrained_and_misplaced_loads_are_refused():
    m = block(2, 2)
    free = {k: "free" for k in ("bottom", "west", "east", "south", "north")}
    with pytest.raises(InputError, match=r"translation z.*rotation about x.*rotation about y|free: .*translation"):
        solve(m, FeConfig(boundary={**free, "west": "roller", "south": "roller"}))
    with pytest.raises(InputError, match="unknown"):
        solve(m, FeConfig(boundary={"fault_X": "fixed"}))
    with pytest.raises(InputError, match="tectonic stress"):
        solve(m, FeConfig(tectonic_stress={"sxx": -1e6}))
    with pytest.raises(InputError, match="tectonic strain"):
        solve(m, FeConfig(boundary={"east": "confined"}, tectonic_strain={"exx": -1e-4}))


def _ridge_dem(path, a: float, b: float, h: float, half: float):
    """A plane-strain ridge (b > 0) or valley (b < 0) of Savage's profile as a GeoTIFF: 3 rows
    along the ridge, x from -half a to half a (pixel centres, the crest at x = X0)."""
    from affine import Affine
    from conftest import write_raster

    from terramesh.fem.analytic import ridge_profile

    n = int(round(2 * half * a / h)) + 1
    x = -half * a + h * np.arange(n)
    Z = np.repeat(ridge_profile(x, a, b)[None, :], 3, axis=0)
    return write_raster(path, Z.astype(np.float64), Affine(h, 0, X0 - half * a - h / 2, 0, -h, Y0), UTM)


def _surface_profile(out, a, b):
    """(x, FE surface-parallel stress along the profile, Savage's) on the middle row's top nodes."""
    from terramesh.export.vtu import read_fields
    from terramesh.fem.analytic import ridge_invert, savage_ridge

    m = tm.read_mesh(out)
    point, _ = read_fields(out)
    on = np.isfinite(point["surface_parallel_stress_min"])
    mid = on & np.isclose(m.points[:, 1], np.median(m.points[on, 1]))
    idx = np.flatnonzero(mid)
    idx = idx[np.argsort(m.points[idx, 0])]
    x, z = m.points[idx, 0] - X0, m.points[idx, 2]
    t = np.column_stack([np.ones(len(x)), np.zeros(len(x)), np.gradient(z, x)])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    v = point["stress_nodal"][idx]  # XX YY ZZ XY YZ XZ
    S = np.zeros((len(idx), 3, 3))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2))):
        S[:, i, j] = S[:, j, i] = v[:, k]
    fe = np.einsum("ki,kij,kj->k", t, S, t)
    _, _, sxx, syy, sxy = savage_ridge(ridge_invert(x, z, a, b), a=a, b=b, nu=NU, rho_g=RHO * G)
    c, s = t[:, 0], t[:, 2]
    return x, fe, sxx * c * c + 2 * sxy * c * s + syy * s * s


@pytest.mark.slow
@pytest.mark.parametrize("half,tol", [(15.0, 0.01), (25.0, 0.005)], ids=["15a-1%", "25a-0.5%"])
def test_savage_ridge_in_a_confined_block_through_the_cli(tmp_path, half, tol):
    # Savage, Swolfs & Powers (1985), b/a = 0.5, nu = 0.25, in a block truncated at
    # W = D = 15 a or 25 a: with the half-space far field on the walls and bottom ('confined')
    # the P2 surface-parallel stress at the crest is within 1 % (15 a) / 0.5 % (25 a) of the
    # exact value; the profile's RMS error within 5 a of the crest is reported (asserted
    # under 2 %).
    a, b = 1000.0, 500.0
    x, fe, exact = _ridge_crest(tmp_path, a, b, 100.0, 2, half=half)
    crest = np.argmin(np.abs(x))
    assert abs(exact[crest] / (-RHO * G * b) - 0.4889) < 1e-3
    err = abs(fe[crest] / exact[crest] - 1)
    inner = np.abs(x) <= 5 * a
    rms = float(np.sqrt(np.mean((fe[inner] - exact[inner]) ** 2)) / abs(exact[crest]))
    print(f"Savage ridge W = D = {half:g}a, P2, confined: crest error {100 * err:.2f} %, profile RMS {100 * rms:.2f} %")
    assert err < tol and rms < 0.02, (err, rms)


def test_a_confined_block_under_a_regional_slope_is_balanced_on_its_bottom_not_by_its_pins(tmp_path):
    # Ground tilted 0.3 % (135 m over 45 km): the far field on the walls and bottom is not in
    # equilibrium with the block's weight (it lacks the slope's basal shear), and the three
    # pins took the difference as point forces — sigma_xx half the confined state's at mid
    # depth, 13.6 m of settlement where the column settles 2 m. With the basal balance the
    # centre's column is the laterally confined state under the local surface (the slope's
    # corrections are second order), through the CLI.
    import json

    from affine import Affine
    from conftest import write_raster

    from terramesh.cli.main import main

    rows, cols, d = 20, 25, 1860.0
    Z = (1000.0 + 0.003 * d * np.arange(cols))[None, :].repeat(rows, axis=0)
    dem = write_raster(tmp_path / "tilt.tif", Z.astype(np.float32), Affine(d, 0, X0, 0, -d, Y0), UTM)
    mesh, out = tmp_path / "t.vtu", tmp_path / "t.fe.vtu"
    assert main(["mesh", str(dem), "--depth", "3000", "-o", str(mesh), "--no-report", "-q"]) == 0
    args = ["fe", str(mesh), "-o", str(out), "--confined", "--density", str(RHO), "--poisson", str(NU), "--young", str(E)]
    assert main([*args, "--no-report", "-q"]) == 0
    summary = json.loads(out.with_suffix("").with_suffix(".fe.json").read_text())
    k0 = NU / (1 - NU)
    for p in summary["sigma_zz_probes"]:
        assert abs(p["sigma_zz_Pa"] / p["lithostatic_Pa"] - 1) < 5e-3, p
        assert abs(p["sigma_xx_Pa"] / (k0 * p["sigma_zz_Pa"]) - 1) < 1e-2 and abs(p["sigma_yy_Pa"] / (k0 * p["sigma_zz_Pa"]) - 1) < 1e-2, p
    lam, mu = lame(E, NU)
    H = float(Z.max()) + 3000.0 - float(Z.min())  # (the tallest column)
    assert summary["max_settlement_m"] < 1.25 * RHO * G * H**2 / (2 * (lam + 2 * mu)), summary["max_settlement_m"]
    assert summary["basal_balance"]["of_weight"] > 1e-4  # (there was something to balance)


def test_a_tensile_valley_floor_turns_compressive_under_tectonic_compression(tmp_path):
    # Savage et al. (1985): under gravity alone the floor of a valley (b/a = -0.25) is in
    # tension (+0.83 rho g |b|); Savage & Swolfs (1986): a far-field horizontal compression
    # of a few rho g |b| closes it. Through the CLI, P1, walls and bottom 'confined'.
    from terramesh.cli.main import main

    a, b = 1000.0, -250.0
    dem = _ridge_dem(tmp_path / "valley.tif", a, b, 100.0, 6.0)
    mesh = tmp_path / "v.vtu"
    assert main(["mesh", str(dem), "--bottom", "-6000", "-o", str(mesh), "--no-report", "-q"]) == 0
    floor = {}
    for name, extra in (("gravity", []), ("tectonic", ["--tectonic-stress", f"sxx={-3 * RHO * G * abs(b)}"])):
        out = tmp_path / f"{name}.fe.vtu"
        args = ["fe", str(mesh), "-o", str(out), "--confined", "--boundary", "south=roller", "--boundary", "north=roller"]
        assert main([*args, *extra, "--density", str(RHO), "--poisson", str(NU), "--no-report", "-q"]) == 0
        x, fe, exact = _surface_profile(out, a, b)
        floor[name] = fe[np.argmin(np.abs(x))]
        if name == "gravity":
            assert exact[np.argmin(np.abs(x))] > 0
    assert floor["gravity"] > 0.5 * RHO * G * abs(b) and floor["tectonic"] < -0.5 * RHO * G * abs(b), floor


@pytest.mark.skipif(__import__("shutil").which("ccx") is None, reason="CalculiX (ccx) not installed: apt-get install calculix-ccx")
@pytest.mark.parametrize(
    "toml",
    [
        # A confined block under gravity and a NE-SW tectonic compression: far-field tractions
        # (nodal forces) and the minimal pins.
        "[fe]\ntectonic_stress = {sxx = -20e6, syy = -5e6, sxy = -8e6}\n"
        '[fe.boundary]\nbottom = "confined"\nwest = "confined"\neast = "confined"\nsouth = "confined"\nnorth = "confined"\n',
        # Shortening as wall displacements, a pressure on part of the top, no gravity.
        "[fe]\ngravity = 0.0\ntectonic_strain = {exx = -1e-4, eyy = 3e-5, exy = 2e-5}\n[fe.boundary]\ntop = {pressure = 1e6}\n",
        # P2 (C3D10) with the far field and a tectonic stress.
        "[fe]\ndegree = 2\ntectonic_stress = {sxx = -20e6}\n"
        '[fe.boundary]\nbottom = "confined"\nwest = "confined"\neast = "confined"\nsouth = "confined"\nnorth = "confined"\n',
    ],
    ids=["confined-tectonic-stress", "tectonic-strain-pressure", "p2-c3d10-confined"],
)
def test_calculix_runs_the_tectonic_decks_and_agrees(tmp_path, toml):
    import subprocess

    from affine import Affine
    from conftest import write_raster

    from terramesh.cli.main import main
    from terramesh.fem.calculix import deck_column, read_dat

    i, j = np.meshgrid(np.arange(9), np.arange(7))
    Z = 1200 + 150 * np.exp(-((i - 4) ** 2 + (j - 3) ** 2) / 6.0) + 10 * i
    dem = write_raster(tmp_path / "dem.tif", Z.astype(np.float64), Affine(200.0, 0, X0, 0, -200.0, Y0), UTM)
    mesh = tmp_path / "m.vtu"
    assert main(["mesh", str(dem), "--bottom", "-1500", "--lattice", "uniform", "--layers", "5", "-o", str(mesh), "-q", "--no-report"]) == 0
    cfg = tmp_path / "fe.toml"
    cfg.write_text(toml)
    assert main(["export", str(mesh), str(tmp_path / "deck.inp"), "--calculix", "--config", str(cfg), "-q"]) == 0
    p = subprocess.run(["ccx", "-i", "deck"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and "Job finished" in p.stdout, p.stdout[-2000:]
    m = tm.read_mesh(mesh)
    fe = tm.fem.load_fe_config(cfg)
    pairs = np.sort(m.tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2), axis=1)
    n_nodes = m.n_points + (len(np.unique(pairs, axis=0)) if fe.degree == 2 else 0)  # + mid-edge nodes
    u, s = read_dat(tmp_path / "deck.dat", n_nodes, m.n_tets)
    if fe.degree == 2:
        assert "TYPE=C3D10" in (tmp_path / "deck.inp").read_text()
    ours = solve(m, fe)
    u[: m.n_points, 2] += deck_column(m, fe)[0].w(m.points[:, 2])  # U is relative to the gravity column
    scale = np.abs(ours.stress).max()
    assert np.abs(s - ours.stress).max() <= 1e-6 * scale, np.abs(s - ours.stress).max() / scale
    assert np.abs(u[: m.n_points] - ours.displacement).max() <= 1e-6 * np.abs(ours.displacement).max()


def test_bad_loads_through_the_cli_exit_2_with_one_line(tmp_path, capsys):
    from terramesh.cli.main import main

    m = block(2, 2)
    mesh = tmp_path / "b.vtu"
    tm.write_mesh(m, mesh)
    bad = tmp_path / "bad.toml"
    cases = [
        (["--boundary", "east"], "TAG=KIND"),
        (["--boundary", "east=glued"], "one of"),
        (["--boundary", "fault_X=fixed"], "unknown"),
        (["--tectonic-strain", "exx=abc"], "KEY=VALUE"),
        (["--tectonic-strain", "ezz=1e-4"], "tectonic_strain"),
        (["--tectonic-stress", "sxx=-1e6"], "tectonic stress acts on"),
        (["--config", str(bad)], "displacement or a traction on component x"),
        (["-q", *(x for t in ("bottom", "west", "east", "south", "north") for x in ("--boundary", f"{t}=free"))], "rigid motion"),
    ]
    bad.write_text("[fe.boundary]\neast = {ux = 0.0, traction = [1e6, 0, 0]}\n")
    for extra, needle in cases:
        capsys.readouterr()
        assert main(["fe", str(mesh), "-o", str(tmp_path / "r.vtu"), "--no-report", *extra]) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("terramesh: error: expected") and needle in err[0], (extra, err)
        assert not (tmp_path / "r.vtu").exists() and not (tmp_path / "r.fe.json").exists()


@pytest.mark.parametrize("confined", [False, True], ids=["default-boundaries", "confined"])
def test_flat_column_p1_on_the_default_graded_lattice_through_the_cli(tmp_path, confined):
    # Issue 12: a flat 8 x 8 x 5 km block, default (graded) lattice with its transitions,
    # P1: σzz at mid-depth within 1 % of ρ g d, horizontal displacement ≤ 1e-3 of the
    # vertical one, and the recovered surface-parallel stress at the surface (exact: 0)
    # within 2 % of ρ g h, h the first layer's depth — at the walls too.
    from affine import Affine
    from conftest import write_raster

    from terramesh.cli.main import main
    from terramesh.export.vtu import read_fields

    L, h, D, top = 8000.0, 400.0, 5000.0, 300.0
    n = int(L / h) + 1
    dem = write_raster(tmp_path / "flat.tif", np.full((n, n), top), Affine(h, 0, X0 - h / 2, 0, -h, Y0 + L + h / 2), UTM)
    mesh, out = tmp_path / "f.vtu", tmp_path / "f.fe.vtu"
    assert main(["mesh", str(dem), "--bottom", str(top - D), "-o", str(mesh), "--no-report", "-q"]) == 0
    m = tm.read_mesh(mesh)
    assert m.lattice.kind == "graded" and sum(m.lattice.info["transition_cells"]) > 0
    argv = ["fe", str(mesh), "--density", str(RHO), "--poisson", str(NU), "--no-report", "-q"]
    assert main(argv + (["--confined"] if confined else [])) == 0
    point, _ = read_fields(out)
    u = point["displacement"]
    assert np.abs(u[:, :2]).max() <= 1e-3 * np.abs(u[:, 2]).max()
    surf = np.isfinite(point["surface_parallel_stress_min"])
    s_top = np.abs(np.concatenate([point["surface_parallel_stress_min"][surf], point["surface_parallel_stress_max"][surf]]))
    assert s_top.max() <= 0.02 * RHO * G * h, s_top.max()
    # σzz at mid-depth: the recovered nodal stress of the nodes nearest to it (walls included).
    d = top - m.points[:, 2]
    mid = np.isclose(d, d[np.argmin(np.abs(d - D / 2))])
    szz = point["stress_nodal"][mid, 2]  # XX YY ZZ XY YZ XZ
    assert mid.sum() > 4 and np.abs(szz / (-RHO * G * d[mid]) - 1).max() < 0.01


def _ridge_crest(tmp_path, a, b, h, degree, half=15.0, toml=""):
    """(x, FE, exact-gravity) surface profile of the ridge/valley block W = D = half a, meshed
    and solved through the CLI: default lattice, walls and bottom 'confined', rollers south
    and north (plane strain), the extra ``[fe]`` TOML lines ``toml``."""
    from terramesh.cli.main import main

    tmp_path.mkdir(parents=True, exist_ok=True)
    dem = _ridge_dem(tmp_path / f"r{h:g}.tif", a, b, h, half)
    mesh, out = tmp_path / f"r{h:g}_{degree}.vtu", tmp_path / f"r{h:g}_{degree}.fe.vtu"
    assert main(["mesh", str(dem), "--bottom", str(-half * a), "-o", str(mesh), "--no-report", "-q"]) == 0
    cfg = tmp_path / f"fe{h:g}_{degree}.toml"
    cfg.write_text(
        f"[fe]\ndegree = {degree}\ndensity = {RHO}\npoisson = {NU}\n{toml}\n"
        "[fe.boundary]\nwest = 'confined'\neast = 'confined'\nbottom = 'confined'\nsouth = 'roller'\nnorth = 'roller'\n"
    )
    assert main(["fe", str(mesh), "--config", str(cfg), "--no-report", "-q"]) == 0
    return _surface_profile(out, a, b)


@pytest.mark.slow
def test_savage_ridge_p1_on_the_default_graded_lattice_converges(tmp_path):
    # P1 on the default graded lattice, through the CLI: the recovered surface-parallel stress
    # at the crest against the truncated block's limit (P2 at 100 m on the same block, itself
    # within 1 % of Savage's half-space value) falls at rate >= 1 in h, is within 3 % at
    # 100 m, and within 2 % of Savage's exact value at 50 m.
    a, b = 1000.0, 500.0
    err, exact_err, rms = {}, {}, {}
    x2, p2, ex = _ridge_crest(tmp_path, a, b, 100.0, 2)
    c = np.argmin(np.abs(x2))
    limit = p2[c]
    assert abs(limit / ex[c] - 1) < 0.01
    for h in (200.0, 100.0, 50.0):
        x, fe, exact = _ridge_crest(tmp_path, a, b, h, 1)
        k = np.argmin(np.abs(x))
        err[h] = abs(fe[k] / limit - 1)
        exact_err[h] = fe[k] / exact[k] - 1
        inner = np.abs(x) <= 5 * a
        rms[h] = float(np.sqrt(np.mean((fe[inner] - exact[inner]) ** 2)) / abs(exact[k]))
    rates = [np.log2(err[200.0] / err[100.0]), np.log2(err[100.0] / err[50.0])]
    print(f"P1 crest vs limit {err}, vs exact {exact_err}, rates {rates}, profile RMS {rms}")
    assert min(rates) >= 1.0, rates
    assert err[100.0] <= 0.03 and abs(exact_err[50.0]) <= 0.02


@pytest.mark.slow
@pytest.mark.parametrize("b,h", [(500.0, 100.0), (-250.0, 50.0)], ids=["ridge", "valley"])
def test_savage_swolfs_tectonic_stress_at_the_crest_and_valley_floor(tmp_path, b, h):
    # Savage & Swolfs (1986): gravity plus a far-field horizontal stress ts = ±ρ g |b| (the
    # 'confined' walls carry it at every depth); P2 through the CLI at the crest / floor
    # within 2 % of the closed form (of ρ g |b| where the total nearly cancels).
    from terramesh.fem.analytic import tectonic_surface_stress

    a = 1000.0
    for sign in (1.0, -1.0):
        ts = sign * RHO * G * abs(b)
        x, fe, grav = _ridge_crest(tmp_path / f"s{sign:+.0f}", a, b, h, 2, toml=f"tectonic_stress = {{sxx = {ts}}}")
        exact = grav + tectonic_surface_stress(x, a=a, b=b, ts=ts)
        k = np.argmin(np.abs(x))
        scale = max(abs(exact[k]), RHO * G * abs(b))
        unit = RHO * G * abs(b)
        print(f"b = {b}, ts = {sign:+.0f} rho g |b|: floor/crest FE {fe[k] / unit:+.4f}, exact {exact[k] / unit:+.4f}")
        assert abs(fe[k] - exact[k]) <= 0.02 * scale


def test_boussinesq_point_load_and_the_far_fields_compiled_sum():
    # Boussinesq (1885): in equilibrium (div σ = 0, checked by central differences), the
    # vertical stress over a deep horizontal plane carries the load (∫ σzz dA = -P), the
    # surface is traction free off the load's axis; and the far field's compiled sum over
    # source cells is the same formula summed.
    from terramesh.fem.reference import _boussinesq, boussinesq

    P, nu = 1e9, 0.25
    rng = np.random.default_rng(3)
    x = rng.uniform(-300, 300, (50, 3))
    x[:, 2] = rng.uniform(50, 400, 50)  # depth d > 0

    def S(dx, dy, d):
        return boussinesq(P, dx, dy, d, nu)

    h = 1e-3
    div = np.zeros((50, 3))
    for a, (ex, ey, ez) in enumerate(((h, 0, 0), (0, h, 0), (0, 0, h))):
        # z up: the depth d decreases when z increases.
        dS = (S(x[:, 0] + ex, x[:, 1] + ey, x[:, 2] - ez) - S(x[:, 0] - ex, x[:, 1] - ey, x[:, 2] + ez)) / (2 * h)
        div += dS[:, :, a]
    assert np.abs(div).max() < 1e-6 * P / 50.0**3
    r = np.linspace(0, 4e5, 400001)[1:]
    szz = S(r, 0.0, 100.0)[:, 2, 2]
    force = np.sum(szz * 2 * np.pi * r) * (r[1] - r[0])
    assert abs(force / -P - 1) < 1e-3
    off = S(np.array([30.0, 200.0]), 10.0, 1e-9)
    assert np.abs(off[:, :, 2]).max() < 1e-12 * P
    # The compiled sum: points (k, 3) z up, sources on the plane of each point's local surface.
    k, ns = 7, 11
    pts = np.column_stack([rng.uniform(-1e3, 1e3, (k, 2)), rng.uniform(-900, -100, k)])
    zs = rng.uniform(-50, 50, k)
    nus = np.full(k, nu)
    sx, sy = rng.uniform(-2e3, 2e3, ns), rng.uniform(-2e3, 2e3, ns)
    srho, area = np.full(ns, 2700.0), rng.uniform(1e4, 1e5, ns)
    srz = srho * rng.uniform(-100, 300, ns)
    zc = srz / srho
    out = np.zeros((k, 6))
    _boussinesq(pts, zs, nus, sx, sy, srz, srho, zc, area, 9.81, out)
    Pl = 9.81 * (srz[None, :] - srho[None, :] * zs[:, None]) * area[None, :]
    dd = np.maximum(0.5 * (zc[None, :] + zs[:, None]) - pts[:, 2, None], 1e-6)
    ref = boussinesq(Pl, pts[:, 0, None] - sx[None, :], pts[:, 1, None] - sy[None, :], dd, nus[:, None]).sum(axis=1)
    want = np.stack([ref[:, 0, 0], ref[:, 1, 1], ref[:, 2, 2], ref[:, 0, 1], ref[:, 1, 2], ref[:, 0, 2]], axis=1)
    assert np.allclose(out, want, rtol=1e-10, atol=1e-9 * np.abs(want).max())
