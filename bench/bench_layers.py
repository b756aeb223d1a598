"""Geological layers (issue 11): the layered lattice against the same block without horizons.

The N x N benchmark DEM (bench/synthetic.py, 100 m, relief 1000-3500 m), bottom at -20 km, and
three synthetic horizons on a 500 m raster: "cover" at 1800 m (crossed by the topography: absent
where the ground is lower, an outcrop), "basin" a bowl whose base rises above "cover" in the
middle (the layer between pinches out there), and "deep" at -8 km. For the graded lattice (the
default) and the uniform one (20 levels), the block with and without the horizons, through the
CLI in a fresh process each, validation included, `--no-report`.

    python bench/bench_layers.py [--sizes 257 513]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem, write_geotiff  # noqa: E402


def horizons(tmp: Path, n: int) -> list[str]:
    from affine import Affine

    x0, y0, d = 400_000.0, 4_200_000.0, 500.0
    extent = n * 100.0 + 2000.0
    m = int(extent / d) + 2
    xc = x0 - 1000.0 + d * (np.arange(m) + 0.5)
    yc = y0 + 1000.0 - d * (np.arange(m) + 0.5)
    X, Y = np.meshgrid(xc, yc)
    r = np.hypot(X - (x0 + n * 50.0), Y - (y0 - n * 50.0)) / (n * 50.0)
    surfaces = {
        "cover": np.full(X.shape, 1800.0),
        "basin": 2600.0 - 2200.0 * np.clip(r, 0, 1.5),  # above "cover" near the centre: "basin" pinches out there
        "deep": np.full(X.shape, -8000.0),
    }
    out = []
    for name, z in surfaces.items():
        p = write_geotiff(tmp / f"{name}.tif", z, Affine(d, 0, x0 - 1000.0, 0, -d, y0 + 1000.0))
        out.append(f"{name}={p}")
    return out


def run(args: list[str]) -> dict:
    t = time.perf_counter()
    p = subprocess.run(
        [str(Path(sys.executable).with_name("terramesh")), "mesh", *args, "--no-report", "--json"], capture_output=True, text=True
    )
    wall = time.perf_counter() - t
    if p.returncode not in (0, 1):
        raise RuntimeError(p.stderr[-2000:])
    d = json.loads(p.stdout)
    return {
        "seconds": wall,
        "tets": d["tets"],
        "nodes": d["nodes"],
        "valid": d["valid"],
        "min_dihedral_deg": d["min_dihedral_deg"],
        "report": d,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[257, 513])
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in a.sizes:
            dem = write_dem(tmp / f"dem{n}.tif", n)
            layers = horizons(tmp, n)
            for lattice in ("graded", "uniform"):
                common = [str(dem), "--bottom", "-20000", "--lattice", lattice, "--overwrite"]
                if lattice == "uniform":
                    common += ["--layers", "20"]
                plain = run(common + ["-o", str(tmp / "plain.vtu")])
                horizons_args = [x for s in layers for x in ("--layer", s)] + ["--layer", "basement"]
                lay = run(common + ["-o", str(tmp / "lay.vtu")] + horizons_args)
                q = json.loads((tmp / "lay.report.json").read_text())["quality_per_material"]
                row = {
                    "N": n,
                    "lattice": lattice,
                    "plain": plain,
                    "layered": lay,
                    "per_material": q,
                    "time_ratio": lay["seconds"] / plain["seconds"],
                    "tet_ratio": lay["tets"] / plain["tets"],
                }
                rows.append(row)
                print(
                    f"N={n} {lattice}: plain {plain['tets']:,} tets {plain['seconds']:.2f} s (min {plain['min_dihedral_deg']:.2f}°); "
                    f"layered {lay['tets']:,} tets {lay['seconds']:.2f} s (valid {lay['valid']}); "
                    f"time x{row['time_ratio']:.2f}, tets x{row['tet_ratio']:.2f}; per layer min (p1): "
                    + ", ".join(f"{k} {v['min_dihedral_deg']:.2f}° ({v['min_dihedral_p1_deg']:.2f}°)" for k, v in q.items()),
                    flush=True,
                )
    out = HERE / "results" / "layers.json"
    out.parent.mkdir(exist_ok=True)
    for r in rows:
        for k in ("plain", "layered"):
            r[k].pop("report")
    out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
