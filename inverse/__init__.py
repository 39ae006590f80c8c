"""Inverse problems on jaxmorph equilibria: parameterisations, targets and losses, gradient-based
fitting (optax), normalised sensitivities and path-following, resumable parameter sweeps on Dask.

Every gradient here flows through :func:`jaxmorph.solve.implicit.equilibrium` (implicit
differentiation, one adjoint solve per gradient).

The folder ``inverse/`` at the top of the repository installs as ``jaxmorph.inverse``
(``pyproject.toml``'s package-dir), so importing it imports ``jaxmorph`` first (float64).
"""

from jaxmorph.inverse.params import StretchParams, parse_param_spec
from jaxmorph.inverse.sweep import parse_grid, read_results, run_sweep

__all__ = ["StretchParams", "parse_param_spec", "parse_grid", "read_results", "run_sweep"]
