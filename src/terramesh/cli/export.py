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
    e.add_argument(
        "--ogs", action="store_true", help="OpenGeoSys: OUT.vtu of tets with MaterialIDs, and OUT_<tag>.vtu per tag with bulk ids"
    )
    e.add_argument(
        "--pylith", action="store_true", help="with OUT.msh: also OUT.pylith.cfg, PyLith 3's reader and every group of the mesh by name"
    )
    e.add_argument("--partitions", type=int, metavar="N", help="N METIS parts: an OUT.pvtu's pieces, or an OUT.msh's partitioned entities")
    e.add_argument(
        "--keep-partitions",
        action="store_true",
        help="write the input's own parts (a .pvtu's pieces, e.g. a tiled run's tiles, or a partitioned .msh's) to OUT.pvtu / OUT.msh",
    )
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
        if args.ogs:
            return _ogs(args, out)
        if args.pylith and out.suffix.lower() != ".msh":
            raise InputError(f"expected an OUT.msh with --pylith (PyLith reads gmsh through PETSc), found '{out.name}'")
        cfg = out.with_suffix(".pylith.cfg")
        if args.pylith and cfg.exists() and not args.overwrite:
            raise InputError(f"expected a new output file, found an existing '{cfg}'; pass --overwrite to replace it")
        from terramesh.export import PARTITIONED, check_partitions, read_partitions

        parts = None
        if args.keep_partitions:
            if args.partitions is not None or out.suffix.lower() not in PARTITIONED:
                found = "--partitions too" if args.partitions is not None else out.name
                raise InputError(f"expected --keep-partitions alone with an OUT.pvtu or OUT.msh, found {found}")
            mesh, parts = read_partitions(args.mesh)
            if parts is None:
                raise InputError(
                    f"expected a partitioned input (.pvtu or partitioned .msh) with --keep-partitions, found '{args.mesh}' whole"
                )
        else:
            check_partitions([out], args.partitions)
            mesh = read_mesh(args.mesh)
        check_write_memory([out], mesh.n_tets)
        from terramesh.export import atomic, transaction

        with transaction():  # (the mesh and its .cfg together, or neither)
            split = parts if parts is not None else args.partitions
            files = write_mesh(mesh, out, overwrite=args.overwrite, **({"partitions": split} if split is not None else {}))
            if args.pylith:
                from terramesh.export.msh import pylith_cfg

                with atomic(cfg, args.overwrite) as tmp:
                    tmp.write_text(pylith_cfg(mesh, out), encoding="utf-8")
                files.append(cfg)
    if not args.quiet:
        for f in files:
            print(f"terramesh export: wrote {f}")
    return 0


def _ogs(args, out: Path) -> int:
    """``export MESH OUT.vtu --ogs``: the OGS bulk and boundary meshes, checked first."""
    from terramesh.export import MESHIO_BYTES_PER_TET, check_writable, check_write_memory, ogs, read_mesh, transaction

    if out.suffix.lower() != ".vtu":
        raise InputError(f"expected an OUT.vtu with --ogs (OpenGeoSys reads VTK unstructured grids), found '{out.name}'")
    if args.pylith:
        raise InputError("expected one of --ogs or --pylith, found both")
    mesh = read_mesh(args.mesh)
    files = ogs.outputs(mesh, out)
    for f in files:
        check_writable(f, args.overwrite, companions=False)  # (meshio's .vtu files: no _faces.vtu)
    check_write_memory(files, mesh.n_tets, per_tet=MESHIO_BYTES_PER_TET)  # (written with meshio)
    with transaction():
        files = ogs.write(mesh, out, overwrite=args.overwrite)
    if not args.quiet:
        for f in files:
            print(f"terramesh export: wrote {f}")
    return 0
