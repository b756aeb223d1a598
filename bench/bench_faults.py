"""Faults benchmark (issue 5): adaptive surface + fault surfaces vs a uniformly fine mesh of
the same near-fault size; time per stage. Cases: East Azerbaijan with the GEM traces (needs
../shared/data) and a synthetic DEM with several crossing-free faults.

    python bench/bench_faults.py

Prints a table; writes bench/results/faults.json.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from synthetic import write_dem  # noqa: E402

DATA = ROOT.parent / "shared" / "data"


def synthetic_faults(path: Path, dem: Path, n: int = 6) -> Path:
    """``n`` roughly parallel, crossing-free traces across the synthetic DEM (UTM 38N)."""
    import rasterio
    from pyproj import Transformer

    with rasterio.open(dem) as src:
        b = src.bounds
    tr = Transformer.from_crs(src.crs, "EPSG:4326", always_xy=True)
    rng = np.random.default_rng(3)
    feats = []
    for k in range(n):
        y0 = b.bottom + (k + 1) / (n + 1) * (b.top - b.bottom)
        x = np.linspace(b.left + 0.1 * (b.right - b.left), b.right - 0.1 * (b.right - b.left), 12)
        y = y0 + 0.02 * (b.top - b.bottom) * np.sin(x / 7000.0 + k) + rng.normal(0, 100, len(x))
        lon, lat = tr.transform(x, y)
        feats.append(
            {
                "type": "Feature",
                "properties": {"name": f"F{k}"},
                "geometry": {"type": "LineString", "coordinates": np.column_stack([lon, lat]).tolist()},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def case(name, cfg_faults, cfg_uniform):
    import terramesh as tm

    t = time.perf_counter()
    res = tm.build_mesh(cfg_faults)
    t_f = time.perf_counter() - t
    t = time.perf_counter()
    uni = tm.build_mesh(cfg_uniform)
    t_u = time.perf_counter() - t
    q = res.report.stats["quality"]
    q["p1"] = q["min_dihedral_p1_deg"]
    return {
        "case": name,
        "faults": len(res.faults),
        "nodes": res.mesh.n_points,
        "tets": res.mesh.n_tets,
        "surface_nodes": len(res.surface.points),
        "min_surface_angle": res.surface.meta["min_angle_deg"],
        "valid": res.report.valid,
        "min_dihedral": q["min_dihedral_deg"],
        "p1": q["min_dihedral_p1_deg"],
        "seconds": res.seconds,
        "total_s": t_f,
        "uniform_nodes": uni.mesh.n_points,
        "uniform_tets": uni.mesh.n_tets,
        "uniform_total_s": t_u,
        "uniform_valid": uni.report.valid,
    }


def main():
    import terramesh as tm

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dem = write_dem(tmp / "syn257.tif", 257, spacing=200.0)
        traces = synthetic_faults(tmp / "faults.geojson", dem)
        common = dict(dem=str(dem), bottom=-20_000.0)
        uniform = tm.MeshConfig(**common, spacing=500.0, layers=20, lattice="uniform")
        fopts = dict(faults=str(traces), fault_size=500.0, fault_influence=5000.0, background_size=2000.0)
        rows.append(case("synthetic, 6 faults, uniform lattice", tm.MeshConfig(**common, **fopts, layers=20, lattice="uniform"), uniform))
        rows.append(case("synthetic, 6 faults, hybrid", tm.MeshConfig(**common, **fopts), uniform))
        ea_dem = DATA / "dem" / "etopo2_east_azerbaijan_44.5-48.5E_37-39.25N.tif"
        gem = DATA / "faults" / "gem_gaf_2017_east_azerbaijan_clipped.geojson"
        if ea_dem.is_file():
            ea = dict(dem=str(ea_dem), bbox=(45.0, 37.5, 48.0, 38.75), crs="EPSG:32638", bottom=-30_000.0, material="crust")
            uniform = tm.MeshConfig(**ea, spacing=1000.0, layers=20, lattice="uniform")
            g = dict(faults=str(gem), fault_size=1000.0, vertical_faults=True)
            rows.append(case("East Azerbaijan + GEM, uniform", tm.MeshConfig(**ea, **g, layers=20, lattice="uniform"), uniform))
            rows.append(case("East Azerbaijan + GEM, hybrid", tm.MeshConfig(**ea, **g), uniform))
    print(
        f"{'case':<34} {'faults':>6} {'nodes':>9} {'tets':>10} {'uniform nodes':>13} {'uniform tets':>12} "
        f"{'node ratio':>10} {'surf min°':>9} {'min dih':>7} {'p1':>6} {'total s':>7} {'stages (s)'}"
    )
    for r in rows:
        st = ", ".join(f"{k} {v:.2f}" for k, v in r["seconds"].items())
        print(
            f"{r['case']:<34} {r['faults']:>6} {r['nodes']:>9,} {r['tets']:>10,} {r['uniform_nodes']:>13,} "
            f"{r['uniform_tets']:>12,} {r['nodes'] / r['uniform_nodes']:>10.3f} {r['min_surface_angle']:>9.1f} "
            f"{r['min_dihedral']:>7.2f} {r['p1']:>6.2f} {r['total_s']:>7.2f} {st}"
        )
    out = HERE / "results" / "faults.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
