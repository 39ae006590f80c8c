"""Steady transport: scalar diffusion with Dirichlet / Neumann / no-flux boundaries and the
consistent boundary normal flux. ``assembly``: element-level pieces (facet quadrature, stiffness,
loads, flux projection); ``diffusion``: the numpy solve (:func:`solve_diffusion`); ``operator``:
the JAX-differentiable solve (:class:`DiffusionOperator`); ``laplace_frames``: growth frames from
a Laplace potential."""

from jaxmorph.transport.assembly import (
    FacetQuadrature,
    assemble_stiffness,
    boundary_mass,
    diffusivity_per_cell,
    edge_midpoints,
    element_stiffness,
    facet_quadrature,
    flux_projection,
    neumann_load,
)
from jaxmorph.transport.diffusion import DiffusionSolution, solve_diffusion
from jaxmorph.transport.operator import DiffusionOperator, diffusion_operator

__all__ = [
    "DiffusionOperator",
    "DiffusionSolution",
    "FacetQuadrature",
    "assemble_stiffness",
    "boundary_mass",
    "diffusion_operator",
    "diffusivity_per_cell",
    "edge_midpoints",
    "element_stiffness",
    "facet_quadrature",
    "flux_projection",
    "neumann_load",
    "solve_diffusion",
]
