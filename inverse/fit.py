"""Fitting stretch ratios to targets by gradients through the equilibrium.

Optimisers: ``adam`` and ``lbfgs`` (optax; L-BFGS directions with a backtracking Armijo search),
and ``gauss-newton`` (Levenberg–Marquardt on the weighted residuals, with the
Jacobian from forward-mode implicit derivatives — for a handful of parameters the cheapest).
Multi-start runs every initial guess and keeps the best. The report includes the Gauss–Newton
view of identifiability: the singular values of the weighted residual Jacobian at the optimum
and the parameter directions (in log λ) they belong to; a near-zero singular value marks a
combination of parameters the data do not determine.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxmorph.inverse.params import COMPONENTS, StretchParams


class SolveCounter:
    """Counts forward equilibrium solves."""

    def __init__(self):
        self.n = 0

    def tick(self, *_):
        self.n += 1


def theta_from_z(params: StretchParams, model, z, group: str = "left"):
    lam = params.stretches(z)[group]
    return jnp.stack([lam[COMPONENTS.index(c)] for c in model.param_names])


def metric_residual(model, targets) -> Callable:
    """``(theta, u) -> weighted metric residuals`` for scalar targets, at the equilibrium ``u``
    (differentiable in theta through the implicit tangent at u)."""
    from jaxmorph.inverse.targets import weighted_residuals

    def f(theta, u):
        return weighted_residuals(model.metrics_at(theta, u), targets)

    return f


def shape_residual(model, points) -> Callable:
    """``(theta, u) -> Chamfer residuals`` of the deformed surface to ``points``."""
    from jaxmorph.inverse.targets import chamfer_residuals
    from jaxmorph.solve.implicit import at_equilibrium

    surf = jnp.asarray(model.surface_nodes)
    pts = jnp.asarray(points)

    def f(theta, u):
        x = model.deformed(theta, at_equilibrium(model.problem(theta), u, model.opts))
        return chamfer_residuals(x[surf], pts)

    return f


class WarmResidual:
    """``z ↦ r(z)`` for an optimiser, each forward solve path-followed from the last accepted
    equilibrium (the cold continuation is only the fallback inside the solve).

    :meth:`evaluate` solves at z and returns (residuals, u) — residuals NaN where the solve
    fails, so the optimiser backtracks; :meth:`accept` makes (z, u) the next start;
    :meth:`jacobian` and :meth:`value_and_grad` differentiate at a known equilibrium (implicit
    tangents, no new solve).
    """

    def __init__(self, model, params: StretchParams, residual_fn: Callable, group: str = "left",
                 counter: SolveCounter | None = None):
        self.model, self.params, self.group = model, params, group
        self.counter = counter or SolveCounter()
        self.anchor = None  # (theta, u) of the last accepted equilibrium
        self._anchor_is_last = False

        # compiled once per (model, residual, parameterisation): a second fit with the same
        # residual function reuses them
        cache = model.__dict__.setdefault("_fit_compiled", {})
        key = (residual_fn, repr(params), group)
        if key not in cache:
            def r(z, u):
                return residual_fn(theta_from_z(params, model, z, group), u)

            cache[key] = (jax.jit(r), jax.jit(jax.jacfwd(r)),
                          jax.jit(jax.value_and_grad(lambda z, u: 0.5 * jnp.sum(r(z, u) ** 2))))
        self._r, self._jac, self._vg = cache[key]

    def theta(self, z):
        return theta_from_z(self.params, self.model, jnp.asarray(z), self.group)

    def evaluate(self, z):
        theta = self.theta(z)
        start = (None, None) if self.anchor is None else self.anchor
        # after an accepted evaluation the anchor is the last solve: its factors are held
        u, status = self.model.solve(theta, *start, fresh=self._anchor_is_last)
        self._anchor_is_last = False
        self.counter.tick()
        if not bool(status.converged):
            return jnp.full_like(self._r(z, u), jnp.nan), u
        return self._r(z, u), u

    def accept(self, z, u):
        # accept() follows the evaluation of z, so the anchor is the last solve only if no other
        # evaluation came in between (callers accept right after evaluating)
        self.anchor = (self.theta(z), u)
        self._anchor_is_last = True

    def jacobian(self, z, u):
        return self._jac(z, u)

    def value_and_grad(self, z, u):
        return self._vg(z, u)


def _identifiability(J: np.ndarray, names: Sequence[str], weak_std: float = 0.1, rel_tol: float = 1e-12,
                     component_tol: float = 0.1) -> dict:
    """The linearised (Gauss–Newton) posterior of the fit from ``J``, the Jacobian of the weighted
    residuals (value − target)/σ w.r.t. z = log λ, with J = U S Vᵀ.

    Along the direction v_i (a row of ``directions``) the posterior standard deviation is 1/s_i
    (in log λ). A direction is *undetermined* if s_i ≤ ``rel_tol``·s_max or i ≥ the number of data
    (more parameters than data), *weak* if it is determined but 1/s_i > ``weak_std``. The
    covariance is the pseudo-inverse (J^T J)^+ over the determined directions, so one flat
    direction never removes every parameter's uncertainty; ``std_log_lambda`` (per parameter) is
    its diagonal and says nothing about the undetermined directions — ``determined`` (per
    parameter) is False where the parameter has a component > ``component_tol`` in the
    undetermined subspace (the norm of its projection, independent of the basis chosen there).

    Keys: names, singular_values (of J, min(data, params) of them), relative, directions (every
    right singular vector, name -> component, largest component positive; those past
    ``singular_values`` have s = 0), direction_std_log_lambda (1/s_i, None where undetermined),
    undetermined_directions (name -> component), weak_directions (direction, singular_value,
    std_log_lambda), covariance_log_lambda, std_log_lambda, determined, weak_std.
    """
    names = list(names)
    n = len(names)
    J = np.asarray(J, dtype=np.float64).reshape(-1, n)
    out = dict(names=names, weak_std=weak_std)
    if not np.all(np.isfinite(J)):
        out.update(singular_values=None, relative=None, directions=None, direction_std_log_lambda=None,
                   undetermined_directions=[dict(zip(names, row)) for row in np.eye(n).tolist()],
                   weak_directions=[], covariance_log_lambda=None, std_log_lambda=[None] * n,
                   determined=[False] * n, note="the residual Jacobian is not finite at the fit")
        return out
    _, s, Vt = np.linalg.svd(J, full_matrices=True)
    big = np.argmax(np.abs(Vt), axis=1)
    sign = np.where(Vt[np.arange(n), big] < 0, -1.0, 1.0)
    Vt = Vt * sign[:, None]
    smax = float(s.max()) if s.size else 0.0
    sv = np.zeros(n)
    sv[: s.size] = s
    det = (sv > rel_tol * smax) & (sv > 0)
    inv = np.where(det, 1.0 / np.where(det, sv, 1.0), 0.0)
    cov = (Vt.T * inv ** 2) @ Vt
    null = Vt[~det]
    in_null = np.sqrt(np.sum(null ** 2, axis=0)) if null.size else np.zeros(n)
    out.update(singular_values=s.tolist(), relative=(s / smax).tolist() if smax > 0 else [0.0] * s.size,
               directions=[dict(zip(names, v)) for v in Vt.tolist()],
               direction_std_log_lambda=[float(inv[i]) if det[i] else None for i in range(n)],
               undetermined_directions=[dict(zip(names, v)) for v in null.tolist()],
               weak_directions=[dict(direction=dict(zip(names, Vt[i].tolist())), singular_value=float(sv[i]),
                                     std_log_lambda=float(inv[i])) for i in range(n) if det[i] and inv[i] > weak_std],
               covariance_log_lambda=cov.tolist(), std_log_lambda=np.sqrt(np.diag(cov)).tolist(),
               determined=[bool(c <= component_tol) for c in in_null])
    return out


def _loss(res) -> float:
    res = np.asarray(res)
    return 0.5 * float(res @ res) if np.all(np.isfinite(res)) else np.inf


def _start(w: WarmResidual, z0, history):
    """The first evaluation of a fit: (z, residual, equilibrium, loss), accepted as the warm start
    and recorded in ``history``; None where the forward solve fails there."""
    z = jnp.asarray(z0)
    res, u = w.evaluate(z)
    loss = _loss(res)
    if not np.isfinite(loss):
        return None
    w.accept(z, u)
    history.append(loss)
    return z, res, u, loss


_FAILED_START = "forward solve failed at the start"


def _gauss_newton(w: WarmResidual, z0, max_steps, tol, history, mu0=1e-2, progress=None, max_step=0.15,
                  ftol=1e-6, xtol=1e-7):
    """Levenberg-damped Gauss–Newton on ½‖r(z)‖². Stops at ``loss ≤ tol``, after two accepted
    steps in a row that lower the loss by less than ``ftol`` (relative) — the misfit's floor, e.g.
    a mesh mismatch between target and model — or a step shorter than ``xtol`` (in z, log λ), or
    when no damping gives a decrease. Returns (z, loss, reason)."""
    first = _start(w, z0, history)
    if first is None:
        return jnp.asarray(z0), np.inf, _FAILED_START
    z, res, u, loss = first
    mu = mu0
    reason, flat = "max_steps", 0
    for _ in range(max_steps):
        if loss <= tol:
            reason = "tol"
            break
        J = np.asarray(w.jacobian(z, u))
        g = J.T @ np.asarray(res)
        A = J.T @ J
        accepted = False
        for _ in range(12):
            # Levenberg damping with an isotropic scale (not Marquardt's diag(JᵀJ)): directions
            # the data do not see (JᵀJ singular when parameters outnumber data) then get the
            # minimum-norm step instead of a cheap, huge one
            D = np.full(A.shape[0], np.trace(A) / A.shape[0] + 1e-300)
            step = -np.linalg.solve(A + mu * np.diag(D), g)
            # trust region: at most 0.15 in log λ per step, so that a far Gauss-Newton step
            # cannot send the forward solve into a region where continuation must crawl
            sn = float(np.linalg.norm(step))
            if sn > max_step:
                step = step * (max_step / sn)
            zn = z + step
            rn, un = w.evaluate(zn)
            ln = _loss(rn)
            if ln < loss:
                flat = flat + 1 if loss - ln <= ftol * loss else 0
                z, res, u, loss, mu = zn, rn, un, ln, max(mu / 3, 1e-9)
                w.accept(z, u)
                accepted = True
                break
            mu *= 4
        history.append(loss)
        if progress:
            progress(f"[fit]   step {len(history) - 1}: loss {loss:.3e} (damping {mu:.1e})")
        if not accepted:
            reason = "no decrease"
            break
        if np.linalg.norm(step) < xtol:
            reason = "xtol"
            break
        if flat >= 2:
            reason = "ftol"
            break
    else:
        if loss <= tol:
            reason = "tol"
    return z, loss, reason


def _optax(w: WarmResidual, z0, method, max_steps, tol, history, lr, gtol=1e-10, progress=None):
    """Adam, or L-BFGS directions (optax's ``scale_by_lbfgs``) with a backtracking Armijo search.
    Every loss evaluation is a warm-started solve; gradients are implicit adjoints at the known
    equilibrium. Returns (best z, its loss, reason): Adam's iterates are not monotone, so the best
    one seen is returned, not the last."""
    opt = optax.adam(lr) if method == "adam" else optax.scale_by_lbfgs()
    first = _start(w, z0, history)
    if first is None:
        return jnp.asarray(z0), np.inf, _FAILED_START
    z, _, u, v = first
    _, g = w.value_and_grad(z, u)
    state = opt.init(z)
    best = (z, v)
    reason = "max_steps"
    for _ in range(max_steps):
        if v <= tol:
            reason = "tol"
            break
        if float(jnp.linalg.norm(g)) <= gtol:
            reason = "gtol"
            break
        upd, state = opt.update(g, state, z)
        if method == "adam":
            zn = optax.apply_updates(z, upd)
            rn, un = w.evaluate(zn)
            vn = _loss(rn)
            if not np.isfinite(vn):
                reason = "forward solve failed"
                break
        else:
            d = -upd  # scale_by_lbfgs returns H·g (descent is its negative)
            # the first L-BFGS direction is the raw gradient: cap steps at 0.1 in log λ (10 %) so
            # it cannot jump to another branch of a non-convex misfit
            dn = float(jnp.linalg.norm(d))
            if dn > 0.1:
                d = d * (0.1 / dn)
            slope = float(jnp.dot(g, d))
            if not slope < 0:
                d, slope = -g, -float(jnp.dot(g, g))
            a = 1.0
            for _ in range(20):
                zn = z + a * d
                rn, un = w.evaluate(zn)
                vn = _loss(rn)
                if np.isfinite(vn) and vn <= v + 1e-4 * a * slope:
                    break
                a *= 0.5
            else:
                reason = "line search failed"
                break
        z, u, v = zn, un, vn
        w.accept(z, u)
        _, g = w.value_and_grad(z, u)
        history.append(v)
        if v < best[1]:
            best = (z, v)
        if progress:
            progress(f"[fit]   step {len(history) - 1}: loss {v:.3e}")
    else:
        if v <= tol:
            reason = "tol"
    return best[0], best[1], reason


#: why a fit stopped, and whether that counts as converged
CONVERGED_STOPS = {"tol", "ftol", "xtol", "gtol"}


def fit(model, params: StretchParams, residual_fn: Callable, initial: Sequence[dict] | None = None,
        method: str = "gauss-newton", max_steps: int = 50, tol: float = 1e-24, lr: float = 0.02,
        group: str = "left", progress=print, ftol: float = 1e-6) -> dict:
    """Fit ``params`` of ``model`` minimising ½‖r‖², ``r = residual_fn(theta, u)`` at the
    equilibrium u (see :func:`metric_residual`, :func:`shape_residual`).

    ``tol``: stop when the loss is below it (1e-24: clean data are fitted down to the solver's
    accuracy, ~1e-10 relative in each metric; a misfit floor stops on ``ftol`` instead).
    ``initial``: list of starting stretch dicts (group -> triple), default λ = 1. ``ftol``:
    Gauss–Newton stops after two steps in a row that lower the loss by less than this fraction.
    ``lr``: Adam's learning rate. Each forward solve is warm-started from the last accepted
    iterate. Returns the report of the best start plus every start's summary (``stop``: which
    test stopped it; ``converged``: whether that is a convergence test rather than a limit).
    """
    if method not in ("gauss-newton", "adam", "lbfgs"):
        raise ValueError(f"unknown method {method!r}; use gauss-newton, adam or lbfgs")
    initial = list(initial or [{group: (1.0, 1.0, 1.0)}])
    counter = SolveCounter()
    w = WarmResidual(model, params, residual_fn, group, counter)
    runs = []
    for k, start in enumerate(initial):
        w.anchor = None  # each start begins cold
        z0 = params.z_from(start)
        hist: list[float] = []
        n0 = counter.n
        t0 = time.perf_counter()
        if method == "gauss-newton":
            z, loss, stop = _gauss_newton(w, z0, max_steps, tol, hist, progress=progress, ftol=ftol)
        else:
            z, loss, stop = _optax(w, z0, method, max_steps, tol, hist, lr, progress=progress)
        sec = time.perf_counter() - t0
        lam = {g: np.asarray(v).tolist() for g, v in params.stretches(z).items()}
        runs.append(dict(start=start, z=np.asarray(z).tolist(), stretches=lam, loss=loss, loss_history=hist,
                         solver_calls=counter.n - n0, seconds=sec, stop=stop, converged=stop in CONVERGED_STOPS))
        if progress:
            progress(f"[fit] start {k + 1}/{len(initial)} {method}: loss {loss:.3e} after {len(hist)} steps ({stop}), "
                     f"{counter.n - n0} solves, {sec:.1f} s; λ = {lam}")
    best = min(runs, key=lambda d: d["loss"] if np.isfinite(d["loss"]) else np.inf)
    z = jnp.asarray(best["z"])
    w.anchor = None
    res, u = w.evaluate(z)
    J = np.asarray(w.jacobian(z, u))
    final_metrics = {k: float(v) for k, v in model.metrics_at(w.theta(z), u).items()}
    return dict(method=method, params=params.names, best=best, runs=runs, metrics=final_metrics,
                residuals=np.asarray(res).tolist(), identifiability=_identifiability(J, params.names),
                total_solver_calls=counter.n, total_seconds=sum(d["seconds"] for d in runs),
                converged=best["converged"])

