"""The host direct solver on one fixed sparsity pattern: :class:`HostBackend`.

A backend owns its symbolic analysis (once per pattern) and its last numeric factorisation (kept
while the matrix values are the same, so an adjoint solve with the converged Hessian reuses it),
and checks every solution it returns (one sparse mat-vec): a solution that is not finite, a
normwise backward error ``‖Ax − b‖ / (‖A‖ ‖x‖ + ‖b‖)`` above :attr:`HostBackend.backward_error_limit`
after up to two steps of iterative refinement, or a growth ``‖A‖ ‖x‖ / ‖b‖`` (a lower bound of
the condition number) above :attr:`HostBackend.growth_limit` raises :class:`SingularMatrixError`
instead of returning garbage. A singular system that is *consistent* (``b`` in the range of
``A``) may be solved anyway: the answer then satisfies ``Ax = b`` to working precision.

A family (:mod:`jaxmorph.solve.backends`) fills in hooks only: :meth:`~HostBackend._analyze`,
:meth:`~HostBackend._factor_values`, :meth:`~HostBackend._raw_solve`, and where it needs them
:meth:`~HostBackend._perturbed`, :meth:`~HostBackend._free`, :meth:`~HostBackend._info`.
Variants of a family differ by class data (:func:`variant`), never by overriding a method.
"""

from __future__ import annotations

import abc
import threading

import numpy as np
import scipy.sparse.linalg as spla

from jaxmorph import malloc
from jaxmorph.errors import JaxmorphError

__all__ = ["LinearSolverError", "SingularMatrixError", "HostBackend", "variant"]

#: what a failed factorisation or solve raises (turned into NaN by :meth:`HostBackend.solve`)
_FAILURES = (RuntimeError, ValueError, np.linalg.LinAlgError, ArithmeticError)


class LinearSolverError(JaxmorphError, RuntimeError):
    """A sparse direct solver failed (out of memory, bad input, internal error)."""


class SingularMatrixError(JaxmorphError, ValueError):
    """The tangent matrix is singular or numerically singular to working precision.

    Typical causes: missing Dirichlet conditions (a rigid-body mode), an element that has
    collapsed, or a Newton iterate at a bifurcation point.
    """


class HostBackend(abc.ABC):
    """A checked direct solver for symmetric matrices on one :class:`~jaxmorph.solve.pattern.SparsePattern`.

    ``solve(data, b)``: ``data`` the (nnz,) CSR values on the pattern, ``b`` (n,) or (n, m);
    refactorises only when the values change. Errors of a factorisation become an all-NaN
    answer there (the convention for Newton, reason in :attr:`last_error`); ``_factorize`` /
    ``_solve`` raise them.
    """

    name: str = "abstract"
    #: normwise backward error ``‖r‖∞ / (‖A‖∞ ‖x‖∞ + ‖b‖∞)`` accepted after refinement (a
    #: backward-stable factorisation gives ~1e-16 whatever the conditioning)
    backward_error_limit: float = 1e-10
    #: refine (at most ``max_refine`` steps) while the backward error is above this
    refine_above: float = 1e-14
    max_refine: int = 2
    #: relative residual ``‖r‖ / ‖b‖`` accepted when the factorisation perturbed pivots
    perturbed_residual_limit: float = 1e-8
    #: ``‖A‖∞ ‖x‖∞ / ‖b‖∞`` above this (a lower bound of κ∞(A)) means numerically singular
    growth_limit: float = 1e13
    #: whether the backend factorises symmetric indefinite matrices (tests use it)
    supports_indefinite: bool = True
    #: False: solutions are returned unchecked (a benchmark variant that measures the checks)
    check_solutions: bool = True
    #: inner iterations an inexact (lagged-factor) solve may take before it refactorises
    krylov_max_iter: int = 20
    #: a solve with an ``accuracy`` (a Newton direction) stops refining once its relative
    #: residual is below it and its backward error below this (well inside the check's limit)
    accuracy_backward: float = 2e-11

    def __init__(self, pattern):
        self.pattern = pattern
        self._held = False  # whether factors are held (of the values in self._A)
        self._accuracy = None  # the relative residual that suffices for the solve under way
        self._lock = threading.Lock()
        self._analysed = False
        self._A = None
        self._anorm = 0.0
        self.last_error: str | None = None
        # counters, for tests and benchmarks
        self.factorizations = 0
        self.refinements = 0
        self.solves = 0
        self.refinement_steps = 0

    # ------------------------------------------------------------------ hooks of a family
    def _analyze(self) -> None:
        """Symbolic analysis (ordering) of the fixed pattern; default: nothing to do."""

    @abc.abstractmethod
    def _factor_values(self, data: np.ndarray) -> None:
        """Numeric factorisation of the (nnz,) CSR values (a private copy)."""

    @abc.abstractmethod
    def _raw_solve(self, b: np.ndarray) -> np.ndarray:
        """The held factors applied to ``b`` (n,) or (n, m), no checks."""

    def _perturbed(self) -> bool:
        """Whether the last factorisation replaced tiny pivots (static pivoting)."""
        return False

    def _free(self) -> None:
        """Free native memory held by the analysis and factors (default: none)."""

    def _info(self) -> dict:
        """Family-specific diagnostics of the last factorisation."""
        return {}

    # ------------------------------------------------------------------ factorisation
    def analyze(self) -> None:
        """Run the symbolic analysis now (otherwise done by the first factorisation)."""
        if not self._analysed:
            # the first solve on a pattern runs right after its program was compiled: give the
            # compiler's freed memory back before the factorisation needs some (jaxmorph.malloc)
            malloc.trim()
            self._analyze()
            self._analysed = True

    def _factorize(self, data: np.ndarray) -> None:
        self.analyze()
        if not np.all(np.isfinite(data)):
            raise ValueError(f"{self.name}: the matrix has non-finite entries")
        # keep a private copy: the caller may reuse its buffer
        self._A = self.pattern.csr(np.array(data, dtype=np.float64, copy=True))
        self._anorm = float(abs(self._A).sum(axis=1).max()) if self.pattern.nnz else 0.0
        if self._anorm == 0.0:
            raise SingularMatrixError(f"{self.name}: the matrix is zero")
        self._factor_values(self._A.data)

    def factorize(self, data: np.ndarray) -> None:
        """Factorise ``K(data)`` unless these values are the ones held."""
        data = np.ascontiguousarray(data, dtype=np.float64)
        if not self._holds(data):
            self._held = False
            self._factorize(data)
            self._held = True
            self.factorizations += 1

    def _holds(self, data: np.ndarray) -> bool:
        """Whether the factors held are of exactly these values (compared with the private
        copy: a memory-speed pass, not a hash of the values)."""
        return bool(self._held) and data.shape == self._A.data.shape and np.array_equal(data, self._A.data)

    def release(self) -> None:
        """Free the analysis and factors now (also done on garbage collection)."""
        self._free()
        self._A = None
        self._analysed = False
        self._held = False

    def info(self) -> dict:
        """Diagnostics of the last factorisation (for benchmarks and logs)."""
        return dict(name=self.name, n=self.pattern.n, nnz=self.pattern.nnz,
                    factorizations=self.factorizations, solves=self.solves,
                    checked_refinement_steps=self.refinement_steps, **self._info())

    # ------------------------------------------------------------------ solves
    def _apply_factors(self, b: np.ndarray) -> np.ndarray:
        """The held factors applied to ``b`` (a refinement step: no checks of its own)."""
        b = np.asarray(b, dtype=np.float64)
        return np.asarray(self._raw_solve(b), dtype=np.float64).reshape(b.shape)

    def _solve(self, b: np.ndarray) -> np.ndarray:
        """The checked solve with the held factors (raises SingularMatrixError)."""
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.pattern.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, the matrix {self.pattern.n}")
        self.solves += 1
        if b.ndim == 2 and b.shape[1] == 0:
            return np.zeros_like(b)
        x = self._apply_factors(b)
        return self._check(x, b) if self.check_solutions else x

    def apply_held(self, b: np.ndarray) -> np.ndarray:
        """Solve with the matrix factorised last (its checked solve: refinement repairs
        perturbed pivots of an indefinite LDLᵀ); NaN if none is held, or if it fails."""
        with self._lock:
            if not self._held:
                return np.full(np.shape(b), np.nan)
            try:
                return np.asarray(self._solve(np.asarray(b, np.float64)), dtype=np.float64)
            except _FAILURES:
                return np.full(np.shape(b), np.nan)

    def solve(self, data: np.ndarray, b: np.ndarray, reuse: bool = False, rtol: float | None = None,
              accuracy: float | None = None) -> np.ndarray:
        """Solve ``K(data) x = b`` for one right-hand side (n,) or several (n, m).

        With ``reuse``, a factorisation of *other* values is kept and used as a preconditioner
        for iterative refinement on ``K(data)`` (the adjoint/tangent solve at the converged state
        reuses the factors of Newton's last iterate, whose tangent differs from the converged one
        by the last, tiny step); only if refinement stalls is ``K(data)`` factorised. ``rtol``
        (with ``reuse``): the relative residual that suffices — an inexact Newton direction
        (lagged factors) — reached within a few refinement steps or else refactorised.
        ``accuracy``: refinement of the fresh factors' solution may stop at this relative
        residual (a Newton direction: Newton's own test decides the final accuracy) instead of
        at working precision (mixed-precision factors then need 1 refinement step, not 3-4).
        """
        b = np.asarray(b, dtype=np.float64)
        data = np.ascontiguousarray(data, dtype=np.float64)
        with self._lock:
            # One convention for failure: a singular or unsolvable tangent returns NaN (the
            # reason is kept in ``last_error``); Newton then stops with status NOT_FINITE and
            # ``solve`` raises ConvergenceError instead of continuing on a wrong direction.
            self._accuracy = accuracy
            try:
                if reuse and self._held:
                    x = self._refine(data, b) if rtol is None else \
                        self._krylov(data, b, rtol=max(float(rtol), 1e-13))
                    if x is not None:
                        return x
                self.factorize(data)
                return np.asarray(self._solve(b), dtype=np.float64)
            except _FAILURES as exc:
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._held = False
                return np.full(b.shape, np.nan)
            finally:
                self._accuracy = None

    def _good_enough(self, r, b, eta: float) -> bool:
        """A solve with an ``accuracy`` may stop refining: relative residual and backward error
        small enough."""
        if self._accuracy is None or eta > self.accuracy_backward:
            return False
        bn = np.linalg.norm(b, axis=0)
        rel = np.linalg.norm(r, axis=0) / np.where(bn > 0, bn, 1.0)
        return bool(np.max(rel) <= self._accuracy)

    def _check(self, x, b):
        """Refine if needed, then reject a solution that is not finite, whose normwise backward
        error ``‖r‖ / (‖A‖ ‖x‖ + ‖b‖)`` (∞-norms, per column) stays above
        :attr:`backward_error_limit`, or whose growth ``‖A‖ ‖x‖ / ‖b‖`` (a lower bound of
        κ∞(A)) is above :attr:`growth_limit`."""
        A = self._A
        anorm = self._anorm
        binf = np.max(np.abs(b), axis=0)
        eta = np.inf
        for step in range(self.max_refine + 1):
            if not np.all(np.isfinite(x)):
                raise SingularMatrixError(
                    f"{self.name}: the solution is not finite — the matrix is singular "
                    f"(n = {self.pattern.n})")
            r = b - A @ x
            denom = anorm * np.max(np.abs(x), axis=0) + binf
            eta = float(np.max(np.max(np.abs(r), axis=0) / np.where(denom > 0, denom, 1.0)))
            if eta <= self.refine_above or step == self.max_refine or self._good_enough(r, b, eta):
                break
            x = x + self._apply_factors(r)
            self.refinement_steps += 1
        if self._perturbed():
            # the factors are those of a perturbed matrix: backward stability says nothing,
            # only a small residual shows that refinement repaired the perturbation
            bn = np.linalg.norm(b, axis=0)
            rel = float(np.max(np.linalg.norm(r, axis=0) / np.where(bn > 0, bn, 1.0)))
            if rel > self.perturbed_residual_limit:
                raise SingularMatrixError(
                    f"{self.name}: relative residual {rel:.1e} after refinement of a factorisation "
                    f"with perturbed pivots — the matrix is singular or numerically singular "
                    f"(n = {self.pattern.n})")
        if eta > self.backward_error_limit:
            raise SingularMatrixError(
                f"{self.name}: backward error {eta:.1e} after refinement (limit "
                f"{self.backward_error_limit:.0e}) — the matrix is singular or numerically "
                f"singular (n = {self.pattern.n})")
        with np.errstate(divide="ignore", invalid="ignore"):
            growth = float(np.max(np.where(
                binf > 0, anorm * np.max(np.abs(x), axis=0) / np.where(binf > 0, binf, 1.0), 0.0)))
        if growth > self.growth_limit:
            raise SingularMatrixError(
                f"{self.name}: ‖A‖‖x‖/‖b‖ = {growth:.1e} — the matrix is numerically singular "
                f"(condition number ≥ {growth:.0e}, n = {self.pattern.n})")
        return x

    # ------------------------------------------------------------------ reuse of other factors
    def _krylov(self, data, b, rtol: float):
        """An inexact solve of ``K(data) x = b`` to relative residual ``rtol`` by GMRES
        preconditioned with the held factors (of an earlier tangent: lagged-factor
        Newton–Krylov); None when that takes more than :attr:`krylov_max_iter` iterations — the
        held factors are too far from K(data) and it is time to refactorise."""
        if b.ndim != 1:
            return None
        if self._holds(data):
            return np.asarray(self._solve(b), dtype=np.float64)
        A = self.pattern.csr(data)
        n = self.pattern.n
        M = spla.LinearOperator((n, n), matvec=lambda r: self._apply_factors(np.asarray(r, np.float64)),
                                dtype=np.float64)
        x, info = spla.gmres(A, b, x0=self._apply_factors(b), rtol=rtol, atol=0.0, M=M,
                             restart=self.krylov_max_iter, maxiter=1)
        if info != 0 or not np.all(np.isfinite(x)):
            return None
        r = b - A @ x
        if not np.linalg.norm(r) <= rtol * (np.linalg.norm(b) or 1.0) * 1.01:
            return None
        self.refinements += 1
        return x

    def _refine(self, data, b, max_iter: int = 30, rtol: float = 1e-13, backward: float = 1e-14,
                stalled_ok: float = 1e-12):
        """Iterative refinement on ``K(data)`` preconditioned by the held factors. Done when the
        relative residual is below ``rtol`` or the normwise backward error
        ``‖r‖ / (‖A‖ ‖x‖ + ‖b‖)`` below ``backward`` (what a fresh backward-stable solve gives,
        whatever the conditioning); a stall is accepted at ``stalled_ok`` (round-off floor of
        an ill-conditioned K), else None: the held factors are too far from K(data)."""
        x = np.asarray(self._solve(b), dtype=np.float64)
        if self._holds(data):
            return x
        A = self.pattern.csr(data)
        anorm = float(abs(A).sum(axis=1).max()) if self.pattern.nnz else 0.0
        bn = np.linalg.norm(b) or 1.0

        def eta(x, r):
            return float(np.max(np.abs(r)) / (anorm * np.max(np.abs(x)) + np.max(np.abs(b)) + 1e-300))

        r = b - A @ x
        rn = np.linalg.norm(r)
        for _ in range(max_iter):
            if rn <= rtol * bn or eta(x, r) <= backward:
                self.refinements += 1
                return x
            x_new = x + self._apply_factors(r)
            r_new = b - A @ x_new
            rn_new = np.linalg.norm(r_new)
            if not rn_new < 0.5 * rn:  # stalled
                if eta(x, r) <= stalled_ok:
                    self.refinements += 1
                    return x
                return None
            x, r, rn = x_new, r_new, rn_new
        return None


def variant(family: type[HostBackend], name: str, doc: str, **data) -> type[HostBackend]:
    """A variant of backend ``family`` that differs by class data only (a benchmark's other
    ordering, one fixed mtype), named ``name``."""
    title = "".join(p.capitalize() for p in name.replace("_", "-").split("-"))
    return type(f"{title}Backend", (family,), {"name": name, "__doc__": doc,
                                                "__module__": family.__module__, **data})
