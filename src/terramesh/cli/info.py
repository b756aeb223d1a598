"""``terramesh info``: counts, bounds, volume, tag names and CRS of a mesh file."""

from __future__ import annotations

import json

from terramesh.cli.options import add_common


def add_parser(sub) -> None:
    i = sub.add_parser("info", help="counts, bounds, volume, tag names and CRS of a mesh file")
    i.add_argument("mesh")
    add_common(i)
    i.set_defaults(handler=run)


def run(args) -> int:
    from terramesh.check.info import mesh_info, partition_line
    from terramesh.export import read_partitions

    info = mesh_info(*read_partitions(args.mesh))
    if args.json:
        print(json.dumps(info, indent=1, default=str))
    elif not args.quiet:
        print(f"{args.mesh}: {info['nodes']:,} nodes, {info['tets']:,} tets, {info['boundary_faces']:,} boundary faces")
        print(f"  bounds  {info['bounds']['min']} .. {info['bounds']['max']} m")
        print(f"  volume  {info['volume_m3']:.6e} m³; CRS {info['crs']}; lattice {info['lattice']}")
        print("  tags    " + ", ".join(f"{k} ({v['id']}): {v['faces']}" for k, v in info["tags"].items()))
        print("  materials " + ", ".join(f"{k} ({v['id']}): {v['tets']}" for k, v in info["materials"].items()))
        for line in partition_line(info["partitions"]):
            print(line)
    return 0
