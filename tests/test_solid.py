"""The continuum energy, its derivatives and the assembled tangent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import rigid_body_pins, symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import box, unit_square
from jaxmorph.solid import solid_problem


def _problem(cell_type):
    mesh = unit_square(2, cell_type) if cell_type.startswith("tri") else box(1, 1, 2, cell_type=cell_type)
    rng = np.random.default_rng(0)
    lam = 1 + 0.2 * rng.random((mesh.n_cells, 3))
    bcs = [symmetry("left" if mesh.dim == 2 else "xmin", 0), symmetry("bottom" if mesh.dim == 2 else "ymin", 1)]
    if mesh.dim == 3:
        bcs.append(symmetry("zmin", 2))
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), bcs, stretches=lam)
    u = 0.05 * jnp.asarray(rng.normal(size=p.n_free))
    return mesh, p, u


@pytest.mark.parametrize("cell_type", ["tri3", "tri6", "tet4", "tet10"])
def test_assembled_tangent_equals_dense_hessian(cell_type):
    _, p, u = _problem(cell_type)
    # jitted: eagerly, each primitive of the dense Hessian is compiled on its own (~17 s)
    H = jax.jit(jax.hessian(lambda v: p.energy(v)))(u)
    K = p.pattern.csr(np.asarray(jax.jit(lambda v: p.hessian_values(v))(u))).toarray()
    np.testing.assert_allclose(K, np.asarray(H), atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(K, K.T, atol=1e-13 * np.abs(K).max())


@pytest.mark.parametrize("cell_type", ["tri6", "tet4"])
def test_residual_matches_finite_differences(cell_type):
    _, p, u = _problem(cell_type)
    g = np.asarray(p.residual(u))
    v = np.random.default_rng(5).normal(size=u.shape)
    h = 1e-6
    fd = (p.energy(u + h * v) - p.energy(u - h * v)) / (2 * h)
    assert abs(float(fd) - g @ v) < 1e-7 * max(1.0, abs(g @ v))


def test_energy_is_zero_for_compatible_growth_and_invariant_under_rigid_motion():
    mesh = box(2, 2, 2, cell_type="tet10")
    G = np.diag([1.3, 0.8, 1.1])
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), [], stretches=np.diag(G))
    Q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    x = mesh.points @ (Q @ G).T + np.array([0.3, -1.0, 2.0])
    u = jnp.asarray((x - mesh.points).ravel())
    assert abs(float(p.energy(u))) < 1e-13
    assert np.abs(np.asarray(p.residual(u))).max() < 1e-12


def test_inverted_configuration_has_infinite_energy():
    mesh = unit_square(2)
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), [])
    u = jnp.asarray((mesh.points * [-2.0, 0.0]).ravel())  # x = (-X, Y) mirrors every cell
    assert np.isinf(float(p.energy(u)))


def test_rigid_body_pins_leave_no_zero_mode():
    for mesh in (unit_square(2, "tri3"), box(1, 1, 1, cell_type="tet4")):
        p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), rigid_body_pins(mesh))
        K = p.pattern.csr(np.asarray(p.hessian_values(jnp.zeros(p.n_free)))).toarray()
        ev = np.linalg.eigvalsh(K)
        assert ev[0] > 1e-8 * ev[-1]
        assert p.n_free == mesh.n_points * mesh.dim - (3 if mesh.dim == 2 else 6)
