"""``terramesh report``: figures and an HTML page of a mesh (and of an FE result)."""

from __future__ import annotations

import json
from pathlib import Path

from terramesh.cli.options import add_common, add_exaggeration, add_overwrite
from terramesh.errors import InputError


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="figures and an HTML page of a mesh (and of an FE result)")
    r.add_argument("mesh", help="a mesh file, or an FE result .vtu from terramesh fe")
    r.add_argument("-o", "--output-dir", help="folder (default: MESH_report beside the mesh)")
    r.add_argument(
        "--section",
        type=float,
        nargs=4,
        metavar=("X0", "Y0", "X1", "Y1"),
        help="cross-section line in mesh coordinates, m (default: east-west through the highest point)",
    )
    add_exaggeration(r)
    add_overwrite(r, "report")
    add_common(r, json=False)
    r.set_defaults(handler=run)


def _fe_result(src: Path):
    """(cell fields, point fields, summary) of an FE result .vtu, or Nones for a plain mesh."""
    from terramesh.export.vtu import read_face_fields, read_fields
    from terramesh.fem.output import default_summary_path

    if src.suffix.lower() != ".vtu":
        return None, None, None
    try:
        points, cells = read_fields(src)
        cells = {**cells, **read_face_fields(src)}
    except InputError:
        return None, None, None
    if not {"stress", "von_mises_stress", "surface_stress_min"} <= set(cells):
        return None, None, None
    js = default_summary_path(src)
    return cells, points, (json.loads(js.read_text()) if js.is_file() else None)


def run(args) -> int:
    from terramesh.export import read_mesh
    from terramesh.report import make_report, report_dir

    src = Path(args.mesh)
    mesh = read_mesh(src)
    fe_fields, fe_points, fe_summary = _fe_result(src)
    out = Path(args.output_dir) if args.output_dir else report_dir(src)
    files = make_report(
        mesh,
        out,
        fe_fields=fe_fields,
        fe_points=fe_points,
        fe_summary=fe_summary,
        section=args.section,
        title=src.stem,
        overwrite=args.overwrite,
        exaggeration=args.vertical_exaggeration,
    )
    if not args.quiet:
        for f in files:
            print(f"terramesh report: wrote {f}")
    return 0
