"""Inverse problems on any :class:`jaxmorph.model.Model`: parameter vectors over any of its names,
targets and losses (metrics, width ratios, measured shapes in any pose), gradient-based fitting, normalised sensitivities and path-following,
resumable parameter sweeps on Dask.

Every gradient here flows through :func:`jaxmorph.solve.implicit.equilibrium` (implicit
differentiation, one adjoint solve per gradient).

The folder ``inverse/`` at the top of the repository installs as ``jaxmorph.inverse``
(``pyproject.toml``'s package-dir), so importing it imports ``jaxmorph`` first (float64).
"""

from jaxmorph.inverse.fit import fit
from jaxmorph.inverse.params import ParameterVector, parameter_vector
from jaxmorph.inverse.sensitivity import sensitivity_matrix
from jaxmorph.inverse.shape import ShapeData, ShapeResidual, shape_data, shape_residual
from jaxmorph.inverse.sweep import ModelSpec, parse_grid, read_results, run_sweep
from jaxmorph.inverse.targets import read_shape

__all__ = ["fit", "ParameterVector", "parameter_vector", "sensitivity_matrix", "ModelSpec", "parse_grid",
           "read_results", "run_sweep", "ShapeData", "ShapeResidual", "shape_data", "shape_residual", "read_shape"]
