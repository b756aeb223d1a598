"""Geological layers (issue 11): horizons as node levels, the geology rules, materials downstream."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from affine import Affine
from conftest import write_raster

import terramesh as tm
from terramesh.check.topology import face_owners
from terramesh.cli.main import main
from terramesh.errors import InputError

UTM = "EPSG:32638"
D, COLS, ROWS = 100.0, 25, 19
X0, YTOP = 500_000.0, 4_200_000.0


def _xy():
    xc = X0 + D * (np.arange(COLS) + 0.5)
    yc = YTOP - D * (np.arange(ROWS) + 0.5)
    return np.meshgrid(xc, yc)  # (rows, cols)


@pytest.fixture
def model(tmp_path):
    """A 25 x 19 DEM (a ridge over a valley, 900-1300 m) and horizon rasters slightly larger."""
    X, Y = _xy()
    Z = 1000 + 300 * np.exp(-((X - 501_200) ** 2) / 4e5) - 60 * np.exp(-((Y - 4_199_000) ** 2) / 1e5)
    dem = write_raster(tmp_path / "dem.tif", Z.astype(np.float32), Affine(D, 0, X0, 0, -D, YTOP), UTM)
    # Horizon rasters on a coarser, larger grid in lon/lat: reprojected and resampled.
    from pyproj import Transformer

    to_ll = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    lon0, lat1 = to_ll.transform(X0 - 500, YTOP + 500)
    lon1, lat0 = to_ll.transform(X0 + COLS * D + 500, YTOP - ROWS * D - 500)
    n = 40
    lon = np.linspace(lon0, lon1, n)
    lat = np.linspace(lat1, lat0, n)
    LON, LAT = np.meshgrid(lon, lat)
    ex, ey = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(LON, LAT)
    # "sed": a smooth surface at 1050 m dipping east: above the valley floor (absent there),
    # below the ridge. "upper": about 400 m, rising to cross "sed" in the north-east corner.
    sed = 1050.0 - 0.02 * (ex - X0)
    upper = 400.0 + 1.2 * np.clip((ey - (YTOP - 400)) + (ex - (X0 + 1800)), 0, None)
    t = Affine(
        (lon1 - lon0) / (n - 1), 0, lon0 - (lon1 - lon0) / (n - 1) / 2, 0, (lat0 - lat1) / (n - 1), lat1 - (lat0 - lat1) / (n - 1) / 2
    )
    sed_p = write_raster(tmp_path / "sed.tif", sed.astype(np.float32), t, "EPSG:4326")
    up_p = write_raster(tmp_path / "upper.tif", upper.astype(np.float32), t, "EPSG:4326")
    return dem, sed_p, up_p, Z


def _layers(sed, upper, **last):
    return [
        {"name": "sediments", "base": str(sed)},
        {"name": "upper", "base": str(upper)},
        {"name": "middle", "base": -800.0},
        {"name": "lower", **last},
    ]


def test_layered_block_rules_and_checks(model):
    dem, sed, upper, Z = model
    cfg = tm.MeshConfig(dem=str(dem), bottom=-2000.0, layer=_layers(sed, upper), lattice="uniform", layers=16, diagonal="best_fit")
    res = tm.build_mesh(cfg)
    m, g = res.mesh, res.geology
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    for k in ("material_volumes", "materials_tagged", "materials_closed"):
        assert k in res.report.checks
    assert res.report.checks["material_volumes"].value <= 1e-9
    assert m.material_names == {1: "sediments", 2: "upper", 3: "middle", 4: "lower"}
    assert {"horizon_sediments", "horizon_upper", "horizon_middle"} <= set(m.tag_names.values())
    # Crossing horizons: "upper" rises above "sediments" in a corner and is cut (warned).
    assert any("above the base of 'sediments'" in n and n.endswith("cut") for n in g.notes)
    # Rule 1 (outcrop): where the sediment base is above the DEM the crust reaches the top.
    top = m.boundary_faces[m.face_tags == m.tag_ids["top"]]
    from terramesh.check.topology import face_owners

    owner, _ = face_owners(m.tets, top)
    top_mats = set(np.unique(m.materials[owner]).tolist())
    assert {1, 2} <= top_mats
    # No flat tets: every tet positive, every merged node in one place only.
    from terramesh.check.geometry import signed_volumes

    assert signed_volumes(m.points, m.tets).min() > 0 and m.lattice.info["merged_nodes"] > 0
    # The node levels lie exactly on the clipped horizons: every node of a horizon_<name>
    # face sits at the model's base of <name> at that grid node.
    grid = res.grid
    for k, name in enumerate(g.names[:-1]):
        f = m.boundary_faces[m.face_tags == m.tag_ids[f"horizon_{name}"]]
        p = m.points[np.unique(f)]
        i = np.searchsorted(grid.x, p[:, 0])
        j = np.searchsorted(grid.y, p[:, 1])
        assert np.array_equal(grid.x[i], p[:, 0]) and np.array_equal(grid.y[j], p[:, 1])
        assert np.array_equal(g.bases[k][i, j], p[:, 2]), name
    # Per-material volumes add up to the block, each against its exact value.
    vols = np.bincount(m.materials, weights=signed_volumes(m.points, m.tets))[1:]
    assert np.isclose(vols.sum(), res.report.stats["volume"], rtol=1e-12)
    q = res.report.stats["quality_per_material"]
    assert set(q) == set(g.names) and all(v["min_dihedral_deg"] > 0 for v in q.values())


def test_crossing_strict_bottom_drop_and_collapse(model):
    dem, sed, upper, Z = model
    with pytest.raises(InputError, match="expected horizons that do not cross \\(strict\\), found the base of 'upper' above"):
        tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-2000.0, layer=_layers(sed, upper), strict_horizons=True))
    # A bottom above "middle"'s base: it is dropped with the layer under it, warned.
    res = tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-500.0, layer=_layers(sed, upper)))
    assert res.geology.names == ("sediments", "upper", "middle") and res.geology.dropped == ("lower",)
    assert res.report.valid and any("under the bottom: dropped with ['lower']" in n for n in res.geology.notes)
    # Collapse: a 40 m minimum thickness removes the thin sediment margins entirely.
    thin = tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-2000.0, layer=_layers(sed, upper), min_thickness=40.0))
    base = tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-2000.0, layer=_layers(sed, upper), min_thickness=0.0))
    assert thin.report.valid and base.report.valid
    for res in (thin, base):
        g = res.geology
        t = np.asarray(res.grid.z) - g.bases[0]
        assert not np.any((t > 0) & (t < g.min_thickness))  # nothing left thinner than the minimum
    assert thin.mesh.lattice.info["merged_nodes"] > base.mesh.lattice.info["merged_nodes"]


def test_every_kind_of_base(model, tmp_path):
    dem, sed, upper, Z = model
    X, Y = _xy()
    picks = tmp_path / "picks.csv"
    lines = ["x,y,z"] + [f"{x},{y},{-600.0 - 0.05 * (x - X0)}" for x, y in zip(X.ravel()[::3], Y.ravel()[::3], strict=True)]
    # cover the corners of the block too (the picks' hull must hold every node)
    for x, y in ((X0 - 200, YTOP + 200), (X0 + 2700, YTOP + 200), (X0 - 200, YTOP - 2100), (X0 + 2700, YTOP - 2100)):
        lines.append(f"{x},{y},{-600.0 - 0.05 * (x - X0)}")
    picks.write_text("\n".join(lines))
    thick = write_raster(
        tmp_path / "thick.tif", np.full((ROWS + 4, COLS + 4), 150.0, np.float32), Affine(D, 0, X0 - 2 * D, 0, -D, YTOP + 2 * D), UTM
    )
    layers = [
        {"name": "cover", "base": {"depth": 20.0}},
        {"name": "sand", "base": {"thickness": str(thick)}},
        {"name": "crust", "base": {"points": str(picks), "crs": UTM}},
        {"name": "deep", "base": -1500.0},
    ]
    res = tm.build_mesh(tm.MeshConfig(dem=str(dem), layer=layers, lattice="uniform", layers=10))
    g, grid = res.geology, res.grid
    assert res.report.valid and res.layering.z_bottom == -1500.0
    np.testing.assert_allclose(g.bases[0], grid.z - 20.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.bases[1], grid.z - 170.0, rtol=0, atol=1e-3)  # 150 m under the cover
    Xg, _ = np.meshgrid(grid.x, grid.y, indexing="ij")
    np.testing.assert_allclose(g.bases[2], -600.0 - 0.05 * (Xg - X0), atol=1e-6)  # linear picks: exact


def _refused(capsys, argv, needle, tmp_path):
    capsys.readouterr()
    code = main([str(a) for a in argv] + ["--no-report"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], (argv, err)
    assert not list(tmp_path.glob("out*")), "partial output left"


def test_bad_layer_inputs_exit_2(model, tmp_path, capsys):
    dem, sed, upper, Z = model
    out = tmp_path / "out.vtu"
    small = write_raster(tmp_path / "small.tif", np.zeros((5, 5), np.float32), Affine(D, 0, X0, 0, -D, YTOP), UTM)
    corrupt = tmp_path / "corrupt.tif"
    corrupt.write_bytes(sed.read_bytes()[:300])
    neg = write_raster(
        tmp_path / "neg.tif", np.full((ROWS + 4, COLS + 4), -5.0, np.float32), Affine(D, 0, X0 - 2 * D, 0, -D, YTOP + 2 * D), UTM
    )
    base = ["mesh", dem, "-o", out, "--bottom", -2000]
    cases = [
        (["--layer", f"a={tmp_path / 'missing.tif'}", "--layer", "b"], "found nothing"),
        (["--layer", f"a={corrupt}", "--layer", "b"], "expected"),
        (["--layer", f"a={small}", "--layer", "b"], "to cover the block, found"),
        (["--layer", "a=100", "--layer", "a"], "every layer name once"),
        (["--layer", "a=5000", "--layer", "b"], "below the topography somewhere"),
        (["--layer", f"a={sed}", "--layer", f"b={upper}", "--layer", "c", "--strict-horizons"], "do not cross"),
        (["--layer", f"a=thickness:{neg}", "--layer", "b"], "negative"),
        (["--layer", "a=100", "--layer", "b=-3000"], "the block bottom once"),
        (["--layer", "a=100", "--layer", "b=depth:50"], "the last layer 'b' to reach the block bottom"),
    ]
    for extra, needle in cases:
        _refused(capsys, base + extra, needle, tmp_path)
    assert "lon" in _message(capsys, base + ["--layer", f"a={small}", "--layer", "b"])  # the area, also in lon/lat
    # An FE material for a layer that does not exist.
    assert main([str(a) for a in base] + ["--layer", "a=100", "--layer", "b", "--no-report", "-q"]) == 0
    cfg = tmp_path / "fe.toml"
    cfg.write_text("[fe.materials.granite]\ndensity = 2600.0\n")
    capsys.readouterr()
    assert main(["fe", str(out), "--config", str(cfg), "-q", "--no-report"]) == 2
    assert "unknown ['granite']" in capsys.readouterr().err


def _message(capsys, argv):
    capsys.readouterr()
    main([str(a) for a in argv] + ["--no-report"])
    return capsys.readouterr().err


def test_layered_overburden_is_exact_with_p2(tmp_path):
    # Flat top, two layers of different density on a laterally confined block: σzz is the
    # layered overburden exactly (P2 holds the piecewise-quadratic displacement).
    from pyproj import CRS

    g = tm.Grid(X0 + 250.0 * np.arange(5), YTOP + 250.0 * np.arange(5), np.full((5, 5), 1000.0), CRS.from_user_input(UTM))
    from terramesh.volume.geology import build_geology
    from terramesh.volume.layered import layered_lattice

    specs = tm.MeshConfig(layer=[{"name": "soft", "base": 400.0}, {"name": "hard"}]).layer
    geo = build_geology(specs, g, -1000.0)
    s = tm.triangulate_surface(g)
    m = layered_lattice(s, geo.bases.reshape(2, -1), [3, 5], geo.names)
    cfg = tm.fem.FeConfig(degree=2, materials={"soft": {"density": 2000.0}, "hard": {"density": 3000.0}}, depths=(300.0, 600.0, 1500.0))
    res = tm.fem.solve(m, cfg)

    def exact(d):
        return -9.81 * (2000.0 * np.minimum(d, 600.0) + 3000.0 * np.maximum(d - 600.0, 0.0))

    d = np.array([100.0, 300.0, 550.0, 650.0, 900.0, 1500.0, 1950.0])
    pts = np.column_stack([np.full(len(d), X0 + 510.0), np.full(len(d), YTOP + 490.0), 1000.0 - d])
    szz = tm.fem.probe_stress(res, pts, recovered=False)[:, 2, 2]  # the FE stress itself
    np.testing.assert_allclose(szz, exact(d), rtol=1e-6)
    for p in res.summary["sigma_zz_probes"]:  # the summary's layered reference
        assert abs(p["lithostatic_Pa"] / exact(p["depth_m"]) - 1) < 1e-3, p


@pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX (ccx) not installed: apt-get install calculix-ccx")
def test_calculix_runs_the_layered_deck_and_agrees(model, tmp_path):
    from terramesh.fem.calculix import read_dat

    dem, sed, upper, Z = model
    out = tmp_path / "lay.vtu"
    layers = ["--layer", f"sediments={sed}", "--layer", "crust"]
    argv = ["mesh", str(dem), "-o", str(out), "--bottom", "0", "--lattice", "uniform", "--layers", "4", *layers]
    assert main([*argv, "-q", "--no-report"]) == 0
    cfg = tmp_path / "fe.toml"
    cfg.write_text(
        "[fe.materials.sediments]\ndensity = 2100.0\nyoung = 7e9\npoisson = 0.38\n"
        "[fe.materials.crust]\ndensity = 2650.0\nyoung = 75e9\npoisson = 0.25\n"
    )
    assert main(["export", str(out), str(tmp_path / "lay.inp"), "--calculix", "--config", str(cfg), "-q"]) == 0
    deck = (tmp_path / "lay.inp").read_text()
    assert deck.count("*MATERIAL") == 2 and deck.count("*SOLID SECTION") == 2
    p = subprocess.run(["ccx", "-i", "lay"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and "Job finished" in p.stdout, p.stdout[-2000:]
    m = tm.read_mesh(out)
    _, s = read_dat(tmp_path / "lay.dat", m.n_points, m.n_tets)
    assert main(["fe", str(out), "--config", str(cfg), "-o", str(tmp_path / "r.vtu"), "-q", "--no-report"]) == 0
    ours = tm.fem.solve(m, tm.fem.load_fe_config(cfg))
    err = np.abs(s[:, 2, 2] - ours.stress[:, 2, 2]).max() / np.abs(ours.stress[:, 2, 2]).max()
    assert err <= 1e-6, err
    summary = json.loads((tmp_path / "r.fe.json").read_text())
    assert set(summary["materials"]) == {"sediments", "crust"}


def test_faults_and_horizons_cut_each_other_conformingly(model, tmp_path):
    # A vertical fault through the layered block: its surface is split along its intersection
    # line with each horizon (the line's edges are edges of both surfaces), both stay tagged.
    pytest.importorskip("gmsh")
    dem, sed, upper, Z = model
    trace = tmp_path / "f.geojson"
    trace.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "crs": {"type": "name", "properties": {"name": "EPSG:32638"}},
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"name": "F1", "average_dip": 90},
                        "geometry": {"type": "LineString", "coordinates": [[500_600, 4_198_300], [501_900, 4_199_800]]},
                    }
                ],
            }
        )
    )
    cfg = tm.MeshConfig(
        dem=str(dem),
        bottom=-2000.0,
        layer=_layers(sed, upper),
        lattice="uniform",
        layers=12,
        faults=str(trace),
        fault_size=150.0,
        fault_influence=800.0,
        background_size=300.0,
    )
    res = tm.build_mesh(cfg)
    m = res.mesh
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    assert [f.name for f in m.faults] == ["F1"] and m.lattice.kind == "uniform"

    def edges(name):
        F = m.boundary_faces[m.face_tags == m.tag_ids[name]]
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        return {tuple(x) for x in e.tolist()}

    fault = edges("fault_F1")
    for h in ("horizon_upper", "horizon_middle"):
        line = fault & edges(h)
        assert len(line) > 5, h  # the intersection line, shared edge by edge
        nodes = np.unique(np.array(sorted(line)))
        # a line across the block along the trace: its nodes span most of the trace's length
        span = np.ptp(m.points[nodes, 0])
        assert span > 0.8 * 1300.0, (h, span)


def _traces(path, *features):
    feats = [
        {"type": "Feature", "properties": props, "geometry": {"type": "LineString", "coordinates": coords}} for props, coords in features
    ]
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": UTM}}, "features": feats}))
    return path


def _edges(m, name):
    F = m.boundary_faces[m.face_tags == m.tag_ids[name]]
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return {tuple(x) for x in e.tolist()}


def test_hybrid_lattice_horizons_and_dipping_faults_cut_each_other(model, tmp_path):
    # The default lattice with faults and layers: the horizons that crop out or cross (sediments,
    # upper) are column levels, exact on the columns' nodes and merged where a layer is absent;
    # the deep one (middle, tilted so that it leaves the block through the bottom) is a surface
    # of gmsh's zone, clipped exactly by the bottom. A vertical and a dipping fault cut every
    # horizon along a line of shared edges; per-material volumes are exact.
    pytest.importorskip("gmsh")
    dem, sed, upper, Z = model
    X, Y = _xy()
    tilt = write_raster(tmp_path / "mid.tif", (-900.0 - 0.9 * (X - X0)).astype(np.float32), Affine(D, 0, X0, 0, -D, YTOP), UTM)
    trace = _traces(
        tmp_path / "f.geojson",
        ({"name": "V", "average_dip": 90}, [[500_600, 4_198_300], [501_900, 4_199_800]]),
        ({"name": "D", "average_dip": 75, "dip_dir": "S"}, [[500_200, 4_199_550], [501_200, 4_199_650]]),
    )
    layers = _layers(sed, upper)
    layers[2]["base"] = str(tilt)
    cfg = tm.MeshConfig(
        dem=str(dem), bottom=-2000.0, layer=layers, faults=str(trace), fault_size=150.0, fault_influence=800.0, background_size=300.0
    )
    res = tm.build_mesh(cfg)
    m, info = res.mesh, res.mesh.lattice.info
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    assert m.lattice.kind == "hybrid" and {f.name: f.dip for f in m.faults} == {"V": 90.0, "D": 75.0}
    assert res.report.checks["material_volumes"].value <= 1e-9
    assert info["column_horizons"] == ["sediments", "upper"]
    assert {"horizon_sediments", "horizon_upper", "horizon_middle"} <= set(m.tag_names.values())
    # The middle base dips under the bottom inside the block: the layer under it is absent
    # there, and the horizon's faces end on the bottom.
    hm = np.unique(m.boundary_faces[m.face_tags == m.tag_ids["horizon_middle"]])
    assert m.points[hm, 2].min() == -2000.0 and np.ptp(m.points[hm, 0]) < 0.9 * np.ptp(m.points[:, 0])
    # Misfits: column horizons exact on vertical columns (leaning ones within a metre), the
    # tilted plane exact in gmsh's zone (a plane is its own spline).
    assert info["horizon_misfit_m"]["upper"] < 1.0 and info["horizon_misfit_m"]["middle"] < 1e-3
    # Outcrops: the crust reaches the top where the sediment base is above the DEM.
    top = m.boundary_faces[m.face_tags == m.tag_ids["top"]]
    owner = face_owners(m.tets, top)[0]
    assert np.any(m.materials[owner] == 1) and np.any(m.materials[owner] == 2)
    for fault in ("fault_V", "fault_D"):
        f = _edges(m, fault)
        for h in ("horizon_upper", "horizon_middle"):
            line = f & _edges(m, h)
            assert len(line) >= 3, (fault, h)  # the intersection line, shared edge by edge


def test_graded_lattice_carries_the_horizons(model):
    # The default lattice with layers: each horizon an interface of the graded plan,
    # represented on the nodes of the level at its depth (misfit measured), coarsening below
    # the layers that pinch out, exact per-material volumes between the represented surfaces.
    dem, sed, upper, Z = model
    res = tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-4000.0, layer=_layers(sed, upper)))
    m, g = res.mesh, res.geology
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    assert m.lattice.kind == "graded" and max(m.lattice.info["levels"]) >= 1  # it does coarsen
    assert res.report.checks["material_volumes"].value <= 1e-9
    assert set(m.material_names.values()) == set(g.names)
    assert {f"horizon_{n}" for n in g.names[:-1]} <= set(m.tag_names.values())
    misfit = m.lattice.info["horizon_misfit_m"]
    assert set(misfit) == set(g.names[:-1]) and all(v >= 0 for v in misfit.values())
    assert misfit["sediments"] == 0.0  # a horizon in the surface-spacing zone is on the DEM's own nodes
    assert m.n_tets < m.lattice.uniform_tets
    with pytest.raises(InputError, match="--lattice uniform with --layers"):
        tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-4000.0, layer=_layers(sed, upper), layers=12))
    with pytest.raises(InputError, match="expected --faults with --lattice hybrid"):
        tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-4000.0, layer=_layers(sed, upper), lattice="hybrid"))


def test_horizons_close_in_depth_keep_their_interfaces_in_order(model):
    """Two horizons whose mean depths fall in one plan layer, the first snapped to its lower
    interface: the second was inserted above that interface — the horizons' interfaces out of
    order, the exact volumes giving the layer above the one between them (material_volumes
    FAILED on a sound mesh). It now goes under it, in order, and the block is VALID."""
    from terramesh.volume.graded import Plan, plan_with_horizons

    plan = Plan(np.array([0.0, 100.0, 200.0, 400.0, 800.0]), np.array([0, 0, 0, 1, 2]), [None] * 3, [None] * 3)
    out, hk = plan_with_horizons(plan, np.array([170.0, 180.0]))
    assert list(hk) == sorted(set(hk.tolist())) and np.all(np.diff(out.depths) >= 0)
    dem, sed, upper, Z = model
    layers = [{"name": "a", "base": {"depth": 170.0}}, {"name": "b", "base": {"thickness": 12.0}}, {"name": "c"}]
    res = tm.build_mesh(tm.MeshConfig(dem=str(dem), bottom=-4000.0, layer=layers))
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    hk = res.mesh.lattice.info["horizon_interfaces"]
    assert hk == sorted(hk) and len(set(hk)) == len(hk)


def test_a_layer_absent_from_the_whole_block_is_refused(model, tmp_path, capsys):
    """A base at or above the base over it at every node (two LITHO1.0 rasters given the
    wrong way round) would leave its layer absent from the whole block: refused, as a base
    above the topography everywhere is, asking whether the two are swapped — it was meshed,
    its material empty, with 'material volumes' FAILED on the graded lattice."""
    from conftest import write_raster

    from terramesh.cli.main import main

    dem, sed, upper, Z = model
    X, Y = _xy()
    t = Affine(D, 0, X0, 0, -D, YTOP)
    deep = write_raster(tmp_path / "deep.tif", (-1500.0 + 200.0 * np.sin(X / 400.0)).astype(np.float32), t, UTM)
    shallow = write_raster(tmp_path / "shallow.tif", (500.0 + 80.0 * np.cos(Y / 250.0)).astype(np.float32), t, UTM)
    args = ["mesh", str(dem), "--bottom", "-4000", "--layer", f"a={deep}", "--layer", f"b={shallow}", "--layer", "c", "--no-report"]
    assert main([*args, "-o", str(tmp_path / "m.vtu")]) == 2
    err = capsys.readouterr().err
    assert "layer 'b' would be absent from the whole block" in err and "the wrong way round" in err
    assert not (tmp_path / "m.vtu").exists()
    swapped = ["mesh", str(dem), "--bottom", "-4000", "--layer", f"b={shallow}", "--layer", f"a={deep}", "--layer", "c", "--no-report"]
    assert main([*swapped, "--json", "-q", "-o", str(tmp_path / "m.vtu")]) == 0


def test_documented_defaults():
    # README: "a layer thinner than --min-thickness (default 1 m) is absent there".
    assert tm.MeshConfig().min_thickness == 1.0 and tm.MeshConfig().strict_horizons is False


def test_cli_layer_syntax():
    from terramesh.input.horizons import parse_cli_layer

    assert parse_cli_layer("crust") == {"name": "crust"}
    assert parse_cli_layer("a=-300") == {"name": "a", "base": -300.0}
    assert parse_cli_layer("a=depth:500") == {"name": "a", "base": {"depth": 500.0}}
    assert parse_cli_layer("a=thickness:150") == {"name": "a", "base": {"thickness": 150.0}}
    assert parse_cli_layer("a=x.grd@EPSG:4326") == {"name": "a", "base": {"raster": "x.grd", "crs": "EPSG:4326"}}
    assert parse_cli_layer("a=points:p.csv@EPSG:32638") == {"name": "a", "base": {"points": "p.csv", "crs": "EPSG:32638"}}
    assert parse_cli_layer("a=thickness:t.tif") == {"name": "a", "base": {"thickness": "t.tif"}}


@pytest.mark.parametrize("lattice", ["uniform", "graded"])
def test_random_layered_blocks_are_valid(lattice):
    # Property test: random relief and random horizons that cross the topography, cross each
    # other and pinch out give a valid, conforming mesh whose per-material volumes are exact
    # (both lattices), whatever the minimum thickness.
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
    from pyproj import CRS

    from terramesh.input.horizons import parse_layers
    from terramesh.volume.geology import build_geology

    utm = CRS.from_epsg(32638)

    @settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(nx=st.integers(5, 14), ny=st.integers(4, 11), seed=st.integers(0, 10_000), min_t=st.sampled_from([0.0, 1.0, 30.0]))
    def check(nx, ny, seed, min_t):
        rng = np.random.default_rng(seed)
        z = 800.0 + np.cumsum(np.cumsum(rng.normal(0, 25, (nx, ny)), axis=0), axis=1)
        g = tm.Grid(4e5 + 90.0 * np.arange(nx), 4.2e6 + 110.0 * np.arange(ny), z, utm)
        zmin, zmax = float(z.min()), float(z.max())
        bases = [
            zmin + 0.6 * (zmax - zmin) + rng.normal(0, 0.3 * (zmax - zmin) + 1, (nx, ny)),  # crosses the topography
            zmin - 150.0 + rng.normal(0, 120.0, (nx, ny)),  # and may rise above the one over it
        ]
        specs = parse_layers([{"name": "a", "base": 0.0}, {"name": "b", "base": 0.0}, {"name": "c"}])
        # (constant placeholders, replaced by the random surfaces sampled on the grid)
        import terramesh.volume.geology as geo_mod

        sampled = iter(bases)
        orig = geo_mod.sample_base
        geo_mod.sample_base = lambda base, grid, name: next(sampled)
        try:
            model = build_geology(specs, g, zmin - 900.0, min_thickness=min_t)
        finally:
            geo_mod.sample_base = orig
        s = tm.triangulate_surface(g)
        if lattice == "uniform":
            from terramesh.volume.layered import layer_volumes, layered_lattice

            B = model.bases.reshape(model.n_layers, -1)
            m = layered_lattice(s, B, [2] * model.n_layers, model.names)
            expected = layer_volumes(s, B)
        else:
            from terramesh.volume.graded import graded_layered_lattice, make_plan

            def plan_for(fine):
                return make_plan(nx, ny, 90.0, 900.0, surface_layers=2, fine_depth=fine)

            m, info = graded_layered_lattice(s, plan_for, model.bases.reshape(model.n_layers, -1), model.names)
            expected = info["volumes"]
        r = tm.validate(m, material_volumes=expected)
        assert r.valid, {k: r.checks[k].message for k in r.failed()}
        built.append(m.lattice.info.get("merged_nodes", 0))

    built = []
    check()
    assert len(built) >= 10 and any(built), built  # the examples ran, and some merged absent layers


def test_a_regional_horizon_raster_is_read_over_the_block_only(model, tmp_path, monkeypatch):
    """A base raster much larger than the block (a regional horizon grid) is read over the
    block only — its pixels the sampling can touch (`grid.crop_window` of the grid's box) —
    and samples to the very values the whole raster gives."""
    from conftest import write_raster

    from terramesh.input import dem as dem_mod
    from terramesh.input import horizons as H

    dem, sed, upper, Z = model
    grid = tm.to_grid(tm.read_dem(dem))
    rng = np.random.default_rng(2)
    big = (400.0 + np.cumsum(rng.normal(0, 3, (300, 400)), axis=0)).astype(np.float32)
    path = write_raster(tmp_path / "regional.tif", big, Affine(30.0, 0, X0 - 4000, 0, -30.0, YTOP + 4000), UTM)
    base = H.parse_layers([{"name": "a", "base": str(path)}, {"name": "b"}])[0].base
    read = []
    real = dem_mod.read_dem
    monkeypatch.setattr(dem_mod, "read_dem", lambda *a, **k: read.append(k.get("window")) or real(*a, **k))
    windowed = H.sample_base(base, grid, "a")
    monkeypatch.setattr(H, "_block_window", lambda base, grid: None)
    whole = H.sample_base(base, grid, "a")
    r0, r1, c0, c1 = read[0]
    assert (r1 - r0) * (c1 - c0) < 0.1 * big.size and read[1] is None
    np.testing.assert_array_equal(windowed, whole)
