"""Linear solvers as objects (Lineax's shape): ``NewtonOptions(linear_solver=Pardiso())``.

A solver object names a method and its options; it is static (hashable), so one compiled
program serves every call with the same choice. Its state — the symbolic analysis and the
factors of a matrix — belongs to the sparsity pattern it is applied to
(:meth:`jaxmorph.solve.pattern.SparsePattern.solver`): it lives as long as the problems and
compiled code that hold that pattern and is freed with it (:func:`jaxmorph.solve.linear_solve.release`).

* :class:`Auto` — the fastest correct host solver installed here for the pattern (a direct
  factorisation; multigrid for displacement patterns above
  :data:`~jaxmorph.solve.pattern.AMG_MIN_DOFS`), or the process default set by
  :func:`jaxmorph.configure` (the CLI's ``JAXMORPH_LINEAR_SOLVER``);
* :class:`Pardiso`, :class:`MUMPS`, :class:`CHOLMOD`, :class:`KLU`, :class:`SuperLU` — host direct
  factorisations; :class:`AMG` — smoothed-aggregation multigrid with CG (host);
* :class:`CG` — JAX-native conjugate gradients (vmappable, any device).

A backend name (``"pardiso"``, ``"auto"``, ``"cg"``) is accepted wherever a solver object is, as
a shorthand (:func:`as_solver`).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx

from jaxmorph.errors import ParameterError

__all__ = ["LinearSolver", "Auto", "Pardiso", "MUMPS", "CHOLMOD", "KLU", "SuperLU", "AMG", "CG", "as_solver",
           "solver_name"]


class LinearSolver(eqx.Module):
    """Abstract: a linear solver for the symmetric systems of the engine (static; see the module)."""

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """The backend name the host call resolves (``auto`` and ``cg`` included)."""


class Auto(LinearSolver):
    """The default choice for each pattern (module docstring)."""

    @property
    def name(self) -> str:
        return "auto"


class _Named(LinearSolver):
    backend: ClassVar[str] = ""

    @property
    def name(self) -> str:
        return self.backend


class Pardiso(_Named):
    """MKL Pardiso (``pypardiso``; x86-64): Cholesky, symmetric-indefinite LDLᵀ fallback."""

    backend: ClassVar[str] = "pardiso"


class MUMPS(_Named):
    """Sequential MUMPS (``python-mumps``), symmetric LDLᵀ."""

    backend: ClassVar[str] = "mumps"


class CHOLMOD(_Named):
    """SuiteSparse CHOLMOD (``scikit-sparse``), LU fallback when not positive definite."""

    backend: ClassVar[str] = "cholmod"


class KLU(_Named):
    """SuiteSparse KLU (``klujax``)."""

    backend: ClassVar[str] = "klu"


class SuperLU(_Named):
    """scipy's SuperLU (always installed)."""

    backend: ClassVar[str] = "superlu"


class AMG(_Named):
    """pyamg smoothed-aggregation multigrid preconditioning CG (rigid-body modes; host)."""

    backend: ClassVar[str] = "amg"


class CG(_Named):
    """JAX-native conjugate gradients (no host call; vmappable)."""

    backend: ClassVar[str] = "cg"


_BY_NAME = {c.backend: c for c in (Pardiso, MUMPS, CHOLMOD, KLU, SuperLU, AMG, CG)}


def as_solver(solver) -> LinearSolver:
    """A :class:`LinearSolver` from itself, a backend name, or None (:class:`Auto`)."""
    if isinstance(solver, LinearSolver):
        return solver
    if solver is None or solver == "auto":
        return Auto()
    if isinstance(solver, str):
        cls = _BY_NAME.get(solver)
        return cls() if cls is not None else _Custom(solver)
    raise ParameterError(f"linear_solver must be a LinearSolver (e.g. jaxmorph.solve.Pardiso()) or a backend "
                         f"name, got {type(solver).__name__}")


class _Custom(LinearSolver):
    """A backend registered by name (:func:`jaxmorph.solve.pattern.register_backend`)."""

    backend: str = eqx.field(static=True)

    @property
    def name(self) -> str:
        return self.backend


def solver_name(solver) -> str:
    """The backend name of a solver object or name."""
    return as_solver(solver).name
