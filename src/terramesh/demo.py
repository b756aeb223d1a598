"""The embedded default: matplotlib's real 3″ DEM of the Jacksboro fault, Tennessee.

matplotlib ships ``mpl-data/sample_data/jacksboro_fault_dem.npz``: ``elevation`` int16
(344, 403) in metres and its edges in degrees (row 0 is the northern edge). The file
carries no CRS; its coordinates are longitude/latitude, read here as EPSG:4326.
"""

from __future__ import annotations

from pathlib import Path

from terramesh.config import MeshConfig

DEMO_CRS = "EPSG:4326"


def demo_dem_path() -> Path:
    """Path of matplotlib's Jacksboro sample DEM."""
    from matplotlib import cbook

    return Path(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))


def demo_config(out_dir: str | Path, overwrite: bool = False) -> MeshConfig:
    """The demo run: Jacksboro DEM in UTM 16N (chosen from the box centre), 250 m surface
    spacing, graded lattice (coarsening 2:1 with depth) to a bottom 10 km below the lowest
    point; the summary compares it with the 20-layer uniform lattice."""
    out_dir = Path(out_dir)
    return MeshConfig(
        dem=str(demo_dem_path()),
        src_crs=DEMO_CRS,
        spacing=250.0,
        depth=10_000.0,
        diagonal="best_fit",
        lattice="graded",
        output=(str(out_dir / "jacksboro.vtu"), str(out_dir / "jacksboro.msh")),
        overwrite=overwrite,
    )
