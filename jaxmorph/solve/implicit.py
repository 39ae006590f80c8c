"""Differentiable equilibrium ``u*(θ)`` by the implicit function theorem.

At equilibrium ``∂Π/∂u (u*(θ), θ) = 0``, so ``K du* = −(∂²Π/∂u∂θ) dθ`` with ``K = ∂²Π/∂u²``.
:func:`equilibrium` is an ``eqx.filter_custom_jvp`` whose tangent is that linear solve, written
with ``jax.lax.custom_linear_solve(symmetric=True)`` so that JAX can transpose it: forward mode
(``jax.jvp``, ``jax.jacfwd``), reverse mode (one adjoint solve per gradient) and Jacobians all
work, inside ``jax.jit`` too. The tangent solve reuses the factorisation of Newton's last
iterate by iterative refinement. The continuation path is not differentiated: a hyperelastic
equilibrium does not depend on how it was reached (away from bifurcations).

Every array leaf of the problem that is a float is a parameter: stretch ratios, moduli, frames,
even the reference coordinates.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.solve.krylov import csr_matvec
from jaxmorph.solve.newton import CONVERGED, NewtonOptions, host_solver, newton


def continuation(problem, u0, opts: NewtonOptions = NewtonOptions(), steps: int = 1,
                 min_dt: float = 1e-3, max_attempts: int = 64):
    """Traceable growth continuation (the ``lax.while_loop`` twin of :func:`jaxmorph.solve.solve`).

    Returns ``(u, converged, iterations, t_reached)``. Usable inside jit and vmap (each batch
    member keeps its own step size).
    """
    def cond(s):
        return (s["t"] < 1.0) & (s["dt"] >= min_dt) & (s["attempts"] < max_attempts)

    def body(s):
        t_try = jnp.minimum(1.0, s["t"] + s["dt"])
        u_try, info = newton(problem, s["u"], t_try, opts)
        ok = info["status"] == CONVERGED
        easy = info["iterations"] <= 5
        return dict(u=jnp.where(ok, u_try, s["u"]), t=jnp.where(ok, t_try, s["t"]),
                    dt=jnp.where(ok, jnp.where(easy, jnp.minimum(2 * s["dt"], 1.0), s["dt"]), 0.5 * s["dt"]),
                    attempts=s["attempts"] + 1, iterations=s["iterations"] + info["iterations"])

    s = dict(u=jnp.asarray(u0, jnp.float64), t=jnp.asarray(0.0), dt=jnp.asarray(1.0 / steps),
             attempts=jnp.asarray(0), iterations=jnp.asarray(0))
    s = jax.lax.while_loop(cond, body, s)
    return s["u"], s["t"] >= 1.0, s["iterations"], s["t"]


def tangent_solve(pattern, name: str, data, b):
    """``K(data)⁻¹ b`` as a transposable linear solve (K symmetric) that reuses host factors."""
    def cb(data, b):
        be = host_solver(pattern, name)
        data = np.asarray(data)
        b = np.asarray(b)
        if b.ndim == 1:
            return be.solve(data.reshape(-1), b, reuse=True)
        # vmapped (expand_dims): several right-hand sides, data shared or per member
        data = data.reshape(-1, pattern.nnz)
        if data.shape[0] == 1:
            return be.solve(data[0], b.T, reuse=True).T
        return np.stack([be.solve(d, bi, reuse=True) for d, bi in zip(data, b)])

    def host(_matvec, rhs):
        if name == "cg":
            from jaxmorph.solve.krylov import cg_solve
            return cg_solve(pattern, data, rhs)
        return jax.pure_callback(cb, jax.ShapeDtypeStruct(rhs.shape, jnp.float64), data, rhs,
                                 vmap_method="expand_dims")

    return jax.lax.custom_linear_solve(lambda x: csr_matvec(pattern, data, x), b, solve=host, symmetric=True)


@eqx.filter_custom_jvp
def _equilibrium(problem, u0, *, opts, steps, min_dt):
    u, ok, _, t = continuation(problem, jax.lax.stop_gradient(u0), opts, steps, min_dt)
    return u, ok


def _fill(tangent, primal):
    """Symbolic-zero (None) tangents of float leaves -> explicit zeros, matching ``primal``."""
    return jax.tree.map(lambda t, p: p if p is None else (jnp.zeros_like(p) if t is None else t),
                        tangent, primal, is_leaf=lambda x: x is None)


@_equilibrium.def_jvp
def _equilibrium_jvp(primals, tangents, *, opts, steps, min_dt):
    problem, u0 = primals
    t_problem, _ = tangents
    u, ok = _equilibrium(problem, u0, opts=opts, steps=steps, min_dt=min_dt)
    params, static = eqx.partition(problem, eqx.is_inexact_array)
    t_params = _fill(eqx.filter(t_problem, eqx.is_inexact_array, replace=None), params)

    def residual(p):
        return jax.grad(eqx.combine(p, static).energy)(u, 1.0)

    _, b = jax.jvp(residual, (params,), (t_params,))  # (∂²Π/∂u∂θ) dθ
    data = jax.lax.stop_gradient(problem.hessian_values(u, 1.0))
    du = tangent_solve(problem.pattern, opts.linear_solver, data, -b)
    return (u, ok), (du, jnp.zeros_like(ok, dtype=jax.dtypes.float0))


@eqx.filter_jit
def _equilibrium_jit(problem, u0, opts, steps, min_dt):
    # jit so that eager calls (finite differences, loops) reuse one compiled solve
    return _equilibrium(problem, u0, opts=opts, steps=steps, min_dt=min_dt)


def equilibrium_with_status(problem, u0=None, opts: NewtonOptions = NewtonOptions(), steps: int = 1,
                            min_dt: float = 1e-3):
    """``(u*, converged)`` — for sweeps, where a failed point is recorded rather than raised."""
    u0 = jnp.zeros(problem.n_free) if u0 is None else u0
    return _equilibrium_jit(problem, u0, opts, steps, min_dt)


def equilibrium(problem, u0=None, opts: NewtonOptions = NewtonOptions(), steps: int = 1,
                min_dt: float = 1e-3):
    """The free DOFs at equilibrium, differentiable with respect to the problem's float leaves.

    ``u0`` (e.g. a previous solution) is a starting guess only; it is not differentiated.
    A solve that does not converge raises an error at run time (``eqx.error_if``), under jit too.
    """
    u, ok = equilibrium_with_status(problem, u0, opts, steps, min_dt)
    return eqx.error_if(u, ~ok, "equilibrium: the Newton/continuation solve did not converge "
                                "(try more continuation steps, or check the growth and constraints)")
