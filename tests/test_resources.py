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
