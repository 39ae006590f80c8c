"""Implicit differentiation of the equilibrium: FD agreement, adjoint identity, jit."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import fix, symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import rectangle
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions
from jaxmorph.solve.implicit import equilibrium

# A bilayer strip held at both ends: growth of the lower layer bends it against the supports, so
# the equilibrium is stressed and depends on both the stretch and the modulus.
MESH = rectangle(12, 2, (1.0, 0.1), "tri6")
_low = MESH.points[MESH.cells[:, :3], 1].mean(axis=1) < 0.05
_lam = np.ones((MESH.n_cells, 3))
_lam[_low, 0] = 1.1
PROBLEM = solid_problem(MESH, NeoHookean.from_E_nu(1.0, 0.3),
                        [symmetry("left", 0), fix("right", 0), fix(np.array([0]), 1)], stretches=_lam)
OPTS = NewtonOptions(rtol=1e-13)
TIP = int(np.argmin(np.sum((MESH.points - [0.5, 0.1]) ** 2, axis=1)))


def displaced(theta):
    """Midspan top displacement and Σu² as functions of (stretch exponent, shear-modulus scale)."""
    q = PROBLEM.with_stretches(PROBLEM.growth.stretches ** theta[0])
    q = eqx.tree_at(lambda z: z.material.mu, q, q.material.mu * theta[1])
    u = q.full_displacement(equilibrium(q, opts=OPTS))
    return jnp.stack([u[TIP, 0], u[TIP, 1], jnp.sum(u**2)])


THETA = jnp.array([1.0, 1.3])


@pytest.fixture(scope="module")
def jac():
    return np.asarray(jax.jacfwd(displaced)(THETA))


def test_forward_jacobian_matches_central_differences(jac):
    # the strip is mirror-symmetric about x = 1/2 (up to a vertical rigid shift), so the midspan
    # u_x is zero for every θ: its derivative is checked against that exact 0, since a central
    # difference of a round-off-level quantity is noise (~1e-17 / h)
    scale = np.abs(jac[1:]).max()
    assert np.abs(jac[0]).max() <= 1e-12 * scale, jac[0]
    h = 1e-5
    for j in range(2):
        e = jnp.zeros(2).at[j].set(h)
        fd = (np.asarray(displaced(THETA + e)) - np.asarray(displaced(THETA - e))) / (2 * h)
        np.testing.assert_allclose(jac[1:, j], fd[1:], rtol=1e-6, atol=1e-9 * np.abs(fd).max())


def test_reverse_mode_and_adjoint_identity(jac):
    """⟨v, J w⟩ = ⟨Jᵀ v, w⟩ with J w from forward mode and Jᵀ v from reverse mode."""
    rng = np.random.default_rng(0)
    v, w = rng.normal(size=3), rng.normal(size=2)
    _, Jw = jax.jvp(displaced, (THETA,), (jnp.asarray(w),))
    _, vjp = jax.vjp(displaced, THETA)
    (JTv,) = vjp(jnp.asarray(v))
    assert abs(float(v @ Jw) - float(JTv @ w)) < 1e-12 * (1 + abs(float(v @ Jw)))
    np.testing.assert_allclose(np.asarray(JTv), jac.T @ v, rtol=1e-8)


def test_grad_inside_jit_equals_eager():
    f = lambda th: displaced(th)[1]
    g_jit = jax.jit(jax.grad(f))(THETA)
    g = jax.grad(f)(THETA)
    np.testing.assert_allclose(np.asarray(g_jit), np.asarray(g), rtol=1e-9)
