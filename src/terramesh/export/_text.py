"""Numbers as ASCII text at array speed, for the text formats (``.inp``).

``%``-formatting a mesh's 10 M element lines goes through a Python tuple of every number
(~50 MB/s). Here each column is turned into a byte matrix at once — two decimal digits per
step from a 100-entry table — and the lines are cut out of the rows of those matrices with one
boolean mask (the leading zeros, the trailing zeros of a fraction). The text is the same as
``%d`` for integers and as ``%.17g`` for the floats it takes (positional, 17 significant
digits, trailing zeros dropped: exact on reading back, and at most 20 characters — CalculiX's
field width); the callers route any other float (magnitudes below 0.1, 1e17 or more) to
Python's formatting.
"""

from __future__ import annotations

import numpy as np

#: Rows per chunk (bounded temporaries: ~10-20 MB each).
ROWS = 1 << 18
#: The four-character decimal of 0..9999 as one little-endian 32-bit word (first digit first).
_QUADS = np.frombuffer("".join(f"{i:04d}" for i in range(10_000)).encode(), "<u4").copy()
#: Floats whose magnitude lies in [FLOAT_MIN, FLOAT_MAX) (or is 0) are formatted here.
FLOAT_MIN, FLOAT_MAX = 0.1, 1e17
#: Exact powers of ten in extended precision, 10**0 .. 10**18 (for the 17-digit mantissas).
_EXTENDED = np.finfo(np.longdouble).nmant >= 63
_POW = np.array([np.longdouble(10) ** k for k in range(19)], np.longdouble)


def exact_floats() -> bool:
    """Whether this platform's ``long double`` has the 64-bit mantissa the float path needs
    (x86-64 Linux; otherwise the callers keep ``%.17g``)."""
    return bool(_EXTENDED)


def _digits(v: np.ndarray, width: int) -> np.ndarray:
    """(n, width) ASCII digits of non-negative integers ``v`` < 10**width, zero-padded: four
    digits per step from a 10,000-word table (40 kB: it stays in cache)."""
    if width > 19:
        raise ValueError(f"at most 19 digits, asked for {width}")
    w4 = -(-width // 4) * 4
    out = np.empty((len(v), w4), np.uint8)
    words = out.view("<u4")
    if width <= 8:
        x = v.astype(np.uint32)
        for p in range(w4 // 4 - 1, -1, -1):
            if p:
                x, r = np.divmod(x, np.uint32(10_000))
            else:
                r = x
            words[:, p] = _QUADS[r]
    else:  # (the last 8 digits in 32-bit arithmetic, the rest likewise)
        hi, lo = np.divmod(v.astype(np.uint64), np.uint64(10**8))
        out[:, w4 - 8 :] = _digits(lo, 8)
        out[:, : w4 - 8] = _digits(hi, w4 - 8)
    return out[:, w4 - width :]


def int_block(v: np.ndarray):
    """(chars (n, w), keep (n, w)) of non-negative integers as ``%d``."""
    v = np.asarray(v)
    width = len(str(int(v.max(initial=0))))
    d = _digits(v, width)
    keep = np.empty((len(v), width), bool)
    for i in range(width - 1):  # (a digit is kept from the value's first one on)
        np.greater_equal(v, 10 ** (width - 1 - i), out=keep[:, i])
    keep[:, width - 1] = True
    return d, keep


def float_block(x: np.ndarray):
    """(chars (n, 20), keep (n, 20)) of floats as ``%.17g``, for 0 and magnitudes in
    [FLOAT_MIN, FLOAT_MAX) (the caller's to ensure)."""
    x = np.asarray(x, np.float64)
    a = np.abs(x)
    zero = a == 0
    e = np.floor(np.log10(np.where(zero, 1.0, a))).astype(np.int64)
    ext = a.astype(np.longdouble)
    # log10 may be off by one at a power of ten: settle the exponent exactly.
    e -= ext < _POW[np.clip(e, 0, 18)] * np.where(e < 0, np.longdouble(0.1), 1)
    e += ext >= _POW[np.clip(e + 1, 0, 18)]
    e = np.where(zero, 0, e)
    # The 17 significant digits: |x| 10**(16 - e), correctly rounded in 64-bit mantissas
    # (error below 0.01 of the last digit, well inside half a double's spacing).
    m = np.rint(ext * _POW[16 - e]).astype(np.uint64)
    up = m >= np.uint64(10**17)  # (rounded up to the next power of ten)
    m = np.where(up, m // np.uint64(10), m)
    e = e + up
    m = np.where(zero, np.uint64(0), m)
    d = _digits(m, 17)
    xd = np.concatenate([np.full((len(x), 1), 48, np.uint8), d], axis=1)  # ("0" d0 .. d16)
    start = (e >= 0).astype(np.int64)  # (e = -1: "0." then the 17 digits)
    intd = np.where(e >= 0, e + 1, 1)
    frac = 18 - start - intd
    nz = d != 48
    last = 16 - np.argmax(nz[:, ::-1], axis=1)  # (index of the last nonzero digit)
    trailing = np.where(nz.any(axis=1), 16 - last, 17)
    kept = frac - np.minimum(trailing, frac)
    width = intd + np.where(kept > 0, kept + 1, 0)
    j = np.arange(19)
    src = np.clip(start[:, None] + j - (j > intd[:, None]), 0, 17)
    body = np.take_along_axis(xd, src, axis=1)
    body[j == intd[:, None]] = ord(".")
    sign = np.full((len(x), 1), ord("-"), np.uint8)
    chars = np.concatenate([sign, body], axis=1)
    keep = np.concatenate([np.signbit(x)[:, None], j < width[:, None]], axis=1)
    return chars, keep


def lines(blocks) -> bytes:
    """One text of rows: ``blocks`` is a list of (chars (n, w), keep (n, w) or None) and
    literal byte strings (the same in every row), laid side by side; the kept bytes in row
    order."""
    n = next(len(b[0]) for b in blocks if not isinstance(b, bytes))
    widths = [len(b) if isinstance(b, bytes) else b[0].shape[1] for b in blocks]
    chars = np.empty((n, sum(widths)), np.uint8)
    keep = np.ones((n, sum(widths)), bool)
    at = 0
    for b, w in zip(blocks, widths, strict=True):
        if isinstance(b, bytes):
            chars[:, at : at + w] = np.frombuffer(b, np.uint8)
        else:
            chars[:, at : at + w] = b[0]
            if b[1] is not None:
                keep[:, at : at + w] = b[1]
        at += w
    return chars[keep].tobytes()


def int_lines(rows: np.ndarray, seps: list[bytes]) -> bytes:
    """Rows of non-negative integers (n, k), column j followed by ``seps[j]`` (e.g. ``b", "``
    and ``b"\\n"`` last), as ``%d`` would write them; in chunks of :data:`ROWS`."""
    rows = np.asarray(rows)
    out = []
    for lo in range(0, len(rows), ROWS):
        r = rows[lo : lo + ROWS]
        blocks = []
        for j, sep in enumerate(seps):
            blocks += [int_block(r[:, j]), sep]
        out.append(lines(blocks))
    return b"".join(out)
