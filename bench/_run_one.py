"""One benchmark case in its own process (so peak RSS is this case's): prints JSON.

python bench/_run_one.py terramesh DEM.tif OUT.vtu
python bench/_run_one.py hxt DEM.tif
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

LAYERS, BOTTOM = 20, -20_000.0


def peak_rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def run_terramesh(dem_path: str, out: str, lattice: str = "uniform") -> dict:
    import terramesh as tm
    from terramesh.export import write_mesh

    t = {}
    t0 = time.perf_counter()
    dem = tm.read_dem(dem_path)
    grid = tm.to_grid(dem)
    surface = tm.triangulate_surface(grid)
    lay = tm.make_layering(surface.points[:, 2], bottom=BOTTOM, layers=LAYERS, spacing=min(grid.spacing))
    # As the pipeline: the uniform shell only for the uniform lattice.
    shell = tm.close_shell(surface, lay) if lattice != "graded" else None
    t1 = time.perf_counter()
    if lattice == "graded":
        from terramesh.volume.graded import graded_lattice, make_plan

        plan = make_plan(*grid.shape, min(grid.spacing), lay.depths[-1])
        mesh = graded_lattice(surface, plan, z_ref=lay.z_ref, flatten_depth=lay.depths[-1])
        shell = None  # graded walls differ from the uniform shell; checked by the face census
    else:
        mesh = tm.tetrahedralize(shell)
    t2 = time.perf_counter()
    report = tm.validate(mesh, shell=shell, grid=grid)
    t3 = time.perf_counter()
    files = write_mesh(mesh, out, overwrite=True)
    t4 = time.perf_counter()
    size = sum(os.path.getsize(f) for f in files)
    q = report.stats["quality"]
    t.update(read_grid_shell=t1 - t0, volume=t2 - t1, validate=t3 - t2, write=t4 - t3, total=t4 - t0)
    return {
        "tool": f"terramesh-{lattice}",
        "nodes": mesh.n_points,
        "tets": mesh.n_tets,
        "valid": report.valid,
        "seconds": t,
        "tets_per_s": mesh.n_tets / t["total"],
        "write_MB_per_s": size / 1e6 / t["write"],
        "vtu_MB": size / 1e6,
        "peak_rss": peak_rss(),
        "bytes_per_tet": peak_rss() / mesh.n_tets,
        "quality": {
            k: q[k]
            for k in ("min_dihedral_deg", "min_dihedral_p1_deg", "min_dihedral_median_deg", "radius_ratio_min", "radius_ratio_median")
        },
        "fraction_below_10deg": q["fraction_below_deg"]["10"],
        "fraction_below_5deg": q["fraction_below_deg"]["5"],
    }


def run_hxt(dem_path: str) -> dict:
    from peers import hxt_block

    import terramesh as tm
    from terramesh.check.quality import mesh_quality, quality_summary

    t0 = time.perf_counter()
    grid = tm.to_grid(tm.read_dem(dem_path))
    surface = tm.triangulate_surface(grid)
    sp = min(grid.spacing)
    # Size: the surface spacing at the top, growing with depth like the lattice's layers
    # (about 1/10 of the depth below the top), capped at 2.5 km.
    points, tets, secs = hxt_block(surface.points, *grid.shape, BOTTOM, sp, 0.1, 2500.0)
    total = time.perf_counter() - t0
    st = mesh_quality(points, tets)
    q = quality_summary(st, points, tets)
    return {
        "tool": "gmsh-hxt",
        "nodes": len(points),
        "tets": len(tets),
        "seconds": dict(secs, total=total),
        "tets_per_s": len(tets) / total,
        "peak_rss": peak_rss(),
        "bytes_per_tet": peak_rss() / len(tets),
        "volume_m3": st.volume,
        "nonpositive": st.n_nonpositive,
        "quality": {
            k: q[k]
            for k in ("min_dihedral_deg", "min_dihedral_p1_deg", "min_dihedral_median_deg", "radius_ratio_min", "radius_ratio_median")
        },
        "fraction_below_10deg": q["fraction_below_deg"]["10"],
        "fraction_below_5deg": q["fraction_below_deg"]["5"],
    }


if __name__ == "__main__":
    kind = sys.argv[1]
    if kind == "hxt":
        out = run_hxt(sys.argv[2])
    else:
        out = run_terramesh(sys.argv[2], sys.argv[3], "graded" if kind == "graded" else "uniform")
    print(json.dumps(out))
