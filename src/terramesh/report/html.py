"""The report page: figures, provenance, validation table and FE summary in one ``index.html``
that references only the files it wrote."""

from __future__ import annotations

import html
import json
import logging
import tempfile
from pathlib import Path

import numpy as np

from terramesh.check.validate import validate
from terramesh.errors import InputError
from terramesh.export import atomic_dir
from terramesh.input.crs import crs_label
from terramesh.records import TetMesh
from terramesh.report.figures import (
    figure_block,
    figure_map,
    figure_outcrops,
    figure_quality,
    figure_section,
    figure_stress_map,
    figure_stress_section,
)
from terramesh.report.section import default_section
from terramesh.report.view import plan_view

log = logging.getLogger(__name__)


def report_dir(output: str | Path) -> Path:
    """The report folder of an output file: ``OUT_report`` beside ``OUT.ext``."""
    return Path(str(Path(output).with_suffix("")) + "_report")


def _rows(d: dict) -> str:
    return "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in d.items())


def _minus(fields: dict):
    """(reference name, stress minus it) from the result's cell fields, or None."""
    for k, v in fields.items():
        if k.startswith("stress_minus_"):
            return k[len("stress_minus_") :], np.asarray(v)
    return None


def _report_folder(out_dir: str | Path, overwrite: bool) -> Path:
    """The report folder's path, checked: refused if it holds a report (without
    ``overwrite``) or its parent cannot be written in (the folder itself is written as a
    temporary folder beside it and renamed when complete)."""
    out = Path(out_dir)
    index = out / "index.html"
    if index.exists() and not overwrite:
        raise InputError(f"expected a new report folder, found an existing '{index}'; pass --overwrite to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = Path(tempfile.mkdtemp(prefix=f".{out.name}.probe", dir=out.parent))
        probe.rmdir()
    except OSError as exc:
        raise InputError(f"expected a report folder terramesh can create, found '{out}' refused ({exc.strerror})") from exc
    return out


def make_report(
    mesh: TetMesh,
    out_dir: str | Path,
    *,
    report=None,
    fe_fields: dict | None = None,
    fe_points: dict | None = None,
    fe_summary: dict | None = None,
    section: tuple | None = None,
    title: str = "terramesh",
    overwrite: bool = False,
    exaggeration: float | None = None,
) -> list[Path]:
    """Write the figures and ``index.html`` into ``out_dir``; returns the files written.

    Parameters
    ----------
    mesh : TetMesh
    report : terramesh.check.ValidationReport, optional
        The validation report (its table goes into the page; computed if None).
    fe_fields : dict, optional
        Cell fields of an FE result (``stress``, ``von_mises_stress``: one row per tet;
        ``surface_stress_min``: one per boundary face; as written by terramesh.fem.output)
        to add the stress figures; a ``stress_minus_<ref>`` field puts the stress minus that reference on the section.
    fe_points : dict, optional
        Point fields of the result: ``surface_parallel_stress_min_azimuth`` adds the
        direction ticks to the stress map.
    section : (x0, y0, x1, y1), optional
        The cross-section line in mesh coordinates (m); default east–west through the peak.
    exaggeration : float, optional
        Vertical exaggeration of the 3D block and the sections (default: chosen per figure so
        the block and the section read well; stated on each).
    """
    if exaggeration is not None and not (np.isfinite(exaggeration) and exaggeration > 0):
        raise InputError(f"expected a positive --vertical-exaggeration, found {exaggeration}")
    final = _report_folder(out_dir, overwrite)
    if report is None:
        report = validate(mesh)
    if section is not None:
        if len(section) != 4:
            raise InputError(f"expected a section as x0 y0 x1 y1 (m), found {section!r}")
        a, b = np.array(section[:2], float), np.array(section[2:], float)
        if np.allclose(a, b):
            raise InputError(f"expected a section line of two distinct points, found {section!r}")
    view = plan_view(mesh)
    if section is None:
        a, b = default_section(mesh, view.top)
    with atomic_dir(final, overwrite) as out:
        figs = _figures(mesh, view, out, title, a, b, fe_fields, fe_points, exaggeration, report.stats.get("quality"))
        _page(mesh, report, figs, fe_summary, title, out)
    log.info("report: %s", final / "index.html")
    return [final / p.name for _, p in figs] + [final / "index.html"]


def _figures(mesh, view, out: Path, title, a, b, fe_fields, fe_points, ve=None, quality=None) -> list:
    """The report's figures written into ``out``: (title, path) each."""
    from functools import partial as later

    figs = [
        ("Topography and surface mesh", later(figure_map, mesh, view, out / "map.png", title, (a, b))),
        ("The block", later(figure_block, mesh, view, out / "block.png", title, ve)),
        ("Cross-section", later(figure_section, mesh, out / "section.png", title, a, b, ve)),
        ("Element quality", later(figure_quality, mesh, view, out / "quality.png", title, quality)),
    ]
    if len(np.unique(mesh.materials)) > 1:
        figs.insert(3, ("Layers at the surface", later(figure_outcrops, mesh, view, out / "outcrops.png", title)))
    top = mesh.tag_ids.get("top")
    if fe_fields is not None and top is not None and np.any(mesh.face_tags == top):  # (the surface stress is on the 'top' faces)
        azimuth = (fe_points or {}).get("surface_parallel_stress_min_azimuth")
        figs.append(
            (
                "Surface-parallel stress",
                later(figure_stress_map, mesh, view, out / "stress_map.png", title, fe_fields["surface_stress_min"].ravel(), azimuth),
            )
        )
    if fe_fields is not None:
        figs.append(
            (
                "Stress on the cross-section",
                later(
                    figure_stress_section,
                    mesh,
                    out / "stress_section.png",
                    title,
                    a,
                    b,
                    fe_fields["stress"],
                    fe_fields["von_mises_stress"].ravel(),
                    _minus(fe_fields),
                    ve,
                ),
            )
        )
    paths = draw_all([f for _, f in figs])
    return [(t, p) for (t, _), p in zip(figs, paths, strict=True)]


#: The figures a forked worker draws: set just before the fork, so a worker inherits them
#: (the mesh included) instead of having them pickled.
_PENDING: list = []


def _draw(i: int) -> Path:
    return _PENDING[i]()


def draw_all(figures: list) -> list[Path]:
    """Call each figure function; in two forked processes where the platform forks, the
    machine has two cores and this process runs no other Python thread (the figures are
    independent, and drawing them is most of a small run's time), else one after another.
    Returns their paths, in order.

    Forking while another thread may hold a lock (a test runner's I/O thread, a progress
    bar's monitor) can leave the child waiting on it for ever: such processes draw serially.
    """
    import multiprocessing
    import os
    import threading

    from terramesh.report.figures import _plt

    _plt()  # (imported once, before any fork)
    workers = min(len(figures), os.cpu_count() or 1, 2)
    forkable = "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
    if workers < 2 or not forkable or os.environ.get("TERRAMESH_REPORT_SERIAL"):
        return [f() for f in figures]
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    global _PENDING
    _PENDING = list(figures)
    # (concurrent.futures, not multiprocessing.Pool: a worker that dies or is interrupted
    # raises here instead of leaving the parent waiting for ever)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    try:
        futures = [pool.submit(_draw, i) for i in range(len(figures))]
        return [f.result() for f in futures]
    except BrokenProcessPool:
        log.warning("a report worker died (out of memory?): drawing the figures in this process")
        return [f() for f in figures]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # (no worker still writing into the folder)
        _PENDING = []


def _page(mesh, report, figs, fe_summary, title, out: Path) -> None:
    """``index.html`` in ``out``: provenance, validation, quality per material, FE summary,
    the figures."""
    meta = mesh.meta
    prov = {
        "input": meta.get("source"),
        "input SHA-256": meta.get("source_sha256"),
        "CRS": crs_label(mesh.crs) if mesh.crs is not None else None,
        "terramesh": meta.get("terramesh_version"),
        "nodes": f"{mesh.n_points:,}",
        "tets": f"{mesh.n_tets:,}",
        "lattice": mesh.lattice.kind if mesh.lattice is not None else "unknown (not built by terramesh)",
    }
    if meta.get("faults_source"):
        prov["faults"] = meta["faults_source"]
        prov["faults SHA-256"] = meta.get("faults_sha256")
    checks = report.to_dict()["details"]
    table = "".join(
        f"<tr class='{'ok' if c['passed'] else 'bad'}'><th>{html.escape(k)}</th>"
        f"<td>{'ok' if c['passed'] else 'FAILED'}</td><td>{html.escape(str(c['message']))}</td></tr>"
        for k, c in checks.items()
    )
    body = "".join(f"<h2>{html.escape(t)}</h2><img src='{p.name}' alt='{html.escape(t)}'>" for t, p in figs)
    per = report.stats.get("quality_per_material") or {}
    mat_block = ""
    if per:  # thin layers are where slivers hide: say where, per material
        rows = "".join(
            f"<tr><th>{html.escape(n)}</th><td>{q['tets']:,}</td><td>{q['min_dihedral_deg']:.2f}°</td>"
            f"<td>{q['min_dihedral_p1_deg']:.2f}°</td><td>{q['worst_z_m']:.0f} m</td></tr>"
            for n, q in per.items()
        )
        mat_block = (
            "<h3>Quality per material</h3><table><tr><th>material</th><th>tets</th><th>min dihedral</th>"
            f"<th>1st percentile</th><th>worst tet at z</th></tr>{rows}</table>"
        )
    fe_block = ""
    if fe_summary:
        keep = {k: v for k, v in fe_summary.items() if not isinstance(v, (dict, list))}
        rest = {k: v for k, v in fe_summary.items() if isinstance(v, (dict, list))}
        fe_block = f"<h2>FE summary</h2><table>{_rows(keep)}</table><pre>{html.escape(json.dumps(rest, indent=1, default=str))}</pre>"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)} — terramesh report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}}img{{max-width:100%}}
table{{border-collapse:collapse;font-size:90%}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left}}
tr.bad{{background:#fdd}}tr.ok td:nth-child(2){{color:#070}}pre{{background:#f6f6f6;padding:.5em;overflow:auto}}</style>
</head><body><h1>{html.escape(title)}: {"VALID" if report.valid else "INVALID"} mesh</h1>
<h2>Provenance</h2><table>{_rows(prov)}</table>
<h3>Parameters</h3><pre>{html.escape(json.dumps(meta.get("parameters"), indent=1, default=str))}</pre>
<h2>Validation</h2><table>{table}</table>{mat_block}{fe_block}{body}</body></html>
"""
    (out / "index.html").write_text(page, encoding="utf-8")
