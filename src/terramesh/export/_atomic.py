"""Atomic, all-or-nothing writes.

Every file is written to a temporary file beside its target and placed only when complete.
Placing never replaces a file that exists at that moment unless ``overwrite`` is asked for: a
hard link (which fails if the target exists) and the temporary's removal, so two runs racing
for one name cannot silently replace each other's file (where the file system has no hard
links, an existence check and a rename, the best it allows).

Inside :func:`transaction`, files (and folders, :func:`atomic_dir`) are staged instead and
placed together when the transaction ends: if one cannot be placed — or the block raises,
KeyboardInterrupt and SIGTERM included — every temporary is removed and the files this
transaction placed are removed again, so a run's outputs appear all together or not at all.
(A file replaced under ``overwrite`` cannot be brought back.)
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import shutil
import tempfile
from pathlib import Path

from terramesh.errors import OutputExistsError

_STAGED: contextvars.ContextVar = contextvars.ContextVar("terramesh_staged", default=None)


def _exists_error(path: Path) -> OutputExistsError:
    return OutputExistsError(f"expected a new output file, found an existing '{path}'; pass --overwrite to replace it")


def _remove(p: Path) -> None:
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _place(tmp: Path, path: Path, overwrite: bool) -> None:
    """Move the finished ``tmp`` to ``path``; without ``overwrite`` never over an existing one."""
    if tmp.is_dir():
        if path.exists():
            if not overwrite:
                raise _exists_error(path)
            _remove(path)
        os.rename(tmp, path)  # (a folder: rename refuses a non-empty target)
        return
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise _exists_error(path) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EXDEV, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
            raise
        if path.exists():  # no hard links here: check, then rename
            raise _exists_error(path) from None
        os.rename(tmp, path)
        return
    tmp.unlink()


@contextlib.contextmanager
def transaction():
    """Stage every :func:`atomic` write in the block and place them together at its end
    (nested transactions join the outer one)."""
    if _STAGED.get() is not None:
        yield
        return
    staged: list = []
    token = _STAGED.set(staged)
    try:
        yield
    except BaseException:
        _STAGED.reset(token)
        for tmp, _, _ in staged:
            _remove(tmp)
        raise
    _STAGED.reset(token)
    placed = []
    try:
        for tmp, path, overwrite in staged:
            existed = path.exists()
            _place(tmp, path, overwrite)
            if not existed:
                placed.append(path)
    except BaseException:
        for p in placed:
            _remove(p)
        for tmp, _, _ in staged:
            _remove(tmp)
        raise


def _stage_or_place(tmp: Path, path: Path, overwrite: bool) -> None:
    staged = _STAGED.get()
    if staged is None:
        _place(tmp, path, overwrite)
    else:
        staged.append((tmp, path, overwrite))


@contextlib.contextmanager
def atomic(path: Path, overwrite: bool):
    """Yield a temporary path beside ``path``; place it at ``path`` on success only (now, or
    at the end of the enclosing :func:`transaction`)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise _exists_error(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.resolve().parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        _stage_or_place(tmp, path, overwrite)
    except BaseException:
        _remove(tmp)
        raise
    finally:
        if _STAGED.get() is None:
            _remove(tmp)  # (placed: gone already; failed: removed)


@contextlib.contextmanager
def atomic_dir(path: Path, overwrite: bool):
    """Yield a temporary folder beside ``path``; it becomes ``path`` on success only."""
    path = Path(path)
    if path.exists() and not overwrite and any(path.iterdir()):
        raise _exists_error(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.resolve().parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755)
        _stage_or_place(tmp, path, overwrite or not any(path.iterdir()) if path.exists() else overwrite)
    except BaseException:
        _remove(tmp)
        raise
    finally:
        if _STAGED.get() is None:
            _remove(tmp)
