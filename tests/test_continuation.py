"""The one equilibrium route: warm starts, fallback to cold, factor ownership and reuse."""

import gc
import weakref

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import fix, symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import rectangle
from jaxmorph.solid import solid_problem
from jaxmorph.solve import Start, solve
from jaxmorph.solve.implicit import at_equilibrium, equilibrium, equilibrium_with_status
from jaxmorph.solve.linear_solve import release

MESH = rectangle(12, 2, (1.0, 0.1), "tri6")
LOW = np.asarray(MESH.points[MESH.cells[:, :3], 1].mean(axis=1) < 0.05)


def bilayer(lam: float):
    """A cantilevered bilayer strip whose lower layer grows by ``lam`` along x (it curls)."""
    s = np.ones((MESH.n_cells, 3))
    s[LOW, 0] = lam
    return solid_problem(MESH, NeoHookean.from_E_nu(1.0, 0.3), [symmetry("left", 0), fix(np.array([0]), 1)],
                         stretches=s)


def test_warm_start_equals_cold_solve_and_costs_less():
    p0 = bilayer(1.05)
    r0 = solve(p0)
    for lam in (1.06, 1.07, 1.08):
        p = bilayer(lam)
        cold = solve(p)
        warm = solve(p, start=Start(p0, r0.u_free))
        assert warm.converged and warm.warm
        assert warm.iterations < cold.iterations
        scale = np.abs(cold.u).max()
        assert np.abs(warm.u - cold.u).max() <= 1e-8 * scale, (lam, np.abs(warm.u - cold.u).max() / scale)


def test_warm_path_that_cannot_be_followed_falls_back_to_cold():
    """Start 'near' an equilibrium of a wildly different problem, from a nonsense state: the warm
    path fails and the cold continuation still delivers the right answer."""
    p = bilayer(1.08)
    far = bilayer(3.0)
    garbage = jnp.asarray(np.random.default_rng(0).normal(scale=0.3, size=p.n_free))
    r = solve(p, start=Start(far, garbage))
    ref = solve(p)
    assert r.converged and not r.warm
    assert any(s.phase == "warm" for s in r.steps) and r.steps[-1].phase == "cold"
    assert np.abs(r.u - ref.u).max() <= 1e-8 * np.abs(ref.u).max()
    u, status = equilibrium_with_status(p, Start(far, garbage))
    assert bool(status.converged) and not bool(status.warm)
    np.testing.assert_allclose(np.asarray(u), ref.u_free, atol=1e-8 * np.abs(ref.u).max())


def test_cold_start_flag_skips_the_warm_path():
    p = bilayer(1.05)
    u, status = equilibrium_with_status(p, Start.cold(p))
    u_ref, s_ref = equilibrium_with_status(p)
    assert bool(status.converged) and not bool(status.warm)
    assert int(status.iterations) == int(s_ref.iterations)
    np.testing.assert_allclose(np.asarray(u), np.asarray(u_ref), rtol=0, atol=1e-14)


def test_progress_is_reported_per_newton_solve():
    seen = []
    r = solve(bilayer(1.05), progress=seen.append)
    assert [(s.t, s.iterations) for s in seen] == [(s.t, s.iterations) for s in r.steps]
    assert all(s.seconds >= 0 for s in seen)


def test_the_pattern_owns_the_factors_and_the_adjoint_reuses_them():
    p = bilayer(1.05)
    u = equilibrium(p)
    backend = p.pattern.solver("auto")
    n_fact = backend.factorizations
    assert n_fact > 0

    def tip(lam):
        q = p.with_stretches(p.growth.stretches ** lam)
        return q.full_displacement(at_equilibrium(q, u))[-1, 1]

    g = jax.grad(tip)(1.0)
    assert np.isfinite(float(g)) and float(g) != 0.0
    assert backend.factorizations == n_fact  # the adjoint solve reused Newton's factors
    ref = weakref.ref(backend)
    release(p)
    assert p.pattern.solver("auto") is not backend  # released: a fresh solver on next use
    del backend
    gc.collect()
    assert ref() is None


@pytest.mark.parametrize("lam", [1.04])
def test_gradient_through_warm_started_equilibrium_matches_cold(lam):
    p0 = bilayer(1.03)
    u0 = equilibrium(p0)

    def tip(x, start):
        q = p0.with_stretches(p0.growth.stretches ** x)
        return q.full_displacement(equilibrium(q, start))[-1, 1]

    x = jnp.log(lam) / jnp.log(1.03)
    g_cold = jax.grad(lambda x: tip(x, None))(x)
    g_warm = jax.grad(lambda x: tip(x, Start(p0, u0)))(x)
    np.testing.assert_allclose(float(g_warm), float(g_cold), rtol=1e-8)


def test_a_continuation_that_keeps_failing_stops_early_with_its_reason():
    """Pushing the left edge past the held right edge would invert the body: every step fails.
    The solve must stop after a bounded number of failed steps and say why."""
    from jaxmorph.errors import ConvergenceError
    from jaxmorph.mesh import unit_square
    from jaxmorph.solve import Continuation

    mesh = unit_square(4)
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3),
                      [fix("left", 0, 2.0), fix("right", 0, 0.0), symmetry("bottom", 1)])
    with pytest.raises(ConvergenceError, match="too many failed continuation steps") as exc:
        solve(p)
    failed = [s for s in exc.value.result.steps if s.status != 0]
    assert len(failed) == Continuation().max_failures


def test_a_strip_grown_fifty_fold_ends_fast_and_never_silently():
    """A layer grown 50-fold either fails fast (bounded failures, circling Newton solves cut short
    by the stagnation test) or converges — then to a state that passes through itself, which
    must be flagged."""
    from jaxmorph.errors import ConvergenceError
    from jaxmorph.mesh.intersection import SelfIntersectionWarning
    from jaxmorph.solve import Continuation

    import warnings

    p = bilayer(50.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            r = solve(p)
        except ConvergenceError as exc:
            r = exc.result
            assert not r.converged
    failed = [s for s in r.steps if s.status != 0]
    assert len(failed) <= Continuation().max_failures
    assert all(s.iterations <= 30 for s in r.steps)
    if r.converged:
        assert r.self_intersections > 0
        assert any(issubclass(w.category, SelfIntersectionWarning) for w in caught)


def test_an_equilibrium_that_passes_through_itself_is_flagged():
    """A strip whose growth asks for an arc of 1.3 full turns converges (the energy has no
    contact) to a state that passes through itself: solve() must say so."""
    import math

    from jaxmorph.mesh.intersection import SelfIntersectionWarning
    from jaxmorph.mesh.overlap import solid_self_intersections
    from jaxmorph.scenarios.verification import strip_arc_problem

    mesh, p, exact = strip_arc_problem(32, 2, "tri6", kappa=2 * math.pi * 1.3)
    assert len(solid_self_intersections(mesh.points, mesh.cells, exact - mesh.points)) > 0
    with pytest.warns(SelfIntersectionWarning, match="passes through itself"):
        r = solve(p)
    assert r.self_intersections > 0
    mesh, p, _ = strip_arc_problem(16, 2, "tri6", kappa=math.pi)
    assert solve(p).self_intersections == 0


def test_lagged_factor_newton_reaches_the_same_equilibrium_with_fewer_factorisations():
    from jaxmorph.solve import NewtonOptions

    p = bilayer(1.06)
    exact = solve(p)
    backend = p.pattern.solver("auto")
    f0 = backend.factorizations
    lagged = solve(p, opts=NewtonOptions(forcing=1e-2))
    n_lagged = backend.factorizations - f0
    assert lagged.converged and n_lagged < lagged.iterations  # some directions reused held factors
    assert np.abs(lagged.u - exact.u).max() <= 1e-8 * np.abs(exact.u).max()
