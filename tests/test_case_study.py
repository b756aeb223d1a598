"""The paper's study area: East Azerbaijan from real ETOPO2 data (skips without ../shared/data)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_data
from pyproj import Transformer
from scipy import ndimage

import terramesh as tm
from terramesh.config import load_config
from terramesh.pipeline import run
from terramesh.records import TAG_IDS

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "east_azerbaijan.toml"
SAHAND = (46.43, 37.74)  # lon, lat of the summit
SABALAN = (47.82, 38.27)


def _km(tr, xy, lonlat):
    x, y = tr.transform(*lonlat)
    return float(np.hypot(xy[0] - x, xy[1] - y) / 1000.0)


@needs_data
def test_east_azerbaijan_block(tmp_path):
    out = tmp_path / "ea.vtu"
    cfg = load_config(EXAMPLE, {"output": [str(out), str(tmp_path / "ea.msh")]})
    res = run(cfg)
    assert res.report.valid, res.report.failed()
    assert res.grid.crs.to_epsg() == 32638
    assert res.layering.z_bottom == -30_000.0
    # The block covers 45–48°E, 37.5–38.75°N (its inner rectangle in UTM 38N).
    to_ll = Transformer.from_crs(32638, 4326, always_xy=True)
    lo, hi = res.mesh.bounds()
    w, s = to_ll.transform(lo[0], lo[1])
    e, n = to_ll.transform(hi[0], hi[1])
    # (the parallels curve in UTM, so the inner rectangle loses a few km at the corners)
    assert 45.0 <= w < 45.1 and 47.9 < e <= 48.0 and 37.5 <= s < 37.6 and 38.65 < n <= 38.75

    # Read back what was written and find the high regions of its top surface.
    m = tm.read_mesh(out)
    assert tm.validate(m).valid
    top = np.unique(m.boundary_faces[m.face_tags == TAG_IDS["top"]])
    p = m.points[top]
    xs, ys = np.unique(p[:, 0]), np.unique(p[:, 1])
    z = np.full((len(xs), len(ys)), np.nan)
    z[np.searchsorted(xs, p[:, 0]), np.searchsorted(ys, p[:, 1])] = p[:, 2]
    assert np.all(np.isfinite(z))  # the top nodes are exactly a structured grid
    labels, count = ndimage.label(z > 2500.0)
    peaks = ndimage.maximum(z, labels, np.arange(1, count + 1))
    where = ndimage.maximum_position(z, labels, np.arange(1, count + 1))
    first, second = np.argsort(peaks)[::-1][:2]
    to_utm = Transformer.from_crs(4326, 32638, always_xy=True)
    sabalan = (xs[where[first][0]], ys[where[first][1]])
    sahand = (xs[where[second][0]], ys[where[second][1]])
    # ETOPO2 is a 2′ (~3 km) grid: the summits land within a couple of cells.
    assert _km(to_utm, sabalan, SABALAN) < 12.0, "highest region is not Sabalan"
    assert _km(to_utm, sahand, SAHAND) < 12.0, "second highest region is not Sahand"
    assert peaks[first] > 3800 and 3000 < peaks[second] < 3300


@needs_data
def test_east_azerbaijan_under_gravity(tmp_path):
    # The case-study block solved under its own weight (P1, 2700 kg/m³, 50 GPa, ν = 0.25;
    # fixed base at -30 km, rollers on the sides).
    from scipy.interpolate import RegularGridInterpolator

    from terramesh.fem import FeConfig, probe_stress, solve

    res = tm.build_mesh(load_config(EXAMPLE, {"output": [str(tmp_path / "ea.vtu")]}))
    m = res.mesh
    fe = solve(m, FeConfig())
    assert fe.summary["relative_residual"] < 1e-8
    # Deep stress is lithostatic: the mean σzz over a horizontal section at -20 and -25 km
    # against the weight of the mean column above it, within 2 %.
    lo, hi = m.bounds()
    X, Y = np.meshgrid(np.linspace(lo[0], hi[0], 14)[1:-1], np.linspace(lo[1], hi[1], 10)[1:-1])
    z_top = res.grid.z.mean()
    for z in (-20_000.0, -25_000.0):
        s = probe_stress(fe, np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z)]))[:, 2, 2]
        assert abs(s.mean() / (-2700.0 * 9.81 * (z_top - z)) - 1) < 0.02
    # Topographic stress pattern (Savage et al. 1985, gravity alone): the surface-parallel
    # stress at the surface is more compressive under ridge crests than in valley floors
    # (which can be in tension). Ridges and valleys: the top quartiles of the DEM minus its 10 km smoothing.
    g = res.grid
    relief = g.z - ndimage.gaussian_filter(g.z, 3.0, mode="nearest")
    c = m.points[m.boundary_faces[fe.top_faces]].mean(axis=1)
    r = RegularGridInterpolator((g.x, g.y), relief)(c[:, :2])
    lo_q, hi_q = np.percentile(r, [25, 75])
    mean_tt = fe.surface_stress.mean(axis=1)
    ridge, valley = mean_tt[r > hi_q].mean(), mean_tt[r < lo_q].mean()
    assert ridge < 0 and ridge < valley, (ridge, valley)
    assert valley - ridge > 2e6  # MPa-scale difference, not noise


FAULTS = EXAMPLE.parents[2] / "shared" / "data" / "faults" / "gem_gaf_2017_east_azerbaijan_clipped.geojson"


def _components(faces: np.ndarray) -> int:
    """How many edge-connected surfaces the triangles (k, 3) form (sort + unique over edges)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, inv = np.unique(e, axis=0, return_inverse=True)
    owner = np.tile(np.arange(len(faces)), 3)
    g = sp.coo_matrix((np.ones(len(owner)), (owner, inv.ravel())), shape=(len(faces), inv.max() + 1)).tocsr()
    return connected_components(g @ g.T, directed=False)[0]


@needs_data
@pytest.mark.slow
def test_east_azerbaijan_with_gem_faults(tmp_path):
    # The case study with every GEM trace of the clipped file that falls in the block, with
    # the file's dips and dip directions (right-hand rule), through the CLI as the README
    # runs it: 1 km near the faults, the DEM's own 3.3 km elsewhere. Each fault is one
    # connected conforming surface tagged fault_<name> at the file's dip, and no tet is a
    # sliver.
    pytest.importorskip("gmsh")
    from conftest import fault_dip, fault_faces

    from terramesh.cli.main import main

    out = tmp_path / "eaf.vtu"
    assert main(["mesh", "--config", str(EXAMPLE.with_name("east_azerbaijan_faults.toml")), "-o", str(out), "-q", "--no-report"]) == 0
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["valid"]
    q = report["quality"]
    assert q["min_dihedral_deg"] >= 5.0 and q["min_dihedral_p1_deg"] >= 15.0, (q["min_dihedral_deg"], q["min_dihedral_p1_deg"])
    m = tm.read_mesh(out)
    assert len(m.faults) >= 8 and all(f.dip < 90.0 for f in m.faults)  # the file's dips, none made vertical
    lo, hi = m.bounds()
    from terramesh.input.faults import read_faults

    parts = {f.name: len(f.parts) for f in read_faults(FAULTS, m.crs, (lo[0], lo[1], hi[0], hi[1]))}
    for f in m.faults:
        assert f.tag == "fault_" + f.name
        # one connected surface per trace part at most (IR2s3s1 and IRCS016 are each two GEM
        # features ~5 km apart; two parts may meet at depth)
        assert 1 <= _components(fault_faces(m, f.name)) <= parts[f.name], f.name
        assert abs(fault_dip(m, f.name) - f.dip) < 2.0, (f.name, fault_dip(m, f.name), f.dip)
    tabriz = fault_faces(m, "IR2s3s1")  # North Tabriz
    lon, lat = Transformer.from_crs(32638, 4326, always_xy=True).transform(*m.points[np.unique(tabriz), :2].T)
    # (two GEM features carry this id: the trace of the data README, 46.07–47.20°E, and a
    # segment south-east of it to 47.29°E, 37.53°N; dipping 75° NE, its surface reaches
    # further north-east at depth)
    assert 46.0 < lon.min() and lon.max() < 47.6 and 37.5 < lat.min() and lat.max() < 38.6


@needs_data
def test_faults_example_config_loads_both_tables(tmp_path):
    from terramesh.fem import load_fe_config

    faults_toml = EXAMPLE.with_name("east_azerbaijan_faults.toml")
    cfg = load_config(faults_toml, {"output": [str(tmp_path / "x.vtu")]})
    assert cfg.faults and Path(cfg.faults).is_file() and not cfg.vertical_faults and cfg.fault_size == 1000.0  # the dips, as given
    fe = load_fe_config(faults_toml)
    assert fe.material("crust") == (2750.0, 60e9, 0.25)


LAYERS = Path(__file__).resolve().parents[1] / "examples" / "east_azerbaijan_layers.toml"


@needs_data
@pytest.mark.parametrize("bottom, present", [(-60_000.0, 5), (-30_000.0, 3)])
def test_east_azerbaijan_layered_litho1(tmp_path, bottom, present):
    # ETOPO2 over LITHO1.0: every rule fires on the real data — the sediment base lies above
    # the topography in the valleys (the crust crops out), the sediments are 10-742 m thick
    # under a 3.3 km grid (thin-layer slivers, reported), and to -30 km the bases of the
    # middle crust and the Moho are under the bottom (dropped, warned).
    cfg = load_config(LAYERS, {"output": [str(tmp_path / "l.vtu"), str(tmp_path / "l.msh")], "bottom": bottom})
    res = run(cfg)
    m, g = res.mesh, res.geology
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    assert res.report.checks["material_volumes"].value <= 1e-9
    assert g.n_layers == present and len(m.material_names) == present
    if present == 3:
        assert g.dropped == ("lower_crust", "mantle_lid")
        assert any("base of 'middle_crust' under the bottom: dropped" in n for n in g.notes)
    # Outcrops: the upper crust reaches the top where the sediment base is above ETOPO2.
    from terramesh.check.topology import face_owners

    top = m.boundary_faces[m.face_tags == TAG_IDS["top"]]
    owner, _ = face_owners(m.tets, top)
    share = np.bincount(m.materials[owner], minlength=3)[1:3] / len(top)
    assert 0.05 < share[1] < 0.95 and share[0] > 0.05, share
    # The thin sediments are where the slivers are, and the summary/report say so.
    q = res.report.stats["quality_per_material"]
    assert q["sediments"]["min_dihedral_deg"] == min(v["min_dihedral_deg"] for v in q.values())
    assert all(q[n]["min_dihedral_p1_deg"] > 5.0 for n in g.names if n != "sediments")
    # The worst tet's advice names its layer and what to change (not "a finer surface" alone).
    place = res.report.stats["quality"]["sliver"]
    corners = m.points[m.tets[place["tet"]]]
    assert (
        m.material_names[int(m.materials[place["tet"]])] == "sediments"
        and np.ptp(corners[:, 2]) < 0.1 * np.ptp(corners[:, :2], axis=0).max()
    )
    assert "a flat tet of layer 'sediments'" in place["advice"] and "--min-thickness" in place["advice"]
    # gmsh's reader lists one physical volume per material and the horizon surfaces.
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(["gmsh"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "l.msh"))
        names = {(d, gmsh.model.getPhysicalName(d, t)) for d, t in gmsh.model.getPhysicalGroups()}
    finally:
        gmsh.finalize()
    assert {(3, n) for n in g.names} <= names
    assert {(2, f"horizon_{n}") for n in g.names[:-1]} <= names


@needs_data
@pytest.mark.slow
def test_east_azerbaijan_layered_gravity(tmp_path, capsys):
    # σzz at 25 km under the block centre within 1 % of the layered LITHO1.0 overburden.
    from terramesh.cli.main import main

    out = tmp_path / "l.vtu"
    # (the uniform lattice, each horizon exactly on the nodes: graded P1 is a few % off, issue 12)
    argv = ["mesh", "--config", str(LAYERS), "-o", str(out), "--lattice", "uniform", "--layers", "24"]
    assert main([*argv, "-q", "--no-report"]) == 0
    capsys.readouterr()
    assert main(["fe", str(out), "--config", str(LAYERS), "--depths", "25000", "--json", "--no-report"]) == 0
    s = json.loads(capsys.readouterr().out)
    (p,) = s["sigma_zz_probes"]
    assert abs(p["sigma_zz_Pa"] / p["lithostatic_Pa"] - 1) < 0.01, p
    # The reference integrates the layers: it is not the top material's density all the way down.
    assert abs(p["lithostatic_Pa"] / (-2110.0 * 9.81 * 25000.0) - 1) > 0.1
    assert set(s["materials"]) == {"sediments", "upper_crust", "middle_crust", "lower_crust", "mantle_lid"}


@needs_data
@pytest.mark.slow
@pytest.mark.parametrize("bottom", [-60000.0, -30000.0])
def test_east_azerbaijan_layered_with_gem_faults(tmp_path, capsys, bottom):
    # The README's command: LITHO1.0 layers and the GEM faults in one mesh (hybrid lattice,
    # faults vertical): every fault a tagged surface cutting the horizons, per-material
    # volumes exact; to -30 km the middle crust's base and the Moho are under the bottom.
    pytest.importorskip("gmsh")
    from terramesh.cli.main import main

    out = tmp_path / "ea_lf.vtu"
    argv = ["mesh", "--config", str(LAYERS), "--faults", str(FAULTS), "--vertical-faults", "-o", str(out), "--no-report"]
    assert main([*argv, "--bottom", str(bottom)]) == 0
    so = capsys.readouterr().out
    assert "VALID" in so
    m = tm.read_mesh(out)
    rep = json.loads(out.with_suffix(".report.json").read_text())
    assert rep["valid"] and rep["details"]["material_volumes"]["value"] <= 1e-9, rep["details"].get("material_volumes")
    deep = ("upper_crust", "middle_crust", "lower_crust") if bottom == -60000.0 else ("upper_crust",)
    assert m.lattice.kind == "hybrid" and len(m.faults) >= 8 and len(m.material_names) == len(deep) + 2
    if bottom == -30000.0:
        assert "dropped    lower_crust, mantle_lid" in so and set(m.material_names.values()) == {"sediments", "upper_crust", "middle_crust"}
    for f in m.faults:
        assert np.count_nonzero(m.face_tags == m.tag_ids[f.tag]) > 0, f.name
    # The deep horizons are surfaces of the unstructured zone, within 1 % of the grid spacing
    # of the given ones; every full-depth fault cuts the base of the upper crust along a line
    # of edges both surfaces share.
    info = m.lattice.info
    assert info["column_horizons"] == ["sediments"]
    spacing = m.meta["grid"]["spacing_m"]
    assert max(info["horizon_misfit_m"][n] for n in deep) < 0.01 * min(spacing)
    F, tags = m.boundary_faces, m.face_tags

    def edges(tag):
        f = F[tags == m.tag_ids[tag]]
        return {tuple(e) for e in np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1).tolist()}

    horizon = edges("horizon_upper_crust")
    for f in m.faults:
        assert len(edges(f.tag) & horizon) >= 1, f.name


TECTONIC = Path(__file__).resolve().parents[1] / "examples" / "east_azerbaijan_tectonic.toml"


@needs_data
@pytest.mark.slow
def test_east_azerbaijan_under_gravity_and_ne_sw_shortening(tmp_path):
    # The example as the README runs it: the block with the GEM faults, gravity plus a
    # uniaxial NE-SW shortening as wall displacements, the confined reference subtracted.
    # Away from the walls and the relief's own stresses the most compressive surface-parallel
    # stress follows the imposed direction (azimuth 45°), and the report draws it.
    pytest.importorskip("gmsh")
    from terramesh.cli.main import main
    from terramesh.export.vtu import read_fields

    mesh, out = tmp_path / "ea_t.vtu", tmp_path / "ea_t.fe.vtu"
    assert main(["mesh", "--config", str(TECTONIC), "-o", str(mesh), "-q", "--no-report"]) == 0
    assert main(["fe", str(mesh), "--config", str(TECTONIC), "-o", str(out), "-q"]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["tectonic_strain"] == {"exx": -5e-5, "eyy": -5e-5, "exy": -5e-5} and summary["reference"] == "confined"
    point, cell = read_fields(out)
    az = point["surface_parallel_stress_min_azimuth"]
    on = np.isfinite(az)
    # Axial mean of the azimuths (period 180°): the imposed shortening direction.
    mean = np.degrees(0.5 * np.arctan2(np.sin(np.radians(2 * az[on])).mean(), np.cos(np.radians(2 * az[on])).mean())) % 180
    assert abs(mean - 45.0) < 10.0, mean
    assert "stress_minus_confined" in cell and np.all(np.isfinite(point["stress_nodal"]))
    assert (tmp_path / "ea_t.fe_report" / "stress_map.png").is_file()


@needs_data
@pytest.mark.slow
def test_east_azerbaijan_layered_with_gem_faults_at_their_dips(tmp_path, capsys):
    # LITHO1.0 and the GEM faults at the file's dips: valid (the column zone thinned where
    # dipping faults meet in it), material volumes exact; the thin sediments' slivers said.
    pytest.importorskip("gmsh")
    from terramesh.cli.main import main

    out = tmp_path / "ea_ld.vtu"
    assert main(["mesh", "--config", str(LAYERS), "--faults", str(FAULTS), "-o", str(out), "--no-report"]) == 0
    so = capsys.readouterr().out
    rep = json.loads(out.with_suffix(".report.json").read_text())
    assert rep["valid"] and rep["details"]["material_volumes"]["value"] <= 1e-9
    m = tm.read_mesh(out)
    assert len(m.faults) >= 8 and all(f.dip < 90.0 for f in m.faults)
    if rep["quality"]["min_dihedral_deg"] < 5.0:
        assert "below 5°" in so and "worst" in so


GEM_2017 = FAULTS.with_name("gem_gaf_2017_east_azerbaijan.geojson")
GEM_2021 = FAULTS.with_name("gem_gaf_2021_geometry_east_azerbaijan.geojson")


@needs_data
def test_gem_repeat_of_trcs103_is_kept_once(tmp_path, caplog, monkeypatch):
    import logging

    # The GEM file repeats EMME's TRCS103 as an unnamed SHARE feature (feature 23) west of
    # 45°E: over the whole DEM's block the repeat is dropped, warned, and TRCS103 kept whole.
    from conftest import ETOPO2_TIF

    from terramesh.input.faults import read_faults

    g = tm.to_grid(tm.read_dem(ETOPO2_TIF))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)  # (a CLI run in this worker turns it off
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])  # and leaves its handler on a closed stream)
    with caplog.at_level("WARNING", logger="terramesh"):
        fs = {f.name: f for f in read_faults(GEM_2017, g.crs, box)}
    assert "TRCS103" in fs and "feature_23" not in fs
    assert "fault 'feature_23' runs along 'TRCS103'" in caplog.text and "dropped as a repeat" in caplog.text
    # TRCS103 exactly as read from the file without the repeat
    doc = json.loads(GEM_2017.read_text())
    doc["features"] = [f for f in doc["features"] if f["properties"].get("name") is not None]
    (tmp_path / "emme.geojson").write_text(json.dumps(doc))
    alone = {f.name: f for f in read_faults(tmp_path / "emme.geojson", g.crs, box)}
    assert len(fs["TRCS103"].parts) == len(alone["TRCS103"].parts)
    assert all(np.array_equal(a, b) for a, b in zip(fs["TRCS103"].parts, alone["TRCS103"].parts, strict=True))


@needs_data
@pytest.mark.slow
@pytest.mark.parametrize("faults", [GEM_2017, GEM_2021], ids=["gem2017", "gem2021"])
def test_whole_dem_with_every_gem_fault_at_its_dip(tmp_path, faults, capsys):
    # The default path on the data as given: the whole ETOPO2 clip with every GEM trace in
    # it at the file's dips (the 2021 geometry's TRCS093 meets the north wall 40° off it
    # under 1.9 km of ground; the repeat of TRCS103 in both). Valid, each dipping fault at
    # its dip; its slivers said in the summary.
    from conftest import ETOPO2_TIF, fault_dip

    from terramesh.cli.main import main

    out = tmp_path / "all.vtu"
    assert main(["mesh", str(ETOPO2_TIF), "--faults", str(faults), "-o", str(out), "--no-report"]) == 0
    said = capsys.readouterr()
    err = said.err
    assert "runs along 'TRCS103'" in err and "dropped as a repeat" in err
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["valid"]
    if report["quality"]["min_dihedral_deg"] < 5.0:
        assert "below 5°" in said.out
    m = tm.read_mesh(out)
    assert len(m.faults) >= 18
    for f in m.faults:
        if f.dip < 90.0 and f.dip >= 45.0:
            assert abs(fault_dip(m, f.name) - f.dip) < 3.0, (f.name, fault_dip(m, f.name), f.dip)


@needs_data
def test_the_whole_gem_catalogue_reads_as_the_regional_file():
    # GEM's global 2017 file (10,057 features, zipped, as downloaded): over the ETOPO2 clip's
    # block it gives exactly the faults of the regional extract, part for part.
    from conftest import ETOPO2_TIF

    from terramesh.input.faults import read_faults

    g = tm.to_grid(tm.read_dem(ETOPO2_TIF))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    world = read_faults(GEM_2017.with_name("gem_active_faults_2017-05-11.geojson.zip"), g.crs, box)
    region = {f.name: f for f in read_faults(GEM_2017, g.crs, box)}
    assert len(world) == len(region) >= 18
    for f in world:  # (the unnamed repeat of TRCS103, named by its index in each file, dropped in both)
        r = region[f.name]
        assert len(f.parts) == len(r.parts) and all(np.allclose(a, b, atol=1e-6) for a, b in zip(f.parts, r.parts, strict=True))
        assert f.dip == r.dip and f.dip_direction == r.dip_direction
