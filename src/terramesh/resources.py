"""What this machine can give a run: the memory available now (estimates are checked
against it before anything large is allocated)."""

from __future__ import annotations

import os


def available_memory() -> int | None:
    """Bytes of physical memory available now (``SC_AVPHYS_PAGES``); None where the system
    does not say (then no estimate can refuse a run)."""
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return None
