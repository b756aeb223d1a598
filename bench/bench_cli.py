"""End to end through the CLI process vs Gmsh HXT in the same run (issue 16's ratios).

For each N (bench/synthetic.py DEMs, 100 m, bottom at -20 km): the wall time of a fresh
``terramesh mesh DEM -o OUT.vtu --no-report --json`` process — Python's start, the imports,
reading, meshing, every validation check and the writing included — for the graded default and
for ``--lattice uniform --layers 20``; and HXT on the same block (bench/_run_one.py, its own
process, in-process timing as bench_core.py). Ratio = terramesh's tets/s over HXT's.

    python bench/bench_cli.py [--sizes 257 513] [--repeat 5]

Prints a table, writes bench/results/cli.json (each terramesh figure the median of --repeat runs;
validation's share of the wall time and of the stages' sum; validation's cost, the time it adds
to the run — the wall time less that of as many ``--no-validate`` runs, over the wall time: the
files are written while the mesh is validated; the process's peak RSS per tet, the largest of
the runs and their median, from ``os.wait4``). Five runs a case by default: with three, the
validation's cost — a difference of two medians — moved by 20 points between runs here. Also
its cost from the fastest run of each kind (``best``): this project's VMs have slow phases
that add 1-3 s to a 513² run at random (the host supplying fresh pages: DAMON's pageout and
free-page reporting in the guest), and two medians of five can pick a slow validated run and
a quick bare one; the fastest of each is the code's own cost (the noise only ever adds).
``--warm GB`` has a process touch and free that much right before each run (outside the clock,
as bench_tiles.py's): every run then starts with that much memory the host has just supplied
(it takes freed memory back from ~2 s after the free), whatever the runs before it left.
Before each run the last run's files are removed and the page cache written out
(``os.sync``), outside the timing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_core import one  # noqa: E402
from synthetic import write_dem  # noqa: E402

LATTICES = {"graded": [], "uniform": ["--lattice", "uniform", "--layers", "20"]}


def cli(dem: Path, out: Path, extra: list[str], warm: float = 0.0) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "terramesh",
        "mesh",
        str(dem),
        "--bottom",
        "-20000",
        "-o",
        str(out),
        "--no-report",
        "--json",
        "--overwrite",
        *extra,
    ]
    # The last run's files removed and every dirty page written out before the clock starts:
    # replacing a 1 GB file costs the rename ~0.3 s of the kernel's freeing its blocks, and
    # the page cache's writeback of earlier runs would slow this one (neither is meshing;
    # HXT writes nothing).
    for f in out.parent.glob(out.stem + "*"):
        f.unlink()
    os.sync()
    if warm:  # (pages the host has just supplied, freed: this run's first ones; see --warm)
        subprocess.run([sys.executable, "-c", f"import numpy as np; np.ones({int(warm * 1e9 / 8)})"], check=True)
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as so:
        proc = subprocess.Popen(cmd, stdout=so, stderr=subprocess.DEVNULL, text=True)
        _, status, usage = os.wait4(proc.pid, 0)  # (this child's own peak RSS, KiB on Linux)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            raise SystemExit(f"terramesh failed ({proc.returncode}): {' '.join(cmd)}")
        so.seek(0)
        r = json.loads(so.read())
    peak = usage.ru_maxrss * 1024
    return {
        "wall": wall,
        "tets": r["tets"],
        "valid": r["valid"],
        "seconds": r["seconds"],
        "peak_rss": peak,
        "bytes_per_tet": peak / r["tets"],
    }


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[257, 513])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(HERE / "results" / "cli.json"))
    ap.add_argument("--warm", type=float, default=0.0, help="GB a process touches and frees right before each run")
    args = ap.parse_args(argv)
    rows = []
    print(
        f"{'N':>5} {'tool':<20} {'tets':>11} {'wall s':>8} {'M tets/s':>9} {'validate/wall':>14} "
        f"{'val. cost':>10} {'best':>6} {'B/tet max/median':>17} {'x HXT':>7}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            dem = write_dem(Path(tmp) / f"syn{n}.tif", n)
            hxt = one("hxt", dem)
            rate_hxt = hxt["tets_per_s"]
            print(f"{n:>5} {'gmsh-hxt':<20} {hxt['tets']:>11,} {hxt['seconds']['total']:>8.2f} {rate_hxt / 1e6:>9.3f}")
            for name, extra in LATTICES.items():
                runs, bare = [], []
                for _ in range(args.repeat):  # (interleaved: the machine's slow phases fall on both)
                    runs.append(cli(dem, Path(tmp) / f"{name}{n}.vtu", extra, args.warm))
                    bare.append(cli(dem, Path(tmp) / f"{name}{n}.vtu", [*extra, "--no-validate"], args.warm))
                wall = statistics.median(r["wall"] for r in runs)
                # validation's cost: the time it adds to the run (it overlaps the writing)
                cost = (wall - statistics.median(r["wall"] for r in bare)) / wall
                fastest = min(r["wall"] for r in runs)
                cost_best = (fastest - min(r["wall"] for r in bare)) / fastest
                share = statistics.median(r["seconds"]["validate"] / sum(r["seconds"].values()) for r in runs)
                of_wall = statistics.median(r["seconds"]["validate"] / r["wall"] for r in runs)
                bpt = max(r["bytes_per_tet"] for r in runs)
                bpt_median = statistics.median(r["bytes_per_tet"] for r in runs)
                r = dict(runs[0], N=n, lattice=name, wall=wall, walls=[x["wall"] for x in runs], validate_share=share)
                r.update(validate_share_of_wall=of_wall, validate_cost=cost, validate_cost_best=cost_best, bytes_per_tet=bpt)
                r.update(walls_no_validate=[x["wall"] for x in bare], stages=[x["seconds"] for x in runs])
                r.update(stages_no_validate=[x["seconds"] for x in bare])
                r.update(bytes_per_tet_median=bpt_median, bytes_per_tet_runs=[x["bytes_per_tet"] for x in runs])
                r["ratio"] = r["tets"] / wall / rate_hxt
                rows.append(r)
                tool, rate = "terramesh CLI " + name, r["tets"] / wall / 1e6
                print(
                    f"{n:>5} {tool:<20} {r['tets']:>11,} {wall:>8.2f} {rate:>9.2f} {of_wall:>14.1%} {cost:>10.1%} {cost_best:>6.1%} "
                    f"{bpt:>11.1f}/{bpt_median:<5.1f} {r['ratio']:>7.1f}"
                )
            rows.append(dict(hxt, N=n))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1, default=str))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
