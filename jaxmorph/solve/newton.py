"""Newton's method inside JIT, with an energy line search.

One Newton solve at a fixed continuation parameter ``t`` (:func:`newton`) is a
``lax.while_loop`` whose body assembles the tangent, solves through the one linear-solve path
(:func:`jaxmorph.solve.linear_solve.linear_solve`) and backtracks on the energy. Continuation in
``t`` — the route from the undeformed body or from a nearby equilibrium to the solution — is
:mod:`jaxmorph.solve.continuation`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxmorph.solve.linear_solve import linear_solve
from jaxmorph.solve.solvers import Auto, LinearSolver

#: status codes of one Newton solve
CONVERGED, MAX_ITER, LINE_SEARCH_FAILED, NOT_FINITE, STAGNATED = 0, 1, 2, 3, 4
STATUS_TEXT = {CONVERGED: "converged", MAX_ITER: "maximum Newton iterations reached",
               LINE_SEARCH_FAILED: "line search found no energy decrease",
               NOT_FINITE: "non-finite energy, residual or Newton direction (singular tangent: "
                           "is a rigid-body motion left unconstrained?)",
               STAGNATED: "the residual stopped decreasing (no new minimum in stall_iterations iterations, "
                          "or not halved in progress_window iterations)"}


class NewtonOptions(eqx.Module):
    """Tolerances and limits.

    Converged when ``‖r‖ ≤ max(rtol·‖r₀‖, atol)`` (‖r₀‖ at the start of the step; ``atol`` defaults
    to ``atol_scale`` × a typical nodal force of the problem).
    """

    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float | None = eqx.field(static=True, default=None)
    atol_scale: float = eqx.field(static=True, default=1e-13)
    max_iter: int = eqx.field(static=True, default=30)
    max_backtracks: int = eqx.field(static=True, default=40)
    c1: float = eqx.field(static=True, default=1e-4)
    #: give up on a solve whose residual has not reached a new minimum (below 0.99 × the best so
    #: far) for this many iterations — it is circling, not converging; continuation then cuts
    #: the step instead of spending max_iter iterations
    stall_iterations: int = eqx.field(static=True, default=6)
    #: ... and one that after ``progress_window`` iterations has not brought the residual below
    #: ``progress_ratio`` × its start (None: no such test)
    progress_window: int | None = eqx.field(static=True, default=8)
    progress_ratio: float = eqx.field(static=True, default=0.5)
    #: a :class:`~jaxmorph.solve.solvers.LinearSolver` (default :class:`Auto`: the fastest
    #: installed direct solver; :class:`CG`: JAX-native), or its name as a shorthand
    linear_solver: LinearSolver | str = eqx.field(static=True, default=Auto())
    #: inexact Newton with lagged factors: solve each direction to the relative residual
    #: ``min(forcing, ‖r‖/r_ref)`` by refinement with the factors already held (from the last
    #: iterate, step or nearby solve), refactorising only when that fails. The outer test is
    #: unchanged. Off (``None``, a factorisation per iteration) by default: on 2 cores it halved
    #: the factorisations of warm sweep points but not their time, and slowed the beam 1.6x
    #: (benchmarks/README.md, "lagged factors").
    forcing: float | None = eqx.field(static=True, default=None)
    #: the relative residual each Newton direction is solved to from fresh factors (``None``:
    #: working precision). Newton's own test sets the final accuracy; a direction accurate to
    #: 1e-8 costs one refinement step of the float32 factors instead of 3-4 and changes no
    #: iteration count (benchmarks/README.md, "Newton directions").
    direction_rtol: float | None = eqx.field(static=True, default=1e-8)


@eqx.filter_jit
def newton(problem, u0, t, opts: NewtonOptions = NewtonOptions(), r_ref=None):
    """Minimise ``problem.energy(·, t)`` from ``u0`` (free DOFs).

    Converged when ``‖r‖ ≤ max(rtol · r_ref, atol)``; ``r_ref`` defaults to the starting residual
    ``‖r(u0)‖``. Continuation passes the residual of the undeformed body at full growth, so that
    a solve started close to the answer (a warm start, a good predictor) stops at the same
    accuracy as one from far away instead of chasing ``rtol`` times a tiny start.

    Returns ``(u, info)`` with info = dict(status, iterations, residuals (max_iter+1,), energy,
    steps (max_iter,) line-search step lengths); unused history entries are NaN.
    """
    t = jnp.asarray(t, jnp.float64)
    atol = opts.atol if opts.atol is not None else opts.atol_scale * problem.force_scale()
    f = lambda u: problem.energy(u, t)
    value_and_grad = jax.value_and_grad(f)
    e_scale = problem.energy_scale()
    E0, g0 = value_and_grad(u0)
    r0 = jnp.linalg.norm(g0)
    r_scale = r0 if r_ref is None else r_ref
    tol = jnp.maximum(opts.rtol * r_scale, atol)
    n = opts.max_iter
    hist = jnp.full(n + 1, jnp.nan).at[0].set(r0)
    steps = jnp.full(n, jnp.nan)
    status0 = jnp.where(jnp.isfinite(E0) & jnp.isfinite(r0), jnp.where(r0 <= tol, CONVERGED, -1), NOT_FINITE)

    def cond(s):
        return s["status"] < 0

    def body(s):
        u, E, g, k = s["u"], s["E"], s["g"], s["k"]
        data = problem.hessian_values(u, t)
        if opts.forcing is None:
            d = linear_solve(problem.pattern, opts.linear_solver, data, -g, accuracy=opts.direction_rtol)
        else:
            # superlinear: the forcing term falls with the residual (Eisenstat–Walker-like)
            eta = jnp.clip(jnp.linalg.norm(g) / jnp.where(r_scale > 0, r_scale, 1.0), 1e-13, opts.forcing)
            d = linear_solve(problem.pattern, opts.linear_solver, data, -g, rtol=eta)
        slope = jnp.dot(g, d)
        # An indefinite tangent can give an ascent direction: fall back to steepest descent
        # scaled to the Newton step's length.
        d_finite = jnp.all(jnp.isfinite(d))
        d = jnp.where(d_finite, d, 0.0)
        bad = ~(slope < 0)
        dsd = -g * (jnp.linalg.norm(d) / jnp.maximum(jnp.linalg.norm(g), 1e-300))
        d = jnp.where(bad, dsd, d)
        slope = jnp.where(bad, jnp.dot(g, d), slope)
        gnorm = jnp.linalg.norm(g)

        def ls_cond(ls):
            return ~ls["ok"] & (ls["j"] < opts.max_backtracks)

        def ls_body(ls):
            a = ls["a"]
            un = u + a * d
            En, gn = value_and_grad(un)
            finite = jnp.isfinite(En) & jnp.all(jnp.isfinite(gn))
            armijo = En <= E + opts.c1 * a * slope
            # Near the solution energy differences drown in round-off; then accept a step that
            # reduces the residual instead.
            roundoff = (jnp.abs(En - E) <= 1e-12 * (jnp.abs(E) + e_scale)) & (jnp.linalg.norm(gn) < gnorm)
            ok = finite & (armijo | roundoff)
            return dict(a=jnp.where(ok, a, 0.5 * a), j=ls["j"] + 1, ok=ok, u=un, E=En, g=gn)

        ls = jax.lax.while_loop(ls_cond, ls_body, dict(a=jnp.asarray(1.0), j=0, ok=False, u=u, E=E, g=g))
        ok = ls["ok"]
        un = jnp.where(ok, ls["u"], u)
        En = jnp.where(ok, ls["E"], E)
        gn = jnp.where(ok, ls["g"], g)
        rn = jnp.linalg.norm(gn)
        k1 = k + 1
        better = rn < 0.99 * s["best"]
        since = jnp.where(better, 0, s["since"] + 1)
        best = jnp.where(better, rn, s["best"])
        slow = False if opts.progress_window is None else (k1 >= opts.progress_window) & (
            best > opts.progress_ratio * r0)
        status = jnp.where(~d_finite, NOT_FINITE, jnp.where(~ok, LINE_SEARCH_FAILED,
                           jnp.where(rn <= tol, CONVERGED, jnp.where(k1 >= n, MAX_ITER,
                                     jnp.where((since >= opts.stall_iterations) | slow, STAGNATED, -1)))))
        return dict(u=un, E=En, g=gn, k=k1, status=status, best=best, since=since,
                    hist=s["hist"].at[k1].set(jnp.where(ok, rn, jnp.nan)),
                    steps=s["steps"].at[k].set(jnp.where(ok, ls["a"], 0.0)))

    s = dict(u=u0, E=E0, g=g0, k=0, status=status0, hist=hist, steps=steps, best=r0, since=0)
    s = jax.lax.while_loop(cond, body, s)
    info = dict(status=s["status"], iterations=s["k"], residuals=s["hist"], energy=s["E"], steps=s["steps"],
                tol=tol)
    return s["u"], info
