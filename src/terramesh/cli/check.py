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
    from terramesh.check.info import partition_info, partition_line
    from terramesh.cli.summary import report_lines, sliver_lines
    from terramesh.export import read_partitions

    # (a partitioned file is read whole: its parts are checked to be one mesh as they are
    # assembled, and the union is validated like any mesh)
    mesh, parts = read_partitions(args.mesh)
    report = validate(mesh)
    parts_info = partition_info(parts)
    if args.json:
        print(json.dumps({**report.to_dict(), **({"partitions": parts_info} if parts_info else {})}, indent=1, default=str))
    elif not args.quiet:
        print(f"terramesh check {args.mesh}: {'VALID' if report.valid else 'INVALID'} ({mesh.n_points:,} nodes, {mesh.n_tets:,} tets)")
        print("\n".join(report_lines(report) + sliver_lines(report) + partition_line(parts_info)))
    return EXIT_OK if report.valid else EXIT_INVALID
