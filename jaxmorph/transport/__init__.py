"""Steady transport: scalar diffusion with Dirichlet / Neumann / no-flux boundaries and the
consistent boundary normal flux (see :mod:`jaxmorph.transport.diffusion`)."""

from jaxmorph.transport.diffusion import (
    DiffusionOperator,
    DiffusionSolution,
    FacetQuadrature,
    assemble_stiffness,
    boundary_mass,
    diffusion_operator,
    diffusivity_per_cell,
    element_stiffness,
    facet_quadrature,
    flux_projection,
    neumann_load,
    solve_diffusion,
)

__all__ = [
    "DiffusionOperator",
    "DiffusionSolution",
    "FacetQuadrature",
    "assemble_stiffness",
    "boundary_mass",
    "diffusion_operator",
    "diffusivity_per_cell",
    "element_stiffness",
    "facet_quadrature",
    "flux_projection",
    "neumann_load",
    "solve_diffusion",
]
