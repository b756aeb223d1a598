"""What this machine can give a run: the memory available now (estimates are checked
against it before anything large is allocated)."""

from __future__ import annotations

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


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim`` from the process's own symbols, or None (another libc)."""
    import ctypes

    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # (musl, macOS, Windows)
        return None
