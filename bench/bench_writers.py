"""Writer benchmark (issue 15): MB/s and peak memory of every format terramesh writes.

Builds the graded mesh of the bench DEM (bench/synthetic.py, N x N at 100 m) once, saves it as
``.vtu``, then for each format runs one process that reads it and writes the format, timing
the write alone and reading the process's peak RSS (``ru_maxrss``) against the mesh's own
bytes (points, tets, materials, faces, tags). Prints the table, writes bench/results/writers.json.

    python bench/bench_writers.py [--n 513] [--repeat 3] [--formats .vtu .msh .msh/4 .inp .xdmf .exo .pvtu/4 .vtk]

(``.msh/4``: the .msh partitioned in 4; ``.pvtu/4``: 4 pieces. Before issue 16 the .inp write
time included numba loading its kernels, ~0.45 s a process; the kernels are C now.) Each format
runs ``--repeat`` times, each in a fresh process (the machine is shared and noisy): the table
gives the median and the range of MB/s, and the largest extra peak.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem  # noqa: E402

ONE = """
import json, resource, sys, time
from pathlib import Path
import terramesh as tm
src, out, parts = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
m = tm.read_mesh(src)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
mesh_bytes = m.points.nbytes + m.tets.nbytes + m.materials.nbytes + m.boundary_faces.nbytes + m.face_tags.nbytes
t = time.perf_counter()
files = tm.write_mesh(m, out, overwrite=True, **({"partitions": parts} if parts else {}))
dt = time.perf_counter() - t
size = sum((f.stat().st_size if f.is_file() else sum(p.stat().st_size for p in f.iterdir())) for f in files)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"seconds": dt, "bytes": size, "mesh_bytes": mesh_bytes, "peak_before": base, "peak": peak, "tets": m.n_tets}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=513)
    ap.add_argument("--formats", nargs="+", default=[".vtu", ".msh", ".msh/4", ".inp", ".xdmf", ".exo", ".pvtu/4", ".vtk"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results" / "writers.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        dem = write_dem(t / "dem.tif", args.n)
        src = t / "mesh.vtu"
        subprocess.run([sys.executable, "-m", "terramesh", "mesh", str(dem), "-o", str(src), "-q", "--no-report"], check=True)
        print(f"{'format':<7} {'MB':>9} {'s (median)':>11} {'MB/s':>6} {'MB/s range':>12} {'peak over read (x mesh)':>24}")
        for fmt in args.formats:
            suffix, _, parts = fmt.partition("/")
            runs = []
            for k in range(args.repeat):
                cmd = [sys.executable, "-c", ONE, str(src), str(t / f"out{k}{suffix}"), parts or "0"]
                run = subprocess.run(cmd, capture_output=True, text=True)
                if run.returncode != 0:
                    print(f"{fmt:<7} failed: {run.stderr.strip().splitlines()[-1] if run.stderr.strip() else run.returncode}")
                    break
                runs.append(json.loads(run.stdout.strip().splitlines()[-1]))
                for f in t.glob(f"out{k}*"):  # (each run writes anew: no overwrite's unlink in the time)
                    shutil.rmtree(f) if f.is_dir() else f.unlink()
            if len(runs) < args.repeat:
                continue
            rates = sorted(r["bytes"] / 1e6 / r["seconds"] for r in runs)
            r = dict(runs[0], format=fmt, runs=runs)
            r["seconds"] = statistics.median(x["seconds"] for x in runs)
            r["MB_per_s"] = statistics.median(rates)
            r["MB_per_s_range"] = [rates[0], rates[-1]]
            r["extra_peak_over_mesh"] = max((x["peak"] - x["peak_before"]) / x["mesh_bytes"] for x in runs)
            rows.append(r)
            span = f"{rates[0]:.0f}-{rates[-1]:.0f}"
            mb, sec, rate, peak = r["bytes"] / 1e6, r["seconds"], r["MB_per_s"], r["extra_peak_over_mesh"]
            print(f"{fmt:<7} {mb:>9.1f} {sec:>11.2f} {rate:>6.0f} {span:>12} {peak:>24.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
