"""Report benchmark (issue 14): how long the automatic report takes, against the mesh itself.

Runs the CLI as a user does (one process per run, report on) on a tiny DEM (9 x 13 at 100 m),
the demo, and synthetic DEMs (bench/synthetic.py) of about 1.4 M and 5.3 M tets, and reads
the per-stage times from ``--json``. Prints the table (report seconds, mesh seconds without
the report, their ratio) and writes bench/results/report.json.

    python bench/bench_report.py [--sizes 257 380] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem, write_geotiff  # noqa: E402


def _run(argv: list[str], cwd: Path) -> dict:
    out = subprocess.run([sys.executable, "-m", "terramesh", *argv, "--json", "--overwrite"], cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(out.stderr)
    return json.loads(out.stdout)


def main(argv=None):
    from affine import Affine

    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[257, 380])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (the fastest counts: the machine is shared)")
    ap.add_argument("--out", default=str(HERE / "results" / "report.json"))
    args = ap.parse_args(argv)
    rows = []
    print(f"{'case':<14} {'tets':>11} {'report s':>9} {'mesh s':>8} {'report/mesh':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        x, y = np.arange(13) * 100.0, np.arange(9)[:, None] * 100.0
        tiny = write_geotiff(t / "tiny.tif", 1000 + 2e-3 * x + 5e-7 * y**2 + 0 * x, Affine(100, 0, 5e5, 0, -100, 4.2e6))
        cases = [("tiny 9x13", ["mesh", str(tiny), "-o", str(t / "tiny.vtu")]), ("demo", ["demo", "-o", str(t / "demo")])]
        for n in args.sizes:
            dem = write_dem(t / f"syn{n}.tif", n)
            cases.append((f"synthetic {n}", ["mesh", str(dem), "-o", str(t / f"syn{n}.vtu")]))
        for name, argv_ in cases:
            runs = [_run(argv_, t) for _ in range(args.repeat)]
            best = min(runs, key=lambda r: r["seconds"]["report"])
            report = best["seconds"]["report"]
            mesh = sum(v for k, v in best["seconds"].items() if k != "report")
            rows.append({"case": name, "tets": best["tets"], "report_s": report, "mesh_s": mesh, "ratio": report / mesh})
            print(f"{name:<14} {best['tets']:>11,} {report:>9.2f} {mesh:>8.2f} {report / mesh:>12.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
