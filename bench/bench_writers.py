"""Writer benchmark (issue 15): MB/s and peak memory of every format terramesh writes.

Builds the graded mesh of the bench DEM (bench/synthetic.py, N x N at 100 m) once, saves it as
``.vtu``, then for each format runs one process that reads it and writes the format, timing
the write alone and reading the process's peak RSS (``ru_maxrss``) against the mesh's own
bytes (points, tets, materials, faces, tags). Prints the table, writes bench/results/writers.json.

    python bench/bench_writers.py [--n 513] [--formats .vtu .msh .msh/4 .inp .xdmf .exo .pvtu/4 .vtk]

(``.msh/4``: the .msh partitioned in 4; ``.pvtu/4``: 4 pieces. The write time includes what a
fresh process pays once: numba loading the .inp kernels from its cache, ~0.9 s.)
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
    ap.add_argument("--out", default=str(HERE / "results" / "writers.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        dem = write_dem(t / "dem.tif", args.n)
        src = t / "mesh.vtu"
        subprocess.run([sys.executable, "-m", "terramesh", "mesh", str(dem), "-o", str(src), "-q", "--no-report"], check=True)
        print(f"{'format':<7} {'MB':>9} {'s':>7} {'MB/s':>8} {'peak over read (x mesh)':>24}")
        for fmt in args.formats:
            suffix, _, parts = fmt.partition("/")
            cmd = [sys.executable, "-c", ONE, str(src), str(t / f"out{suffix}"), parts or "0"]
            run = subprocess.run(cmd, capture_output=True, text=True)
            if run.returncode != 0:
                print(f"{fmt:<7} failed: {run.stderr.strip().splitlines()[-1] if run.stderr.strip() else run.returncode}")
                continue
            r = json.loads(run.stdout.strip().splitlines()[-1])
            r["format"] = fmt
            r["MB_per_s"] = r["bytes"] / 1e6 / r["seconds"]
            r["extra_peak_over_mesh"] = (r["peak"] - r["peak_before"]) / r["mesh_bytes"]
            rows.append(r)
            print(f"{fmt:<7} {r['bytes'] / 1e6:>9.1f} {r['seconds']:>7.2f} {r['MB_per_s']:>8.0f} {r['extra_peak_over_mesh']:>24.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
