"""The graded lattice (the default): transitions conform, tets stay well shaped."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import CRS

import terramesh as tm
from terramesh.records import TAG_IDS
from terramesh.volume.graded import coarse_indices, graded_lattice, make_plan

UTM = CRS.from_epsg(32638)


def graded(z, spacing=100.0, total=5000.0, **kw):
    nx, ny = z.shape
    g = tm.Grid(5e5 + spacing * np.arange(nx), 4e6 + spacing * np.arange(ny), z, UTM)
    s = tm.triangulate_surface(g)
    plan = make_plan(nx, ny, spacing, total, **kw)
    m = graded_lattice(s, plan, z_ref=float(z.min()), flatten_depth=total)
    return g, s, plan, m


def smooth(nx, ny, relief, wavelength=3000.0, spacing=100.0):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    k = 2 * np.pi * spacing / wavelength
    return 1000 + relief * (1 + np.sin(k * i) * np.cos(0.8 * k * j)) / 2


def test_coarse_indices_cover_every_count():
    for n in range(2, 40):
        c = coarse_indices(n)
        steps = np.diff(c)
        assert c[0] == 0 and c[-1] == n - 1
        assert set(steps.tolist()) <= ({1} if n == 2 else {2, 3}) and (steps == 3).sum() <= 1


@pytest.mark.parametrize("shape", [(9, 9), (17, 12), (14, 23), (33, 20)])
def test_flat_block_is_valid_and_well_shaped(shape):
    g, s, plan, m = graded(np.full(shape, 500.0))
    r = tm.validate(m, grid=g)
    assert r.valid, {k: r.checks[k].message for k in r.failed()}
    q = r.stats["quality"]
    # 2:1 cells only (counts 2^k + 1) keep 20° (the flat template's least angle is 24.1°, in
    # the tets along the quarter lines); a 3:1 remainder cell still stays above 5°.
    assert q["min_dihedral_deg"] >= (20.0 if shape == (9, 9) else 5.0)
    assert q["min_dihedral_p1_deg"] >= 15.0
    assert plan.levels.max() >= 2  # it did coarsen
    assert m.materials.strides == (0,) and set(np.unique(m.materials).tolist()) == {1}  # (one material: a broadcast, no memory)


def test_smooth_relief_quality_and_fewer_tets():
    z = smooth(65, 48, relief=800.0)
    g, s, plan, m = graded(z, total=20_000.0)
    r = tm.validate(m, grid=g)
    assert r.valid, {k: r.checks[k].message for k in r.failed()}
    q = r.stats["quality"]
    assert q["min_dihedral_deg"] >= 5.0 and q["min_dihedral_p1_deg"] >= 15.0
    uniform = 3 * 20 * len(s.triangles)
    assert m.n_tets <= 0.3 * uniform
    # The top surface nodes are still exactly the DEM grid nodes.
    assert r.checks["top_on_dem"].passed and "exactly the grid's nodes" in r.checks["top_on_dem"].message
    # Each wall is one vertical plane, tagged; transitions put fans on the walls.
    assert r.checks["walls_planar"].passed and r.checks["tags_named"].passed


def test_transition_faces_conform_at_every_level():
    from terramesh.check.topology import face_census

    z = smooth(41, 29, relief=300.0)
    g, s, plan, m = graded(z, total=8000.0, surface_layers=1, layers_per_level=0, max_size=np.inf)
    c = face_census(m.tets, m.n_points)
    assert c.n_nonmanifold == 0 and c.n_misfit == 0 and c.n_boundary == len(m.boundary_faces)
    assert np.all(tm.check.geometry.signed_volumes(m.points, m.tets) > 0)
    assert m.lattice.info["transition_cells"] and plan.levels.max() >= 3


def _uniform_quality(z, total):
    nx, ny = z.shape
    g = tm.Grid(5e5 + 100.0 * np.arange(nx), 4e6 + 100.0 * np.arange(ny), z, UTM)
    s = tm.triangulate_surface(g)
    sh = tm.close_shell(s, tm.make_layering(s.points[:, 2], depth=total, layers=20, spacing=100.0))
    return tm.validate(tm.tetrahedralize(sh)).stats["quality"]


def test_45_degree_slopes():
    i, j = np.meshgrid(np.arange(41), np.arange(41), indexing="ij")
    z = 1000 + 100.0 * (20 - np.abs(i - 20))  # a ridge with 45° flanks (100 m per 100 m)
    g, s, plan, m = graded(z, total=10_000.0)
    r = tm.validate(m, grid=g)
    assert r.valid, {k: r.checks[k].message for k in r.failed()}
    q = r.stats["quality"]
    assert q["min_dihedral_deg"] >= 5.0 and q["min_dihedral_p1_deg"] >= 15.0


def test_500_m_cliff_valid_and_no_worse_than_uniform():
    z = np.full((33, 33), 1000.0)
    z[17:, :] += 500.0  # a 500 m cliff between two rows of nodes 100 m apart
    g, s, plan, m = graded(z, total=10_000.0)
    r = tm.validate(m, grid=g)
    assert r.valid, {k: r.checks[k].message for k in r.failed()}
    q, u = r.stats["quality"], _uniform_quality(z, 10_000.0)
    # The cliff shears the columns under it in either lattice; grading must not add bad tets
    # elsewhere: the worst tets all sit against the cliff (nodes 16 and 17 along x).
    band = (g.x[16] - 100.0, g.x[17] + 100.0)
    assert all(band[0] <= w["centroid"][0] <= band[1] for w in q["worst"])
    assert q["min_dihedral_p1_deg"] >= u["min_dihedral_p1_deg"]


def test_cli_graded_option(tmp_path, utm_tif):
    from terramesh.cli.main import main

    path, *_ = utm_tif
    out = tmp_path / "g.vtu"
    assert main(["mesh", str(path), "-o", str(out), "--lattice", "graded", "--depth", "3000", "-q", "--no-report"]) == 0
    m = tm.read_mesh(out)
    assert m.lattice.kind == "graded" and tm.validate(m).valid
    assert set(np.unique(m.face_tags)) == set(TAG_IDS.values())


@pytest.mark.parametrize("relief,wavelength", [(3000.0, 1900.0), (1500.0, 1000.0), (800.0, 600.0)])
def test_steep_short_wavelength_relief_stays_valid(relief, wavelength):
    # Slopes of 75-80° between nodes 100 m apart: the interfaces under the surface zone
    # follow the terrain as their own level sees it, so every transition cell stays
    # star-shaped, and no layer gets thinner than MIN_THICKNESS of its reference.
    from terramesh.volume.graded import MIN_THICKNESS, _interfaces, on_grid

    z = smooth(65, 65, relief=relief, wavelength=wavelength)
    g, s, plan, m = graded(z, total=20_000.0)
    r = tm.validate(m, grid=g)
    assert r.valid, {k: r.checks[k].message for k in r.failed()}
    assert r.stats["quality"]["min_dihedral_deg"] > 0.5
    sk = np.minimum(plan.depths / 20_000.0, 1.0)
    Z = on_grid(_interfaces(z, plan, sk, float(z.min())), plan, z.shape)
    gap = (Z[:-1] - Z[1:]) / np.diff(plan.depths)[:, None, None]
    assert gap.min() >= MIN_THICKNESS - 1e-9
    assert np.array_equal(Z[0], z) and np.allclose(Z[-1], z.min() - 20_000.0)


def test_interfaces_are_linear_on_their_level_triangles():
    # An interface defined on a coarse level is the linear interpolant of its node values on
    # that level's triangles: affine data are reproduced exactly, and on every coarse
    # triangle the fine nodes lie on one plane.
    from terramesh.volume.graded import _prolong

    xi, yi = coarse_indices(17), coarse_indices(13)
    I, J = np.meshgrid(xi, yi, indexing="ij")
    affine = _prolong(3.0 * I - 2.0 * J + 7.0, xi, yi, 17, 13)
    i, j = np.meshgrid(np.arange(17), np.arange(13), indexing="ij")
    assert np.allclose(affine, 3.0 * i - 2.0 * j + 7.0)
    rng = np.random.default_rng(1)
    v = rng.normal(size=(len(xi), len(yi)))
    full = _prolong(v, xi, yi, 17, 13)
    assert np.allclose(full[np.ix_(xi, yi)], v)
    # Along every coarse edge the interpolant is linear.
    assert np.allclose(full[xi[0] + 1, :][yi], 0.5 * (v[0] + v[1]))


def test_coned_fallback_cells_conform_with_template_cells(monkeypatch):
    # Where the node-free template is not positive a cell is coned to a centre node instead
    # (same boundary): force the fallback on every other cell and the mesh still conforms.
    import terramesh.volume.graded as gr
    from terramesh.check.topology import face_census

    real = gr.signed_volumes
    calls = []

    def every_other_cell_bad(P, T):
        v = real(P, T)
        calls.append(len(T))
        return np.where(np.arange(len(T)) % 2 == 0, -1.0, v) if len(calls) == 1 else v

    monkeypatch.setattr(gr, "signed_volumes", every_other_cell_bad)
    z = smooth(33, 20, relief=300.0)
    g, s, plan, m = graded(z, total=5000.0)
    assert sum(m.lattice.info["coned_cells"]) > 0 and sum(m.lattice.info["coned_cells"]) < sum(m.lattice.info["transition_cells"])
    c = face_census(m.tets, m.n_points)
    assert c.n_nonmanifold == 0 and c.n_misfit == 0 and c.n_boundary == len(m.boundary_faces)
    assert np.all(real(m.points, m.tets) > 0)
    assert tm.validate(m, grid=g).valid


def test_plan_of_an_absurdly_deep_block_is_refused_at_once(tmp_path, capsys):
    # The layers under the coarsening are counted before they are made: a 10⁹ km deep block
    # is refused in well under a second (it used to loop over 3e8 layers), exit 2, no file.
    import time

    from terramesh.cli.main import main
    from terramesh.errors import InputError

    t = time.perf_counter()
    with pytest.raises(InputError, match="at most 100,000 layers"):
        make_plan(100, 100, 100.0, 1e12)
    assert time.perf_counter() - t < 0.5
    z = smooth(9, 9, relief=100.0)
    path = tmp_path / "dem.npz"
    np.savez(path, x=5e5 + 100.0 * np.arange(9), y=4e6 + 100.0 * np.arange(9), z=z, crs=UTM.to_wkt())
    out = tmp_path / "deep.vtu"
    assert main(["mesh", str(path), "--depth", "1e12", "-o", str(out), "-q", "--no-report"]) == 2
    assert "at most 100,000 layers" in capsys.readouterr().err and not out.exists()


@settings(max_examples=300, deadline=None)
@given(
    nx=st.integers(2, 400),
    ny=st.integers(2, 400),
    h=st.floats(5.0, 2000.0),
    depth=st.floats(0.1, 300.0),
    surface_layers=st.integers(1, 4),
)
def test_the_plan_reaches_the_bottom_asked_and_its_last_layer_is_never_thin(nx, ny, h, depth, surface_layers):
    # The last layers absorb the remainder: the bottom layer is at least half its level's
    # spacing (a 6.2 m layer under 6.8 km cells made a 0.028° tet), and the plan ends exactly
    # on the depth asked for (a block shallower than its surface layers ended deeper).
    from terramesh.volume.graded import make_plan

    total = depth * h
    p = make_plan(nx, ny, h, total, surface_layers=surface_layers)
    th = np.diff(p.depths)
    assert p.depths[-1] == pytest.approx(total, rel=1e-12) and np.all(th > 0)
    spacing = h * 2.0 ** p.levels[1:]  # each layer's level spacing (that of the interface under it)
    assert th[-1] >= 0.5 * min(spacing[-1], total) * (1 - 1e-9), (th[-1], spacing[-1])


def steepest_slope_deg(z: np.ndarray, d: float) -> float:
    """The steepest ground (degrees) any top triangle of a grid ``z`` (spacing ``d``) can have:
    each cell's two triangles have legs along x and y meeting at one of its corners, whichever
    diagonal splits it; the steepest of the four corners' planes bounds them."""
    dx, dy = np.diff(z, axis=1) / d, np.diff(z, axis=0) / d  # (ny, nx-1), (ny-1, nx)
    corners = [(dx[a, :], dy[:, b]) for a in (slice(None, -1), slice(1, None)) for b in (slice(None, -1), slice(1, None))]
    return float(np.degrees(np.arctan(max(np.hypot(gx, gy).max() for gx, gy in corners))))


def sixty_degree_terrain(nx, ny, d, relief, sigma, seed) -> np.ndarray:
    """A random smooth DEM (ny, nx) of ``relief`` m, flattened where needed so that its
    steepest triangle is at most 60° (SRTM-like terrain: steeper is a cliff)."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    z = gaussian_filter(rng.standard_normal((ny, nx)), sigma=sigma)
    z = (z - z.min()) / max(float(np.ptp(z)), 1e-9) * relief
    steepest = steepest_slope_deg(z, d)
    if steepest > 59.9:
        z *= np.tan(np.radians(59.9)) / np.tan(np.radians(steepest))
    return z


@settings(max_examples=40, deadline=None)
@given(
    nx=st.integers(7, 60),
    ny=st.integers(7, 60),
    d=st.floats(22.0, 999.0),
    relief=st.floats(0.0, 2990.0),
    sigma=st.floats(0.5, 4.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_terrain_no_steeper_than_60_degrees_meshes_without_slivers(tmp_path_factory, nx, ny, d, relief, sigma, seed):
    # Random DEMs (7-60 nodes a side, 22-999 m spacing, relief to 2990 m) whose steepest
    # triangle is at most 60°: the default lattice has no tet below 5°.
    from affine import Affine
    from conftest import write_raster

    z = sixty_degree_terrain(nx, ny, d, relief, sigma, seed)
    path = write_raster(
        tmp_path_factory.mktemp("dem") / "r.tif", (500.0 + z).astype(np.float32), Affine(d, 0, 500_000, 0, -d, 4_200_000), "EPSG:32638"
    )
    res = tm.build_mesh(tm.MeshConfig(dem=str(path)))
    q = res.report.stats["quality"]
    assert res.report.valid and q["min_dihedral_deg"] >= 5.0, q.get("sliver")


def test_interface_reach_of_a_20_km_block():
    # README: the tiled graded run's halo is "~300 cells for a 20 km block at 100 m, ~1,000 at
    # 30 m" — the reach bound of the default plan; at least the deepest level's stars.
    from terramesh.volume.graded import interface_reach, make_plan

    for h, lo, hi in ((100.0, 250, 350), (30.0, 900, 1100)):
        plan = make_plan(513, 513, h, 20_000.0)
        reach = interface_reach(plan)
        deep = int(np.count_nonzero(plan.levels[1:] == plan.levels.max()))
        assert lo <= reach <= hi and reach >= 6 * (deep - 1)
