"""Tiled runs on Dask distributed (issue 16): weak scaling with 1 and 2 workers, and the
study area's 3-arc-second block built in tiles.

Weak scaling: a synthetic DEM of N x ((N - 1) K W + 1) nodes (100 m, UTM 38N) for W = 1, 2
workers, cut in K W x 1 tiles of N x N nodes (``--tiles-per-worker`` K, default 3: a worker's
first tile pays for its fresh memory — on this VM, pages the host must supply, which two
workers at once contend for: with one tile a worker the median ratio was 1.0-1.2x here, with
three its pairs gave 1.2-2.1x — and a real run gives each worker many tiles), meshed on the
uniform lattice (20 layers; ``--lattice graded``: the default lattice) through the CLI on a
LocalCluster of W single-threaded worker processes; throughput = tets / seconds of the tile
pass (and of the whole process), peak RSS of each worker from its tiles' reports; ``--repeat``
pairs of runs (1 and 2 workers, interleaved, the order alternating: the shared machine's slow
phases fall on both, and neither always follows the other; ``--cores-per-worker C`` confines
each run, driver and scheduler included, to C CPUs a worker — weak scaling in its usual sense,
the machine growing with the workers; by default a lone worker's helper threads, the writer
beside its validation, and the driver have the second core to themselves),
the ratio that of the median rates — one pair alone gave 1.24x to 1.90x in one afternoon here,
the 1-worker tile taking 2.5 s or 3.9 s. Each run starts ``--settle`` seconds (default 30) after
the last one's end, outside the clock: this VM hands freed memory back to its host (free page
reporting, from ~2 s after the free, ~0.1-0.2 GB/s: of 3 GB freed, ~1-1.5 GB are still warm
after 8 s, none after 30 s), and a page it must supply again costs ~2 s a GB to touch — a run
straight after a two-worker run found twice the memory a one-worker run leaves still warm, so
back to back the order of the runs, not the workers, set part of the ratio; after 30 s every
run starts from the same state, all of its memory cold (graded, four pairs: 1.66-1.74x; with
8 s, 1.35-1.91x). ``--warm GB`` has a process touch and free that much right before each run
instead (every run starts warm, though the warm memory drains while it runs). The tiles' stages (build,
validate, write) and workers are in the JSON. ``--study-area``
also builds a synthetic DEM of the paper's block at 3" (270 x 140 km at 90 m: 1557 x 3001
pixels) in ``--study-tiles`` tiles with 2 workers and reports it.

    python bench/bench_tiles.py [--n 385] [--repeat 3] [--tiles-per-worker 3] [--settle 30] [--study-area]
                                [--study-tiles 8 4] [--layers 20] [--lattice graded] [--cores-per-worker 1]

Prints a table, writes bench/results/tiles.json (tiles_graded.json for the graded lattice).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_rect_dem  # noqa: E402


def tiled_run(dem: Path, out: Path, tiles: tuple[int, int], workers: int, layers: int, lattice: str = "uniform", cores=None) -> dict:
    """One CLI run: its JSON, the whole process's wall time, the tiles' peak RSS; with ``cores``
    (a set of CPU numbers) the whole run — driver, scheduler, workers — confined to them."""
    lattice_args = ["--lattice", "uniform", "--layers", str(layers)] if lattice == "uniform" else ["--lattice", "graded"]
    cmd = [sys.executable, "-m", "terramesh", "mesh", str(dem), *lattice_args,
           "--tiles", str(tiles[0]), str(tiles[1]), "--workers", str(workers), "-o", str(out), "--no-report", "--json"]  # fmt: skip
    t = time.perf_counter()
    confine = (lambda: os.sched_setaffinity(0, cores)) if cores else None
    run = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=confine)
    wall = time.perf_counter() - t
    if run.returncode != 0:
        raise SystemExit(f"tiled run failed: {run.stderr.strip()[-500:]}")
    r = json.loads(run.stdout)
    rep = json.loads(out.with_suffix(".report.json").read_text())
    r["wall"] = wall
    r["tile_peak_rss"] = [t["peak_rss"] for t in rep["tiles"]]
    r["tile_seconds"] = [t["seconds"] for t in rep["tiles"]]
    r["tile_stages"] = [t["stages"] for t in rep["tiles"]]
    r["tile_workers"] = [t["worker"] for t in rep["tiles"]]
    r["disk_bytes"] = sum(p.stat().st_size for p in out.with_suffix("").iterdir()) + out.stat().st_size
    return r


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=385)
    ap.add_argument("--layers", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3, help="pairs of weak-scaling runs (medians)")
    ap.add_argument("--tiles-per-worker", type=int, default=3)
    ap.add_argument("--settle", type=float, default=30.0, help="seconds idle before each weak-scaling run (outside the clock)")
    ap.add_argument("--warm", type=float, default=0.0, help="GB a process touches and frees right before each run (after --settle)")
    ap.add_argument("--study-area", action="store_true")
    ap.add_argument("--study-tiles", type=int, nargs=2, default=(8, 4))
    ap.add_argument("--lattice", choices=("uniform", "graded"), default="uniform")
    ap.add_argument("--sample", type=int, default=0, help="also an N x N DEM at --sample-spacing (1-arc-second density) in tiles")
    ap.add_argument("--sample-tiles", type=int, nargs=2, default=(4, 4))
    ap.add_argument("--sample-spacing", type=float, default=30.0)
    ap.add_argument(
        "--cores-per-worker",
        type=int,
        default=0,
        help="confine each weak-scaling run to this many CPUs a worker (1 worker: the first C, 2: the first 2C); default: all",
    )
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0))
    if args.cores_per_worker and len(cpus) < 2 * args.cores_per_worker:
        raise SystemExit(
            f"expected at least {2 * args.cores_per_worker} CPUs for --cores-per-worker {args.cores_per_worker}, found {len(cpus)}"
        )
    if args.out is None:
        args.out = str(HERE / "results" / ("tiles.json" if args.lattice == "uniform" else "tiles_graded.json"))
    rows = {"weak": [], "study_area": None, "sample": None}
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        print(f"{'workers':>7} {'DEM':>11} {'M tets':>8} {'tile pass s':>12} {'wall s':>7} {'M tets/s':>9} {'peak GB/worker':>15}")
        k = args.tiles_per_worker
        cols = {w: (args.n - 1) * k * w + 1 for w in (1, 2)}
        dems = {w: write_rect_dem(t / f"d{w}.tif", args.n, cols[w], seed=w) for w in (1, 2)}
        for i in range(args.repeat):
            # (the order alternates: a run after a two-worker run finds twice the memory the
            # last one freed still warm — the host has not taken it back yet — so "1 then 2"
            # every time handed the one-worker runs the warmer machine)
            for w in (1, 2) if i % 2 == 0 else (2, 1):
                os.sync()  # (the last run's pieces written out before the clock starts)
                time.sleep(args.settle)
                if args.warm:  # (pages the host has just supplied, freed: the next run's first ones)
                    n = int(args.warm * 1e9 / 8)
                    subprocess.run([sys.executable, "-c", f"import numpy as np; np.ones({n})"], check=True)
                cores = set(cpus[: w * args.cores_per_worker]) if args.cores_per_worker else None
                r = tiled_run(dems[w], t / f"w{w}.pvtu", (k * w, 1), w, args.layers, args.lattice, cores)
                r.update(workers=w, dem=[args.n, cols[w]], tiles_per_worker=k, rate=r["tets"] / r["seconds"]["tiles"])
                r["cpus"] = sorted(cores) if cores else cpus
                rows["weak"].append(r)
                peak = max(r["tile_peak_rss"]) / 1e9
                size = f"{args.n:>5}x{cols[w]:<5}"
                print(f"{w:>7} {size} {r['tets'] / 1e6:>8.1f} {r['seconds']['tiles']:>12.2f} {r['wall']:>7.1f} "
                      f"{r['rate'] / 1e6:>9.2f} {peak:>15.2f}")  # fmt: skip
                shutil.rmtree(t / f"w{w}")
                for f in (t / f"w{w}.pvtu", t / f"w{w}.report.json"):
                    f.unlink()
        med = {w: statistics.median(r["rate"] for r in rows["weak"] if r["workers"] == w) for w in (1, 2)}
        med_wall = {w: statistics.median(r["tets"] / r["wall"] for r in rows["weak"] if r["workers"] == w) for w in (1, 2)}
        rows["weak_ratio"], rows["weak_ratio_wall"] = med[2] / med[1], med_wall[2] / med_wall[1]
        by = {w: [r["rate"] for r in rows["weak"] if r["workers"] == w] for w in (1, 2)}
        pairs = [b / a for a, b in zip(by[1], by[2], strict=True)]
        rows["weak_ratio_pairs"] = pairs
        print(
            f"throughput with 2 workers (median rates of {args.repeat}): {rows['weak_ratio']:.2f}x (tile pass), "
            f"{rows['weak_ratio_wall']:.2f}x (whole process); pair by pair {', '.join(f'{x:.2f}' for x in pairs)}"
        )
        if args.study_area:
            dem = write_rect_dem(t / "study.tif", 1557, 3001, seed=3, spacing=90.0)
            r = tiled_run(dem, t / "study.pvtu", tuple(args.study_tiles), 2, args.layers, args.lattice)
            r["dem"] = [1557, 3001]
            rows["study_area"] = r
            print(
                f'study area 3" (1557 x 3001 at 90 m) in {args.study_tiles[0]}x{args.study_tiles[1]} tiles on 2 workers: '
                f"{r['tets'] / 1e6:.1f} M tets, {r['nodes'] / 1e6:.1f} M nodes, VALID={r['valid']}, "
                f"tile pass {r['seconds']['tiles']:.1f} s, "
                f"wall {r['wall']:.1f} s, peak {max(r['tile_peak_rss']) / 1e9:.2f} GB a worker, {r['disk_bytes'] / 1e9:.1f} GB written, "
                f"min dihedral {r['min_dihedral_deg']:.1f}°"
            )
        if args.sample:
            n, (sx, sy) = args.sample, args.sample_tiles
            dem = write_rect_dem(t / "sample.tif", n, n, seed=5, spacing=args.sample_spacing)
            r = tiled_run(dem, t / "sample.pvtu", (sx, sy), 2, args.layers, args.lattice)
            r["dem"] = [n, n]
            rows["sample"] = r
            per_worker = r["tets"] / sum(r["tile_seconds"])
            print(
                f"sample {n} x {n} at {args.sample_spacing:g} m in {sx}x{sy} tiles on 2 workers: {r['tets'] / 1e6:.1f} M tets, "
                f"VALID={r['valid']}, tile pass {r['seconds']['tiles']:.1f} s, {per_worker / 1e6:.2f} M tets/s a worker (tiles' own "
                f"seconds), peak {max(r['tile_peak_rss']) / 1e9:.2f} GB a worker, {r['disk_bytes'] / r['tets']:.1f} B/tet written"
            )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1, default=str))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
