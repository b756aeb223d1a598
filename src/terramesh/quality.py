"""Shape quality of linear tets: dihedral angles, radius ratio, aspect ratio.

Definitions (each 1 / 70.53° for the regular tet):

- dihedral angle at an edge: the interior angle between the two faces meeting there;
  ``cos = -n_i . n_j`` for the outward unit normals of the faces;
- radius ratio ``3 r / R`` (inradius over circumradius, normalised), in (0, 1];
- aspect ratio ``l_max / (2 sqrt(6) r)``, >= 1.

Statistics are accumulated chunk by chunk into fixed-bin histograms (0.01° and 0.0005), so
percentiles are exact to the bin width without holding a value per tet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import CHUNK, tet_edges, volume6

DIHEDRAL_BIN = 0.01  # degrees
RATIO_BIN = 0.0005
THRESHOLDS_DEG = (5.0, 10.0, 15.0, 20.0)


def _cross(u, v):
    return np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                     u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                     u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)


def tet_quality(e1: np.ndarray, e2: np.ndarray, e3: np.ndarray):
    """Quality measures from edge vectors ``b - a``, ``c - a``, ``d - a`` (each (m, 3)).

    Returns
    -------
    min_dihedral, max_dihedral : ndarray, (m,) — degrees
    radius_ratio : ndarray, (m,)
    aspect_ratio : ndarray, (m,)
    """
    v6 = volume6(e1, e2, e3)
    # Outward area vectors (times 2) of the faces opposite a, b, c, d.
    n = np.stack([_cross(e2 - e1, e3 - e1), _cross(e3, e2), _cross(e1, e3), _cross(e2, e1)], axis=1)
    area2 = np.sqrt(np.einsum("mfi,mfi->mf", n, n))
    with np.errstate(divide="ignore", invalid="ignore"):
        u = n / area2[:, :, None]
        pairs = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
        cosd = np.stack([-np.einsum("mi,mi->m", u[:, i], u[:, j]) for i, j in pairs], axis=1)
        cosd = np.clip(np.nan_to_num(cosd, nan=1.0), -1.0, 1.0)
        min_dih = np.degrees(np.arccos(cosd.max(axis=1)))
        max_dih = np.degrees(np.arccos(cosd.min(axis=1)))
        lengths = np.sqrt(np.stack([np.einsum("mi,mi->m", e, e) for e in
                                    (e1, e2, e3, e2 - e1, e3 - e1, e3 - e2)], axis=1))
        # Opposite edge pairs: (ab, cd), (ac, bd), (ad, bc).
        p = lengths[:, 0] * lengths[:, 5]
        q = lengths[:, 1] * lengths[:, 4]
        r = lengths[:, 2] * lengths[:, 3]
        vol = v6 / 6.0
        circ = np.sqrt(np.maximum((p + q + r) * (p + q - r) * (p - q + r) * (-p + q + r), 0.0)) / (24.0 * vol)
        inr = 3.0 * vol / (0.5 * area2.sum(axis=1))
        rr = np.nan_to_num(3.0 * inr / circ, nan=0.0, posinf=0.0, neginf=0.0)
        ar = np.nan_to_num(lengths.max(axis=1) / (2.0 * np.sqrt(6.0) * inr), nan=np.inf)
    bad = v6 <= 0
    min_dih[bad], rr[bad], ar[bad] = 0.0, 0.0, np.inf
    return min_dih, max_dih, rr, ar


@dataclass
class QualityStats:
    """Distributions of the quality measures over a mesh (see :func:`mesh_quality`)."""

    n: int = 0
    dihedral_hist: np.ndarray = field(default_factory=lambda: np.zeros(int(180 / DIHEDRAL_BIN) + 1, np.int64))
    ratio_hist: np.ndarray = field(default_factory=lambda: np.zeros(int(1 / RATIO_BIN) + 1, np.int64))
    min_dihedral: float = np.inf
    max_dihedral: float = 0.0
    min_ratio: float = np.inf
    max_aspect: float = 0.0
    aspect_sum: float = 0.0
    worst: list = field(default_factory=list)  # (min_dihedral, tet id)

    def add(self, ids, min_dih, max_dih, rr, ar, keep: int):
        self.n += len(ids)
        self.dihedral_hist += np.bincount(np.minimum((min_dih / DIHEDRAL_BIN).astype(np.int64), len(self.dihedral_hist) - 1),
                                          minlength=len(self.dihedral_hist))
        self.ratio_hist += np.bincount(np.clip((rr / RATIO_BIN).astype(np.int64), 0, len(self.ratio_hist) - 1),
                                       minlength=len(self.ratio_hist))
        if len(ids):
            self.min_dihedral = min(self.min_dihedral, float(min_dih.min()))
            self.max_dihedral = max(self.max_dihedral, float(max_dih.max()))
            self.min_ratio = min(self.min_ratio, float(rr.min()))
            self.max_aspect = max(self.max_aspect, float(ar.max()))
            self.aspect_sum += float(np.sum(ar[np.isfinite(ar)]))
            k = min(keep, len(ids))
            sel = np.argpartition(min_dih, k - 1)[:k]
            self.worst = sorted(self.worst + list(zip(min_dih[sel].tolist(), ids[sel].tolist())))[:keep]

    def percentile(self, hist: np.ndarray, width: float, q: float) -> float:
        """Lower edge of the bin holding the ``q``-th percentile (exact to the bin width)."""
        if self.n == 0:
            return float("nan")
        c = np.cumsum(hist)
        return float(np.searchsorted(c, q / 100.0 * self.n, side="left") * width)

    def fraction_below(self, deg: float) -> float:
        return float(self.dihedral_hist[: int(round(deg / DIHEDRAL_BIN))].sum() / max(self.n, 1))


def mesh_quality(points: np.ndarray, tets: np.ndarray, keep: int = 10) -> QualityStats:
    """Quality distributions of all tets, computed in chunks."""
    stats = QualityStats()
    for lo in range(0, len(tets), CHUNK):
        t = tets[lo:lo + CHUNK]
        stats.add(np.arange(lo, lo + len(t)), *tet_quality(*tet_edges(points, t)), keep=keep)
    return stats


def quality_summary(stats: QualityStats, points: np.ndarray, tets: np.ndarray) -> dict:
    """JSON-ready summary: min / percentiles / median, fractions below thresholds, worst tets."""
    worst = []
    for ang, tid in stats.worst:
        c = points[tets[tid]].mean(axis=0)
        worst.append({"tet": int(tid), "min_dihedral_deg": round(ang, 4), "centroid": [round(float(v), 3) for v in c]})
    return {
        "min_dihedral_deg": stats.min_dihedral if stats.n else None,
        "max_dihedral_deg": stats.max_dihedral if stats.n else None,
        "min_dihedral_p1_deg": stats.percentile(stats.dihedral_hist, DIHEDRAL_BIN, 1),
        "min_dihedral_p5_deg": stats.percentile(stats.dihedral_hist, DIHEDRAL_BIN, 5),
        "min_dihedral_median_deg": stats.percentile(stats.dihedral_hist, DIHEDRAL_BIN, 50),
        "fraction_below_deg": {f"{t:g}": stats.fraction_below(t) for t in THRESHOLDS_DEG},
        "radius_ratio_min": stats.min_ratio if stats.n else None,
        "radius_ratio_p1": stats.percentile(stats.ratio_hist, RATIO_BIN, 1),
        "radius_ratio_median": stats.percentile(stats.ratio_hist, RATIO_BIN, 50),
        "aspect_ratio_max": stats.max_aspect if stats.n else None,
        "aspect_ratio_mean": stats.aspect_sum / max(stats.n, 1),
        "worst": worst,
        "histograms": {
            "min_dihedral_deg": _coarse(stats.dihedral_hist, DIHEDRAL_BIN, 1.0),
            "radius_ratio": _coarse(stats.ratio_hist, RATIO_BIN, 0.02),
        },
    }


def _coarse(hist: np.ndarray, width: float, step: float) -> dict:
    """Rebin a fine histogram to ``step`` for the report: {"edges": [...], "counts": [...]}."""
    f = int(round(step / width))
    n = -(-len(hist) // f)
    counts = np.zeros(n * f, np.int64)
    counts[: len(hist)] = hist
    counts = counts.reshape(n, f).sum(axis=1)
    last = int(np.flatnonzero(counts).max(initial=0)) + 1
    return {"edges": [round(i * step, 6) for i in range(last + 1)], "counts": counts[:last].tolist()}
