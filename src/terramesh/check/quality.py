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

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from terramesh import compiled as C
from terramesh.check._quality_kernel import block_summary, tet_measures  # (tet_measures: public here too)

DIHEDRAL_BIN = 0.01  # degrees
RATIO_BIN = 0.0005
THRESHOLDS_DEG = (5.0, 10.0, 15.0, 20.0)


def tet_quality(e1: np.ndarray, e2: np.ndarray, e3: np.ndarray, dtype=np.float32):
    """Quality measures from edge vectors ``b - a``, ``c - a``, ``d - a`` (each (m, 3)).

    Computed in ``dtype`` (float32 by default: the edges are already differenced, so single
    precision gives angles to ~1e-4°, and it halves the memory traffic of this hot loop).
    Component-wise arithmetic on 1-D arrays is used instead of stacked (m, k, 3) arrays:
    in chunks of ~16k tets every temporary stays in cache.

    Returns
    -------
    min_dihedral, max_dihedral : ndarray, (m,) — degrees (0 for non-positive tets)
    radius_ratio : ndarray, (m,) — 0 for non-positive tets
    aspect_ratio : ndarray, (m,) — inf for non-positive tets
    """
    if dtype == np.float32:
        # Every measure is scale-free: each tet's edges are divided by its longest edge from a
        # (in float64) so that squares of squares cannot overflow single precision whatever
        # the coordinates (a 1e9 m spike overflowed, and the angles came out 0).
        scale = np.sqrt(np.maximum(np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)), np.einsum("ij,ij->i", e3, e3)))
        scale = np.where(scale > 0, scale, 1.0)[:, None]
        e1, e2, e3 = e1 / scale, e2 / scale, e3 / scale
    x1, y1, z1 = e1.astype(dtype, copy=False).T
    x2, y2, z2 = e2.astype(dtype, copy=False).T
    x3, y3, z3 = e3.astype(dtype, copy=False).T
    x21, y21, z21 = x2 - x1, y2 - y1, z2 - z1
    x31, y31, z31 = x3 - x1, y3 - y1, z3 - z1
    x32, y32, z32 = x3 - x2, y3 - y2, z3 - z2

    def cross(ax, ay, az, bx, by, bz):
        return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx

    # Outward area vectors (times 2) of the faces opposite a, b, c, d.
    n = (cross(x21, y21, z21, x31, y31, z31), cross(x3, y3, z3, x2, y2, z2), cross(x1, y1, z1, x3, y3, z3), cross(x2, y2, z2, x1, y1, z1))
    area2 = [np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) for v in n]
    v6 = x1 * (y2 * z3 - z2 * y3) + y1 * (z2 * x3 - x2 * z3) + z1 * (x2 * y3 - y2 * x3)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = [1.0 / a for a in area2]
        cmax = cmin = None
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            c = -(n[i][0] * n[j][0] + n[i][1] * n[j][1] + n[i][2] * n[j][2]) * inv[i] * inv[j]
            cmax = c if cmax is None else np.maximum(cmax, c)
            cmin = c if cmin is None else np.minimum(cmin, c)
        min_dih = np.degrees(np.arccos(np.clip(cmax, -1.0, 1.0)))
        max_dih = np.degrees(np.arccos(np.clip(cmin, -1.0, 1.0)))
        if dtype == np.float64:  # (the few refined tets) atan2 of |n_i x n_j| and -n_i . n_j:
            # exact to round-off however small the angle, where arccos of a cosine within
            # 1e-16 of 1 is not
            angles = [np.arctan2(np.linalg.norm(np.cross(np.stack(n[i], -1), np.stack(n[j], -1)), axis=-1),
                                 -(n[i][0] * n[j][0] + n[i][1] * n[j][1] + n[i][2] * n[j][2]))
                      for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))]  # fmt: skip
            min_dih, max_dih = np.degrees(np.minimum.reduce(angles)), np.degrees(np.maximum.reduce(angles))
        sq = (
            x1 * x1 + y1 * y1 + z1 * z1,
            x2 * x2 + y2 * y2 + z2 * z2,
            x3 * x3 + y3 * y3 + z3 * z3,
            x21 * x21 + y21 * y21 + z21 * z21,
            x31 * x31 + y31 * y31 + z31 * z31,
            x32 * x32 + y32 * y32 + z32 * z32,
        )
        # Opposite edge pairs: (ab, cd), (ac, bd), (ad, bc); R = sqrt(...) / (24 V).
        p, q, r = np.sqrt(sq[0] * sq[5]), np.sqrt(sq[1] * sq[4]), np.sqrt(sq[2] * sq[3])
        circ = np.sqrt(np.maximum((p + q + r) * (p + q - r) * (p - q + r) * (-p + q + r), 0.0)) / (4.0 * v6)
        inr = 0.5 * v6 / (0.5 * (area2[0] + area2[1] + area2[2] + area2[3]))  # 3 V / S
        rr = 3.0 * inr / circ
        lmax = np.sqrt(np.maximum(np.maximum(np.maximum(sq[0], sq[1]), np.maximum(sq[2], sq[3])), np.maximum(sq[4], sq[5])))
        ar = lmax / (2.0 * np.sqrt(6.0) * inr)
    bad = ~(v6 > 0)
    if bad.any():
        min_dih[bad], rr[bad], ar[bad] = 0.0, 0.0, np.inf
    # Below ~0.5° single precision cannot resolve arccos near 1 (1e-7 of cos is 0.03°), nor
    # the sign of a tiny volume: those few tets (and any it calls non-positive) again in double.
    fine = np.flatnonzero(min_dih < 0.5) if dtype == np.float32 else np.zeros(0, np.int64)
    if len(fine):
        d = tet_quality(e1[fine], e2[fine], e3[fine], dtype=np.float64)
        min_dih, max_dih, rr, ar = (a.astype(np.float64) for a in (min_dih, max_dih, rr, ar))
        min_dih[fine], max_dih[fine], rr[fine], ar[fine] = d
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
    volume_parts: list = field(default_factory=list)  # float64 block sums of signed volumes (m³)
    volume_min: float = np.inf
    n_nonpositive: int = 0
    # Per material id (with ``materials``): dihedral histograms (n_ids, bins), volume sums
    # (n_ids,) m³, and the worst tet (n_ids,) with its min dihedral.
    mat_hist: np.ndarray | None = None
    mat_volume: np.ndarray | None = None
    mat_worst: np.ndarray | None = None
    mat_worst_tet: np.ndarray | None = None

    @property
    def volume(self) -> float:
        """Sum of signed volumes (m³), block sums added exactly (math.fsum)."""
        return math.fsum(self.volume_parts)

    def merge(self, other: "QualityStats", keep: int) -> "QualityStats":
        """Combine the statistics of two disjoint sets of tets."""
        out = QualityStats(
            self.n + other.n,
            self.dihedral_hist + other.dihedral_hist,
            self.ratio_hist + other.ratio_hist,
            min(self.min_dihedral, other.min_dihedral),
            max(self.max_dihedral, other.max_dihedral),
            min(self.min_ratio, other.min_ratio),
            max(self.max_aspect, other.max_aspect),
            self.aspect_sum + other.aspect_sum,
            sorted(self.worst + other.worst)[:keep],
            self.volume_parts + other.volume_parts,
            min(self.volume_min, other.volume_min),
            self.n_nonpositive + other.n_nonpositive,
        )
        if self.mat_hist is not None:
            take = other.mat_worst < self.mat_worst
            out.mat_hist = self.mat_hist + other.mat_hist
            out.mat_volume = self.mat_volume + other.mat_volume
            out.mat_worst = np.where(take, other.mat_worst, self.mat_worst)
            out.mat_worst_tet = np.where(take, other.mat_worst_tet, self.mat_worst_tet)
        return out

    def add_materials(self, first: int, mats: np.ndarray, min_dih: np.ndarray, vol: np.ndarray, n_ids: int):
        """Accumulate the per-material statistics of a block of tets."""
        nb = len(self.dihedral_hist)
        if self.mat_hist is None:
            self.mat_hist = np.zeros((n_ids, nb), np.int64)
            self.mat_volume = np.zeros(n_ids)
            self.mat_worst = np.full(n_ids, np.inf)
            self.mat_worst_tet = np.full(n_ids, -1, np.int64)
        b = np.minimum((min_dih * (1 / DIHEDRAL_BIN)).astype(np.int64), nb - 1)
        self.mat_hist += np.bincount(mats * nb + b, minlength=n_ids * nb).reshape(n_ids, nb)
        self.mat_volume += np.bincount(mats, weights=vol, minlength=n_ids)
        for m in np.unique(mats).tolist():  # a loop over the few materials of the block
            sel = np.flatnonzero(mats == m)
            w = sel[int(np.argmin(min_dih[sel]))]
            if min_dih[w] < self.mat_worst[m]:
                self.mat_worst[m] = min_dih[w]
                self.mat_worst_tet[m] = first + w

    def add(self, first: int, min_dih, max_dih, rr, ar, keep: int, parallel: bool = True, below: float = math.inf):
        """Accumulate a block of tets ``first .. first + len(min_dih) - 1``: the histograms and
        extremes in one compiled pass (:func:`._quality_kernel.block_summary`, on every core
        unless ``parallel`` is off), the ``keep`` worst tets by (min dihedral, id) — ties to the
        lower id, so the list is canonical. ``below``: the last of a full worst list of tets
        before these (of lower ids), if the caller has one: no tet at or above it can be among
        the worst, so it is not looked at."""
        n = len(min_dih)
        self.n += n
        if not n:
            return
        chunk = 1 << 16  # (16 chunks a block of 1 M: few histogram rows to clear and add)
        parts = -(-n // chunk)
        hist_d = np.zeros((parts, len(self.dihedral_hist)), np.int64)
        hist_r = np.zeros((parts, len(self.ratio_hist)), np.int64)
        red = np.empty((parts, 5))
        block_summary(min_dih, max_dih, rr, ar, 1 / DIHEDRAL_BIN, 1 / RATIO_BIN, chunk, hist_d, hist_r, red, parallel=parallel)
        self.dihedral_hist += hist_d.sum(axis=0)
        self.ratio_hist += hist_r.sum(axis=0)
        self.min_dihedral = min(self.min_dihedral, float(red[:, 0].min()))
        self.max_dihedral = max(self.max_dihedral, float(red[:, 1].max()))
        self.min_ratio = min(self.min_ratio, float(red[:, 2].min()))
        self.max_aspect = max(self.max_aspect, float(red[:, 3].max()))
        self.aspect_sum += math.fsum(red[:, 4].tolist())
        # The worst: once the list is full only tets strictly below its last can enter (a tie
        # would come after it: blocks arrive in id order), found in one pass.
        bound = min(self.worst[-1][0] if len(self.worst) >= keep else math.inf, below)
        cand = np.flatnonzero(min_dih < bound) if bound < math.inf else np.arange(n)
        if len(cand) > keep:
            vals = min_dih[cand]
            kth = np.partition(vals, keep - 1)[keep - 1]
            below, at = cand[vals < kth], cand[vals == kth]
            cand = np.concatenate([below, at[: keep - len(below)]])
        if len(cand):
            self.worst = sorted(self.worst + list(zip(min_dih[cand].tolist(), (cand + first).tolist(), strict=True)))[:keep]

    def percentile(self, hist: np.ndarray, width: float, q: float) -> float:
        """Lower edge of the bin holding the ``q``-th percentile (exact to the bin width)."""
        if self.n == 0:
            return float("nan")
        c = np.cumsum(hist)
        return float(np.searchsorted(c, q / 100.0 * self.n, side="left") * width)

    def fraction_below(self, deg: float) -> float:
        return float(self.dihedral_hist[: int(round(deg / DIHEDRAL_BIN))].sum() / max(self.n, 1))


#: Tets per block of :func:`mesh_quality` (the kernel's outputs: 40 B a tet).
KBLOCK = 1 << 18


def mesh_quality(
    points: np.ndarray, tets: np.ndarray, keep: int = 10, workers: int = 2, materials: np.ndarray | None = None
) -> QualityStats:
    """Signed volumes (float64) and quality distributions of all tets, in one pass.

    Each block of :data:`KBLOCK` tets is measured by a compiled loop (:mod:`._quality_kernel`,
    the same measures as :func:`tet_quality` in double precision; ~4x faster than the threaded
    NumPy blocks it replaces) and summarised into its own :class:`QualityStats`, whole blocks
    on every core at once (:mod:`terramesh.compiled`'s threads), and the blocks' statistics
    merged in block order as they come: the same numbers, to the last bit, as one block after
    another. With ``materials`` (m,) the same pass also gathers per-material histograms,
    volumes and worst tets. ``workers`` is kept for the callers.

    (Whole blocks a thread, not each block cut among the threads: then each block's sums,
    extremes and worst tets ran on one core while the other waited — 0.33 s of wall for 0.56 s
    of CPU at 31 M tets, where one thread took 0.41 s.)
    """
    n_ids = int(materials.max()) + 1 if materials is not None and len(materials) else 0
    P = np.ascontiguousarray(points, dtype=np.float64)
    T = C.ids(tets)  # (C-contiguous int32 or int64: what the kernels read)
    lock = threading.Lock()
    # (output buffers free for a thread; blocks done, waiting for those before them; the fold
    # so far and the next block it takes)
    spare, done, fold = [], {}, [QualityStats(), 0]

    def blocks(b0: int, b1: int) -> None:
        with lock:
            out = spare.pop() if spare else None
        if out is None:
            out = [np.empty(min(KBLOCK, len(T))) for _ in range(5)]
        try:
            for b in range(b0, b1):
                lo, hi = b * KBLOCK, min((b + 1) * KBLOCK, len(T))
                v, mn, mx, rr, ar = (o[: hi - lo] for o in out)
                tet_measures(P, T, lo, hi, v, mn, mx, rr, ar, parallel=False)
                s = QualityStats(volume_parts=[float(v.sum())], volume_min=float(v.min()), n_nonpositive=int(np.count_nonzero(v <= 0)))
                with lock:  # (the worst list merged so far bounds this block's: see add)
                    w = fold[0].worst
                    below = w[-1][0] if len(w) >= keep else math.inf
                s.add(lo, mn, mx, rr, ar, keep=keep, parallel=False, below=below)
                if n_ids:
                    s.add_materials(lo, materials[lo:hi].astype(np.int64), mn, v, n_ids)
                with lock:
                    done[b] = s
                    while fold[1] in done:  # (in block order: the float sums as one block after another)
                        s = done.pop(fold[1])
                        fold[0] = s if fold[1] == 0 else fold[0].merge(s, keep)
                        fold[1] += 1
        finally:
            with lock:
                spare.append(out)

    n_blocks = -(-len(T) // KBLOCK)
    C.parallel(blocks, n_blocks, pieces=n_blocks)
    return fold[0]


def quality_per_material(stats: QualityStats, points: np.ndarray, tets: np.ndarray, names: dict) -> dict:
    """Per material name: tets, min dihedral and its 1st percentile (°, to a bin), the worst
    tet, its centroid and elevation, and the material's volume (m³)."""
    out = {}
    for m, name in sorted(names.items()):
        if stats.mat_hist is None or m >= len(stats.mat_hist) or not stats.mat_hist[m].sum():
            continue
        h = stats.mat_hist[m]
        w = int(stats.mat_worst_tet[m])
        c = points[tets[w]].mean(axis=0)
        p1 = float(np.searchsorted(np.cumsum(h), 0.01 * h.sum(), side="left") * DIHEDRAL_BIN)
        out[name] = {
            "tets": int(h.sum()),
            "min_dihedral_deg": float(stats.mat_worst[m]),
            "min_dihedral_p1_deg": p1,
            "worst_tet": w,
            "worst_centroid": c.tolist(),
            "worst_z_m": float(c[2]),
            "volume_m3": float(stats.mat_volume[m]),
        }
    return out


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


def sliver_place(mesh, quality: dict) -> dict | None:
    """Where the worst tet of ``quality`` (:func:`quality_summary`) is and what to do about it.

    Returns None without a worst tet; else ``tet``, ``min_dihedral_deg``, ``centroid`` (m, the
    mesh CRS), ``lonlat`` (or None without a CRS), ``faults`` — ``[name, distance m]`` of the
    faults within twice the tet's longest edge, nearest first — and ``advice``, one line.
    """
    if not quality.get("worst"):
        return None
    w = quality["worst"][0]
    c = np.asarray(w["centroid"], float)
    q = mesh.points[mesh.tets[int(w["tet"])]]
    reach = 2.0 * float(max(np.linalg.norm(q[i] - q[j]) for i in range(4) for j in range(i + 1, 4)))
    near, faces = [], {}
    for f in mesh.faults:
        tid = mesh.tag_ids.get(f.tag)
        if tid is not None and np.any(mesh.face_tags == tid):
            faces[f.name] = mesh.boundary_faces[mesh.face_tags == tid]
            d = _distance_to_faces(mesh.points, faces[f.name], c)
            if d <= reach:
                near.append([f.name, round(d, 1)])
    near.sort(key=lambda x: x[1])
    gap = None
    if len(near) >= 2:  # how close the two nearest faults come there: from the nodes of one near c to the other
        nodes = np.unique(faces[near[0][0]])
        nodes = nodes[np.argsort(np.linalg.norm(mesh.points[nodes] - c, axis=1))[:32]]
        gap = min(_distance_to_faces(mesh.points, faces[near[1][0]], mesh.points[v]) for v in nodes)
    lonlat = None
    if mesh.crs is not None:
        from terramesh.input.crs import transformer

        lon, lat = transformer(mesh.crs, "EPSG:4326").transform(c[0], c[1])
        lonlat = [round(float(lon), 5), round(float(lat), 5)]
    dips = {f.name: f.dip for f in mesh.faults}
    if len(near) >= 2:
        a, b = near[0][0], near[1][0]
        other = "or one trace for both" if dips.get(a) == dips.get(b) == 90.0 else "other --dip values for them, or --vertical-faults"
        advice = f"faults '{a}' and '{b}' come within {gap:.0f} m of each other there: a --fault-size under that, {other}"
    elif near:
        advice = f"next to fault '{near[0][0]}': a smaller --fault-size, or another --dip {near[0][0]}=DEG"
    elif (thin := _thin_layer(mesh, q, int(w["tet"]))) is not None:
        name, dz, dx = thin
        advice = (
            f"a flat tet of layer '{name}', {dz:.0f} m tall over {dx:.0f} m (a thin or pinching layer): "
            f"--min-thickness M collapses layers where thinner than M, or a finer --spacing"
        )
    else:
        steep = _top_slope(mesh, c)
        ground = f"the ground there is {steep:.0f}° steep: " if steep is not None and steep > 45.0 else ""
        advice = f"{ground}a finer or smoother surface there (--spacing, --surface-layers, --slope-size with faults, a smoothed DEM)"
    return {
        "tet": int(w["tet"]),
        "min_dihedral_deg": float(w["min_dihedral_deg"]),
        "centroid": c.tolist(),
        "lonlat": lonlat,
        "faults": near,
        "advice": advice,
    }


def _thin_layer(mesh, q: np.ndarray, tet: int) -> tuple | None:
    """``(layer name, height m, plan extent m)`` when the tet of corners ``q`` (4, 3) is a flat
    one (at most a tenth as tall as it is wide) of a mesh of several materials — a thin or
    pinching layer's — else None."""
    if not len(mesh.materials) or mesh.materials.min() == mesh.materials.max():
        return None
    dz = float(np.ptp(q[:, 2]))
    dx = float(max(np.hypot(*(q[i, :2] - q[j, :2])) for i in range(4) for j in range(i + 1, 4)))
    if not dz <= 0.1 * dx:
        return None
    return mesh.material_names.get(int(mesh.materials[tet]), str(int(mesh.materials[tet]))), dz, dx


def _top_slope(mesh, c: np.ndarray) -> float | None:
    """Slope (degrees) of the top face nearest to ``c`` in plan, None without top faces."""
    tid = mesh.tag_ids.get("top")
    top = mesh.boundary_faces[mesh.face_tags == tid] if tid is not None else mesh.boundary_faces[:0]
    if not len(top):
        return None
    # The plan centroids' squared distances, a column at a time (the (k, 3, 3) corners of
    # every top face were 70 MB and 0.09 s at 513²).
    d2 = np.zeros(len(top))
    for axis in (0, 1):
        u = mesh.points[:, axis][top].sum(axis=1)
        u /= 3.0
        u -= c[axis]
        d2 += u * u
    q = mesh.points[top[int(np.argmin(d2))]]
    n = np.cross(q[1] - q[0], q[2] - q[0])
    return float(np.degrees(np.arccos(abs(n[2]) / max(np.linalg.norm(n), 1e-300))))


def _distance_to_faces(points: np.ndarray, faces: np.ndarray, c: np.ndarray, k: int = 16) -> float:
    """Distance (m) from ``c`` (3,) to the triangles ``faces``: to the planes of the ``k``
    faces with the nearest centroids where ``c`` projects inside them, else to their
    vertices (exact for the faces that matter, not a scan of them all)."""
    q = points[faces]
    near = np.argsort(np.linalg.norm(q.mean(axis=1) - c, axis=1))[:k]
    a, b, d = q[near, 0], q[near, 1], q[near, 2]
    n = np.cross(b - a, d - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    h = np.einsum("ij,ij->i", c - a, n)
    p = c - h[:, None] * n  # projections on the planes
    inside = np.ones(len(near), bool)
    for u, v in ((a, b), (b, d), (d, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, p - u), n) >= 0
    best = float(np.min(np.linalg.norm(q[near] - c, axis=2)))
    return min(best, float(np.min(np.abs(h[inside])))) if inside.any() else best


def place_text(place: dict) -> str:
    """``place`` (:func:`sliver_place`) as one line."""
    c = place["centroid"]
    where = f"({c[0]:.0f}, {c[1]:.0f}, {c[2]:.0f}) m"
    if place["lonlat"]:
        where += f" (lon {place['lonlat'][0]:.4f}, lat {place['lonlat'][1]:.4f})"
    return f"worst {place['min_dihedral_deg']:.2f}° at {where}; {place['advice']}"
