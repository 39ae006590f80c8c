"""Inverse problems on jaxmorph equilibria: parameterisations, targets and losses, gradient-based
fitting (optax), normalised sensitivities and path-following, resumable parameter sweeps on Dask.

Every gradient here flows through :func:`jaxmorph.solve.implicit.equilibrium` (implicit
differentiation, one adjoint solve per gradient).
"""

import jaxmorph  # noqa: F401  (float64)

from inverse.params import StretchParams, parse_param_spec
from inverse.sweep import parse_grid, read_results, run_sweep

__all__ = ["StretchParams", "parse_param_spec", "parse_grid", "read_results", "run_sweep"]
