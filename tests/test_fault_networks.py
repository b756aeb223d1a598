"""Fault networks (issue 13): faults that cross, branch, end on one another or inside the
block, sit close together or reach a wall — each meshed conformingly at its dip, without
slivers."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fault_dip, fault_faces, geojson, shared_edges

import terramesh as tm

pytest.importorskip("gmsh")

Y_MAIN = 4_215_000.0


def _layers():
    from terramesh.input.horizons import parse_cli_layer, parse_layers

    return parse_layers([parse_cli_layer("upper=-5000"), parse_cli_layer("lower")])


LAYERS = _layers()


@pytest.fixture(scope="module")
def dem(tmp_path_factory):
    """40 x 30 km of rolling ground in UTM 38N (500 m pixels, 1100–1900 m)."""
    from affine import Affine
    from conftest import write_raster

    d, cols, rows = 500.0, 80, 60
    x0, ytop = 500_000.0, 4_230_000.0
    X, Y = np.meshgrid(x0 + d * (np.arange(cols) + 0.5), ytop - d * (np.arange(rows) + 0.5))
    Z = 1500 + 400 * np.sin(X / 6000.0) * np.cos(Y / 9000.0)
    return write_raster(tmp_path_factory.mktemp("net") / "dem.tif", Z.astype(np.float32), Affine(d, 0, x0, 0, -d, ytop), "EPSG:32638")


def mesh(dem, tmp_path, features, **kw):
    traces = geojson(tmp_path / "faults.geojson", features)
    opts = {"depth": 15_000.0, "fault_size": 500.0, "fault_influence": 5000.0, "background_size": 2000.0, **kw}
    res = tm.build_mesh(tm.MeshConfig(dem=str(dem), faults=str(traces), **opts))
    assert res.report.valid, {k: res.report.checks[k].message for k in res.report.failed()}
    return res


def assert_no_slivers(res):
    q = res.report.stats["quality"]
    assert q["min_dihedral_deg"] >= 5.0, q.get("sliver")


def test_crossing_dipping_faults_share_their_intersection_line(dem, tmp_path):
    # Two traces crossing at 1/3 of their length, dipping 60° and 75° to opposite sides of
    # the crossing (A to the south-east, B to the north-east): both surfaces go through the
    # whole block, cut each other along one line of shared edges from the surface crossing
    # to the bottom, and keep their dips.
    res = mesh(
        dem,
        tmp_path,
        [
            ({"name": "A", "average_dip": 60, "dip_dir": 140}, [[508_000, 4_205_000], [532_000, 4_225_000]]),
            ({"name": "B", "average_dip": 75, "dip_dir": 40}, [[508_000, 4_225_000], [532_000, 4_205_000]]),
        ],
    )
    m = res.mesh
    assert_no_slivers(res)
    assert abs(fault_dip(m, "A") - 60.0) < 2.0 and abs(fault_dip(m, "B") - 75.0) < 2.0
    line = shared_edges(m, "A", "B")
    nodes = m.points[np.unique(line)]
    assert len(line) >= 10
    # from the crossing of the traces (520 km, 4215 km) on the surface down to the bottom
    top = nodes[np.argmax(nodes[:, 2])]
    assert np.hypot(top[0] - 520_000, top[1] - 4_215_000) < 1.0 and top[2] > 1000.0
    assert nodes[:, 2].min() == pytest.approx(m.points[:, 2].min())
    # every node of the line on both surfaces (their faces share the edges), and the line
    # straight: the planes' intersection
    c = nodes.mean(axis=0)
    axis = np.linalg.svd(nodes - c)[2][0]
    assert np.linalg.norm(np.cross(nodes - c, axis), axis=1).max() < 150.0


def test_splay_ends_on_the_main_fault_at_depth(dem, tmp_path):
    # A splay 2.887 km north of a vertical main fault dipping 60° towards it (30° to the
    # main's plane): it meets the main 5 km down and ends there, along edges both share;
    # nothing of it crosses to the other side.
    res = mesh(
        dem,
        tmp_path,
        [
            ({"name": "Main", "average_dip": 90}, [[504_000, Y_MAIN], [536_000, Y_MAIN]]),
            ({"name": "Splay", "average_dip": 60, "dip_dir": 180}, [[510_000, Y_MAIN + 2887], [530_000, Y_MAIN + 2887]]),
        ],
    )
    m = res.mesh
    assert_no_slivers(res)
    splay = m.points[np.unique(fault_faces(m, "Splay"))]
    assert splay[:, 1].min() > Y_MAIN - 1.0  # not past the main fault
    line = m.points[np.unique(shared_edges(m, "Main", "Splay"))]
    assert len(line) >= 10
    surface_z = splay[splay[:, 1] > Y_MAIN + 2880, 2].mean()  # its trace
    depth = surface_z - line[:, 2]
    assert np.all(np.abs(depth - 5000.0) < 600.0), depth  # 5 km down (+- the relief along it)
    assert splay[:, 2].min() == pytest.approx(line[:, 2].min())  # and no deeper
    assert abs(fault_dip(m, "Splay") - 60.0) < 2.0


def test_splay_branching_from_a_fault_at_the_surface(dem, tmp_path):
    # A splay whose trace leaves the main trace at 30°, dipping 70° away from it: the two
    # share the line from the branch point down, and the branch's column lies in both.
    x, y = 515_000.0, Y_MAIN
    end = [x + 12_000 * np.cos(np.radians(30)), y + 12_000 * np.sin(np.radians(30))]
    res = mesh(
        dem,
        tmp_path,
        [
            ({"name": "Main", "average_dip": 90}, [[504_000, Y_MAIN], [536_000, Y_MAIN]]),
            ({"name": "Branch", "average_dip": 70, "dip_dir": 330}, [[x, y], end]),
        ],
    )
    m = res.mesh
    assert_no_slivers(res)
    line = m.points[np.unique(shared_edges(m, "Main", "Branch"))]
    assert len(line) >= 5
    top = line[np.argmax(line[:, 2])]
    assert np.hypot(top[0] - x, top[1] - y) < 1.0  # from the branch point on the surface
    assert np.allclose(line[:, 1], Y_MAIN)  # down the vertical main fault
    assert abs(fault_dip(m, "Branch") - 70.0) < 2.0


def test_three_faults_300_m_apart(dem, tmp_path):
    # Closer together than the element size at depth: the lower zone refines between them
    # (the sum of the distances to both), so no sliver bridges a gap.
    res = mesh(
        dem,
        tmp_path,
        [({"name": f"F{i}", "average_dip": 90}, [[506_000, 4_212_000 + 300 * i], [534_000, 4_212_000 + 300 * i]]) for i in range(3)],
    )
    assert_no_slivers(res)
    for i in range(3):
        y = res.mesh.points[np.unique(fault_faces(res.mesh, f"F{i}")), 1]
        assert np.allclose(y, 4_212_000 + 300 * i)


def test_dipping_fault_meets_the_east_wall_at_its_dip(dem, tmp_path):
    # A 60° fault whose trace reaches the east wall: it meets the wall along the line where
    # its plane cuts the wall (not turned vertical there), and keeps its dip.
    dip, az = 60.0, 169.0
    res = mesh(dem, tmp_path, [({"name": "East", "average_dip": dip, "dip_dir": az}, [[520_000, 4_210_000], [540_000, 4_214_000]])])
    m = res.mesh
    assert_no_slivers(res)
    assert abs(fault_dip(m, "East") - dip) < 2.0
    nodes = m.points[np.unique(fault_faces(m, "East"))]
    wall = nodes[nodes[:, 0] == m.points[:, 0].max()]
    assert len(wall) >= 5 and np.ptp(wall[:, 2]) > 10_000  # down the whole wall
    a = np.radians(az)
    normal = np.array([np.sin(np.radians(dip)) * np.sin(a), np.sin(np.radians(dip)) * np.cos(a), np.cos(np.radians(dip))])
    expected = np.cross(normal, [1.0, 0.0, 0.0])
    c = wall.mean(axis=0)
    got = np.linalg.svd(wall - c)[2][0]
    angle = np.degrees(np.arccos(abs(got @ expected) / np.linalg.norm(expected)))
    assert angle < 2.0, angle


def _rising_dem(path, relief):
    """40 x 30 km in UTM 38N (500 m pixels) rising ``relief`` m from 50 m in the south to
    the north wall: columns under the north are ``relief`` m tall at any zone thickness."""
    from affine import Affine
    from conftest import write_raster

    d, cols, rows = 500.0, 80, 60
    x0, ytop = 500_000.0, 4_230_000.0
    Y = np.repeat((ytop - d * (np.arange(rows) + 0.5))[:, None], cols, axis=1)
    Z = 50 + relief * np.clip((Y - 4_200_000) / 30_000, 0, 1)
    return write_raster(path, Z.astype(np.float32), Affine(d, 0, x0, 0, -d, ytop), "EPSG:32638")


def test_dipping_fault_meeting_a_wall_obliquely_under_high_ground(tmp_path):
    # A 50° fault reaching the north wall 40° off it, where the ground is 2 km above the
    # block's lowest point: the column at its wall end slides ~1.3 m along the wall a metre
    # of height, and the harmonic shift alone rose towards it too steeply from the wide side
    # (the columns' tops there overtook the end's: a folded wall triangle at any zone
    # thickness, refused). Held to SLIDE_SLOPE along the wall, it meshes valid at its dip.
    dem = _rising_dem(tmp_path / "rise.tif", 2000.0)
    end, a = np.array([515_000, 4_232_000.0]), np.radians(40.0)
    trace = [(end + 12_000 * np.array([np.cos(a), -np.sin(a)])).tolist(), end.tolist()]
    res = mesh(dem, tmp_path, [({"name": "N", "average_dip": 50.0}, trace)])
    m = res.mesh
    assert abs(fault_dip(m, "N") - 50.0) < 2.0
    nodes = m.points[np.unique(fault_faces(m, "N"))]
    wall = nodes[nodes[:, 1] == m.points[:, 1].max()]
    # down the wall until the whole plane has left the block through it (its tip line, 5.5
    # km inside, moving 0.64 m north a metre down: ~8.5 km below the ground), along the
    # line where the plane cuts the wall
    assert len(wall) >= 5 and np.ptp(wall[:, 2]) > 8_000
    az = np.radians(40.0)  # right-hand rule: strike 310°
    normal = np.array([np.sin(np.radians(50.0)) * np.sin(az), np.sin(np.radians(50.0)) * np.cos(az), np.cos(np.radians(50.0))])
    expected = np.cross(normal, [0.0, 1.0, 0.0])
    got = np.linalg.svd(wall - wall.mean(axis=0))[2][0]
    assert np.degrees(np.arccos(abs(got @ expected) / np.linalg.norm(expected))) < 2.0


def test_free_trace_ends_under_high_ground(tmp_path):
    # A 30° fault whose trace ends inside the block at both ends, under 2-3 km of ground:
    # each end is the tip of a slit of fixed shifts (~5 km there), where the harmonic shift
    # is singular, and the columns next to a tip were overtaken by its top (folded at any
    # zone, refused). Held in the cone |s - s_tip| <= SLIDE_SLOPE r, it meshes valid at its
    # dip; the slivers the shallow dip leaves are said.
    dem = _rising_dem(tmp_path / "rise.tif", 3000.0)
    res = mesh(dem, tmp_path, [({"name": "T", "average_dip": 30.0}, [[508_000, 4_221_000], [530_000, 4_225_000]])])
    assert abs(fault_dip(res.mesh, "T") - 30.0) < 2.0
    assert res.report.stats["quality"]["min_dihedral_deg"] > 0.0


def test_twisted_columns_are_refused_not_written(tmp_path):
    # A 40° fault 35° off the north wall under 2.5 km of ground: at the thinnest zone one
    # column prism still twists past its triangle (both its triangles keep their sense, one
    # of its tets has negative volume). That is a fold: refused naming the fault (without
    # the check the held shift let it through, written as an INVALID mesh).
    from terramesh.errors import InputError

    dem = _rising_dem(tmp_path / "rise.tif", 2500.0)
    end, a = np.array([515_000, 4_232_000.0]), np.radians(35.0)
    trace = [(end + 12_000 * np.array([np.cos(a), -np.sin(a)])).tolist(), end.tolist()]
    with pytest.raises(InputError, match=r"keep every tet's volume positive, found \d+ inverted near \['N'\]"):
        mesh(dem, tmp_path, [({"name": "N", "average_dip": 40.0}, trace)])


def test_buried_fault_has_tagged_tip_edges(dem, tmp_path):
    # A fault whose trace ends 10 km inside the block on both sides and which stops 8 km
    # down: its tip edges (the two lateral lines and the bottom line) are a physical curve
    # fault_<name>_edges in .msh (read back by gmsh itself) and a node set in .inp; the
    # edges where it reaches the surface are not tips.
    import gmsh

    from terramesh.check.topology import fault_tip_edges

    res = mesh(
        dem, tmp_path, [({"name": "Buried", "average_dip": 70, "dip_dir": 180}, [[510_000, Y_MAIN], [530_000, Y_MAIN]])], fault_depth=8000.0
    )
    m = res.mesh
    assert_no_slivers(res)
    tips = fault_tip_edges(m)[m.tag_ids["fault_Buried"]]
    p = m.points[np.unique(tips)]
    z_ref = res.layering.z_ref
    bottom = np.isclose(p[:, 2], z_ref - 8000.0)
    assert bottom.sum() >= 5 and np.all(p[~bottom, 2] > z_ref - 8000.0)
    # the rest: the two lateral tip lines, down-dip from the trace's ends
    ends = p[~bottom]
    assert len(ends) >= 4 and np.all((ends[:, 0] < 510_000 + 1.0) | (ends[:, 0] > 530_000 - 1.0))
    top_nodes = np.unique(m.boundary_faces[m.face_tags == m.tag_ids["top"]])
    assert not np.any(np.all(np.isin(tips, top_nodes), axis=1))  # no tip edge on the surface
    msh, inp = tmp_path / "b.msh", tmp_path / "b.inp"
    tm.write_mesh(m, msh)
    tm.write_mesh(m, inp)
    gmsh.initialize(["-v", "0"])
    try:
        gmsh.open(str(msh))
        groups = {gmsh.model.getPhysicalName(d, t): (d, t) for d, t in gmsh.model.getPhysicalGroups()}
        d, t = groups["fault_Buried_edges"]
        assert d == 1
        nodes, _ = gmsh.model.mesh.getNodesForPhysicalGroup(d, t)
        assert set(nodes.astype(int) - 1) == set(np.unique(tips).tolist())
    finally:
        gmsh.finalize()
    text = inp.read_text()
    block = text.split("*NSET, NSET=FAULT_BURIED_EDGES\n")[1].split("*")[0]
    assert set(int(v) - 1 for v in block.replace(",", " ").split()) == set(np.unique(tips).tolist())
    back = tm.read_mesh(msh)  # our reader takes the line elements in its stride
    assert back.n_tets == m.n_tets


def test_split_faults_duplicate_each_side_and_keep_tips_shared(dem, tmp_path, capsys):
    # --split-faults on two crossing faults, one of them buried (8 km deep, its trace ending
    # inside the block): every fault face exists once per side on different copies of its
    # nodes (four sides on the crossing line), tip edges stay shared, the pairs are listed,
    # and the split mesh passes the validation (its volume unchanged) as written and read.
    from terramesh.check.topology import fault_tip_edges
    from terramesh.cli.main import main

    features = [
        ({"name": "A", "average_dip": 60, "dip_dir": 140}, [[508_000, 4_205_000], [532_000, 4_225_000]]),
        ({"name": "B", "average_dip": 75, "dip_dir": 40}, [[508_000, 4_225_000], [532_000, 4_205_000]]),
    ]
    from terramesh.check import validate
    from terramesh.volume.fault_split import split_faults

    whole = mesh(dem, tmp_path, features).mesh
    m, pairs = split_faults(whole)
    report = validate(m)
    assert report.valid, report.failed()
    assert m.meta["split_faults"] and m.n_points == whole.n_points + len(pairs) and m.n_tets == whole.n_tets
    assert report.stats["volume"] == pytest.approx(validate(whole, quality=False).stats["volume"], rel=1e-12)
    assert np.array_equal(m.points[pairs[:, 1]], m.points[pairs[:, 2]])
    for name in ("A", "B"):
        neg, pos = fault_faces(m, name), m.boundary_faces[m.face_tags == m.tag_ids[f"fault_{name}_pos"]]
        assert len(neg) == len(pos) == len(fault_faces(whole, name))
        # the same places, different nodes (but for a tip, every face has a node split)
        assert np.allclose(np.sort(m.points[neg].mean(axis=1), axis=0), np.sort(m.points[pos].mean(axis=1), axis=0))
        assert not set(map(tuple, np.sort(neg, axis=1).tolist())) & set(map(tuple, np.sort(pos, axis=1).tolist()))
    tips = np.unique(np.concatenate(list(fault_tip_edges(whole).values())))
    line = np.unique(shared_edges(whole, "A", "B"))
    assert not np.isin(pairs[:, 1], np.setdiff1d(tips, line)).any()  # tips shared
    copies = np.bincount(pairs[:, 1], minlength=whole.n_points)
    assert np.all(copies[np.setdiff1d(line, tips)] == 3)  # four sides along the crossing line
    out = tmp_path / "split.vtu"
    traces = tmp_path / "faults.geojson"
    args = ["mesh", str(dem), "--faults", str(traces), "--depth", "15000", "--fault-size", "500", "--fault-influence", "5000"]
    assert main([*args, "--background-size", "2000", "--split-faults", "-o", str(out), "-q", "--no-report"]) == 0
    rows = (tmp_path / "split.fault_pairs.csv").read_text().splitlines()
    assert rows[0] == "fault,node,copy,x,y,z" and len(rows) == len(pairs) + 1
    assert main(["check", str(out), "-q"]) == 0


def test_split_faults_on_the_uniform_lattice_leave_the_shell_whole(dem, tmp_path, monkeypatch):
    # The uniform lattice's validation compares the outer boundary with the shell: a split
    # fault's two sides are faces of one tet each but inside the block, so they are not held
    # to the shell (they were, and the split mesh came out INVALID: 'boundary_equals_shell').
    from terramesh.check import validate

    features = [({"name": "A"}, [[508_000, 4_205_000], [532_000, 4_225_000]])]
    # Unsplit, the fault's faces are recorded internal faces: the same report whether the node,
    # DEM and shell checks start beside the quality pass (two kernel threads; the shell's guess,
    # no internal faces, wrong here: run again on the outer faces) or after the census (one).
    whole = mesh(dem, tmp_path, features, lattice="uniform", vertical_faults=True, fault_size=1500.0)
    assert whole.shell is not None and "boundary_equals_shell" in whole.report.checks
    seen = []
    for n in ("1", "2"):
        monkeypatch.setenv("TERRAMESH_THREADS", n)
        r = validate(whole.mesh, shell=whole.shell, grid=whole.grid)
        seen.append(({k: (c.passed, c.value, c.message) for k, c in r.checks.items()}, {**r.stats, "seconds": 0}))
    assert seen[0] == seen[1] and seen[0][0]["boundary_equals_shell"][0]
    monkeypatch.delenv("TERRAMESH_THREADS")
    res = mesh(dem, tmp_path, features, lattice="uniform", vertical_faults=True, split_faults=True, fault_size=1500.0)
    checks = res.report.checks
    assert res.mesh.meta["split_faults"] and checks["boundary_equals_shell"].passed
    sides = np.isin(res.mesh.face_tags, [res.mesh.tag_ids["fault_A"], res.mesh.tag_ids["fault_A_pos"]]).sum()
    n_shell = len(res.shell.triangles)
    assert (
        f"{checks['boundary_tagged'].value - sides} boundary faces vs {n_shell} shell triangles" in checks["boundary_equals_shell"].message
    )


@pytest.mark.parametrize("dip", [90, 60])
def test_horizon_offset_across_a_fault(dem, tmp_path, dip):
    # A layer base at -5 km and a fault crossing the block wall to wall with a 1 km throw:
    # on the hanging wall (south: the side it dips to, or right of the trace if vertical) the
    # base is at -6 km; the two levels meet the fault on either side, the fault faces between
    # them separate the two materials, and each material's volume is the exact one.
    from terramesh.check.geometry import pl_integral, signed_volumes

    trace = [[499_000, 4_215_000], [541_000, 4_216_000]]
    props = {"name": "Step", "average_dip": dip} | ({"dip_dir": 170} if dip != 90 else {})
    res = mesh(dem, tmp_path, [(props, trace)], layer=LAYERS, throw={"Step": 1000.0})
    m = res.mesh
    checks = res.report.checks
    assert checks["material_volumes"].passed and checks["materials_tagged"].passed
    h = m.boundary_faces[m.face_tags == m.tag_ids["horizon_upper"]]
    z = m.points[np.unique(h), 2]
    assert (
        np.all(np.isclose(z, -5000.0) | np.isclose(z, -6000.0)) and np.isclose(z, -6000.0).sum() > 10 and np.isclose(z, -5000.0).sum() > 10
    )
    c = m.points[h].mean(axis=1)
    y_fault = 4_215_000 + (c[:, 0] - 499_000) / 42_000 * 1000
    south = c[:, 1] < y_fault - (0 if dip == 90 else 6000)  # (the dipping fault is ~4 km south at that depth)
    north = c[:, 1] > y_fault
    assert np.allclose(c[south, 2], -6000.0) and np.allclose(c[north, 2], -5000.0)
    # the fault faces between the two materials: the step, from -6 to -5 km
    from terramesh.check.topology import face_owners

    f = m.boundary_faces[m.face_tags == m.tag_ids["fault_Step"]]
    t1, _, t2, _ = face_owners(m.tets, f, second=True)
    between = m.materials[t1] != m.materials[t2]
    zb = m.points[f[between], 2]
    assert between.sum() >= 5 and zb.min() >= -6000.0 - 1e-6 and zb.max() <= -5000.0 + 1e-6
    if dip == 90:  # exact: the top's integral over the plan minus each side's base times its area
        top = m.boundary_faces[m.face_tags == m.tag_ids["top"]]
        lo, hi = m.bounds()
        x0, x1, y0, y1 = lo[0], hi[0], lo[1], hi[1]
        ya, yb = (4_215_000 + (x - 499_000) / 42_000 * 1000 for x in (x0, x1))
        a_south = (x1 - x0) * (0.5 * (ya + yb) - y0)
        a_north = (x1 - x0) * (y1 - y0) - a_south
        exact = pl_integral(m.points, top, m.points[:, 2]) - (-5000.0 * a_north - 6000.0 * a_south)
        upper = signed_volumes(m.points, m.tets)[m.materials == 1].sum()
        assert upper == pytest.approx(exact, rel=1e-9)


def test_throw_input_errors(dem, tmp_path):
    from terramesh.errors import InputError

    layers = LAYERS
    across = [({"name": "Step", "average_dip": 90}, [[499_000, 4_215_000], [541_000, 4_216_000]])]
    inside = [({"name": "Short", "average_dip": 90}, [[505_000, 4_215_000], [535_000, 4_216_000]])]
    with pytest.raises(InputError, match="expected --throw for faults"):
        mesh(dem, tmp_path, across, layer=layers, throw={"Nope": 10.0})
    with pytest.raises(InputError, match="expected layers"):
        mesh(dem, tmp_path, across, throw={"Step": 10.0})
    with pytest.raises(InputError, match="wall to wall"):
        mesh(dem, tmp_path, inside, layer=layers, throw={"Short": 10.0})


@pytest.mark.slow
def test_faults_too_close_for_the_size_are_said_and_refused_on_request(dem, tmp_path, capsys):
    # Two faults 50 m apart under a 1 km fault size: slivers cannot be avoided. The summary
    # and `terramesh check` say where the worst is and what to change; --min-dihedral 5 makes
    # it an error (exit 2, nothing written).
    from terramesh.cli.main import main

    traces = geojson(
        tmp_path / "close.geojson",
        [
            ({"name": "P", "average_dip": 90}, [[515_000, 4_212_000], [523_000, 4_212_000]]),
            ({"name": "Q", "average_dip": 90}, [[515_000, 4_212_050], [523_000, 4_212_050]]),
        ],
    )
    out = tmp_path / "close.vtu"
    args = ["mesh", str(dem), "--faults", str(traces), "--depth", "4000", "--fault-size", "1000", "--no-report"]
    assert main([*args, "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "below 5°" in said and "come within 50 m of each other there" in said and "lon " in said and "--fault-size under that" in said
    assert main(["check", str(out)]) == 0
    assert "come within 50 m" in capsys.readouterr().out
    refused = tmp_path / "refused.vtu"
    assert main([*args, "-o", str(refused), "--min-dihedral", "5"]) == 2
    err = capsys.readouterr().err
    assert "--min-dihedral" in err and "come within 50 m" in err and not refused.exists() and not list(tmp_path.glob("refused*"))
