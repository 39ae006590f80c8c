"""The interface every model offers the solver: an energy of the free DOFs and its tangent.

A model (the solid, the thick shell, ...) is an ``eqx.Module`` pytree that subclasses
:class:`EnergyProblem`; Newton, continuation and implicit differentiation only use these methods.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
from jaxtyping import Array, Float


class EnergyProblem(eqx.Module):
    """Abstract: ``energy(u_free, t)`` with ``t ∈ [0, 1]`` the continuation parameter.

    Subclasses must provide the fields/properties used below and a static ``pattern``
    (:class:`jaxmorph.solve.linear.SparsePattern`) over the free DOFs.
    """

    @property
    @abc.abstractmethod
    def n_free(self) -> int: ...

    @abc.abstractmethod
    def energy(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, ""]:
        """Total energy; +inf for inadmissible states (inverted elements)."""

    @abc.abstractmethod
    def hessian_values(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, " nnz"]:
        """Tangent values in ``pattern``'s CSR order."""

    @abc.abstractmethod
    def full_displacement(self, u_free, t=1.0):
        """The nodal unknowns with prescribed values inserted."""

    @abc.abstractmethod
    def energy_scale(self) -> Float[Array, ""]:
        """A typical energy (for round-off thresholds)."""

    @abc.abstractmethod
    def force_scale(self) -> Float[Array, ""]:
        """A typical nodal force (for the absolute residual floor)."""

    def residual(self, u_free, t=1.0):
        return jax.grad(self.energy)(u_free, t)

    def self_intersections(self, u_full) -> int:
        """How many pairs of boundary facets of the deformed body intersect (0 where a model has
        no such check); :func:`jaxmorph.solve.solve` warns when it is not 0."""
        return 0
