"""What this machine can give a run: the memory available now (estimates are checked
against it before anything large is allocated)."""

from __future__ import annotations

import contextlib
import functools
import os


def available_memory() -> int | None:
    """Bytes of physical memory a new allocation can have now: Linux's ``MemAvailable`` (free
    memory plus the page cache and slabs the kernel would reclaim), else ``SC_AVPHYS_PAGES``
    (free pages only); None where the system does not say (then no estimate can refuse a run).

    (Free pages alone undercount after a run has written large files: their page cache —
    5-6 GB after a 2049² mesh here — is reclaimable, and refusing the next run for it was wrong.)"""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return None


#: The share of the available memory a run plans to use: the rest is left to what no estimate
#: counts (the interpreter's growth, the page cache of the run's own writes, other processes).
HEADROOM = 0.9


def short_of(need: float) -> int | None:
    """The memory available now (bytes) when ``need`` bytes would take more than
    :data:`HEADROOM` of it — the caller refuses, saying both — else None (it fits, or the
    system does not say)."""
    avail = available_memory()
    return avail if avail is not None and need > HEADROOM * avail else None


def release_freed_memory() -> None:
    """Hand the heap's freed pages back to the system (glibc's ``malloc_trim``; nothing
    elsewhere).

    Why: glibc raises its mmap threshold as large arrays are freed (up to 32 MB), so a stage's
    many medium temporaries — a lattice level's prisms, a transition's faces — come from the
    heap, and once freed they stay in the process's resident set, fragmented, where the next
    large array (the tets, mmapped fresh) cannot reuse them: ~110 MB at 10 M tets, measured.
    Called between the stages that make such temporaries and those that allocate the bulk;
    a few milliseconds."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


#: glibc's mmap threshold while a mesh is validated and written (bytes; see
#: :func:`medium_arrays_mapped`), and the one it is left at after: the most glibc's own rule
#: raises it to (32 MB on 64-bit), where it stands after any large run anyway.
MMAP_THRESHOLD, MMAP_THRESHOLD_AFTER = 4 << 20, 32 << 20


@contextlib.contextmanager
def medium_arrays_mapped():
    """Within the block, serve every allocation of :data:`MMAP_THRESHOLD` and more by its own
    mmap, returned to the system when freed (glibc's ``mallopt M_MMAP_THRESHOLD``; nothing
    elsewhere); after it, :data:`MMAP_THRESHOLD_AFTER`. Process-wide while it lasts.

    Why: glibc raises its threshold as large arrays are freed (up to 32 MB), so the validation's
    and the writers' medium arrays — a boundary's face keys and rows, 5-15 MB at 10 M tets —
    come from their threads' heaps and stay resident, fragmented, once freed: the graded 513²
    run's peak 44.4-46.8 → 42.0-42.8 B/tet with it. Not for the construction: its many medium
    temporaries, each faulted in afresh when mmapped, made the volume stage ~25 % slower."""
    set_threshold = _mallopt_threshold()
    if set_threshold is None:
        yield
        return
    set_threshold(MMAP_THRESHOLD)
    try:
        yield
    finally:
        set_threshold(MMAP_THRESHOLD_AFTER)


@functools.cache
def _mallopt_threshold():
    """``mallopt(M_MMAP_THRESHOLD, n)`` of glibc, or None (another libc)."""
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):  # (musl, macOS, Windows)
        return None
    return lambda n: mallopt(-3, int(n))  # (M_MMAP_THRESHOLD = -3 in glibc's malloc.h)


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim`` from the process's own symbols, or None (another libc)."""
    import ctypes

    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # (musl, macOS, Windows)
        return None
