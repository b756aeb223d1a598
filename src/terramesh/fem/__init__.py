"""Finite elements on terramesh meshes: gravity (topographic) loading, verified.

:func:`solve` assembles static linear elasticity with scikit-fem and solves it with CG
preconditioned by pyamg; :mod:`.analytic` holds the exact solutions the tests compare with;
:mod:`.calculix` writes a runnable CalculiX deck and reads its results.
"""

from terramesh.fem.config import DEFAULT_BOUNDARY, FeConfig, load_fe_config
from terramesh.fem.solve import FeResult, lame, probe_stress, recovered_stress, solve

__all__ = ["DEFAULT_BOUNDARY", "FeConfig", "FeResult", "lame", "load_fe_config", "probe_stress", "recovered_stress",
           "solve"]
