"""The numba kernels of :mod:`._text` (imported on first use: numba's import is ~0.3 s)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def n_digits(v):
    # (a comparison chain: no division, and 2.5x faster than a loop of multiplications here;
    # all int64 — mixing in uint64 would make numba compute in float64)
    if v < 10_000:
        return 1 if v < 10 else 2 if v < 100 else 3 if v < 1000 else 4
    if v < 100_000_000:
        return 5 if v < 100_000 else 6 if v < 1_000_000 else 7 if v < 10_000_000 else 8
    n, t = 9, v // 1_000_000_000
    while t > 0:
        t //= 10
        n += 1
    return n


@numba.njit(cache=True, inline="always")
def split(x):
    t = 134217729.0 * x  # (2^27 + 1: Veltkamp's split into two 26-bit halves)
    hi = t - (t - x)
    return hi, x - hi


@numba.njit(cache=True, inline="always")
def mantissa(a, e, pow10):
    # round(a 10^(16 - e)) from the exact product p + err (Dekker): p is an even
    # integer-valued double here (>= 2^53), so rint(err) rounds the exact value half-even.
    b = pow10[16 - e]
    p = a * b
    ah, al = split(a)
    bh, bl = split(b)
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return np.int64(p) + np.int64(np.rint(err))


# The digit writing is spelt out in each kernel: as a function of its own writing into the
# caller's buffer it ran 3x slower here, inline="always" or not (the buffer's stores were no
# longer optimised); pure helpers (n_digits, mantissa) cost nothing.


@numba.njit(cache=True)
def int_rows(rows, lo, hi, seps, sep_at, buf, pos, pairs):
    for i in range(lo, hi):
        for j in range(rows.shape[1]):
            v = rows[i, j]
            n = n_digits(v)
            p = pos + n
            while v >= 100:  # (right to left, two digits a step)
                q = v // 100
                r = 2 * (v - q * 100)
                p -= 2
                buf[p] = pairs[r]
                buf[p + 1] = pairs[r + 1]
                v = q
            if v >= 10:
                buf[p - 2] = pairs[2 * v]
                buf[p - 1] = pairs[2 * v + 1]
            else:
                buf[p - 1] = 48 + v
            pos += n
            for s in range(sep_at[j], sep_at[j + 1]):
                buf[pos] = seps[s]
                pos += 1
    return pos


@numba.njit(cache=True)
def node_rows(first, points, lo, hi, buf, pos, pairs, pow10):  # noqa: C901, PLR0915 (one loop: see above)
    digits = np.empty(17, np.int64)
    for i in range(lo, hi):
        v = first + i
        n = n_digits(v)
        p = pos + n
        while v >= 100:
            q = v // 100
            r = 2 * (v - q * 100)
            p -= 2
            buf[p] = pairs[r]
            buf[p + 1] = pairs[r + 1]
            v = q
        if v >= 10:
            buf[p - 2] = pairs[2 * v]
            buf[p - 1] = pairs[2 * v + 1]
        else:
            buf[p - 1] = 48 + v
        pos += n
        for j in range(3):
            buf[pos] = 44  # ", "
            buf[pos + 1] = 32
            pos += 2
            x = points[i, j]
            if x < 0 or (x == 0 and np.signbit(x)):
                buf[pos] = 45  # "-"
                pos += 1
            a = abs(x)
            if a == 0:
                buf[pos] = 48
                pos += 1
                continue
            e = min(max(int(np.floor(np.log10(a))), -1), 16)
            m = mantissa(a, e, pow10)
            if m < 10**16 and e > -1:  # (log10 one off at a power of ten)
                e -= 1
                m = mantissa(a, e, pow10)
            elif m >= 10**17 and e < 16:
                e += 1
                m = mantissa(a, e, pow10)
            for k in range(16, -1, -1):
                q = m // 10
                digits[k] = m - q * 10
                m = q
            last = 16
            while last > 0 and digits[last] == 0:  # (trailing zeros dropped, as %g does)
                last -= 1
            if e < 0:  # 0.ddd
                buf[pos] = 48
                buf[pos + 1] = 46
                pos += 2
                for k in range(last + 1):
                    buf[pos] = 48 + digits[k]
                    pos += 1
                continue
            for k in range(e + 1):
                buf[pos] = 48 + digits[k]
                pos += 1
            if last > e:
                buf[pos] = 46  # "."
                pos += 1
                for k in range(e + 1, last + 1):
                    buf[pos] = 48 + digits[k]
                    pos += 1
        buf[pos] = 10
        pos += 1
    return pos


@numba.njit(cache=True, parallel=True)
def int_blocks(rows, block, width, seps, sep_at, buf, pairs, lengths):
    """Blocks of ``block`` rows in parallel, block b written from ``b * block * width``."""
    for b in numba.prange(len(lengths)):
        lo = b * block
        hi = min(lo + block, rows.shape[0])
        start = lo * width
        lengths[b] = int_rows(rows, lo, hi, seps, sep_at, buf, start, pairs) - start


@numba.njit(cache=True, parallel=True)
def node_blocks(first, points, block, width, buf, pairs, pow10, lengths):
    for b in numba.prange(len(lengths)):
        lo = b * block
        hi = min(lo + block, points.shape[0])
        start = lo * width
        lengths[b] = node_rows(first, points, lo, hi, buf, start, pairs, pow10) - start
