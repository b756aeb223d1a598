"""``terramesh export``: convert a mesh to another format, or write a runnable CalculiX deck."""

from __future__ import annotations

from pathlib import Path

from terramesh.cli.fe import fe_config, read_valid
from terramesh.cli.options import add_common, add_overwrite
from terramesh.errors import InputError


def add_parser(sub) -> None:
    e = sub.add_parser("export", help="convert a mesh to another format, or write a runnable CalculiX deck")
    e.add_argument("mesh")
    e.add_argument("output")
    e.add_argument(
        "--calculix", action="store_true", help="a complete CalculiX/Abaqus .inp: materials, sections, boundary conditions, gravity step"
    )
    e.add_argument("--config", help="TOML with FE keys (materials, boundary) for --calculix")
    add_overwrite(e, "output")
    add_common(e, json=False)
    e.set_defaults(handler=run)


def run(args) -> int:
    from terramesh.export import check_write_memory, read_mesh, write_mesh

    out = Path(args.output)
    if args.calculix:
        from terramesh.fem.calculix import write_deck

        files = write_deck(read_valid(args.mesh), out, fe_config(args), overwrite=args.overwrite)
    else:
        if args.config:
            raise InputError("expected --config only with --calculix, found it without")
        mesh = read_mesh(args.mesh)
        check_write_memory([out], mesh.n_tets)
        files = write_mesh(mesh, out, overwrite=args.overwrite)
    if not args.quiet:
        for f in files:
            print(f"terramesh export: wrote {f}")
    return 0
