"""Tiled runs on Dask distributed (terramesh/tiles.py): the assembled pieces are the
single-machine mesh, array for array; the distributed checks; a lost worker; bad input."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from affine import Affine
from conftest import ETOPO2_TIF, needs_data, write_raster

from terramesh.cli.main import main

UTM = "EPSG:32638"


def _terrain(rows: int, cols: int) -> np.ndarray:
    """Rough relief: two hills and a valley, no symmetry a wrong index could hide behind."""
    x, y = np.meshgrid(np.arange(cols) * 100.0, np.arange(rows) * 100.0)
    z = 1500 + 400 * np.exp(-((x - 900) ** 2 + (y - 700) ** 2) / 4e5) + 250 * np.sin(x / 700.0) * np.cos(y / 900.0) + 0.05 * x
    return z.astype(np.float32)


def _single_and_tiled(tmp_path, dem, tiles, capsys, extra=()):
    """Run the single-machine uniform lattice and the tiled one; the meshes and the JSON."""
    import terramesh as tm
    from terramesh.export import pvtu

    common = ["--lattice", "uniform", "--layers", "6", "--depth", "3000", "--no-report", *extra]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "s.vtu"), "-q", *common]) == 0
    capsys.readouterr()
    code = main(["mesh", str(dem), "-o", str(tmp_path / "t.pvtu"), "--tiles", *map(str, tiles), "--workers", "2", "--json", *common])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    whole, parts = pvtu.read_partitioned(tmp_path / "t.pvtu")
    return tm.read_mesh(tmp_path / "s.vtu"), whole, parts, out


def _face_rows(mesh) -> np.ndarray:
    f = np.sort(np.asarray(mesh.boundary_faces, np.int64), axis=1)
    rows = np.column_stack([f, mesh.face_tags])
    return rows[np.lexsort(rows.T[::-1])]


BOX = ["--bbox", "400420", "4198300", "402400", "4199700", "--bbox-crs", "raster"]


@pytest.mark.parametrize(
    "rows, cols, tiles, north_up, extra",
    [
        (21, 29, (2, 2), True, ()),
        pytest.param(17, 23, (3, 1), False, (), marks=pytest.mark.slow),  # (a local cluster each: ~6 s)
        pytest.param(21, 29, (2, 3), True, BOX, marks=pytest.mark.slow),
    ],
    ids=["2x2-north-up", "3x1-south-up-odd-sizes", "2x3-cropped-by-bbox"],
)
def test_tiled_mesh_is_the_single_machine_mesh(tmp_path, capsys, rows, cols, tiles, north_up, extra):
    """Points and tets bit for bit and in the same order (global ids by index arithmetic),
    the tagged faces the same set, every distributed check passed, and `check` reads it."""
    z = _terrain(rows, cols)
    t = Affine(100, 0, 400_000, 0, -100, 4_200_000) if north_up else Affine(100, 0, 400_000, 0, 100, 4_100_000)
    dem = write_raster(tmp_path / "d.tif", z if north_up else z[::-1], t, UTM)
    single, tiled, parts, out = _single_and_tiled(tmp_path, dem, tiles, capsys, extra)
    if extra:  # (the box crops the DEM: the tiles read windows of its pixels only)
        assert single.n_points < rows * cols * 7
    assert np.array_equal(tiled.points, single.points)
    assert np.array_equal(tiled.tets, single.tets)
    assert np.array_equal(_face_rows(tiled), _face_rows(single))
    assert tiled.tag_names == single.tag_names and tiled.material_names == single.material_names
    assert out["valid"] and all(c["passed"] for c in out["checks"].values()), out["checks"]
    assert out["tets"] == single.n_tets and out["nodes"] == single.n_points
    assert len(np.unique(parts)) == tiles[0] * tiles[1]
    # The report gives each tile's stages' seconds, its worker and its peak memory.
    rep = json.loads((tmp_path / "t.report.json").read_text())
    assert sorted(tuple(t["tile"]) for t in rep["tiles"]) == [(a, b) for a in range(tiles[0]) for b in range(tiles[1])]
    for t in rep["tiles"]:
        assert set(t["stages"]) == {"build", "validate", "write"} and all(v > 0 for v in t["stages"].values()), t
        assert t["stages"]["build"] + t["stages"]["validate"] <= t["seconds"] and t["peak_rss"] > 0
    assert 1 <= len({t["worker"] for t in rep["tiles"]}) <= 2 and all(":" in t["worker"] for t in rep["tiles"])
    assert main(["check", str(tmp_path / "t.pvtu")]) == 0
    said = capsys.readouterr().out
    assert "VALID" in said and f"partitions {tiles[0] * tiles[1]}:" in said
    # The partitioned .msh of the same tiles: `export --keep-partitions` (gmsh's layout, the tiles as its partitions).
    from terramesh.export import read_partitions

    assert main(["export", str(tmp_path / "t.pvtu"), str(tmp_path / "t.msh"), "--keep-partitions", "-q"]) == 0
    as_msh, msh_parts = read_partitions(tmp_path / "t.msh")
    assert np.array_equal(msh_parts, parts) and np.array_equal(as_msh.points, single.points) and np.array_equal(as_msh.tets, single.tets)


def _steep(rows: int, cols: int) -> np.ndarray:
    """Relief of ±12 km on 3 km wavelengths (with --any-elevation): the graded interfaces'
    no-crossing bound binds, its star minima chain ~460 fine cells across the grid."""
    x, y = np.meshgrid(np.arange(cols) * 100.0, np.arange(rows) * 100.0)
    return (1500 + 12000 * np.sin(x / 300.0) * np.cos(y / 410.0)).astype(np.float32)


@pytest.mark.parametrize(
    "rows, cols, tiles, terrain, extra",
    [
        (41, 49, (2, 2), _terrain, ()),
        pytest.param(130, 97, (4, 3), _terrain, ("--depth", "20000", "--diagonal", "best_fit"), marks=pytest.mark.slow),
        pytest.param(120, 900, (5, 1), _steep, ("--depth", "6000", "--any-elevation"), marks=pytest.mark.slow),
        pytest.param(67, 83, (3, 2), _terrain, ("--depth", "5000", "--surface-layers", "3"), marks=pytest.mark.slow),
        pytest.param(58, 77, (2, 2), _terrain, ("--depth", "4000", "--max-size", "200"), marks=pytest.mark.slow),
    ],
    ids=["2x2", "4x3-deep-best-fit", "5x1-steep-bound-binding", "3x2-odd-sizes-3-surface-layers", "2x2-max-size-2h"],
)
def test_tiled_graded_mesh_is_the_single_machine_mesh(tmp_path, capsys, rows, cols, tiles, terrain, extra):
    """The graded default in tiles: each tile's interfaces computed on a window wider than it
    by their reach and cut to it, its levels the whole grid's — the assembled pieces are the
    single-machine mesh bit for bit and in the same order, every distributed check passed.
    The steep case: the bound binds (a layer at MIN_THICKNESS) and the reach (~460 cells) is
    shorter than the grid, so the tiles' windows are cut (tile 0 reads columns 0..~640 of 900)."""
    import terramesh as tm
    from terramesh.export import pvtu
    from terramesh.volume.graded import MIN_THICKNESS, on_grid

    z = terrain(rows, cols)
    dem = write_raster(tmp_path / "d.tif", z, Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    common = ["--no-report", *(extra or ("--depth", "3000"))]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "s.vtu"), "-q", *common]) == 0
    capsys.readouterr()
    code = main(["mesh", str(dem), "-o", str(tmp_path / "t.pvtu"), "--tiles", *map(str, tiles), "--workers", "2", "--json", *common])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    single, (tiled, parts) = tm.read_mesh(tmp_path / "s.vtu"), pvtu.read_partitioned(tmp_path / "t.pvtu")
    assert single.lattice.kind == "graded" and single.n_tets < 3 * 2 * (rows - 1) * (cols - 1) * 40
    assert np.array_equal(tiled.points, single.points) and np.array_equal(tiled.tets, single.tets)
    assert np.array_equal(_face_rows(tiled), _face_rows(single))
    assert out["valid"] and all(c["passed"] for c in out["checks"].values()), out["checks"]
    assert out["tets"] == single.n_tets and out["nodes"] == single.n_points
    assert len(np.unique(parts)) == tiles[0] * tiles[1]
    assert main(["check", str(tmp_path / "t.pvtu")]) == 0 and "VALID" in capsys.readouterr().out
    # Tiles are whole coarse cells: with the default --max-size (3 levels) bounds are multiples of 8 cells.
    if "--max-size" not in extra:
        for p in np.unique(parts):
            xy = tiled.points[np.unique(tiled.tets[parts == p])][:, :2]
            i = np.round((xy - tiled.points[:, :2].min(axis=0)) / 100.0).astype(int)
            for lo, hi, n in ((i[:, 0].min(), i[:, 0].max(), cols), (i[:, 1].min(), i[:, 1].max(), rows)):
                assert lo % 8 == 0 and (hi % 8 == 0 or hi == n - 1) and hi - lo >= 8
    if terrain is _steep:  # (the case is only a test of the halo if the bound binds)
        from terramesh.volume.graded import interface_reach, interfaces, make_plan

        zt = np.asarray(z, np.float64).T
        plan = make_plan(cols, rows, 100.0, 6000.0 + zt.max() - zt.min(), z_top=zt)
        Z = on_grid(interfaces(zt, plan, z_ref=float(zt.min()), flatten_depth=float(plan.depths[-1])), plan, zt.shape)
        gap = (Z[:-1] - Z[1:]) / np.diff(plan.depths)[:, None, None]
        assert gap.min() < MIN_THICKNESS + 1e-6 and interface_reach(plan) + cols // tiles[0] + 16 < cols - 1  # (window cut)


def test_a_tiled_run_writes_the_partitioned_msh_of_its_tiles(tmp_path, capsys):
    """``-o OUT.msh`` with --tiles (the graded default): gmsh's partitioned file, gathered from the
    pieces on the driver, each tile a partition — the single-machine mesh in points and tets,
    as gmsh's own reader sees it — and no pieces left behind when no .pvtu was asked for."""
    import terramesh as tm
    from terramesh.export import read_partitions

    dem = write_raster(tmp_path / "d.tif", _terrain(41, 49), Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    common = ["--no-report", "--depth", "3000"]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "s.vtu"), "-q", *common]) == 0
    capsys.readouterr()
    code = main(["mesh", str(dem), "-o", str(tmp_path / "t.msh"), "--tiles", "2", "2", "--workers", "2", "--json", *common])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["valid"], out
    assert sorted(p.name for p in tmp_path.iterdir() if p.name[0] in "t.") == ["t.msh", "t.report.json"]
    single, (tiled, parts) = tm.read_mesh(tmp_path / "s.vtu"), read_partitions(tmp_path / "t.msh")
    assert np.array_equal(tiled.points, single.points) and np.array_equal(tiled.tets, single.tets)
    assert np.array_equal(_face_rows(tiled), _face_rows(single)) and len(np.unique(parts)) == 4
    assert main(["check", str(tmp_path / "t.msh")]) == 0 and "VALID" in capsys.readouterr().out
    from test_interop import _gmsh_sees_the_partitions

    _gmsh_sees_the_partitions(tmp_path / "t.msh", single, parts)


def test_a_tiled_run_whose_msh_fails_leaves_nothing(tmp_path, capsys, monkeypatch):
    """``-o OUT.pvtu -o OUT.msh``: both, or (the .msh's writer failing) neither."""
    import terramesh.export as ex

    dem = write_raster(tmp_path / "d.tif", _terrain(9, 13), Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    argv = ["mesh", str(dem), "--lattice", "uniform", "--tiles", "2", "1", "--workers", "1", "--no-report"]
    outs = ["-o", str(tmp_path / "t.pvtu"), "-o", str(tmp_path / "t.msh")]
    assert main([*argv, *outs, "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif", "t", "t.msh", "t.pvtu", "t.report.json"]
    for name in ("t", "t.msh", "t.pvtu", "t.report.json"):
        ex._atomic._remove(tmp_path / name)

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ex, "write_mesh", broken)
    capsys.readouterr()
    assert main([*argv, *outs]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "expected room for the outputs, found No space left on device" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif"]


def test_a_msh_too_big_to_gather_is_refused_before_any_tile_runs(tmp_path, capsys, monkeypatch):
    from terramesh.export import pvtu

    monkeypatch.setattr(pvtu, "READ_BYTES_PER_TET", 10**12)
    dem = write_raster(tmp_path / "d.tif", _terrain(9, 13), Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    argv = ["mesh", str(dem), "--lattice", "uniform", "--tiles", "2", "1", "--workers", "1", "--no-report", "--json"]
    capsys.readouterr()
    assert main([*argv, "-o", str(tmp_path / "t.pvtu"), "-o", str(tmp_path / "t.msh")]) == 2
    said = capsys.readouterr()
    err = [ln for ln in said.err.splitlines() if ln.strip()]
    assert len(err) == 1 and "a .msh of the tiles that this machine can gather" in err[0] and not said.out, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif"]


def test_a_lonlat_dem_is_gridded_once_by_the_driver_and_tiled(tmp_path, capsys, lonlat_tif):
    """A DEM in degrees (reprojected to UTM, resampled): the driver makes the single-machine
    grid once and the workers read its windows — still the single-machine mesh, bit for bit,
    and the driver's grid file is gone afterwards."""
    dem = lonlat_tif[0]
    single, tiled, parts, out = _single_and_tiled(tmp_path, dem, (2, 2), capsys)
    assert single.crs.to_epsg() == 32638 and tiled.crs.to_epsg() == 32638
    assert np.array_equal(tiled.points, single.points) and np.array_equal(tiled.tets, single.tets)
    assert np.array_equal(_face_rows(tiled), _face_rows(single))
    assert out["valid"] and len(np.unique(parts)) == 4
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")], "the driver's grid left behind"


def test_a_tiled_run_says_the_crs_warnings_once(tmp_path, capsys):
    """A lon/lat DEM wider than its UTM zone: the tiled run's plan looks at the mesh CRS and
    the driver then grids the DEM; the width is said once, as by the single-machine run."""
    from affine import Affine
    from conftest import write_raster

    Z = 1000.0 + 10.0 * np.add.outer(np.arange(20), np.arange(81))  # 40..60 E, 35..40 N
    dem = write_raster(tmp_path / "wide.tif", Z.astype(np.float32), Affine(0.25, 0, 40.0, 0, -0.25, 40.0), "EPSG:4326")
    common = ["--lattice", "uniform", "--layers", "3", "--depth", "3000", "--no-report"]
    for out, tiles in (("s.vtu", []), ("t.pvtu", ["--tiles", "2", "1", "--workers", "1"])):
        assert main(["mesh", str(dem), "-o", str(tmp_path / out), *tiles, *common]) == 0
        assert capsys.readouterr().err.count("wider than a UTM zone") == 1, out


@pytest.mark.slow
def test_a_tiled_dem_in_a_compound_crs_of_feet_is_read_as_on_one_machine(tmp_path, capsys):
    """UTM + NAVD88 height (ftUS): the driver settles the heights' unit once (said once), each
    worker reads its window in it, and the pieces carry the horizontal CRS: the single-machine
    mesh array for array."""
    Z = _terrain(19, 25)  # (feet)
    dem = write_raster(tmp_path / "ft.tif", Z, Affine(30.0, 0, 565_000.0, 0, -30.0, 4_184_000.0), "EPSG:32610+6360")
    single, whole, _, _ = _single_and_tiled(tmp_path, dem, (2, 2), capsys)
    assert np.array_equal(whole.points, single.points) and np.array_equal(whole.tets, single.tets)
    assert whole.crs.to_epsg() == 32610 and np.isclose(single.points[:, 2].max(), Z.max() * 1200 / 3937, rtol=1e-6)
    common = ["--lattice", "uniform", "--layers", "3", "--depth", "3000", "--no-report", "--tiles", "2", "1", "--workers", "1"]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "u.pvtu"), *common]) == 0
    assert capsys.readouterr().err.count("converted to metres") == 1


@needs_data
@pytest.mark.slow
@pytest.mark.parametrize("lattice", ["graded", "uniform"])
def test_the_case_study_block_in_tiles_is_its_single_machine_mesh(tmp_path, capsys, lattice):
    """The real data as given: ETOPO2 in degrees, the paper's box, UTM 38N, the best-fit
    diagonals (examples/east_azerbaijan.toml's options) on the graded default and the
    uniform lattice in 2 x 2 tiles."""
    box = ["--bbox", "45", "37.5", "48", "38.75", "--crs", "EPSG:32638", "--diagonal", "best_fit", "--material", "crust"]
    import terramesh as tm
    from terramesh.export import pvtu

    common = ["--lattice", lattice, "--bottom", "-30000", "--no-report", "-q", *box]
    assert main(["mesh", str(ETOPO2_TIF), "-o", str(tmp_path / "s.vtu"), *common]) == 0
    assert main(["mesh", str(ETOPO2_TIF), "-o", str(tmp_path / "t.pvtu"), "--tiles", "2", "2", "--workers", "2", *common]) == 0
    single, (tiled, _) = tm.read_mesh(tmp_path / "s.vtu"), pvtu.read_partitioned(tmp_path / "t.pvtu")
    assert np.array_equal(tiled.points, single.points) and np.array_equal(tiled.tets, single.tets)
    assert tiled.material_names == single.material_names == {1: "crust"}


def test_the_distributed_checks_catch_a_mismatched_interface():
    """The tile-line check is not a formality: a neighbour's wall on one moved node fails it."""
    from terramesh.records import TAG_IDS
    from terramesh.tiles import TilePlan, _interfaces_match

    plan = TilePlan("d.tif", 1, None, None, "", 0, 0, 1, 1, np.arange(5.0), np.arange(3.0), np.array([0, 2, 4]), np.array([0, 2]))
    wall = np.array([[10, 11, 20], [11, 21, 20]])
    nodes, xyz = np.array([10, 11, 20, 21]), np.arange(12.0).reshape(4, 3)
    good = [
        {"tile": (0, 0), "interfaces": {TAG_IDS["east"]: {"faces": wall, "nodes": nodes, "xyz": xyz}}},
        {"tile": (1, 0), "interfaces": {TAG_IDS["west"]: {"faces": wall[:, ::-1], "nodes": nodes[::-1], "xyz": xyz[::-1]}}},
    ]
    assert _interfaces_match(plan, good)[0]
    moved = xyz[::-1].copy()
    moved[1, 2] += 1e-9
    bad = [good[0], {"tile": (1, 0), "interfaces": {TAG_IDS["west"]: {"faces": wall[:, ::-1], "nodes": nodes[::-1], "xyz": moved}}}]
    ok, msg = _interfaces_match(plan, bad)
    assert not ok and "nodes differ" in msg
    same_side = [good[0], {"tile": (1, 0), "interfaces": {TAG_IDS["west"]: {"faces": wall, "nodes": nodes, "xyz": xyz}}}]
    ok, msg = _interfaces_match(plan, same_side)
    assert not ok and "faces differ" in msg  # (the same orientation on both sides: an overlap, not a shared wall)


@pytest.mark.slow
def test_a_worker_lost_mid_run_is_retried_and_the_output_is_whole(tmp_path, capsys):
    """A worker killed by its first tile: Dask reschedules the tile on a restarted worker; the
    output is the single-machine mesh and nothing of the lost attempt remains."""
    from distributed import LocalCluster
    from distributed.diagnostics.plugin import WorkerPlugin

    class KillOnce(WorkerPlugin):
        def __init__(self, marker):
            self.marker = marker

        def transition(self, key, start, finish, **kw):
            import os
            from pathlib import Path

            if finish == "executing" and "build_tile" in str(key) and not Path(self.marker).exists():
                Path(self.marker).write_text("killed")
                os._exit(1)

    dem = write_raster(tmp_path / "d.tif", _terrain(15, 19), Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    common = ["--lattice", "uniform", "--layers", "4", "--depth", "2000", "--no-report", "-q"]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "s.vtu"), *common]) == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0", silence_logs=50) as cluster:
        from distributed import Client

        with Client(cluster) as c:
            c.register_plugin(KillOnce(str(tmp_path / "killed")))
        code = main(
            ["mesh", str(dem), "-o", str(tmp_path / "t.pvtu"), "--tiles", "2", "2", "--scheduler", cluster.scheduler_address, *common]
        )
    assert (tmp_path / "killed").exists(), "the plugin never killed a worker"
    assert code == 0
    import terramesh as tm
    from terramesh.export import pvtu

    single, (tiled, _) = tm.read_mesh(tmp_path / "s.vtu"), pvtu.read_partitioned(tmp_path / "t.pvtu")
    assert np.array_equal(tiled.points, single.points) and np.array_equal(tiled.tets, single.tets)
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["t_0.vtu", "t_1.vtu", "t_2.vtu", "t_3.vtu", "t_faces.vtu"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporaries left"


def test_an_unreachable_scheduler_is_refused_within_10_s(tmp_path, capsys):
    dem = write_raster(tmp_path / "d.tif", _terrain(9, 13), Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM)
    capsys.readouterr()
    t = time.perf_counter()
    argv = [
        "mesh",
        str(dem),
        "--lattice",
        "uniform",
        "--tiles",
        "2",
        "2",
        "--scheduler",
        "tcp://127.0.0.1:9",
        "-o",
        str(tmp_path / "t.pvtu"),
    ]
    code = main([*argv, "--no-report"])
    took = time.perf_counter() - t
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and took < 10, (code, took)
    assert len(err) == 1 and "Dask scheduler" in err[0] and "Traceback" not in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif"]


def test_nodata_in_a_tile_is_refused_from_the_worker_in_one_line(tmp_path, capsys):
    z = _terrain(11, 13)
    z[7, 9] = -9999
    dem = write_raster(tmp_path / "d.tif", z, Affine(100, 0, 400_000, 0, -100, 4_200_000), UTM, nodata=-9999)
    capsys.readouterr()
    argv = ["mesh", str(dem), "--lattice", "uniform", "--tiles", "2", "2", "--workers", "2", "-o", str(tmp_path / "t.pvtu"), "--no-report"]
    code = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(err) == 1 and "nodata" in err[0] and "tile (1, 0)" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif"]


def test_the_local_workers_keep_glibcs_own_trim_threshold(monkeypatch):
    # Dask's default MALLOC_TRIM_THRESHOLD_=65536 made glibc hand back every freed block and each
    # stage fault it in again (2.4 s of system time in a 3.4 s tile): the local cluster unsets it.
    # (A cluster an earlier test in this process started without the unsetting leaves Dask's
    # value in this process's environment, which a user's shell would not have: cleared here.)
    import os

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)

    from terramesh.tiles import _Client

    with _Client(None, 1) as client:
        found = client.run(lambda: (os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("TERRAMESH_THREADS")))
    assert list(found.values()) == [(None, "1")]
