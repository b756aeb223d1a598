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


@numba.njit(cache=True, inline="always")
def exponent(a, pow10):
    """The e in [-1, 16] with 10^e <= a < 10^(e+1), for a in [0.1, 1e17): a binary search of
    the exact powers of ten (no log10, no off-by-one to correct)."""
    lo, hi = 0, 17
    while lo < hi:
        mid = (lo + hi) // 2
        if pow10[mid] <= a:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


# The digit writing is spelt out in each kernel: as a function of its own writing into the
# caller's buffer it ran 3x slower here, inline="always" or not (the buffer's stores were no
# longer optimised); pure helpers (n_digits, mantissa, exponent) cost nothing.


@numba.njit(cache=True)
def int_rows(rows, lo, hi, first, add, seps, sep_at, buf, pos, pairs):  # noqa: C901 (one loop: see above)
    # (first >= 0: each line starts with its number first + i and seps[0]; add: added to
    # every value, e.g. 1 for 1-based ids, so the caller makes no copy)
    c0 = 1 if first >= 0 else 0
    for i in range(lo, hi):
        for j in range(rows.shape[1] + c0):
            v = first + i if j < c0 else np.int64(rows[i, j - c0]) + add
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
    digits = np.empty(17, np.uint8)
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
            e = exponent(a, pow10)
            m = mantissa(a, e, pow10)  # (>= 10^16: a >= 10^e exactly)
            if m >= 10**17 and e < 16:  # (rounded up to the next power of ten)
                e += 1
                m = mantissa(a, e, pow10)
            k = 17  # (the 17 digits as ASCII, right to left, two a step)
            while k > 1:
                q = m // 100
                r = 2 * (m - q * 100)
                digits[k - 2] = pairs[r]
                digits[k - 1] = pairs[r + 1]
                m = q
                k -= 2
            digits[0] = 48 + m
            last = 16
            while last > 0 and digits[last] == 48:  # (trailing zeros dropped, as %g does)
                last -= 1
            if e < 0:  # 0.ddd
                buf[pos] = 48
                buf[pos + 1] = 46
                pos += 2
                for k in range(last + 1):
                    buf[pos] = digits[k]
                    pos += 1
                continue
            for k in range(e + 1):
                buf[pos] = digits[k]
                pos += 1
            if last > e:
                buf[pos] = 46  # "."
                pos += 1
                for k in range(e + 1, last + 1):
                    buf[pos] = digits[k]
                    pos += 1
        buf[pos] = 10
        pos += 1
    return pos


@numba.njit(cache=True, parallel=True)
def int_blocks(rows, first, add, block, width, seps, sep_at, buf, pairs, lengths):
    """Blocks of ``block`` rows in parallel, block b written from ``b * block * width``."""
    for b in numba.prange(len(lengths)):
        lo = b * block
        hi = min(lo + block, rows.shape[0])
        start = lo * width
        lengths[b] = int_rows(rows, lo, hi, first, add, seps, sep_at, buf, start, pairs) - start


@numba.njit(cache=True, parallel=True)
def node_blocks(first, points, block, width, buf, pairs, pow10, lengths):
    for b in numba.prange(len(lengths)):
        lo = b * block
        hi = min(lo + block, points.shape[0])
        start = lo * width
        lengths[b] = node_rows(first, points, lo, hi, buf, start, pairs, pow10) - start
