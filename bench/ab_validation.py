"""Validation's cost, two versions of terramesh in one sitting (A/B through the CLI process).

    git worktree add /tmp/base <commit>        # (its compiled kernels: copy or build them there)
    python bench/ab_validation.py --base-src /tmp/base/src [--lattice uniform] [--n 513] [--repeat 8]

Runs ``terramesh mesh DEM --bottom -20000 -o OUT.vtu --no-report --json`` (bench/synthetic.py's
N x N DEM; ``--lattice uniform --layers 20`` or the graded default) with and without
``--no-validate``, for the base (``PYTHONPATH=BASE_SRC``) and for this checkout, the four kinds of
run rotated through every round so that the VM's slow phases fall on all of them. Prints, per
version, the median wall of the validated and of the bare runs, the validate stage, validation's
cost — (validated - bare) / validated, against the version's own bare runs and against both
versions' bare runs pooled (the bare path is the same code in both when only the validation
changed) — and the largest peak RSS per tet; writes bench/results/ab_validation.json.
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

from synthetic import write_dem  # noqa: E402


def run(dem: Path, out: Path, lattice: str, validate: bool, base_src: str | None) -> dict:
    extra = ["--lattice", "uniform", "--layers", "20"] if lattice == "uniform" else []
    cmd = [sys.executable, "-m", "terramesh", "mesh", str(dem), "--bottom", "-20000", "-o", str(out)]
    cmd += ["--no-report", "--json", "--overwrite", *extra] + ([] if validate else ["--no-validate"])
    env = dict(os.environ)
    if base_src:
        env["PYTHONPATH"] = base_src
    for f in out.parent.glob(out.stem + "*"):
        f.unlink()
    os.sync()  # (outside the clock, as bench_cli.py)
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as so:
        proc = subprocess.Popen(cmd, stdout=so, stderr=subprocess.DEVNULL, text=True, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"terramesh failed: {' '.join(cmd)}")
        so.seek(0)
        r = json.loads(so.read())
    return {
        "wall": wall,
        "validate": r["seconds"].get("validate", 0.0),
        "bytes_per_tet": usage.ru_maxrss * 1024 / r["tets"],
        "seconds": r["seconds"],  # (each stage's wall)
        "cpu": [usage.ru_utime, usage.ru_stime],  # (user, system)
    }


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--base-src", required=True, help="the base version's src folder (put first on PYTHONPATH)")
    ap.add_argument("--lattice", choices=("uniform", "graded"), default="uniform")
    ap.add_argument("--n", type=int, default=513)
    ap.add_argument("--repeat", type=int, default=8)
    ap.add_argument("--out", default=str(HERE / "results" / "ab_validation.json"))
    args = ap.parse_args(argv)
    kinds = [(v, b) for v in ("base", "new") for b in (True, False)]
    runs = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        dem = write_dem(Path(tmp) / f"syn{args.n}.tif", args.n)
        for i in range(args.repeat):
            for version, validate in kinds[i % 4 :] + kinds[: i % 4]:
                src = args.base_src if version == "base" else None
                runs[(version, validate)].append(run(dem, Path(tmp) / "out.vtu", args.lattice, validate, src))
    pooled = statistics.median(r["wall"] for v in ("base", "new") for r in runs[(v, False)])
    rows = []
    print(f"{args.lattice} {args.n}²")
    print(f"{'version':<8} {'validated s':>11} {'bare s':>7} {'validate s':>10} {'cost':>7} {'pooled':>7} {'B/tet':>6}")
    for v in ("base", "new"):
        wv = statistics.median(r["wall"] for r in runs[(v, True)])
        wb = statistics.median(r["wall"] for r in runs[(v, False)])
        st = statistics.median(r["validate"] for r in runs[(v, True)])
        bpt = max(r["bytes_per_tet"] for r in runs[(v, True)])
        row = {"version": v, "validated": wv, "bare": wb, "validate": st, "cost": (wv - wb) / wv, "cost_pooled": (wv - pooled) / wv}
        row.update(bytes_per_tet=bpt, walls=[r["wall"] for r in runs[(v, True)]], walls_bare=[r["wall"] for r in runs[(v, False)]])
        row.update(runs=runs[(v, True)], runs_bare=runs[(v, False)])
        rows.append(row)
        costs = f"{row['cost']:>7.1%} {row['cost_pooled']:>7.1%}"
        print(f"{v:<8} {wv:>11.2f} {wb:>7.2f} {st:>10.2f} {costs} {bpt:>6.1f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"lattice": args.lattice, "n": args.n, "base_src": args.base_src, "rows": rows}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
