"""Core benchmark (issue 2): terramesh end to end vs Gmsh HXT on the same blocks, same run.

Synthetic DEMs N x N (N = 129, 257, 513), 100 m spacing, relief 1000-3500 m, 20 layers,
bottom at -20 km. terramesh: read GeoTIFF -> grid -> surface -> shell -> lattice ->
validate (every check + quality) -> write .vtu. HXT: the same block (top at 100 m, size
growing 0.1 m per m of depth, capped at 2.5 km), 2 threads. Each case runs in its own
process so peak RSS is its own. Prints a table and writes bench/results/core.json.

    python bench/bench_core.py [--sizes 129 257 513] [--hxt-max 513] [--repeat 1]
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


def one(kind: str, dem: Path, out: Path | None = None) -> dict:
    cmd = [sys.executable, str(HERE / "_run_one.py"), kind, str(dem)] + ([str(out)] if out else [])
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[129, 257, 513])
    ap.add_argument("--hxt-max", type=int, default=513, help="largest N to run HXT on")
    ap.add_argument("--repeat", type=int, default=1, help="terramesh repeats (best time kept)")
    ap.add_argument("--out", default=str(HERE / "results" / "core.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            dem = write_dem(Path(tmp) / f"syn{n}.tif", n)
            runs = [one("terramesh", dem, Path(tmp) / f"syn{n}.vtu") for _ in range(args.repeat)]
            tm = min(runs, key=lambda r: r["seconds"]["total"])
            hxt = one("hxt", dem) if n <= args.hxt_max else None
            rows.append({"N": n, "terramesh": tm, "hxt": hxt})
            (Path(tmp) / f"syn{n}.vtu").unlink(missing_ok=True)
            _print_row(rows[-1])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"\nwrote {args.out}")


def _print_row(r):
    t, h = r["terramesh"], r["hxt"]
    if r["N"] == 129 or not hasattr(_print_row, "done"):
        _print_row.done = True
        print(
            f"{'N':>5} {'tool':<10} {'tets':>11} {'total s':>8} {'Mtets/s':>8} {'B/tet':>6} {'vtu MB/s':>9} "
            f"{'min dih':>8} {'p1 dih':>7} {'<10°':>6} {'ratio':>7}"
        )
    ratio = t["tets_per_s"] / h["tets_per_s"] if h else float("nan")
    print(
        f"{r['N']:>5} {'terramesh':<10} {t['tets']:>11,} {t['seconds']['total']:>8.2f} {t['tets_per_s'] / 1e6:>8.2f} "
        f"{t['bytes_per_tet']:>6.0f} {t['write_MB_per_s']:>9.0f} {t['quality']['min_dihedral_deg']:>8.2f} "
        f"{t['quality']['min_dihedral_p1_deg']:>7.2f} {100 * t['fraction_below_10deg']:>5.1f}% {ratio:>6.1f}x"
    )
    print(f"{'':>5} {'  stages':<10} " + ", ".join(f"{k} {v:.2f}" for k, v in t["seconds"].items()))
    if h:
        print(
            f"{'':>5} {'gmsh-hxt':<10} {h['tets']:>11,} {h['seconds']['total']:>8.2f} {h['tets_per_s'] / 1e6:>8.2f} "
            f"{h['bytes_per_tet']:>6.0f} {'':>9} {h['quality']['min_dihedral_deg']:>8.2f} "
            f"{h['quality']['min_dihedral_p1_deg']:>7.2f} {100 * h['fraction_below_10deg']:>5.1f}%"
        )


if __name__ == "__main__":
    main()
