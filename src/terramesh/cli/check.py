"""``terramesh check``: validate a mesh file (exit 0 valid, 1 invalid)."""

from __future__ import annotations

import json

from terramesh.cli.options import add_common

EXIT_OK, EXIT_INVALID = 0, 1


def add_parser(sub) -> None:
    c = sub.add_parser("check", help="validate a mesh file: exit 0 valid, 1 invalid")
    c.add_argument("mesh")
    add_common(c)
    c.set_defaults(handler=run)


def run(args) -> int:
    from terramesh.check import validate
    from terramesh.cli.summary import report_lines, sliver_lines
    from terramesh.export import read_mesh

    mesh = read_mesh(args.mesh)
    report = validate(mesh)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1, default=str))
    elif not args.quiet:
        print(f"terramesh check {args.mesh}: {'VALID' if report.valid else 'INVALID'} ({mesh.n_points:,} nodes, {mesh.n_tets:,} tets)")
        print("\n".join(report_lines(report) + sliver_lines(report)))
    return EXIT_OK if report.valid else EXIT_INVALID
