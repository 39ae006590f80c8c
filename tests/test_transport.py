"""Steady diffusion: exact/manufactured solutions, convergence, flux balance, differentiability."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import annulus, box, rectangle, unit_square
from jaxmorph.transport import diffusion_operator, facet_quadrature, solve_diffusion


def _annulus_error(ct, n, D=2.0):
    """c = ln(r/r0)/ln(r1/r0) on the annulus 1 ≤ r ≤ 2 (harmonic), c = 0 inside, 1 outside."""
    m = annulus(1.0, [1.0], 4 * n, n, cell_type=ct)
    s = solve_diffusion(m, D, {"inner": 0.0, "outer": 1.0})
    r = np.hypot(*m.points.T)
    return m, s, np.abs(s.c - np.log(r) / np.log(2.0)).max()


@pytest.mark.parametrize("ct, order", [("tri3", 1.8), ("tri6", 2.8)])
def test_annulus_log_solution_converges(ct, order):
    errs = [_annulus_error(ct, n)[2] for n in (4, 8, 16)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > order), (errs, rates)


def test_annulus_flux_matches_exact_total():
    # exact: ∫_outer n·D∇c = D · 2π / ln 2 through every circle; inner is its negative
    exact = 2.0 * 2 * np.pi / np.log(2.0)
    _, s, _ = _annulus_error("tri6", 16)
    assert abs(s.normal_flux("outer") - exact) / exact < 1e-5
    assert abs(s.normal_flux("outer") + s.normal_flux("inner")) < 1e-10 * exact


def test_manufactured_harmonic_on_square_with_neumann():
    """c = eˣ sin y is harmonic; Dirichlet on left/right/bottom, its exact flux n·∇c = eˣ cos y on top."""
    errs = []
    for n in (4, 8, 16):
        m = unit_square(n, "tri6")
        exact = lambda p: np.exp(p[..., 0]) * np.sin(p[..., 1])
        s = solve_diffusion(m, 1.0, [(w, exact) for w in ("left", "right", "bottom")],
                            {"top": lambda q: np.exp(q[..., 0]) * np.cos(q[..., 1])})
        errs.append(np.abs(s.c - exact(m.points)).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 2.8), (errs, rates)
    assert errs[-1] < 2e-5


@pytest.mark.parametrize("ct", ["tri3", "tri6", "tet4", "tet10"])
def test_linear_solution_is_exact_and_flux_balances(ct):
    """Neumann input k on one face, c = 0 on the opposite face: c is linear (exact in every
    element) and the consistent boundary flux sums to minus the Neumann input."""
    k = 3.0
    if ct.startswith("tri"):
        m = rectangle(3, 2, (2.0, 1.0), ct)
        s = solve_diffusion(m, 0.5, {"left": 0.0}, {"right": k})
        exact = k / 0.5 * m.points[:, 0]
        area = 1.0
        outlet = "left"
    else:
        m = box(2, 2, 3, (1.0, 1.0, 1.5), ct)
        s = solve_diffusion(m, 0.5, {"zmin": 0.0}, {"zmax": k})
        exact = k / 0.5 * m.points[:, 2]
        area = 1.0
        outlet = "zmin"
    np.testing.assert_allclose(s.c, exact, atol=1e-10 * exact.max())
    assert abs(s.normal_flux(outlet) + k * area) < 1e-10
    assert abs(s.outflow(outlet) - k * area) < 1e-10
    phi = s.flux_density(outlet)  # the projected flux density is exactly −k on the outlet
    np.testing.assert_allclose(phi[m.facet_nodes(outlet)], -k, atol=1e-9)
    assert s.residual_norm() < 1e-12


def test_flux_balance_on_annulus_with_production():
    """Lung-bud-like: production k on the outer circle, absorption (c = 0) on the inner one; the
    absorbed flux equals the production for any mesh."""
    m = annulus(1.0, [2.0], 24, 4, cell_type="tri6")
    s = solve_diffusion(m, 1.7, {"inner": 0.0}, {"outer": 0.25})
    produced = 0.25 * facet_quadrature(m, "outer").measure
    assert abs(s.outflow("inner") - produced) < 1e-10 * produced
    assert np.isclose(facet_quadrature(m, "outer").measure, 2 * np.pi * 3.0, rtol=1e-3)


def test_errors():
    m = unit_square(2)
    with pytest.raises(ParameterError, match="Dirichlet"):
        solve_diffusion(m, 1.0, {}, {"top": 1.0})
    with pytest.raises(ParameterError, match="conflicting"):
        solve_diffusion(m, 1.0, {"left": 0.0, "bottom": 1.0})
    with pytest.raises(ParameterError, match="> 0"):
        solve_diffusion(m, -1.0, {"left": 0.0})


def test_jax_operator_matches_and_differentiates():
    m = annulus(1.0, [1.0], 12, 3, cell_type="tri6")
    op = diffusion_operator(m, ["inner"], ["outer"])
    D = jnp.asarray(1.0 + 0.5 * np.random.default_rng(0).random(m.n_cells))
    c = eqx.filter_jit(lambda op, D, k: op.solve(D, k=k))(op, D, jnp.array([0.3]))
    ref = solve_diffusion(m, np.asarray(D), {"inner": 0.0}, {"outer": 0.3})
    np.testing.assert_allclose(np.asarray(c), ref.c, atol=1e-12)

    # gradient of a scalar of the solution with respect to D and k, against central differences
    f = jax.jit(lambda D, k: jnp.sum(op.solve(D, k=k) ** 2))
    gD, gk = jax.jit(jax.grad(f, argnums=(0, 1)))(D, jnp.array([0.3]))
    v = jnp.asarray(np.random.default_rng(1).normal(size=m.n_cells))
    h = 1e-6
    fd = (f(D + h * v, jnp.array([0.3])) - f(D - h * v, jnp.array([0.3]))) / (2 * h)
    assert abs(float(jnp.dot(gD, v)) - float(fd)) < 1e-6 * abs(float(fd))
    fdk = (f(D, jnp.array([0.3 + h])) - f(D, jnp.array([0.3 - h]))) / (2 * h)
    assert abs(float(gk[0]) - float(fdk)) < 1e-6 * abs(float(fdk))
    # forward mode too
    jv = jax.jit(lambda D, v: jax.jvp(lambda D: f(D, jnp.array([0.3])), (D,), (v,))[1])(D, v)
    assert abs(float(jv) - float(fd)) < 1e-6 * abs(float(fd))
