"""Proof of no change: SHA-256 of the files the CLI writes for fixed cases, and of their arrays.

    python bench/fingerprints.py [--out bench/results/fingerprints.json] [--cases demo synth65 ...]

Each case runs ``terramesh mesh ... -o case.vtu -o case.msh -o case.inp --no-report`` in a
fresh process and records the SHA-256 of each file, plus the SHA-256 of the arrays read back
(points, tets, materials, boundary faces, tags and names), which stay equal even where the
provenance text changes. Compare two runs with ``--compare A.json B.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
DATA = HERE.parents[1] / "shared" / "data"
ETOPO2 = DATA / "dem" / "etopo2_east_azerbaijan_44.5-48.5E_37-39.25N.tif"
FAULTS = DATA / "faults" / "gem_gaf_2017_east_azerbaijan_clipped.geojson"
EA = ["--bbox", "45", "37.5", "48", "38.75", "--crs", "EPSG:32638", "--bottom", "-30000", "--diagonal", "best_fit", "--material", "crust"]


def cases(tmp: Path) -> dict[str, list[str]]:
    from synthetic import write_dem

    from terramesh.demo import DEMO_CRS, demo_dem_path

    write_dem(tmp / "synth65.tif", 65, seed=3)
    write_dem(tmp / "synth40.tif", 40, seed=7, spacing=250.0)
    return {
        "demo": [str(demo_dem_path()), "--src-crs", DEMO_CRS, "--spacing", "250", "--depth", "10000", "--diagonal", "best_fit"],
        "ea": [str(ETOPO2), *EA],
        "ea_faults": [str(ETOPO2), *EA, "--faults", str(FAULTS), "--fault-size", "1000", "--fault-influence", "10000", "--vertical-faults"],
        "synth65_uniform": [str(tmp / "synth65.tif"), "--bottom", "-20000", "--lattice", "uniform", "--layers", "12"],
        "synth40_graded": [str(tmp / "synth40.tif"), "--depth", "8000", "--diagonal", "shorter"],
    }


def arrays_sha(path: Path) -> str:
    from terramesh.export import read_mesh

    m = read_mesh(path)
    h = hashlib.sha256()
    for a in (m.points, m.tets, m.materials, m.boundary_faces, m.face_tags):
        h.update(a.tobytes())
    h.update(json.dumps([sorted(m.tag_names.items()), sorted(m.material_names.items())]).encode())
    return h.hexdigest()


def run(names: list[str] | None) -> dict:
    out = {}
    # A fixed folder: the provenance records the input's path, so a random one would change the bytes.
    tmp = Path(tempfile.gettempdir()) / "terramesh-fingerprints"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for name, args in cases(tmp).items():
        if names and name not in names:
            continue
        if not ETOPO2.exists() and name.startswith("ea"):
            continue
        files = [tmp / f"{name}.{ext}" for ext in ("vtu", "msh", "inp")]
        cmd = [str(Path(sys.executable).with_name("terramesh")), "mesh", *args, "--no-report", "-q"]
        for f in files:
            cmd += ["-o", str(f)]
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        if p.returncode:
            out[name] = {"error": p.stderr.strip()[-400:]}
            continue
        out[name] = {f.suffix[1:]: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}
        out[name].update({f"{f.suffix[1:]}_arrays": arrays_sha(f) for f in files})
        print(f"{name:18s} " + " ".join(f"{k}={v[:12]}" for k, v in out[name].items()), flush=True)
    return out


def compare(a: dict, b: dict) -> int:
    bad = 0
    print("| case | file | before | after | |\n|---|---|---|---|---|")
    for case in a:
        for k, v in a[case].items():
            w = b.get(case, {}).get(k)
            same = v == w
            # a file whose bytes differ counts only if its arrays differ too
            bad += not same and (k.endswith("_arrays") or a[case].get(f"{k}_arrays") != b.get(case, {}).get(f"{k}_arrays"))
            print(f"| {case} | {k} | `{v[:16]}` | `{(w or '-')[:16]}` | {'same' if same else 'DIFFERENT'} |")
    return bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "results" / "fingerprints.json")
    ap.add_argument("--cases", nargs="*")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    a = ap.parse_args()
    if a.compare:
        sys.exit(compare(*(json.loads(p.read_text()) for p in a.compare)) and 1)
    res = run(a.cases)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1, sort_keys=True))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
