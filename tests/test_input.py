"""DEM and control-point input, grids, CRS handling and the nodata policy."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from affine import Affine
from conftest import ETOPO2_GRD, ETOPO2_TIF, needs_data, write_raster

import terramesh as tm
from terramesh.errors import InputError


def test_projected_raster_keeps_pixel_centres_and_orientation(utm_tif):
    path, xc, yc, Z = utm_tif
    grid = tm.to_grid(tm.read_dem(path))
    assert grid.crs.to_epsg() == 32638
    np.testing.assert_array_equal(grid.x, xc)
    np.testing.assert_array_equal(grid.y, yc[::-1])  # ascending northing
    # z[i, j] at (x[i], y[j]): raster row 0 is the north edge, so y[-1] is row 0.
    np.testing.assert_array_equal(grid.z[:, -1], Z[0, :])
    np.testing.assert_array_equal(grid.z[-1, 0], Z[-1, -1])
    assert grid.z.shape == (13, 9)


def test_crop_in_raster_crs(utm_tif):
    path, xc, yc, Z = utm_tif
    box = (xc[2] - 1, yc[6] - 1, xc[8] + 1, yc[1] + 1)
    grid = tm.to_grid(tm.read_dem(path), bbox=box, bbox_crs="raster")
    np.testing.assert_array_equal(grid.x, xc[2:9])
    np.testing.assert_array_equal(grid.y, yc[1:7][::-1])


def test_geographic_input_goes_to_utm_of_box_centre(lonlat_tif):
    path, lon, lat, Z = lonlat_tif
    grid = tm.to_grid(tm.read_dem(path), spacing=200.0)
    assert grid.crs.to_epsg() == 32638  # 46.5 E -> zone 38 north
    assert np.allclose(np.diff(grid.x), 200.0) and np.allclose(np.diff(grid.y), 200.0)
    # Every node equals the bilinear interpolation of the raster at its lon/lat, computed
    # independently here (scipy on the pixel centres): no flip, no transpose, no shift.
    from pyproj import Transformer
    from scipy.interpolate import RegularGridInterpolator

    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    lo, la = Transformer.from_crs(32638, 4326, always_xy=True).transform(X.ravel(), Y.ravel())
    f = RegularGridInterpolator((lat[::-1], lon), Z.astype(np.float32)[::-1, :].astype(np.float64))
    expect = f(np.column_stack([la, lo])).reshape(X.shape)
    np.testing.assert_allclose(grid.z, expect, atol=0.05)


def test_a_south_up_lonlat_raster_grids_as_its_north_up_twin(tmp_path, lonlat_tif):
    """The same lon/lat DEM stored south-up (rows from the south edge, a positive row step)
    is gridded exactly as north-up: at the same native spacing (one pixel east and one
    north of the centre, whichever way the rows run; the row step taken as it was gave
    south-up ETOPO2 3288.059 m instead of 3288.068 m, every node 0.4 m off) with the same
    elevations."""
    path, lon, lat, Z = lonlat_tif
    d = lat[0] - lat[1]
    south = write_raster(
        tmp_path / "south.tif", Z.astype(np.float32)[::-1].copy(), Affine(d, 0, lon[0] - d / 2, 0, d, lat[-1] - d / 2), "EPSG:4326"
    )
    a, b = tm.to_grid(tm.read_dem(path)), tm.to_grid(tm.read_dem(south))
    assert a.spacing == pytest.approx(b.spacing, rel=1e-12)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.y, a.y, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.z, a.z, rtol=0, atol=1e-3)


@pytest.mark.parametrize("turn", [10.0, 29.0, 45.0])
def test_the_largest_rectangle_inside_a_turned_box(turn):
    """The largest axis-aligned rectangle inside a 2.1 x 1 rectangle turned by ``turn``
    degrees, against the closed form (two regimes: a short side against both long ones, or
    the corners of the rectangle on all four sides), to the cuts' sampling: inside it, and
    within 1.5 % of the optimum's area."""
    import math

    import shapely

    from terramesh.input.crs import largest_inner_rectangle

    w, h, a = 2.1, 1.0, math.radians(turn)
    sa, ca = math.sin(a), math.cos(a)
    poly = shapely.affinity.rotate(shapely.box(-w / 2, -h / 2, w / 2, h / 2), turn, origin=(0, 0))
    if h <= 2 * sa * ca * w or abs(sa - ca) < 1e-10:
        wr, hr = 0.5 * h / sa, 0.5 * h / ca
    else:
        wr, hr = (w * ca - h * sa) / (ca * ca - sa * sa), (h * ca - w * sa) / (ca * ca - sa * sa)
    r = largest_inner_rectangle(poly)
    assert poly.contains(shapely.box(*r))
    assert (r[2] - r[0]) * (r[3] - r[1]) == pytest.approx(wr * hr, rel=0.015)


def test_a_box_turned_in_the_mesh_crs_is_meshed_inside_it_and_said(tmp_path, lonlat_tif, capsys):
    """A lon/lat box meshed in a CRS made for elsewhere (Europe's Lambert conic, 36° of
    longitude from its central meridian: the box turned ~29°) was refused as 'degenerate';
    it is meshed over the largest rectangle inside the box, with a warning giving the turn
    and the share of the box, every node inside it."""
    from pyproj import Transformer

    from terramesh.cli.main import main

    path, lon, lat, Z = lonlat_tif
    out = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "--crs", "ESRI:102014", "--bottom", "-3000", "-o", str(out), "--no-report", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["valid"]
    said = re.search(r"the box is turned (\d+)° in Europe_Lambert_Conformal_Conic: .* (\d+) % of its area", captured.err)
    assert said and 25 <= int(said[1]) <= 33 and 20 <= int(said[2]) <= 60, captured.err
    m = tm.read_mesh(out)
    lo, la = Transformer.from_crs("ESRI:102014", "EPSG:4326", always_xy=True).transform(m.points[:, 0], m.points[:, 1])
    assert lo.min() >= lon[0] and lo.max() <= lon[-1] and la.min() >= lat[-1] and la.max() <= lat[0]
    assert "in --crs Europe_Lambert_Conformal_Conic lengths over the box are off by up to" in captured.err


def test_a_crs_given_that_stretches_the_box_is_said(tmp_path, lonlat_tif, capsys):
    """--crs is the user's and kept, but one whose metres are not true over the box (Web
    Mercator at 38°N: 1/cos(latitude), 27 %) is said with its largest scale error, as the
    zone picked for a box too wide is; the box's own UTM zone is not."""
    import math

    from terramesh.cli.main import main

    path, lon, lat, Z = lonlat_tif
    for crs, warned in (("EPSG:3857", True), ("EPSG:32638", False)):
        assert (
            main(["mesh", str(path), "--crs", crs, "--bottom", "-3000", "-o", str(tmp_path / "m.vtu"), "--no-report", "--overwrite"]) == 0
        )
        err = capsys.readouterr().err
        said = re.search(r"lengths over the box are off by up to ([\d.]+) %", err)
        assert bool(said) == warned, err
        if warned:
            assert float(said[1]) == pytest.approx(100 * (1 / math.cos(math.radians(lat.max())) - 1), abs=0.3)


def test_explicit_crs_and_degrees_refused(lonlat_tif):
    path, *_ = lonlat_tif
    dem = tm.read_dem(path)
    grid = tm.to_grid(dem, crs="EPSG:32639", spacing=500.0)
    assert grid.crs.to_epsg() == 32639
    with pytest.raises(InputError, match="degrees"):
        tm.to_grid(dem, crs="EPSG:4326")


def test_crop_box_outside_or_beyond_raster(lonlat_tif):
    path, *_ = lonlat_tif
    dem = tm.read_dem(path)
    with pytest.raises(InputError, match="overlap"):
        tm.to_grid(dem, bbox=(10, 10, 11, 11))
    with pytest.raises(InputError, match="inside the raster"):
        tm.to_grid(dem, bbox=(46.0, 37.9, 46.5, 38.1), spacing=300)


def test_nodata_refused_with_count_and_box_then_filled(tmp_path, utm_tif):
    path, xc, yc, Z = utm_tif
    Zh = Z.copy()
    Zh[3:5, 6:8] = -9999.0
    holes = write_raster(tmp_path / "holes.tif", Zh, Affine(100, 0, 500_000, 0, -100, 4_200_000), "EPSG:32638", nodata=-9999.0)
    dem = tm.read_dem(holes)
    assert dem.nodata.sum() == 4
    with pytest.raises(InputError, match=r"4 nodata cells in x 500650..500750 m, y 4199550..4199650 m "):  # (not 4.19955e+06)
        tm.to_grid(dem)
    grid = tm.to_grid(dem, fill_nodata=True)
    assert np.all(np.isfinite(grid.z))
    # Cropping the holes away is fine without filling.
    tm.to_grid(dem, bbox=(xc[0], yc[2] + 1, xc[4], yc[0]), bbox_crs="raster")


def test_reprojection_touching_nodata_is_refused(tmp_path, lonlat_tif):
    path, lon, lat, Z = lonlat_tif
    Zh = Z.astype(np.float32).copy()
    Zh[15, 20] = np.nan
    p = write_raster(tmp_path / "h.tif", Zh, Affine(0.01, 0, 46.3, 0, -0.01, 38.15), "EPSG:4326", nodata=np.nan)
    with pytest.raises(InputError, match="1 nodata cells"):
        tm.to_grid(tm.read_dem(p), spacing=250.0)


def test_one_pixel_and_one_row_rasters_refused(tmp_path):
    one = write_raster(tmp_path / "one.tif", np.ones((1, 1), np.float32), Affine(100, 0, 5e5, 0, -100, 4e6), "EPSG:32638")
    with pytest.raises(InputError, match="at least 2 x 2"):
        tm.to_grid(tm.read_dem(one))
    row = write_raster(tmp_path / "row.tif", np.ones((1, 7), np.float32), Affine(100, 0, 5e5, 0, -100, 4e6), "EPSG:32638")
    with pytest.raises(InputError, match="at least 2 x 2"):
        tm.to_grid(tm.read_dem(row))


def test_corrupt_and_missing_files(tmp_path, utm_tif):
    path, *_ = utm_tif
    bad = tmp_path / "bad.tif"
    bad.write_bytes(path.read_bytes()[:300])
    with pytest.raises(InputError, match="GDAL"):
        tm.read_dem(bad)
    with pytest.raises(InputError, match="found nothing"):
        tm.read_dem(tmp_path / "nope.tif")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(InputError, match="corrupt"):
        tm.read_dem(junk)


@pytest.mark.parametrize("name,driver", [("plain.png", "PNG"), ("nogeo.tif", "GTiff")])
def test_a_raster_without_a_geotransform_is_refused_first_and_quietly(tmp_path, capfd, name, driver):
    """An image with no coordinates (a PNG, a GeoTIFF written without a geotransform) is
    refused in one line asking to georeference it — before the CRS is asked for (giving one
    would not help), on one machine and in tiles, nothing written and none of rasterio's
    NotGeoreferencedWarning (with its source line) on stderr."""
    import warnings

    import rasterio

    from terramesh.cli.main import main

    path = tmp_path / name
    with warnings.catch_warnings():  # (rasterio's own, writing it)
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path, "w", driver=driver, height=20, width=30, count=1, dtype="uint8") as d:
            d.write(np.arange(600, dtype=np.uint8).reshape(20, 30), 1)
    capfd.readouterr()
    for extra in ([], ["--src-crs", "EPSG:32638"], ["--tiles", "2", "2"]):
        out = tmp_path / ("m.pvtu" if extra[:1] == ["--tiles"] else "m.vtu")
        assert main(["mesh", str(path), "-o", str(out), "--no-report", *extra]) == 2
        err = capfd.readouterr().err
        assert err.startswith("terramesh: error: expected georeferenced pixels") and err.count("\n") == 1, err
        assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_a_netcdf_of_several_variables_and_gdal_names_of_one_raster(tmp_path, lonlat_tif, capsys):
    """A netCDF of two variables opened whole has no band: refused naming its subdatasets
    (it said 'no geotransform'). A subdataset name (``NETCDF:"f.nc":z``, also in a TOML file,
    relative to it) and a ``/vsizip/`` path are DEMs like any file — meshed exactly as the
    GeoTIFF of the same elevations, the provenance hashing the file on disk."""
    import zipfile

    from scipy.io import netcdf_file

    from terramesh.cli.main import main
    from terramesh.input.crs import sha256_file

    path, lon, lat, Z = lonlat_tif
    nc = tmp_path / "two.nc"
    f = netcdf_file(nc, "w")
    f.createDimension("lat", len(lat))
    f.createDimension("lon", len(lon))
    f.createVariable("lat", "d", ("lat",))[:] = lat[::-1]
    f.createVariable("lon", "d", ("lon",))[:] = lon
    f.createVariable("z", "f", ("lat", "lon"))[:] = Z.astype(np.float32)[::-1]
    f.createVariable("mask", "f", ("lat", "lon"))[:] = 1.0
    f.close()
    args = ["--bottom", "-3000", "--src-crs", "EPSG:4326", "--no-report", "--json", "-q"]
    assert main(["mesh", str(nc), "-o", str(tmp_path / "a.vtu"), *args]) == 2
    err = capsys.readouterr().err
    assert "found a container of 2 rasters" in err and f"netcdf:{nc}:z" in err.lower() and not (tmp_path / "a.vtu").exists()
    assert main(["mesh", str(path), "-o", str(tmp_path / "ref.vtu"), *args[:2], "--no-report", "--json", "-q"]) == 0
    ref = tm.read_mesh(tmp_path / "ref.vtu")
    toml = tmp_path / "run.toml"
    toml.write_text('dem = \'NETCDF:"two.nc":z\'\nsrc_crs = "EPSG:4326"\nbottom = -3000.0\n')
    with zipfile.ZipFile(tmp_path / "dem.zip", "w") as z:
        z.write(path, "ll.tif")
    for k, run in enumerate(
        [
            [f'NETCDF:"{nc}":z', *args],
            ["--config", str(toml), "--no-report", "--json", "-q"],
            [f"/vsizip/{tmp_path}/dem.zip/ll.tif", *args[:2], "--no-report", "--json", "-q"],
        ]
    ):
        out = tmp_path / f"m{k}.vtu"
        assert main(["mesh", *run[:1], "-o", str(out), *run[1:]] if run[0] != "--config" else ["mesh", *run, "-o", str(out)]) == 0
        capsys.readouterr()
        m = tm.read_mesh(out)
        np.testing.assert_array_equal(m.tets, ref.tets)
        np.testing.assert_allclose(m.points, ref.points, rtol=0, atol=1e-6)
        assert m.meta["source_sha256"] == sha256_file(nc if k < 2 else tmp_path / "dem.zip")


def test_esri_ascii_and_srtm_hgt_through_gdal(tmp_path, utm_tif):
    path, xc, yc, Z = utm_tif
    asc = write_raster(tmp_path / "dem.asc", Z, Affine(100, 0, 500_000, 0, -100, 4_200_000), "EPSG:32638", driver="AAIGrid")
    g = tm.to_grid(tm.read_dem(asc))
    np.testing.assert_allclose(g.z[:, -1], Z[0, :], atol=1e-3)
    # SRTM .hgt: 1° tile named by its SW corner, 3601 or 1201 samples; build a 1201 tile.
    n = 1201
    lat, lon = np.meshgrid(np.linspace(39, 38, n), np.linspace(46, 47, n), indexing="ij")
    hz = (1000 + 500 * np.sin(lat * 7) * np.cos(lon * 5)).astype(np.int16)
    d = 1.0 / (n - 1)
    hgt = write_raster(tmp_path / "N38E046.hgt", hz, Affine(d, 0, 46 - d / 2, 0, -d, 39 + d / 2), "EPSG:4326", driver="SRTMHGT")
    dem = tm.read_dem(hgt)
    assert dem.shape == (n, n) and dem.crs.to_epsg() == 4326
    g = tm.to_grid(dem, bbox=(46.2, 38.2, 46.4, 38.4), spacing=500.0)
    assert g.crs.to_epsg() == 32638 and g.z.min() > 400


@needs_data
def test_gmt_grd_needs_src_crs_and_reads_with_it():
    with pytest.raises(InputError, match="--src-crs"):
        tm.read_dem(ETOPO2_GRD)
    dem = tm.read_dem(ETOPO2_GRD, src_crs="EPSG:4326")
    assert dem.shape == (781, 1261)
    g = tm.to_grid(dem, bbox=(46.0, 37.9, 46.6, 38.3), spacing=2000.0)
    tif = tm.to_grid(tm.read_dem(ETOPO2_TIF), bbox=(46.0, 37.9, 46.6, 38.3), spacing=2000.0)
    # The GeoTIFF is a clip of the same grid: same values after the same resampling.
    np.testing.assert_allclose(g.z, tif.z, atol=1e-3)
    with pytest.raises(InputError, match="agree with the CRS stored"):
        tm.read_dem(ETOPO2_TIF, src_crs="EPSG:32638")


def test_npz_with_coordinates_both_orientations(tmp_path):
    x = 500_000 + 50.0 * np.arange(6)
    y = 4_000_000 + 50.0 * np.arange(4)
    z = (x[None, :] - x[0]) * 0.01 + (y[:, None] - y[0]) * 0.1  # (len(y), len(x))
    np.savez(tmp_path / "a.npz", x=x, y=y, z=z, crs="EPSG:32638")
    np.savez(tmp_path / "b.npz", x=x[::-1], y=y[::-1], z=z[::-1, ::-1], crs="EPSG:32638")
    ga, gb = (tm.to_grid(tm.read_dem(tmp_path / n)) for n in ("a.npz", "b.npz"))
    for g in (ga, gb):
        np.testing.assert_array_equal(g.x, x)
        np.testing.assert_array_equal(g.y, y)
        np.testing.assert_allclose(g.z, z.T)
    np.savez(tmp_path / "c.npz", x=x, y=y, z=z)
    with pytest.raises(InputError, match="CRS"):
        tm.read_dem(tmp_path / "c.npz")
    np.save(tmp_path / "d.npy", z)
    with pytest.raises(InputError, match="coordinates"):
        tm.read_dem(tmp_path / "d.npy")


def test_matplotlib_sample_layout():
    from terramesh.demo import DEMO_CRS, demo_dem_path

    dem = tm.read_dem(demo_dem_path(), src_crs=DEMO_CRS)
    assert dem.shape == (344, 403)
    x, y = dem.pixel_centres()
    assert abs(x[0] - (-84.41375 + 0.000833333 / 2)) < 1e-6
    assert abs(y[0] - (36.73291667 - 0.000833333 / 2)) < 1e-6  # row 0 is north
    import matplotlib.cbook as cbook

    raw = cbook.get_sample_data("jacksboro_fault_dem.npz")["elevation"]
    np.testing.assert_array_equal(dem.values, raw)


def _points_csv(tmp_path, header=True, n=400, seed=1):
    rng = np.random.default_rng(seed)
    x = 500_000 + rng.uniform(0, 5000, n)
    y = 4_100_000 + rng.uniform(0, 3000, n)
    corners = np.array([[500_000, 4_100_000], [505_000, 4_100_000], [505_000, 4_103_000], [500_000, 4_103_000]])
    x = np.concatenate([x, corners[:, 0]])
    y = np.concatenate([y, corners[:, 1]])
    z = 800 + 0.02 * (x - 500_000) - 0.01 * (y - 4_100_000)
    p = tmp_path / "pts.csv"
    lines = (["easting,northing,elevation"] if header else []) + [f"{a},{b},{c}" for a, b, c in zip(x, y, z, strict=True)]
    p.write_text("\n".join(lines) + "\n")
    return p


def test_a_gridded_xyz_is_read_as_the_raster_it_is(tmp_path, lonlat_tif, capsys):
    """Control points on every node of a regular lattice — a gridded XYZ as GDAL or GMT's
    grd2xyz write it, here shuffled and rounded to six decimals — need no --spacing: they are
    that raster, meshed through the CLI exactly as its GeoTIFF (points and tets). A lattice
    with one node missing, or scattered points, still need --spacing."""
    from terramesh.cli.main import main

    path, lon, lat, Z = lonlat_tif
    LON, LAT = np.meshgrid(lon, lat)
    rows = np.column_stack([LON.ravel(), LAT.ravel(), Z.ravel().astype(np.float32)])
    rows = rows[np.random.default_rng(3).permutation(len(rows))]
    xyz = tmp_path / "grid.xyz"
    xyz.write_text("".join(f"{a:.6f} {b:.6f} {c:.3f}\n" for a, b, c in rows))
    grid = tm.to_grid(tm.read_points(xyz, src_crs="EPSG:4326"))
    expect = tm.to_grid(tm.read_dem(path))
    np.testing.assert_allclose(grid.x, expect.x, rtol=0, atol=1e-3)
    np.testing.assert_allclose(grid.z, expect.z, rtol=0, atol=2e-3)
    args = ["--bottom", "-3000", "--no-report", "--json", "-q"]
    assert main(["mesh", str(xyz), "--src-crs", "EPSG:4326", "-o", str(tmp_path / "p.vtu"), *args]) == 0
    assert main(["mesh", str(path), "-o", str(tmp_path / "r.vtu"), *args]) == 0
    a, b = tm.read_mesh(tmp_path / "p.vtu"), tm.read_mesh(tmp_path / "r.vtu")
    np.testing.assert_array_equal(a.tets, b.tets)
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=2e-3)
    capsys.readouterr()
    gap = tmp_path / "gap.xyz"
    gap.write_text("".join(f"{a:.6f} {b:.6f} {c:.3f}\n" for a, b, c in rows[1:]))
    assert main(["mesh", str(gap), "--src-crs", "EPSG:4326", "-o", str(tmp_path / "g.vtu"), *args]) == 2
    assert "expected --spacing" in capsys.readouterr().err
    assert not (tmp_path / "g.vtu").exists()
    with pytest.raises(InputError, match="expected --spacing"):
        tm.to_grid(tm.read_points(_points_csv(tmp_path), src_crs="EPSG:32638"))


def test_control_points_linear_reproduces_a_plane(tmp_path):
    p = _points_csv(tmp_path)
    pts = tm.read_points(p, src_crs="EPSG:32638")
    g = tm.to_grid(pts, spacing=250.0)
    X, Y = np.meshgrid(g.x, g.y, indexing="ij")
    np.testing.assert_allclose(g.z, 800 + 0.02 * (X - 500_000) - 0.01 * (Y - 4_100_000), atol=1e-6)
    for method in ("cubic", "thin_plate"):
        gm = tm.to_grid(pts, spacing=250.0, method=method)
        np.testing.assert_allclose(gm.z, g.z, atol=1e-3)


def test_control_points_refuse_extrapolation_and_need_crs(tmp_path):
    p = _points_csv(tmp_path)
    with pytest.raises(InputError, match="CRS"):
        tm.read_points(p)
    pts = tm.read_points(p, src_crs="EPSG:32638")
    with pytest.raises(InputError, match="convex hull"):
        tm.to_grid(pts, spacing=250.0, bbox=(499_000, 4_099_000, 506_000, 4_104_000), bbox_crs="EPSG:32638")
    with pytest.raises(InputError, match="spacing"):
        tm.to_grid(pts)


def test_control_points_file_errors(tmp_path):
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3\n4 five 6\n")
    with pytest.raises(InputError, match="line 2"):
        tm.read_points(bad, src_crs="EPSG:32638")
    dup = tmp_path / "dup.xyz"
    dup.write_text("0 0 1\n10 0 1\n0 10 1\n0 0 2\n")
    with pytest.raises(InputError, match="differing z"):
        tm.to_grid(tm.read_points(dup, src_crs="EPSG:32638"), spacing=1.0)
    # A header naming no x/y/z column was a RuntimeError traceback (a StopIteration inside
    # a generator); four columns without a header were read as the first three; columns that
    # cannot be lon/lat in a geographic CRS went on to a confusing UTM-domain error.
    unnamed = tmp_path / "abc.csv"
    unnamed.write_text("a,b,c\n1,2,3\n4,5,6\n")
    with pytest.raises(InputError, match=r"header naming x .* found columns \['a', 'b', 'c'\]"):
        tm.read_points(unnamed, src_crs="EPSG:32638")
    four = tmp_path / "four.csv"
    four.write_text("1,46.1,38.1,1200\n2,46.2,38.3,1300\n")
    with pytest.raises(InputError, match="expected three columns x y z .* found 4 on line 1"):
        tm.read_points(four, src_crs="EPSG:4326")
    four.write_text("id,lon,lat,elevation\n1,46.1,38.1,1200\n2,46.2,38.3,1300\n3,46.4,38.2,1250\n")
    assert np.array_equal(tm.read_points(four, src_crs="EPSG:4326").xyz, [[46.1, 38.1, 1200], [46.2, 38.3, 1300], [46.4, 38.2, 1250]])
    swapped = tmp_path / "metres.csv"
    swapped.write_text("x,y,z\n456855,4101621,1000\n466855,4111621,1100\n461855,4121621,1050\n")
    with pytest.raises(InputError, match="expected longitudes and latitudes for WGS 84 .* x 456855 .. 466855"):
        tm.read_points(swapped, src_crs="EPSG:4326")


def test_control_points_in_every_separator_and_decimal_comma(tmp_path):
    """Semicolons with decimal commas (the CSV of locales that write 456855,5) read the same
    numbers as commas, tabs or spaces with decimal points; any separator at once had split
    "456855,5;4101621,25;1000,5" into 456855, 5, 4101621 — points not in the file."""
    xyz = [[456855.5, 4101621.25, 1000.5], [466855.0, 4111621.0, 1100.0], [461855.75, 4121621.5, 1050.25]]
    texts = {
        "comma.csv": "x,y,z\n" + "".join(f"{a},{b},{c}\n" for a, b, c in xyz),
        "semi.csv": "x;y;z\n" + "".join(f"{a};{b};{c}\n".replace(".", ",") for a, b, c in xyz),
        "semi_point.csv": "".join(f"{a} ; {b} ; {c}\n" for a, b, c in xyz),
        "tabs.xyz": "".join(f"{a}\t{b}\t{c}\n" for a, b, c in xyz),
        "spaces.xyz": "".join(f"  {a}   {b} {c}\n" for a, b, c in xyz),
    }
    for name, text in texts.items():
        (tmp_path / name).write_text(text)
        assert np.array_equal(tm.read_points(tmp_path / name, src_crs="EPSG:32638").xyz, xyz), name
    (tmp_path / "mixed.xyz").write_text("456855,5 4101621,25 1000,5\n")  # (decimal commas, no semicolons: refused, not split)
    with pytest.raises(InputError, match="line 1"):
        tm.read_points(tmp_path / "mixed.xyz", src_crs="EPSG:32638")


def test_projected_feet_input_goes_to_utm(tmp_path):
    # A DEM in a US State Plane CRS in US survey feet (EPSG:2272, Pennsylvania South).
    ft = write_raster(
        tmp_path / "ft.tif", np.full((20, 30), 300.0, np.float32), Affine(328.0, 0, 2_600_000, 0, -328.0, 250_000), "EPSG:2272"
    )
    with pytest.raises(InputError, match="--z-unit"):  # (its heights' unit: not guessed)
        tm.read_dem(ft)
    g = tm.to_grid(tm.read_dem(ft, z_unit="us-ft"), spacing=200.0)
    assert g.crs.to_epsg() == 32618  # ~ -76.x E -> UTM 18N
    assert np.allclose(g.z, 300.0 * 1200 / 3937)
    with pytest.raises(InputError, match="metre"):
        tm.to_grid(tm.read_dem(ft, z_unit="us-ft"), crs="EPSG:2272")


def test_too_big_for_memory_is_refused_before_allocating():
    from terramesh.pipeline import _check_size

    with pytest.raises(InputError, match="fits in memory"):
        _check_size(3 * 10**11, 10**11)
    _check_size(60_000, 12_000)


def test_fill_nodata_on_an_all_nodata_raster_is_refused(tmp_path, capsys):
    # Nothing to fill from: --fill-nodata must not invent a flat surface (exit 2, no file).
    from terramesh.cli.main import main

    Z = np.full((8, 9), -9999.0)
    path = write_raster(tmp_path / "empty.tif", Z, Affine(100, 0, 500_000, 0, -100, 4_200_000), "EPSG:32638", nodata=-9999.0)
    with pytest.raises(InputError, match="all nodata"):
        tm.to_grid(tm.read_dem(path), fill_nodata=True)
    out = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "--fill-nodata", "-o", str(out), "-q", "--no-report"]) == 2
    assert "all nodata" in capsys.readouterr().err and not out.exists()


def test_elevations_beyond_earths_range_are_refused_unless_asked(tmp_path, capsys, utm_tif):
    # A 1e9 m spike (a nodata value left unmasked, or the wrong units) is not called VALID: it
    # is refused with the range found (exit 2, no file); --any-elevation meshes it, and the
    # quality measures survive the scale (no overflow warning; the smallest angle is the one
    # double precision gives).
    import warnings

    from terramesh.cli.main import main

    path, *_ = utm_tif
    dem = tm.read_dem(path)
    Z = dem.values.copy()
    Z[3, 4] = 1e9
    spike = write_raster(tmp_path / "spike.tif", Z, dem.transform, "EPSG:32638")
    out = tmp_path / "m.vtu"
    assert main(["mesh", str(spike), "--depth", "2000", "-o", str(out), "-q", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert "expected elevations within Earth's range" in err and "1e+09" in err and not out.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = tm.build_mesh(tm.MeshConfig(dem=str(spike), depth=2000.0, any_elevation=True, output=(str(out),)))
    q = res.report.stats["quality"]
    m = res.mesh
    P = m.points[m.tets]
    exact = tm.check.quality.tet_quality(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0], dtype=np.float64)[0].min()
    assert res.report.valid and q["min_dihedral_deg"] == pytest.approx(float(exact), rel=1e-3, abs=1e-12)


@pytest.mark.parametrize(
    "transform, crs, says",
    [
        ((0.01, 0, 46.0, 0, -0.01, 38.5), "EPSG:32638", "look like longitude/latitude"),
        ((100, 0, 500_000, 0, -100, 4_200_000), "EPSG:4326", "look like projected metres"),
    ],
)
def test_coordinates_that_cannot_be_in_the_declared_units_are_refused(tmp_path, transform, crs, says):
    # Degrees declared metric made a 0.01 m spacing and 62,508 layers; metres declared as
    # degrees lie off the globe: both refused at once, naming the likely cause.
    from affine import Affine
    from conftest import write_raster

    from terramesh.errors import InputError
    from terramesh.input.dem import read_dem

    path = write_raster(tmp_path / "d.tif", np.full((40, 50), 1000, np.float32), Affine(*transform), None)
    with pytest.raises(InputError, match=says):
        read_dem(path, src_crs=crs)


def _raster_with_unit(path, z, unit):
    import rasterio
    from affine import Affine

    prof = dict(
        driver="GTiff",
        height=z.shape[0],
        width=z.shape[1],
        count=1,
        dtype="float32",
        crs="EPSG:32638",
        transform=Affine(100, 0, 500_000, 0, -100, 4_200_000),
    )
    with rasterio.open(path, "w", **prof) as d:
        d.write(z.astype(np.float32), 1)
        if unit:
            d.set_band_unit(1, unit)
    return path


def test_elevation_units_are_read_converted_or_refused(tmp_path, caplog):
    # A DEM in feet (GDAL band unit "ft") is converted to metres and said; an unknown unit is
    # refused; --z-unit overrides the band's; relief beyond the extent is warned of.
    import logging

    from terramesh.errors import InputError
    from terramesh.input.dem import read_dem

    z = 1000.0 + 3000.0 * np.random.default_rng(0).random((40, 50))
    ft = _raster_with_unit(tmp_path / "ft.tif", z, "ft")
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        d = read_dem(ft)
    assert np.allclose(d.values, z.astype(np.float32) * 0.3048) and d.meta["z_unit"] == "ft"
    assert any("converted to metres" in r.getMessage() for r in caplog.records)
    assert np.allclose(read_dem(ft, z_unit="m").values, z.astype(np.float32))
    with pytest.raises(InputError, match="'fathoms'"):
        read_dem(_raster_with_unit(tmp_path / "f.tif", z, "fathoms"))
    with pytest.raises(InputError, match="--z-unit 'parsec'"):
        read_dem(ft, z_unit="parsec")
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        # 7.8 km of relief across 5 km (a 78 m hill in centimetres, with no unit said): warned
        read_dem(_raster_with_unit(tmp_path / "cm.tif", (z - 1000.0) * 2.6, None))
    assert any("check their unit" in r.getMessage() for r in caplog.records)


def test_heights_in_a_crs_of_feet_are_not_guessed(tmp_path, capsys):
    """A band that names no unit in a CRS of feet (a US state-plane DEM, whose heights are
    feet as a rule) is refused through the CLI, nothing written, until --z-unit says; a
    compound CRS's vertical axis (NAVD88 height (ftUS)) gives the unit, and the mesh keeps
    the horizontal CRS only (its heights are metres)."""
    import rasterio

    from terramesh.cli.main import main

    rows, cols = 12, 16
    z = (300.0 + 20.0 * np.add.outer(np.sin(np.arange(rows) / 3.0), np.arange(cols) / 4.0)).astype(np.float32)

    def dem(name, crs, x0, y0, d):
        prof = dict(driver="GTiff", height=rows, width=cols, count=1, dtype="float32", crs=crs, transform=Affine(d, 0, x0, 0, -d, y0))
        with rasterio.open(tmp_path / name, "w", **prof) as f:
            f.write(z, 1)
        return str(tmp_path / name)

    common = ["--depth", "2000", "--lattice", "uniform", "--layers", "3", "--no-report", "--json"]
    plane = dem("plane.tif", "EPSG:2227", 6_050_000.0, 2_120_000.0, 100.0)  # NAD83 / California zone 3 (ftUS)
    assert main(["mesh", plane, "-o", str(tmp_path / "a.vtu"), *common]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "found none" in err and "US survey foot" in err and "--z-unit" in err, err
    assert not (tmp_path / "a.vtu").exists()
    assert main(["mesh", plane, "-o", str(tmp_path / "a.vtu"), "--z-unit", "us-ft", *common]) == 0
    hi = tm.read_mesh(tmp_path / "a.vtu").points[:, 2].max()  # (regridded in UTM: within the converted heights)
    assert 0.9 * z.max() * 1200 / 3937 < hi <= z.max() * 1200 / 3937 + 1e-9
    capsys.readouterr()
    for vertical, factor in (("6360", 1200 / 3937), ("5703", 1.0)):  # NAVD88 height (ftUS) / (m)
        out = tmp_path / f"c{vertical}.vtu"
        assert main(["mesh", dem(f"c{vertical}.tif", f"EPSG:32610+{vertical}", 565_000.0, 4_184_000.0, 30.0), "-o", str(out), *common]) == 0
        capsys.readouterr()
        m = tm.read_mesh(out)
        assert m.crs.to_epsg() == 32610 and not m.crs.is_compound
        assert np.isclose(m.points[:, 2].max(), z.max() * factor, rtol=1e-6)


def test_control_points_and_npz_heights_take_z_unit_too(tmp_path, capsys):
    """--z-unit was refused for control points and ignored for a .npz DEM; both now read z in
    it (converted, said), and points in a CRS of feet are refused without it, as a raster."""
    from terramesh.cli.main import main

    rng = np.random.default_rng(3)
    x, y = 500_000 + 2000 * rng.random(200), 4_100_000 + 2000 * rng.random(200)
    z = 1000 + 0.1 * (x - 500_000) + 50 * np.sin((y - 4_100_000) / 300)
    csv = tmp_path / "p.csv"
    np.savetxt(csv, np.column_stack([x, y, z]), delimiter=",", header="x,y,z", comments="")
    common = [
        "--src-crs",
        "EPSG:32638",
        "--spacing",
        "200",
        "--depth",
        "2000",
        "--lattice",
        "uniform",
        "--layers",
        "3",
        "--no-report",
    ]
    assert main(["mesh", str(csv), "-o", str(tmp_path / "m.vtu"), *common]) == 0
    capsys.readouterr()
    assert main(["mesh", str(csv), "-o", str(tmp_path / "f.vtu"), "--z-unit", "ft", *common]) == 0
    assert "converted to metres" in capsys.readouterr().err
    zm, zf = (tm.read_mesh(tmp_path / f).points[:, 2].max() for f in ("m.vtu", "f.vtu"))
    assert np.isclose(zf, 0.3048 * zm, rtol=1e-9)
    feet = [a if a != "EPSG:32638" else "EPSG:2227" for a in common]  # (the same numbers as ftUS: refused, not guessed)
    assert main(["mesh", str(csv), "-o", str(tmp_path / "g.vtu"), *feet]) == 2
    assert "--z-unit" in capsys.readouterr().err and not (tmp_path / "g.vtu").exists()
    npz = tmp_path / "d.npz"
    gx, gy = 500_000 + 100.0 * np.arange(12), 4_100_000 + 100.0 * np.arange(9)
    np.savez(npz, x=gx, y=gy, z=1000 + np.add.outer(np.arange(9), np.arange(12)) * 10.0, crs="EPSG:32638")
    npz_common = ["--depth", "2000", "--lattice", "uniform", "--layers", "3", "--no-report", "-q"]
    assert main(["mesh", str(npz), "-o", str(tmp_path / "n.vtu"), "--z-unit", "km", *npz_common]) == 2  # (10,000 km high: off the Earth)
    assert "Earth" in capsys.readouterr().err
    assert main(["mesh", str(npz), "-o", str(tmp_path / "n.vtu"), "--z-unit", "ft", *npz_common]) == 0
    assert np.isclose(tm.read_mesh(tmp_path / "n.vtu").points[:, 2].max(), 0.3048 * (1000 + 190.0), rtol=1e-12)


def test_longitudes_past_180_and_across_the_antimeridian(tmp_path, capsys):
    """A raster in 0..360 longitudes (200-201 E) and one across the antimeridian (179.5-180.5 E)
    mesh as the same raster on -180..180 meridians 3 degrees west of their zone's central
    meridian (a box centre of lon 200.5 was refused as outside the UTM domain; then every node
    as beyond the raster, and GDAL's warper sampled none); a --bbox in either convention, or
    W > E across the antimeridian, crops the same grid."""
    from conftest import write_raster

    from terramesh.cli.main import main

    z = (1000 + np.add.outer(40 * np.sin(np.arange(30) / 5.0), 3.0 * np.arange(40))).astype(np.float32)
    common = ["--depth", "3000", "--lattice", "uniform", "--layers", "3", "--no-report", "-q"]

    def mesh(name, west, north, *extra):
        dem = write_raster(tmp_path / f"{name}.tif", z, Affine(0.02, 0, west, 0, -0.02, north), "EPSG:4326")
        assert main(["mesh", str(dem), "-o", str(tmp_path / f"{name}.vtu"), *common, *extra]) == 0, capsys.readouterr().err
        return tm.read_mesh(tmp_path / f"{name}.vtu")

    for (name, west), (name0, west0) in ((("e360", 200.0), ("w160", -160.0)), (("across", 179.6), ("zero", -0.4))):
        a, b = mesh(name, west, -16.0), mesh(name0, west0, -16.0)
        assert np.array_equal(a.tets, b.tets)
        d = a.points - b.points
        d[:, 0] -= np.median(d[:, 0])  # (zones differ: the same offset from their central meridians)
        assert np.abs(d).max() < 1e-6, np.abs(d).max()
    box = mesh("b0", 200.0, -16.0, "--bbox", "200.2", "-16.5", "200.6", "-16.1")
    np.testing.assert_array_equal(mesh("b1", 200.0, -16.0, "--bbox", "-159.8", "-16.5", "-159.4", "-16.1").points, box.points)
    # a horizon raster in 0..360 under a DEM on -180..180 meridians (sampled by the same rule)
    horizon = write_raster(
        tmp_path / "h360.tif", np.full((34, 44), -1500.0, np.float32), Affine(0.02, 0, 199.96, 0, -0.02, -15.96), "EPSG:4326"
    )
    dem = write_raster(tmp_path / "w.tif", z, Affine(0.02, 0, -160.0, 0, -0.02, -16.0), "EPSG:4326")
    layers = ["--layer", f"sed={horizon}", "--layer", "basement=-4000"]
    assert main(["mesh", str(dem), "-o", str(tmp_path / "lay.vtu"), *layers, "--no-report", "-q"]) == 0, capsys.readouterr().err
    assert len(np.unique(tm.read_mesh(tmp_path / "lay.vtu").materials)) == 2
    across = mesh("c0", 179.6, -16.0, "--bbox", "179.8", "-16.5", "180.2", "-16.1")
    np.testing.assert_array_equal(mesh("c1", 179.6, -16.0, "--bbox", "179.8", "-16.5", "-179.8", "-16.1").points, across.points)


def test_a_packed_dem_is_read_with_its_scale_and_offset(tmp_path):
    """A uint16 band of decimetres above -500 m (GDAL scale 0.1, offset -500, nodata 0): read
    raw it was 14,602..16,870 m; the heights are raw * scale + offset, and its nodata stays
    nodata (not -500 m)."""
    import rasterio

    from terramesh.input.dem import read_dem

    z = 1000 + np.add.outer(40 * np.sin(np.arange(30) / 5.0), 3.0 * np.arange(40))
    raw = np.round((z + 500.0) / 0.1).astype(np.uint16)
    raw[0, 0] = 0
    prof = dict(driver="GTiff", height=30, width=40, count=1, dtype="uint16", crs="EPSG:32638", nodata=0)
    with rasterio.open(tmp_path / "packed.tif", "w", transform=Affine(100, 0, 500_000, 0, -100, 4_200_000), **prof) as d:
        d.write(raw, 1)
        d.scales, d.offsets = (0.1,), (-500.0,)
    dem = read_dem(tmp_path / "packed.tif")
    assert dem.nodata[0, 0] and dem.nodata.sum() == 1
    np.testing.assert_allclose(dem.values[~dem.nodata], (raw * 0.1 - 500.0)[~dem.nodata], rtol=0, atol=1e-9)
    assert np.abs(dem.values[~dem.nodata] - z[~dem.nodata]).max() <= 0.05 + 1e-9


def test_random_control_points_mesh_by_default_on_the_largest_box_inside_their_hull(tmp_path, caplog):
    # By default the grid box was the points' bounding box, whose corners lie outside their
    # hull, and random points were refused; now the box is the largest rectangle inside the
    # hull (said), and every node is interpolated, none extrapolated.
    import logging

    import shapely

    from terramesh.input.grid import inner_rectangle

    rng = np.random.default_rng(7)
    xy = rng.random((300, 2)) * 10_000 + [500_000, 4_200_000]
    z = 1000 + 100 * np.sin(xy[:, 0] / 1000)
    pts = tmp_path / "p.csv"
    np.savetxt(pts, np.column_stack([xy, z]), delimiter=",", header="x,y,z", comments="")
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        res = tm.build_mesh(tm.MeshConfig(dem=str(pts), src_crs="EPSG:32638", spacing=250.0, depth=2000.0))
    assert res.report.valid and any("inside the control points' hull" in r.getMessage() for r in caplog.records)
    g = res.grid
    hull = shapely.convex_hull(shapely.MultiPoint(xy))
    corners = shapely.points([[g.x[0], g.y[0]], [g.x[-1], g.y[0]], [g.x[0], g.y[-1]], [g.x[-1], g.y[-1]]])
    assert shapely.contains(hull, corners).all()
    w, s, e, n = inner_rectangle(xy)
    assert (e - w) * (n - s) > 0.6 * hull.area  # a large share of the hull, not a sliver of it


def test_a_box_wider_than_its_utm_zone_is_said(tmp_path, caplog, monkeypatch):
    # The default UTM zone of the box centre keeps |k - 1| <= 0.1 % inside its 6° zone; a
    # lon/lat DEM 20° wide stretches it by over 1 % at its edges: said, with the
    # figure (the point scale of a transverse Mercator at its edges, checked here against
    # the spherical formula k0 / sqrt(1 - (cos lat sin dlon)²)); the study area's clip is not.
    import logging

    from pyproj import CRS

    from terramesh.input.crs import MAX_SCALE_ERROR, scale_error

    monkeypatch.setattr(logging.getLogger("terramesh"), "propagate", True)  # (a CLI run in this worker turns it off
    monkeypatch.setattr(logging.getLogger("terramesh"), "handlers", [])  # and leaves its handler on a closed stream)
    lon = 40.0 + 0.25 * (np.arange(81) + 0.5)  # 40..60 E: zone 39 (centre 50 E, central meridian 51 E)
    lat = 40.0 - 0.25 * (np.arange(20) + 0.5)  # 35..40 N
    Z = 1000.0 + 10.0 * np.add.outer(np.arange(20), np.arange(81))
    path = write_raster(tmp_path / "wide.tif", Z.astype(np.float32), Affine(0.25, 0, 40.0, 0, -0.25, 40.0), "EPSG:4326")
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        g = tm.to_grid(tm.read_dem(path))
    assert g.crs.to_epsg() == 32639
    b = np.cos(np.radians(lat.min())) * np.sin(np.radians(lon.min() - 51.0))
    err = scale_error(CRS.from_epsg(32639), (lon.min(), lat.min(), lon.max(), lat.max()), CRS.from_epsg(4326))
    assert abs(err - (0.9996 / np.sqrt(1.0 - b * b) - 1.0)) < 1e-2 * err and err > 0.01  # (the ellipsoid: within 1 %)
    assert f"lengths are off by up to {100 * err:.1f} % at its edges" in caplog.text and "--crs" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="terramesh"):
        tm.to_grid(tm.read_dem(path), bbox=(49.0, 36.0, 53.0, 39.0))  # inside the zone
    assert "wider than a UTM zone" not in caplog.text
    # the line (README: past 0.15 %): 4.6° west of zone 39's meridian at 35.2° N ~0.17 %, 4° ~0.12 %
    for west, said in ((46.4, True), (47.0, False)):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="terramesh"):
            tm.to_grid(tm.read_dem(path), bbox=(west, 35.2, 51.0, 39.0))
        assert ("wider than a UTM zone" in caplog.text) == said, west
    assert scale_error(CRS.from_epsg(32638), (44.5, 37.0, 48.5, 39.25), CRS.from_epsg(4326)) < MAX_SCALE_ERROR


def test_a_raster_of_several_bands_needs_band(tmp_path, capsys, utm_tif):
    # A two-band raster (an RGB hillshade's red would pass as elevations) was read from its
    # first band without a word: refused, --band N picks one (single machine and tiled), and
    # a horizon raster of several bands is refused with what to do (--band is the DEM's).
    import rasterio

    from terramesh.cli.main import main

    path, _, _, Z = utm_tif
    with rasterio.open(path) as src:
        profile = dict(src.profile, count=2)
        z = src.read(1)
    two = tmp_path / "two.tif"
    with rasterio.open(two, "w", **profile) as dst:
        dst.write(np.stack([z, z + 100.0]))
    common = ["--lattice", "uniform", "--layers", "3", "--depth", "2000", "--no-report"]
    assert main(["mesh", str(two), "-o", str(tmp_path / "a.vtu"), *common]) == 2
    assert "expected a one-band elevation raster at" in capsys.readouterr().err and not (tmp_path / "a.vtu").exists()
    assert main(["mesh", str(two), "--band", "3", "-o", str(tmp_path / "a.vtu"), *common]) == 2
    assert "expected band 1..2" in capsys.readouterr().err
    assert main(["mesh", str(two), "--band", "2", "-o", str(tmp_path / "b.vtu"), *common]) == 0
    assert main(["mesh", str(path), "-o", str(tmp_path / "c.vtu"), *common]) == 0
    b, c = tm.read_mesh(tmp_path / "b.vtu"), tm.read_mesh(tmp_path / "c.vtu")
    assert b.points[:, 2].max() == pytest.approx(c.points[:, 2].max() + 100.0)  # band 2, not band 1
    assert main(["mesh", str(two), "--tiles", "2", "1", "--workers", "1", "-o", str(tmp_path / "t.pvtu"), *common]) == 2
    assert "expected a one-band elevation raster at" in capsys.readouterr().err
    layered = ["--bottom", "-3000", "--layer", f"upper={two}", "--layer", "lower", "--no-report"]
    assert main(["mesh", str(path), "-o", str(tmp_path / "d.vtu"), *layered]) == 2
    assert "one-band raster for the base of layer 'upper' (raster)" in capsys.readouterr().err


def test_a_crop_box_reads_only_its_window_and_grids_the_same(tmp_path, monkeypatch, capsys):
    """With --bbox only the pixels the crop can touch are read (a 60,000² GeoTIFF read whole —
    27 GB — for a 500² box), widened by the resampling kernel at the grid's spacing: the grid is
    the one the whole raster gives, node for node, in every path — pixel centres in the raster's
    CRS, lon/lat to UTM at the native spacing, cubic at 3 pixels, a raster in 0..360 cropped in
    -180..180 — and a box reaching beyond the raster is refused alike. Without --bbox a raster
    too big for the memory is refused before it is read."""
    from conftest import write_raster

    from terramesh import pipeline
    from terramesh.cli.main import main

    rng = np.random.default_rng(5)
    z = (1500 + np.cumsum(rng.normal(0, 8, (120, 150)), axis=1)).astype(np.float32)
    utm = write_raster(tmp_path / "utm.tif", z, Affine(90.0, 0, 500_000, 0, -90.0, 4_230_000), "EPSG:32638")
    ll = write_raster(tmp_path / "ll.tif", z, Affine(0.01, 0, 46.0, 0, -0.01, 38.6), "EPSG:4326")
    e360 = write_raster(tmp_path / "e360.tif", z, Affine(0.01, 0, 200.0, 0, -0.01, -16.0), "EPSG:4326")
    cases = [
        (utm, {"bbox": (503_000, 4_222_000, 508_000, 4_226_000), "bbox_crs": "raster"}),
        (ll, {"bbox": (46.3, 38.0, 46.8, 38.3)}),
        (ll, {"bbox": (46.3, 38.0, 46.8, 38.3), "spacing": 2700.0, "resampling": "cubic"}),
        (e360, {"bbox": (-159.6, -16.9, -159.1, -16.5)}),
    ]
    whole = pipeline._crop_window
    for dem, extra in cases:
        cfg = tm.MeshConfig(dem=str(dem), output=["x.vtu"], **extra)
        part = pipeline.read_source(cfg)
        assert part.shape[0] * part.shape[1] < 0.5 * z.size and part.meta["window"]  # (only the window read)
        monkeypatch.setattr(pipeline, "_crop_window", lambda config: None)
        full = pipeline.read_source(cfg)
        monkeypatch.setattr(pipeline, "_crop_window", whole)
        a, b = pipeline.grid_for(cfg, part), pipeline.grid_for(cfg, full)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.z, b.z)
    beyond = ["mesh", str(ll), "--bbox", "45.9", "38.0", "46.5", "38.3", "-o", str(tmp_path / "o.vtu"), "--no-report", "-q"]
    assert main(beyond) == 2
    windowed = capsys.readouterr().err
    monkeypatch.setattr(pipeline, "_crop_window", lambda config: None)
    assert main(beyond) == 2
    assert capsys.readouterr().err == windowed and "beyond the outermost pixel centres" in windowed
    monkeypatch.setattr(pipeline, "_crop_window", whole)
    import terramesh.resources as resources

    monkeypatch.setattr(resources, "available_memory", lambda: 10_000_000)  # (10 MB: the raster is 0.45 MB read)
    assert tm.read_dem(utm).shape == (120, 150)
    monkeypatch.setattr(resources, "available_memory", lambda: 100_000)
    with pytest.raises(
        InputError,
        match=r"expected a DEM that fits in memory, found 120 x 150 pixels .*\(the whole raster: no --bbox\) needing about 0.45 MB",
    ):
        tm.read_dem(utm)
