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

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.identifiability import identifiability as _identifiability
from jaxmorph.inverse.identifiability import parameter_report
from jaxmorph.inverse.params import ParameterVector, parameter_vector


class SolveCounter:
    """Counts forward equilibrium solves."""

    def __init__(self):
        self.n = 0

    def tick(self, *_):
        self.n += 1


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

    if model.surface_nodes is None:
        raise ParameterError(f"a shape target needs a model with an outer surface; {type(model).__name__} has none")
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

    def __init__(self, model, params: ParameterVector, residual_fn: Callable, counter: SolveCounter | None = None):
        self.model, self.params = model, params
        self.counter = counter or SolveCounter()
        self.anchor = None  # (theta, u) of the last accepted equilibrium
        self._anchor_is_last = False

        # compiled once per (model set-up, residual, parameterisation): a second fit with the same
        # residual function reuses them
        cache = model.setup.memo.setdefault("fit_compiled", {})
        key = (residual_fn, params)
        if key not in cache:
            rj = eqx.filter_jit(lambda z, u: residual_fn(params.theta(z), u))
            cache[key] = (rj, eqx.filter_jit(jax.jacfwd(lambda z, u: residual_fn(params.theta(z), u))),
                          eqx.filter_jit(jax.value_and_grad(lambda z, u: 0.5 * jnp.sum(residual_fn(params.theta(z), u) ** 2))))
        self._r, self._jac, self._vg = cache[key]

    def theta(self, z):
        return self.params.theta(jnp.asarray(z))

    def evaluate(self, z):
        theta = self.theta(z)
        # after an accepted evaluation the anchor is the last solve: its factors are held
        u, status = self.model.solve(theta, self.anchor, fresh=self._anchor_is_last)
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
            # no damped step lowers the loss: stationary if even the undamped Gauss-Newton step
            # predicts a negligible decrease (the misfit floor of a target the model cannot meet)
            # — or at the noise floor (within 100x of tol: the forward solve's own accuracy)
            pred = 0.5 * float(g @ np.linalg.lstsq(A, g, rcond=None)[0])
            reason = "stationary" if pred <= 1e-10 * loss else "tol" if loss <= 100 * tol else "no decrease"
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
                reason = "tol" if v <= 100 * tol else "line search failed"  # at the noise floor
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
CONVERGED_STOPS = {"tol", "ftol", "xtol", "gtol", "stationary"}

#: the relative accuracy of a converged forward solve's measures (Newton stops at a relative
#: residual of 1e-10): a misfit below it is noise, and a fit that reaches it is exact
MEASURE_ACCURACY = 1e-9


def noise_floor(targets) -> float:
    """½‖r‖² of residuals at :data:`MEASURE_ACCURACY` of each metric target's value."""
    return 0.5 * float(sum((MEASURE_ACCURACY * max(abs(t.value), 1e-3) / t.sigma) ** 2 for t in targets))


def _as_residual(model, target):
    """(residual function, noise floor) of a target: metric Targets, a point cloud (M, d) or a
    function ``(theta, u) -> residuals``. The function is kept with the model's set-up, so that a
    second fit to the same target reuses its compiled residual, Jacobian and gradient programs."""
    import hashlib

    from jaxmorph.inverse.targets import Target

    if callable(target):
        return target, 0.0
    memo = model.setup.memo.setdefault("residuals", {})
    # models that share a set-up may differ in their defaults (Model.replace): part of the key
    defaults = tuple((k, np.asarray(v).tobytes()) for k, v in model.values.items())
    if isinstance(target, (list, tuple)) and target and all(isinstance(t, Target) for t in target):
        key = ("metrics", tuple(target), defaults)
        if key not in memo:
            memo[key] = metric_residual(model, list(target))
        return memo[key], noise_floor(target)
    pts = np.ascontiguousarray(np.asarray(target, dtype=float))
    if pts.ndim == 2 and pts.shape[0] > 0:
        scale = float(np.linalg.norm(np.ptp(pts, axis=0)))
        key = ("shape", pts.shape, hashlib.sha1(pts.tobytes()).hexdigest(), defaults)
        if key not in memo:
            memo[key] = shape_residual(model, pts)
        return memo[key], 0.5 * (MEASURE_ACCURACY * scale) ** 2
    raise ParameterError("target must be a list of metric Targets, a point cloud (M, dim) or a residual function")


def default_params(model) -> list[str]:
    """The stretch ratios of the model's default group if it has one, else every scalar parameter."""
    g = model.default_group
    if g is not None and all(f"{g}:{q}" in model.values for q in ("lR", "lh", "lz")):
        return [f"{g}:{q}" for q in ("lR", "lh", "lz")]
    return [n for n, v in model.parameters.items() if np.ndim(v) == 0]


def fit(model, target, params=None, start: dict | None = None, initial: Sequence[dict] | None = None,
        method: str = "gauss-newton", max_steps: int = 50, tol: float = 0.0, lr: float = 0.02,
        progress=print, ftol: float = 1e-6, volume_conserving: bool = False, bounds=None,
        arrays: dict | None = None) -> dict:
    """Fit the named parameters of ``model`` minimising ½‖r‖² at the equilibrium.

    Args:
        model: a :class:`jaxmorph.model.Model`; parameters not named keep its values.
        target: metric :class:`~jaxmorph.inverse.targets.Target` s, a point cloud (M, dim) of the
            outer surface (Chamfer distance) or a function ``(theta, u) -> residuals``.
        params: names (``"left:lR,lh,lz"``, ``["right:lz"]``; default :func:`default_params`).
        start: name → initial value (default the model's values); ``initial``: several such dicts
            (multi-start, the best kept).
        method: ``gauss-newton`` (Levenberg-damped; Jacobians by forward-mode implicit derivatives),
            ``lbfgs`` or ``adam`` (adjoint gradients); each forward solve warm-started from the last
            accepted iterate.
        tol: stop when the loss is below ``max(tol, the noise floor)`` (the measures' solver
            accuracy, :data:`MEASURE_ACCURACY`): an exact fit is converged.
        ftol: Gauss–Newton stops after two steps in a row that lower the loss by less than this
            fraction (the misfit floor).
        volume_conserving, bounds, arrays: see :func:`~jaxmorph.inverse.params.parameter_vector`.

    Returns a report: ``parameters`` (name → ``{value, std, determined}``, ``std`` None where the
    data do not determine it), ``converged``, the best start and every start's summary, the
    metrics at the fit, residuals and the Gauss–Newton identifiability analysis.
    """
    if method not in ("gauss-newton", "adam", "lbfgs"):
        raise ParameterError(f"unknown method {method!r}; use gauss-newton, adam or lbfgs")
    pv = parameter_vector(model, params if params is not None else default_params(model), volume_conserving,
                          bounds, arrays, values=start)
    residual_fn, floor = _as_residual(model, target)
    tol = max(float(tol), floor)
    starts = list(initial) if initial else [dict(start or {})]
    counter = SolveCounter()
    w = WarmResidual(model, pv, residual_fn, counter)
    runs = []
    for k, st in enumerate(starts):
        w.anchor = None  # each start begins cold
        z0 = pv.z_from({n: model.value(n, {**(start or {}), **st}) for n in pv.free})
        hist: list[float] = []
        n0 = counter.n
        t0 = time.perf_counter()
        if method == "gauss-newton":
            z, loss, stop = _gauss_newton(w, z0, max_steps, tol, hist, progress=progress, ftol=ftol)
        else:
            z, loss, stop = _optax(w, z0, method, max_steps, tol, hist, lr, progress=progress)
        sec = time.perf_counter() - t0
        vals = {n: np.asarray(v).tolist() for n, v in pv.theta(z).items()}
        runs.append(dict(start={n: np.asarray(v).tolist() for n, v in st.items()}, z=np.asarray(z).tolist(),
                         values=vals, loss=loss, loss_history=hist, solver_calls=counter.n - n0, seconds=sec,
                         stop=stop, converged=stop in CONVERGED_STOPS))
        if progress:
            progress(f"[fit] start {k + 1}/{len(starts)} {method}: loss {loss:.3e} after {len(hist)} steps ({stop}), "
                     f"{counter.n - n0} solves, {sec:.1f} s")
    best = min(runs, key=lambda d: d["loss"] if np.isfinite(d["loss"]) else np.inf)
    z = jnp.asarray(best["z"])
    w.anchor = None
    res, u = w.evaluate(z)
    J = np.asarray(w.jacobian(z, u))
    theta = w.theta(z)
    final_metrics = {k: float(v) for k, v in model.metrics_at(theta, u).items()}
    idf = _identifiability(J, pv.labels)
    return dict(method=method, params=list(pv.names), labels=pv.labels, best=best, runs=runs,
                parameters=parameter_report(pv, z, idf), metrics=final_metrics, residuals=np.asarray(res).tolist(),
                identifiability=idf, noise_floor=floor, total_solver_calls=counter.n,
                total_seconds=sum(d["seconds"] for d in runs), converged=bool(best["converged"]),
                equilibrium=np.asarray(u))
