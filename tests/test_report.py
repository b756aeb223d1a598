"""Report (issue 6): figures and an HTML page that references only files that exist."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import terramesh as tm


def _check_report(folder: Path, expected: set[str]):
    index = folder / "index.html"
    text = index.read_text(encoding="utf-8")
    refs = set(re.findall(r"(?:src|href)='([^']+)'", text)) | set(re.findall(r'(?:src|href)="([^"]+)"', text))
    assert refs, "the page shows no figure"
    for r in refs:  # everything the page references exists, next to it
        assert (folder / r).is_file(), r
    pngs = {p.name for p in folder.glob("*.png")}
    assert expected <= pngs and expected <= refs
    from matplotlib.image import imread

    for name in expected:
        p = folder / name
        assert 20_000 < p.stat().st_size < 3_000_000, (name, p.stat().st_size)  # a real picture, not a blank
        img = imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05, f"{name} looks blank"
    assert "Provenance" in text and "Validation" in text and "SHA-256" in text


def test_mesh_and_fe_reports(tmp_path, utm_tif, capsys):
    from terramesh.cli.main import main

    path, *_ = utm_tif
    out = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(out), "--depth", "2000", "-q"]) == 0
    _check_report(tmp_path / "m_report", {"map.png", "block.png", "section.png", "quality.png"})
    # Without --overwrite an existing report is kept and the run refused before any work.
    (tmp_path / "k_report").mkdir()
    (tmp_path / "k_report" / "index.html").write_text("mine")
    assert main(["mesh", str(path), "-o", str(tmp_path / "k.vtu"), "--depth", "2000", "-q"]) == 2
    assert not (tmp_path / "k.vtu").exists() and (tmp_path / "k_report" / "index.html").read_text() == "mine"
    assert main(["mesh", str(path), "-o", str(tmp_path / "n.vtu"), "--depth", "2000", "-q", "--no-report"]) == 0
    assert not (tmp_path / "n_report").exists()
    assert main(["fe", str(out), "-q"]) == 0
    fe_dir = tmp_path / "m.fe_report"
    _check_report(fe_dir, {"map.png", "section.png", "stress_map.png", "stress_section.png"})
    assert "FE summary" in (fe_dir / "index.html").read_text()
    # terramesh report finds the FE fields and summary of a result file (and none in a mesh) ...
    from terramesh.cli.report import _fe_result

    cells, points, summary = _fe_result(tmp_path / "m.fe.vtu")
    assert {"stress", "von_mises_stress", "surface_stress_min"} <= set(cells) and summary["degree"] == 1
    assert {"stress_nodal", "surface_parallel_stress_min", "surface_parallel_stress_min_azimuth"} <= set(points)
    assert _fe_result(out) == (None, None, None)
    # ... and draws a layered mesh along a custom section line, with where each layer crops out.
    layered = tmp_path / "layers.vtu"
    layers = ["--layer", "cover=depth:40", "--layer", "crust"]
    assert main(["mesh", str(path), "-o", str(layered), "--depth", "2000", *layers, "-q", "--no-report"]) == 0
    lo, hi = tm.read_mesh(layered).bounds()
    sec = [str(v) for v in (lo[0], lo[1], hi[0], hi[1])]
    assert main(["report", str(layered), "-o", str(tmp_path / "again"), "--section", *sec, "-q"]) == 0
    _check_report(tmp_path / "again", {"section.png", "outcrops.png"})
    page = (tmp_path / "again" / "index.html").read_text()
    assert "Layers at the surface" in page and "Quality per material" in page and "<th>cover</th>" in page
    capsys.readouterr()
    assert main(["report", str(out), "-o", str(tmp_path / "bad"), "--section", "0", "0", "1", "1", "-q"]) == 2
    assert "cross the mesh" in capsys.readouterr().err


def test_section_polygons_cover_the_cut():
    # The cut polygons of a block tile its vertical section: their area is the section's.
    from pyproj import CRS

    from terramesh.report.section import section_polygons

    x = 5e5 + 100.0 * np.arange(11)
    g = tm.Grid(x, 4e6 + 100.0 * np.arange(9), np.full((11, 9), 1000.0), CRS.from_epsg(32638))
    s = tm.triangulate_surface(g)
    m = tm.tetrahedralize(tm.close_shell(s, tm.make_layering(s.points[:, 2], bottom=0.0, layers=5, spacing=100.0)))
    a, b = np.array([x[0], 4e6 + 333.0]), np.array([x[-1], 4e6 + 333.0])
    cut, polys = section_polygons(m, a, b)
    px, pz = polys[:, :, 0], polys[:, :, 1]
    area = 0.5 * np.abs(np.sum(px * np.roll(pz, -1, axis=1) - np.roll(px, -1, axis=1) * pz, axis=1))
    assert np.isclose(area.sum(), 1000.0 * 1000.0, rtol=1e-9)


@pytest.mark.slow
def test_report_of_an_untagged_mesh_from_another_tool(tmp_path, utm_tif):
    # A mesh without terramesh's tags (tets only, via meshio): the top is its upward faces.
    import meshio

    from terramesh.cli.main import main

    path, *_ = utm_tif
    assert main(["mesh", str(path), "-o", str(tmp_path / "m.vtu"), "--depth", "2000", "-q", "--no-report"]) == 0
    m = tm.read_mesh(tmp_path / "m.vtu")
    meshio.write(tmp_path / "plain.vtk", meshio.Mesh(m.points, [("tetra", m.tets)]))
    assert main(["report", str(tmp_path / "plain.vtk"), "-o", str(tmp_path / "r"), "-q"]) == 0
    _check_report(tmp_path / "r", {"map.png", "block.png", "section.png", "quality.png"})
    assert "INVALID" in (tmp_path / "r" / "index.html").read_text()  # no tags: the validation says so


def test_a_section_is_cut_between_its_endpoints(tmp_path, utm_tif):
    # --section X0 Y0 X1 Y1 was extended to the walls (a 100 km line drawn from -10 to 152 km):
    # only the tets between the endpoints are cut, and the axes end on them.
    from terramesh.report.section import section_faults, section_polygons

    path, xc, yc, _ = utm_tif
    m = tm.build_mesh(tm.MeshConfig(dem=str(path), depth=2000.0)).mesh
    a = np.array([xc[3], yc[4] + 1e-3])
    b = np.array([xc[8], yc[4] + 1e-3])
    length = float(np.linalg.norm(b - a))
    cut, polys = section_polygons(m, a, b)
    edge = float(np.ptp(m.points[m.tets][:, :, :2], axis=1).max())  # the largest tet's plan extent
    assert len(cut) > 0 and np.nanmin(polys[:, :, 0]) > -edge and np.nanmax(polys[:, :, 0]) <= length + edge + 1e-6
    whole, _ = section_polygons(m, np.array([xc[0] - 50, a[1]]), np.array([xc[-1] + 50, a[1]]))
    assert len(cut) < len(whole) and set(cut.tolist()) < set(whole.tolist())
    assert section_faults(m, a, b) == {}
    from terramesh.report import make_report

    files = make_report(m, tmp_path / "s_report", section=(a[0], a[1], b[0], b[1]))
    assert any(f.name == "section.png" for f in files)


def _figure_texts(monkeypatch) -> dict:
    """Capture every figure's texts (titles, labels, annotations, colour bars) as it is saved:
    {file name: (texts, figure)}; drawn in this process (the forked workers' figures are lost
    to a capture)."""
    import terramesh.report.figures as F

    monkeypatch.setenv("TERRAMESH_REPORT_SERIAL", "1")
    seen = {}
    save = F._save

    def capture(plt, fig, path):
        from matplotlib.text import Text

        texts = [t.get_text() for t in fig.findobj(Text)]
        seen[Path(path).name] = (texts, [ax for ax in fig.axes])
        save(plt, fig, path)

    monkeypatch.setattr(F, "_save", capture)
    return seen


def test_figures_say_their_exaggeration_and_show_faults_graticule_and_land(tmp_path, monkeypatch):
    # Issue 14: the vertical exaggeration stated in the 3D block and the section (and set by
    # --vertical-exaggeration), a land colour map (no blue) for land-only terrain, a lon/lat
    # graticule, the fault names on the map, the faults in the 3D block, and no colour bar for a
    # single material.
    from conftest import geojson
    from test_faults import build

    from terramesh.report import make_report

    seen = _figure_texts(monkeypatch)
    from affine import Affine
    from conftest import write_raster

    d, cols, rows = 500.0, 40, 30
    X, Y = np.meshgrid(500_000 + d * (np.arange(cols) + 0.5), 4_215_000 - d * (np.arange(rows) + 0.5))
    Z = 1500 + 400 * np.sin(X / 6000.0) * np.cos(Y / 9000.0)
    dem = write_raster(tmp_path / "dem.tif", Z.astype(np.float32), Affine(d, 0, 500_000, 0, -d, 4_215_000), "EPSG:32638")
    faults = geojson(tmp_path / "f.geojson", [({"name": "Tabriz", "average_dip": 90}, [[504_000, 4_205_000], [516_000, 4_207_000]])])
    res = build(dem, faults, lattice="hybrid")
    make_report(res.mesh, tmp_path / "r", report=res.report, title="t", exaggeration=3.0)
    block_texts, block_axes = seen["block.png"]
    assert any("vertical exaggeration ×3" in t for t in block_texts)
    assert any("faults" in t for t in block_texts)  # the 3D fault surfaces' legend
    section_texts, section_axes = seen["section.png"]
    assert any("vertical exaggeration ×3" in t for t in section_texts) and section_axes[0].get_aspect() == 3.0
    assert len(section_axes) == 1 and any("one material: rock" in t for t in section_texts)  # no colour bar
    map_texts, map_axes = seen["map.png"]
    assert "Tabriz" in map_texts
    assert any(t.endswith("°E") for t in map_texts) and any(t.endswith("°N") for t in map_texts)
    image = map_axes[0].images[0]
    r, g, b, _ = image.cmap(image.norm(np.nanmin(image.get_array())))
    assert b < g, "low land painted blue"
    # Without the option: the exaggeration chosen is stated, at least 1.
    seen.clear()
    make_report(res.mesh, tmp_path / "r2", report=res.report, title="t")
    assert any("vertical exaggeration ×" in t for t in seen["section.png"][0])


def test_colour_scales_and_edge_legibility():
    from terramesh.report.figures import _edges_legible, _zoom_window, land_colours, stress_colours
    from terramesh.report.figures import _plt as plt_

    assert stress_colours(np.array([-3.0, -1.0]))[0] == "Blues_r"  # all compressive: sequential
    assert stress_colours(np.array([1.0, 2.0]))[0] == "Reds"
    name, norm = stress_colours(np.array([-3.0, 1.0]))
    assert name == "RdBu_r" and norm(0.0) == pytest.approx(0.5)  # signs change: diverging, centred
    cmap, norm = land_colours(plt_(), -2000.0, 1000.0)  # bathymetry: blue below sea level only
    assert cmap(norm(-1000.0))[2] > cmap(norm(-1000.0))[1] and cmap(norm(100.0))[2] < cmap(norm(100.0))[1]
    # 100 m edges at 25 px/km are 2.5 px: not legible (an inset instead); at 40 px/km they are.
    P = np.array([[0.0, 0, 0], [100.0, 0, 0], [0, 100.0, 0]] + [[5e3, 5e3, 0]])
    top = np.array([[0, 1, 2]])
    assert not _edges_legible(P, top, 25.0) and _edges_legible(P, top, 40.0)
    x0, x1, y0, y1 = _zoom_window(P, top, np.array([4e3, 4e3, 0.0]), cells=10)
    assert x1 - x0 == pytest.approx(1.0) and x1 <= 5.0 + 1e-9  # 10 edges wide, inside the plan


def test_report_command_prints_every_file_it_wrote(tmp_path, utm_tif, capsys):
    from terramesh.cli.main import main

    path, *_ = utm_tif
    out = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(out), "--depth", "2000", "-q", "--no-report"]) == 0
    capsys.readouterr()
    assert main(["report", str(out), "-o", str(tmp_path / "rep"), "--vertical-exaggeration", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    written = [Path(ln.removeprefix("terramesh report: wrote ")) for ln in lines]
    assert all(ln.startswith("terramesh report: wrote ") for ln in lines)
    assert {p.name for p in written} == {"map.png", "block.png", "section.png", "quality.png", "index.html"}
    assert all(p.is_file() for p in written)


def test_a_cli_process_draws_its_figures_in_two_workers(tmp_path, utm_tif):
    # A single-threaded CLI process forks two figure workers (in this test runner, whose I/O
    # thread could hold a lock at a fork, the report draws serially): the same files result.
    import subprocess
    import sys

    from terramesh.report.html import draw_all

    path, *_ = utm_tif
    out = tmp_path / "m.vtu"
    run = subprocess.run([sys.executable, "-m", "terramesh", "mesh", str(path), "-o", str(out), "--depth", "2000", "-q"], timeout=120)
    assert run.returncode == 0
    _check_report(tmp_path / "m_report", {"map.png", "block.png", "section.png", "quality.png"})
    assert draw_all([lambda: 1, lambda: 2]) == [1, 2]
    # A worker that dies (the OOM killer) does not leave the run waiting: drawn here instead —
    # in a process of its own (a single-threaded one forks; this runner's worker must not).
    script = (
        "import os\nfrom terramesh.report.html import draw_all\nparent = os.getpid()\n"
        "print(draw_all([lambda: os._exit(3) if os.getpid() != parent else 'drawn', lambda: 2]))\n"
    )
    dying = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert dying.returncode == 0 and dying.stdout.strip() == "['drawn', 2]", dying.stderr[-500:]


def test_default_exaggerations_fit_flat_and_deep_blocks():
    # The 3D block: none for a block 1-4 times as wide as deep, a flat one stretched to a
    # quarter of its width, a deep narrow one shrunk (below 1); a section ~0.4 as tall as long.
    from terramesh.report.figures import block_exaggeration, section_exaggeration

    assert block_exaggeration(2.0) == 1.0 and block_exaggeration(40.0) == 10.0
    assert block_exaggeration(0.065) == pytest.approx(0.05)  # 1.3 km wide, 20 km deep
    polys = np.array([[[0.0, -20_000.0], [1.0, 1000.0], [0, 0], [0, 0]]])  # z in m
    assert section_exaggeration(polys, 100.0, None) == 1.0  # 100 km over 21 km: 0.4 x 4.8 = 1.9, within 1..2.5
    assert section_exaggeration(polys, 1.3, None) == pytest.approx(0.02)
    assert section_exaggeration(polys, 1000.0, None) == 15.0 and section_exaggeration(polys, 5.0, 3.0) == 3.0


def test_the_scale_bar_is_a_round_length_on_any_block():
    """1, 2 or 5 times a power of ten within a quarter of the width: a 2.37 km block had a bar
    of '0.5925 km' (the quarter itself, below 1 km), a 10,000 km one of 500 km."""
    from terramesh.report.figures import scale_bar_km

    for extent, bar in ((2.37, 0.5), (4.0, 1.0), (10.0, 2.0), (39.0, 5.0), (270.0, 50.0), (1e4, 2000.0), (0.05, 0.01)):
        assert scale_bar_km(extent) == pytest.approx(bar, rel=1e-12), extent


def test_the_graticule_across_the_antimeridian_draws_each_meridian_once(tmp_path):
    """A block across 180°: the longitudes PROJ gives jump from 180 to -180 there, and the
    map drew every level between, piled up on the antimeridian; now they are continuous
    about the map's centre and labelled in -180..180."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from affine import Affine
    from conftest import write_raster

    from terramesh.report.figures import _degrees, _graticule

    assert _degrees(200.0, 0, ("°E", "°W"), True) == "160°W" and _degrees(180.0, 1, ("°E", "°W"), True) == "180.0°"
    assert _degrees(-179.8, 1, ("°E", "°W"), True) == "179.8°W" and _degrees(-16.2, 1, ("°N", "°S"), False) == "16.2°S"
    z = (1000 + np.add.outer(np.zeros(20), 3.0 * np.arange(30))).astype(np.float32)
    dem = write_raster(tmp_path / "am.tif", z, Affine(0.02, 0, 179.7, 0, -0.02, -16.0), "EPSG:4326")
    g = tm.to_grid(tm.read_dem(dem))
    m = tm.tetrahedralize(tm.close_shell(tm.triangulate_surface(g), tm.make_layering(g.z.ravel(), depth=2000.0, layers=2)))
    fig, ax = plt.subplots()
    x, y = np.sort(m.points[:, 0]) / 1e3, np.sort(m.points[:, 1]) / 1e3
    before = len(ax.collections)
    assert _graticule(ax, m, x, y)
    levels = [len(c.levels) for c in ax.collections[before:]]
    plt.close(fig)
    assert levels and max(levels) <= 8, levels  # (not hundreds of meridians from -180 to 180)
