"""Reference elements and quadrature: interpolation, partition of unity, exactness."""

import itertools
import math

import numpy as np
import pytest

import jaxmorph  # noqa: F401  (float64)
from jaxmorph.elements import ELEMENTS, quadrature


@pytest.mark.parametrize("name", sorted(ELEMENTS))
def test_kronecker_and_partition_of_unity(name):
    el = ELEMENTS[name]
    N = el.N(el.nodes)
    np.testing.assert_allclose(N, np.eye(el.n_nodes), atol=1e-14)
    xi = np.random.default_rng(0).dirichlet(np.ones(el.dim + 1), size=7)[:, 1:]
    np.testing.assert_allclose(el.N(xi).sum(axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(el.dN(xi).sum(axis=1), 0.0, atol=1e-13)


@pytest.mark.parametrize("name", sorted(ELEMENTS))
def test_reproduces_polynomials_of_its_order(name):
    el = ELEMENTS[name]
    rng = np.random.default_rng(1)
    xi = rng.dirichlet(np.ones(el.dim + 1), size=5)[:, 1:]
    c = rng.normal(size=el.dim)
    f = lambda x: (x @ c) ** el.order + 0.3
    np.testing.assert_allclose(el.N(xi) @ f(el.nodes), f(xi), atol=1e-13)
    grad = el.order * (xi @ c)[:, None] ** (el.order - 1) * c
    np.testing.assert_allclose(np.einsum("qa,qad->qd", np.broadcast_to(f(el.nodes), (5, el.n_nodes)), el.dN(xi)),
                               grad, atol=1e-12)


@pytest.mark.parametrize("name", sorted(ELEMENTS))
def test_closed_form_basis_equals_the_traceable_shape_function(name):
    """N and dN (numpy, closed form) against the jnp shape_fn and its jax.jacfwd, at random points."""
    import jax

    el = ELEMENTS[name]
    xi = np.random.default_rng(2).dirichlet(np.ones(el.dim + 1), size=6)[:, 1:]
    np.testing.assert_allclose(el.N(xi), np.asarray(jax.vmap(el.shape_fn)(xi)), rtol=0, atol=2e-15)
    np.testing.assert_allclose(el.dN(xi), np.asarray(jax.vmap(jax.jacfwd(el.shape_fn))(xi)), rtol=0, atol=4e-15)


def _simplex_monomial(alpha):
    """∫ over the unit simplex of Π x_i^a_i = Π a_i! / (d + Σ a_i)!"""
    return math.prod(math.factorial(a) for a in alpha) / math.factorial(len(alpha) + sum(alpha))


@pytest.mark.parametrize("shape,dim,degree", [("triangle", 2, 1), ("triangle", 2, 2), ("triangle", 2, 4),
                                              ("tetrahedron", 3, 1), ("tetrahedron", 3, 2), ("tetrahedron", 3, 4)])
def test_quadrature_exact_to_its_degree(shape, dim, degree):
    p, w = quadrature(shape, degree)
    for alpha in itertools.product(range(degree + 1), repeat=dim):
        if sum(alpha) > degree:
            continue
        val = np.sum(w * np.prod(p ** np.array(alpha), axis=1))
        assert abs(val - _simplex_monomial(alpha)) < 1e-12, (alpha, val)


def test_closed_form_3x3_determinant_and_inverse_match_lapack():
    import jax
    import jax.numpy as jnp

    from jaxmorph.elements.linalg3 import det3, inv3

    A = np.random.default_rng(7).normal(size=(5, 4, 3, 3))
    np.testing.assert_allclose(np.asarray(det3(jnp.asarray(A))), np.linalg.det(A), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(np.asarray(inv3(jnp.asarray(A))), np.linalg.inv(A), rtol=1e-11, atol=1e-12)
    # the derivative of det is the cofactor matrix: d det/dA = det(A) A^-T
    g = np.asarray(jax.grad(lambda M: det3(M))(jnp.asarray(A[0, 0])))
    np.testing.assert_allclose(g, np.linalg.det(A[0, 0]) * np.linalg.inv(A[0, 0]).T, rtol=1e-12)
