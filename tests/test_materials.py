"""Strain energies: reference state, objectivity, small-strain limit, admissibility checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import ParameterError
from jaxmorph.materials import Fung, LinearElastic, MooneyRivlin, NearlyIncompressibleNeoHookean, NeoHookean

E, NU = 3.0, 0.3
MU, LAM = E / (2 * (1 + NU)), E * NU / ((1 + NU) * (1 - 2 * NU))
KAPPA = LAM + 2 * MU / 3
LAWS = {
    "neo-hookean": NeoHookean(MU, LAM),
    "nearly-incompressible": NearlyIncompressibleNeoHookean(MU, KAPPA),
    "mooney-rivlin": MooneyRivlin(0.7 * MU, 0.3 * MU, KAPPA),
    "fung": Fung(MU / 2.0, 2.0, KAPPA),
}


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _linear_tangent():
    I = np.eye(3)
    return (LAM * np.einsum("ij,kl->ijkl", I, I)
            + MU * (np.einsum("ik,jl->ijkl", I, I) + np.einsum("il,jk->ijkl", I, I)))


@pytest.mark.parametrize("name", sorted(LAWS))
def test_stress_free_reference_and_objectivity(name):
    W = LAWS[name].energy
    assert abs(float(W(jnp.eye(3)))) < 1e-14
    np.testing.assert_allclose(jax.grad(W)(jnp.eye(3)), 0.0, atol=1e-13)
    A = jnp.eye(3) + 0.2 * jnp.asarray(np.random.default_rng(2).normal(size=(3, 3)))
    Q = jnp.asarray(_rotation(3))
    np.testing.assert_allclose(W(Q @ A), W(A), rtol=1e-12)
    assert float(W(A)) > 0


@pytest.mark.parametrize("name", sorted(LAWS))
def test_small_strain_limit_is_linear_elasticity(name):
    """All laws are calibrated to the same μ and bulk modulus: their tangent at A = I equals the
    isotropic linear-elastic tensor λ δδ + μ (δδ + δδ)."""
    C = jax.hessian(LAWS[name].energy)(jnp.eye(3))
    Cs = 0.25 * (C + C.transpose(1, 0, 2, 3) + C.transpose(0, 1, 3, 2) + C.transpose(1, 0, 3, 2))
    np.testing.assert_allclose(Cs, _linear_tangent(), atol=1e-10)


@pytest.mark.parametrize("name", sorted(LAWS))
def test_inverted_elastic_part_has_infinite_energy_and_finite_gradient_elsewhere(name):
    W = LAWS[name].energy
    A = jnp.diag(jnp.array([1.0, 1.0, -0.5]))
    assert np.isinf(float(W(A)))
    g = jax.grad(W)(jnp.diag(jnp.array([1.1, 0.9, 1.05])))
    assert np.all(np.isfinite(np.asarray(g)))


def test_cauchy_stress_uniaxial_consistency():
    """σ from W agrees with the closed form for the compressible neo-Hookean."""
    m = LAWS["neo-hookean"]
    A = jnp.diag(jnp.array([1.3, 0.9, 1.1]))
    J = 1.3 * 0.9 * 1.1
    b = np.diag([1.3**2, 0.9**2, 1.1**2])
    expected = (MU * (b - np.eye(3)) + LAM * np.log(J) * np.eye(3)) / J
    np.testing.assert_allclose(m.cauchy(A, jnp.eye(3), 1.0), expected, atol=1e-12)


def test_linear_model_uses_growth_as_eigenstrain():
    m = LinearElastic(MU, LAM)
    G = jnp.diag(jnp.array([1.2, 1.0, 0.9]))
    assert abs(float(m.reference_energy(G, jnp.linalg.inv(G), 1.08))) < 1e-14
    assert float(m.reference_energy(jnp.eye(3), jnp.linalg.inv(G), 1.08)) > 0


@pytest.mark.parametrize("nu", [0.5, 0.6, float("nan"), -1.0])
def test_bad_poisson_ratio(nu):
    with pytest.raises(ParameterError, match="Poisson"):
        NeoHookean.from_E_nu(1.0, nu)


@pytest.mark.parametrize("E", [0.0, -1.0, float("nan")])
def test_bad_modulus(E):
    with pytest.raises(ParameterError):
        NeoHookean.from_E_nu(E, 0.3)


def test_negative_shear_modulus_rejected():
    with pytest.raises(ParameterError, match="shear modulus"):
        NearlyIncompressibleNeoHookean(-1.0, 10.0)
