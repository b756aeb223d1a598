"""terramesh's compiled kernels (``src/terramesh/_kernels.c``, built at install: the
validation's passes, the ``.inp`` writer's digits, the FE far field, a radix sort of int64
keys) through ctypes, and the threads that run them.

ctypes lets go of the GIL for the length of each call, so Python threads calling a kernel on
disjoint ranges run on every core; the ranges are handed out from a queue (a shared machine's
cores do not run at one speed). The library loads in a millisecond: no compiler in the
process, nothing compiled at run time (numba's import and kernel load were ~0.7 s and ~200 MB
in every process before issue 16).

Threads: ``TERRAMESH_THREADS`` if set (a tiled run's workers set 1), else the cores this
process may run on.
"""

from __future__ import annotations

import ctypes
import functools
import os
import threading

import numpy as np

from terramesh.errors import InputError, MissingDependencyError

_P, _I, _D, _N = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double, ctypes.c_int

# Each kernel's arguments: p a pointer (an array's data), i an int64, d a double, n an int;
# the ones whose names end in _ exist for int32 and int64 ids (suffix _i32, _i64).
_SIGNATURES = {
    "tet_scan_": "piiiippp",
    "bucket_faces_": "piiipppiipipp",
    "query_counts_": "ppiiipiip",
    "face_spread_": "pip",
    "face_keys_": "piip",
    "edge_keys_": "piip",
    "mark_used_": "piip",
    "tet_measures_": "ppiiippppp",
    "fix_angles_": "ppiippp",
    "tet_volumes_": "ppiip",
    "boundary_rows_": "ppipiipp",
    "unpack_rows_": "piip",
    "scan_buckets": "ppipiipn",
    "point_bounds": "piiip",
    "quantised_hashes": "pipdp",
    "point_hashes": "ppip",
    "run_firsts": "ppip",
    "rows_differ": "ppipipp",
    "edge_runs": "pip",
    "radix_sort": "pip",
    "amd_family": "",
    "block_summary": "ppppiddiiipipip",
    "int_blocks_": "piiiiiippppiip",
    "node_blocks": "ipiiipppiip",
    "boussinesq": "pppippppppdiip",
}
_RETURNS_INT = {"tet_measures_", "radix_sort", "amd_family"}  # (a status, or a number)
_CTYPES = {"p": _P, "i": _I, "d": _D, "n": _N}


@functools.cache
def lib() -> ctypes.CDLL:
    """The loaded library, its functions typed (once per process)."""
    from importlib.machinery import EXTENSION_SUFFIXES
    from pathlib import Path

    # (found beside this file, as the import system would find the extension module, but not
    # imported: ctypes opens it; nothing of it is Python but its name)
    here = Path(__file__).parent
    found = [here / f"_kernels{s}" for s in EXTENSION_SUFFIXES if (here / f"_kernels{s}").is_file()]
    if not found:
        raise MissingDependencyError(
            f"expected terramesh's compiled kernels ({here / '_kernels'}{EXTENSION_SUFFIXES[0]}), found none; "
            "reinstall terramesh where a C compiler is present (pip install -e . or pip install .)"
        )
    cdll = ctypes.CDLL(str(found[0]))
    for name, sig in _SIGNATURES.items():
        for full in (name + "i32", name + "i64") if name.endswith("_") else (name,):
            fn = getattr(cdll, full)
            fn.argtypes = [_CTYPES[c] for c in sig]
            fn.restype = _N if name in _RETURNS_INT else None
    return cdll


def fn(name: str, ids: np.ndarray | None = None):
    """Kernel ``name``; for an id kernel, its variant for ``ids``' type (int32 or int64)."""
    if ids is not None:
        name += "i32" if ids.dtype == np.int32 else "i64"
    return getattr(lib(), name)


def ptr(a: np.ndarray, dtype) -> int:
    """The address of ``a``'s data, checked to be C-contiguous ``dtype`` (a kernel reads it as
    such: anything else is a programming error, never a user's)."""
    if a.dtype != np.dtype(dtype) or not a.flags.c_contiguous:
        layout = "C-contiguous" if a.flags.c_contiguous else "strided"
        raise TypeError(f"kernel argument: expected a C-contiguous {np.dtype(dtype)} array, found a {layout} {a.dtype} {a.shape}")
    return a.ctypes.data


def ids(a: np.ndarray) -> np.ndarray:
    """``a`` as C-contiguous int32 or int64 ids (a copy only for other types or layouts)."""
    a = np.ascontiguousarray(a)
    return a if a.dtype in (np.int32, np.int64) else a.astype(np.int64)


def threads() -> int:
    """The threads the kernels run on (``TERRAMESH_THREADS``, else the usable cores)."""
    v = os.environ.get("TERRAMESH_THREADS")
    if v is None:
        return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
    try:
        n = int(v)
    except ValueError:
        n = 0
    if n < 1:
        raise InputError(f"expected TERRAMESH_THREADS a positive whole number of threads, found {v!r}")
    return n


#: The idle helper threads kept between calls to :func:`parallel`, for this process: (pid,
#: executor, its threads). Starting and joining a thread a call had cost ~0.1 ms each — 1.2 ms
#: of the census of a 6-tet mesh, ~10 ms of a 31 M-tet one; a forked child (whose copy of the
#: executor has no threads) makes its own.
_POOL: list = [None, None, 0]
_POOL_LOCK = threading.Lock()


def _helpers(size: int):
    """The process's executor of helper threads, with at least ``size`` threads."""
    from concurrent.futures import ThreadPoolExecutor

    with _POOL_LOCK:
        pid, pool, have = _POOL
        if pid != os.getpid() or pool is None or have < size:
            # (a smaller one is dropped, not shut down: a caller holding it may still submit;
            # its idle threads end once it is collected)
            pool = ThreadPoolExecutor(max_workers=size, thread_name_prefix="terramesh-kernel")
            _POOL[:] = [os.getpid(), pool, size]
        return pool


def parallel(kernel, n: int, pieces: int | None = None, align: int = 1, *, n_threads: int | None = None) -> None:
    """``kernel(lo, hi)`` over ``range(n)`` cut into ``pieces`` ranges (default four a
    thread; each a multiple of ``align`` long but the last), on :func:`threads` threads (or
    ``n_threads``: 1 for this one alone, for a caller that runs pieces on every core itself),
    this one among them. A kernel that returns a status returns 0, or -1 when it could not allocate
    its buffer (MemoryError). An exception in any thread's kernel (an interrupt in this one)
    stops the threads taking more ranges and is raised here once they have all stopped — a
    helper thread's is not lost, nor does this one return while helpers still run."""
    if n <= 0:
        return
    t = threads() if n_threads is None else max(1, n_threads)
    k = max(1, min(-(-n // align), pieces if pieces is not None else 4 * t))
    cuts = np.minimum(n, -(-np.linspace(0, n, k + 1) // align).astype(np.int64) * align)
    cuts[-1] = n
    todo = iter(range(k))
    lock = threading.Lock()
    failed, errors = [], []

    def work():
        try:
            while not errors:
                with lock:
                    i = next(todo, None)
                if i is None:
                    return
                if cuts[i] < cuts[i + 1] and kernel(int(cuts[i]), int(cuts[i + 1])):
                    failed.append(i)
        except BaseException as e:
            errors.append(e)

    n_helpers = min(t, k) - 1
    pool = _helpers(3 * t) if n_helpers else None  # (room for the validation's two lines and the writers beside)
    helpers = [pool.submit(work) for _ in range(n_helpers)]
    work()
    try:
        for h in helpers:
            h.result()  # (work records its errors: none raised here but an interrupt)
    except BaseException as e:
        errors.append(e)  # (the helpers take no more ranges)
        raise
    if errors:
        raise errors[0]
    if failed:
        raise MemoryError("a compiled kernel could not allocate its work buffer")


@functools.cache
def numpy_sorts_slowly() -> bool:
    """Whether NumPy's own sort is the slow one here: its AVX-512 path (x86-simd-sort) on AMD
    Zen 4 (family 19h), which stores through the memory-destination compress that Zen 4
    microcodes (AMD's Zen 4 optimisation guide, 2.11.2; OpenJDK turns its AVX-512 sort off on
    family 19h for this). Measured: 1 M int64 keys 88 ms there, 4.6 ms on Zen 5. (A property of
    the CPU: the answer cannot go stale within a process.)"""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as has
    except ImportError:  # (NumPy 1.x)
        from numpy.core._multiarray_umath import __cpu_features__ as has

    return fn("amd_family")() == 0x19 and bool(has.get("AVX512_SKX"))


def radix_sort(keys: np.ndarray, order: bool = False) -> np.ndarray | None:
    """Sort ``keys`` (k,) int64, C-contiguous, in place by an LSD radix sort, 8 bits a pass,
    the digits every key shares skipped (a buffer of 8 B a key); with ``order``, return the
    stable order too (``np.argsort(keys, kind="stable")``, (k,) int64; 8 B a key more)."""
    perm = np.empty(len(keys), np.int64) if order else None
    if fn("radix_sort")(ptr(keys, np.int64), len(keys), 0 if perm is None else ptr(perm, np.int64)):
        raise MemoryError("the radix sort could not allocate its buffer")
    return perm


def sort(keys: np.ndarray) -> None:
    """Sort ``keys`` (k,) int64, C-contiguous, in place: NumPy's sort, or where that is slow
    (:func:`numpy_sorts_slowly`) :func:`radix_sort` (3-5x NumPy's speed on Zen 4, half of it
    on Zen 5 for keys of 64 random bits)."""
    if numpy_sorts_slowly():
        radix_sort(keys)
    else:
        keys.sort()


def argsort(keys: np.ndarray, *, stable: bool = True) -> np.ndarray:
    """An order of ``keys`` (k,) int64 that sorts them, (k,) int64, and ``keys`` sorted in
    place. Stable: :func:`radix_sort`'s (5x NumPy's stable argsort, which is a merge sort for
    int64). With ``stable=False`` any sorting order will do, and NumPy's AVX-512 argsort is
    used where it is quick (not :func:`numpy_sorts_slowly`)."""
    if stable or numpy_sorts_slowly():
        return radix_sort(keys, order=True)
    perm = np.argsort(keys)
    keys[:] = keys[perm]
    return perm
