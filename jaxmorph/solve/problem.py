"""What a model offers the solver: :class:`EnergyProblem`, the interface Newton, continuation and
implicit differentiation use — an energy of the free DOFs and its sparse tangent. The solver knows
energies and patterns, not growth or materials: the element-based models' shared code
(:class:`~jaxmorph.element_problem.ElementProblem`) sits above it, beside the solid and the shell.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
from jaxtyping import Array, Float


class EnergyProblem(eqx.Module):
    """Abstract: ``energy(u_free, t)`` with ``t ∈ [0, 1]`` the continuation parameter.

    Subclasses must provide the fields/properties used below and a static ``pattern``
    (:class:`jaxmorph.solve.pattern.SparsePattern`) over the free DOFs.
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

    @abc.abstractmethod
    def self_intersections(self, u_full) -> int:
        """How many pairs of boundary facets of the deformed body intersect;
        :func:`jaxmorph.solve.solve` warns when it is not 0."""
