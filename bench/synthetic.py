"""Synthetic benchmark DEMs: N x N nodes, 100 m spacing, relief 1000-3500 m, UTM 38N GeoTIFF."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def synthetic_dem(n: int, seed: int = 0, spacing: float = 100.0, cols: int | None = None) -> np.ndarray:
    """A smooth random terrain (n, n) — or (n, cols) — band-limited noise scaled to 1000..3500 m."""
    rng = np.random.default_rng(seed)
    m = n if cols is None else cols
    k = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.fftfreq(m)[None, :] ** 2
    spectrum = (rng.normal(size=(n, m)) + 1j * rng.normal(size=(n, m))) / np.maximum(k, (1.0 / max(n, m)) ** 2) ** 1.1
    z = np.real(np.fft.ifft2(spectrum))
    z = (z - z.min()) / (z.max() - z.min())
    return 1000.0 + 2500.0 * z


def write_geotiff(path: Path, z: np.ndarray, transform) -> Path:
    """A single-band float32 GeoTIFF in UTM 38N (row 0 = north)."""
    import rasterio

    with rasterio.open(
        path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1, dtype="float32", crs="EPSG:32638", transform=transform
    ) as dst:
        dst.write(np.asarray(z, np.float32), 1)
    return Path(path)


def write_dem(path: Path, n: int, seed: int = 0, spacing: float = 100.0) -> Path:
    from affine import Affine

    z = synthetic_dem(n, seed, spacing).astype(np.float32)
    x0, y0 = 400_000.0, 4_200_000.0
    return write_geotiff(path, z, Affine(spacing, 0, x0, 0, -spacing, y0))


def write_rect_dem(path: Path, rows: int, cols: int, seed: int = 0, spacing: float = 100.0) -> Path:
    """A rows x cols synthetic DEM (UTM 38N, north-up) of ``spacing`` m pixels."""
    from affine import Affine

    z = synthetic_dem(rows, seed, spacing, cols=cols).astype(np.float32)
    return write_geotiff(path, z, Affine(spacing, 0, 400_000.0, 0, -spacing, 4_200_000.0 + rows * spacing))
