"""Parameters of an FE run: one frozen record, from TOML (``[fe]`` table or top level) and flags."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from terramesh.errors import InputError

#: Boundary conditions by tag name unless overridden: the block sits on a fixed base, its
#: sides slide vertically (zero normal displacement), its topography is free.
DEFAULT_BOUNDARY = {"bottom": "fixed", "west": "roller", "east": "roller", "south": "roller", "north": "roller", "top": "free"}
KINDS = ("fixed", "roller", "free", "confined")
MATERIAL_KEYS = ("density", "young", "poisson")
#: Keys of a boundary table: displacement components (m; ``un`` along the face normal of an
#: axis-aligned face), traction (Pa: ``traction`` a 3-vector, or components) and ``pressure``
#: (Pa, positive pushing into the block: traction -p n).
BOUNDARY_KEYS = ("ux", "uy", "uz", "un", "traction", "tx", "ty", "tz", "pressure")
REFERENCES = ("none", "lithostatic", "confined")
STRAIN_KEYS = ("exx", "eyy", "exy")
STRESS_KEYS = ("sxx", "syy", "sxy")


@dataclass(frozen=True)
class FeConfig:
    """Everything that determines an FE solution.

    degree : 1 (P1, default) or 2 (P2 tets)
    gravity : m/s², acting along -z
    density, young, poisson : defaults for every material (kg/m³, Pa, 1)
    materials : {name: {"density": .., "young": .., "poisson": ..}} per-material overrides
    boundary : {tag: kind or table} overrides of :data:`DEFAULT_BOUNDARY` (tags not named
        anywhere, e.g. internal fault faces, are free). Kinds: "fixed", "roller" (zero normal
        displacement), "free", "confined" (the laterally confined far-field state as
        tractions, :mod:`terramesh.fem.reference`; rigid motions then removed by minimal
        pins). A table sets components (:data:`BOUNDARY_KEYS`): ``{ux = 0.1}``,
        ``{un = 0}``, ``{traction = [0, 0, -1e6]}``, ``{pressure = 5e6}``, ``{uz = 0, tx = 1e6}``.
    reference : "none" | "lithostatic" | "confined"
        The state subtracted in the output's ``stress_minus_reference`` (gravity's part of the
        far field; layered densities integrated down the vertical).
    tectonic_strain : {exx, eyy, exy}, optional
        Uniform horizontal strain (shortening negative) applied as wall displacements
        ``u = E (x - centre)``: the normal component on every wall (and the tangential one
        when ``exy`` is not zero), the horizontal ones on a fixed bottom.
    tectonic_stress : {sxx, syy, sxy}, optional
        Uniform horizontal stress (Pa, tension positive) added to the far-field state on
        ``confined`` walls (Savage & Swolfs 1986).
    tol : relative residual of CG
    maxiter : CG iteration limit
    depths : depths below the surface at the block's centre where the summary reports σzz
        (m; default a quarter, half and three quarters of the block)
    """

    degree: int = 1
    gravity: float = 9.81
    density: float = 2700.0
    young: float = 50e9
    poisson: float = 0.25
    materials: dict = field(default_factory=dict)
    boundary: dict = field(default_factory=dict)
    tol: float = 1e-8
    maxiter: int = 2000
    depths: tuple | None = None
    reference: str = "none"
    tectonic_strain: dict | None = None
    tectonic_stress: dict | None = None

    def __post_init__(self):
        if self.degree not in (1, 2):
            raise InputError(f"expected degree 1 or 2, found {self.degree!r}")
        for name, v in [("default", {"density": self.density, "young": self.young, "poisson": self.poisson}), *self.materials.items()]:
            if not isinstance(v, dict) or set(v) - set(MATERIAL_KEYS):
                raise InputError(f"expected material '{name}' to set some of {list(MATERIAL_KEYS)}, found {v!r}")
            _check_material(name, v)
        for tag, kind in self.boundary.items():
            _check_boundary(tag, kind)
        if self.reference not in REFERENCES:
            raise InputError(f"expected reference to be one of {list(REFERENCES)}, found {self.reference!r}")
        _check_table("tectonic_strain", self.tectonic_strain, STRAIN_KEYS)
        _check_table("tectonic_stress", self.tectonic_stress, STRESS_KEYS)
        if not (self.gravity >= 0 and math.isfinite(self.gravity)):
            raise InputError(f"expected gravity >= 0 m/s², found {self.gravity}")
        if not (0 < self.tol < 1):
            raise InputError(f"expected a tolerance in (0, 1), found {self.tol}")
        if not (isinstance(self.maxiter, int) and self.maxiter > 0):
            raise InputError(f"expected a positive maxiter, found {self.maxiter!r}")

    def material(self, name: str) -> tuple[float, float, float]:
        """(density kg/m³, Young's modulus Pa, Poisson's ratio) of material ``name``."""
        m = self.materials.get(name, {})
        return (float(m.get("density", self.density)), float(m.get("young", self.young)), float(m.get("poisson", self.poisson)))

    def boundary_for(self, tags) -> dict:
        """The condition on each of ``tags`` (the mesh's tag names)."""
        tags = list(tags)
        unknown = sorted(set(self.boundary) - set(tags))
        if unknown:
            if not tags:
                raise InputError(
                    f"expected boundary conditions on the mesh's named tags, found conditions for {unknown} on a mesh whose faces "
                    "carry none (a file that keeps no tags?)"
                )
            raise InputError(f"expected boundary conditions on the mesh's tags {sorted(tags)}, found unknown {unknown}")
        return {t: self.boundary.get(t, DEFAULT_BOUNDARY.get(t, "free")) for t in tags}

    def uses_confined(self) -> bool:
        return any(k == "confined" for k in self.boundary.values())

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["depths"] = list(d["depths"]) if d["depths"] is not None else None
        return d


def _finite(what: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"expected a finite number for {what}, found {v!r}")
    return float(v)


def _check_table(what: str, value, keys) -> None:
    if value is None:
        return
    if not isinstance(value, dict) or not value or set(value) - set(keys):
        raise InputError(f"expected {what} to be a table of some of {list(keys)}, found {value!r}")
    for k, v in value.items():
        _finite(f"{what}.{k}", v)


def _check_boundary(tag: str, kind) -> None:
    """A boundary kind or table: known keys, finite numbers, no component given twice."""
    if isinstance(kind, str):
        if kind not in KINDS:
            raise InputError(f"expected boundary '{tag}' to be one of {list(KINDS)} or a table of {list(BOUNDARY_KEYS)}, found {kind!r}")
        return
    if not isinstance(kind, dict) or not kind or set(kind) - set(BOUNDARY_KEYS):
        raise InputError(f"expected boundary '{tag}' to be one of {list(KINDS)} or a table of {list(BOUNDARY_KEYS)}, found {kind!r}")
    for k, v in kind.items():
        if k == "traction":
            if not isinstance(v, (list, tuple)) or len(v) != 3:
                raise InputError(f"expected boundary '{tag}' traction as 3 numbers (Pa), found {v!r}")
            for c in v:
                _finite(f"boundary '{tag}' traction", c)
        else:
            _finite(f"boundary '{tag}' {k}", v)
    for c in "xyz":
        if f"u{c}" in kind and (f"t{c}" in kind or "traction" in kind):
            raise InputError(f"expected a displacement or a traction on component {c} of '{tag}', found both")
    if "pressure" in kind and ("traction" in kind or any(f"t{c}" in kind for c in "xyz")):
        raise InputError(f"expected a pressure or a traction on '{tag}', found both")
    if "un" in kind and "pressure" in kind:
        raise InputError(f"expected a normal displacement or a pressure on '{tag}', found both (un, pressure)")


def _check_material(name, v):
    rho, e, nu = v.get("density", 1.0), v.get("young", 1.0), v.get("poisson", 0.0)
    if not (isinstance(rho, (int, float)) and rho > 0):
        raise InputError(f"expected a positive density (kg/m³) for material '{name}', found {rho!r}")
    if not (isinstance(e, (int, float)) and e > 0):
        raise InputError(f"expected a positive Young's modulus (Pa) for material '{name}', found {e!r}")
    if not (isinstance(nu, (int, float)) and -1 < nu < 0.5):
        raise InputError(f"expected a Poisson's ratio in (-1, 0.5) for material '{name}', found {nu!r}")


FIELDS = {f.name for f in dataclasses.fields(FeConfig)}


def load_fe_config(path: str | Path | None, overrides: dict | None = None) -> FeConfig:
    """Merge a TOML file (its ``[fe]`` table, or its top level) and flags into a :class:`FeConfig`."""
    values: dict = {}
    if path is not None:
        from terramesh.config import read_toml

        path = Path(path)
        data = read_toml(path)
        if isinstance(data.get("fe"), dict):
            data = data["fe"]
        unknown = sorted(set(data) - FIELDS)
        if unknown:
            raise InputError(f"expected FE config keys among {sorted(FIELDS)}, found unknown {unknown} in '{path}'")
        values.update(data)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    if "depths" in values and values["depths"] is not None:
        values["depths"] = tuple(float(d) for d in values["depths"])
    try:
        return FeConfig(**values)
    except TypeError as exc:
        raise InputError(f"expected valid FE parameters, found {exc}") from None
