"""The per-tet quality measures of :func:`terramesh.check.quality.mesh_quality` as numba
loops (imported on first use; compiled once, then loaded from numba's disk cache).

Same definitions as :func:`terramesh.check.quality.tet_quality`, in double precision: for
each tet its signed volume, min and max dihedral angle, radius ratio and aspect ratio. The
angles come from the largest and smallest of the six ``-n_i . n_j`` (their ``arccos`` taken
by NumPy's vectorised ufunc, two per tet); below 0.5° a cosine cannot resolve the angle, and
the six angles are taken again as ``atan2(|n_i x n_j|, -n_i . n_j)``, exact to round-off
however thin the tet. The NumPy version held a dozen (m,) temporaries per block and ran at
~120 ns a tet on two threads; the scalar numba loop ~40 ns; this one ~15 ns (31 M tets in
0.5 s).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@numba.njit(cache=True, inline="always", error_model="numpy")
def _atan2(ax, ay, az, bx, by, bz):
    cx, cy, cz = _cross(ax, ay, az, bx, by, bz)
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), -(ax * bx + ay * by + az * bz))


@numba.njit(cache=True, error_model="numpy")
def _exact_angles(a0, a1, a2, b0, b1, b2, c0, c1, c2, d0, d1, d2):
    """(min, max) dihedral angle in degrees from atan2 of the six face pairs (thin tets)."""
    e = (
        _atan2(a0, a1, a2, b0, b1, b2),
        _atan2(a0, a1, a2, c0, c1, c2),
        _atan2(a0, a1, a2, d0, d1, d2),
        _atan2(b0, b1, b2, c0, c1, c2),
        _atan2(b0, b1, b2, d0, d1, d2),
        _atan2(c0, c1, c2, d0, d1, d2),
    )
    return math.degrees(min(e)), math.degrees(max(e))


#: Tets a block of :func:`tet_measures` gathers (12 coordinates each: 192 KB, in L2).
BLOCK = 2048


@numba.njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def tet_measures(points, tets, lo, hi, vol, min_dih, max_dih, rr, ar):
    """Fill ``vol`` (m³), ``rr``, ``ar`` for tets ``lo:hi`` (index ``t - lo``), and in
    ``min_dih``, ``max_dih`` the cosines of those angles (clipped to [-1, 1]: the caller takes
    their ``arccos``, then :func:`fix_angles`); a non-positive tet gets radius ratio 0, aspect
    ratio inf.

    Block by block on every core: the tets' corners gathered into columns, then one loop
    without branches over the block, which LLVM vectorises (its square roots and divisions
    four at a time: 2.4x the scalar loop)."""
    n = hi - lo
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        s = lo + blk * BLOCK
        k = min(hi, s + BLOCK) - s
        o = s - lo
        X = np.empty((9, BLOCK))
        for i in range(k):
            a, b, c, d = tets[s + i, 0], tets[s + i, 1], tets[s + i, 2], tets[s + i, 3]
            ax, ay, az = points[a, 0], points[a, 1], points[a, 2]
            X[0, i], X[1, i], X[2, i] = points[b, 0] - ax, points[b, 1] - ay, points[b, 2] - az
            X[3, i], X[4, i], X[5, i] = points[c, 0] - ax, points[c, 1] - ay, points[c, 2] - az
            X[6, i], X[7, i], X[8, i] = points[d, 0] - ax, points[d, 1] - ay, points[d, 2] - az
        for i in range(k):  # (no calls, no branches: vectorised)
            x1, y1, z1, x2, y2, z2, x3, y3, z3 = X[0, i], X[1, i], X[2, i], X[3, i], X[4, i], X[5, i], X[6, i], X[7, i], X[8, i]
            x21, y21, z21 = x2 - x1, y2 - y1, z2 - z1
            x31, y31, z31 = x3 - x1, y3 - y1, z3 - z1
            x32, y32, z32 = x3 - x2, y3 - y2, z3 - z2
            # outward normals of the faces opposite each corner (twice their areas)
            n0x, n0y, n0z = y21 * z31 - z21 * y31, z21 * x31 - x21 * z31, x21 * y31 - y21 * x31
            n1x, n1y, n1z = y3 * z2 - z3 * y2, z3 * x2 - x3 * z2, x3 * y2 - y3 * x2
            n2x, n2y, n2z = y1 * z3 - z1 * y3, z1 * x3 - x1 * z3, x1 * y3 - y1 * x3
            n3x, n3y, n3z = y2 * z1 - z2 * y1, z2 * x1 - x2 * z1, x2 * y1 - y2 * x1
            l0 = math.sqrt(n0x * n0x + n0y * n0y + n0z * n0z)
            l1 = math.sqrt(n1x * n1x + n1y * n1y + n1z * n1z)
            l2 = math.sqrt(n2x * n2x + n2y * n2y + n2z * n2z)
            l3 = math.sqrt(n3x * n3x + n3y * n3y + n3z * n3z)
            i0, i1, i2, i3 = 1.0 / l0, 1.0 / l1, 1.0 / l2, 1.0 / l3
            v6 = x1 * (y2 * z3 - z2 * y3) + y1 * (z2 * x3 - x2 * z3) + z1 * (x2 * y3 - y2 * x3)
            vol[o + i] = v6 / 6.0
            c01 = -(n0x * n1x + n0y * n1y + n0z * n1z) * i0 * i1
            c02 = -(n0x * n2x + n0y * n2y + n0z * n2z) * i0 * i2
            c03 = -(n0x * n3x + n0y * n3y + n0z * n3z) * i0 * i3
            c12 = -(n1x * n2x + n1y * n2y + n1z * n2z) * i1 * i2
            c13 = -(n1x * n3x + n1y * n3y + n1z * n3z) * i1 * i3
            c23 = -(n2x * n3x + n2y * n3y + n2z * n3z) * i2 * i3
            min_dih[o + i] = min(1.0, max(-1.0, max(max(max(c01, c02), max(c03, c12)), max(c13, c23))))
            max_dih[o + i] = min(1.0, max(-1.0, min(min(min(c01, c02), min(c03, c12)), min(c13, c23))))
            area = l0 + l1 + l2 + l3
            s0 = x1 * x1 + y1 * y1 + z1 * z1
            s1 = x2 * x2 + y2 * y2 + z2 * z2
            s2 = x3 * x3 + y3 * y3 + z3 * z3
            s3 = x21 * x21 + y21 * y21 + z21 * z21
            s4 = x31 * x31 + y31 * y31 + z31 * z31
            s5 = x32 * x32 + y32 * y32 + z32 * z32
            # Opposite edge pairs (ab, cd), (ac, bd), (ad, bc): R = sqrt(...) / (24 V).
            p, q, r = math.sqrt(s0 * s5), math.sqrt(s1 * s4), math.sqrt(s2 * s3)
            circ = math.sqrt(max((p + q + r) * (p + q - r) * (p - q + r) * (-p + q + r), 0.0)) / (4.0 * v6)
            inr = 0.5 * v6 / (0.5 * area)  # 3 V / S
            good = v6 > 0
            rr[o + i] = 3.0 * inr / circ if good else 0.0
            ar[o + i] = math.sqrt(max(max(max(s0, s1), max(s2, s3)), max(s4, s5))) / (2.0 * math.sqrt(6.0) * inr) if good else np.inf


@numba.njit(cache=True, nogil=True, error_model="numpy")
def fix_angles(points, tets, lo, vol, min_dih, max_dih):
    """After the ``arccos`` of :func:`tet_measures`' cosines (NumPy's, vectorised: 6x
    libm's): below 0.5° a cosine cannot resolve the angle, and the six are taken again as
    ``atan2(|n_i x n_j|, -n_i . n_j)``; a non-positive tet's min is 0."""
    for i in range(len(vol)):  # (one core: a compare a tet, rarely more; a parallel loop compiles 1 s longer)
        if min_dih[i] < 0.5:
            t = lo + i
            a, b, c, d = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
            ax, ay, az = points[a, 0], points[a, 1], points[a, 2]
            min_dih[i], max_dih[i] = _thin(
                points[b, 0] - ax, points[b, 1] - ay, points[b, 2] - az,
                points[c, 0] - ax, points[c, 1] - ay, points[c, 2] - az,
                points[d, 0] - ax, points[d, 1] - ay, points[d, 2] - az,
            )  # fmt: skip
        if not vol[i] > 0:
            min_dih[i] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _thin(x1, y1, z1, x2, y2, z2, x3, y3, z3):
    """(min, max) dihedral angle in degrees of the tet of edges (1), (2), (3) from its first
    corner, by :func:`_exact_angles`."""
    n0 = _cross(x2 - x1, y2 - y1, z2 - z1, x3 - x1, y3 - y1, z3 - z1)
    n1 = _cross(x3, y3, z3, x2, y2, z2)
    n2 = _cross(x1, y1, z1, x3, y3, z3)
    n3 = _cross(x2, y2, z2, x1, y1, z1)
    return _exact_angles(n0[0], n0[1], n0[2], n1[0], n1[1], n1[2], n2[0], n2[1], n2[2], n3[0], n3[1], n3[2])


@numba.njit(cache=True, parallel=True, nogil=True)
def block_summary(mn, mx, rr, ar, inv_d, inv_r, chunk, hist_d, hist_r, red):
    """Histograms and extremes of a block's measures in one pass on every core: chunk c of
    ``chunk`` tets counts into row c of ``hist_d`` (min dihedral, bins of 1 / ``inv_d``°, the
    last bin open) and ``hist_r`` (radius ratio, bins of 1 / ``inv_r``, clipped at both ends)
    and writes ``red[c]`` = (min of mn, max of mx, min of rr, max of ar, sum of the finite ar).
    The same bins as NumPy's ``bincount`` of the truncated, clipped values (a test holds them)."""
    n = len(mn)
    nd, nr = hist_d.shape[1], hist_r.shape[1]
    parts = (n + chunk - 1) // chunk
    for c in numba.prange(parts):
        lo_mn, hi_mx, lo_rr, hi_ar, s_ar = np.inf, 0.0, np.inf, 0.0, 0.0
        for t in range(c * chunk, min(n, (c + 1) * chunk)):
            d = int(mn[t] * inv_d)  # (NaN, never made by tet_measures, would land in bin 0, not out of bounds)
            hist_d[c, min(max(d, 0), nd - 1)] += 1
            r = int(rr[t] * inv_r)
            hist_r[c, min(max(r, 0), nr - 1)] += 1
            lo_mn = min(lo_mn, mn[t])
            hi_mx = max(hi_mx, mx[t])
            lo_rr = min(lo_rr, rr[t])
            hi_ar = max(hi_ar, ar[t])
            if math.isfinite(ar[t]):
                s_ar += ar[t]
        red[c, 0], red[c, 1], red[c, 2], red[c, 3], red[c, 4] = lo_mn, hi_mx, lo_rr, hi_ar, s_ar
