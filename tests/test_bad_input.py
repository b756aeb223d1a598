"""The bad-input catalogue: every way a user (or a hostile one) can get a run wrong.

Each case runs the CLI in process and asserts the contract of DESIGN.md's error policy:
exit code 2, exactly one line on stderr (``terramesh: error: expected ... found ...``, no
traceback), and no file left behind in the run's folder (temporaries included). A case
is ``(id, argv, needle)``: ``argv`` names the files of the :func:`files` fixture in braces
(``{dem}``, ``{out}``, ...), ``needle`` is a phrase the one line must contain.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
from affine import Affine
from conftest import ETOPO2_GRD, needs_data, write_raster

from terramesh.cli.main import main

UTM = "EPSG:32638"
T = Affine(100, 0, 500_000, 0, -100, 4_200_000)


def _dem(rows=9, cols=13):
    x = np.arange(cols) * 100.0
    y = np.arange(rows)[:, None] * 100.0
    return (1000 + 2e-3 * x + 5e-7 * y**2 + 0 * x).astype(np.float32)


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    """A finished mesh (for fe / check / report / export cases), outside the case's folder."""
    d = tmp_path_factory.mktemp("mesh")
    dem = write_raster(d / "m.tif", _dem(), T, UTM)
    out = d / "m.vtu"
    assert main(["mesh", str(dem), "--depth", "2000", "-o", str(out), "-q", "--no-report"]) == 0
    return out


@pytest.fixture
def files(tmp_path, mesh_file):
    """Every input a case can name, written into the case's folder."""
    z = _dem()
    f = {"tmp": tmp_path, "out": tmp_path / "o.vtu", "mesh": mesh_file}
    f["dem"] = write_raster(tmp_path / "utm.tif", z, T, UTM)
    holes = z.copy()
    holes[2:4, 5] = -9999
    f["holes"] = write_raster(tmp_path / "holes.tif", holes, T, UTM, nodata=-9999)
    f["empty"] = write_raster(tmp_path / "empty.tif", np.full((8, 9), -9999.0, np.float32), T, UTM, nodata=-9999.0)
    spike = z.copy()
    spike[3, 4] = 1e9
    f["spike"] = write_raster(tmp_path / "spike.tif", spike, T, UTM)
    f["one"] = write_raster(tmp_path / "one.tif", np.ones((1, 1), np.float32), T, UTM)
    lon = 46.3 + 0.01 * np.arange(40)
    f["ll"] = write_raster(
        tmp_path / "ll.tif", (1500 + 0 * lon[None, :] + 10 * np.arange(30)[:, None]).astype(np.float32),
        Affine(0.01, 0, 46.3, 0, -0.01, 38.15), "EPSG:4326",
    )  # fmt: skip
    f["nocrs"] = write_raster(tmp_path / "nocrs.tif", np.full((30, 40), 1500.0, np.float32), Affine(0.01, 0, 46.3, 0, -0.01, 38.15), None)
    f["nocrs_m"] = write_raster(tmp_path / "nocrs_m.tif", z, T, None)
    f["big"] = write_raster(tmp_path / "big.tif", np.full((300, 300), 1000.0, np.float32), T, UTM)
    (tmp_path / "corrupt.tif").write_bytes(f["dem"].read_bytes()[:500])
    f["corrupt"] = tmp_path / "corrupt.tif"
    import terramesh as tm

    tm.write_mesh(tm.read_mesh(mesh_file), tmp_path / "whole.msh")
    f["cutmsh"] = tmp_path / "cut.msh"
    f["cutmsh"].write_bytes((tmp_path / "whole.msh").read_bytes()[:-5000])
    (tmp_path / "whole.msh").unlink()
    f["cutvtu"] = tmp_path / "cut.vtu"
    f["cutvtu"].write_bytes(mesh_file.read_bytes()[:1000])  # (meshio exits on it, having said why)
    f["hexmsh"] = tmp_path / "hex.msh"
    f["hexmsh"].write_text(
        "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 8 1 8\n3 1 0 8\n"
        + "".join(f"{i + 1}\n" for i in range(8))
        + "".join(f"{i & 1} {i >> 1 & 1} {i >> 2}\n" for i in range(8))
        + "$EndNodes\n$Elements\n1 1 1 1\n3 1 5 1\n1 1 2 4 3 5 6 8 7\n$EndElements\n"
    )
    f["lonevtu"] = tmp_path / "lone.vtu"
    shutil.copy(mesh_file, f["lonevtu"])  # (its faces file stays behind: the volume names m_faces.vtu)
    (tmp_path / "exists.vtu").write_text("keep me")
    f["exists"] = tmp_path / "exists.vtu"
    f["nofaults"] = tmp_path / "f.geojson"
    f["nofaults"].write_text('{"type": "FeatureCollection", "features": []}')
    (tmp_path / "notjson.geojson").write_text("this is not GeoJSON")
    f["emptyfile"] = _empty(tmp_path / "empty.geojson")
    f["notjson"] = tmp_path / "notjson.geojson"
    (tmp_path / "b.toml").write_bytes(bytes(range(256)))
    f["binary"] = tmp_path / "b.toml"
    (tmp_path / "pts.csv").write_text("x,y,z\n500000,4200000,1000\n500100,4200000,1001\n")
    f["twopoints"] = tmp_path / "pts.csv"
    (tmp_path / "words.csv").write_text("x,y,z\na,b,c\nd,e,f\ng,h,i\n")
    f["words"] = tmp_path / "words.csv"
    (tmp_path / "text.vtu").write_text("not a mesh")
    f["textmesh"] = tmp_path / "text.vtu"
    (tmp_path / "poisson.toml").write_text("poisson = 0.7\n")
    f["poisson"] = tmp_path / "poisson.toml"
    odd = os.fsdecode(os.fsencode(str(tmp_path)) + b"/\xffdem.tif")
    shutil.copy(f["dem"], os.fsencode(odd))
    f["odd"] = odd
    return f


def _empty(path):
    """``path``, an empty file."""
    path.write_bytes(b"")
    return path


def _toml(tmp_path, dem, line):
    """A config of ``line`` (after ``dem = ...`` unless the line sets ``dem`` itself)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(line + "\n" if line.startswith("dem") else f'dem = "{dem}"\n{line}\n')
    return cfg


MESH = ["mesh", "{dem}", "-o", "{out}"]

#: (id, argv, needle). Grouped as in the issue that collected them (#14), then the rest.
CASES = [
    # Resources: refused from the estimate, before anything large is allocated.
    ("grid-too-big-for-memory", ["mesh", "{big}", "--spacing", "0.5", "-o", "{out}"], "memory available"),
    ("grid-spacing-1mm", ["mesh", "{big}", "--spacing", "0.001", "-o", "{out}"], "memory available"),
    ("depth-1e12", [*MESH, "--depth", "1e12"], "at most 100,000 layers"),
    ("depth-1e8", [*MESH, "--depth", "1e8"], "depth"),
    ("uniform-too-many-layers", [*MESH, "--lattice", "uniform", "--layers", "200000"], "layers"),
    # Files.
    ("existing-output", ["mesh", "{dem}", "-o", "{exists}"], "--overwrite"),
    ("second-output-unwritable", [*MESH, "-o", "/proc/b.msh"], "not writable"),
    ("output-folder-missing", ["mesh", "{dem}", "-o", "{tmp}/nowhere/o.vtu"], "existing output folder"),
    ("output-given-twice", [*MESH, "-o", "{tmp}/./o.vtu"], "written by"),
    ("outputs-sharing-a-file", [*MESH[:-1], "{tmp}/x.xdmf", "-o", "{tmp}/x.xmf"], "x.h5"),
    ("no-output", ["mesh", "{dem}"], "output"),
    ("missing-dem", ["mesh", "{tmp}/missing.tif", "-o", "{out}"], "found nothing"),
    ("dem-is-a-folder", ["mesh", "{tmp}", "-o", "{out}"], "expected"),
    ("corrupt-geotiff", ["mesh", "{corrupt}", "-o", "{out}"], "GDAL"),
    ("non-utf8-file-name", ["mesh", "{odd}", "-o", "{out}"], "UTF-8"),
    ("nastran-refused-up-front", [*MESH[:-1], "{tmp}/x.bdf"], "found '.bdf'"),
    ("stl-holds-no-tets", [*MESH[:-1], "{tmp}/x.stl"], "output suffix terramesh writes (.vtu .msh .inp .xdmf"),
    ("ply-holds-no-tets", [*MESH[:-1], "{tmp}/x.ply"], "found '.ply'"),
    ("unknown-suffix", [*MESH[:-1], "{tmp}/x.foo"], "found '.foo'"),
    ("pvtu-without-partitions", [*MESH[:-1], "{tmp}/x.pvtu"], "--partitions N"),
    ("partitions-without-pvtu", [*MESH, "--partitions", "4"], "OUT.pvtu"),
    ("partitions-zero", [*MESH[:-1], "{tmp}/x.pvtu", "--partitions", "0"], "--partitions N"),
    # Input checks: TOML types.
    ("toml-binary", ["mesh", "--config", "{binary}", "-o", "{out}"], "binary data"),
    ("toml-dem-number", ["mesh", "--config", "toml:dem = 5", "-o", "{out}"], "'dem'"),
    ("toml-unknown-key", ["mesh", "--config", "toml:fault-size = 3", "-o", "{out}"], "did you mean 'fault_size' for 'fault-size'"),
    ("toml-spacing-text", ["mesh", "--config", 'toml:spacing = "abc"', "-o", "{out}"], "'spacing'"),
    ("toml-bbox-number", ["mesh", "--config", "toml:bbox = 5", "-o", "{out}"], "'bbox'"),
    ("toml-depth-list", ["mesh", "--config", "toml:depth = [1, 2]", "-o", "{out}"], "'depth'"),
    ("toml-dip-number", ["mesh", "--config", "toml:dip = 45", "-o", "{out}"], "'dip'"),
    ("toml-layers-float", ["mesh", "--config", "toml:layers = 2.5", "-o", "{out}"], "'layers'"),
    ("toml-fill-nodata-int", ["mesh", "--config", "toml:fill_nodata = 1", "-o", "{out}"], "'fill_nodata'"),
    ("toml-output-mixed", ["mesh", "--config", 'toml:output = [1, "a.vtu"]', "-o", "{out}"], "'output'"),
    ("toml-crs-number", ["mesh", "--config", "toml:crs = 32638", "-o", "{out}"], "'crs'"),
    ("toml-syntax", ["mesh", "--config", "toml:depth = = 3", "-o", "{out}"], "TOML"),
    # Input checks: the raster's values.
    ("nodata-holes", ["mesh", "{holes}", "-o", "{out}"], "nodata cells"),
    ("fill-nodata-all-nodata", ["mesh", "{empty}", "--fill-nodata", "-o", "{out}"], "all nodata"),
    ("elevation-spike-1e9", ["mesh", "{spike}", "-o", "{out}"], "Earth's range"),
    ("one-pixel", ["mesh", "{one}", "-o", "{out}"], "at least 2 x 2"),
    ("z-unit-unknown", [*MESH, "--z-unit", "cubits"], "--z-unit"),
    # Input checks: CRS and units.
    ("mesh-crs-in-degrees", ["mesh", "{ll}", "-o", "{out}", "--crs", "EPSG:4326"], "degrees"),
    ("degrees-declared-metric", ["mesh", "{nocrs}", "-o", "{out}", "--src-crs", UTM], "longitude/latitude"),
    ("metres-declared-geographic", ["mesh", "{nocrs_m}", "-o", "{out}", "--src-crs", "EPSG:4326"], "metres"),
    ("src-crs-contradicts-file", [*MESH, "--src-crs", "EPSG:4326"], "agree with the CRS stored"),
    ("crs-unknown", [*MESH, "--crs", "EPSG:999999"], "--crs"),
    ("bbox-outside", ["mesh", "{ll}", "-o", "{out}", "--bbox", "10", "10", "11", "11"], "overlap"),
    ("bbox-three-numbers", [*MESH, "--bbox", "1", "2", "3"], "expected"),
    ("crop-box-plain-numbers", [*MESH, "--bbox", "0", "0", "1", "1"], "crop box"),
    # Input checks: sizes and options.
    ("spacing-negative", [*MESH, "--spacing", "-5"], "positive"),
    ("spacing-nan", [*MESH, "--spacing", "nan"], "spacing"),
    ("bottom-above-topography", [*MESH, "--bottom", "1500"], "below the lowest topography"),
    ("bottom-and-depth", [*MESH, "--bottom", "0", "--depth", "500"], "--bottom or --depth, found both"),
    ("depth-negative", [*MESH, "--depth", "-100"], "depth"),
    ("uniform-over-constrained", [*MESH, "--lattice", "uniform", "--layers", "3", "--first-layer", "10", "--growth", "1.5"], "at most two"),
    ("diagonal-unknown", [*MESH, "--diagonal", "zigzag"], "diagonal"),
    ("dip-without-degrees", [*MESH, "--dip", "North"], "--dip NAME=DEGREES"),
    ("min-dihedral-out-of-range", [*MESH, "--min-dihedral", "80"], "--min-dihedral"),
    ("fault-size-negative", [*MESH, "--faults", "{nofaults}", "--fault-size", "-5"], "--fault-size"),
    ("fault-size-nan", [*MESH, "--faults", "{nofaults}", "--fault-size", "nan"], "--fault-size"),
    ("fault-influence-negative", [*MESH, "--faults", "{nofaults}", "--fault-influence", "-1"], "--fault-influence"),
    ("background-size-zero", [*MESH, "--faults", "{nofaults}", "--background-size", "0"], "--background-size"),
    ("slope-size-negative", [*MESH, "--faults", "{nofaults}", "--slope-size", "-2"], "--slope-size"),
    ("faults-missing", [*MESH, "--faults", "{tmp}/none.geojson"], "found nothing"),
    ("faults-not-geojson", [*MESH, "--faults", "{notjson}"], "expected"),
    ("faults-empty-file", [*MESH, "--faults", "{emptyfile}"], "found an empty file"),
    # Scattered points.
    ("points-too-few", ["mesh", "{twopoints}", "--src-crs", UTM, "-o", "{out}"], "points"),
    ("points-not-numbers", ["mesh", "{words}", "--src-crs", UTM, "-o", "{out}"], "expected"),
    # The other commands.
    ("fe-depths-outside", ["fe", "{mesh}", "-o", "{out}", "--depths", "500", "5000"], "--depths between 0 and"),
    ("fe-bad-poisson", ["fe", "{mesh}", "-o", "{out}", "--config", "{poisson}"], "Poisson"),
    ("fe-existing-output", ["fe", "{mesh}", "-o", "{exists}"], "--overwrite"),
    ("fe-not-a-mesh", ["fe", "{textmesh}", "-o", "{out}"], "expected"),
    ("fe-output-unwritable", ["fe", "{mesh}", "-o", "/proc/f.vtu"], "not writable"),
    ("check-missing", ["check", "{tmp}/none.vtu"], "found nothing"),
    ("check-not-a-mesh", ["check", "{textmesh}"], "expected"),
    ("info-not-a-mesh", ["info", "{textmesh}"], "expected"),
    ("check-msh-truncated", ["check", "{cutmsh}"], "truncated or corrupt"),
    ("check-vtu-truncated", ["check", "{cutvtu}"], "found one it cannot (Couldn't read file"),
    ("check-msh-hexahedra", ["check", "{hexmsh}"], "found hexahedron elements"),
    ("check-vtu-faces-file-gone", ["check", "{lonevtu}"], "faces file 'm_faces.vtu' next to 'lone.vtu'"),
    ("export-partitions-to-inp", ["export", "{mesh}", "{tmp}/p.inp", "--partitions", "2"], "OUT.pvtu or OUT.msh"),
    ("export-existing", ["export", "{mesh}", "{exists}"], "--overwrite"),
    ("export-unwritable", ["export", "{mesh}", "/proc/f.inp", "--calculix"], "not writable"),
    ("report-section-outside", ["report", "{mesh}", "-o", "{tmp}/rep", "--section", "0", "0", "1", "1"], "section"),
    ("report-exaggeration-negative", ["report", "{mesh}", "-o", "{tmp}/rep", "--vertical-exaggeration", "-2"], "--vertical-exaggeration"),
    ("mesh-exaggeration-nan", [*MESH, "--vertical-exaggeration", "nan"], "--vertical-exaggeration"),
    ("report-unwritable", ["report", "{mesh}", "-o", "/proc/rep"], "report folder"),
    # Tiled runs (--tiles): refused before any cluster starts.
    ("tiles-smaller-than-coarse-cells", ["mesh", "{dem}", "--tiles", "2", "2", "-o", "{tmp}/t.pvtu"], "whole coarse cells"),
    (
        "tiles-not-pvtu",
        [*MESH, "--lattice", "uniform", "--tiles", "2", "2"],
        "-o OUT.pvtu (each worker writes its piece) and/or -o OUT.msh",
    ),
    ("tiles-two-pvtu", ["mesh", "{dem}", "--tiles", "2", "2", "-o", "{tmp}/a.pvtu", "-o", "{tmp}/b.pvtu"], "and/or -o OUT.msh"),
    ("tiles-msh-and-inp", ["mesh", "{dem}", "--tiles", "2", "2", "-o", "{tmp}/a.msh", "-o", "{tmp}/b.inp"], "and/or -o OUT.msh"),
    ("tiles-smaller-than-the-halo", ["mesh", "{dem}", "--lattice", "uniform", "--tiles", "7", "1", "-o", "{tmp}/t.pvtu"], "tiles along x"),
    ("tiles-zero", ["mesh", "{dem}", "--lattice", "uniform", "--tiles", "1", "0", "-o", "{tmp}/t.pvtu"], "tiles along y"),
    ("tiles-of-points", ["mesh", "{twopoints}", "--lattice", "uniform", "--tiles", "2", "2", "-o", "{tmp}/t.pvtu"], "control points"),
    (
        "tiles-with-faults",
        ["mesh", "{dem}", "--lattice", "uniform", "--tiles", "2", "2", "--faults", "{nofaults}", "-o", "{tmp}/t.pvtu"],
        "--faults",
    ),
    (
        "tiles-without-validation",
        ["mesh", "{dem}", "--lattice", "uniform", "--tiles", "2", "2", "--no-validate", "-o", "{tmp}/t.pvtu"],
        "--no-validate",
    ),
    ("scheduler-without-tiles", [*MESH, "--scheduler", "tcp://127.0.0.1:9"], "--tiles NX NY"),
    ("workers-without-tiles", [*MESH, "--workers", "2"], "--tiles NX NY"),
    (
        "tiles-zero-workers",
        ["mesh", "{dem}", "--lattice", "uniform", "--tiles", "2", "2", "--workers", "0", "-o", "{tmp}/t.pvtu"],
        "--workers",
    ),
    ("keep-partitions-of-a-whole-mesh", ["export", "{mesh}", "{tmp}/k.msh", "--keep-partitions"], "partitioned input"),
    ("keep-partitions-to-inp", ["export", "{mesh}", "{tmp}/k.inp", "--keep-partitions"], "OUT.pvtu or OUT.msh"),
]


def _argv(files, argv):
    out = []
    for a in argv:
        if a.startswith("toml:"):
            a = str(_toml(files["tmp"], files["dem"], a[5:]))
        out.append(a.format(**{k: str(v) for k, v in files.items()}) if "{" in a else a)
    return out


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("argv, needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_refused_with_exit_2_one_line_and_nothing_left(files, capsys, argv, needle):
    argv = _argv(files, argv)
    if argv[0] in ("mesh", "fe"):
        argv.append("--no-report")
    before = _listing(files["tmp"])
    exists = files["exists"].read_text()
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (argv, out, err)
    assert len(lines) == 1 and lines[0].startswith("terramesh: error: expected"), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err and "np.float" not in err and "np.int" not in err
    assert _listing(files["tmp"]) == before, "output left behind"
    assert files["exists"].read_text() == exists


def test_the_catalogue_holds_every_case_of_the_issue():
    # (the issue asks for at least 40 cases, each a test of its own)
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)


@needs_data
def test_grd_without_crs_is_refused(tmp_path, capsys):
    assert main(["mesh", str(ETOPO2_GRD), "-o", str(tmp_path / "g.vtu"), "--no-report"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--src-crs" in lines[0] and list(tmp_path.iterdir()) == []


def test_an_fe_problem_too_big_for_the_memory(files, capsys, monkeypatch):
    import importlib

    fs = importlib.import_module("terramesh.fem.solve")
    monkeypatch.setitem(fs.FE_BYTES_PER_TET, 1, 10**12)
    before = _listing(files["tmp"])
    assert main(["fe", str(files["mesh"]), "-o", str(files["out"]), "--no-report"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "fits in memory" in lines[0] and _listing(files["tmp"]) == before


@pytest.mark.parametrize(
    ("where", "one_thread"), [("mesh_quality", False), ("_census_checks", False), ("_top_on_dem", False), ("_top_on_dem", True)]
)
def test_memory_exhausted_mid_run_is_one_line_and_leaves_nothing(files, capsys, monkeypatch, where, one_thread):
    # A MemoryError the estimates did not foresee (in the validation's quality pass, after the
    # writers have started beside it, or in a boundary check on the validation's second
    # thread, or run in place on one): exit 2, one line, no output, no traceback.
    import importlib

    if one_thread:
        monkeypatch.setenv("TERRAMESH_THREADS", "1")

    V = importlib.import_module("terramesh.check.validate")  # (the module: the package exports its function)

    def exhausted(*a, **k):
        raise MemoryError("Unable to allocate 11.1 GiB for an array with shape (4000, 123837, 3)")

    monkeypatch.setattr(V, where, exhausted)
    before = _listing(files["tmp"])
    assert main(["mesh", str(files["dem"]), "-o", str(files["tmp"] / "x.vtu"), "-o", str(files["tmp"] / "x.inp"), "--no-report"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "memory this run needs, found it exhausted" in lines[0] and "11.1 GiB" in lines[0]
    assert _listing(files["tmp"]) == before


def test_a_full_disk_while_writing_is_one_line_and_leaves_nothing(files, capsys, monkeypatch):
    # The disk filling up under the second output (the first one written, the second one's
    # temporary part-written): a resource limit, not a bug — exit 2, one line, nothing left.
    import errno
    import os

    import terramesh.export.inp as inp
    from terramesh.export import atomic

    def full(mesh, path, overwrite=False, **k):
        with atomic(path, overwrite) as tmp:
            tmp.write_bytes(b"*HEADING\n")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))

    monkeypatch.setattr(inp, "write", full)
    before = _listing(files["tmp"])
    assert main(["mesh", str(files["dem"]), "-o", str(files["tmp"] / "x.vtu"), "-o", str(files["tmp"] / "x.inp"), "--no-report"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "expected room for the outputs, found No space left on device" in lines[0], lines
    assert _listing(files["tmp"]) == before


def test_outputs_too_big_for_the_memory(files, capsys, monkeypatch):
    # The writers' memory is estimated with the lattice's, before it is built, and again before
    # writing (mesh) or converting (export).
    import terramesh.export as ex

    monkeypatch.setitem(ex.WRITE_BYTES_PER_TET, ".inp", 10**12)
    before = _listing(files["tmp"])
    assert main(["mesh", str(files["dem"]), "-o", str(files["tmp"] / "x.inp"), "--no-report"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "fits in memory" in lines[0]
    assert main(["export", str(files["mesh"]), str(files["tmp"] / "x.inp")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "written in the memory available" in lines[0] and "x.inp" in lines[0]
    assert _listing(files["tmp"]) == before


def test_json_mode_says_the_error_in_one_line_too(files, capsys):
    assert main(["mesh", str(files["holes"]), "-o", str(files["out"]), "--json", "--no-report"]) == 2
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1 and "nodata" in err
    if out.strip():
        assert json.loads(out)["error"]
