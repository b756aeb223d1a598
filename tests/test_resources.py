"""What the machine can give a run (resources.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from terramesh.resources import available_memory, release_freed_memory


@pytest.mark.skipif(not Path("/proc/meminfo").exists(), reason="needs Linux's /proc/meminfo")
def test_available_memory_counts_the_reclaimable_page_cache():
    # MemAvailable, not the free pages alone: after large outputs the page cache holds them,
    # and a run that fits must not be refused for it.
    fields = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
    expected = int(fields["MemAvailable"].split()[0]) * 1024
    got = available_memory()
    assert abs(got - expected) < 256 << 20  # (the machine's use moves between the two reads)
    assert got >= os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") - (256 << 20)


def test_release_freed_memory_runs_anywhere():
    release_freed_memory()  # (glibc's malloc_trim here; a no-op where there is none)
    release_freed_memory()


_MEDIUM = """
import os, numpy as np
from terramesh.resources import _mallopt_threshold, medium_arrays_mapped
def resident():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
if _mallopt_threshold() is None:
    print("skip"); raise SystemExit
big = np.ones(3 << 20)  # (24 MB mmapped and freed: glibc raises its threshold to 24 MB)
del big
with medium_arrays_mapped() if MAPPED else open(os.devnull):
    before = resident()
    medium = np.ones(2 << 20)  # (16 MB: from the heap at the raised threshold, resident once freed)
    grew = resident() - before
    del medium
    print(grew >> 20, (resident() - before) >> 20)
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux's /proc/self/statm")
@pytest.mark.parametrize("mapped", [True, False])
def test_a_medium_array_freed_while_mapped_leaves_the_resident_set(mapped):
    # (a fresh process: in one whose heap has free space, glibc serves a medium array from it)
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", f"MAPPED = {mapped}\n" + _MEDIUM], capture_output=True, text=True, check=True)
    if run.stdout.strip() == "skip":
        pytest.skip("not glibc: no mmap threshold to set")
    grew, kept = map(int, run.stdout.split())
    assert grew >= 15
    assert (kept <= 1) if mapped else (kept >= 15)  # (the control: without it, glibc keeps it)
