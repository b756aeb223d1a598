"""Faults (issue 5): traces in, adaptive surface, conforming tagged vertical fault surfaces."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fault_dip, fault_faces, geojson, shared_edges
from pyproj import Transformer

import terramesh as tm
from terramesh.errors import InputError
from terramesh.input.faults import parse_dip, read_faults

pytest.importorskip("gmsh")

UTM = "EPSG:32638"
TO_LL = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)


@pytest.fixture
def block(tmp_path):
    """A 40 x 30 km DEM in UTM 38N (500 m pixels) and two faults, one 8 km deep."""
    from affine import Affine
    from conftest import write_raster

    d, cols, rows = 500.0, 80, 60
    x0, ytop = 500_000.0, 4_230_000.0
    X, Y = np.meshgrid(x0 + d * (np.arange(cols) + 0.5), ytop - d * (np.arange(rows) + 0.5))
    Z = 1500 + 400 * np.sin(X / 6000.0) * np.cos(Y / 9000.0)
    dem = write_raster(tmp_path / "dem.tif", Z.astype(np.float32), Affine(d, 0, x0, 0, -d, ytop), UTM)
    faults = geojson(
        tmp_path / "faults.geojson",
        [
            ({"name": "North", "average_dip": "(90,85,90)"}, [[505_000, 4_215_000], [520_000, 4_222_000], [535_000, 4_224_000]]),
            ({"name": "South", "average_dip": 90}, [[510_000, 4_205_000], [530_000, 4_208_000]]),
            ({"name": "Far", "average_dip": 60}, [[600_000, 4_100_000], [610_000, 4_110_000]]),  # outside: dropped
        ],
    )
    return dem, faults, tmp_path


def build(dem, faults, lattice="uniform", **kw):
    layers = {"layers": 10} if lattice == "uniform" else {}
    cfg = tm.MeshConfig(
        dem=str(dem),
        faults=str(faults),
        depth=15_000.0,
        fault_size=500.0,
        lattice=lattice,
        fault_influence=5000.0,
        background_size=2000.0,
        **layers,
        **kw,
    )
    return tm.build_mesh(cfg)


def test_parse_dip():
    assert parse_dip("(60,45,75)") == 60.0 and parse_dip("87.5") == 87.5 and parse_dip(70) == 70.0
    assert parse_dip(None) is None and parse_dip("None") is None
    with pytest.raises(InputError, match="dip"):
        parse_dip("steep")
    with pytest.raises(InputError, match="0, 90"):
        parse_dip(120)


@pytest.mark.parametrize("lattice", ["uniform", "hybrid"])
def test_faults_conform_tagged_and_follow_the_traces(block, lattice):
    dem, faults, _ = block
    res = build(dem, faults, lattice, fault_depth=8000.0, dip={"North": 90.0})
    m = res.mesh
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    names = {v: k for k, v in m.tag_names.items()}
    assert {"fault_North", "fault_South"} <= set(names) and "fault_Far" not in names
    # The surface triangles keep angles >= 25° (gmsh Frontal-Delaunay on the size field).
    assert res.surface.meta["min_angle_deg"] >= 25.0
    lo, hi = m.bounds()
    for f in res.faults:
        F = m.boundary_faces[m.face_tags == names[f"fault_{f.name}"]]
        # Vertical: every face node lies on the trace, whatever its depth.
        import shapely

        line = shapely.LineString(f.parts[0])
        d = shapely.distance(line, shapely.points(m.points[np.unique(F), :2]))
        assert d.max() < 1e-6 * (hi[0] - lo[0])
        # One connected surface per fault: faces linked through shared edges.
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        _, inv = np.unique(e, axis=0, return_inverse=True)
        inv = inv.ravel()
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        k = len(F)
        face_of = np.tile(np.arange(k), 3)
        inc = coo_matrix((np.ones(3 * k), (face_of, inv))).tocsr()
        n, _ = connected_components(inc @ inc.T, directed=False)
        assert n == 1, f"{f.name}: {n} pieces"
        # The top edge of the fault surface is the trace: its top nodes span the trace.
        top = np.unique(F)[np.isin(np.unique(F), np.unique(m.boundary_faces[m.face_tags == names["top"]]))]
        along = shapely.line_locate_point(line, shapely.points(m.points[top, :2]))
        assert along.min() < 1.0 and along.max() > line.length - 1.0
        z = m.points[np.unique(F), 2]
        depth = m.points[top, 2].min() - z.min()
        # 8 km extent (uniform: down to the deepest interface within it).
        assert 7_000 < depth < 12_000 and z.min() > lo[2]
    # Size field: edges near the traces ~ fault size, far ones ~ background size.
    s = res.surface
    e = np.concatenate([s.triangles[:, [0, 1]], s.triangles[:, [1, 2]], s.triangles[:, [2, 0]]])
    mid = s.points[e, :2].mean(axis=1)
    length = np.linalg.norm(np.diff(s.points[e, :2], axis=1)[:, 0], axis=1)
    lines = shapely.MultiLineString([p for f in res.faults for p in f.parts])
    dist = shapely.distance(lines, shapely.points(mid))
    near, far = np.median(length[dist < 1000]), np.median(length[dist > 10_000])
    assert 0.7 * 500 < near < 1.3 * 500 and 0.7 * 2000 < far < 1.3 * 2000, (near, far)


@pytest.mark.parametrize("lattice", ["uniform", "hybrid"])
def test_fault_tags_survive_every_format(block, tmp_path, lattice):
    dem, faults, _ = block
    m = build(dem, faults, lattice).mesh
    names = {v: k for k, v in m.tag_names.items()}
    # Without a depth extent a fault cuts the whole block.
    assert np.isclose(m.points[np.unique(m.boundary_faces[m.face_tags == names["fault_South"]]), 2].min(), m.bounds()[0][2])
    for suffix in (".vtu", ".msh", ".inp", ".xdmf"):
        out = tmp_path / f"f{suffix}"
        tm.write_mesh(m, out)
        back = tm.read_mesh(out)
        for name in ("fault_North", "fault_South"):
            tid = {v: k for k, v in back.tag_names.items()}[name]
            a = np.sort(np.sort(m.boundary_faces[m.face_tags == names[name]], axis=1), axis=0)
            b = np.sort(np.sort(back.boundary_faces[back.face_tags == tid], axis=1), axis=0)
            assert np.array_equal(a, b), (suffix, name)
        assert tm.validate(back).valid, suffix
    # .inp has both sides of each fault for split nodes / cohesive elements.
    text = (tmp_path / "f.inp").read_text()
    assert "*SURFACE, NAME=FAULT_NORTH_NEG" in text and "*SURFACE, NAME=FAULT_NORTH_POS" in text
    # gmsh's own reader lists the fault physical groups.
    import gmsh

    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "f.msh"))
        groups = {gmsh.model.getPhysicalName(d, t) for d, t in gmsh.model.getPhysicalGroups(2)}
    finally:
        gmsh.finalize()
    assert {"fault_North", "fault_South", "top"} <= groups


def test_fault_input_errors(block, tmp_path):
    dem, faults, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    crossing = geojson(
        tmp_path / "self.geojson",
        [({"name": "Loop"}, [[505_000, 4_205_000], [520_000, 4_220_000], [520_000, 4_205_000], [505_000, 4_220_000]])],
    )
    with pytest.raises(InputError, match="cross itself for fault 'Loop'"):
        read_faults(crossing, g.crs, box)
    zero = geojson(tmp_path / "zero.geojson", [({"name": "Dot"}, [[505_000, 4_205_000], [505_000, 4_205_000]])])
    with pytest.raises(InputError, match="non-zero length for fault 'Dot'"):
        read_faults(zero, g.crs, box)
    outside = geojson(tmp_path / "out.geojson", [({"name": "Far"}, [[600_000, 4_100_000], [610_000, 4_110_000]])])
    with pytest.raises(InputError, match="at least one fault trace inside"):
        read_faults(outside, g.crs, box)
    with pytest.raises(InputError, match="name attribute 'fault'"):
        read_faults(faults, g.crs, box, name_field="fault")
    with pytest.raises(InputError, match="unknown \\['Nope'\\]"):
        read_faults(faults, g.crs, box, dips={"Nope": 80})
    fs = read_faults(faults, g.crs, box, dips={"South": 70})
    south = next(f for f in fs if f.name == "South")
    assert south.dip == 70.0 and 170 < south.dip_direction < 190  # trace runs ~east: dips ~south


def test_a_catalogue_is_checked_only_where_it_reaches_the_block(block, tmp_path, caplog, monkeypatch):
    # A catalogue's far-away features — a loop crossing itself, a point, a zero-length line,
    # one without a geometry, unnamed ones — do not stop a run: those outside the block are
    # dropped and counted in one warning; the unnamed one inside is kept, named, said once.
    # The same defects inside the block are still refused, naming the fault.
    import json
    import logging

    dem, _, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    far = [[700_000, 4_100_000], [720_000, 4_120_000], [720_000, 4_100_000], [700_000, 4_120_000]]  # a loop, outside
    feats = [
        ({"name": "Loop"}, far),
        ({"name": "Inside"}, [[505_000, 4_215_000], [535_000, 4_224_000]]),
        ({"name": None}, [[505_000, 4_205_000], [530_000, 4_208_000]]),  # unnamed, inside
        ({"name": None}, [[800_000, 4_000_000], [810_000, 4_010_000]]),  # unnamed, outside
        ({"name": "Dot"}, [[900_000, 4_000_000], [900_000, 4_000_000]]),  # zero length, outside
    ]
    path = geojson(tmp_path / "catalogue.geojson", feats)
    doc = json.loads(path.read_text())
    doc["features"] += [
        {"type": "Feature", "properties": {"name": "Nothing"}, "geometry": None},
        {"type": "Feature", "properties": {"name": "Pin"}, "geometry": {"type": "Point", "coordinates": [30.0, 10.0]}},
    ]
    path.write_text(json.dumps(doc))
    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)  # (a CLI run in this worker turns it off
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])  # and leaves its handler on a closed stream)
    with caplog.at_level("WARNING", logger="terramesh"):
        fs = {f.name: f for f in read_faults(path, g.crs, box)}
    assert set(fs) == {"Inside", "feature_2"}
    assert [r.getMessage() for r in caplog.records] == [
        "1 fault feature in the block without a 'name': named by their index (feature_2)",
        "4 fault features outside the block: dropped (Loop, feature_3, Dot, Pin)",
        "1 fault feature without a geometry: skipped",
        "2 faults with no dip in 'average_dip': meshed as vertical (Inside, feature_2); give a dip with --dip NAME=DEG, "
        "or --vertical-faults to mesh all so",
    ]
    # A dip that is none names its fault (and where it came from); a missing one is said.
    line = [[505_000, 4_205_000], [520_000, 4_220_000]]
    with pytest.raises(InputError, match=r"\(0, 90\] degrees, found 95.0 for fault 'Steep' \('average_dip'\)"):
        read_faults(geojson(tmp_path / "d95.geojson", [({"name": "Steep", "average_dip": 95}, line)]), g.crs, box)
    with pytest.raises(InputError, match=r"found 0.0 for fault 'Steep' \(--dip\)"):
        read_faults(geojson(tmp_path / "d60.geojson", [({"name": "Steep", "average_dip": 60}, line)]), g.crs, box, dips={"Steep": 0})
    inside_loop = [[505_000, 4_205_000], [520_000, 4_220_000], [520_000, 4_205_000], [505_000, 4_220_000]]
    with pytest.raises(InputError, match="cross itself for fault 'Loop', found a self-intersection in the block"):
        read_faults(geojson(tmp_path / "loop.geojson", [({"name": "Loop"}, inside_loop)]), g.crs, box)


def test_metres_written_as_geojson_without_a_crs(block, tmp_path):
    # A GeoJSON that declares nothing reads as CRS84 (RFC 7946); UTM metres written so
    # cannot be longitudes: asked for --fault-crs (not dropped as "outside the block"), which
    # then names their CRS. A --fault-crs against a CRS the file does declare is refused.
    import json

    dem, faults, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    line = {"type": "LineString", "coordinates": [[510_000, 4_205_000], [530_000, 4_208_000]]}
    bare = tmp_path / "metres.geojson"
    bare.write_text(
        json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"name": "M"}, "geometry": line}]})
    )
    with pytest.raises(
        InputError, match=r"expected longitudes and latitudes for WGS 84 .* up to \|x\| 530000, \|y\| 4\.208e\+06: .*--fault-crs"
    ):
        read_faults(bare, g.crs, box)
    (f,) = read_faults(bare, g.crs, box, src_crs="EPSG:32638")
    assert np.allclose(f.parts[0], line["coordinates"])
    with pytest.raises(InputError, match="expected --fault-crs to agree with the CRS stored"):
        read_faults(faults, g.crs, box, src_crs="EPSG:32638")  # (the fixture's file declares CRS84, in degrees)
    assert len(read_faults(faults, g.crs, box, src_crs="EPSG:4326")) == 2


@pytest.mark.parametrize("dip", [90.0, 60.0])
def test_a_stretch_of_trace_on_a_wall_is_the_wall(block, tmp_path, caplog, monkeypatch, dip):
    # A trace that runs 20 km along the north wall (here exactly on the grid's last row, to
    # the reprojection's hair) would make its fault surface the wall itself: the mesh came
    # out INVALID (vertical: wall faces recorded twice, inward) or refused as folded
    # columns (dipping). That stretch is dropped, warned; the rest meshes valid; a trace on
    # the wall and nowhere else leaves no fault in the block (refused, one line).
    import logging

    dem, _, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    top = g.y[-1]
    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)  # (a CLI run in this worker turns it off
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])  # and leaves its handler on a closed stream)
    path = geojson(tmp_path / "wall.geojson", [({"name": "W", "average_dip": dip}, [[505_000, 4_215_000], [510_000, top], [530_000, top]])])
    with caplog.at_level("WARNING", logger="terramesh"):
        res = build(dem, path, "hybrid")
    assert "fault 'W' runs along the block's walls for 20.0 km: that stretch is the wall itself, dropped" in caplog.text
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    (part,) = res.faults[0].parts
    assert np.allclose(part, [[505_000, 4_215_000], [510_000, top]], atol=1.0)
    on = geojson(tmp_path / "on.geojson", [({"name": "On", "average_dip": dip}, [[510_000, top], [530_000, top]])])
    with caplog.at_level("WARNING", logger="terramesh"), pytest.raises(InputError, match="at least one fault trace inside the block"):
        build(dem, on, "hybrid")
    assert "fault 'On' runs along the block's walls over its whole trace in the block (20.0 km): dropped" in caplog.text


def test_a_file_of_several_layers_needs_fault_layer(block, tmp_path, capsys):
    # A GeoPackage of two layers was read from its first without a word: now refused naming
    # them, and --fault-layer picks one (through the CLI).
    import pyogrio
    import shapely

    from terramesh.cli.main import main

    dem, _, _ = block
    path = tmp_path / "two.gpkg"
    for i, (layer, name) in enumerate((("first", "A"), ("second", "B"))):
        wkb = shapely.to_wkb(np.array([shapely.LineString([(510_000, 4_205_000 + 8000 * i), (530_000, 4_208_000 + 8000 * i)])], object))
        pyogrio.raw.write(
            path,
            wkb,
            [np.array([name], object)],
            ["name"],
            geometry_type="LineString",
            crs="EPSG:32638",
            layer=layer,
            driver="GPKG",
            append=i > 0,
        )
    common = ["mesh", str(dem), "--faults", str(path), "--fault-size", "500", "--depth", "15000", "--no-report"]
    assert main([*common, "-o", str(tmp_path / "a.vtu")]) == 2
    assert "expected one layer of fault traces in" in capsys.readouterr().err and not (tmp_path / "a.vtu").exists()
    assert main([*common, "--fault-layer", "third", "-o", str(tmp_path / "a.vtu")]) == 2
    assert "found 'third'" in capsys.readouterr().err
    assert main([*common, "--fault-layer", "second", "-o", str(tmp_path / "b.vtu"), "--json"]) == 0
    assert [f.name for f in tm.read_mesh(tmp_path / "b.vtu").faults] == ["B"]


def test_a_stretch_two_faults_share_is_kept_once(block, tmp_path, caplog, monkeypatch):
    import logging

    # Merged catalogues repeat faults (GEM: SHARE's copy of EMME's TRCS103 in East
    # Azerbaijan). A stretch a later fault shares with an earlier one (its vertices 0.3 m off,
    # as a second digitisation or a reprojection leaves them) is kept once, in the earlier;
    # the later keeps the rest (a splay off the shared stretch); a full repeat is dropped.
    dem, _, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    a = [[505_000, 4_205_000], [515_000, 4_210_000], [525_000, 4_212_000], [535_000, 4_220_000]]
    off = np.array([0.3, -0.2])
    b = [[512_000, 4_222_000], list(np.add(a[1], off)), list(np.add(a[2], -off))]  # joins A at a[1], runs on it to a[2]
    c = [list(np.add(a[2], off)), a[3]]  # A's last segment again
    path = geojson(tmp_path / "repeat.geojson", [({"name": "A"}, a), ({"name": "B"}, b), ({"name": "C"}, c)])
    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)  # (a CLI run in this worker turns it off
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])  # and leaves its handler on a closed stream)
    with caplog.at_level("WARNING", logger="terramesh"):
        fs = {f.name: f for f in read_faults(path, g.crs, box)}
    assert set(fs) == {"A", "B"}
    assert np.allclose(np.concatenate(fs["A"].parts), a, atol=1e-6)  # the earlier fault whole
    (rest,) = fs["B"].parts  # B less the stretch on A: its own segment, ending on A
    assert np.allclose(rest, b[:2], atol=1.0) and len(rest) == 2
    km = [np.hypot(*np.subtract(q, p)) / 1e3 for p, q in ((a[1], a[2]), (b[0], b[1]), (a[2], a[3]))]
    assert f"fault 'B' shares stretches of trace with 'A' ({km[0]:.1f} km)" in caplog.text
    assert f"'B' keeps its other {km[1]:.1f} km" in caplog.text
    assert f"fault 'C' runs along 'A' ({km[2]:.1f} km) over its whole trace in the block: dropped as a repeat" in caplog.text
    # Meshed, the splay ends on A, and both faults are one tagged surface each.
    res = build(dem, path, "hybrid")
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    assert {"fault_A", "fault_B"} <= set(res.mesh.tag_names.values()) and "fault_C" not in res.mesh.tag_names.values()


def test_cli_faults(block, capsys):
    from terramesh.cli.main import main

    dem, faults, tmp = block
    out = tmp / "cli.vtu"
    args = [
        "mesh",
        str(dem),
        "-o",
        str(out),
        "--faults",
        str(faults),
        "--depth",
        "10000",
        "--fault-size",
        "500",
        "--background-size",
        "2000",
        "--fault-influence",
        "5000",
        "--no-report",
    ]
    assert main(args + ["--dip", "North=60", "--lattice", "uniform"]) == 2  # dipping needs the hybrid lattice
    err = capsys.readouterr().err
    assert "expected vertical faults in the uniform lattice" in err and not out.exists()
    assert main(args + ["--dip", "North"]) == 2
    assert main(args + ["--lattice", "graded"]) == 2
    assert main(args + ["--layers", "8"]) == 2  # the default lattice with faults is hybrid: no --layers
    capsys.readouterr()
    assert main(args) == 0
    so = capsys.readouterr().out
    assert "faults     2" in so and "saved" in so
    m = tm.read_mesh(out)
    assert {"fault_North", "fault_South"} <= set(m.tag_names.values())
    assert {f.name for f in m.faults} == {"North", "South"} and m.lattice.kind == "hybrid"  # typed, read back
    assert m.meta["faults_sha256"] and m.meta["surface"]["kind"] == "adaptive"


def test_hybrid_lattice_coarsens_with_depth_and_stays_well_shaped(block):
    # Under the adaptive surface: columns to a flat interface, then gmsh's zone whose size
    # grows with depth; elements near isotropic, far fewer than the uniform column lattice.
    dem, faults, _ = block
    res = build(dem, faults, "hybrid")
    m = res.mesh
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    lat = m.lattice
    assert lat.kind == "hybrid" and lat.info["lower_tets"] > 0
    q = res.report.stats["quality"]
    assert q["min_dihedral_deg"] > 3.0 and q["min_dihedral_p1_deg"] >= 15.0
    assert m.n_tets < 0.5 * lat.uniform_tets
    # Edge length grows with depth in the lower zone.
    e = m.tets[:, [0, 1, 2, 3, 0, 1]], m.tets[:, [1, 2, 3, 0, 2, 3]]
    length = np.linalg.norm(m.points[e[0]] - m.points[e[1]], axis=2).mean(axis=1)
    zc = m.points[m.tets].mean(axis=1)[:, 2]
    lo, hi = m.bounds()
    shallow = length[(zc < lat.info["z_interface"]) & (zc > lat.info["z_interface"] - 2000)]
    deep = length[zc < lo[2] + 4000]
    assert np.median(deep) > 2.5 * np.median(shallow)
    # The top surface is the DEM at every node (bilinear) and the surface keeps >= 25°.
    assert res.report.checks["top_on_dem"].passed and res.surface.meta["min_angle_deg"] >= 25.0


def test_hybrid_is_deterministic(block):
    dem, faults, _ = block
    a, b = build(dem, faults, "hybrid").mesh, build(dem, faults, "hybrid").mesh
    assert np.array_equal(a.points, b.points) and np.array_equal(a.tets, b.tets)


def test_planar_dipping_fault_has_the_requested_dip(block, tmp_path):
    # A straight trace dipping 60° (GEM's right-hand rule: to the right of the trace's
    # direction): the fault surface, columns leaning under it in the surface zone and swept
    # in the lower zone, is a plane of that dip and dip direction.
    dem, _, _ = block
    traces = geojson(
        tmp_path / "dip.geojson",
        [
            ({"name": "Thrust", "average_dip": "(60,50,70)"}, [[508_000, 4_222_000], [532_000, 4_222_000]]),
            ({"name": "Wall", "average_dip": 90}, [[508_000, 4_206_000], [532_000, 4_207_000]]),
        ],
    )
    res = build(dem, traces, "hybrid", fault_depth=9000.0)
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    m = res.mesh
    names = {v: k for k, v in m.tag_names.items()}
    thrust = next(f for f in res.faults if f.name == "Thrust")
    assert thrust.dip == 60.0 and abs(thrust.dip_direction - 180.0) < 1e-6  # trace runs east: dips south
    pts = m.points[np.unique(m.boundary_faces[m.face_tags == names["fault_Thrust"]])]
    c = pts.mean(axis=0)
    normal = np.linalg.svd(pts - c)[2][-1]
    normal *= np.sign(normal[2])  # upward normal of the fault plane
    dip = np.degrees(np.arccos(normal[2]))
    azimuth = np.degrees(np.arctan2(normal[0], normal[1])) % 360  # upward normal points down-dip
    assert abs(dip - 60.0) < 1.0 and abs(azimuth - 180.0) < 1.0, (dip, azimuth)
    # Planar up to the relief along the trace: a straight trace on rough ground swept at a
    # constant dip is a ruled surface, a plane only where the ground along it is level.
    assert np.abs((pts - c) @ normal).max() < 0.02 * np.ptp(pts[:, 2])
    # It reaches about 9 km below the surface and shifts ~ depth / tan(60°) southwards.
    assert 8_000 < pts[:, 2].max() - pts[:, 2].min() < 11_000
    assert abs((pts[:, 1].max() - pts[:, 1].min()) - (pts[:, 2].max() - pts[:, 2].min()) / np.tan(np.radians(60))) < 1500
    q = res.report.stats["quality"]
    assert q["min_dihedral_deg"] > 3.0 and q["min_dihedral_p1_deg"] >= 12.0
    assert res.surface.meta["min_angle_deg"] >= 25.0  # the leaning columns keep the top triangles


def test_leaning_columns_that_would_fold_are_refused(block, tmp_path):
    # Two parallel faults 3 km apart dipping 45° towards each other: over a 3 km surface zone
    # their columns lean ~4.5 km each way and would cross, folding the top triangles between.
    dem, _, _ = block
    traces = geojson(
        tmp_path / "fold.geojson",
        [
            ({"name": "A", "average_dip": 45, "dip_dir": 0}, [[506_000, 4_212_000], [534_000, 4_212_000]]),
            ({"name": "B", "average_dip": 45, "dip_dir": 180}, [[506_000, 4_215_000], [534_000, 4_215_000]]),
        ],
    )
    with pytest.raises(InputError, match=r"folding \d+ surface triangles near \['A', 'B'\]"):
        build(dem, traces, "hybrid", surface_zone=3000.0)


def test_leaning_columns_that_would_fold_thin_the_default_zone(block, tmp_path, caplog):
    # The same two faults with the default zone (2 x the fault size, 4 km here): the zone is
    # halved until the columns neither fold nor make slivers, the dips are kept, and the run
    # says so. These two meet 1.5 km down, within the ~800 m of relief above the thinnest
    # zone: slivers remain there, and the report says where and what to change.
    import logging
    from dataclasses import replace

    dem, _, _ = block
    traces = geojson(
        tmp_path / "fold.geojson",
        [
            ({"name": "A", "average_dip": 45, "dip_dir": 0}, [[506_000, 4_212_000], [534_000, 4_212_000]]),
            ({"name": "B", "average_dip": 45, "dip_dir": 180}, [[506_000, 4_215_000], [534_000, 4_215_000]]),
        ],
    )
    cfg = tm.MeshConfig(dem=str(dem), faults=str(traces), depth=15_000.0, fault_size=2000.0, fault_influence=5000.0, background_size=2000.0)
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        res = tm.build_mesh(cfg)
    assert res.report.valid
    zone = res.mesh.lattice.info["surface_zone"]
    assert zone in (2000.0, 1000.0, 500.0)
    assert any(f"is {zone:g} m instead of the default 4000 m" in r.getMessage() for r in caplog.records)
    q = res.report.stats["quality"]
    if q["min_dihedral_deg"] < 5.0:
        assert zone == 500.0  # (the thinnest zone tried: a quarter of the fault size)
        place = q["sliver"]
        assert {"A", "B"} == {n for n, _ in place["faults"][:2]} and "'A'" in place["advice"] and "'B'" in place["advice"]
        assert len(place["centroid"]) == 3 and len(place["lonlat"]) == 2
    m = res.mesh
    for name in ("A", "B"):  # each fault keeps the file's 45° dip
        assert abs(fault_dip(m, name) - 45.0) < 2.0
    # They dip towards each other and meet 1.5 km below the surface (their traces 3 km apart):
    # B (as long as A, later in the file) ends on A along a line of edges both share.
    line = shared_edges(m, "A", "B")
    assert len(line) >= 10
    zb = m.points[np.unique(fault_faces(m, "B")), 2]
    assert zb.min() == pytest.approx(m.points[np.unique(line), 2].min()) and zb.min() > -5_000
    with pytest.raises(InputError, match="folding"):  # a zone the user chose is refused as it is
        tm.build_mesh(replace(cfg, surface_zone=4000.0))


@pytest.mark.parametrize("driver,suffix", [("ESRI Shapefile", ".shp"), ("GPKG", ".gpkg")])
def test_shapefile_and_geopackage_traces_in_another_crs(block, tmp_path, driver, suffix):
    import pyogrio
    import shapely

    dem, _, _ = block
    # Web Mercator traces: read, reprojected to the mesh CRS (UTM 38N), named per feature.
    merc = Transformer.from_crs(UTM, "EPSG:3857", always_xy=True)
    lines = [np.array([[506_000, 4_212_000], [530_000, 4_220_000]]), np.array([[510_000, 4_205_000], [528_000, 4_204_000]])]
    geoms = np.array([shapely.to_wkb(shapely.LineString(np.column_stack(merc.transform(*ln.T)))) for ln in lines], dtype=object)
    path = tmp_path / f"traces{suffix}"
    pyogrio.raw.write(
        path,
        geoms,
        [np.array(["Alpha", "Beta"], dtype=object), np.array([90.0, 90.0])],
        ["fname", "average_dip"],
        driver=driver,
        geometry_type="LineString",
        crs="EPSG:3857",
    )
    res = build(dem, path, "uniform", fault_name_field="fname", fault_depth={"Alpha": 6000.0})
    assert res.report.valid
    alpha = next(f for f in res.faults if f.name == "Alpha")
    assert alpha.depth == 6000.0 and next(f for f in res.faults if f.name == "Beta").depth is None
    assert np.allclose(alpha.parts[0], lines[0], atol=1e-3)  # back in UTM to the millimetre


@pytest.mark.filterwarnings("ignore:Normalized/laundered field name")  # (GDAL cutting it, as meant)
def test_a_shapefiles_cut_attribute_names_are_read(tmp_path, caplog, monkeypatch):
    """GEM's Shapefile has ``average_di`` and ``Name``-style fields: a dBase name holds 10
    characters, so ``average_dip`` is cut. The cut name (and one differing only in case) is
    read for the attribute asked for, said in the log: the dips are the file's, not 90° with a
    warning that they are missing."""
    import logging

    import pyogrio
    import shapely

    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])
    lines = [[[506_000, 4_212_000], [530_000, 4_220_000]], [[510_000, 4_205_000], [528_000, 4_204_000]]]
    path = tmp_path / "gem.shp"
    pyogrio.raw.write(
        path,
        np.array([shapely.to_wkb(shapely.LineString(ln)) for ln in lines], dtype=object),
        [np.array(["Alpha", "Beta"], dtype=object), np.array(["(40,,)", "(65,60,70)"], dtype=object), np.array(["SE", "N"], dtype=object)],
        ["NAME", "average_dip", "dip_dir"],
        driver="ESRI Shapefile",
        geometry_type="LineString",
        crs="EPSG:32638",
    )
    assert "average_di" in list(pyogrio.read_info(path)["fields"])  # (the cut, by GDAL)
    with caplog.at_level("INFO", logger="terramesh"):
        faults = read_faults(path, UTM, (500_000, 4_200_000, 540_000, 4_230_000))
    assert {f.name: f.dip for f in faults} == {"Alpha": 40.0, "Beta": 65.0}
    assert {f.name: f.dip_direction for f in faults} == {"Alpha": 135.0, "Beta": 0.0}
    assert "'average_di' read for 'average_dip'" in caplog.text and "no dip" not in caplog.text


def test_features_joined_under_one_name_must_agree_on_their_dip(block, tmp_path, capsys):
    """Features of one name are joined as one fault; sections that dip apart (GEM's global
    catalogue has 34 such names: 'Nekor Fault' 65° NW and 80° N) had the first one's dip for
    all, silently. Refused naming what differs; a --dip for the name settles the dips (not
    the directions); sections that agree still join."""
    from terramesh.cli.main import main

    dem, _, _ = block
    a, b = [[505_000, 4_215_000], [515_000, 4_220_000]], [[520_000, 4_208_000], [532_000, 4_212_000]]
    cases = {
        "dips": [({"name": "A", "average_dip": 60}, a), ({"name": "A", "average_dip": "(50,,)"}, b)],
        "dirs": [({"name": "A", "average_dip": 60, "dip_dir": "N"}, a), ({"name": "A", "average_dip": 60, "dip_dir": "S"}, b)],
        "same": [({"name": "A", "average_dip": 60, "dip_dir": "N"}, a), ({"name": "A", "average_dip": "(60,55,65)", "dip_dir": 0}, b)],
    }
    base = ["mesh", str(dem), "--depth", "15000", "--fault-size", "1000", "--no-report", "--json", "-q"]
    for k, feats in cases.items():
        path = geojson(tmp_path / f"{k}.geojson", feats)
        code = main([*base, "--faults", str(path), "-o", str(tmp_path / f"{k}.vtu")])
        err = capsys.readouterr().err
        if k == "same":
            assert code == 0, err
            continue
        assert code == 2 and "expected one dip and dip direction for the 2 features named 'A'" in err
        assert (
            ("50°, 60°" in err and "--dip 'A=DEG'" in err)
            if k == "dips"
            else ("60° towards 0°, 60° towards 180°" in err and "--dip" not in err)
        )
        assert not (tmp_path / f"{k}.vtu").exists()
    path = tmp_path / "dips.geojson"
    assert main([*base, "--faults", str(path), "--dip", "A=55", "-o", str(tmp_path / "given.vtu")]) == 0
    for k in ("dips", "dirs"):  # (meshed vertical whatever their dips: nothing to agree on)
        vertical = ["--faults", str(tmp_path / f"{k}.geojson"), "--vertical-faults", "--lattice", "uniform", "--layers", "8"]
        assert main([*base, *vertical, "-o", str(tmp_path / f"v{k}.vtu")]) == 0, capsys.readouterr().err


def test_slope_refinement(block):
    # --slope-size also refines steep ground: more surface nodes, the smaller edges where the
    # DEM is steepest, and the surface still keeps its angles.
    dem, faults, _ = block
    plain = build(dem, faults, "uniform").surface
    steep = build(dem, faults, "uniform", slope_size=50.0).surface  # slopes reach 0.067 here: 750 m
    assert len(steep.points) > 1.2 * len(plain.points) and steep.meta["min_angle_deg"] >= 25.0
    # Far from the faults, edges on the steepest ground are shorter than on the flattest.
    import shapely

    g = tm.to_grid(tm.read_dem(dem))
    from scipy.interpolate import RegularGridInterpolator

    gx, gy = np.gradient(g.z, g.x, g.y)
    slope = RegularGridInterpolator((g.x, g.y), np.hypot(gx, gy))
    e = np.concatenate([steep.triangles[:, [0, 1]], steep.triangles[:, [1, 2]]])
    mid = steep.points[e, :2].mean(axis=1)
    length = np.linalg.norm(np.diff(steep.points[e, :2], axis=1)[:, 0], axis=1)
    lines = shapely.MultiLineString([p for f in build(dem, faults, "uniform").faults for p in f.parts])
    far = shapely.distance(lines, shapely.points(mid)) > 6000
    sl = slope(mid)
    lo, hi = np.percentile(sl[far], [20, 80])
    assert np.median(length[far & (sl > hi)]) < 0.8 * np.median(length[far & (sl < lo)])
    # The hybrid lattice takes the same field.
    hyb = build(dem, faults, "hybrid", slope_size=50.0)
    assert hyb.report.valid and len(hyb.surface.points) > 1.2 * len(build(dem, faults, "hybrid").surface.points)


def test_dip_direction_attribute(block, tmp_path):
    from terramesh.input.faults import parse_azimuth

    assert parse_azimuth("SW") == 225.0 and parse_azimuth("nne") == 22.5 and parse_azimuth(370) == 10.0
    assert parse_azimuth("") is None
    with pytest.raises(InputError, match="compass"):
        parse_azimuth("down")
    dem, _, _ = block
    g = tm.to_grid(tm.read_dem(dem))
    box = (g.x[0], g.y[0], g.x[-1], g.y[-1])
    # An east-running trace dipping north (against the right-hand rule, given explicitly).
    path = geojson(
        tmp_path / "dd.geojson", [({"name": "N", "average_dip": 60, "dip_dir": "N"}, [[508_000, 4_214_000], [532_000, 4_214_000]])]
    )
    f = read_faults(path, g.crs, box)[0]
    assert f.dip_direction == 0.0
    res = build(dem, path, "hybrid", fault_depth=8000.0)
    assert res.report.valid
    m = res.mesh
    pts = m.points[np.unique(m.boundary_faces[m.face_tags == {v: k for k, v in m.tag_names.items()}["fault_N"]])]
    deep, shallow = pts[pts[:, 2] < np.percentile(pts[:, 2], 10)], pts[pts[:, 2] > np.percentile(pts[:, 2], 90)]
    assert deep[:, 1].mean() > shallow[:, 1].mean() + 3000  # it goes north with depth
    along = geojson(
        tmp_path / "bad.geojson", [({"name": "Bad", "average_dip": 60, "dip_dir": "E"}, [[508_000, 4_214_000], [532_000, 4_214_000]])]
    )
    with pytest.raises(InputError, match="across its strike"):
        read_faults(along, g.crs, box)


def test_faults_on_the_report_section(block):
    # The cross-section of the report shows where each fault surface cuts it: a vertical
    # fault crossing the section line is a vertical segment at the crossing point.
    from terramesh.report.section import section_faults

    dem, faults, _ = block
    m = build(dem, faults, "hybrid").mesh
    a, b = np.array([520_000.0, 4_201_000.0]), np.array([520_000.0, 4_229_000.0])  # north-south at x = 520 km
    segs = section_faults(m, a, b)
    assert {"fault_North", "fault_South"} <= set(segs)
    south = segs["fault_South"]
    y = 4_205_000 + (520_000 - 510_000) / 20_000 * 3_000  # the South trace at x = 520 km
    assert np.allclose(south[:, :, 0], y - a[1], atol=5.0)  # vertical, at the trace
    lo, hi = m.bounds()
    assert np.isclose(south[:, :, 1].min(), lo[2]) and south[:, :, 1].max() > 1000.0
