"""FE benchmark (issue 4): assembly and solve time, peak memory and CG iterations against
DOF count, terramesh (scikit-fem + pyamg) and CalculiX on the same deck, in one run.

Meshes: the synthetic DEMs of bench_core.py (100 m, bottom -20 km), graded lattice (the
default), sizes chosen for ~1e5 .. 1e6+ tets. Each case runs in its own process (peak RSS
is that case's). CalculiX (``ccx``, its default direct solver SPOOLES for *STATIC) runs the
deck of ``terramesh export --calculix`` where it finishes within ``--ccx-timeout``.

    python bench/bench_fe.py [--sizes 65 129 257 385] [--ccx-max 129] [--ccx-timeout 1200]

Prints a table; writes bench/results/fe.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem  # noqa: E402

CHILD = r"""
import json, resource, sys, time
import numpy as np
import terramesh as tm
from terramesh.fem import FeConfig, solve
from terramesh.fem.calculix import write_deck
dem, deck = sys.argv[1], sys.argv[2]
mesh = tm.build_mesh(tm.MeshConfig(dem=dem, bottom=-20000.0, validate=False)).mesh
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
t = time.perf_counter()
res = solve(mesh, FeConfig())
wall = time.perf_counter() - t
if deck != "-":
    write_deck(mesh, deck, FeConfig(), overwrite=True)
s = res.summary
probe = s["sigma_zz_probes"][1]
print(json.dumps({"tets": mesh.n_tets, "nodes": mesh.n_points, "dofs": s["dofs"], "iterations": s["iterations"],
                  "residual": s["relative_residual"], "seconds": s["seconds"], "fe_wall": wall,
                  "peak_rss": s["peak_rss_bytes"], "mesh_rss": rss0,
                  "szz_mid_ratio": probe["sigma_zz_Pa"] / probe["lithostatic_Pa"],
                  "szz_tets": res.stress[:, 2, 2].tolist() if deck != "-" and mesh.n_tets < 400000 else None}))
"""


def run_ccx(deck: Path, timeout: float):
    """Run CalculiX on ``deck``: wall time, peak RSS (GNU time, if present) or the failure."""
    env = dict(os.environ, OMP_NUM_THREADS="2")
    t = time.perf_counter()
    gnu_time = Path("/usr/bin/time").exists()
    cmd = (["/usr/bin/time", "-f", "%M"] if gnu_time else []) + ["ccx", "-i", deck.stem]
    try:
        p = subprocess.run(cmd, cwd=deck.parent, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"ccx_seconds": None, "ccx_note": f"timeout after {timeout:.0f} s"}
    wall = time.perf_counter() - t
    rss = None
    if gnu_time:
        try:
            rss = int(p.stderr.strip().splitlines()[-1]) * 1024
        except (ValueError, IndexError):
            pass
    ok = p.returncode == 0 and "Job finished" in p.stdout
    return {"ccx_seconds": wall if ok else None, "ccx_peak_rss": rss, "ccx_note": "" if ok else p.stdout[-300:]}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[65, 129, 257, 385])
    ap.add_argument("--ccx-max", type=int, default=129, help="largest N to run CalculiX on")
    ap.add_argument("--ccx-timeout", type=float, default=1200.0)
    ap.add_argument("--out", default=str(HERE / "results" / "fe.json"))
    args = ap.parse_args(argv)
    have_ccx = shutil.which("ccx") is not None
    rows = []
    print(
        f"{'N':>4} {'tets':>10} {'DOFs':>10} {'assemble s':>10} {'AMG s':>7} {'CG s':>7} {'iters':>5} "
        f"{'fe total s':>10} {'peak GB':>8} {'σzz/lith':>8} {'ccx s':>8} {'ccx GB':>7} {'ccx/tm':>7} {'Δσzz':>8}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            dem = write_dem(Path(tmp) / f"syn{n}.tif", n)
            deck = Path(tmp) / f"deck{n}.inp"
            use_ccx = have_ccx and n <= args.ccx_max
            p = subprocess.run([sys.executable, "-c", CHILD, str(dem), str(deck) if use_ccx else "-"], capture_output=True, text=True)
            if p.returncode != 0:
                print(f"N = {n}: failed: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else p.returncode}")
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            r["N"] = n
            fe_total = sum(r["seconds"].values())
            r["fe_total"] = fe_total
            if use_ccx:
                r.update(run_ccx(deck, args.ccx_timeout))
                if r.get("ccx_seconds"):
                    import numpy as np

                    from terramesh.fem.calculix import read_dat

                    _, s = read_dat(deck.with_suffix(".dat"), r["nodes"], r["tets"])
                    if r["szz_tets"] is not None:
                        ours = np.array(r["szz_tets"])
                        r["ccx_szz_max_rel_diff"] = float(np.abs(s[:, 2, 2] - ours).max() / np.abs(ours).max())
            r.pop("szz_tets", None)
            rows.append(r)
            cs = r.get("ccx_seconds")
            ccx_s = f"{cs:.2f}" if cs else (r.get("ccx_note", "")[:8] or "—")
            ccx_gb = f"{r['ccx_peak_rss'] / 1e9:.2f}" if r.get("ccx_peak_rss") else "—"
            ratio = f"{cs / fe_total:.1f}" if cs else "—"
            diff = r.get("ccx_szz_max_rel_diff")
            diff_s = f"{diff:.1e}" if diff is not None else "—"
            print(
                f"{n:>4} {r['tets']:>10,} {r['dofs']:>10,} {r['seconds']['assemble']:>10.2f} "
                f"{r['seconds']['precondition']:>7.2f} {r['seconds']['solve']:>7.2f} {r['iterations']:>5} "
                f"{fe_total:>10.2f} {r['peak_rss'] / 1e9:>8.2f} {r['szz_mid_ratio']:>8.4f} "
                f"{ccx_s:>8} {ccx_gb:>7} {ratio:>7} {diff_s:>8}",
                flush=True,
            )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
