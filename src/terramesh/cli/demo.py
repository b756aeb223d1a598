"""``terramesh demo``: mesh matplotlib's real Jacksboro fault DEM (no data needed)."""

from __future__ import annotations

from pathlib import Path

from terramesh.cli.mesh import run_and_report
from terramesh.cli.options import add_common, add_no_report, add_overwrite


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="mesh matplotlib's real Jacksboro fault DEM (no data needed)")
    d.add_argument("-o", "--output-dir", default="terramesh-demo", help="folder for the outputs (default ./terramesh-demo)")
    add_overwrite(d, "the demo's previous outputs")
    add_no_report(d)
    add_common(d)
    d.set_defaults(handler=run)


def run(args) -> int:
    from terramesh.demo import demo_config

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = demo_config(out, overwrite=args.overwrite)
    code = run_and_report(cfg, args, report_path=out / "jacksboro.report.json")
    if not args.quiet and not args.json:
        print(
            f"terramesh demo: outputs in {out.resolve()} — open jacksboro.vtu and jacksboro_faces.vtu in ParaView, jacksboro.msh in gmsh"
            + ("" if args.no_report else ", jacksboro_report/index.html in a browser")
        )
    return code
