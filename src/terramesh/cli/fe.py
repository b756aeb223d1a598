"""``terramesh fe``: gravity (topographic) loading on a mesh — displacement and stress."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from terramesh.cli.mesh import check_new_report
from terramesh.cli.options import add_common, add_no_report, add_overwrite, check_exaggeration
from terramesh.errors import InputError

#: FE flags that override the TOML's ``[fe]`` values (terramesh.fem.config).
FE_KEYS = ("degree", "density", "young", "poisson", "gravity", "tol", "depths", "reference", "tectonic_strain", "tectonic_stress")


def add_parser(sub) -> None:
    f = sub.add_parser("fe", help="solve gravity (topographic) loading on a mesh: displacement, stress")
    f.add_argument("mesh")
    f.add_argument("-o", "--output", help="result .vtu (default: MESH.fe.vtu beside the mesh) and its .fe.json summary")
    f.add_argument("--config", help="TOML with FE keys (top level or an [fe] table)")
    f.add_argument("--degree", type=int, choices=(1, 2), help="P1 (default) or P2 tets")
    f.add_argument("--density", type=float, help="density of every material, kg/m³ (default 2700)")
    f.add_argument("--young", type=float, help="Young's modulus, Pa (default 50e9)")
    f.add_argument("--poisson", type=float, help="Poisson's ratio (default 0.25)")
    f.add_argument("--gravity", type=float, help="m/s² (default 9.81)")
    f.add_argument("--tol", type=float, help="CG relative residual (default 1e-8)")
    f.add_argument("--depths", type=float, nargs="+", help="depths below the surface at the centre to report σzz, m")
    f.add_argument(
        "--boundary",
        action="append",
        metavar="TAG=KIND",
        help="condition on a tag: fixed, roller, free or confined (the far-field state as tractions; "
        "tables of displacements / tractions in the TOML's [fe.boundary]); repeatable",
    )
    f.add_argument("--confined", action="store_true", help="walls and bottom 'confined': a block in the half-space's far field")
    f.add_argument("--reference", choices=("none", "lithostatic", "confined"), help="reference state the output subtracts")
    f.add_argument(
        "--tectonic-strain",
        nargs="+",
        metavar="KEY=VALUE",
        help="uniform horizontal strain applied as wall displacements, e.g. exx=-1e-4 eyy=0 exy=0 (shortening negative)",
    )
    f.add_argument(
        "--tectonic-stress",
        nargs="+",
        metavar="KEY=VALUE",
        help="uniform horizontal stress on confined walls, Pa, e.g. sxx=-20e6 (compression negative)",
    )
    add_overwrite(f)
    add_no_report(f)
    add_common(f)
    f.set_defaults(handler=run)


class FeProgress:
    """Stage lines on stderr, and the CG residual updated in place on a terminal."""

    def __init__(self, quiet: bool):
        self.quiet, self.tty = quiet, sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, stage, info):
        if self.quiet:
            return
        t = time.perf_counter() - self.t0
        if stage == "iteration":
            if self.tty:
                print(
                    f"\rterramesh fe: CG iteration {info['iteration']}, residual {info['residual']:.2e}",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
            return
        if self.tty and stage != "assemble":
            print(file=sys.stderr)
        extra = ", ".join(f"{k} {v:,}" for k, v in info.items())
        print(f"terramesh fe: {stage}{' (' + extra + ')' if extra else ''} at {t:.1f} s", file=sys.stderr, flush=True)

    def close(self):
        if not self.quiet and self.tty:
            print(file=sys.stderr)


def read_valid(path):
    """A mesh read from ``path``, refused if any tet is inverted (the solver would be wrong)."""
    from terramesh.check.geometry import signed_volumes
    from terramesh.export import read_mesh

    mesh = read_mesh(path)
    bad = int((signed_volumes(mesh.points, mesh.tets) <= 0).sum())
    if bad:
        raise InputError(f"expected a mesh with positive tets (run terramesh check), found {bad} inverted in '{path}'")
    return mesh


def _pairs(items, flag: str) -> dict:
    """KEY=VALUE words as {key: float}."""
    out = {}
    for item in items:
        k, sep, v = item.partition("=")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            sep = ""
        if not sep:
            raise InputError(f"expected {flag} KEY=VALUE numbers, found {item!r}")
    return out


def fe_config(args):
    from terramesh.fem import load_fe_config

    over = {k: getattr(args, k, None) for k in FE_KEYS}
    for key in ("tectonic_strain", "tectonic_stress"):
        if over.get(key) is not None:
            over[key] = _pairs(over[key], "--" + key.replace("_", "-"))
    cfg = load_fe_config(args.config, over)
    boundary = dict(cfg.boundary)
    if getattr(args, "confined", False):
        boundary.update(dict.fromkeys(("bottom", "west", "east", "south", "north"), "confined"))
    for item in getattr(args, "boundary", None) or []:
        tag, sep, kind = item.partition("=")
        if not sep or not tag:
            raise InputError(f"expected --boundary TAG=KIND, found {item!r}")
        boundary[tag.strip()] = kind.strip()
    if boundary != cfg.boundary:
        from dataclasses import replace

        cfg = replace(cfg, boundary=boundary)
    return cfg


def _print_summary(s: dict, files) -> None:
    print(
        f"terramesh fe: {s['n_points']:,} nodes, {s['n_tets']:,} tets, P{s['degree']}, {s['dofs']:,} DOFs; "
        f"{s['iterations']} CG iterations, relative residual {s['relative_residual']:.2e}"
    )
    surface = (
        f"surface-parallel stress {s['surface_stress_min_Pa'] / 1e6:.2f} .. {s['surface_stress_max_Pa'] / 1e6:.2f} MPa"
        if s.get("surface_stress_min_Pa") is not None
        else "no surface-parallel stress (no faces tagged 'top')"
    )
    print(f"  max settlement {s['max_settlement_m']:.4f} m; {surface}")
    for p in s["sigma_zz_probes"]:
        print(
            f"  σzz at {p['depth_m']:.0f} m depth: {p['sigma_zz_Pa'] / 1e6:.2f} MPa (lithostatic {p['lithostatic_Pa'] / 1e6:.2f} MPa); "
            f"σxx {p['sigma_xx_Pa'] / 1e6:.2f}, σyy {p['sigma_yy_Pa'] / 1e6:.2f} MPa"
        )
    if (b := s.get("basal_balance")) and (b["of_weight"] or 0.0) > 1e-9:
        print(
            f"  balance    the far field's net force ({b['of_weight']:.1e} of the weight) and moment taken by a basal traction "
            f"linear over the bottom (at most {b['max_traction_Pa'] / 1e6:.3g} MPa), not by the pins"
        )
    print(
        "  time (s)   " + ", ".join(f"{k} {v:.2f}" for k, v in s["seconds"].items()) + f"; peak memory {s['peak_rss_bytes'] / 1e9:.2f} GB"
    )
    for f in files:
        print(f"  wrote      {f}")


def run(args) -> int:
    from terramesh.fem import solve
    from terramesh.fem.output import check_outputs, fields, write_result
    from terramesh.report import report_dir

    cfg = fe_config(args)
    src = Path(args.mesh)
    out = Path(args.output) if args.output else src.with_name(src.stem + ".fe.vtu")
    # Fail on unwritable outputs before minutes of solving.
    check_outputs(out, overwrite=args.overwrite)
    rdir = report_dir(out)
    check_new_report(rdir, args, args.overwrite)
    mesh = read_valid(src)
    from terramesh.fem.solve import check_depths

    check_depths(mesh, cfg.depths)
    check_exaggeration(args)
    prog = FeProgress(args.quiet or args.json)
    try:
        res = solve(mesh, cfg, progress=prog)
    finally:
        prog.close()
    from terramesh.export import transaction

    with transaction():  # (the result and its report together, or nothing: as `mesh` does)
        files = write_result(res, out, overwrite=args.overwrite)
        if not args.no_report:
            from terramesh.report import make_report

            point, cell, face = fields(res)
            files += make_report(
                mesh,
                rdir,
                fe_fields={**cell, **face},
                fe_points=point,
                fe_summary=res.summary,
                title=out.stem,
                overwrite=True,
                exaggeration=args.vertical_exaggeration,
            )[-1:]
    s = dict(res.summary, files=[str(f) for f in files])
    if args.json:
        print(json.dumps(s, indent=1))
    elif not args.quiet:
        _print_summary(s, files)
    return 0
