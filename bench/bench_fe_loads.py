"""FE loads benchmark (issue 12): what the far-field, tectonic and reference options cost over
gravity alone, what the nodal recovery costs against the solve, and time and memory per tet.

The synthetic DEMs of bench_core.py (100 m, bottom -20 km), graded lattice (the default);
each case in its own process (its peak RSS is its own): P1 gravity (fixed base, rollers), P1
with the walls and bottom 'confined' plus a tectonic stress and the confined reference, P1
with a tectonic strain (wall displacements), and P2 gravity at the smallest size.

    python bench/bench_fe_loads.py [--sizes 129 257] [--p2-size 65] [--large 513]

Prints a table; writes bench/results/fe_loads.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem  # noqa: E402

CHILD = r"""
import json, resource, sys, time
import terramesh as tm
from terramesh.fem import FeConfig, solve
dem, case = sys.argv[1], sys.argv[2]
mesh = tm.build_mesh(tm.MeshConfig(dem=dem, bottom=-20000.0, validate=False)).mesh
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
walls = dict.fromkeys(("bottom", "west", "east", "south", "north"), "confined")
cfg = {
    "gravity": FeConfig(),
    "confined+tectonic+reference": FeConfig(boundary=walls, tectonic_stress={"sxx": -20e6, "syy": -5e6}, reference="confined"),
    "tectonic-strain": FeConfig(tectonic_strain={"exx": -5e-5, "eyy": -5e-5, "exy": -5e-5}, reference="confined"),
    "p2-gravity": FeConfig(degree=2),
}[case]
t = time.perf_counter()
res = solve(mesh, cfg)
wall = time.perf_counter() - t
s = res.summary
print(json.dumps({"tets": mesh.n_tets, "dofs": s["dofs"], "iterations": s["iterations"], "seconds": s["seconds"],
                  "fe_wall": wall, "peak_rss": s["peak_rss_bytes"], "mesh_rss": rss0}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[129, 257])
    ap.add_argument("--p2-size", type=int, default=65)
    ap.add_argument("--large", type=int, nargs="*", default=[], help="sizes run with P1 gravity only (memory at scale), e.g. 513")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        plan = [(n, c) for n in a.sizes for c in ("gravity", "confined+tectonic+reference", "tectonic-strain")]
        plan.append((a.p2_size, "p2-gravity"))
        plan += [(n, "gravity") for n in a.large]
        for n, case in plan:
            dem = tmp / f"dem{n}.tif"
            if not dem.exists():
                write_dem(dem, n)
            p = subprocess.run([sys.executable, "-c", CHILD, str(dem), case], capture_output=True, text=True)
            if p.returncode:
                raise RuntimeError(p.stderr[-2000:])
            r = json.loads(p.stdout.strip().splitlines()[-1])
            r.update(N=n, case=case)
            sec = r["seconds"]
            r["total"] = sum(sec.values())
            r["bytes_per_tet"] = (r["peak_rss"] - r["mesh_rss"]) / r["tets"]
            r["recovery_over_solve"] = sec["postprocess"] / sec["solve"]
            r["recovery_over_fe"] = sec["postprocess"] / (sec["assemble"] + sec["precondition"] + sec["solve"])
            rows.append(r)
            print(
                f"N={n} {case}: {r['tets']:,} tets, {r['dofs']:,} DOFs, {r['iterations']} it; "
                + ", ".join(f"{k} {v:.2f}" for k, v in sec.items())
                + f"; total {r['total']:.2f} s ({r['total'] / r['tets'] * 1e6:.1f} s per M tets); "
                f"peak {r['peak_rss'] / 1e9:.2f} GB, {r['bytes_per_tet']:.0f} B/tet over the mesh; "
                f"recovery / CG {r['recovery_over_solve']:.2f}, / (assembly + AMG + CG) {r['recovery_over_fe']:.2f}",
                flush=True,
            )
    for n in a.sizes:
        g = next(r for r in rows if r["N"] == n and r["case"] == "gravity")  # the first: not a --large repeat
        for case in ("confined+tectonic+reference", "tectonic-strain"):
            r = next(r for r in rows if r["N"] == n and r["case"] == case)
            print(f"N={n} {case} / gravity: time x{r['total'] / g['total']:.2f}, peak x{r['peak_rss'] / g['peak_rss']:.2f}")
    out = HERE / "results" / "fe_loads.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
