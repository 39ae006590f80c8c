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


@pytest.mark.slow  # cold-cache compilation ~20-35 s: the default suite was 12.3 min on a fresh clone
def test_shell_reference_geometry_is_differentiable():
    """The shell computes its geometry in JAX from the midsurface points, normals and
    thicknesses, so the equilibrium's derivative in a thickness scale agrees with central
    differences (the solid's geometry is precomputed: its ``points`` carry none; module docstring)."""
    from jaxmorph.shell import fix as shell_fix
    from jaxmorph.shell import shell_problem, strip, symmetry_plane

    m = strip(0.5, 0.05, 8, 1, 0.05)
    o = m.nearest_node((0.0, 0.0, 0.0))
    bcs = [symmetry_plane("xmin", 0), symmetry_plane("ymin", 1), shell_fix([o], 0, 2)]
    # a bilayer through the thickness: the lower half grows 2 % along the strip, so it curls
    stretch = lambda X, z, lay: np.stack(np.broadcast_arrays(1.0, np.where(z < 0, 1.02, 1.0)[None, None, :], 1.0),
                                         -1) * np.ones(X.shape[:-1] + (1,))
    p = shell_problem(m, NeoHookean.from_E_nu(1.0, 0.0), bcs, order=2, axis=(1.0, 0.0, 0.0), stretches=stretch)
    end = int(np.argmax(m.points[:, 0]))

    def lift(s):  # the free end's rise for thicknesses scaled by s
        q = eqx.tree_at(lambda z: z.thickness, p, p.thickness * s)
        return q.full_displacement(equilibrium(q, opts=OPTS))[end, 2]

    s0, h = jnp.asarray(1.0), 1e-5
    _, d = jax.jvp(lift, (s0,), (jnp.asarray(1.0),))
    fd = (float(lift(s0 + h)) - float(lift(s0 - h))) / (2 * h)
    assert abs(fd) > 1e-3 * abs(float(lift(s0)))  # the thickness matters: a thinner strip curls more
    np.testing.assert_allclose(float(d), fd, rtol=1e-5)
