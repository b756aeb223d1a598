"""The command line, in process: success paths, JSON, and every bad input -> exit 2, no output."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from affine import Affine
from conftest import ETOPO2_GRD, needs_data, write_raster

from terramesh.cli.main import main


def run(capsys, *argv):
    """``terramesh *argv`` in process: (exit code, stdout, stderr). Commands that draw a report
    (mesh, fe, demo) get ``--no-report``: the report has its own tests (test_report.py)."""
    argv = [str(a) for a in argv]
    if argv and argv[0] in ("mesh", "fe", "demo") and "--no-report" not in argv:
        argv.append("--no-report")
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_mesh_check_info(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    out = tmp_path / "b.vtu"
    code, so, se = run(
        capsys, "mesh", path, "-o", out, "-o", tmp_path / "b.msh", "--depth", 2000, "--lattice", "uniform", "--layers", 5, "-q"
    )
    assert code == 0, se
    assert out.exists() and (tmp_path / "b.msh").exists() and (tmp_path / "b.report.json").exists()
    rep = json.loads((tmp_path / "b.report.json").read_text())
    assert rep["valid"] and rep["checks"]["volume_identity"]
    code, so, _ = run(capsys, "check", out, "--json")
    d = json.loads(so)
    assert code == 0 and d["valid"] is True and d["tets"] == 3 * 5 * 2 * 12 * 8 and d["nodes"] == 13 * 9 * 6
    assert d["min_dihedral_deg"] > 0 and all(d["checks"].values())
    code, so, _ = run(capsys, "info", out)
    assert code == 0 and "CRS EPSG:32638; lattice uniform" in so and "top (1): 192" in so
    code, so, _ = run(capsys, "info", tmp_path / "b.msh", "--json")
    info = json.loads(so)
    assert code == 0 and set(info["tags"]) == {"top", "bottom", "west", "east", "south", "north"}
    assert "UTM zone 38N" in info["crs_wkt"] and info["source_sha256"] and info["volume_m3"] > 0
    code, so, _ = run(capsys, "mesh", path, "-o", tmp_path / "c.vtu", "--json", "--lattice", "uniform", "--layers", 3)
    assert code == 0 and json.loads(so)["valid"] is True


def test_summary_is_printed(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    code, so, _ = run(capsys, "mesh", path, "-o", tmp_path / "b.vtu", "--lattice", "uniform", "--layers", 4, "--first-layer", 100)
    assert code == 0
    for word in ("nodes", "tets", "min dihedral", "time (s)", "wrote"):
        assert word in so


def test_config_toml_and_unknown_keys(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'dem = "{path}"\nlattice = "uniform"\nlayer_depths = [100.0, 300.0, 700.0]\ndepth = 1500.0\ndiagonal = "shorter"\n')
    code, so, se = run(capsys, "mesh", "--config", cfg, "-o", tmp_path / "t.vtu", "--json")
    assert code == 0, se
    from terramesh import read_mesh

    m = read_mesh(tmp_path / "t.vtu")
    assert m.lattice.kind == "uniform" and m.lattice.info["layers"] == 4 and m.meta["parameters"]["diagonal"] == "shorter"
    bad = tmp_path / "bad.toml"
    bad.write_text(f'dem = "{path}"\nlayerz = 3\n')
    code, _, se = run(capsys, "mesh", "--config", bad, "-o", tmp_path / "u.vtu")
    assert code == 2 and "layerz" in se and not (tmp_path / "u.vtu").exists()


@needs_data
def test_grd_without_crs_is_accepted_with_src_crs(tmp_path, capsys):
    code, _, se = run(
        capsys,
        "mesh",
        ETOPO2_GRD,
        "--src-crs",
        "EPSG:4326",
        "--bbox",
        46,
        37.8,
        46.6,
        38.2,
        "--spacing",
        2500,
        "-o",
        tmp_path / "g.vtu",
        "-q",
    )
    assert code == 0, se


def test_check_fails_on_an_invalid_mesh(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    out = tmp_path / "b.vtu"
    assert run(capsys, "mesh", path, "-o", out, "--lattice", "uniform", "--layers", 3, "-q")[0] == 0
    import terramesh as tm

    m = tm.read_mesh(out)
    T = m.tets.copy()
    T[5] = T[5][[0, 2, 1, 3]]
    tm.write_mesh(dataclasses.replace(m, tets=T), tmp_path / "bad.vtu")
    code, so, _ = run(capsys, "check", tmp_path / "bad.vtu", "--json")
    d = json.loads(so)
    assert code == 1 and d["valid"] is False and d["checks"]["positive_volumes"] is False
    code, so, _ = run(capsys, "check", tmp_path / "bad.vtu")
    assert code == 1 and "FAILED" in so
    junk = tmp_path / "junk.vtu"
    junk.write_text("nope")
    assert run(capsys, "check", junk)[0] == 2


@pytest.mark.slow
def test_demo_writes_vtu_msh_and_report_and_prints_the_readme_summary(tmp_path, capsys):
    code = main(["demo", "-o", str(tmp_path / "demo")])  # with its report, as `make demo` runs it
    so, se = capsys.readouterr()
    assert code == 0, se
    assert (tmp_path / "demo" / "jacksboro_report" / "index.html").is_file()
    # The summary README.md shows is the one the demo prints (every line but the times / files).
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    shown = readme.split("prints a summary like:\n\n```\n", 1)[1].split("```", 1)[0].strip().splitlines()
    assert len(shown) >= 6
    for line in shown:
        assert line in so.splitlines(), line
    for name in ("jacksboro.vtu", "jacksboro.msh", "jacksboro.report.json"):
        assert (tmp_path / "demo" / name).stat().st_size > 1000
    assert str((tmp_path / "demo").resolve()) in so
    rep = json.loads((tmp_path / "demo" / "jacksboro.report.json").read_text())
    assert rep["valid"] is True
    # A second run refuses to overwrite unless asked.
    code, _, se = run(capsys, "demo", "-o", tmp_path / "demo")
    assert code == 2 and "--overwrite" in se
    assert run(capsys, "demo", "-o", tmp_path / "demo", "--overwrite", "-q")[0] == 0


def test_usage_errors(capsys):
    assert run(capsys, "frobnicate")[0] == 2
    assert run(capsys)[0] == 2


def test_no_validate_and_zlib_vtu(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    out = tmp_path / "z.vtu"
    code, so, se = run(
        capsys, "mesh", path, "-o", out, "--lattice", "uniform", "--layers", 3, "--no-validate", "--vtu-compression", "zlib", "--json"
    )
    d = json.loads(so)
    assert code == 0 and d["valid"] is None and not (tmp_path / "z.report.json").exists()
    assert b'compressor="vtkZLibDataCompressor"' in out.read_bytes()[:2000]
    assert run(capsys, "check", out)[0] == 0


def test_default_lattice_is_graded_and_uniform_options_need_uniform(tmp_path, capsys, utm_tif):
    path, *_ = utm_tif
    out = tmp_path / "d.vtu"
    code, so, se = run(capsys, "mesh", path, "-o", out, "--depth", 3000)
    assert code == 0, se
    assert "of the uniform lattice" in so  # the summary compares with the uniform lattice
    from terramesh import read_mesh

    assert read_mesh(out).lattice.kind == "graded"
    out2 = tmp_path / "e.vtu"
    code, so, se = run(capsys, "mesh", path, "-o", out2, "--layers", 5)
    assert code == 2 and "expected --lattice uniform with layers" in se and se.count("\n") == 1
    assert not out2.exists()


def test_unwritable_output_folders_exit_2_before_any_work(tmp_path, utm_tif, capsys):
    # A folder that exists but cannot be written (here /proc, whatever the user): the check
    # creates a temp file there before any work, so the first output of two is not left behind.
    from terramesh.cli.main import main

    path, *_ = utm_tif
    first = tmp_path / "a.vtu"
    assert main(["mesh", str(path), "--depth", "1000", "-o", str(first), "-o", "/proc/b.msh", "-q", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and not first.exists()
    assert main(["mesh", str(path), "--depth", "1000", "-o", str(first), "-q", "--no-report"]) == 0
    assert main(["fe", str(first), "-o", "/proc/f.vtu", "-q", "--no-report"]) == 2
    assert main(["export", str(first), "/proc/f.inp", "--calculix", "-q"]) == 2
    assert main(["report", str(first), "-o", "/proc/rep", "-q"]) == 2
    assert all(line.startswith("terramesh: error: expected") for line in capsys.readouterr().err.strip().splitlines())


def test_outputs_written_beside_the_validation_appear_together_or_not_at_all(tmp_path, capsys, utm_tif, monkeypatch):
    # The writers run on a thread while the mesh is validated. A mesh refused after its
    # validation (--min-dihedral), a writer that fails on its second file and a validation that
    # fails midway each leave the output folder empty — no file, no temporary — and say it in
    # one line; a run that passes writes every file once.
    import terramesh.pipeline as pipeline
    from terramesh.errors import InputError, MeshingError

    path, *_ = utm_tif
    out = tmp_path / "o"
    out.mkdir()
    outs = ["-o", out / "m.vtu", "-o", out / "m.msh", "-o", out / "m.inp"]
    code, _, err = run(capsys, "mesh", path, *outs, "--depth", 2000, "--min-dihedral", 70)
    assert code == 2 and "--min-dihedral" in err and list(out.iterdir()) == []
    real = pipeline.write_mesh

    def second_fails(mesh, o, **kw):
        if Path(o).suffix == ".msh":
            raise InputError(f"expected room to write '{o}', found the disk full")
        return real(mesh, o, **kw)

    monkeypatch.setattr(pipeline, "write_mesh", second_fails)
    code, _, err = run(capsys, "mesh", path, *outs, "--depth", 2000)
    assert code != 0 and err.strip().startswith("terramesh: error: expected room") and list(out.iterdir()) == []
    monkeypatch.setattr(pipeline, "write_mesh", real)

    def broken(*a, **kw):
        raise MeshingError("expected a census, found none")

    monkeypatch.setattr(pipeline, "validate", broken)
    code, _, err = run(capsys, "mesh", path, *outs, "--depth", 2000)
    assert code != 0 and "expected a census" in err and list(out.iterdir()) == []
    monkeypatch.undo()
    code, _, err = run(capsys, "mesh", path, *outs, "--depth", 2000, "--json")
    names = sorted(p.name for p in out.iterdir())
    assert code == 0 and names == ["m.inp", "m.msh", "m.report.json", "m.vtu", "m_faces.vtu"], (names, err)


def test_an_interrupt_while_a_file_is_being_written_leaves_nothing(tmp_path, capsys, utm_tif, monkeypatch):
    # Ctrl-C (here SIGALRM's handler raising KeyboardInterrupt) 0.2 s into a writer that takes
    # 0.6 s a file, while the main thread validates or waits for it: the run waits for the file
    # under way, starts no other, and leaves the folder empty, temporaries included. (A join cut
    # short this way left Thread.is_alive() False while the writer ran on: a temporary was left.)
    import signal
    import time

    import terramesh.pipeline as pipeline
    from terramesh.export import atomic

    def slow(mesh, o, overwrite=False, **kw):
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        with atomic(o, overwrite) as tmp:
            tmp.write_bytes(b"part")
            time.sleep(0.6)
        return [Path(o)]

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    monkeypatch.setattr(pipeline, "write_mesh", slow)
    out = tmp_path / "o"
    out.mkdir()
    try:
        code, _, err = run(capsys, "mesh", utm_tif[0], "-o", out / "m.vtu", "-o", out / "m.msh", "--depth", 2000)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert code == 130 and "no partial output was left" in err and list(out.iterdir()) == []


def test_a_reader_that_stops_early_gets_no_traceback(tmp_path, capsys, utm_tif):
    # `terramesh check M | head -1`: the reader goes away; what is left of the report cannot
    # be written — exit 141 (SIGPIPE's), no traceback, nothing on stderr.
    import os
    import subprocess
    import sys

    path, *_ = utm_tif
    out = tmp_path / "b.vtu"
    assert run(capsys, "mesh", path, "-o", out, "--depth", 2000, "-q")[0] == 0
    for extra in ([], ["--json"]):  # (the report's text, and its JSON, larger than the stream's buffer)
        r, w = os.pipe()
        os.close(r)  # (the reader gone before the first byte)
        p = subprocess.run([sys.executable, "-m", "terramesh", "check", str(out), *extra], stdout=w, stderr=subprocess.PIPE, timeout=120)
        os.close(w)
        assert p.returncode == 141 and p.stderr.decode() == "", p.stderr.decode()


def test_sigterm_leaves_nothing_behind(tmp_path):
    # SIGTERM (a scheduler's kill) ends a run like Ctrl-C: exit 130, one line, no output and
    # no temporary left, whatever stage it lands in.
    import signal
    import subprocess
    import sys
    import time

    n = 400
    X, Y = np.meshgrid(np.arange(n) * 100.0, np.arange(n) * 100.0)
    dem = write_raster(
        tmp_path / "big.tif",
        (1000 + 300 * np.sin(X / 5e3) * np.cos(Y / 7e3)).astype(np.float32),
        Affine(100, 0, 500_000, 0, -100, 4_240_000),
        "EPSG:32638",
    )
    out = tmp_path / "o"
    out.mkdir()
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "terramesh",
            "mesh",
            str(dem),
            "-o",
            str(out / "m.vtu"),
            "-o",
            str(out / "m.msh"),
            "-o",
            str(out / "m.inp"),
            "-q",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    # (the whole run, with its report, takes 5-6 s here: at 2 s it is writing its files)
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "terramesh: interrupted; no partial output was left", err
    assert list(out.iterdir()) == []


def test_a_cliff_is_meshed_and_its_slivers_said_with_the_slope(tmp_path, capsys):
    # Steeper than 60° the default lattice cannot promise 5°: the run meshes, and the summary
    # says where the worst tet is, how steep the ground is there, and which options help.

    from terramesh.cli.main import main

    z = np.full((20, 30), 500.0, np.float32)
    z[:, 15:] = 2500.0
    dem = write_raster(tmp_path / "cliff.tif", z, Affine(100, 0, 500_000, 0, -100, 4_200_000), "EPSG:32638")
    assert main(["mesh", str(dem), "-o", str(tmp_path / "c.vtu"), "--no-report"]) == 0
    out = capsys.readouterr().out
    assert "below 5°" in out and "° steep" in out and "--surface-layers" in out
