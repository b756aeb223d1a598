"""``terramesh mesh``: a DEM (or control points) into a validated, tagged tetrahedral block."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from terramesh.cli.options import add_common, add_config_flags, add_no_report, check_exaggeration, config_overrides
from terramesh.errors import InputError

EXIT_OK, EXIT_INVALID = 0, 1


def add_parser(sub) -> None:
    m = sub.add_parser("mesh", help="mesh a DEM (or control points) into a tetrahedral block")
    m.add_argument("--config", help="TOML file with any of these options (flags override it)")
    add_config_flags(m)
    add_no_report(m)
    add_common(m)
    m.set_defaults(handler=run)


class Progress:
    """A stage progress bar on stderr (tqdm; silent when quiet or not a terminal)."""

    def __init__(self, stages, quiet: bool):
        from tqdm import tqdm

        tqdm.monitor_interval = 0  # (no monitor thread: the report forks its figure workers)
        self.bar = tqdm(
            total=len(stages),
            desc="terramesh",
            unit="stage",
            disable=True if quiet else None,
            file=sys.stderr,
            leave=False,
            bar_format="{desc}: {n_fmt}/{total_fmt} stages |{bar}| {elapsed}",
        )
        self.started = False

    def __call__(self, stage):
        if self.started:
            self.bar.update(1)
        self.started = True
        self.bar.set_description(f"terramesh [{stage}]")

    def close(self):
        self.bar.close()


def check_new_report(rdir: Path | None, args, overwrite: bool) -> None:
    """Refuse, before any work, to replace an existing report folder without ``--overwrite``."""
    if rdir is not None and not args.no_report and (rdir / "index.html").exists() and not overwrite:
        raise InputError(f"expected a new report folder, found an existing '{rdir}'; pass --overwrite or --no-report")


def run_and_report(cfg, args, source=None, report_path: Path | None = None) -> int:
    """Run the pipeline on ``cfg``, write the validation JSON and the figures, print the summary."""
    from terramesh.cli.summary import report_lines, run_summary
    from terramesh.export import atomic, transaction
    from terramesh.pipeline import STAGES, run
    from terramesh.report import report_dir

    check_exaggeration(args)
    t0 = time.perf_counter()
    prog = Progress(STAGES, args.quiet)
    rdir = report_dir(cfg.output[0]) if cfg.output else None
    # The mesh files, the validation JSON and the report folder appear together or not at all.
    with transaction():
        try:
            if report_path is not None and report_path.exists() and not cfg.overwrite:
                raise InputError(f"expected a new output file, found an existing '{report_path}'; pass --overwrite to replace it")
            check_new_report(rdir, args, cfg.overwrite)
            res = run(cfg, progress=prog, source=source)
        finally:
            prog.close()
        if res.report is not None:
            rp = report_path or Path(str(Path(cfg.output[0]).with_suffix("")) + ".report.json")
            with atomic(rp, overwrite=True) as tmp:
                tmp.write_text(json.dumps(res.report.to_dict(), indent=1, default=str), encoding="utf-8")
            res = res.with_files(rp)
        if not args.no_report:
            from dataclasses import replace

            from terramesh.report import make_report

            t = time.perf_counter()
            if not (args.quiet or args.json):
                print("terramesh: drawing the report ...", file=sys.stderr, flush=True)
            files = make_report(
                res.mesh, rdir, report=res.report, title=Path(cfg.output[0]).stem, overwrite=True, exaggeration=args.vertical_exaggeration
            )
            res = replace(res, seconds={**res.seconds, "report": time.perf_counter() - t}).with_files(files[-1])
    total = time.perf_counter() - t0
    if args.json:
        out = {
            "valid": None if res.report is None else res.report.valid,
            "nodes": res.mesh.n_points,
            "tets": res.mesh.n_tets,
            "files": [str(f) for f in res.files],
            "seconds": {k: round(v, 4) for k, v in res.seconds.items()},
            "total_seconds": round(total, 4),
            "crs": res.grid.crs.to_string(),
        }
        if res.report is not None:
            d = res.report.to_dict()
            out["min_dihedral_deg"] = d["min_dihedral_deg"]
            out["checks"] = d["checks"]
        print(json.dumps(out, indent=1))
    elif not args.quiet:
        print(run_summary(res, total))
        if res.report is not None and not res.report.valid:
            print("\n".join(report_lines(res.report)))
    return EXIT_OK if res.report is None or res.report.valid else EXIT_INVALID


def run_tiled_and_report(cfg, args) -> int:
    """A tiled run (``--tiles``): the tiles on Dask, the distributed checks, the summary (the
    report's figures need the whole mesh: not drawn)."""
    from terramesh.export import atomic
    from terramesh.tiles import run_tiled

    t0 = time.perf_counter()
    prog = Progress(("range", "tiles", "check"), args.quiet)
    try:
        res = run_tiled(cfg, progress=prog)
    finally:
        prog.close()
    out = Path(cfg.output[0])
    rp = Path(str(out.with_suffix("")) + ".report.json")
    doc = {"valid": res.valid, "checks": res.checks, "tiles": res.tiles, "nodes": res.nodes, "tets": res.tets,
           "min_dihedral_deg": res.min_dihedral_deg, "fraction_below_deg": res.below, "workers": res.workers}  # fmt: skip
    with atomic(rp, overwrite=True) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, default=str), encoding="utf-8")
    total = time.perf_counter() - t0
    if args.json:
        doc.update(
            files=[str(f) for f in [*res.files, rp]],
            seconds={k: round(v, 4) for k, v in res.seconds.items()},
            total_seconds=round(total, 4),
        )
        doc.pop("tiles")
        print(json.dumps(doc, indent=1, default=str))
    elif not args.quiet:
        verdict = "VALID" if res.valid else "INVALID"
        worst = res.below.get("5", 0.0)
        lines = [
            f"terramesh: {verdict} — {res.tets:,} tets, {res.nodes:,} nodes in {len(res.tiles)} tiles "
            f"on {res.workers} workers, {total:.1f} s",
            f"  min dihedral {res.min_dihedral_deg:.1f}°" + (f"; {worst:.2%} of tets below 5°: distrust them" if worst else ""),
            *(f"  {'ok  ' if c['passed'] else 'FAIL'} {name}: {c['message']}" for name, c in res.checks.items()),
            *(
                f"  wrote {f} (+ {len(res.tiles)} pieces and the faces in {f.with_suffix('')}/)"
                if f.suffix.lower() == ".pvtu"
                else f"  wrote {f} ({len(res.tiles)} partitions, one a tile, gathered from the pieces)"
                for f in res.files
                if f.suffix.lower() in (".pvtu", ".msh")
            ),
            f"  wrote {rp}",
            "  report: not drawn for a tiled run (its figures need the whole mesh: terramesh report OUT.pvtu)",
        ]
        print("\n".join(lines))
    return EXIT_OK if res.valid else EXIT_INVALID


def run(args) -> int:
    from terramesh.config import load_config

    cfg = load_config(args.config, config_overrides(args))
    if cfg.tiles:
        return run_tiled_and_report(cfg, args)
    if cfg.scheduler is not None or cfg.workers is not None:
        raise InputError(f"expected --tiles NX NY with {'--scheduler' if cfg.scheduler is not None else '--workers'}, found it without")
    return run_and_report(cfg, args)
