"""The geological model on the DEM's grid: layer bases after the geology rules.

The rules, in order (DESIGN.md), on the grid nodes (the surfaces are their piecewise-linear
interpolants on the lattice's triangles):

1. *Truncation by topography*: a base above the topography is lowered to it — the layers above
   it are absent there (an outcrop: the layer below reaches the surface).
2. *Upper horizons cut lower ones*: a base above the base of the layer over it is lowered to it
   (the layer between pinches out), with a warning naming the pair and the area; ``strict``
   refuses instead.
3. *Clipping at the bottom*: a base below the block bottom is raised to it; a base wholly at or
   under the bottom is dropped with a warning (its layer reaches the bottom, the layers under it
   are absent).
4. *Collapse below the minimum thickness*: where a layer is thinner than ``min_thickness`` (but
   not absent) its base is raised to its top (the last layer: its top lowered to the bottom), so
   it is absent there — the lattice then merges the coincident nodes (no flat tets).

A base above the topography everywhere, or at or above the base over it everywhere (a layer
absent from the whole block: most likely layers listed out of order), is refused.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from terramesh.config import MIN_THICKNESS
from terramesh.errors import InputError
from terramesh.input.horizons import LayerSpec, sample_base
from terramesh.records import readonly

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class GeologicalModel:
    """Layer bases on the grid nodes after the geology rules.

    Attributes
    ----------
    names : tuple of str
        The layers present in the block, top to bottom (material ``k + 1`` is ``names[k]``).
    bases : ndarray, (len(names), nx, ny) float64
        Base elevation of each layer (m); the last is the flat bottom. Non-increasing down the
        list and at most the topography at every node.
    sublayers : tuple of int or None
        Sub-layers per layer asked for (uniform lattice), None where not given.
    min_thickness : float
    dropped : tuple of str
        Layers of the input absent from the block (under its bottom).
    notes : tuple of str
        What the rules did, one line each (also logged).
    extended : ndarray, (len(names) - 1, nx, ny) float64, optional
        The horizons (bases above the last) after rules 1 and 2 only: where one dips under
        the block bottom it goes on below it, so a lattice that cuts surfaces exactly (the
        hybrid lattice's unstructured zone) clips it at the bottom itself. None: ``bases``.
    """

    names: tuple
    bases: np.ndarray
    sublayers: tuple
    min_thickness: float
    dropped: tuple = ()
    notes: tuple = field(default_factory=tuple)
    extended: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "bases", readonly(np.asarray(self.bases, dtype=np.float64)))
        ext = self.bases[:-1] if self.extended is None else np.asarray(self.extended, dtype=np.float64)
        object.__setattr__(self, "extended", readonly(ext))

    @property
    def n_layers(self) -> int:
        return len(self.names)

    @property
    def materials(self) -> dict[int, str]:
        return {k + 1: n for k, n in enumerate(self.names)}

    def bases_at(self, grid, xy: np.ndarray, z_top: np.ndarray) -> np.ndarray:
        """Base elevations (n_layers, k) at points ``xy`` (k, 2) with topography ``z_top`` (k,):
        bilinear between the grid nodes (which keeps the order of the bases), the rules 1 and 4
        applied again to the interpolated values, the last base the flat bottom."""
        from scipy.interpolate import RegularGridInterpolator

        out = np.empty((self.n_layers, len(xy)))
        for k in range(self.n_layers):
            f = RegularGridInterpolator((grid.x, grid.y), self.bases[k], method="linear", bounds_error=False, fill_value=None)
            out[k] = f(xy)
        out[-1] = self.bases[-1].min()
        return settle(out, z_top, self.min_thickness)


def settle(bases: np.ndarray, z_top: np.ndarray, min_thickness: float) -> np.ndarray:
    """Bases (n_layers, k) at points under ``z_top`` (k,) with rules 1, 2 and 4 applied to the
    point values (a copy): at most the topography, each at most the one above, thin parts
    collapsed. For bases interpolated off the grid, or sampled where the lattice needs them."""
    out = np.minimum.accumulate(np.minimum(np.asarray(bases, dtype=np.float64), z_top[None, :]), axis=0)
    _collapse(out, z_top, min_thickness)
    return out


def _area(grid, mask: np.ndarray) -> str:
    X, Y = np.meshgrid(grid.x, grid.y, indexing="ij")
    xs, ys = X[mask], Y[mask]
    return (
        f"{int(mask.sum())} of {mask.size} nodes ({100 * mask.mean():.1f} %) in x {xs.min():.0f}..{xs.max():.0f}, "
        f"y {ys.min():.0f}..{ys.max():.0f} m"
    )


def _collapse(bases: np.ndarray, z_top: np.ndarray, min_t: float) -> np.ndarray:
    """Rule 4 in place, top down; returns the per-layer count of collapsed nodes."""
    n = len(bases)
    counts = np.zeros(n, np.int64)
    top = z_top
    for k in range(n):
        t = top - bases[k]
        thin = (t > 0) & (t < min_t)
        if k < n - 1:
            bases[k] = np.where(thin, top, bases[k])
        elif thin.any():  # the last layer: its top comes down to the flat bottom
            bases[k - 1] = np.where(thin, bases[k], bases[k - 1]) if k else bases[k - 1]
        counts[k] = int(thin.sum())
        top = bases[k]
    return counts


def build_geology(
    specs: tuple[LayerSpec, ...], grid, z_bottom: float, *, strict: bool = False, min_thickness: float = MIN_THICKNESS
) -> GeologicalModel:
    """Read every layer base onto ``grid`` and apply the geology rules.

    Parameters
    ----------
    specs : tuple of LayerSpec
        Top to bottom (:func:`terramesh.input.horizons.parse_layers`).
    grid : Grid
        The DEM grid (topography ``grid.z``).
    z_bottom : float
        The flat block bottom (m).
    strict : bool
        Refuse crossing horizons instead of cutting the lower one.
    min_thickness : float
        Thinner parts of a layer collapse (m, >= 0).

    Raises
    ------
    InputError
        An unreadable or non-covering base, a base above the topography or at or above the
        base over it everywhere, crossing horizons with ``strict``, a negative thickness.
    """
    if not min_thickness >= 0:
        raise InputError(f"expected a minimum layer thickness of zero or more metres, found {min_thickness}")
    z_top = np.asarray(grid.z, dtype=np.float64)
    names = [s.name for s in specs]
    notes: list[str] = []
    raw = _raw_bases(specs, grid, z_top)
    bases = _truncate(raw, names, grid, z_top, notes)
    _cut_crossings(bases, names, grid, strict, notes)
    keep = _drop_under(bases, names, z_bottom, notes)
    B = np.array([np.maximum(b, z_bottom) for b in bases[: keep - 1]] + [np.full(z_top.shape, float(z_bottom))])
    for k in range(keep - 1):
        under = raw[k] < z_bottom
        if under.any():
            notes.append(f"base of '{names[k]}' under the bottom at {_area(grid, under)}: clipped to it")
    counts = _collapse(B, z_top, min_thickness)
    for k, c in enumerate(counts):
        if c:
            notes.append(f"layer '{names[k]}' thinner than {min_thickness:g} m at {c} nodes: collapsed there")
    for line in notes:
        log.info("geology: %s", line)
    return GeologicalModel(
        tuple(names[:keep]),
        B,
        tuple(s.layers for s in specs[:keep]),
        float(min_thickness),
        tuple(names[keep:]),
        tuple(notes),
        extended=np.array(bases[: keep - 1]).reshape(keep - 1, *z_top.shape),
    )


def _raw_bases(specs, grid, z_top: np.ndarray) -> list[np.ndarray]:
    """Each base above the last as elevations on the grid nodes (depths below the topography
    and thicknesses below the base above converted), before any rule."""
    raw = []
    above = z_top
    for s in specs[:-1]:
        v = sample_base(s.base, grid, s.name)
        if s.base.kind == "depth":
            b = z_top - v
        elif s.base.kind == "thickness":
            b = above - v
        else:
            b = np.broadcast_to(np.asarray(v, dtype=np.float64), z_top.shape).copy()
        raw.append(b)
        above = np.minimum(b, above)
    return raw


def _truncate(raw, names, grid, z_top, notes) -> list[np.ndarray]:
    """Rule 1: bases lowered to the topography (outcrops); a base above it everywhere is refused."""
    for name, r in zip(names, raw, strict=False):
        if np.all(r >= z_top):
            raise InputError(
                f"expected the base of layer '{name}' below the topography somewhere, found it at or above the topography "
                "at every node: the layers down to it would be absent"
            )
        out = r > z_top
        if out.any():
            notes.append(f"base of '{name}' above the topography at {_area(grid, out)}: the layers above it are absent there")
    return [np.minimum(r, z_top) for r in raw]


def _cut_crossings(bases, names, grid, strict: bool, notes) -> None:
    """Rule 2 in place: a base above the base over it is cut to it (or refused with ``strict``)."""
    for k in range(1, len(bases)):
        cross = bases[k] > bases[k - 1]
        if not cross.any():
            continue
        pair = f"the base of '{names[k]}' above the base of '{names[k - 1]}'"
        if np.all(bases[k] >= bases[k - 1]):  # (as rule 1 refuses a base above the topography everywhere)
            raise InputError(
                f"expected every layer present somewhere, found the base of '{names[k]}' at or above the base of "
                f"'{names[k - 1]}' at every node: layer '{names[k]}' would be absent from the whole block — list the "
                f"layers top to bottom (are '{names[k - 1]}' and '{names[k]}' the wrong way round?), or leave it out"
            )
        if strict:
            raise InputError(f"expected horizons that do not cross (strict), found {pair} at {_area(grid, cross)}")
        log.warning("%s at %s: cut to it (layer '%s' pinches out there)", pair, _area(grid, cross), names[k])
        notes.append(f"{pair} at {_area(grid, cross)}: cut")
        bases[k] = np.minimum(bases[k], bases[k - 1])


def _drop_under(bases, names, z_bottom: float, notes) -> int:
    """Rule 3: the number of layers kept — up to the first base wholly at or under the bottom."""
    for k, b in enumerate(bases):
        if np.all(b <= z_bottom):
            dropped = names[k + 1 :]
            log.warning(
                "the base of '%s' lies wholly under the block bottom (%.0f m): dropped; absent: %s", names[k], z_bottom, ", ".join(dropped)
            )
            notes.append(f"base of '{names[k]}' under the bottom: dropped with {dropped}")
            return k + 1
    return len(names)
