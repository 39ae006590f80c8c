"""Plane stress of a 3D law: the out-of-plane stretch that makes the out-of-plane stress vanish.

A 2D deformation gradient F₂ (2×2) is completed by F₃₃ = λ₃; plane stress takes the λ₃ that
minimises the energy density, ``ψ_ps(F₂) = min_λ₃ ψ(F₂ ⊕ λ₃)``: ∂ψ/∂λ₃ = P₃₃ = J σ₃₃ / λ₃ = 0,
i.e. σ₃₃ = 0. λ₃ is the *total* stretch (growth included: a free thin sheet grown by G₃₃ has
λ₃ = G₃₃ when nothing stresses it).

The minimiser s* = log λ₃* is found by safeguarded Newton iterations on s (ψ is convex in s for
the neo-Hookean law: ψ'' = 2μ A₃₃² + Λ > 0) and differentiated by the implicit function theorem
(``jax.custom_jvp``: ds* = −∂ₛ(∂ψ/∂s)⁻¹ · d(∂ψ/∂s)|ₛ), so first and second derivatives of
ψ_ps are exact at the converged point — not derivatives of an unconverged iteration.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxmorph.materials.base import Material

__all__ = ["embed_plane", "plane_stress_log_stretch", "plane_stress_energy"]

#: Newton iterations at most, and the step |Δs| below which s* is taken as converged (float64)
_MAX_ITER = 40
_STEP_TOL = 1e-14
#: the largest Newton step in s = log λ₃ (a factor e per step: keeps e^{2s} terms from overflowing)
_MAX_STEP = 1.0


def embed_plane(F2: Float[Array, "2 2"], lam3: Float[Array, ""]) -> Float[Array, "3 3"]:
    """F₂ ⊕ λ₃: the 3×3 deformation gradient of an in-plane F₂ with out-of-plane stretch λ₃."""
    return jnp.zeros((3, 3), F2.dtype).at[:2, :2].set(F2).at[2, 2].set(lam3)


def _psi_s(s, F2, Ginv, detG, mat: Material):
    """ψ per unit reference volume as a function of s = log λ₃ (modulus units)."""
    return mat.reference_energy(embed_plane(F2, jnp.exp(s)), Ginv, detG)


_dpsi_ds = jax.grad(_psi_s)


def _guess(F2, Ginv):
    """The stress-free out-of-plane stretch of the growth, 1/G⁻¹₃₃ (exact when nothing in the
    plane is stressed, and the right order of magnitude otherwise)."""
    del F2
    return -jnp.log(jnp.abs(Ginv[2, 2]))


@jax.custom_jvp
def plane_stress_log_stretch(F2: Float[Array, "2 2"], Ginv: Float[Array, "3 3"], detG: Float[Array, ""],
                             mat: Material) -> Float[Array, ""]:
    """s* = log λ₃ minimising ψ(F₂ ⊕ e^s) for one point (dimensionless).

    Newton on g(s) = ∂ψ/∂s with steps clipped to ±1 and a gradient step of the right sign where
    ∂g/∂s ≤ 0; stops when |Δs| < 1e-14 or after 40 iterations. For an inverted F₂ (ψ = +∞) the
    guess is returned unchanged (the energy is +∞ whatever λ₃ is)."""
    def step(s):
        g = _dpsi_ds(s, F2, Ginv, detG, mat)
        h = jax.grad(_dpsi_ds)(s, F2, Ginv, detG, mat)
        newton = jnp.where(h > 0, -g / jnp.where(h > 0, h, 1.0), -jnp.sign(g) * _MAX_STEP)
        ds = jnp.clip(newton, -_MAX_STEP, _MAX_STEP)
        return jnp.where(jnp.isfinite(ds), ds, 0.0)

    def cond(c):
        it, _, ds = c
        return (it < _MAX_ITER) & (jnp.abs(ds) > _STEP_TOL)

    def body(c):
        it, s, _ = c
        ds = step(s)
        return it + 1, s + ds, ds

    s0 = _guess(F2, Ginv)
    _, s, _ = jax.lax.while_loop(cond, body, (0, s0, jnp.asarray(1.0, s0.dtype)))
    return s


@plane_stress_log_stretch.defjvp
def _plane_stress_log_stretch_jvp(primals, tangents):
    """Implicit function theorem on g(s*; p) = 0: ṡ = −(∂g/∂p · ṗ) / (∂g/∂s). Written with
    differentiable operations of s* (itself this custom_jvp), so it differentiates again."""
    s = plane_stress_log_stretch(*primals)
    _, dg = jax.jvp(lambda *p: _dpsi_ds(s, *p), primals, tangents)
    h = jax.grad(_dpsi_ds)(s, *primals)
    # an inverted F₂ has ψ = +∞ for every λ₃ (h = 0): no sensitivity, as the law's own gradient
    # there is 0 (not NaN), so that a residual of an inadmissible state stays finite. The
    # predicate depends on primals only (a rule linear in the tangents transposes: reverse mode)
    ok = (h > 0) & jnp.isfinite(h)
    return s, jnp.where(ok, -jnp.where(ok, dg, 0.0) / jnp.where(ok, h, 1.0), 0.0)


@jax.custom_jvp
def plane_stress_energy(F2: Float[Array, "2 2"], Ginv: Float[Array, "3 3"], detG: Float[Array, ""],
                        mat: Material) -> Float[Array, ""]:
    """ψ_ps(F₂) = min_λ₃ ψ(F₂ ⊕ λ₃), per unit reference volume (modulus units), twice
    differentiable in every argument."""
    return _psi_s(plane_stress_log_stretch(F2, Ginv, detG, mat), F2, Ginv, detG, mat)


@plane_stress_energy.defjvp
def _plane_stress_energy_jvp(primals, tangents):
    """The envelope theorem: ∂ψ/∂s = 0 at s*, so dψ_ps = ∂ψ/∂p (s*, p) · ṗ with s* held. The rule
    is differentiated for the tangent (second derivatives), where s*(p) enters through its own
    implicit-function rule, once: without this rule JAX differentiated that rule again inside
    itself, and the plane-stress tangent took 4x as long to compile."""
    s = plane_stress_log_stretch(*primals)
    return jax.jvp(lambda *p: _psi_s(s, *p), primals, tangents)
