"""FE accuracy per DOF (issue 12): P1 on the graded (default) and uniform lattices and on
Gmsh HXT's unstructured mesh of the same block, against Savage's ridge (b/a = 0.5, ν = 0.25).

The block is Savage's plane-strain ridge (a = 1 km) truncated at W = D = 15 a: three DEM rows,
rollers south and north, the half-space far field on the walls and bottom ('confined'). For
h = 200, 100, 50 m each mesh is solved with P1 and the surface-parallel stress at the crest
(the recovered surface tensor at the crest node; the crest is flat, so it is σxx there) is
compared with Savage's value and with the truncated block's limit (P2 on the graded lattice
at 50 m). HXT's size field: h at the top, growing 0.3 m per metre of depth, capped at 4 h
(the graded default's cap).

    python bench/bench_fe_accuracy.py [--spacings 200 100 50]

Prints a table; writes bench/results/fe_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

A, B, NU, RHO, G, E = 1000.0, 500.0, 0.25, 2700.0, 9.81, 50e9
BOUNDARY = {"west": "confined", "east": "confined", "bottom": "confined", "south": "roller", "north": "roller"}


def ridge_dem(path: Path, h: float, half: float = 15.0) -> Path:
    from affine import Affine
    from conftest import write_raster

    from terramesh.fem.analytic import ridge_profile

    n = int(round(2 * half * A / h)) + 1
    x = -half * A + h * np.arange(n)
    Z = np.repeat(ridge_profile(x, A, B)[None, :], 3, axis=0)
    return write_raster(path, Z, Affine(h, 0, 500_000.0 - half * A - h / 2, 0, -h, 4_100_000.0), "EPSG:32638")


def hxt_mesh(res, h: float):
    """HXT's mesh of the block of a terramesh ``Result``, its outer faces tagged by position."""
    from peers import hxt_block

    import terramesh as tm
    from terramesh.check.topology import outer_faces
    from terramesh.records import TAG_IDS, TAGS

    nx, ny = res.surface.grid_shape
    lo, hi = res.mesh.bounds()
    pts, tets, _ = hxt_block(res.surface.points, nx, ny, float(lo[2]), h, 0.3, 4 * h)
    F = outer_faces(tets)
    c = pts[F].mean(axis=1)
    tags = np.full(len(F), TAG_IDS["top"], np.int32)
    eps = 1e-6 * float(np.ptp(pts))
    for name, axis, v in (("west", 0, lo[0]), ("east", 0, hi[0]), ("south", 1, lo[1]), ("north", 1, hi[1]), ("bottom", 2, lo[2])):
        tags[np.abs(c[:, axis] - v) < eps] = TAG_IDS[name]
    ones = np.ones(len(tets), np.int32)
    return tm.TetMesh(pts, tets.astype(np.int32), ones, F.astype(np.int32), tags, dict(TAGS), {1: "rock"}, crs=res.mesh.crs)


def crest_stress(fe) -> float:
    """σxx of the recovered surface tensor at the top node nearest the crest (x = 500 km)."""
    p = fe.mesh.points
    top = fe.surface_nodes
    mid_y = np.median(p[top, 1])
    k = top[np.argmin(np.hypot(p[top, 0] - 500_000.0, p[top, 1] - mid_y))]
    return float(fe.nodal_stress[k, 0, 0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacings", type=float, nargs="+", default=[200.0, 100.0, 50.0])
    args = ap.parse_args()

    import terramesh as tm
    from terramesh.fem import FeConfig, solve
    from terramesh.fem.analytic import savage_ridge

    exact = float(savage_ridge(np.array([0j]), a=A, b=B, nu=NU, rho_g=RHO * G)[2][0])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)

        def build(h, lattice):
            dem = ridge_dem(tmp / f"r{h:g}.tif", h)
            cfg = tm.MeshConfig(dem=str(dem), bottom=-15 * A, lattice=lattice, output=(str(tmp / "m.vtu"),), overwrite=True)
            return tm.build_mesh(cfg)

        def run(mesh, degree=1):
            t = time.perf_counter()
            fe = solve(mesh, FeConfig(degree=degree, density=RHO, gravity=G, young=E, poisson=NU, boundary=BOUNDARY))
            return fe, time.perf_counter() - t

        fe2, _ = run(build(min(args.spacings), "graded").mesh, 2)
        limit = crest_stress(fe2)
        print(f"limit (P2, graded, h = {min(args.spacings):g} m): {limit / exact - 1:+.2%} of Savage's crest value")
        for h in args.spacings:
            graded = build(h, "graded")
            meshes = {"graded": graded.mesh, "uniform": build(h, "uniform").mesh, "hxt": hxt_mesh(graded, h)}
            for name, mesh in meshes.items():
                fe, secs = run(mesh)
                s = crest_stress(fe)
                rows.append(
                    {
                        "mesh": name,
                        "h_m": h,
                        "tets": int(mesh.n_tets),
                        "dofs": int(fe.summary["dofs"]),
                        "crest_error_vs_exact": s / exact - 1,
                        "crest_error_vs_limit": s / limit - 1,
                        "solve_s": secs,
                    }
                )
    print(f"{'mesh':8s} {'h m':>6s} {'tets':>9s} {'DOFs':>9s} {'vs exact':>9s} {'vs limit':>9s} {'solve s':>8s}")
    for r in rows:
        print(
            f"{r['mesh']:8s} {r['h_m']:6.0f} {r['tets']:9,d} {r['dofs']:9,d} {100 * r['crest_error_vs_exact']:+8.2f}% "
            f"{100 * r['crest_error_vs_limit']:+8.2f}% {r['solve_s']:8.1f}"
        )
    for name in ("graded", "uniform", "hxt"):
        rs = [r for r in rows if r["mesh"] == name]
        if len(rs) > 1:
            d = np.log([r["dofs"] for r in rs])
            e = np.log([abs(r["crest_error_vs_limit"]) for r in rs])
            slope = -np.polyfit(d, e, 1)[0]
            hs = np.log([r["h_m"] for r in rs])
            rate = np.polyfit(hs, e, 1)[0]
            print(f"{name}: crest error vs limit ∝ h^{rate:.2f} ∝ DOFs^-{slope:.2f}")
    out = HERE / "results" / "fe_accuracy.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"savage_crest_Pa": exact, "limit_Pa": limit, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
