"""The compiled validation kernels (check/_kernels.c through check/_clib.py): the same answers
on one thread as on many, for int32 and int64 ids, and their threads setting refused when it
is not a count."""

from __future__ import annotations

import numpy as np
import pytest

from terramesh.check import _clib
from terramesh.check.geometry import axis_bounds, signed_volumes, tet_edges, volume6
from terramesh.check.quality import mesh_quality
from terramesh.check.topology import face_census
from terramesh.errors import InputError


def _random_block(seed: int = 2, n: int = 30_000, m: int = 200_000):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, 3)) * [1000.0, 1000.0, 100.0] + [500_000.0, 4_100_000.0, 1500.0]
    T = rng.integers(0, n, (m, 4))
    return P, T


def test_parallel_covers_every_index_once_in_aligned_pieces():
    seen = np.zeros(10_007, np.int64)
    starts = []

    def kernel(lo, hi):
        starts.append(lo)
        seen[lo:hi] += 1

    _clib.parallel(kernel, len(seen), align=64)
    assert np.all(seen == 1)
    assert all(s % 64 == 0 for s in starts)
    _clib.parallel(lambda lo, hi: pytest.fail("no work: no call"), 0)


@pytest.mark.parametrize("dtype", [np.int32, np.int64])
def test_one_thread_and_many_agree(monkeypatch, dtype):
    P, T = _random_block()
    T = T.astype(dtype)
    runs = []
    for threads in ("1", "3"):
        monkeypatch.setenv("TERRAMESH_THREADS", threads)
        q = mesh_quality(P, T, keep=5)
        c = face_census(T, len(P), query=T[:100, :3], max_keys=50_000)
        runs.append((q, c, signed_volumes(P, T), axis_bounds(P)))
    (q1, c1, v1, b1), (q3, c3, v3, b3) = runs
    assert q1.dihedral_hist.tolist() == q3.dihedral_hist.tolist() and q1.worst == q3.worst
    assert q1.min_dihedral == q3.min_dihedral and q1.volume == q3.volume
    np.testing.assert_array_equal(c1.boundary, c3.boundary)
    np.testing.assert_array_equal(c1.query_counts, c3.query_counts)
    assert (c1.n_faces, c1.n_boundary, c1.n_interior, c1.n_nonmanifold, c1.n_misfit) == (
        c3.n_faces, c3.n_boundary, c3.n_interior, c3.n_nonmanifold, c3.n_misfit,
    )  # fmt: skip
    np.testing.assert_array_equal(v1, v3)
    np.testing.assert_array_equal(b1[0], b3[0])
    np.testing.assert_array_equal(b1[1], b3[1])
    # the compiled volumes are NumPy's statement, bit for bit (same arithmetic, no FMA)
    np.testing.assert_array_equal(v1, volume6(*tet_edges(P, T)) / 6.0)
    np.testing.assert_array_equal(b1[0], P.min(axis=0))


@pytest.mark.parametrize("value", ["0", "-2", "two", ""])
def test_a_threads_setting_that_is_not_a_count_is_refused(monkeypatch, value):
    monkeypatch.setenv("TERRAMESH_THREADS", value)
    with pytest.raises(InputError, match="TERRAMESH_THREADS a positive whole number.*found"):
        _clib.threads()


def test_a_kernel_argument_of_the_wrong_type_is_a_programming_error():
    with pytest.raises(TypeError, match="C-contiguous float64"):
        _clib.ptr(np.zeros((4, 3), np.float32), np.float64)
    with pytest.raises(TypeError, match="strided"):
        _clib.ptr(np.zeros((4, 6))[:, ::2], np.float64)
