"""Assembly, Newton with line search and continuation, linear solvers."""

from jaxmorph.solve.newton import NewtonOptions, SolveResult, newton, solve

__all__ = ["NewtonOptions", "SolveResult", "newton", "solve"]
