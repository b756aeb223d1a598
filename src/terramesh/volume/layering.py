"""Layer interfaces of the column lattice: terrain-following near the top, flat at depth.

Interface ``k`` (0 = top, ``L`` = bottom) has a reference depth ``d_k`` below ``z_ref``, the
lowest topography, and a flattening weight ``s_k = min(d_k / flatten_depth, 1)``. Under a
surface node of elevation ``z_top`` it lies at::

    z_k = (1 - s_k) * z_top + s_k * z_ref - d_k

so ``z_0 = z_top`` (the DEM itself), interfaces with ``d_k >= flatten_depth`` are horizontal
planes ``z_ref - d_k``, and the last one is the flat bottom. Because ``z_top >= z_ref``
everywhere and both ``d_k`` and ``s_k`` increase with ``k``, every layer is thicker than
``d_{k+1} - d_k > 0`` under every node: the interfaces can never cross, whatever the relief,
which is what makes every tetrahedron positive by construction (see :mod:`terramesh.volume.uniform`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from terramesh.errors import InputError
from terramesh.records import readonly

log = logging.getLogger(__name__)

DEFAULT_DEPTH = 20_000.0
DEFAULT_LAYERS = 20
#: Most layers (or interfaces of a graded plan) a block may have: a sanity bound checked in
#: closed form before any layer is made.
MAX_LAYERS = 100_000


@dataclass(frozen=True, eq=False)
class Layering:
    """Reference depths of the interfaces and the flattening rule.

    Attributes
    ----------
    depths : ndarray, (L + 1,) float64
        Reference depths (m) below ``z_ref``, ``depths[0] == 0`` and strictly increasing.
    z_ref : float
        Lowest elevation of the top surface (m).
    z_bottom : float
        Elevation of the flat bottom, ``z_ref - depths[-1]`` (m).
    flatten_depth : float
        Reference depth (m) below which interfaces are horizontal.
    """

    depths: np.ndarray
    z_ref: float
    z_bottom: float
    flatten_depth: float

    def __post_init__(self):
        d = np.asarray(self.depths, dtype=np.float64)
        if d.ndim != 1 or len(d) < 2 or d[0] != 0.0 or np.any(np.diff(d) <= 0):
            raise InputError(f"expected layer depths starting at 0 and strictly increasing, found {d}")
        if not (self.flatten_depth > 0):
            raise InputError(f"expected a positive flattening depth, found {self.flatten_depth}")
        object.__setattr__(self, "depths", readonly(d))

    @property
    def n_layers(self) -> int:
        return len(self.depths) - 1

    def weights(self) -> np.ndarray:
        """Flattening weights ``s_k`` (L + 1,) in [0, 1]."""
        s = np.minimum(self.depths / self.flatten_depth, 1.0)
        s[-1] = 1.0
        return s

    def elevations(self, z_top: np.ndarray) -> np.ndarray:
        """Elevations of every interface under each surface node.

        Parameters
        ----------
        z_top : ndarray, (n,)
            Top-surface elevations (m); none may lie below ``z_ref``.

        Returns
        -------
        ndarray, (n, L + 1) float64
            ``out[c, k]`` is interface ``k`` under node ``c``; ``out[:, 0] == z_top`` exactly,
            ``out[:, -1] == z_bottom`` exactly.
        """
        z_top = np.asarray(z_top, dtype=np.float64)
        s = self.weights()
        out = z_top[:, None] * (1.0 - s)[None, :] + (s * self.z_ref - self.depths)[None, :]
        out[:, 0] = z_top
        out[:, -1] = self.z_bottom
        return out


def _geometric(first: float, n: int, total: float) -> float:
    """Growth ratio R with first * (R^n - 1) / (R - 1) == total (R >= 1)."""
    if first * n >= total * (1 - 1e-12):
        return 1.0
    f = lambda r: first * (r**n - 1.0) / (r - 1.0) - total  # noqa: E731
    hi = 2.0
    while f(hi) < 0:
        hi *= 2.0
    # Bisection of the increasing f to adjacent doubles (~60 halvings): exact to an ulp like
    # scipy's brentq at xtol = rtol = 1e-15, without importing scipy.optimize (0.35 s of every
    # run's start).
    lo = 1.0 + 1e-12
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            break
        if f(mid) < 0:
            lo = mid
        else:
            hi = mid
    return lo if abs(f(lo)) <= abs(f(hi)) else hi


def make_layering(
    z_top: np.ndarray,
    *,
    bottom: float | None = None,
    depth: float | None = None,
    layers: int | None = None,
    first_layer: float | None = None,
    growth: float | None = None,
    layer_depths=None,
    flatten_depth: float | None = None,
    spacing: float | None = None,
) -> Layering:
    """Choose the interfaces from the user's intent.

    Parameters
    ----------
    z_top : ndarray
        Top-surface elevations (m).
    bottom : float, optional
        Absolute elevation of the flat bottom (m), below the lowest topography.
    depth : float, optional
        Depth of the bottom below the lowest topography (m). Give ``bottom`` or ``depth``;
        neither means ``depth = 20000``.
    layers : int, optional
        Number of layers (default 20 unless ``layer_depths`` or ``first_layer`` + ``growth``).
    first_layer : float, optional
        Thickness of the top layer (m); default the horizontal ``spacing`` so the first layer
        of tets is about isotropic.
    growth : float, optional
        Ratio of successive layer thicknesses (>= 1). Any two of ``layers``,
        ``first_layer``, ``growth`` fix the third; all three must agree.
    layer_depths : sequence of float, optional
        Explicit interface depths (m) below the lowest topography, strictly increasing,
        excluding 0 and the bottom. Excludes the three options above.
    flatten_depth : float, optional
        Depth (m) below which interfaces are horizontal; default half the block depth.
    spacing : float, optional
        Horizontal node spacing (m), the default first-layer thickness.
    """
    z_top = np.asarray(z_top, dtype=np.float64)
    z_ref = float(z_top.min())
    z_max = float(z_top.max())
    total = _block_depth(z_ref, bottom, depth)
    if layer_depths is not None:
        if any(v is not None for v in (layers, first_layer, growth)):
            raise InputError("expected either layer_depths or layers/first_layer/growth, found both")
        depths = _explicit_depths(layer_depths, total)
    else:
        depths = _geometric_depths(total, layers, first_layer, growth, spacing)
    fd = total / 2 if flatten_depth is None else float(flatten_depth)
    if not (fd > 0):
        raise InputError(f"expected a positive flatten_depth, found {flatten_depth}")
    lay = Layering(depths, z_ref, float(bottom) if bottom is not None else z_ref - total, fd)
    log.info("layering: %d layers, first %.1f m, bottom at %.1f m (relief %.1f m)", lay.n_layers, depths[1], lay.z_bottom, z_max - z_ref)
    return lay


def _block_depth(z_ref: float, bottom: float | None, depth: float | None) -> float:
    """The block's depth below the lowest topography ``z_ref`` from ``bottom`` or ``depth`` (m)."""
    if bottom is not None and depth is not None:
        raise InputError(f"expected --bottom or --depth, found both (bottom {bottom}, depth {depth})")
    if bottom is not None:
        bottom = float(bottom)
        if not math.isfinite(bottom) or bottom >= z_ref:
            raise InputError(
                f"expected --bottom below the lowest topography ({z_ref:.1f} m), found {bottom:g} m; "
                "the bottom must lie under the whole surface"
            )
        return z_ref - bottom
    total = DEFAULT_DEPTH if depth is None else float(depth)
    if not (math.isfinite(total) and total > 0):
        raise InputError(f"expected --depth as a positive number of metres, found {depth}")
    return total


def _explicit_depths(layer_depths, total: float) -> np.ndarray:
    """0, the user's interface depths (checked strictly inside the block), ``total``."""
    inner = np.asarray(layer_depths, dtype=np.float64).ravel()
    if np.any(~np.isfinite(inner)) or np.any(inner <= 0) or np.any(inner >= total) or np.any(np.diff(inner) <= 0):
        raise InputError(f"expected layer_depths strictly increasing inside (0, {total:g}) m, found {inner.tolist()}")
    _check_count(len(inner) + 1)
    return np.concatenate([[0.0], inner, [total]])


def _check_count(n: int) -> None:
    """Refuse more than :data:`MAX_LAYERS` layers before they are made (a sanity bound: the
    lattice's memory is checked later, from the surface)."""
    if n > MAX_LAYERS:
        raise InputError(f"expected at most {MAX_LAYERS:,} layers, found {n:,}; use fewer --layers or a thicker --first-layer")


def _geometric_depths(total: float, layers, first_layer, growth, spacing) -> np.ndarray:
    """Interface depths growing geometrically from ``first_layer`` by ``growth`` to ``total``:
    any two of layers / first_layer / growth fix the third (defaults: 20 layers, the first of
    the horizontal spacing)."""
    for name, v in (("layers", layers), ("first_layer", first_layer), ("growth", growth)):
        if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
            raise InputError(f"expected a positive --{name.replace('_', '-')}, found {v}")
    if layers is not None and int(layers) != float(layers):
        raise InputError(f"expected an integer --layers, found {layers}")
    if growth is not None and growth < 1:
        raise InputError(f"expected --growth >= 1 (layers thicken with depth), found {growth}")
    n, m, r = (int(layers) if layers is not None else None), first_layer, growth
    if n is not None:
        _check_count(n)
    if n is not None and m is not None and r is not None:
        implied = m * (n if r == 1 else (r**n - 1) / (r - 1))
        if abs(implied - total) > 1e-6 * total:
            raise InputError(
                f"expected at most two of --layers, --first-layer, --growth (they fix the third), found "
                f"all three, giving {implied:.1f} m instead of the block depth {total:.1f} m"
            )
    elif m is not None and r is not None:
        n = max(1, math.ceil(math.log(1 + total * (r - 1) / m) / math.log(r)) if r > 1 else math.ceil(total / m))
        m = total / (n if r == 1 else (r**n - 1) / (r - 1))
        log.info("layers: %d layers; first layer rescaled to %.2f m to reach the bottom", n, m)
    elif n is not None and r is not None:
        m = total / (n if r == 1 else (r**n - 1) / (r - 1))
    else:
        n, m, r = _default_growth(total, n, m, spacing)
    _check_count(n)
    k = np.arange(n + 1, dtype=np.float64)
    depths = m * k if r == 1.0 else m * (np.power(r, k) - 1.0) / (r - 1.0)
    depths[-1] = total
    return depths


def _default_growth(total: float, n: int | None, m: float | None, spacing: float | None):
    """(layers, first layer, growth) when the growth is not given: the geometric ratio that
    reaches ``total`` with ``n`` layers (default 20) from ``m`` (default the spacing)."""
    n = DEFAULT_LAYERS if n is None else n
    user_first = m is not None
    m = float(m if user_first else (spacing if spacing else total / n))
    if user_first and m * n > total * (1 + 1e-12):
        raise InputError(f"expected --first-layer x --layers within the block depth {total:.1f} m, found {m:g} m x {n} = {m * n:.1f} m")
    r = _geometric(m, n, total)
    if r == 1.0:
        m = total / n
        if not user_first and spacing:
            log.info("layers: %d uniform layers of %.1f m (%d spacing-sized layers would not reach the bottom)", n, m, n)
    return n, m, r
