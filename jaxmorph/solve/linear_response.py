"""The linearised (small-load, small-strain) response of any :class:`EnergyProblem`: one linear
solve ``u = −K⁻¹ r(0; t)`` with the tangent of the stress-free reference (linear elasticity with
the growth as an eigenstrain), or with the tangent at (0, t). The small-strain references
(Timoshenko's bilayer, the shell obstacle course of ``shared/design/SHELL.md``) solve this."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxmorph.errors import ParameterError
from jaxmorph.solve.pattern import BACKENDS
from jaxmorph.solve.linear_solve import linear_solve
from jaxmorph.solve.problem import EnergyProblem

__all__ = ["linear_response"]


@eqx.filter_jit
def _rhs_and_tangent(problem, t, at_reference: bool):
    u0 = jnp.zeros(problem.n_free)
    return problem.residual(u0, t), problem.hessian_values(u0, jnp.zeros_like(t) if at_reference else t)


def _spd_solver() -> str:
    return next((n for n in ("cholmod", "pardiso-spd") if n in BACKENDS), "auto")


def linear_response(problem: EnergyProblem, t=1.0, linear_solver: str | None = None, tangent_at: str = "reference"):
    """The small-load / small-strain (linearised) solution ``u = −K⁻¹ r(0; t)``.

    ``tangent_at="reference"`` (default): K is the tangent of the *stress-free* reference
    (growth and loads off, t = 0), i.e. linear elasticity with the growth as an eigenstrain —
    what the small-strain references (Timoshenko's bilayer, the shell obstacle course) solve.
    ``tangent_at="t"``: K at (u = 0, t), i.e. one Newton step from the reference, which includes
    the geometric stiffness of the growth-induced pre-stress (not a linear theory).
    ``linear_solver``: a backend name; default a Cholesky backend where installed (the
    stress-free tangent is SPD once rigid modes are removed), else "auto".
    """
    if tangent_at not in ("reference", "t"):
        raise ParameterError(f"tangent_at must be 'reference' or 't', got {tangent_at!r}")
    t = jnp.asarray(t, jnp.float64)
    g, data = _rhs_and_tangent(problem, t, tangent_at == "reference")
    name = (_spd_solver() if tangent_at == "reference" else "auto") if linear_solver is None else linear_solver
    return linear_solve(problem.pattern, name, data, -g)
