"""Differentiable equilibrium ``u*(θ)`` by the implicit function theorem.

At equilibrium ``∂Π/∂u (u*(θ), θ) = 0``, so ``K du* = −(∂²Π/∂u∂θ) dθ`` with ``K = ∂²Π/∂u²``.
:func:`equilibrium` is an ``eqx.filter_custom_jvp`` whose tangent is that linear solve, written
with ``jax.lax.custom_linear_solve(symmetric=True)`` (:func:`~jaxmorph.solve.linear_solve.symmetric_solve`)
so that JAX can transpose it: forward mode (``jax.jvp``, ``jax.jacfwd``), reverse mode (one
adjoint solve per gradient) and Jacobians all work, inside ``jax.jit`` too. The tangent solve
reuses the factors Newton left on the problem's pattern (iterative refinement), so a gradient
costs back-substitutions, not a factorisation.

The primal is the same continuation as :func:`jaxmorph.solve.solve`
(:mod:`jaxmorph.solve.continuation`), cold or warm-started from a nearby equilibrium
(:class:`~jaxmorph.solve.continuation.Start`). The path is not differentiated: a hyperelastic
equilibrium does not depend on how it was reached (away from bifurcations).

What is differentiable: every float array leaf the energy reads — stretch ratios, growth frames,
material parameters, prescribed displacement values, the shell's loads. Reference geometry:
the shell computes its geometry in JAX from its ``points``, ``normals`` and ``thickness``
leaves, so those carry derivatives (growth frames and the ``volume``/``area`` scales, computed
when the problem is built, do not follow them). The solid's element geometry (``dNdX``,
``wdet``) is precomputed from the reference coordinates in numpy, so its ``points`` leaf has a
zero tangent: solid shape derivatives are not offered.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.solve.continuation import Continuation, Start, path_to_equilibrium
from jaxmorph.solve.linear_solve import symmetric_solve
from jaxmorph.solve.newton import NewtonOptions


class EquilibriumStatus(eqx.Module):
    """How :func:`equilibrium_with_status` reached its answer (arrays; vmappable)."""

    converged: jax.Array   # bool: full growth reached
    warm: jax.Array        # bool: reached along the warm path (no cold fallback)
    iterations: jax.Array  # Newton iterations, all attempts
    attempts: jax.Array    # Newton solves
    t_reached: jax.Array   # growth time reached by the last path tried


@eqx.filter_custom_jvp
def _equilibrium(problem, start, *, opts, policy):
    start = None if start is None else jax.lax.stop_gradient(start)
    out = path_to_equilibrium(problem, start, opts, policy)
    t = jnp.where(out.warm, 1.0, out.s)
    return out.u, EquilibriumStatus(converged=out.converged, warm=out.warm, iterations=out.iterations,
                                    attempts=out.attempts, t_reached=t)


def _fill(tangent, primal):
    """Symbolic-zero (None) tangents of float leaves -> explicit zeros, matching ``primal``."""
    return jax.tree.map(lambda t, p: p if p is None else (jnp.zeros_like(p) if t is None else t),
                        tangent, primal, is_leaf=lambda x: x is None)


def _zero_tangent(x):
    return np.zeros(np.shape(x), dtype=jax.dtypes.float0) if not jnp.issubdtype(jnp.result_type(x), jnp.inexact) \
        else jnp.zeros_like(x)


def _implicit_tangent(problem, t_problem, u, linear_solver):
    """``du = −K⁻¹ (∂²Π/∂u∂θ) dθ`` at the equilibrium ``u`` of ``problem``."""
    params, static = eqx.partition(problem, eqx.is_inexact_array)
    t_params = _fill(eqx.filter(t_problem, eqx.is_inexact_array, replace=None), params)

    def residual(p):
        return jax.grad(eqx.combine(p, static).energy)(u, 1.0)

    _, b = jax.jvp(residual, (params,), (t_params,))  # (∂²Π/∂u∂θ) dθ
    data = jax.lax.stop_gradient(problem.hessian_values(u, 1.0))
    return symmetric_solve(problem.pattern, linear_solver, data, -b)


@_equilibrium.def_jvp
def _equilibrium_jvp(primals, tangents, *, opts, policy):
    problem, start = primals
    t_problem, _ = tangents
    u, status = _equilibrium(problem, start, opts=opts, policy=policy)
    du = _implicit_tangent(problem, t_problem, u, opts.linear_solver)
    return (u, status), (du, jax.tree.map(_zero_tangent, status))


@eqx.filter_custom_jvp
def _at_equilibrium(problem, u, *, linear_solver):
    return jax.lax.stop_gradient(u)


@_at_equilibrium.def_jvp
def _at_equilibrium_jvp(primals, tangents, *, linear_solver):
    problem, u = primals
    t_problem, _ = tangents
    return jax.lax.stop_gradient(u), _implicit_tangent(problem, t_problem, jax.lax.stop_gradient(u), linear_solver)


def at_equilibrium(problem, u, opts: NewtonOptions = NewtonOptions()):
    """``u`` — an equilibrium of ``problem`` already computed (e.g. by :func:`jaxmorph.solve.solve`
    or :func:`equilibrium_with_status`) — as a differentiable function of the problem's float
    leaves: derivatives come from the implicit tangent at ``u`` with no new solve (and no check
    that ``u`` is converged: pass only converged states)."""
    return _at_equilibrium(problem, u, linear_solver=opts.linear_solver)


@eqx.filter_jit
def _equilibrium_jit(problem, start, opts, policy):
    # jit so that eager calls (finite differences, loops) reuse one compiled solve
    return _equilibrium(problem, start, opts=opts, policy=policy)


def equilibrium_with_status(problem, start: Start | None = None, opts: NewtonOptions = NewtonOptions(),
                            policy: Continuation = Continuation()):
    """``(u*, EquilibriumStatus)`` — for sweeps and fits, where a failed point is recorded or
    backtracked from rather than raised. ``start``: a nearby equilibrium to path-follow from
    (cold continuation is the fallback); it is not differentiated."""
    return _equilibrium_jit(problem, start, opts, policy)


def equilibrium(problem, start: Start | None = None, opts: NewtonOptions = NewtonOptions(),
                policy: Continuation = Continuation()):
    """The free DOFs at equilibrium, differentiable with respect to the problem's float leaves.

    A solve that does not converge raises an error at run time (``eqx.error_if``), under jit too.
    """
    u, status = equilibrium_with_status(problem, start, opts, policy)
    return eqx.error_if(u, ~status.converged, "equilibrium: the Newton/continuation solve did not converge "
                                              "(try more continuation steps, or check the growth and constraints)")
