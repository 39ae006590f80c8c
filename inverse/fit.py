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

from inverse.params import COMPONENTS, StretchParams


class SolveCounter:
    """Counts forward equilibrium evaluations (also those inside jitted line searches)."""

    def __init__(self):
        self.n = 0

    def tick(self, *_):
        self.n += 1


def theta_from_z(params: StretchParams, model, z, group: str = "left"):
    lam = params.stretches(z)[group]
    return jnp.stack([lam[COMPONENTS.index(c)] for c in model.param_names])


def metric_residual(model, targets) -> Callable:
    """``theta -> (weighted metric residuals, converged)`` for scalar targets."""
    from inverse.targets import weighted_residuals

    def f(theta):
        m = model.metrics(theta)
        return weighted_residuals(m, targets), m["ok"]

    return f


def shape_residual(model, points) -> Callable:
    """``theta -> (Chamfer residuals of the deformed surface to ``points``, converged)``."""
    from inverse.targets import chamfer_residuals

    surf = jnp.asarray(model.surface_nodes)
    pts = jnp.asarray(points)

    def f(theta):
        x, ok = model.state(theta)
        return chamfer_residuals(x[surf], pts), ok

    return f


def make_residual(model, params: StretchParams, residual_fn: Callable, counter: SolveCounter | None = None,
                  group: str = "left") -> Callable:
    """``z -> residual vector``; NaN where the forward solve fails (the optimiser backtracks)."""
    def r(z):
        if counter is not None:
            jax.debug.callback(counter.tick)
        res, ok = residual_fn(theta_from_z(params, model, z, group))
        return jnp.where(ok, res, jnp.nan)

    return r


def _identifiability(J: np.ndarray, names: Sequence[str]) -> dict:
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    smax = s.max() if s.size else 0.0
    out = dict(singular_values=s.tolist(), directions=[dict(zip(names, v.tolist())) for v in Vt],
               relative=(s / smax).tolist() if smax > 0 else [])
    undetermined = [dict(zip(names, Vt[i].tolist())) for i in range(len(s)) if s[i] <= 1e-6 * smax]
    # directions not reached by J at all (more parameters than data)
    if J.shape[1] > J.shape[0]:
        _, _, Vfull = np.linalg.svd(J, full_matrices=True)
        undetermined += [dict(zip(names, v.tolist())) for v in Vfull[J.shape[0]:]]
    out["undetermined_directions"] = undetermined
    JtJ = J.T @ J
    try:
        cov = np.linalg.inv(JtJ) if np.linalg.cond(JtJ) < 1e12 else None
    except np.linalg.LinAlgError:
        cov = None
    out["covariance_log_lambda"] = None if cov is None else cov.tolist()
    out["std_log_lambda"] = None if cov is None else np.sqrt(np.diag(cov)).tolist()
    return out


def _gauss_newton(r, z0, max_steps, tol, history, mu0=1e-2, progress=None, max_step=0.15, ftol=1e-6,
                  xtol=1e-7):
    """Levenberg-damped Gauss–Newton on ½‖r(z)‖². Stops at ``loss ≤ tol``, after two accepted
    steps in a row that lower the loss by less than ``ftol`` (relative) — the misfit's floor, e.g.
    a mesh mismatch between target and model — or a step shorter than ``xtol`` (in z, log λ), or
    when no damping gives a decrease. Returns (z, loss, reason)."""
    jac = jax.jit(jax.jacfwd(r))
    rf = jax.jit(r)
    z = jnp.asarray(z0)
    res = rf(z)
    loss = 0.5 * float(res @ res)
    history.append(loss)
    mu = mu0
    reason, flat = "max_steps", 0
    for _ in range(max_steps):
        if loss <= tol:
            reason = "tol"
            break
        J = np.asarray(jac(z))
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
            rn = rf(zn)
            ln = 0.5 * float(rn @ rn) if bool(jnp.all(jnp.isfinite(rn))) else np.inf
            if ln < loss:
                flat = flat + 1 if loss - ln <= ftol * loss else 0
                z, res, loss, mu = zn, rn, ln, max(mu / 3, 1e-9)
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
    return z, loss, reason


def _optax(r, z0, method, max_steps, tol, history, lr):
    """Adam, or L-BFGS directions (optax's ``scale_by_lbfgs``) with a backtracking Armijo search
    on the jitted loss. The line search runs in Python so that only the loss and its gradient are
    compiled (optax's jitted zoom search would compile the equilibrium many times over)."""
    loss_fn = jax.jit(lambda z: 0.5 * jnp.sum(r(z) ** 2))
    vg = jax.jit(jax.value_and_grad(lambda z: 0.5 * jnp.sum(r(z) ** 2)))
    opt = optax.adam(lr) if method == "adam" else optax.scale_by_lbfgs()
    z = jnp.asarray(z0)
    state = opt.init(z)
    v, g = vg(z)
    v = float(v)
    history.append(v)
    for _ in range(max_steps):
        if not np.isfinite(v) or v <= tol:
            break
        upd, state = opt.update(g, state, z)
        if method == "adam":
            z = optax.apply_updates(z, upd)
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
                vn = float(loss_fn(z + a * d))
                if np.isfinite(vn) and vn <= v + 1e-4 * a * slope:
                    break
                a *= 0.5
            else:
                break
            z = z + a * d
        v, g = vg(z)
        v = float(v)
        history.append(v)
    return z, v


def fit(model, params: StretchParams, residual_fn: Callable, initial: Sequence[dict] | None = None,
        method: str = "gauss-newton", max_steps: int = 50, tol: float = 1e-14, lr: float = 0.02,
        group: str = "left", progress=print, ftol: float = 1e-6) -> dict:
    """Fit ``params`` of ``model`` minimising ½‖r‖², ``(r, ok) = residual_fn(theta)`` (see
    :func:`metric_residual`, :func:`shape_residual`).

    ``initial``: list of starting stretch dicts (group -> triple), default λ = 1. ``ftol``:
    Gauss–Newton stops after two steps in a row that lower the loss by less than this fraction.
    Returns the report of the best start plus every start's summary (``stop``: why it stopped).
    """
    if method not in ("gauss-newton", "adam", "lbfgs"):
        raise ValueError(f"unknown method {method!r}; use gauss-newton, adam or lbfgs")
    initial = list(initial or [{group: (1.0, 1.0, 1.0)}])
    counter = SolveCounter()
    r = make_residual(model, params, residual_fn, counter, group)
    runs = []
    for k, start in enumerate(initial):
        z0 = params.z_from(start)
        hist: list[float] = []
        n0 = counter.n
        t0 = time.perf_counter()
        if method == "gauss-newton":
            z, loss, stop = _gauss_newton(r, z0, max_steps, tol, hist, progress=progress, ftol=ftol)
        else:
            z, loss = _optax(r, z0, method, max_steps, tol, hist, lr)
            stop = "tol" if loss <= tol else "max_steps or no decrease"
        sec = time.perf_counter() - t0
        lam = {g: np.asarray(v).tolist() for g, v in params.stretches(z).items()}
        runs.append(dict(start=start, z=np.asarray(z).tolist(), stretches=lam, loss=loss, loss_history=hist,
                         solver_calls=counter.n - n0, seconds=sec, stop=stop))
        if progress:
            progress(f"[fit] start {k + 1}/{len(initial)} {method}: loss {loss:.3e} after {len(hist)} steps ({stop}), "
                     f"{counter.n - n0} solves, {sec:.1f} s; λ = {lam}")
    best = min(runs, key=lambda d: d["loss"] if np.isfinite(d["loss"]) else np.inf)
    z = jnp.asarray(best["z"])
    J = np.asarray(jax.jit(jax.jacfwd(r))(z))
    final_metrics = {k: float(v) for k, v in model.metrics(theta_from_z(params, model, z, group)).items()}
    return dict(method=method, params=params.names, best=best, runs=runs, metrics=final_metrics,
                identifiability=_identifiability(J, params.names), total_solver_calls=counter.n,
                total_seconds=sum(d["seconds"] for d in runs))
