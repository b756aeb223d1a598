"""Numbers as ASCII text at machine speed, for the text formats (``.inp``).

``%``-formatting a mesh's 10 M element lines goes through a Python tuple of every number
(~50 MB/s), and NumPy-only formatting (digit matrices cut by a mask) peaked at ~150 MB/s here;
these compiled kernels (``int_blocks``, ``node_blocks`` in src/terramesh/_kernels.c) write the
digits straight into a byte buffer (two digits per step from a 200-byte table), blocks of rows
on every core. The text is exactly ``%d`` for integers and exactly ``%.17g`` for the floats
taken here — zero and magnitudes in [FLOAT_MIN, FLOAT_MAX): positional, 17 significant
digits, trailing zeros dropped, at most 20 characters (CalculiX's field width), reading back
bit for bit. The 17-digit mantissa is ``|x| 10^(16-e)`` rounded to nearest-even from its exact
value, ``p + err`` by Dekker's two-product (``10^k`` is exact in a double for k <= 22), so
the digits are the correctly rounded ones C prints. Callers route any other float to Python.
"""

from __future__ import annotations

import numpy as np

from terramesh import compiled as C

#: Rows per chunk (bounded buffers: ~10-30 MB each).
ROWS = 1 << 18
#: Floats whose magnitude lies in [FLOAT_MIN, FLOAT_MAX) (or is 0) are formatted here.
FLOAT_MIN, FLOAT_MAX = 0.1, 1e17
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()
_POW10 = np.array([10.0**k for k in range(23)])


#: Rows per block a thread writes (the blocks of a chunk are written in parallel).
BLOCK = 1 << 14


def _emit(parts, f):
    """Chunks to ``f`` (no copy) or, without a file, joined into bytes."""
    if f is None:
        return b"".join(bytes(p) for p in parts)
    for p in parts:
        f.write(p)
    return None


def _pieces(buf, lengths, width):
    """The written part of each block of ``buf`` (views)."""
    for b, n in enumerate(lengths.tolist()):
        yield memoryview(buf[b * BLOCK * width : b * BLOCK * width + n])


def int_lines(rows: np.ndarray, seps: list[bytes], f=None, *, first: int | None = None, add: int = 0) -> bytes | None:
    """Rows of integers (n, k), column j followed by ``seps[j]`` (e.g. ``b", "`` and
    ``b"\n"`` last): exactly ``%d`` would write them. ``add`` is added to every value (1 for
    1-based ids: no copy of the rows); with ``first``, each line starts with its number
    (``first``, ``first + 1``, ...) and ``seps[0]``, the columns taking ``seps[1:]``. The
    values written must be non-negative. Written to the binary file ``f`` chunk by chunk if
    given, else returned."""
    rows = np.asarray(rows)
    if rows.dtype not in (np.int32, np.int64):  # (the two types the kernels are compiled for; contiguous a chunk at a time below)
        rows = rows.astype(np.int64)
    if len(rows) and int(rows.min()) + add < 0 or (first is not None and first < 0):
        raise ValueError("expected non-negative integers")
    sep = np.frombuffer(b"".join(seps), np.uint8)
    sep_at = np.r_[0, np.cumsum([len(s) for s in seps])].astype(np.int64)
    width = 19 * (rows.shape[1] + (first is not None)) + len(sep) if rows.ndim == 2 else 0
    buf = np.empty(min(len(rows), ROWS) * width, np.uint8)
    tables = C.ptr(sep, np.uint8), C.ptr(sep_at, np.int64), C.ptr(buf, np.uint8), C.ptr(_PAIRS, np.uint8)

    def parts():
        for lo in range(0, len(rows), ROWS):
            r = np.ascontiguousarray(rows[lo : lo + ROWS])
            lengths = np.zeros(-(-len(r) // BLOCK), np.int64)
            kern, pl = C.fn("int_blocks_", r), C.ptr(lengths, np.int64)
            start = -1 if first is None else first + lo
            args = (C.ptr(r, r.dtype), len(r), r.shape[1], start, add, BLOCK, width, *tables)
            C.parallel(lambda b0, b1, k=kern, a=args, pl=pl: k(*a, b0, b1, pl), len(lengths), pieces=len(lengths))
            yield from _pieces(buf, lengths, width)

    return _emit(parts(), f)


def node_lines(first: int, points: np.ndarray, f=None) -> bytes | None:
    """``id, x, y, z`` lines, ids from ``first``, coordinates as ``%.17g`` (every value zero or
    of magnitude in [FLOAT_MIN, FLOAT_MAX): the caller's to ensure); to ``f`` or returned."""
    width = 20 + 3 * 23 + 1
    buf = np.empty(min(len(points), ROWS) * width, np.uint8)
    kern, tables = C.fn("node_blocks"), (C.ptr(buf, np.uint8), C.ptr(_PAIRS, np.uint8), C.ptr(_POW10, np.float64))

    def parts():
        for lo in range(0, len(points), ROWS):
            p = np.ascontiguousarray(points[lo : lo + ROWS], dtype=np.float64)
            lengths = np.zeros(-(-len(p) // BLOCK), np.int64)
            args = (first + lo, C.ptr(p, np.float64), len(p), BLOCK, width, *tables)
            pl = C.ptr(lengths, np.int64)
            C.parallel(lambda b0, b1, a=args, pl=pl: kern(*a, b0, b1, pl), len(lengths), pieces=len(lengths))
            yield from _pieces(buf, lengths, width)

    return _emit(parts(), f)
