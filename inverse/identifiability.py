"""What a fit's data determine: the Gauss–Newton (linearised) posterior from the Jacobian of the
weighted residuals, undetermined and weak directions, and the per-parameter report
(``{value, std, determined}``) by the delta method."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.inverse.params import ParameterVector

__all__ = ["identifiability", "parameter_report"]


def identifiability(J: np.ndarray, names: Sequence[str], weak_std: float = 0.1, rel_tol: float = 1e-12,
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


def parameter_report(pv: ParameterVector, z, idf: dict) -> dict:
    """name → ``{value, std, determined}`` at z: the values, and their standard deviations by the
    delta method from the Gauss–Newton covariance in z (None where an entry is undetermined)."""
    z = jnp.asarray(z, jnp.float64)
    flat = np.asarray(pv.flat(pv.theta(z)))
    Jv = np.asarray(jax.jacfwd(lambda zz: pv.flat(pv.theta(zz)))(z)).reshape(flat.size, -1)
    cov = idf.get("covariance_log_lambda")
    det_z = np.asarray(idf.get("determined") or [False] * Jv.shape[1], bool)
    if cov is not None:
        cv = Jv @ np.asarray(cov) @ Jv.T
        std = np.sqrt(np.maximum(np.diag(cv), 0.0))
    else:
        std = np.full(flat.size, np.nan)
    # an entry is determined when every z entry it depends on is
    dep = np.abs(Jv) > 0
    det_v = np.array([bool(np.all(det_z[row])) for row in dep]) if Jv.shape[1] else np.ones(flat.size, bool)
    out, k = {}, 0
    for n, s, sc in zip(pv.names, pv.sizes, pv.scalar):
        v, sd, d = flat[k:k + s], std[k:k + s], det_v[k:k + s]
        k += s
        sd_out = [float(a) if (dd and np.isfinite(a)) else None for a, dd in zip(sd, d)]
        out[n] = dict(value=float(v[0]) if sc else v.tolist(), std=sd_out[0] if sc else sd_out,
                      determined=bool(d[0]) if sc else [bool(x) for x in d],
                      eliminated=n in pv.eliminated)
    return out
