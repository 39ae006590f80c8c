"""Strain-energy functions W(A) of the elastic deformation A = F G⁻¹ (3×3; plane strain embeds).

Every law returns +inf where det A ≤ 0, so that the Newton line search rejects steps that invert
an element instead of producing NaN.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import array_module
from jaxmorph.elements.linalg3 import inv3
from jaxmorph.materials.base import (
    Hyperelastic,
    Material,
    check_poisson,
    check_positive,
    is_concrete,
    lame_from_E_nu,
    safe_log_det,
)

_INF = jnp.inf


def _isochoric_invariants(A, J):
    C = A.T @ A
    I1 = jnp.trace(C)
    I2 = 0.5 * (I1**2 - jnp.trace(C @ C))
    Jm23 = jnp.where(J > 0, J, 1.0) ** (-2.0 / 3.0)
    return I1 * Jm23, I2 * Jm23**2


class NeoHookean(Hyperelastic):
    """Compressible neo-Hookean: ``W = μ/2 (I1 − 3) − μ ln J + Λ/2 (ln J)²``.

    μ: shear modulus, Λ: first Lamé parameter (same unit, e.g. Pa). ``from_E_nu`` validates ν < 0.5.
    """

    mu: Float[Array, "..."]
    lmbda: Float[Array, "..."]

    def __check_init__(self):
        check_positive("shear modulus μ", self.mu)
        if is_concrete(self.lmbda) and is_concrete(self.mu):
            check_positive("bulk-like modulus Λ + 2μ/3", np.asarray(self.lmbda) + 2 * np.asarray(self.mu) / 3)

    @classmethod
    def from_E_nu(cls, E, nu) -> "NeoHookean":
        return cls(*lame_from_E_nu(E, nu))

    def energy(self, A):
        J, ok, lnJ = safe_log_det(A)
        W = 0.5 * self.mu * (jnp.sum(A * A) - 3.0) - self.mu * lnJ + 0.5 * self.lmbda * lnJ**2
        return jnp.where(ok, W, _INF)

    @property
    def shear_modulus(self):
        return self.mu


class NearlyIncompressibleNeoHookean(Hyperelastic):
    """Isochoric/volumetric split: ``W = μ/2 (J^{-2/3} I1 − 3) + κ/2 (ln J)²``.

    κ: bulk modulus (κ ≫ μ for near incompressibility; the thesis's incompressible neo-Hookean
    is the limit κ → ∞).
    """

    mu: Float[Array, "..."]
    kappa: Float[Array, "..."]

    def __check_init__(self):
        check_positive("shear modulus μ", self.mu)
        check_positive("bulk modulus κ", self.kappa)

    @classmethod
    def from_E_nu(cls, E, nu) -> "NearlyIncompressibleNeoHookean":
        check_positive("Young's modulus E", E)
        check_poisson(nu)
        xp = array_module(E, nu)
        E, nu = xp.asarray(E, np.float64), xp.asarray(nu, np.float64)
        return cls(E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu)))

    def energy(self, A):
        J, ok, lnJ = safe_log_det(A)
        I1b, _ = _isochoric_invariants(A, J)
        W = 0.5 * self.mu * (I1b - 3.0) + 0.5 * self.kappa * lnJ**2
        return jnp.where(ok, W, _INF)

    @property
    def shear_modulus(self):
        return self.mu


class MooneyRivlin(Hyperelastic):
    """``W = C1/2 (Ī1 − 3) + C2/2 (Ī2 − 3) + κ/2 (ln J)²`` (thesis eq. 1.46 with a volumetric term).

    Small-strain shear modulus μ = C1 + C2.
    """

    c1: Float[Array, "..."]
    c2: Float[Array, "..."]
    kappa: Float[Array, "..."]

    def __check_init__(self):
        if is_concrete(self.c1) and is_concrete(self.c2):
            check_positive("Mooney-Rivlin shear modulus C1 + C2", np.asarray(self.c1) + np.asarray(self.c2))
        check_positive("bulk modulus κ", self.kappa)

    def energy(self, A):
        J, ok, lnJ = safe_log_det(A)
        I1b, I2b = _isochoric_invariants(A, J)
        W = 0.5 * self.c1 * (I1b - 3.0) + 0.5 * self.c2 * (I2b - 3.0) + 0.5 * self.kappa * lnJ**2
        return jnp.where(ok, W, _INF)

    @property
    def shear_modulus(self):
        return self.c1 + self.c2


class Fung(Hyperelastic):
    """Isotropic Fung law (thesis eq. 1.47): ``W = c/2 (e^Q − 1) + K/2 ((J² − 1)/2 − ln J)``,
    ``Q = b (Ī1 − 3)``. Small-strain shear modulus μ = c b.
    """

    c: Float[Array, "..."]
    b: Float[Array, "..."]
    K: Float[Array, "..."]

    def __check_init__(self):
        check_positive("Fung c", self.c)
        check_positive("Fung b", self.b)
        check_positive("bulk modulus K", self.K)

    def energy(self, A):
        J, ok, lnJ = safe_log_det(A)
        I1b, _ = _isochoric_invariants(A, J)
        Jc = jnp.where(ok, J, 1.0)
        W = 0.5 * self.c * (jnp.exp(self.b * (I1b - 3.0)) - 1.0) + 0.5 * self.K * (0.5 * (Jc**2 - 1.0) - lnJ)
        return jnp.where(ok, W, _INF)

    @property
    def shear_modulus(self):
        return self.c * self.b


class LinearElastic(Material):
    """Small-strain linear elasticity with growth as an eigenstrain (the thesis's comparison model).

    ``ψ = μ |ε − ε_g|² + Λ/2 tr(ε − ε_g)²`` with ``ε = sym(F) − I`` and ``ε_g = G − I``; it is not
    frame-indifferent, which is the point of the comparison (Table 3.3).
    """

    mu: Float[Array, "..."]
    lmbda: Float[Array, "..."]

    def __check_init__(self):
        check_positive("shear modulus μ", self.mu)

    @classmethod
    def from_E_nu(cls, E, nu) -> "LinearElastic":
        return cls(*lame_from_E_nu(E, nu))

    def _quadratic(self, e):
        return self.mu * jnp.sum(e * e) + 0.5 * self.lmbda * jnp.trace(e) ** 2

    @staticmethod
    def _strain(F, Ginv):
        """ε − ε_g = (sym F − I) − (G − I)."""
        return 0.5 * (F + F.T) - inv3(Ginv)

    def energy(self, A):
        return self._quadratic(0.5 * (A + A.T) - jnp.eye(3))

    def reference_energy(self, F, Ginv, detG):
        return self._quadratic(self._strain(F, Ginv))

    def cauchy(self, F, Ginv, detG):
        e = self._strain(F, Ginv)
        return 2 * self.mu * e + self.lmbda * jnp.trace(e) * jnp.eye(3)

    @property
    def shear_modulus(self):
        return self.mu
