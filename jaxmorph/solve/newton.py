"""Newton's method inside JIT, with an energy line search and growth continuation.

One Newton solve at a fixed continuation parameter ``t`` is a single compiled function
(:func:`newton`): a ``lax.while_loop`` whose body assembles the tangent, solves through the
linear-solver callback and backtracks on the energy. Growth continuation (:func:`solve`) drives
``t`` from 0 to 1 in Python, cutting the step when a Newton solve fails; every call reuses the same
compiled code because ``t`` is traced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ConvergenceError
from jaxmorph.solve.krylov import cg_solve
from jaxmorph.solve.linear import make_backend

#: status codes of one Newton solve
CONVERGED, MAX_ITER, LINE_SEARCH_FAILED, NOT_FINITE = 0, 1, 2, 3
STATUS_TEXT = {CONVERGED: "converged", MAX_ITER: "maximum Newton iterations reached",
               LINE_SEARCH_FAILED: "line search found no energy decrease",
               NOT_FINITE: "non-finite energy, residual or Newton direction (singular tangent: "
                           "is a rigid-body motion left unconstrained?)"}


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
    #: "auto" (fastest installed direct solver), a backend name, or "cg" (JAX-native)
    linear_solver: str = eqx.field(static=True, default="auto")


_BACKENDS: dict = {}


def host_solver(pattern, name: str):
    """The (cached) host backend for ``pattern``: one per pattern keeps its analysis/factors."""
    key = (pattern, name)
    if key not in _BACKENDS:
        _BACKENDS[key] = make_backend(name, pattern)
    return _BACKENDS[key]


def linear_solve(pattern, name: str, data, b):
    """``K(data)⁻¹ b``: the JAX-native CG for ``name == "cg"``, else a host direct solver through
    ``pure_callback`` (vmappable; a batch is solved sequentially on the host)."""
    if name == "cg":
        return cg_solve(pattern, data, b)

    def cb(data, b):
        be = host_solver(pattern, name)
        return be.solve(np.asarray(data), np.asarray(b)).astype(np.float64)

    return jax.pure_callback(cb, jax.ShapeDtypeStruct(b.shape, jnp.float64), data, b,
                             vmap_method="sequential")


@eqx.filter_jit
def newton(problem, u0, t, opts: NewtonOptions = NewtonOptions()):
    """Minimise ``problem.energy(·, t)`` from ``u0`` (free DOFs).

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
    tol = jnp.maximum(opts.rtol * r0, atol)
    n = opts.max_iter
    hist = jnp.full(n + 1, jnp.nan).at[0].set(r0)
    steps = jnp.full(n, jnp.nan)
    status0 = jnp.where(jnp.isfinite(E0) & jnp.isfinite(r0), jnp.where(r0 <= tol, CONVERGED, -1), NOT_FINITE)

    def cond(s):
        return s["status"] < 0

    def body(s):
        u, E, g, k = s["u"], s["E"], s["g"], s["k"]
        data = problem.hessian_values(u, t)
        d = linear_solve(problem.pattern, opts.linear_solver, data, -g)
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
        status = jnp.where(~d_finite, NOT_FINITE, jnp.where(~ok, LINE_SEARCH_FAILED,
                           jnp.where(rn <= tol, CONVERGED, jnp.where(k1 >= n, MAX_ITER, -1))))
        return dict(u=un, E=En, g=gn, k=k1, status=status,
                    hist=s["hist"].at[k1].set(jnp.where(ok, rn, jnp.nan)),
                    steps=s["steps"].at[k].set(jnp.where(ok, ls["a"], 0.0)))

    s = dict(u=u0, E=E0, g=g0, k=0, status=status0, hist=hist, steps=steps)
    s = jax.lax.while_loop(cond, body, s)
    info = dict(status=s["status"], iterations=s["k"], residuals=s["hist"], energy=s["E"], steps=s["steps"],
                tol=tol)
    return s["u"], info


@dataclass
class StepRecord:
    t: float
    status: int
    iterations: int
    residuals: list
    seconds: float


@dataclass
class SolveResult:
    """Outcome of :func:`solve`: the free DOFs, per-step Newton histories and timings."""

    u_free: np.ndarray
    u: np.ndarray  # (N, dim) nodal displacements
    converged: bool
    energy: float
    steps: list = field(default_factory=list)  # accepted and rejected StepRecords
    compile_seconds: float = 0.0
    solve_seconds: float = 0.0

    @property
    def iterations(self) -> int:
        """Newton iterations over all attempts (rejected continuation steps included)."""
        return int(sum(s.iterations for s in self.steps))

    @property
    def accepted(self) -> list:
        return [s for s in self.steps if s.status == CONVERGED]

    def residual_history(self) -> list:
        """Residual norms of the last (t = 1) Newton solve."""
        return self.accepted[-1].residuals if self.accepted else []

    def summary(self) -> dict:
        return dict(converged=self.converged, energy=self.energy, iterations=self.iterations,
                    continuation_steps=len(self.accepted), rejected_steps=len(self.steps) - len(self.accepted),
                    compile_seconds=self.compile_seconds, solve_seconds=self.solve_seconds,
                    steps=[vars(s) for s in self.steps])


@eqx.filter_jit
def tangent_predictor(problem, u, t, dt, opts: NewtonOptions = NewtonOptions()):
    """Euler predictor ``u + dt · du/dt`` with ``K du/dt = −∂r/∂t`` at the converged state (u, t),
    shortened until no element inverts (falls back to ``u`` if the tangent is singular)."""
    g_t = jax.jvp(lambda s: jax.grad(problem.energy)(u, s), (t,), (jnp.ones_like(t),))[1]
    d = linear_solve(problem.pattern, opts.linear_solver, problem.hessian_values(u, t), -g_t)
    d = jnp.where(jnp.all(jnp.isfinite(d)), d, 0.0)

    def bad(s):
        return (~jnp.isfinite(problem.energy(u + s * dt * d, t + dt))) & (s > 1e-3)

    s = jax.lax.while_loop(bad, lambda s: 0.5 * s, jnp.asarray(1.0))
    s = jnp.where(jnp.isfinite(problem.energy(u + s * dt * d, t + dt)), s, 0.0)
    return u + s * dt * d


def _record(t, info, seconds):
    k = int(info["iterations"])
    res = np.asarray(info["residuals"])[: k + 1]
    return StepRecord(t=float(t), status=int(info["status"]), iterations=k,
                      residuals=[float(x) for x in res], seconds=seconds)


def solve(problem, u0=None, opts: NewtonOptions = NewtonOptions(), steps: int = 1, min_dt: float = 1e-3,
          max_attempts: int = 200, progress=None, predictor: bool = False) -> SolveResult:
    """Equilibrium of ``problem`` at full growth by continuation in ``t`` (λ^t, prescribed u × t).

    Starts with ``1/steps`` increments; a failed Newton solve halves the increment (down to
    ``min_dt``), an easy one (≤ 5 iterations) lets it grow again. With ``predictor`` each Newton
    solve starts from the tangent (Euler) predictor instead of the last solution — worth it when
    the grown-but-undeformed state is prestressed and its tangent indefinite (a tube grown on one
    side: 112 → 10 iterations). Raises ConvergenceError (with the diagnostics in ``.result``) if
    t = 1 cannot be reached.
    """
    u = jnp.zeros(problem.n_free) if u0 is None else jnp.asarray(u0, jnp.float64)
    t, dt = 0.0, 1.0 / steps
    result = SolveResult(u_free=np.asarray(u), u=None, converged=False, energy=float("nan"))
    tic = time.perf_counter()
    first = True
    for _ in range(max_attempts):
        t_try = min(1.0, t + dt)
        t0 = time.perf_counter()
        # t as an array: a Python float would be a static argument and recompile at every step
        start = u
        if predictor:
            start = tangent_predictor(problem, u, jnp.asarray(t, jnp.float64), jnp.asarray(t_try - t, jnp.float64), opts)
        u_try, info = newton(problem, start, jnp.asarray(t_try, jnp.float64), opts)
        jax.block_until_ready(u_try)
        sec = time.perf_counter() - t0
        if first:  # the first call includes tracing and compilation (zero when cached)
            result.compile_seconds = sec
            first = False
        rec = _record(t_try, info, sec)
        result.steps.append(rec)
        if progress is not None:
            progress(rec)
        if rec.status == CONVERGED:
            u, t = u_try, t_try
            result.energy = float(info["energy"])
            if t >= 1.0:
                result.converged = True
                break
            if rec.iterations <= 5:
                dt = min(2 * dt, 1.0)
        else:
            dt = 0.5 * dt
            if dt < min_dt:
                break
    result.solve_seconds = time.perf_counter() - tic
    result.u_free = np.asarray(u)
    result.u = np.asarray(problem.full_displacement(u, t))
    if not result.converged:
        last = result.steps[-1]
        raise ConvergenceError(
            f"Newton solve did not converge: reached t = {t:.4g} of 1 after {len(result.steps)} attempts; "
            f"last attempt at t = {last.t:.4g}: {STATUS_TEXT.get(last.status, last.status)} after "
            f"{last.iterations} iterations, residual history {[f'{r:.2e}' for r in last.residuals[-6:]]}",
            result)
    return result
