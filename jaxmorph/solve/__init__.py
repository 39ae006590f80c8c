"""Solving for equilibrium: sparsity pattern and assembly, Newton with line search, the one
continuation route (cold growth continuation or path-following from a nearby equilibrium),
implicit differentiation, and the linear solvers behind one callback path."""

from jaxmorph.solve.continuation import Continuation, SolveResult, Start, StepRecord, solve
from jaxmorph.solve.newton import NewtonOptions, newton

__all__ = ["Continuation", "NewtonOptions", "SolveResult", "Start", "StepRecord", "newton", "solve"]
