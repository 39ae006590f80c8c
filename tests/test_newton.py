"""Newton: quadratic convergence, continuation with step cutting, clear failures."""

import math

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import fix, symmetry
from jaxmorph.errors import ConvergenceError
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import unit_square
from jaxmorph.scenarios.verification import strip_arc_problem
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, newton, solve


def test_quadratic_convergence_shows_in_residual_history():
    mesh, p, _ = strip_arc_problem(8, 1, "tri6", kappa=1.0)
    r = solve(p, steps=1, predictor=False)  # one plain Newton solve from the flat strip
    res = np.array(r.residual_history())
    assert r.converged and res[-1] <= 1e-10 * res[0]
    # in the last steps before round-off, r_{k+1} ≈ C r_k²: the order log(r_{k+1}/r_k)/log(r_k/r_{k-1}) ≈ 2
    tail = res[res > 1e-13 * res[0]]
    orders = np.log(tail[2:] / tail[1:-1]) / np.log(tail[1:-1] / tail[:-2])
    assert orders[-1] > 1.7, (res, orders)


def test_large_growth_needs_continuation_cuts_and_still_converges():
    """A strip asked to curl into a full circle cannot be reached in one Newton solve from flat:
    continuation must cut the step, and the result must still be the exact arc."""
    mesh, p, exact = strip_arc_problem(32, 2, "tri6", kappa=2 * math.pi * 0.9)
    r = solve(p, steps=1, opts=NewtonOptions(max_iter=12))
    rejected = [s for s in r.steps if s.status != 0]
    assert r.converged and rejected, [(s.t, s.status) for s in r.steps]
    err = np.abs(mesh.points + r.u - exact).max()
    assert err < 2e-3


def test_impossible_problem_raises_with_diagnostics_and_no_nan():
    """Pushing the left edge past the held right edge would invert the body: energy +inf, every
    step is cut until the minimum increment, then ConvergenceError carrying the history."""
    mesh = unit_square(4)
    bcs = [fix("left", 0, 2.0), fix("right", 0, 0.0), symmetry("bottom", 1)]
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), bcs)
    with pytest.raises(ConvergenceError, match="did not converge") as exc:
        solve(p, min_dt=1e-2)
    res = exc.value.result
    assert res is not None and not res.converged
    assert np.all(np.isfinite(res.u))
    assert res.steps and all(np.all(np.isfinite(s.residuals)) for s in res.steps)


def test_same_shapes_do_not_retrace():
    mesh = unit_square(4)
    bcs = [symmetry("left", 0), symmetry("bottom", 1)]
    p1 = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), bcs, stretches=[1.2, 1.0, 1.0])
    p2 = solid_problem(mesh, NeoHookean.from_E_nu(2.0, 0.2), bcs, stretches=[0.9, 1.1, 1.0])
    u0 = np.zeros(p1.n_free)
    newton(p1, u0, np.float64(1.0))
    n0 = newton._cached._cache_size()
    u, info = newton(p2, u0, np.float64(0.5))
    assert newton._cached._cache_size() == n0
    assert int(info["status"]) == 0
