"""The per-tet quality measures of :func:`terramesh.check.quality.mesh_quality` (C loops,
``_kernels.c``, through :mod:`terramesh.compiled`).

Same definitions as :func:`terramesh.check.quality.tet_quality`, in double precision: for
each tet its signed volume, min and max dihedral angle, radius ratio and aspect ratio. With
``e1, e2, e3`` the edges from the first corner, the faces' outward normals (twice their
areas) are ``n0 = (e2 - e1) x (e3 - e1)``, ``n1 = e3 x e2``, ``n2 = e1 x e3``, ``n3 = e2 x e1``;
the six dihedral cosines ``-n_i . n_j / |n_i||n_j|``; the circumradius ``sqrt((p + q + r)(p + q
- r)(p - q + r)(-p + q + r)) / 24 V`` from the products ``p, q, r`` of opposite edges; the
inradius ``3 V / S``; the radius ratio ``3 r / R`` and the aspect ratio ``longest edge / (2 sqrt 6
r)``. The angles come from the largest and smallest cosine (their ``arccos`` taken by NumPy's
vectorised ufunc, two per tet); below 0.5° a cosine cannot resolve the angle, and the six
angles are taken again as ``atan2(|n_i x n_j|, -n_i . n_j)``, exact to round-off however thin
the tet. A block of :data:`BLOCK` tets' corners is gathered into columns, then measured by
one loop without branches, which the compiler vectorises (AVX-512 or AVX2 where the CPU has it,
the same values from each).
"""

from __future__ import annotations

import numpy as np

from terramesh import compiled as C

#: Tets a block of :func:`tet_measures` gathers (12 coordinates each: 192 KB, in L2); as in
#: ``_kernels.c``.
BLOCK = 2048


def tet_measures(points, tets, lo: int, hi: int, vol, min_dih, max_dih, rr, ar, *, parallel: bool = True) -> None:
    """Fill the (hi - lo,) float64 arrays ``vol`` (m³), ``min_dih``, ``max_dih`` (°), ``rr``,
    ``ar`` for tets ``lo:hi`` (index ``t - lo``) of ``tets`` (m, 4) int32 or int64, C-contiguous,
    on ``points`` (n, 3) float64; a non-positive tet gets min dihedral 0, radius ratio 0, aspect
    ratio inf. Each thread's piece in three steps: the C loop (the angles' cosines, clipped to
    [-1, 1]), NumPy's ``arccos`` of them to degrees (it lets go of the GIL too), then
    ``fix_angles`` (below 0.5° the six angles again as ``atan2(|n_i x n_j|, -n_i . n_j)``, a
    non-positive tet's min 0) — so none of it waits on one core. With ``parallel`` off, all of
    it on the calling thread (a caller that runs blocks on every core itself)."""
    f, pp, pt = C.fn("tet_measures_", tets), C.ptr(points, np.float64), C.ptr(tets, tets.dtype)
    outs = [C.ptr(a, np.float64) for a in (vol, min_dih, max_dih, rr, ar)]
    fix = C.fn("fix_angles_", tets)

    def piece(a: int, b: int) -> int:
        if f(pp, pt, lo, lo + a, lo + b, *outs):
            return -1
        for c in (min_dih[a:b], max_dih[a:b]):  # (NumPy's arccos is vectorised, 6x libm's)
            np.arccos(c, out=c)
            np.multiply(c, 180.0 / np.pi, out=c)
        fix(pp, pt, lo + a, b - a, *(C.ptr(x[a:b], np.float64) for x in (vol, min_dih, max_dih)))
        return 0

    C.parallel(piece, hi - lo, None if parallel else 1, align=BLOCK, n_threads=None if parallel else 1)


def block_summary(mn, mx, rr, ar, inv_d: float, inv_r: float, chunk: int, hist_d, hist_r, red, *, parallel: bool = True) -> None:
    """Histograms and extremes of a block's measures in one pass on every core: chunk c of
    ``chunk`` tets counts into row c of ``hist_d`` (min dihedral, bins of 1 / ``inv_d``°, the
    last bin open) and ``hist_r`` (radius ratio, bins of 1 / ``inv_r``, clipped at both ends)
    and writes ``red[c]`` = (min of mn, max of mx, min of rr, max of ar, sum of the finite ar).
    The same bins as NumPy's ``bincount`` of the truncated, clipped values (a test holds them;
    NaN, never made by :func:`tet_measures`, would land in bin 0). With ``parallel`` off, on
    the calling thread."""
    f = C.fn("block_summary")
    pm, px, pr, pa = (C.ptr(a, np.float64) for a in (mn, mx, rr, ar))
    hd, hr, pred = C.ptr(hist_d, np.int64), C.ptr(hist_r, np.int64), C.ptr(red, np.float64)
    nd, nr = hist_d.shape[1], hist_r.shape[1]
    C.parallel(
        lambda a, b: f(pm, px, pr, pa, len(mn), inv_d, inv_r, chunk, a, b, hd, nd, hr, nr, pred),
        len(red),
        None if parallel else 1,
        n_threads=None if parallel else 1,
    )
