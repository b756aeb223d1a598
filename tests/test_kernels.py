"""The compiled validation kernels (src/terramesh/_kernels.c through terramesh/compiled.py): the same answers
on one thread as on many, for int32 and int64 ids, and their threads setting refused when it
is not a count."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from terramesh import compiled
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

    compiled.parallel(kernel, len(seen), align=64)
    assert np.all(seen == 1)
    assert all(s % 64 == 0 for s in starts)
    compiled.parallel(lambda lo, hi: pytest.fail("no work: no call"), 0)


def test_parallel_raises_what_a_helper_thread_raised(monkeypatch):
    # A kernel that raises on a helper thread (the quality pass's blocks allocate there): the
    # exception comes out of parallel, after every thread has stopped — not lost on the helper,
    # the caller going on as if its ranges had all been done.
    import threading
    import time

    monkeypatch.setenv("TERRAMESH_THREADS", "2")
    running = []

    def kernel(lo, hi):
        if threading.current_thread() is not threading.main_thread():
            raise MemoryError("helper")
        running.append(lo)
        time.sleep(0.05)

    with pytest.raises(MemoryError, match="helper"):
        compiled.parallel(kernel, 8, pieces=8)
    assert len(running) < 8  # (the caller stopped taking ranges too)


def test_parallel_keeps_its_helper_threads_between_calls(monkeypatch):
    # The helpers wait idle between calls (starting and joining a thread a call had cost ~0.1
    # ms: most of a small mesh's census): twenty calls run on a few threads, not twenty.
    import threading
    import time

    monkeypatch.setenv("TERRAMESH_THREADS", "2")
    helpers = []

    def kernel(lo, hi):
        t = threading.current_thread()
        if t is not threading.main_thread() and all(t is not h for h in helpers):
            helpers.append(t)  # (the objects kept: distinct threads, not recycled ids)
        time.sleep(0.001)  # (long enough that a helper takes ranges too)

    for _ in range(20):
        compiled.parallel(kernel, 16, pieces=16)
    assert 1 <= len(helpers) <= 6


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
        compiled.threads()


def test_a_threads_setting_that_is_not_a_count_refuses_a_run_before_any_work(monkeypatch, tmp_path, capsys):
    import rasterio
    from affine import Affine

    from terramesh.cli.main import main

    dem = tmp_path / "dem.tif"
    z = (np.add.outer(np.arange(12.0), np.arange(10.0)) * 5.0 + 1000.0).astype(np.float32)
    profile = {"driver": "GTiff", "width": 10, "height": 12, "count": 1, "dtype": "float32", "crs": "EPSG:32638"}
    with rasterio.open(dem, "w", transform=Affine(100.0, 0, 400_000.0, 0, -100.0, 4_200_000.0), **profile) as f:
        f.write(z, 1)
    monkeypatch.setenv("TERRAMESH_THREADS", "many")
    assert main(["mesh", str(dem), "-o", str(tmp_path / "x.vtu"), "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "TERRAMESH_THREADS" in err[0] and sorted(p.name for p in tmp_path.iterdir()) == ["dem.tif"]
    monkeypatch.delenv("TERRAMESH_THREADS")
    assert main(["mesh", str(dem), "-o", str(tmp_path / "x.vtu"), "--no-report", "-q"]) == 0


def test_a_kernel_argument_of_the_wrong_type_is_a_programming_error():
    with pytest.raises(TypeError, match="C-contiguous float64"):
        compiled.ptr(np.zeros((4, 3), np.float32), np.float64)
    with pytest.raises(TypeError, match="strided"):
        compiled.ptr(np.zeros((4, 6))[:, ::2], np.float64)


def test_every_kernel_is_declared_to_ctypes_as_the_c_source_defines_it():
    # A ctypes declaration that disagrees with the C (an argument missing, an int for a
    # pointer) is a crash, not an error: each exported function's parameters, read off the
    # source, against compiled._SIGNATURES (p pointer, i int64, d double, n int).
    import re

    src = Path(compiled.__file__).with_name("_kernels.c")
    text = src.read_text() + src.with_name("_kernels_idx.h").read_text()

    def kind(arg: str) -> str:
        return "p" if "*" in arg else {"double": "d", "int": "n"}.get(arg.split()[0], "i")

    found = {}
    for m in re.finditer(r"EXPORT\s+\w+\s+(?:F\()?(\w+?)\)?\s*\(([^)]*)\)\s*\{", text):
        args = [] if m.group(2).strip() in ("", "void") else m.group(2).split(",")
        found[m.group(1) + ("_" if "F(" in m.group(0) else "")] = "".join(kind(a) for a in args)
    assert found == compiled._SIGNATURES
    for name in found:  # (and each is in the built library, both id types where templated)
        for full in (name + "i32", name + "i64") if name.endswith("_") else (name,):
            assert hasattr(compiled.lib(), full)


@pytest.mark.parametrize("slow_numpy", [False, True])
def test_the_radix_sort_is_numpys_sort_and_stable_argsort(monkeypatch, slow_numpy):
    # Keys of every kind the validation sorts: full 64-bit hashes (negative ones, the extremes),
    # packed face keys sharing their high digits, many repeats (the argsort's ties in input
    # order), and the sizes at the edges.
    rng = np.random.default_rng(5)
    lo, hi = np.iinfo(np.int64).min, np.iinfo(np.int64).max
    cases = [
        rng.integers(lo, hi, 100_000, dtype=np.int64, endpoint=True),
        np.r_[rng.integers(0, 1 << 40, 50_000), [lo, hi, 0, -1, lo, hi]],
        rng.integers(-3, 4, 20_000),
        (rng.integers(0, 1000, 30_000) << 20) | 7,
        np.zeros(0, np.int64),
        np.array([42]),
        np.full(1000, -5),
    ]
    # (sort and argsort dispatched either way, as on Zen 4 and elsewhere)
    monkeypatch.setattr(compiled, "numpy_sorts_slowly", lambda: slow_numpy)
    for keys in cases:
        keys = keys.astype(np.int64)
        a, b, c, d = keys.copy(), keys.copy(), keys.copy(), keys.copy()
        assert compiled.radix_sort(a) is None
        order = compiled.radix_sort(b, order=True)
        np.testing.assert_array_equal(a, np.sort(keys))
        np.testing.assert_array_equal(b, np.sort(keys))
        np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))
        compiled.sort(c)
        np.testing.assert_array_equal(c, np.sort(keys))
        np.testing.assert_array_equal(compiled.argsort(d.copy()), np.argsort(keys, kind="stable"))
        any_order = compiled.argsort(d, stable=False)
        np.testing.assert_array_equal(d, np.sort(keys))
        np.testing.assert_array_equal(keys[any_order], d)
        np.testing.assert_array_equal(np.sort(any_order), np.arange(len(keys)))


def test_the_cpu_family_is_the_one_linux_reports():
    # (the sort's dispatch: NumPy's AVX-512 sort is slow on AMD family 19h, Zen 4)
    info = Path("/proc/cpuinfo")
    if not info.is_file():
        pytest.skip("no /proc/cpuinfo to compare the CPU's family with (not Linux)")
    fields = dict(line.split(":", 1) for line in info.read_text().splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    amd = fields.get("vendor_id") == "AuthenticAMD"
    assert compiled.fn("amd_family")() == (int(fields["cpu family"]) if amd else 0)
    flags = fields.get("flags", "").split()
    if not (amd and int(fields["cpu family"]) == 0x19 and "avx512f" in flags):
        assert not compiled.numpy_sorts_slowly()


@pytest.mark.parametrize("network", [True, False])
def test_the_bucket_scan_sorts_and_counts_every_bucket_size(network):
    # Buckets of 0 to 60 keys (the networks' 1-8, 9-16, 17-32 and 33-36, insertion past them,
    # heapsort past 48) of random faces, some once, some twice with opposite orientations,
    # some twice alike (misfits), some three times; and keys up to the largest a bucket holds.
    # Each bucket sorted as NumPy sorts it (boundary keys stored as ~key) and counted as the
    # runs of equal faces count — with the networks (where the CPU has AVX-512) and without.
    from terramesh.check import _census_kernel as K

    rng = np.random.default_rng(7)
    buckets = []
    for k in list(range(61)) * 3:
        faces = rng.integers(0, 1 << 62, size=k) & ~1 if rng.random() < 0.9 else (1 << 63) - 2 - 2 * np.arange(k)
        copies = rng.choice([1, 2, 2, 2, 3], size=k)  # (then cut to k keys)
        keys = np.repeat(faces, copies)[:k]
        par = rng.integers(0, 2, size=k)
        pairs = np.r_[False, keys[1:] == keys[:-1]]
        par = np.where(pairs & (rng.random(k) < 0.8), 1 - np.roll(par, 1), par)  # (most pairs opposite)
        buckets.append(rng.permutation(keys | par))
    offs = np.r_[0, np.cumsum([len(b) for b in buckets])].astype(np.int64)
    out = np.concatenate(buckets).astype(np.int64)
    bounds = np.array([0, len(buckets) // 2, len(buckets)], np.int64)
    counts = np.zeros((2, 5), np.int64)
    K.scan_buckets(out, offs, 0, bounds, counts, network=network)
    expect = np.zeros(5, np.int64)
    for v, b in enumerate(buckets):
        s = np.sort(b)
        face, n = np.unique(s >> 1, return_counts=True)
        alike = np.array([len(np.unique(s[(s >> 1) == f])) == 1 for f in face[n == 2]], bool)
        expect += (len(face), np.sum(n == 1), np.sum(~alike), np.sum(n >= 3), np.sum(alike))
        single = np.isin(s >> 1, face[n == 1])
        np.testing.assert_array_equal(out[offs[v] : offs[v + 1]], np.where(single, ~s, s))
    np.testing.assert_array_equal(counts.sum(axis=0), expect)
