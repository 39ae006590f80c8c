"""Plane strain and plane stress of the 2D solid against exact homogeneous answers, and the
plane-stress tangent against the dense Hessian of the element energy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import jaxmorph  # noqa: F401
from jaxmorph.constraints import fix
from jaxmorph.errors import ParameterError
from jaxmorph.fields import cell_means
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import rectangle, unit_square
from jaxmorph.solid import point_deformation_gradients, solid_problem
from jaxmorph.solve import solve

E, NU = 1.0, 0.3
MU, LAM = E / (2 * (1 + NU)), E * NU / ((1 + NU) * (1 - 2 * NU))
STRETCH = (1.3, 0.8, 1.15)


def _pins(mesh):
    """Origin fixed; the node at (Lx, 0) held in y only: the three rigid motions, no load."""
    X = mesh.points
    a = int(np.argmin(np.sum(X**2, axis=1)))
    b = int(np.argmin((X[:, 0] - X[:, 0].max()) ** 2 + X[:, 1] ** 2))
    return [fix(np.array([a])), fix(np.array([b]), 1)]


def _solved(mesh, bcs, plane, stretches=None):
    p = solid_problem(mesh, NeoHookean.from_E_nu(E, NU), bcs, stretches=stretches, plane=plane)
    res = solve(p, steps=2)
    _, Ginv, detG = p.growth.at(1.0)
    F = jax.vmap(point_deformation_gradients, in_axes=(0, 0, 0, 0, 0, None))(
        jnp.asarray(res.u)[p.cells], p.dNdX, p.material, Ginv, detG, plane)
    return p, np.asarray(res.u), np.asarray(F)


@pytest.mark.slow  # cold-cache compilation ~20-35 s: the default suite was 12.3 min on a fresh clone
def test_free_grown_square_plane_stress_is_stress_free_affine():
    mesh = unit_square(2, "tri6")
    p, u, F = _solved(mesh, _pins(mesh), "stress", STRETCH)
    x_exact = mesh.points * np.array(STRETCH[:2])
    assert np.abs(mesh.points + u - x_exact).max() <= 1e-10
    assert np.abs(F[..., 2, 2] - STRETCH[2]).max() <= 1e-10
    sig, _, _ = cell_means(p, u)
    assert np.abs(np.asarray(sig)).max() <= 1e-10 * MU


def test_free_grown_square_plane_strain_exact():
    """F₃₃ = 1 with G₃₃ = 1.15: A = diag(a, a, 1/1.15) with σ₁₁ = σ₂₂ = 0, i.e.
    μ(a² − 1) + Λ ln(a²/G₃₃) = 0 for the in-plane elastic stretch a (root-found here)."""
    mesh = unit_square(2, "tri6")
    _, u, F = _solved(mesh, _pins(mesh), "strain", STRETCH)
    a = brentq(lambda a: MU * (a * a - 1) + LAM * np.log(a * a / STRETCH[2]), 0.5, 2.0, xtol=1e-15)
    x_exact = mesh.points * (a * np.array(STRETCH[:2]))
    assert np.abs(mesh.points + u - x_exact).max() <= 1e-10
    assert np.all(F[..., 2, 2] == 1.0)


@pytest.mark.slow  # ~40 s of compilation with an empty cache; the square and the tangent tests cover the path
def test_uniaxial_strip_plane_stress_matches_1d_neo_hookean():
    """End x = 0 held in x, end x = L pulled to λ₁ L; lateral faces free; σ₂₂ = σ₃₃ = 0 gives
    λ₂ = λ₃ = ℓ with μ(ℓ² − 1) + Λ ln(λ₁ ℓ²) = 0 (isotropic law: the two lateral stretches agree)."""
    L, lam1 = 4.0, 1.4
    mesh = rectangle(4, 2, size=(L, 1.0), cell_type="tri6")
    X = mesh.points
    a = int(np.argmin(np.sum(X**2, axis=1)))
    bcs = [fix("left", 0), fix("right", 0, (lam1 - 1) * L), fix(np.array([a]), 1)]
    _, u, F = _solved(mesh, bcs, "stress")
    ell = brentq(lambda l: MU * (l * l - 1) + LAM * np.log(lam1 * l * l), 0.3, 1.0, xtol=1e-15)
    assert np.abs(u[:, 0] - (lam1 - 1) * X[:, 0]).max() <= 1e-8
    assert np.abs(u[:, 1] - (ell - 1) * X[:, 1]).max() <= 1e-8
    assert np.abs(F[..., 2, 2] - ell).max() <= 1e-8


def test_plane_stress_tangent_equals_autodiff_hessian():
    mesh = unit_square(1, "tri6")
    rng = np.random.default_rng(3)
    lam = 1 + 0.2 * rng.random((mesh.n_cells, 3))
    p = solid_problem(mesh, NeoHookean.from_E_nu(E, NU), _pins(mesh), stretches=lam, plane="stress")
    v = 0.05 * jnp.asarray(rng.normal(size=p.n_free))
    K = np.asarray(jax.jit(lambda w: p.element_hessians(w))(v))
    H = np.asarray(jax.jit(lambda w: p.element_hessians_autodiff(w))(v))
    assert np.abs(K - H).max() <= 1e-12 * np.abs(H).max()
    # and it is the second derivative of the minimised energy (λ₃ differentiated exactly, not an
    # unconverged iteration): the assembled tangent against central differences of the residual
    Kd = p.pattern.csr(np.asarray(jax.jit(lambda w: p.hessian_values(w))(v))).toarray()
    d = jnp.asarray(rng.normal(size=p.n_free))
    h = 1e-5
    residual = jax.jit(lambda w: p.residual(w))
    fd = (residual(v + h * d) - residual(v - h * d)) / (2 * h)
    assert np.abs(Kd @ np.asarray(d) - np.asarray(fd)).max() <= 1e-7 * np.abs(Kd).max()


def test_plane_must_be_strain_or_stress():
    with pytest.raises(ParameterError, match="plane"):
        solid_problem(unit_square(1), NeoHookean.from_E_nu(E, NU), [], plane="membrane")
