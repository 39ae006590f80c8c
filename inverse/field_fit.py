"""Fitting growth fields (:mod:`jaxmorph.inverse.field`): where the tissue grows, not three numbers.

The misfit ½‖r‖² (metric, width or shape residuals, scaled by their σ) plus the smoothness
½ α ‖D log c‖² is minimised in log c, every forward solve warm-started from the last accepted
iterate: up to :data:`GN_MAX` coefficients by Levenberg–Marquardt on the residual with the rows
√α D log c appended, above by projected L-BFGS within bounds, steps capped at 0.1 in log λ, with
adjoint gradients (their cost does not grow with the number of coefficients). The weight α is chosen on a path of decreasing weights (each fit warm-started
from the last): by the discrepancy principle (χ² = ‖r‖² reaches the number of data, within two of
its standard deviations) when the residuals carry a measurement error (``sigma_given``), else at
the corner of the L-curve (log misfit against log roughness); ``smooth`` fixes it.

Uncertainty (Laplace approximation): at the optimum the posterior of z = log c is Gaussian with
precision H = JᵀJ + α DᵀD (+ a ridge of 1e-6 α that makes the smoothness prior proper), J the
residual Jacobian (forward tangents through the equilibrium, all columns in one multi-RHS solve).
Without a measurement error the noise level is estimated from the residuals,
σ̂² = ‖r‖²/(M − dof), dof = tr(JᵀJ H⁻¹). The data-informed directions are the generalised
eigenvalues of (JᵀJ, prior precision) above 1.
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.field import Field

__all__ = ["FieldVector", "fit_field"]

#: bounds on every field coefficient (a stretch ratio): growth or shrinkage up to a factor 3
FIELD_BOUNDS = (1 / 3, 3.0)
#: the ridge (relative to α) that makes the smoothness prior proper (its constant mode)
_RIDGE = 1e-6


class FieldVector:
    """z ↔ θ over scalar parameters (a :class:`~jaxmorph.inverse.params.ParameterVector`, or
    None) and growth fields (z holds the log of their coefficients, after the scalars')."""

    def __init__(self, pv, fields: list[Field]):
        self.pv, self.fields = pv, list(fields)
        self.n_scalar = pv.size if pv is not None else 0
        self.size = self.n_scalar + sum(f.n for f in self.fields)
        self.labels = (list(pv.labels) if pv is not None else []) + [lab for f in self.fields for lab in f.labels]

    def theta(self, z) -> dict:
        z = jnp.asarray(z, jnp.float64)
        th = self.pv.theta(z[: self.n_scalar]) if self.pv is not None else {}
        k = self.n_scalar
        for f in self.fields:
            th[f.name] = f.values(jnp.exp(z[k:k + f.n]))
            k += f.n
        return th

    def coefficients(self, z) -> dict:
        z = np.asarray(z, dtype=float)
        out, k = {}, self.n_scalar
        for f in self.fields:
            out[f.name] = np.exp(z[k:k + f.n])
            k += f.n
        return out

    def regulariser(self) -> np.ndarray:
        """D (rows, size): the smoothness differences of every field, zero on the scalars."""
        rows = [np.pad(f.D, ((0, 0), (self.n_scalar + sum(g.n for g in self.fields[:i]),
                                      self.size - self.n_scalar - sum(g.n for g in self.fields[:i + 1]))))
                for i, f in enumerate(self.fields)]
        return np.vstack(rows) if rows else np.zeros((0, self.size))

    def z_start(self, model, start: dict | None = None) -> np.ndarray:
        """z of the model's values (``start`` overrides): a field starts uniform at its name's value."""
        start = dict(start or {})
        z = [np.asarray(self.pv.z_from({n: model.value(n, start) for n in self.pv.free}))] if self.pv else []
        for f in self.fields:
            v = np.asarray(model.value(f.name, start), dtype=float)
            v = float(v) if v.ndim == 0 else float(np.mean(v))
            z.append(np.full(f.n, np.log(v)))
        return np.concatenate(z) if z else np.zeros(0)


def _lbfgsb(w, z0, alpha, D, bounds, max_iter, history, progress=None, cap: float = 0.1, atol: float = 1e-4):
    """Projected L-BFGS (optax's directions) with an Armijo search on ½‖r‖² + ½α‖Dz‖²: every step
    at most ``cap`` in log λ (a far step could send the warm-started solve to another branch of a
    bending body), each evaluation warm-started from the last ACCEPTED iterate (a failed or worse
    trial never becomes the start of the next solve). Stops when two accepted steps in a row lower
    the objective by less than ``atol`` (χ²/2 units), or the projected gradient vanishes."""
    import optax

    DtD = D.T @ D
    lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds])
    hi = np.array([np.inf if b[1] is None else b[1] for b in bounds])

    def evaluate(z):
        r, u = w.evaluate(jnp.asarray(z))
        if u is None or not np.all(np.isfinite(np.asarray(r))):
            return None
        v, g = w.value_and_grad(jnp.asarray(z), u)
        return (float(v) + 0.5 * alpha * float(z @ DtD @ z), np.asarray(g) + alpha * (DtD @ z), u, np.asarray(r))

    z = np.clip(np.asarray(z0, float), lo, hi)
    cur = evaluate(z)
    if cur is None:
        return dict(success=False, nit=0, message="the forward solve fails at the start"), {}
    w.accept(jnp.asarray(z), cur[2])
    opt = optax.scale_by_lbfgs()
    st = opt.init(jnp.asarray(z))
    flat, message, it = 0, "max_iter", 0
    for it in range(1, max_iter + 1):
        v, g = cur[0], cur[1]
        pg = np.where(((z <= lo) & (g > 0)) | ((z >= hi) & (g < 0)), 0.0, g)  # projected gradient
        if np.linalg.norm(pg) <= 1e-10 * max(1.0, abs(v)):
            message = "projected gradient vanished"
            break
        upd, st = opt.update(jnp.asarray(g), st, jnp.asarray(z))
        d = -np.asarray(upd)
        if not float(g @ d) < 0:
            d = -g
        n = float(np.linalg.norm(d))
        if n > cap:
            d *= cap / n
        a, new, failed = 1.0, None, 0
        for _ in range(20):
            zn = np.clip(z + a * d, lo, hi)
            new = evaluate(zn)
            failed += new is None
            if new is not None and new[0] <= v + 1e-4 * float(g @ (zn - z)):
                break
            new = None
            a *= 0.5
        if new is None:
            # every trial solved and none lowered the objective, down to 1e-6 of the step: the
            # objective is at the resolution of its solves (stationary), not stuck
            message = ("stationary (no step lowers the objective at the solves' resolution)" if failed == 0
                       else "line search found no decrease")
            break
        flat = flat + 1 if v - new[0] <= atol else 0
        z, cur = zn, new
        w.accept(jnp.asarray(z), cur[2])
        history.append(cur[0])
        if flat >= 2:
            message = f"objective change < {atol:g} on two steps"
            break
    ok = message not in ("max_iter", "line search found no decrease")
    if progress:
        progress(f"[fit]   α {alpha:.3g}: objective {cur[0]:.6g} after {it} iterations ({message})")
    return dict(success=bool(ok), nit=it, message=message), dict(z=z, u=cur[2], r=cur[3], val=cur[0])


class _Augmented:
    """The residual with the smoothness rows √α D z appended (Gauss–Newton on the regularised
    misfit); keeps the last accepted equilibrium."""

    def __init__(self, w, A):
        self.w, self.A, self.last = w, A, None

    def evaluate(self, z):
        r, u = self.w.evaluate(z)
        return jnp.concatenate([jnp.asarray(r), jnp.asarray(self.A @ np.asarray(z))]), u

    def accept(self, z, u):
        self.w.accept(z, u)
        self.last = (np.asarray(z), u)

    def jacobian(self, z, u):
        return jnp.concatenate([jnp.asarray(self.w.jacobian(z, u)).reshape(-1, self.A.shape[1]),
                                jnp.asarray(self.A)], axis=0)


#: up to this many coefficients a weight's fit is Levenberg–Marquardt on the augmented residual (a
#: Jacobian costs one multi-RHS solve, and converges in a few solves); above, projected L-BFGS
GN_MAX = 100


def _gauss_newton_fit(w, z0, alpha, D, max_iter, history, progress=None, atol: float = 1e-4):
    from jaxmorph.inverse.fit import CONVERGED_STOPS, _gauss_newton

    aug = _Augmented(w, np.sqrt(alpha) * D)
    z, loss, stop = _gauss_newton(aug, jnp.asarray(z0), max_iter, 0.0, history, progress=None, ftol=0.0,
                                  atol=atol, max_step=0.1)
    if progress:
        progress(f"[fit]   α {alpha:.3g}: objective {loss:.6g} after {len(history)} steps ({stop})")
    if aug.last is None:
        return dict(success=False, nit=0, message=stop), {}
    z, u = aug.last
    r = np.asarray(w.residual_at(jnp.asarray(z), u))
    return dict(success=stop in CONVERGED_STOPS, nit=len(history), message=stop), dict(z=z, u=u, r=r, val=loss)


def fit_field(model, target, fields: list[Field], params=None, start: dict | None = None,
              smooth: float | None = None, shape: dict | None = None, max_iter: int = 200,
              n_alphas: int = 7, select: str = "evidence", progress=print) -> dict:
    """Fit growth ``fields`` (and scalar ``params``) of ``model`` to ``target`` (module docstring).

    Returns a report: ``fields`` (name → kind, axis, coefficient values and standard deviations,
    bands with their extent), ``alpha`` (the weight used) and the path of weights tried with their
    χ² and roughness, ``sigma`` (given or estimated), ``data_informed_directions``, ``converged``,
    ``total_solver_calls`` and seconds, and ``equilibrium``."""
    from jaxmorph.inverse.fit import _as_residual
    from jaxmorph.inverse.params import parameter_vector
    from jaxmorph.inverse.warm import SolveCounter, WarmResidual

    t0 = time.perf_counter()
    residual_fn, floor = _as_residual(model, target, shape)
    if int(getattr(residual_fn, "n_extra", 0)):
        raise ParameterError("a growth-field fit takes the target in the model's frame (--align none)")
    pv = parameter_vector(model, list(params), values=start) if params else None
    fv = FieldVector(pv, fields)
    counter = SolveCounter()
    w = WarmResidual(model, fv, residual_fn, counter)
    z0 = fv.z_start(model, start)
    D = fv.regulariser()
    lo, hi = np.log(FIELD_BOUNDS[0]), np.log(FIELD_BOUNDS[1])
    bounds = [(None, None)] * fv.n_scalar + [(lo, hi)] * (fv.size - fv.n_scalar)
    sigma_given = bool(getattr(residual_fn, "sigma_given", True)) and not getattr(residual_fn, "estimate_sigma", False)
    r0, u0 = w.evaluate(jnp.asarray(z0))
    if u0 is None or not np.all(np.isfinite(np.asarray(r0))):
        raise ParameterError("the forward solve fails at the field fit's start")
    w.accept(jnp.asarray(z0), u0)
    M = int(np.size(r0))
    history: list[float] = []
    path = []
    DtD = D.T @ D
    rankD = int(np.linalg.matrix_rank(D)) if D.size else 0
    s2 = 1.0  # the residuals' noise variance in their own units (1: σ as given)
    J0 = np.asarray(w.jacobian(jnp.asarray(z0), u0)).reshape(M, -1)
    scale = float(np.trace(J0.T @ J0)) / max(float(np.trace(DtD)), 1e-300)
    if select not in ("evidence", "discrepancy", "lcurve"):
        raise ParameterError(f"unknown weight selection {select!r}; use evidence, discrepancy or lcurve")
    if select == "discrepancy" and not sigma_given:
        raise ParameterError("the discrepancy principle needs the measurement error (--sigma)")
    z = z0
    if smooth is not None:
        alphas = iter([float(smooth)])
    elif select == "evidence":
        alphas = None
        alpha = 1e-4 * scale  # weak: the fixed point then rises to the evidence's weight in few fits
    else:
        alphas = iter([10.0 * scale * 10.0 ** (-k) for k in range(n_alphas)])
    for it in range(max(n_alphas, 12)):
        if alphas is not None:
            alpha = next(alphas, None)
            if alpha is None:
                break
        if fv.size <= GN_MAX:
            res, st = _gauss_newton_fit(w, z, alpha * s2, D, max_iter, [], progress)
        else:
            res, st = _lbfgsb(w, z, alpha * s2, D, bounds, max_iter, history, progress)
        z, u = st.get("z", z), st.get("u", u0)
        r = np.asarray(st.get("r", r0))
        chi2 = float(r @ r)
        rec = dict(alpha=alpha, chi2=chi2, roughness=float(np.sum((D @ z) ** 2)), z=z.copy(), u=u,
                   converged=bool(res["success"]), iterations=int(res["nit"]), message=str(res["message"]),
                   noise_variance=s2)
        path.append(rec)
        if alphas is not None:
            if select == "discrepancy" and chi2 <= M + 2 * np.sqrt(2 * M):
                break
            continue
        # MacKay's evidence fixed point: α = γ / ‖Dz‖², γ = rank D − α tr(H⁻¹ DᵀD) (the number of
        # directions the data determine against the prior), and, without σ, s² = χ² / (M − dof)
        J = np.asarray(w.jacobian(jnp.asarray(z), u)).reshape(M, -1)
        Hinv = np.linalg.inv(J.T @ J / s2 + alpha * DtD + _RIDGE * alpha * np.eye(fv.size))
        gamma = rankD - alpha * float(np.sum(Hinv * DtD))
        rough = max(rec["roughness"], 1e-30)
        new_alpha = float(np.clip(max(gamma, 1e-3) / rough, 1e-8 * scale, 1e8 * scale))
        if not sigma_given:
            dof = float(np.sum(Hinv * (J.T @ J))) / s2
            s2 = chi2 / max(M - dof, 1.0)
        rec["gamma"] = gamma
        if abs(np.log(new_alpha / alpha)) < 0.05 and it > 0:
            break
        alpha = new_alpha
    if select == "discrepancy" or smooth is not None or select == "evidence":
        chosen = len(path) - 1
    else:
        chosen = _l_curve_corner(path)
    best = path[chosen]
    z, u, alpha, s2 = best["z"], best["u"], best["alpha"], best["noise_variance"]
    # the Laplace approximation at the optimum
    J = np.asarray(w.jacobian(jnp.asarray(z), u)).reshape(M, -1)
    r = np.asarray(w.residual_at(jnp.asarray(z), u))
    P = alpha * DtD + _RIDGE * max(alpha, 1e-300) * np.eye(fv.size)
    Hinv = np.linalg.inv(J.T @ J / s2 + P)
    dof = float(np.sum(Hinv * (J.T @ J))) / s2
    chi2 = float(r @ r)
    sigma_hat = None
    if not sigma_given:
        s2 = chi2 / max(M - dof, 1.0)
        Hinv = np.linalg.inv(J.T @ J / s2 + P)
        sigma_hat = float(getattr(residual_fn, "sigma", 1.0)) * float(np.sqrt(s2))
    JtJ = J.T @ J / s2
    Lc = np.linalg.cholesky(P)
    ev = np.linalg.eigvalsh(np.linalg.solve(Lc, np.linalg.solve(Lc, JtJ).T))
    informed = int(np.sum(ev > 1.0))
    sd_z = np.sqrt(np.maximum(np.diag(Hinv), 0.0))
    coeffs = fv.coefficients(z)
    out_fields, k = {}, fv.n_scalar
    for f in fields:
        c = coeffs[f.name]
        sd = c * sd_z[k:k + f.n]
        cov = Hinv[k:k + f.n, k:k + f.n]
        A = f.cell_matrix()
        cell_sd = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", A * c, cov, A * c), 0.0))
        rec = dict(name=f.name, kind=f.kind, n=f.n, values=c.tolist(), std=sd.tolist(),
                   cell_values=f.cell_means(c).tolist(), cell_std=cell_sd.tolist())
        if f.kind == "bands":
            rec["axis"] = f.axis.tolist()
            rec["bands"] = [dict(z_min=float(f.s_edges[i]), z_max=float(f.s_edges[i + 1]), value=float(c[i]),
                                 std=float(sd[i])) for i in range(f.n)]
        out_fields[f.name] = rec
        k += f.n
    scalars = {}
    if pv is not None:
        th = pv.theta(jnp.asarray(z[: fv.n_scalar]))
        for i, n in enumerate(pv.free):
            v = float(np.asarray(th[n]))
            scalars[n] = dict(value=v, std=float(abs(v) * sd_z[i]) if pv.kinds[i] == "log" else float(sd_z[i]))
    return dict(fields=out_fields, parameters=scalars, alpha=alpha, alpha_chosen_by=(
        "given (--smooth)" if smooth is not None else {"evidence": "evidence (marginal likelihood)",
                                                       "discrepancy": "discrepancy principle",
                                                       "lcurve": "L-curve corner"}[select]),
        alpha_path=[{k2: v for k2, v in p.items() if k2 not in ("z", "u")} for p in path], chi2=chi2, n_data=M,
        effective_parameters=dof, sigma_estimated=sigma_hat, sigma_given=sigma_given,
        data_informed_directions=informed, n_coefficients=fv.size, converged=bool(best["converged"]),
        total_solver_calls=counter.n, total_seconds=time.perf_counter() - t0, loss_history=history,
        residuals=r.tolist(), equilibrium=np.asarray(u), z=np.asarray(z).tolist())


def _l_curve_corner(path) -> int:
    """The index of the largest curvature of (log χ², log roughness) along the path of weights."""
    if len(path) < 3:
        return len(path) - 1
    x = np.log([max(p["chi2"], 1e-300) for p in path])
    y = np.log([max(p["roughness"], 1e-300) for p in path])
    t = np.log([p["alpha"] for p in path])
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    ddx, ddy = np.gradient(dx, t), np.gradient(dy, t)
    kappa = (dx * ddy - dy * ddx) / np.maximum((dx ** 2 + dy ** 2) ** 1.5, 1e-300)
    return int(np.argmax(np.abs(kappa[1:-1])) + 1)
