"""The AMG backend (pyamg smoothed aggregation preconditioning CG/GMRES): accuracy against a
direct solve, the rigid-body modes, indefinite tangents, a clear error when the Krylov solve
fails, Newton and implicit differentiation through it, and the automatic choice by size."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import pytest
import scipy.sparse as sp

import jaxmorph  # noqa: F401
from jaxmorph.constraints import symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import box
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, solve
from jaxmorph.solve import pattern as linear
from jaxmorph.solve.backends.amg import AMGBackend, rigid_body_modes
from jaxmorph.errors import JaxmorphError
from jaxmorph.solve.backends.base import LinearSolverError, variant
from jaxmorph.solve.implicit import equilibrium
from test_linear_backends import elasticity_2d

pytestmark = pytest.mark.skipif("amg" not in linear.BACKENDS, reason="pyamg is not installed")


def _elasticity_2d(m: int, nu: float = 0.3):
    """P1 plane-strain elasticity on the unit square, left edge clamped: (K, coordinates and
    component of each free DOF)."""
    K, xy, comp = elasticity_2d(m, nu=nu, with_dofs=True)
    K = (0.5 * (K + K.T)).tocsr()  # the canonical pattern of a symmetrised sum (the tests rebuild one)
    K.sort_indices()
    return K, xy, comp


def _backend(K, coords=None, comps=None, cls=AMGBackend):
    pattern = linear.SparsePattern(K.shape[0], K.indptr, K.indices, coords, comps)
    return cls(pattern), K.data.copy()


def test_rigid_body_modes_are_the_null_space_of_free_elasticity():
    """The 3 (2D) modes: K of the unconstrained body annihilates them."""
    K, xy, comp = _elasticity_2d(4)
    modes = rigid_body_modes(xy, comp)
    assert modes.shape == (K.shape[0], 3)
    # the modes of a free 3D body: 6, of full rank
    X = np.random.default_rng(0).standard_normal((5, 3))
    m3 = rigid_body_modes(np.repeat(X, 3, axis=0), np.tile(np.arange(3), 5))
    assert m3.shape == (15, 6) and np.linalg.matrix_rank(m3) == 6
    # an infinitesimal rotation about z moves (x, y) by (−y, x)
    np.testing.assert_allclose(m3[0::3, 3], -(X[:, 1] - X[:, 1].mean()))
    np.testing.assert_allclose(m3[1::3, 3], X[:, 0] - X[:, 0].mean())


def test_solves_elasticity_to_tolerance_like_a_direct_solve():
    K, xy, comp = _elasticity_2d(40)
    rng = np.random.default_rng(1)
    B = rng.standard_normal((K.shape[0], 2))
    be, data = _backend(K, xy, comp)
    X = be.solve(data, B)
    ref = sp.linalg.spsolve(K.tocsc(), B)
    for j in range(2):
        assert np.linalg.norm(K @ X[:, j] - B[:, j]) <= 1e-12 * np.linalg.norm(B[:, j]) * 1.0001
        assert np.linalg.norm(X[:, j] - ref[:, j]) <= 1e-8 * np.linalg.norm(ref[:, j])
    info = be.info()
    assert info["factorizations"] == 1 and len(info["levels"]) >= 2 and info["gmres_fallbacks"] == 0
    with_modes = sum(info["krylov_iterations"])
    # the same values again: the hierarchy is reused
    be.solve(data.copy(), B[:, 0])
    assert be.info()["factorizations"] == 1
    # an adjoint-like solve (reuse=True) on slightly different values: refinement with the held
    # hierarchy, as accurate as a fresh solve
    data2 = K.copy()
    data2.data *= 1.0 + 1e-4 * np.cos(np.arange(K.nnz))
    data2 = 0.5 * (data2 + data2.T).tocsr()
    data2.sort_indices()
    assert np.array_equal(data2.indices, K.indices)
    x2 = be.solve(data2.data, B[:, 0], reuse=True)
    assert np.linalg.norm(data2 @ x2 - B[:, 0]) <= 1e-11 * np.linalg.norm(B[:, 0])
    assert be.info()["factorizations"] == 1
    # without the rigid-body modes (the constant only) the same solve needs more iterations
    plain, _ = _backend(K)
    plain.solve(data, B)
    assert sum(plain.info()["krylov_iterations"]) > 1.3 * with_modes


def test_indefinite_tangent_converges():
    """One negative eigenvalue, as the growth cube's tangent at u = 0: the solve still reaches
    the tolerance (CG through negative curvature, or the GMRES fallback)."""
    K, xy, comp = _elasticity_2d(16)
    ev = np.linalg.eigvalsh(K.toarray())
    A = (K - 0.5 * (ev[0] + ev[1]) * sp.identity(K.shape[0])).tocsr()
    A.sort_indices()
    be, data = _backend(A, xy, comp)
    b = np.random.default_rng(2).standard_normal(A.shape[0])
    x = be.solve(data, b)
    assert be._negative_curvature  # CG did meet the negative eigenvalue
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b) * 1.0001
    np.testing.assert_allclose(x, sp.linalg.spsolve(A.tocsc(), b), rtol=0, atol=1e-7 * np.abs(x).max())


def test_krylov_failure_is_a_clear_error():
    """A Krylov solve that does not reach the tolerance raises LinearSolverError saying so (the
    iteration budget cut to 3, on an ordinary SPD matrix); through ``solve`` it is the NaN of
    the Newton convention, the reason kept. A singular matrix (pure-Neumann Laplacian, an
    inconsistent right-hand side) ends in an error too, never a finite answer."""
    K, xy, comp = _elasticity_2d(16)
    short = variant(AMGBackend, "amg-short", "AMG with 3 iterations (test).", cg_max_iter=2, gmres_max_iter=1,
                    gmres_restart=1)
    be, data = _backend(K, xy, comp, cls=short)
    b = np.random.default_rng(3).standard_normal(K.shape[0])
    be.factorize(data)
    with pytest.raises(LinearSolverError, match=r"did not converge \(relative residual .* after 3 iterations.*n = 544"):
        be._solve(b)
    x = be.solve(data, b)
    assert np.all(np.isnan(x)) and "did not converge" in be.last_error

    T = sp.diags([-np.ones(19), np.r_[1.0, 2 * np.ones(18), 1.0], -np.ones(19)], [-1, 0, 1])
    A = (sp.kron(T, sp.identity(20)) + sp.kron(sp.identity(20), T)).tocsr()
    A.sort_indices()
    be, data = _backend(A)
    be.factorize(data)
    with pytest.raises(JaxmorphError, match="singular|did not converge"):
        be._solve(np.random.default_rng(4).standard_normal(A.shape[0]))
    # the pattern's solvers keep the reason, which solve()'s ConvergenceError then quotes
    pattern = be.pattern
    assert pattern.solver_errors() == {}
    assert np.all(np.isnan(pattern.solver("amg").solve(data, np.random.default_rng(4).standard_normal(A.shape[0]))))
    assert "singular" in pattern.solver_errors()["amg"]


def test_automatic_choice_by_size(monkeypatch):
    monkeypatch.setitem(linear._PROCESS_DEFAULT, "name", None)
    direct = linear.default_backend_name()
    assert direct != "amg"
    big = linear.AMG_MIN_DOFS
    indptr = np.arange(big + 1)
    cols = np.arange(big)
    coords = np.zeros((big, 3))
    comps = np.arange(big) % 3
    assert linear.default_backend_name(linear.SparsePattern(big, indptr, cols, coords, comps)) == "amg"
    small = linear.SparsePattern(big - 1, indptr[:-1], cols[:-1], coords[:-1], comps[:-1])
    assert linear.default_backend_name(small) == direct
    # not a displacement field (transport, shell directors): no rigid-body modes, no AMG
    assert linear.default_backend_name(linear.SparsePattern(big, indptr, cols)) == direct
    # the library never reads JAXMORPH_LINEAR_SOLVER: the CLI passes it to jaxmorph.configure
    monkeypatch.setenv("JAXMORPH_LINEAR_SOLVER", "amg")
    assert linear.default_backend_name(small) == direct
    jaxmorph.configure(cache=False, malloc=False, linear_solver="amg")
    assert linear.default_backend_name(small) == "amg"


CUBE = box(4, 4, 4)
CUBE_BCS = [symmetry("xmin", 0), symmetry("ymin", 1), symmetry("zmin", 2)]


def test_newton_with_amg_reaches_the_affine_answer():
    p = solid_problem(CUBE, NeoHookean.from_E_nu(1.0, 0.3), CUBE_BCS, stretches=[2.0, 0.5, 1.0])
    assert p.pattern.dof_coordinates.shape == (p.n_free, 3)
    r = solve(p, opts=NewtonOptions(linear_solver="amg"))
    assert r.converged
    hist = r.residual_history()
    assert hist[-1] <= 1e-10 * hist[0]
    np.testing.assert_allclose(CUBE.points + r.u, CUBE.points * [2.0, 0.5, 1.0], rtol=0, atol=1e-12)
    info = p.pattern.solver("amg").info()
    assert info["factorizations"] >= r.iterations and max(info["krylov_iterations"]) < 100


@pytest.mark.slow  # two compiled equilibria with jacrev: 18-27 s with an empty cache (44 s at load 7)
def test_gradient_through_equilibrium_matches_direct_solver():
    """Implicit differentiation with the AMG tangent/adjoint solves: the bilayer strip of
    test_implicit (stressed, not affine), its Jacobian in (stretch exponent, modulus scale)."""
    from test_implicit import PROBLEM as prob, TIP as tip

    def displaced(theta, solver):
        q = prob.with_stretches(prob.growth.stretches ** theta[0])
        q = eqx.tree_at(lambda z: z.material.mu, q, q.material.mu * theta[1])
        u = q.full_displacement(equilibrium(q, opts=NewtonOptions(rtol=1e-13, linear_solver=solver)))
        return jnp.stack([u[tip, 0], u[tip, 1], jnp.sum(u ** 2)])

    theta = jnp.array([1.0, 1.3])
    J_amg = np.asarray(jax.jacrev(lambda t: displaced(t, "amg"))(theta))
    J_ref = np.asarray(jax.jacrev(lambda t: displaced(t, "superlu"))(theta))
    assert np.abs(J_ref).max() > 1e-3  # a real dependence
    np.testing.assert_allclose(J_amg, J_ref, rtol=1e-8, atol=1e-8 * np.abs(J_ref).max())
