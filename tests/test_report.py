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
