"""Quality benchmark (issue 3): uniform lattice vs graded lattice vs Gmsh HXT, same block, one run.

Same synthetic DEMs and block as bench_core.py. Prints the quality table (min, 1st
percentile and median of the min dihedral angle; radius ratio; fraction below 10°), tet
counts and tets/s; writes bench/results/graded.json.

    python bench/bench_graded.py [--sizes 513] [--no-hxt]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_core import one  # noqa: E402
from synthetic import write_dem  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[513])
    ap.add_argument("--no-hxt", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "graded.json"))
    args = ap.parse_args(argv)
    rows = []
    print(
        f"{'N':>5} {'tool':<18} {'tets':>11} {'total s':>8} {'Mtets/s':>8} {'min dih':>8} {'p1':>6} {'median':>7} "
        f"{'rr min':>7} {'rr med':>7} {'<10°':>7} {'valid':>6}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            dem = write_dem(Path(tmp) / f"syn{n}.tif", n)
            for kind in ("terramesh", "graded") + (() if args.no_hxt else ("hxt",)):
                r = one(kind, dem, Path(tmp) / f"{kind}{n}.vtu" if kind != "hxt" else None)
                r["N"] = n
                rows.append(r)
                q = r["quality"]
                print(
                    f"{n:>5} {r['tool']:<18} {r['tets']:>11,} {r['seconds']['total']:>8.2f} {r['tets_per_s'] / 1e6:>8.2f} "
                    f"{q['min_dihedral_deg']:>8.2f} {q['min_dihedral_p1_deg']:>6.2f} {q['min_dihedral_median_deg']:>7.2f} "
                    f"{q['radius_ratio_min']:>7.3f} {q['radius_ratio_median']:>7.3f} {100 * r['fraction_below_10deg']:>6.2f}% "
                    f"{str(r.get('valid', r.get('nonpositive') == 0)):>6}"
                )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
