"""Faults benchmark (issues 5, 13): adaptive surface + fault surfaces vs a uniformly fine mesh
of the same near-fault size; time per stage. Cases: East Azerbaijan with the GEM traces at
their dips (the default) and vertical (needs ../shared/data), the same end to end through
the CLI, a synthetic DEM with several crossing-free faults, and the fault networks of the
tests (crossing dipping faults, a splay ending 5 km down, three faults 300 m apart, a buried
fault, a dipping fault at a wall) on a 40 x 30 km block.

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


def network_dem(path: Path) -> Path:
    """The 40 x 30 km rolling block of the network tests (500 m pixels, UTM 38N)."""
    import rasterio
    from affine import Affine

    d, cols, rows = 500.0, 80, 60
    x0, ytop = 500_000.0, 4_230_000.0
    X, Y = np.meshgrid(x0 + d * (np.arange(cols) + 0.5), ytop - d * (np.arange(rows) + 0.5))
    Z = (1500 + 400 * np.sin(X / 6000.0) * np.cos(Y / 9000.0)).astype(np.float32)
    prof = dict(
        driver="GTiff", height=rows, width=cols, count=1, dtype="float32", crs="EPSG:32638", transform=Affine(d, 0, x0, 0, -d, ytop)
    )
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(Z, 1)
    return path


NETWORKS = {
    "crossing 60/75°": [
        ({"name": "A", "average_dip": 60, "dip_dir": 140}, [[508_000, 4_205_000], [532_000, 4_225_000]]),
        ({"name": "B", "average_dip": 75, "dip_dir": 40}, [[508_000, 4_225_000], [532_000, 4_205_000]]),
    ],
    "splay ending 5 km down": [
        ({"name": "Main", "average_dip": 90}, [[504_000, 4_215_000], [536_000, 4_215_000]]),
        ({"name": "Splay", "average_dip": 60, "dip_dir": 180}, [[510_000, 4_217_887], [530_000, 4_217_887]]),
    ],
    "three faults 300 m apart": [
        ({"name": f"F{i}", "average_dip": 90}, [[506_000, 4_212_000 + 300 * i], [534_000, 4_212_000 + 300 * i]]) for i in range(3)
    ],
    "buried, 8 km deep": [({"name": "Buried", "average_dip": 70, "dip_dir": 180}, [[510_000, 4_215_000], [530_000, 4_215_000]])],
    "60° fault at the east wall": [({"name": "East", "average_dip": 60, "dip_dir": 169}, [[520_000, 4_210_000], [540_000, 4_214_000]])],
}


def traces_file(path: Path, features) -> Path:
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:32638", "EPSG:4326", always_xy=True)
    feats = []
    for props, c in features:
        c = np.asarray(c, float)
        lon, lat = tr.transform(c[:, 0], c[:, 1])
        feats.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "LineString", "coordinates": np.column_stack([lon, lat]).tolist()},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def cli_seconds(args) -> float:
    """Wall time of ``terramesh mesh ARGS`` in a fresh process (start-up, writing included)."""
    import subprocess

    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "terramesh", "mesh", *args, "-q", "--no-report", "--overwrite"], check=True)
    return time.perf_counter() - t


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
            rows.append(case("East Azerbaijan + GEM vertical, hybrid", tm.MeshConfig(**ea, **g), uniform))
            dips = dict(faults=str(gem), fault_size=1000.0)
            rows.append(case("East Azerbaijan + GEM dips, hybrid", tm.MeshConfig(**ea, **dips), uniform))
            example = ROOT / "examples" / "east_azerbaijan_faults.toml"
            rows[-1]["cli_s"] = cli_seconds(["--config", str(example), "-o", str(tmp / "ea.vtu")])
        net = network_dem(tmp / "net.tif")
        uniform = tm.MeshConfig(dem=str(net), depth=15_000.0, spacing=500.0, layers=20, lattice="uniform")
        for k, (label, features) in enumerate(NETWORKS.items()):
            f = traces_file(tmp / f"net{k}.geojson", features)
            extra = {"fault_depth": 8000.0} if label.startswith("buried") else {}
            cfg = tm.MeshConfig(
                dem=str(net), faults=str(f), depth=15_000.0, fault_size=500.0, fault_influence=5000.0, background_size=2000.0, **extra
            )
            rows.append(case(label, cfg, uniform))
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
            + (f"; CLI end to end {r['cli_s']:.2f} s" if "cli_s" in r else "")
        )
    out = HERE / "results" / "faults.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
