"""Shared fixtures: synthetic rasters written with rasterio, and the shared real data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

DATA = Path(os.environ.get("TERRAMESH_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
ETOPO2_TIF = DATA / "dem" / "etopo2_east_azerbaijan_44.5-48.5E_37-39.25N.tif"
ETOPO2_GRD = DATA / "dem" / "etopo2v2_iran_region_32-74E_24-50N.grd"
ETOPO5_TIF = DATA / "dem" / "etopo5_east_azerbaijan_44.5-48.5E_37-39.25N.tif"

needs_data = pytest.mark.skipif(
    not ETOPO2_TIF.is_file(),
    reason=f"real data not found at {DATA} (../shared/data beside the checkout, or set TERRAMESH_DATA)",
)


def geojson(path, features, crs="urn:ogc:def:crs:OGC:1.3:CRS84"):
    """Write LineString features given in UTM 38N as lon/lat GeoJSON (so reading reprojects)."""
    import json

    from pyproj import Transformer

    to_ll = Transformer.from_crs("EPSG:32638", "EPSG:4326", always_xy=True)
    feats = []
    for props, coords in features:
        c = np.asarray(coords, float)
        lon, lat = to_ll.transform(c[:, 0], c[:, 1])
        feats.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "LineString", "coordinates": np.column_stack([lon, lat]).tolist()},
            }
        )
    doc = {"type": "FeatureCollection", "features": feats}
    if crs:
        doc["crs"] = {"type": "name", "properties": {"name": crs}}
    path.write_text(json.dumps(doc))
    return path


def fault_faces(mesh, name) -> np.ndarray:
    """The faces (k, 3) tagged ``fault_<name>``."""
    tid = {v: k for k, v in mesh.tag_names.items()}[f"fault_{name}"]
    return mesh.boundary_faces[mesh.face_tags == tid].astype(np.int64)


def fault_dip(mesh, name) -> float:
    """A fault's dip (degrees): the area-weighted mean of its faces' dips (a curved trace has
    no single plane, each face has a dip)."""
    q = mesh.points[fault_faces(mesh, name)]
    n = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    a = np.linalg.norm(n, axis=1)
    return float(np.degrees(np.arccos(np.abs(n[:, 2]) / a)) @ a / a.sum())


def shared_edges(mesh, a, b) -> np.ndarray:
    """The edges (k, 2) of both faults' faces: their intersection line."""

    def edges(name):
        f = fault_faces(mesh, name)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        return np.unique(e, axis=0)

    ea, eb = edges(a), edges(b)
    both = np.concatenate([ea, eb])
    u, c = np.unique(both, axis=0, return_counts=True)
    return u[c == 2]


def write_raster(path, values, transform, crs, nodata=None, driver="GTiff"):
    """Write a single-band raster (row 0 = north) with rasterio."""
    import rasterio

    values = np.asarray(values)
    kw = dict(driver=driver, height=values.shape[0], width=values.shape[1], count=1, dtype=values.dtype, crs=crs, transform=transform)
    if nodata is not None:
        kw["nodata"] = nodata
    if driver == "GTiff":
        with rasterio.open(path, "w", **kw) as dst:
            dst.write(values, 1)
    else:  # drivers that only CreateCopy (AAIGrid, SRTMHGT): write a GeoTIFF, then copy
        tmp = Path(str(path) + ".src.tif")
        write_raster(tmp, values, transform, crs, nodata)
        with rasterio.open(tmp) as src:
            profile = src.profile
            profile.update(driver=driver)
            from rasterio.shutil import copy as rcopy

            rcopy(src, path, driver=driver)
        tmp.unlink()
    return Path(path)


@pytest.fixture
def utm_tif(tmp_path):
    """An asymmetric 9 x 13 (rows x cols) DEM in UTM 38N: z = 1000 + 2 x_km + 0.5 y_km^2 + bump."""
    from affine import Affine

    rows, cols, d = 9, 13, 100.0
    x0, y_top = 500_000.0, 4_200_000.0
    xc = x0 + d * (np.arange(cols) + 0.5)
    yc = y_top - d * (np.arange(rows) + 0.5)
    X, Y = np.meshgrid(xc, yc)  # (rows, cols)
    Z = 1000 + 2e-3 * (X - x0) + 0.5e-6 * (Y - yc.min()) ** 2 + 30 * np.exp(-((X - xc[9]) ** 2 + (Y - yc[2]) ** 2) / 3e4)
    path = write_raster(tmp_path / "utm.tif", Z.astype(np.float32), Affine(d, 0, x0, 0, -d, y_top), "EPSG:32638")
    return path, xc, yc, Z.astype(np.float32)


@pytest.fixture
def lonlat_tif(tmp_path):
    """A 30 x 40 DEM in lon/lat around 46.5 E, 38 N (0.01° pixels) with a ridge."""
    from affine import Affine

    rows, cols, d = 30, 40, 0.01
    west, north = 46.3, 38.15
    lon = west + d * (np.arange(cols) + 0.5)
    lat = north - d * (np.arange(rows) + 0.5)
    LON, LAT = np.meshgrid(lon, lat)
    Z = 1500 + 800 * np.exp(-((LON - 46.5) ** 2) / 0.005) + 300 * (LAT - 38.0)
    path = write_raster(tmp_path / "ll.tif", Z.astype(np.float32), Affine(d, 0, west, 0, -d, north), "EPSG:4326")
    return path, lon, lat, Z


def pytest_collection_modifyitems(config, items):
    """Hand the longest tests (the report's figures) to the workers first, so that no worker
    is left with one at the end while the other idles."""
    items.sort(key=lambda item: 0 if item.path.name in ("test_report.py", "test_case_study.py") else 1)
