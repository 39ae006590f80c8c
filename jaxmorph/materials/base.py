"""The material interface: a strain energy W(A) per unit grown volume, and per-cell parameters."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import array_module, broadcast_device
from jaxmorph.elements.linalg3 import det3
from jaxmorph.errors import ParameterError


def is_concrete(x) -> bool:
    """True for values we can inspect now (not tracers inside jit/grad/vmap)."""
    return not isinstance(x, jax.core.Tracer)


def check_positive(name: str, value) -> None:
    """Raise ParameterError if a concrete ``value`` has an entry that is NaN, inf or ≤ 0."""
    if not is_concrete(value):
        return
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be finite, got {v.ravel()[~np.isfinite(v.ravel())][:3]}")
    if not np.all(v > 0):
        raise ParameterError(f"{name} must be > 0, got min {v.min():g}")


def check_poisson(nu, compressible: bool = True) -> None:
    """Raise ParameterError if a concrete ``nu`` is not finite or outside (-1, 0.5)."""
    if not is_concrete(nu):
        return
    v = np.asarray(nu, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ParameterError("Poisson's ratio ν must be finite")
    if np.any(v <= -1.0) or (compressible and np.any(v >= 0.5)):
        raise ParameterError(
            f"Poisson's ratio ν = {v.max() if np.any(v >= 0.5) else v.min():g} is outside (-1, 0.5): "
            "ν ≥ 0.5 is incompressible and has no finite bulk modulus for a compressible law; "
            "use NearlyIncompressibleNeoHookean with a bulk modulus, or ν < 0.5")


def lame_from_E_nu(E, nu):
    """(μ, Λ) from Young's modulus E and Poisson's ratio ν (3D / plane strain)."""
    check_positive("Young's modulus E", E)
    check_poisson(nu)
    xp = array_module(E, nu)
    E = xp.asarray(E, dtype=np.float64)
    nu = xp.asarray(nu, dtype=np.float64)
    return E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))


def safe_log_det(A):
    """(J, ln J) with ln J finite (0) where J ≤ 0 so that where-masked gradients stay NaN-free."""
    J = det3(A)
    ok = J > 0
    return J, ok, jnp.log(jnp.where(ok, J, 1.0))


class Material(eqx.Module):
    """Abstract: a material law. Subclasses implement :meth:`energy`, :meth:`reference_energy`,
    :meth:`cauchy` and :attr:`shear_modulus` (hyperelastic laws through :class:`Hyperelastic`).

    Parameter fields are scalars or per-element arrays (the solver broadcasts them to (E,)).
    Energies are in the unit of the moduli (e.g. Pa = J/m³) per unit grown volume.
    """

    @abc.abstractmethod
    def energy(self, A: Float[Array, "3 3"]) -> Float[Array, ""]:
        """Strain energy per unit grown volume of the elastic deformation ``A`` (3×3)."""

    @abc.abstractmethod
    def reference_energy(self, F: Float[Array, "3 3"], Ginv: Float[Array, "3 3"],
                         detG: Float[Array, ""]) -> Float[Array, ""]:
        """Energy per unit *reference* volume of the deformation ``F`` under growth ``G``."""

    @abc.abstractmethod
    def cauchy(self, F: Float[Array, "3 3"], Ginv: Float[Array, "3 3"], detG: Float[Array, ""]) -> Float[Array, "3 3"]:
        """Cauchy stress of the current state (3×3, unit of the moduli)."""

    @property
    @abc.abstractmethod
    def shear_modulus(self):
        """A representative stiffness (for scaling tolerances)."""

    def pk1_elastic(self, A):
        """∂W/∂A (3×3), the first Piola stress of the elastic part."""
        return jax.grad(self.energy)(A)


class Hyperelastic(Material):
    """Abstract: a law given by W(A) alone, with the morphoelastic energy ``det(G) · W(F G⁻¹)``."""

    def reference_energy(self, F, Ginv, detG):
        """Energy per unit *reference* volume, ``det(G) · W(F G⁻¹)`` (the morphoelastic energy)."""
        return detG * self.energy(F @ Ginv)

    def cauchy(self, F, Ginv, detG):
        """Cauchy stress σ = (1/J_A) (∂W/∂A) Aᵀ of the current state (3×3)."""
        A = F @ Ginv
        return self.pk1_elastic(A) @ A.T / det3(A)


def per_cell(material: Material, n_cells: int) -> Material:
    """Every material parameter as one value per cell, (n_cells,); a scalar, (1,) or (E,) array
    is accepted, any other shape raises ParameterError."""
    def one(path, p):
        shape = np.shape(p)
        if len(shape) > 1 or (len(shape) == 1 and shape[0] not in (1, n_cells)):
            name = jax.tree_util.keystr(path).lstrip(".")
            raise ParameterError(f"material parameter {name!r} has shape {shape}: give one value or one per "
                                 f"cell ({n_cells},)")
        return broadcast_device(p, (n_cells,))

    return jax.tree_util.tree_map_with_path(one, material)
