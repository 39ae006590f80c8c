"""Normalised sensitivities ``S_ij = ∂ log m_i / ∂ log θ_j`` by forward-mode implicit derivatives.

One forward solve, then ``jax.jacfwd`` of the metrics at that known equilibrium
(:meth:`ForwardModel.metrics_at`): each of the P tangents is one linear solve with the
converged tangent stiffness (factors reused), so the whole matrix costs about one forward solve
plus P back-substitutions. A central finite difference of one column checks it (two more
solves, warm-started from the equilibrium at θ).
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

    Timings: ``seconds_forward`` (the first solve, compilation included unless cached),
    ``seconds_jacobian`` (P tangent solves at the equilibrium, compiled ahead:
    ``seconds_jacobian_compile``).

    Returns a dict: metric and parameter names, values, the raw Jacobian ∂m/∂θ, the normalised
    matrix (NaN where a metric is ~0, since log m is undefined there; those rows are still given
    in ``jacobian`` and as ``semi_normalised`` = θ_j ∂m_i/∂θ_j), the FD check of column
    ``fd_check`` and timings.
    """
    from jaxmorph.errors import ConvergenceError

    theta = jnp.asarray(theta, jnp.float64)
    t0 = time.perf_counter()
    u, status = model.solve(theta)
    jax.block_until_ready(u)
    t_fwd = time.perf_counter() - t0
    if not bool(status.converged):
        raise ConvergenceError(f"the forward solve at theta = {np.asarray(theta).tolist()} did not converge")
    m0 = model.metrics_at(theta, u)
    names = list(m0)
    t0 = time.perf_counter()
    jac = jax.jit(jax.jacfwd(lambda th: _vector(model.metrics_at(th, u), names))).lower(theta).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    J = np.asarray(jac(theta))
    t_jac = time.perf_counter() - t0

    def f(th):  # a solve warm-started from the equilibrium at theta
        v, st = model.solve(th, theta, u)
        if not bool(st.converged):
            raise ConvergenceError(f"the forward solve at theta = {np.asarray(th).tolist()} did not converge")
        return _vector(model.metrics_at(th, v), names)
    m = np.asarray(_vector(m0, names))
    th = np.asarray(theta)
    semi = J * th[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where(np.abs(m)[:, None] > 1e-12, semi / m[:, None], np.nan)
    out = dict(metrics=names, params=list(model.param_names), theta=th.tolist(), values=m.tolist(),
               jacobian=J.tolist(), normalised=S.tolist(), semi_normalised=semi.tolist(),
               seconds_forward=t_fwd, seconds_jacobian=t_jac, seconds_jacobian_compile=t_compile)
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
