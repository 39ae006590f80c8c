"""Normalised sensitivities ``S_ij = ∂ log m_i / ∂ log θ_j`` by forward-mode implicit derivatives.

``jax.jacfwd`` pushes one tangent per parameter through the equilibrium; each tangent is one
linear solve with the converged tangent stiffness (factorisation reused), so the whole matrix
costs about one forward solve plus P back-substitutions. A central finite difference of one
column checks it.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np


def _vector(metrics: dict, names):
    return jnp.stack([metrics[n] for n in names])


def sensitivity_matrix(model, theta, fd_check: int | None = 0, h: float = 1e-5) -> dict:
    """Sensitivities of every metric of ``model`` at ``theta``.

    Returns a dict: metric and parameter names, values, the raw Jacobian ∂m/∂θ, the normalised
    matrix (NaN where a metric is ~0, since log m is undefined there; those rows are still given
    in ``jacobian`` and as ``semi_normalised`` = θ_j ∂m_i/∂θ_j), the FD check of column
    ``fd_check`` and timings.
    """
    theta = jnp.asarray(theta, jnp.float64)
    m0 = model.metrics(theta)
    if not bool(m0["ok"]):
        raise RuntimeError("the forward solve at theta did not converge")
    names = [k for k in m0 if k != "ok"]
    f = lambda th: _vector(model.metrics(th), names)
    t0 = time.perf_counter()
    J = np.asarray(jax.jacfwd(f)(theta))
    t_jac = time.perf_counter() - t0
    m = np.asarray(_vector(m0, names))
    th = np.asarray(theta)
    semi = J * th[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where(np.abs(m)[:, None] > 1e-12, semi / m[:, None], np.nan)
    out = dict(metrics=names, params=list(model.param_names), theta=th.tolist(), values=m.tolist(),
               jacobian=J.tolist(), normalised=S.tolist(), semi_normalised=semi.tolist(),
               seconds_jacobian=t_jac)
    if fd_check is not None:
        e = jnp.zeros_like(theta).at[fd_check].set(h * theta[fd_check])
        t0 = time.perf_counter()
        fd = (np.asarray(f(theta + e)) - np.asarray(f(theta - e))) / (2 * h * float(theta[fd_check]))
        out["fd_check"] = dict(column=int(fd_check), param=model.param_names[fd_check], fd=fd.tolist(),
                               implicit=J[:, fd_check].tolist(),
                               max_rel_error=float(np.max(np.abs(fd - J[:, fd_check]) /
                                                          np.maximum(np.abs(fd), 1e-8 * np.abs(fd).max() + 1e-300))),
                               seconds=time.perf_counter() - t0)
    return out
