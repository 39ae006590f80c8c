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
from typing import Sequence

import jax.numpy as jnp
import numpy as np
import optax

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.identifiability import identifiability as _identifiability
from jaxmorph.inverse.identifiability import parameter_report
from jaxmorph.inverse.params import parameter_vector
from jaxmorph.inverse.warm import SolveCounter, WarmResidual, metric_residual  # noqa: F401 (re-exported)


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
                  ftol=1e-6, xtol=1e-7, atol=0.0):
    """Levenberg-damped Gauss–Newton on ½‖r(z)‖². Stops at ``loss ≤ tol``, after two accepted
    steps in a row that lower the loss by less than ``ftol`` (relative) or ``atol`` (absolute: the
    loss's noise, e.g. 1e-3 of one χ² unit for residuals scaled by a measurement error) — the
    misfit's floor, e.g. a mesh mismatch between target and model, or noise — or a step shorter
    than ``xtol`` (in z, log λ), or when no damping gives a decrease. Returns (z, loss, reason)."""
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
                flat = flat + 1 if loss - ln <= max(ftol * loss, atol) else 0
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
            reason = ("stationary" if pred <= max(1e-10 * loss, atol) else "tol" if loss <= 100 * tol
                      else "no decrease")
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
            if not slope < 0:  # not a descent direction: the gradient's, capped alike
                d = -g * min(1.0, 0.1 / max(float(jnp.linalg.norm(g)), 1e-300))
                slope = float(jnp.dot(g, d))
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


def _as_residual(model, target, shape_options: dict | None = None):
    """(residual function, noise floor) of a target: metric Targets, a shape
    (:class:`~jaxmorph.inverse.shape.ShapeData`, or a point cloud (M, d)), a
    :class:`~jaxmorph.inverse.shape.ShapeResidual` or a function ``(theta, u) -> residuals``. The
    function is kept with the model's set-up, so that a second fit to the same target reuses its
    compiled residual, Jacobian and gradient programs."""
    from jaxmorph.inverse.shape import ShapeData, ShapeResidual, shape_data, shape_residual
    from jaxmorph.inverse.targets import Target

    if isinstance(target, ShapeResidual):
        return target, target.floor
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
    if not isinstance(target, ShapeData):
        pts = np.asarray(target, dtype=float) if not isinstance(target, (str, bytes)) else None
        if pts is None or pts.ndim != 2:
            raise ParameterError("target must be a list of metric Targets, a shape (ShapeData or a point cloud "
                                 "(M, dim)) or a residual function")
        target = shape_data(pts)
    res = shape_residual(model, target, **(shape_options or {}))
    return res, res.floor


def default_params(model) -> list[str]:
    """The stretch ratios of the model's default group if it has one, else every scalar parameter."""
    g = model.default_group
    if g is not None and all(f"{g}:{q}" in model.values for q in ("lR", "lh", "lz")):
        return [f"{g}:{q}" for q in ("lR", "lh", "lz")]
    return [n for n, v in model.parameters.items() if np.ndim(v) == 0]


def _align_extras(w: WarmResidual, z0, residual, progress=None, steps: int = 40):
    """The start of the extra coordinates (a shape target's pose) fitted with the model's
    parameters held at their start: one solve, then damped Gauss–Newton over the pose alone (no
    further solve), from the identity and from the centroid-matched translation, the better kept.
    Returns z0 with its pose part replaced (the solve is the fit's warm start)."""
    n = w.n
    z0 = np.asarray(z0, dtype=float)
    res, u = w.evaluate(jnp.asarray(z0))
    if not np.all(np.isfinite(np.asarray(res))):
        return z0
    w.accept(jnp.asarray(z0), u)
    starts = [z0.copy()]
    if hasattr(residual, "translation_start"):
        zt = z0.copy()
        zt[n:] = residual.translation_start(w.theta(z0), u)
        starts.append(zt)
    best = None
    for z in starts:
        loss = _loss(w.residual_at(z, u))
        mu = 1e-3
        for _ in range(steps):
            r = np.asarray(w.residual_at(z, u))
            J = np.asarray(w.jacobian_extra(z, u))
            g, A = J.T @ r, J.T @ J
            D = np.full(A.shape[0], np.trace(A) / max(A.shape[0], 1) + 1e-300)
            done = True
            for _ in range(10):
                zn = z.copy()
                zn[n:] = z[n:] - np.linalg.solve(A + mu * np.diag(D), g)
                ln = _loss(w.residual_at(zn, u))
                if ln < loss:
                    done = (loss - ln) <= 1e-9 * loss
                    z, loss, mu = zn, ln, max(mu / 3, 1e-9)
                    break
                mu *= 4
            if done:
                break
        if best is None or loss < best[1]:
            best = (z, loss)
    if progress:
        progress(f"[fit] pose aligned at the start values: loss {best[1]:.4g}")
    return best[0]


def fit(model, target, params=None, start: dict | None = None, initial: Sequence[dict] | None = None,
        method: str = "gauss-newton", max_steps: int = 50, tol: float = 0.0, lr: float = 0.02,
        progress=print, ftol: float = 1e-6, volume_conserving: bool = False, bounds=None,
        arrays: dict | None = None, shape: dict | None = None) -> dict:
    """Fit the named parameters of ``model`` minimising ½‖r‖² at the equilibrium.

    Args:
        model: a :class:`jaxmorph.model.Model`; parameters not named keep its values.
        target: metric :class:`~jaxmorph.inverse.targets.Target` s, a shape target
            (:class:`~jaxmorph.inverse.shape.ShapeData` or a point cloud (M, dim) of the outer
            surface), a :class:`~jaxmorph.inverse.shape.ShapeResidual` or a function
            ``(theta, u) -> residuals``.
        params: names (``"left:lR,lh,lz"``, ``["right:lz"]``; default :func:`default_params`).
        start: name → initial value (default the model's values); ``initial``: several such dicts
            (multi-start, the best kept).
        method: ``gauss-newton`` (Levenberg-damped; Jacobians by forward-mode implicit derivatives),
            ``lbfgs`` or ``adam`` (adjoint gradients); each forward solve warm-started from the last
            accepted iterate. A varifold distance (one scalar residual) is fitted by ``lbfgs``.
        tol: stop when the loss is below ``max(tol, the noise floor)`` (the measures' solver
            accuracy, :data:`MEASURE_ACCURACY`): an exact fit is converged.
        ftol: Gauss–Newton stops after two steps in a row that lower the loss by less than this
            fraction (the misfit floor), or by less than the target's resolution (a shape target
            with a measurement error: 1e-3 χ² units).
        volume_conserving, bounds, arrays: see :func:`~jaxmorph.inverse.params.parameter_vector`.
        shape: options of a shape target (:class:`~jaxmorph.inverse.shape.ShapeResidual`):
            ``distance`` (surface | varifold | chamfer), ``align`` (none | rigid | similarity),
            ``sigma`` (length), ``mirror``, ``subdivision``, ``kernel_width``.

    Returns a report: ``parameters`` (name → ``{value, std, determined}``, ``std`` None where the
    data do not determine it), ``converged``, the best start and every start's summary, the
    metrics at the fit, residuals and the Gauss–Newton identifiability analysis; for a shape
    target ``shape``: the distance, σ (given or estimated), the fitted ``transform`` and the RMS
    and largest distances both ways.
    """
    from jaxmorph.inverse.shape import ShapeResidual, transform_report

    if method not in ("gauss-newton", "adam", "lbfgs"):
        raise ParameterError(f"unknown method {method!r}; use gauss-newton, adam or lbfgs")
    pv = parameter_vector(model, params if params is not None else default_params(model), volume_conserving,
                          bounds, arrays, values=start)
    residual_fn, floor = _as_residual(model, target, shape)
    is_shape = isinstance(residual_fn, ShapeResidual)
    if is_shape and residual_fn.distance == "varifold" and method == "gauss-newton":
        method = "lbfgs"  # one scalar residual: Gauss-Newton would be gradient descent
        if progress:
            progress("[fit] varifold distance (one scalar): fitted by L-BFGS")
    n_extra = int(getattr(residual_fn, "n_extra", 0))
    if is_shape and residual_fn.distance != "varifold" and len(residual_fn.data.points) < pv.size + n_extra:
        raise ParameterError(f"the shape target has {len(residual_fn.data.points)} points, fewer than the "
                             f"{pv.size + n_extra} coordinates fitted ({', '.join(pv.labels + residual_fn.extra_labels)})")
    extra0 = np.asarray(getattr(residual_fn, "extra_start", np.zeros(0)), dtype=float)
    atol = float(getattr(residual_fn, "resolution", None) or 0.0)
    tol = max(float(tol), floor)
    starts = list(initial) if initial else [dict(start or {})]
    counter = SolveCounter()
    w = WarmResidual(model, pv, residual_fn, counter)
    runs = []
    for k, st in enumerate(starts):
        w.anchor = None  # each start begins cold
        z0 = np.concatenate([np.asarray(pv.z_from({n: model.value(n, {**(start or {}), **st}) for n in pv.free})),
                             extra0])
        hist: list[float] = []
        n0 = counter.n
        t0 = time.perf_counter()
        if n_extra:
            z0 = _align_extras(w, z0, residual_fn, progress)
        z0 = jnp.asarray(z0)
        if method == "gauss-newton":
            z, loss, stop = _gauss_newton(w, z0, max_steps, tol, hist, progress=progress, ftol=ftol, atol=atol)
        else:
            z, loss, stop = _optax(w, z0, method, max_steps, tol, hist, lr, progress=progress)
        sec = time.perf_counter() - t0
        vals = {n: np.asarray(v).tolist() for n, v in w.theta(z).items()}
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
    J = np.asarray(w.jacobian(z, u)).reshape(np.size(res), -1)
    theta = w.theta(z)
    final_metrics = {k: float(v) for k, v in model.metrics_at(theta, u).items()}
    labels = list(pv.labels) + list(getattr(residual_fn, "extra_labels", []))
    shape_rep = None
    if is_shape:
        sig_hat = residual_fn.sigma_estimate(res, len(labels))
        if residual_fn.estimate_sigma and sig_hat:
            J = J * (residual_fn.sigma / sig_hat)  # residuals in units of the estimated σ
        shape_rep = dict(distance=residual_fn.distance, align=residual_fn.align, n_target_points=len(residual_fn.data.points),
                         target_is_mesh=residual_fn.data.simplices is not None,
                         model_surface=dict(nodes=residual_fn.n_nodes, simplices=residual_fn.surface.n_simplices,
                                            subdivision=residual_fn.surface.k,
                                            mirrored_across=[dict(origin=list(o), normal=list(nr))
                                                             for o, nr in residual_fn.planes]),
                         sigma=residual_fn.sigma if residual_fn.sigma_given else None, sigma_estimated=sig_hat)
    idf = _identifiability(J, labels)
    n = pv.size
    sub = dict(idf)
    if n_extra and idf.get("covariance_log_lambda") is not None:
        sub["covariance_log_lambda"] = np.asarray(idf["covariance_log_lambda"])[:n, :n].tolist()
        sub["determined"] = list(idf["determined"])[:n]
    report = dict(method=method, params=list(pv.names), labels=labels, best=best, runs=runs,
                  parameters=parameter_report(pv, z[:n], sub), metrics=final_metrics,
                  residuals=np.asarray(res).tolist(), identifiability=idf, noise_floor=floor,
                  total_solver_calls=counter.n, total_seconds=sum(d["seconds"] for d in runs),
                  converged=bool(best["converged"]), equilibrium=np.asarray(u))
    if is_shape:
        std = None
        if n_extra and idf.get("std_log_lambda") is not None:
            std = [sd if det else None for sd, det in zip(idf["std_log_lambda"][n:], idf["determined"][n:])]
        if n_extra:
            shape_rep["transform"] = transform_report(z[n:], residual_fn.dim, residual_fn.align, residual_fn.center, std,
                                                      residual_fn.pose_length)
        d = residual_fn.distances(theta, u, z[n:])
        shape_rep.update(d.pop("summary"))
        report["shape"] = shape_rep
        report["shape_fields"] = d  # arrays for the VTU and the figure (not JSON)
    return report
