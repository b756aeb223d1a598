"""Atomic writes: a temporary file beside the target, renamed over it only when complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from terramesh.errors import OutputExistsError


@contextlib.contextmanager
def atomic(path: Path, overwrite: bool):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success only."""
    if path.exists() and not overwrite:
        raise OutputExistsError(f"expected a new output file, found an existing '{path}'; pass --overwrite to replace it")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.resolve().parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
