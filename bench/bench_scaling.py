"""Time and memory against tets, 129² ... 2049², through the CLI (issue 16's scaling exponents).

For each N (bench/synthetic.py DEMs, 100 m): one fresh ``terramesh mesh DEM -o OUT.vtu
--no-report --json`` process on the graded default (``--lattice uniform --layers 20`` with
``--uniform``); its wall time, its peak RSS (``os.wait4``) and its stage times. The exponents
are those of time and memory against tets between successive sizes (``log(t2 / t1) /
log(n2 / n1)``) and, over the whole range, the least-squares slope of log time and log peak
on log tets; the issue's target: at most 1.05 over the whole range, and 2049² within this
machine's 24 GB.

    python bench/bench_scaling.py [--sizes 129 257 513 1025 2049] [--uniform]

Prints a table, writes bench/results/scaling.json.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_cli import cli  # noqa: E402
from synthetic import write_dem  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[129, 257, 513, 1025, 2049])
    ap.add_argument("--uniform", action="store_true", help="the uniform lattice, 20 layers, instead of the graded default")
    ap.add_argument("--out", default=str(HERE / "results" / "scaling.json"))
    args = ap.parse_args(argv)
    extra = ["--lattice", "uniform", "--layers", "20"] if args.uniform else []
    rows = []
    print(
        f"{'N':>5} {'tets':>12} {'wall s':>8} {'peak GB':>8} {'B/tet':>6} {'volume s':>9} {'validate s':>11} {'write s':>8} "
        f"{'exp t':>6} {'exp m':>6}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            dem = write_dem(Path(tmp) / f"syn{n}.tif", n)
            r = cli(dem, Path(tmp) / "out.vtu", extra)
            row = {"N": n, **r}
            if rows:
                p = rows[-1]
                k = math.log(r["tets"] / p["tets"])
                row["exponent_time"] = math.log(r["wall"] / p["wall"]) / k
                row["exponent_memory"] = math.log(r["peak_rss"] / p["peak_rss"]) / k
            rows.append(row)
            s = r["seconds"]
            et, em = row.get("exponent_time"), row.get("exponent_memory")
            print(
                f"{n:>5} {r['tets']:>12,} {r['wall']:>8.2f} {r['peak_rss'] / 1e9:>8.2f} {r['bytes_per_tet']:>6.0f} "
                f"{s.get('volume', 0):>9.2f} {s.get('validate', 0):>11.2f} {s.get('write', 0):>8.2f} "
                f"{'' if et is None else f'{et:.2f}':>6} {'' if em is None else f'{em:.2f}':>6}"
            )
            for f in Path(tmp).glob("out*"):
                f.unlink()
    # The whole range as one exponent too (least squares of log time and log peak on log tets,
    # the form "HXT is ~ tets^1.1" takes), beside the successive sizes' above.
    if len(rows) >= 2:
        x = [math.log(r["tets"]) for r in rows]
        fit = {k: statistics.linear_regression(x, [math.log(r[k]) for r in rows]).slope for k in ("wall", "peak_rss")}
        print(f"whole range {rows[0]['N']}² .. {rows[-1]['N']}²: time ~ tets^{fit['wall']:.2f}, memory ~ tets^{fit['peak_rss']:.2f}")
        rows.append({"fit_exponent_time": fit["wall"], "fit_exponent_memory": fit["peak_rss"]})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1, default=str))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
