"""Tests that assert mathematics: identities that hold exactly for a correct mesh."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyproj import CRS

import terramesh as tm
from terramesh.check.geometry import enclosed_volume, signed_volumes, volume_under
from terramesh.check.topology import face_census
from terramesh.records import TAG_IDS
from terramesh.volume.prisms import split_prisms

UTM = CRS.from_epsg(32638)


def block(z, dx=100.0, dy=70.0, x0=500_000.0, y0=4_100_000.0, diagonal="alternating", **lay):
    """Grid -> surface -> shell -> lattice for an elevation array z (nx, ny)."""
    nx, ny = z.shape
    g = tm.Grid(x0 + dx * np.arange(nx), y0 + dy * np.arange(ny), z, UTM)
    s = tm.triangulate_surface(g, diagonal=diagonal)
    lay.setdefault("depth", 3000.0)
    lay.setdefault("layers", 6)
    sh = tm.close_shell(s, tm.make_layering(s.points[:, 2], **lay))
    return g, s, sh, tm.tetrahedralize(sh)


def tilted(nx, ny, seed=0, relief=800.0):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return 1000 + 37.0 * i - 11.0 * j + relief * rng.random((nx, ny))


def test_volume_identity_and_divergence_theorem():
    g, s, sh, m = block(tilted(9, 6, relief=600), layers=8)
    vol = signed_volumes(m.points, m.tets)
    exact = volume_under(s.points, s.triangles, sh.layering.z_bottom)
    assert abs(vol.sum() - exact) <= 1e-12 * exact
    assert abs(enclosed_volume(m.points, m.boundary_faces) - exact) <= 1e-11 * exact
    # The exact value by hand: columns of each triangle with the mean of its heights.
    tri = s.triangles
    a = s.points[tri]
    area = 0.5 * np.abs((a[:, 1, 0] - a[:, 0, 0]) * (a[:, 2, 1] - a[:, 0, 1]) - (a[:, 2, 0] - a[:, 0, 0]) * (a[:, 1, 1] - a[:, 0, 1]))
    by_hand = math.fsum(area * (a[:, :, 2].mean(axis=1) - sh.layering.z_bottom))
    assert abs(by_hand - exact) <= 1e-12 * exact


def test_boundary_is_the_shell_and_report_passes():
    g, s, sh, m = block(tilted(7, 11, seed=3))
    r = tm.validate(m, shell=sh, grid=g)
    assert r.valid, r.failed()
    c = face_census(m.tets, m.n_points)
    assert c.n_boundary == len(sh.triangles) == len(m.boundary_faces)
    assert c.n_nonmanifold == 0 and c.n_misfit == 0
    # Counts: 2 (nx-1)(ny-1) top/bottom triangles each, 2 L per boundary edge of the walls.
    nx, ny, L = 7, 11, sh.layering.n_layers
    assert len(sh.triangles) == 4 * (nx - 1) * (ny - 1) + 2 * L * 2 * ((nx - 1) + (ny - 1))
    assert m.n_tets == 3 * L * 2 * (nx - 1) * (ny - 1)
    assert m.n_points == nx * ny * (L + 1)


def test_tags_and_outward_normals_on_each_side():
    g, s, sh, m = block(tilted(6, 5, seed=4))
    P, F, T = m.points, m.boundary_faces, m.face_tags
    n = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    expect = {"top": (2, 1), "bottom": (2, -1), "west": (0, -1), "east": (0, 1), "south": (1, -1), "north": (1, 1)}
    for name, (axis, sign) in expect.items():
        sel = T == TAG_IDS[name]
        assert sel.any()
        assert np.all(np.sign(n[sel, axis]) == sign), name
        if name != "top":  # flat sides: the normal is exactly along the axis
            others = [k for k in range(3) if k != axis]
            assert np.all(n[sel][:, others] == 0)
    # Walls sit at the grid's extreme coordinates.
    assert np.all(P[np.unique(F[T == TAG_IDS["west"]]), 0] == g.x[0])
    assert np.all(P[np.unique(F[T == TAG_IDS["north"]]), 1] == g.y[-1])


def test_orientation_and_no_flip_on_asymmetric_dem():
    # A single peak in the north-east corner: it must stay north-east (max x, max y).
    z = np.full((8, 5), 500.0)
    z[-1, -1] = 900.0
    g, s, sh, m = block(z)
    top = m.boundary_faces[m.face_tags == TAG_IDS["top"]]
    p = m.points[np.unique(top)]
    peak = p[np.argmax(p[:, 2])]
    assert peak[0] == g.x[-1] and peak[1] == g.y[-1] and peak[2] == 900.0
    assert np.all(signed_volumes(m.points, m.tets) > 0)


def test_prism_split_rule_is_conforming_and_positive_for_every_index_order():
    # A column of two prisms sharing a quad face, under every relabelling of the 8 nodes.
    import itertools

    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    pts = np.vstack([base, base + [0, 0, 1]])  # 0..3 bottom, 4..7 top
    prisms = np.array([[0, 1, 2, 4, 5, 6], [1, 3, 2, 5, 7, 6]])
    perms = list(itertools.permutations(range(8)))
    rng = np.random.default_rng(0)
    for k in rng.choice(len(perms), 1500, replace=False):  # a seeded sample of the 40320
        perm = np.array(perms[k])
        inv = np.argsort(perm)
        tets = split_prisms(perm[prisms])
        v = signed_volumes(pts[inv], tets)
        assert np.all(v > 0)
        c = face_census(tets, 8)
        # 2 internal faces per prism + the shared quad's 2 triangles; 2 x 8 - 4 on the outside.
        assert c.n_nonmanifold == 0 and c.n_misfit == 0
        assert c.n_interior == 6 and c.n_boundary == 12
        assert abs(v.sum() - 1.0) < 1e-12


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    nx=st.integers(2, 9),
    ny=st.integers(2, 9),
    seed=st.integers(0, 10_000),
    relief=st.floats(0.0, 3000.0),
    layers=st.integers(1, 7),
    diagonal=st.sampled_from(["alternating", "shorter", "best_fit"]),
    dx=st.floats(10.0, 500.0),
    aspect=st.floats(0.2, 5.0),
)
def test_random_dems_give_valid_conforming_meshes(nx, ny, seed, relief, layers, diagonal, dx, aspect):
    z = tilted(nx, ny, seed=seed, relief=relief)
    g, s, sh, m = block(z, dx=dx, dy=dx * aspect, diagonal=diagonal, layers=layers, depth=2000.0)
    r = tm.validate(m, shell=sh, grid=g, quality=False)
    assert r.valid, (r.failed(), {k: r.checks[k].message for k in r.failed()})
    assert np.all(signed_volumes(m.points, m.tets) > 0)


def test_invariance_under_rigid_motion():
    g, s, sh, m = block(tilted(6, 7, seed=9))
    r0 = tm.validate(m)
    theta = 0.7
    R = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    moved = m.points @ R.T + [1234.5, -987.25, 42.0]
    m2 = tm.TetMesh(moved, m.tets, m.materials, m.boundary_faces, m.face_tags)
    v0, v1 = signed_volumes(m.points, m.tets), signed_volumes(moved, m.tets)
    np.testing.assert_allclose(v1, v0, rtol=1e-9)
    r1 = tm.validate(m2)
    q0, q1 = r0.stats["quality"], r1.stats["quality"]
    assert abs(q0["min_dihedral_deg"] - q1["min_dihedral_deg"]) < 1e-3
    # Walls are no longer axis-aligned planes after a rotation; everything else still holds.
    assert all(c.passed for k, c in r1.checks.items() if k != "walls_planar")
    assert abs(r1.stats["volume"] - r0.stats["volume"]) <= 1e-9 * r0.stats["volume"]


def test_validation_catches_broken_meshes():
    g, s, sh, m = block(tilted(5, 4, seed=2))
    T = m.tets.copy()
    T[0] = T[0][[1, 0, 2, 3]]  # invert one tet
    bad = tm.validate(tm.TetMesh(m.points, T, m.materials, m.boundary_faces, m.face_tags))
    assert not bad.checks["positive_volumes"].passed and not bad.checks["no_misfits"].passed
    # Drop one tet: a hole, the recorded boundary no longer matches.
    holed = tm.TetMesh(m.points, m.tets[1:], m.materials[1:], m.boundary_faces, m.face_tags)
    r = tm.validate(holed)
    assert not r.checks["boundary_tagged"].passed and not r.checks["volume_identity"].passed
    # No faces tagged 'top' (a format that keeps no tags): said so, not "exact nan m³".
    untagged = tm.TetMesh(m.points, m.tets, m.materials, m.boundary_faces, np.zeros_like(m.face_tags))
    c = tm.validate(untagged).checks["volume_identity"]
    assert not c.passed and "found no faces tagged 'top'" in c.message and "nan" not in c.message
    # No faces recorded at all (a file from elsewhere): its closure and enclosed volume are its
    # boundary's (they failed as "0 edges, 1 not shared", "enclosed 0 m³"), the tags missing;
    # inverted, the same checks fail on the boundary the tets have.
    for tets, sound in ((m.tets, True), (T, False)):
        r = tm.validate(tm.TetMesh(m.points, tets, m.materials, np.zeros((0, 3), np.int64), np.zeros(0, np.int32)))
        assert r.checks["boundary_closed"].passed == sound and r.checks["divergence_theorem"].passed == sound
        assert not r.checks["boundary_tagged"].passed and "none recorded" in r.checks["boundary_tagged"].message
        assert not r.checks["tags_named"].passed and not r.valid
    # Duplicate a tet: each of its interior faces is then in 3 tets, each of its boundary faces
    # in 2 tets on the same side (a misfit).
    dup = tm.TetMesh(m.points, np.vstack([m.tets, m.tets[:1]]), np.ones(m.n_tets + 1), m.boundary_faces, m.face_tags)
    r = tm.validate(dup)
    boundary = {tuple(f) for f in np.sort(m.boundary_faces, axis=1).tolist()}
    n_bnd = sum(tuple(sorted(m.tets[0][list(f)].tolist())) in boundary for f in ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)))
    assert not r.checks["faces_conform"].passed and r.checks["faces_conform"].value == 4 - n_bnd
    assert (n_bnd == 0) == r.checks["no_misfits"].passed and r.checks["no_misfits"].value == n_bnd
    # Flip a boundary face: inward orientation.
    F = m.boundary_faces.copy()
    F[0] = F[0][::-1]
    r = tm.validate(tm.TetMesh(m.points, m.tets, m.materials, F, m.face_tags))
    assert not r.checks["boundary_tagged"].passed and "inward" in r.checks["boundary_tagged"].message
    # An unused and a duplicate node.
    P = np.vstack([m.points, m.points[:1], [[0, 0, 0]]])
    r = tm.validate(tm.TetMesh(P, m.tets, m.materials, m.boundary_faces, m.face_tags))
    assert not r.checks["no_unused_nodes"].passed and not r.checks["no_duplicate_nodes"].passed
    # A wrong top node elevation is caught against the DEM.
    P = m.points.copy()
    P[0, 2] += 1.0
    r = tm.validate(tm.TetMesh(P, m.tets, m.materials, m.boundary_faces, m.face_tags), grid=g, shell=sh)
    assert not r.checks["top_on_dem"].passed and not r.checks["boundary_equals_shell"].passed


def test_the_recorded_faces_counts_are_the_same_with_and_without_the_census_lookup():
    # With only outer tags recorded, the census leaves out the lookup of the recorded faces
    # unless its boundary differs from them; the report must not tell the two paths apart.
    g, s, sh, m = block(tilted(5, 4, seed=2))
    F, tags = m.boundary_faces, m.face_tags
    # A hole: tet 0's recorded faces are then on no tet, its other faces untagged boundary.
    holed = tm.validate(tm.TetMesh(m.points, m.tets[1:], m.materials[1:], F, tags))
    recorded = {tuple(f) for f in np.sort(F, axis=1).tolist()}
    on_it = sum(tuple(sorted(m.tets[0][list(f)].tolist())) in recorded for f in ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)))
    msg = holed.checks["boundary_tagged"].message
    assert f"({on_it} recorded faces on no tet): {4 - on_it} untagged, 0 recorded with inward orientation" in msg
    # An interior face recorded with an outer tag: found internal (in two tets) by the census's
    # lookup and left out of the outer faces, as a horizon's would be.
    inner = np.sort(m.tets[:, [1, 2, 3]], axis=1)
    inside = next(i for i, f in enumerate(inner.tolist()) if tuple(f) not in recorded)
    r = tm.validate(tm.TetMesh(m.points, m.tets, m.materials, np.vstack([F, m.tets[inside, [1, 2, 3]]]), np.r_[tags, TAG_IDS["top"]]))
    assert r.valid and r.checks["boundary_tagged"].value == len(F)
    assert r.checks["boundary_tagged"].message == tm.validate(m).checks["boundary_tagged"].message


def test_the_shell_comparison_survives_hash_collisions_and_signed_zeros(monkeypatch):
    # Points are named alike only when their coordinates are equal, whatever their hashes:
    # with every hash colliding the exact row sort takes over and the check is the same;
    # -0.0 and 0.0 are one coordinate.
    import importlib

    V = importlib.import_module("terramesh.check.validate")
    K = importlib.import_module("terramesh.check._node_kernel")
    g, s, sh, m = block(tilted(5, 4, seed=2), x0=0.0, y0=0.0)
    P = m.points.copy()
    P[P == 0.0] = -0.0  # (the mesh's zeros negative, the shell's not)
    assert np.signbit(P[m.boundary_faces.ravel()]).any() and not np.signbit(sh.points[sh.points == 0.0]).any()
    ok = V._versus_shell(P, m.boundary_faces, sh)
    assert ok.passed and ok.value == 0
    moved = P.copy()
    moved[m.boundary_faces[0, 0], 2] += 1e-9  # (one boundary node off the shell)
    off = V._versus_shell(moved, m.boundary_faces, sh)
    assert not off.passed and off.value > 0
    monkeypatch.setattr(K, "point_hashes", lambda points, at, out: out.fill(7))
    for pts, want in ((P, ok), (moved, off)):
        got = V._versus_shell(pts, m.boundary_faces, sh)
        assert (got.passed, got.value, got.message) == (want.passed, want.value, want.message)


def _counts(c):
    return (c.n_faces, c.n_boundary, c.n_interior, c.n_nonmanifold, c.n_misfit)


def _same_census(c, ref):
    """Every field of two censuses equal: counts, boundary rows, query counts (a face repeating
    a node has no orientation: only its ids compared)."""
    assert _counts(c) == _counts(ref) and c.n_degenerate == ref.n_degenerate
    flat = (ref.boundary[:, 0] == ref.boundary[:, 1]) | (ref.boundary[:, 1] == ref.boundary[:, 2])
    np.testing.assert_array_equal(c.boundary[:, :3], ref.boundary[:, :3])
    np.testing.assert_array_equal(c.boundary[~flat], ref.boundary[~flat])
    if ref.query_counts is not None:
        np.testing.assert_array_equal(c.query_counts, ref.query_counts)


def test_census_of_any_numbering_is_the_row_sort():
    # The bucket census against the plain lexsort of face rows (_face_census_lexsort), on a
    # clean block and on one with a misfit, a duplicate tet (non-manifold faces) and a
    # degenerate tet, numbered as built, randomly permuted, and spread past 2**15 ids (the
    # 8-byte keys) — whole, and in node ranges of at most 500 keys.
    from terramesh.check.topology import _face_census_lexsort, face_rows

    _, _, _, m = block(tilted(11, 8, seed=3), layers=4)
    T = m.tets
    perm = np.random.default_rng(3).permutation(m.n_points)
    wide = np.arange(m.n_points) * 997  # (ids 0, 997, ...: tets spanning ~80,000 ids)
    bad = np.vstack([T, T[5:6], T[7:8][:, [1, 0, 2, 3]]])
    degenerate = np.vstack([T, [[T[0, 0], T[0, 0], T[0, 1], T[0, 2]]]])
    for relabel, n in ((None, m.n_points), (perm, m.n_points), (wide, int(wide[-1]) + 1)):
        for tets in (T, bad, degenerate):
            tt = tets if relabel is None else relabel[tets]
            faces = m.boundary_faces if relabel is None else relabel[m.boundary_faces]
            query = np.vstack([faces, tt[:40, [0, 1, 2]], [[0, 1, n - 1]], [[0, 0, 1]]])
            slow = _face_census_lexsort(tt, query)
            for max_keys in (None, 500):
                _same_census(face_census(tt, n, query=query, max_keys=max_keys), slow)
                _same_census(face_census(tt.astype(np.int64), n, query=query, max_keys=max_keys), slow)
            if tets is T:
                assert slow.n_misfit == slow.n_nonmanifold == 0
                np.testing.assert_array_equal(face_rows(faces), slow.boundary)
            elif tets is bad:  # (the duplicate's 4 faces in 3+ tets; the flipped copy's faces too, one of them a misfit)
                assert slow.n_misfit >= 1 and slow.n_nonmanifold >= 4
            else:
                assert slow.n_degenerate == 1
    r = tm.validate(tm.TetMesh(m.points[np.argsort(perm)], perm[T], m.materials, perm[m.boundary_faces], m.face_tags))
    assert r.valid, r.failed()


def test_census_of_a_fan_and_of_ids_it_cannot_key():
    # A node in 80 tets (its bucket past the insertion sort's 48 keys: NumPy's sort) and tets
    # with a negative id (the row-sort fallback): the same census as the row sort.
    from terramesh.check.topology import _face_census_lexsort

    r = 40
    ring = 1 + np.arange(r)
    nxt = 1 + (np.arange(r) + 1) % r
    top, bottom = r + 1, r + 2
    fan = np.vstack([np.column_stack([np.zeros(r, int), ring, nxt, np.full(r, top)]),
                     np.column_stack([np.zeros(r, int), nxt, ring, np.full(r, bottom)])])  # fmt: skip
    c = face_census(fan, r + 3)
    _same_census(c, _face_census_lexsort(fan))
    assert c.n_boundary == 2 * r and c.n_interior == 3 * r and c.n_misfit == c.n_nonmanifold == 0
    neg = fan - 1
    _same_census(face_census(neg, r + 3, query=neg[:5, :3]), _face_census_lexsort(neg, neg[:5, :3]))
    empty = face_census(np.zeros((0, 4), np.int32), 0, query=np.zeros((0, 3), np.int64))
    assert _counts(empty) == (0, 0, 0, 0, 0) and empty.boundary.shape == (0, 4)


def test_surface_topology_of_ids_it_cannot_key_is_the_same():
    # The boundary's edge census (numba keys, one sort) against its row fallback for ids it
    # cannot key (negative here): the same edges, bad edges and Euler characteristic, closed
    # and with a hole.
    from terramesh.check.topology import surface_topology

    _, _, _, m = block(tilted(9, 7, seed=2), layers=3)
    F = m.boundary_faces
    for faces in (F, F[:-3]):
        keyed = surface_topology(faces)
        assert keyed == surface_topology(faces - 10**6)
        assert (keyed[1] == 0 and keyed[2] == 2) if faces is F else keyed[1] > 0


def test_census_partitions_and_fallback_agree():
    g, s, sh, m = block(tilted(12, 9, seed=5), layers=5)
    full = face_census(m.tets, m.n_points)
    parts = face_census(m.tets, m.n_points, max_keys=1000)
    from terramesh.check.topology import _face_census_lexsort

    slow = _face_census_lexsort(m.tets)
    for c in (parts, slow):
        assert _counts(c) == _counts(full)
    np.testing.assert_array_equal(parts.boundary, full.boundary)
    # Euler: for a ball, V - E + F - T = 1 (vertices, edges, faces, tets).
    e = m.tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    edges = np.unique(np.sort(e, axis=1), axis=0)
    assert m.n_points - len(edges) + full.n_faces - m.n_tets == 1


def test_quality_kernel_agrees_with_the_numpy_statement():
    # quality.tet_measures (check/_quality_kernel.py's loops: what mesh_quality runs) against tet_quality (NumPy, float32
    # with float64 below 0.5°): the same measures per tet, on random tets, thin and inverted ones.
    from terramesh.check.geometry import tet_edges
    from terramesh.check.quality import tet_measures, tet_quality

    rng = np.random.default_rng(11)
    P = rng.normal(size=(4000, 3)) * [1000.0, 1000.0, 100.0] + [500_000.0, 4_100_000.0, 1500.0]
    T = rng.integers(0, len(P), (3000, 4))
    T = T[np.all(np.sort(T, axis=1)[:, 1:] != np.sort(T, axis=1)[:, :-1], axis=1)]
    P[T[:5, 3]] = (P[T[:5, 0]] + P[T[:5, 1]] + P[T[:5, 2]]) / 3 + 1e-4  # (slivers: a node near its face)
    out = [np.empty(len(T)) for _ in range(5)]
    tet_measures(P, T, 0, len(T), *out)
    vol, mn, mx, rr, ar = out
    e1, e2, e3 = tet_edges(P, T)
    q = tet_quality(e1, e2, e3)
    np.testing.assert_allclose(vol * 6, np.einsum("ij,ij->i", e1, np.cross(e2, e3)), rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(mn, q[0], atol=2e-3)
    pos = vol > 0
    np.testing.assert_allclose(mx[pos], q[1][pos], atol=2e-3)
    np.testing.assert_allclose(rr, q[2], atol=1e-4)
    np.testing.assert_allclose(ar[pos], q[3][pos], rtol=1e-4)
    assert (~pos).any() and np.all(mn[~pos] == 0) and np.all(np.isinf(ar[~pos]))


def test_quality_of_the_regular_tet():
    from terramesh.check.quality import tet_quality

    reg = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    e = [reg[k : k + 1] - reg[:1] for k in (1, 2, 3)]
    if np.dot(e[0][0], np.cross(e[1][0], e[2][0])) < 0:
        e[1], e[2] = e[2], e[1]
    mn, mx, rr, ar = tet_quality(*e, dtype=np.float64)
    assert abs(mn[0] - math.degrees(math.acos(1 / 3))) < 1e-9 and abs(mx[0] - mn[0]) < 1e-9
    assert abs(rr[0] - 1) < 1e-12 and abs(ar[0] - 1) < 1e-12


def test_quality_block_summary_is_the_numpy_statement():
    # QualityStats.add (one numba pass, check/_quality_kernel.block_summary) against bincount,
    # min/max and the sum on the same values; the worst list the `keep` smallest (value, id)
    # pairs, ties to the lower id, across blocks.
    from terramesh.check.quality import DIHEDRAL_BIN, RATIO_BIN, QualityStats

    rng = np.random.default_rng(5)
    n = 50_003
    mn = np.round(rng.uniform(0, 70.5, n), 1)  # (rounded: many ties)
    mn[[7, 70, 40_000]] = 0.0
    mx = mn + rng.uniform(0, 110, n)
    rr = rng.uniform(0, 1, n)
    rr[3] = 1.0
    ar = rng.uniform(1, 30, n)
    ar[[5, 9]] = np.inf
    st = QualityStats()
    for lo in range(0, n, 20_000):
        hi = min(lo + 20_000, n)
        st.add(lo, mn[lo:hi], mx[lo:hi], rr[lo:hi], ar[lo:hi], keep=25)
    nd, nr = len(st.dihedral_hist), len(st.ratio_hist)
    assert np.array_equal(st.dihedral_hist, np.bincount(np.minimum((mn * (1 / DIHEDRAL_BIN)).astype(np.int32), nd - 1), minlength=nd))
    assert np.array_equal(st.ratio_hist, np.bincount(np.clip((rr * (1 / RATIO_BIN)).astype(np.int32), 0, nr - 1), minlength=nr))
    assert (st.min_dihedral, st.max_dihedral, st.min_ratio, st.max_aspect) == (mn.min(), mx.max(), rr.min(), ar.max())
    assert abs(st.aspect_sum - float(ar[np.isfinite(ar)].sum())) <= 1e-12 * st.aspect_sum
    want = sorted(zip(mn.tolist(), range(n), strict=True))[:25]
    assert st.worst == want
