"""Finite elements on terramesh meshes: gravity (topographic) loading, verified.

:func:`solve` assembles static linear elasticity with scikit-fem (:mod:`.assemble`), solves it
with CG preconditioned by pyamg and recovers stresses (:mod:`.recovery`); :mod:`.analytic`
holds the exact solutions the tests compare with; :mod:`.calculix` writes a runnable CalculiX
deck and reads its results; :mod:`.output` writes the result fields.
"""

from terramesh.fem.assemble import lame
from terramesh.fem.config import DEFAULT_BOUNDARY, FeConfig, load_fe_config
from terramesh.fem.recovery import probe_stress, recovered_stress
from terramesh.fem.result import FeResult
from terramesh.fem.solve import solve

__all__ = ["DEFAULT_BOUNDARY", "FeConfig", "FeResult", "lame", "load_fe_config", "probe_stress", "recovered_stress", "solve"]
