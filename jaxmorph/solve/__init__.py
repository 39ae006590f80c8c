"""Solving for equilibrium. The Newton loop is :mod:`~jaxmorph.solve.newton`; the one route to an
equilibrium, continuation in growth with Newton as corrector, is :mod:`~jaxmorph.solve.continuation`
and its Python entry :func:`solve` (:mod:`~jaxmorph.solve.driver`); implicit differentiation is
:mod:`~jaxmorph.solve.implicit`. Linear solvers are objects (:mod:`~jaxmorph.solve.solvers`: ``NewtonOptions(linear_solver=Pardiso())``).
Every linear solve goes through :func:`~jaxmorph.solve.linear_solve.linear_solve`:
the sparsity pattern and backend registry (:mod:`~jaxmorph.solve.pattern`), the host direct solvers
(:mod:`~jaxmorph.solve.backends`), JAX conjugate gradients (:mod:`~jaxmorph.solve.conjugate_gradients`). The linearised response of a model is
:func:`~jaxmorph.solve.linear_response.linear_response`."""

from jaxmorph.solve.continuation import Continuation, Start
from jaxmorph.solve.driver import SolveResult, StepRecord, solve
from jaxmorph.solve.linear_response import linear_response
from jaxmorph.solve.newton import NewtonOptions, newton
from jaxmorph.solve.solvers import AMG, CG, CHOLMOD, KLU, MUMPS, Auto, LinearSolver, Pardiso, SuperLU

__all__ = ["Continuation", "NewtonOptions", "SolveResult", "Start", "StepRecord", "linear_response", "newton", "solve",
           "LinearSolver", "Auto", "Pardiso", "MUMPS", "CHOLMOD", "KLU", "SuperLU", "AMG", "CG"]
