"""Normalised sensitivities ``S_ij = ∂ log m_i / ∂ log θ_j`` by forward-mode implicit derivatives.

One forward solve, then ``jax.jacfwd`` of the metrics at that known equilibrium
(:meth:`jaxmorph.model.Model.metrics_at`): each of the P tangents is one linear solve with the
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


def sensitivity_matrix(model, params=None, at: dict | None = None, fd_check: int | None = 0,
                       h: float = 1e-5) -> dict:
    """Sensitivities of every metric of ``model`` to the scalar parameters ``params`` (names;
    default every scalar parameter of the model) at ``at`` (name → value; the model's values
    elsewhere).

    Timings: ``seconds_forward`` (the first solve, compilation included unless cached),
    ``seconds_jacobian`` (P tangent solves at the equilibrium, compiled ahead:
    ``seconds_jacobian_compile``).

    Returns a dict: metric and parameter names, the point, values, the raw Jacobian ∂m/∂θ, the
    normalised matrix ∂ log m / ∂ log θ (NaN where a metric or a parameter is ~0, since the log
    is undefined there; ``semi_normalised`` = θ_j ∂m_i/∂θ_j is given for every entry), the FD
    check of column ``fd_check`` and timings.
    """
    from jaxmorph.errors import ConvergenceError, ParameterError
    from jaxmorph.model import check_known, parse_names

    names = check_known(model, parse_names(params) if params is not None else
                        [n for n, v in model.parameters.items() if np.ndim(v) == 0])
    for n in names:
        if np.ndim(model.value(n, at)) != 0:
            raise ParameterError(f"sensitivity: {n} is an array; give scalar parameters")
    if fd_check is not None and not 0 <= int(fd_check) < len(names):
        raise ParameterError(f"sensitivity: the finite-difference column must be in 0..{len(names) - 1} "
                             f"(one of {', '.join(names)}), got {fd_check}")
    theta = jnp.asarray([float(model.value(n, at)) for n in names], jnp.float64)

    def th_of(vec):
        return {n: vec[i] for i, n in enumerate(names)} | {k: v for k, v in (at or {}).items()
                                                           if model.canonical(k) not in names}

    t0 = time.perf_counter()
    u, status = model.solve(th_of(theta))
    jax.block_until_ready(u)
    t_fwd = time.perf_counter() - t0
    if not bool(status.converged):
        raise ConvergenceError(f"the forward solve at {dict(zip(names, np.asarray(theta).tolist()))} did not converge")
    m0 = model.metrics_at(th_of(theta), u)
    mnames = list(m0)
    t0 = time.perf_counter()
    jac = jax.jit(jax.jacfwd(lambda th: _vector(model.metrics_at(th_of(th), u), mnames))).lower(theta).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    J = np.asarray(jac(theta))
    t_jac = time.perf_counter() - t0

    def f(th):  # a solve warm-started from the equilibrium at theta
        v, st = model.solve(th_of(th), (th_of(theta), u))
        if not bool(st.converged):
            raise ConvergenceError(f"the forward solve at {dict(zip(names, np.asarray(th).tolist()))} did not converge")
        return _vector(model.metrics_at(th_of(th), v), mnames)
    m = np.asarray(_vector(m0, mnames))
    th = np.asarray(theta)
    semi = J * th[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where((np.abs(m)[:, None] > 1e-12) & (np.abs(th)[None, :] > 0), semi / m[:, None], np.nan)
    out = dict(metrics=mnames, params=list(names), at=dict(zip(names, th.tolist())), theta=th.tolist(),
               values=m.tolist(), jacobian=J.tolist(), normalised=S.tolist(), semi_normalised=semi.tolist(),
               seconds_forward=t_fwd, seconds_jacobian=t_jac, seconds_jacobian_compile=t_compile)
    if fd_check is not None:
        c = int(fd_check)
        step = h * (abs(float(theta[c])) if theta[c] != 0 else 1.0)
        e = jnp.zeros_like(theta).at[c].set(step)
        t0 = time.perf_counter()
        fd = (np.asarray(f(theta + e)) - np.asarray(f(theta - e))) / (2 * step)
        out["fd_check"] = dict(column=c, param=names[c], fd=fd.tolist(), implicit=J[:, c].tolist(),
                               max_rel_error=float(np.max(np.abs(fd - J[:, c]) /
                                                          np.maximum(np.abs(fd), 1e-8 * np.abs(fd).max() + 1e-300))),
                               seconds=time.perf_counter() - t0)
    return out
