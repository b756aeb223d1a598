"""Files written past the page cache (``O_DIRECT``), for the pieces of a tiled run.

A tiled run's workers each write gigabytes of pieces that no one on that machine reads again
(the driver, or the user's reader, opens them later, usually from another node). Written
through the page cache, every byte first lands in a page of the worker's memory that the
kernel must find — on a VM whose free memory goes back to its host (free page reporting,
virtio-balloon) that is a fresh page the host must supply, ~2 s a GB measured here against
~0.2 s a GB for pages in use lately — and the cached copy then only evicts what the other
workers need. ``O_DIRECT`` sends the data from our own buffer to the device: the kernel's
copy and its pages are gone (a 0.5 GB piece 0.2-1.3 s → 0.14-0.3 s here, its system time
0.1-1.1 → 0.03 s). The cost is that each write waits for the device, so the single-machine
writers keep the page cache (a user's ParaView reads their file next, and a slow disk
would make the run wait for it).

``O_DIRECT`` needs the buffer, the file offset and the length aligned to the device's
logical block: the data is staged in a page-aligned buffer of :data:`STAGE` bytes written
whole, the last block padded and the file cut back to its length. Where the file system
refuses ``O_DIRECT`` (tmpfs on older kernels, some FUSE and network file systems, systems
without it; this project's VMs' tmpfs takes it) the same bytes are written through the page cache.
"""

from __future__ import annotations

import errno
import mmap
import os

#: Bytes staged between writes (a multiple of every logical block size in use, 512-4096).
STAGE = 1 << 23
_ALIGN = 4096


class StreamingFile:
    """A write-only binary file, ``O_DIRECT`` where the file system takes it.

    Parameters
    ----------
    path : path-like
        Created or truncated (mode 0o644 before the umask).

    Notes
    -----
    Only :meth:`write` and :meth:`close` (and the context manager): the pieces are written
    front to back in one pass. ``direct`` says whether the bytes went past the page cache.
    """

    def __init__(self, path):
        flag = getattr(os, "O_DIRECT", 0)
        self.direct = bool(flag)
        self._fd = None
        if flag:
            try:
                self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | flag, 0o644)
            except OSError as exc:
                if exc.errno != errno.EINVAL:  # (EINVAL: this file system has no O_DIRECT)
                    raise
                self.direct = False
        if self._fd is None:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            self._buf = mmap.mmap(-1, STAGE)  # (page-aligned, as O_DIRECT needs)
        except BaseException:
            os.close(self._fd)
            raise
        self._view = memoryview(self._buf)
        self._n = 0  # bytes staged
        self._size = 0  # bytes written by the caller

    def write(self, data) -> int:
        """Stage ``data`` (any bytes-like object) and write every full stage; returns its length."""
        mv = memoryview(data).cast("B")
        n = len(mv)
        while len(mv):
            k = min(STAGE - self._n, len(mv))
            self._view[self._n : self._n + k] = mv[:k]
            self._n += k
            mv = mv[k:]
            if self._n == STAGE:
                self._flush(STAGE)
                self._n = 0
        self._size += n
        return n

    def _flush(self, length: int) -> None:
        """Write the first ``length`` staged bytes (all of them, whatever the device takes a call)."""
        done = 0
        with self._view[:length] as view:  # (released even on an error: the buffer closes after)
            while done < length:
                try:
                    done += os.write(self._fd, view[done:])
                except OSError as exc:
                    # (a device whose blocks are larger than the alignment, or a file system that
                    # took the O_DIRECT open but not the write: the rest through the page cache;
                    # a failed write moved nothing, so the offset is still right)
                    if exc.errno != errno.EINVAL or not self.direct:
                        raise
                    self._buffered()

    def _buffered(self) -> None:
        import fcntl

        fcntl.fcntl(self._fd, fcntl.F_SETFL, fcntl.fcntl(self._fd, fcntl.F_GETFL) & ~os.O_DIRECT)
        self.direct = False

    def close(self) -> None:
        """Write what is staged (padded to a whole block when direct, the file then cut back)."""
        if self._fd is None:
            return
        try:
            if self._n:
                if self.direct:
                    padded = -(-self._n // _ALIGN) * _ALIGN
                    self._view[self._n : padded] = bytes(padded - self._n)
                    self._flush(padded)
                    os.ftruncate(self._fd, self._size)  # (the padding cut off)
                else:
                    self._flush(self._n)
                self._n = 0
        finally:
            self._release()

    def _release(self) -> None:
        fd, self._fd = self._fd, None
        os.close(fd)
        try:
            self._view.release()
            self._buf.close()
        except BufferError:  # (a slice still held by an error's traceback: unmapped with it)
            pass

    def __enter__(self) -> StreamingFile:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        elif self._fd is not None:  # (failed: what is staged is dropped, the caller removes the file)
            self._release()
