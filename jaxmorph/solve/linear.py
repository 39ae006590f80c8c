"""Linear solvers for the Newton step ``K d = -r`` on a fixed sparsity pattern.

Two families behind one interface:

* host direct solvers (:class:`HostBackend`): scipy/MKL/SuiteSparse factorisations called from
  JIT-compiled code through an XLA custom call (:mod:`jaxmorph.solve.hostcall`). The pattern never changes during a solve, so a
  backend may keep its symbolic analysis across factorisations; the last numeric factorisation is
  kept too, keyed by the matrix values, so that an adjoint solve with the converged Hessian
  reuses it for free.
* JAX-native Krylov solvers (vmappable, GPU-friendly), see :mod:`jaxmorph.solve.krylov`.
"""

from __future__ import annotations

import abc
import hashlib
import threading
import weakref

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


class _SolverStore:
    """The host solvers of one pattern content (shared by equal :class:`SparsePattern` objects)."""

    def __init__(self):
        self.solvers: dict[str, "HostBackend"] = {}
        self.lock = threading.Lock()
        #: the live patterns with this content (compiled code names its pattern by digest)
        self.patterns: "weakref.WeakSet[SparsePattern]" = weakref.WeakSet()


#: one solver store per live pattern content; weak, so it goes when the last such pattern does
#: (a registry of owners, not a cache: nothing here outlives the problems)
_STORES: "weakref.WeakValueDictionary[str, _SolverStore]" = weakref.WeakValueDictionary()
_STORES_LOCK = threading.Lock()


class SparsePattern:
    """A fixed CSR pattern of a symmetric ``n × n`` matrix (both triangles stored).

    Hashes by content, so two problems on the same mesh and constraints share compiled code —
    and, since compiled code calls the solver of the pattern it was traced with, equal patterns
    share one store of host solvers (:meth:`solver`). Their symbolic analysis and factors live as
    long as some pattern with this content does (its problems and compiled code), and
    :meth:`release` frees them at once.
    """

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray):
        self.n = int(n)
        self.indptr = np.asarray(indptr, dtype=np.int64)
        self.indices = np.asarray(indices, dtype=np.int64)
        self.nnz = int(self.indices.size)
        h = hashlib.sha1()
        h.update(np.int64(self.n).tobytes())
        h.update(self.indptr.tobytes())
        h.update(self.indices.tobytes())
        self._digest = h.hexdigest()
        rows = np.repeat(np.arange(self.n), np.diff(self.indptr))
        #: positions of the upper triangle (col >= row) within the CSR data, in CSR order
        self.upper = np.nonzero(self.indices >= rows)[0]
        self.rows = rows
        #: position of each diagonal entry within the CSR data
        self.diag = np.nonzero(self.indices == rows)[0]
        if self.diag.size != self.n:
            raise ValueError("pattern lacks diagonal entries")
        with _STORES_LOCK:
            store = _STORES.get(self._digest)
            if store is None:
                store = _STORES[self._digest] = _SolverStore()
        self._store = store  # strong: the store lives while a pattern with this content does
        store.patterns.add(self)

    @property
    def digest(self) -> str:
        """The content hash (SHA-1 of n, indptr, indices): stable across processes."""
        return self._digest

    def solver(self, name: str | None = "auto") -> "HostBackend":
        """The host backend ``name`` (``"auto"``: the default) on this pattern, built on first use."""
        name = default_backend_name() if name in (None, "auto") else name
        st = self._store
        with st.lock:
            if name not in st.solvers:
                st.solvers[name] = make_backend(name, self)
            return st.solvers[name]

    def release(self) -> None:
        """Drop every solver held for this pattern (their analysis and factors are freed)."""
        st = self._store
        with st.lock:
            solvers, st.solvers = list(st.solvers.values()), {}
        for s in solvers:
            s.release()

    def __hash__(self) -> int:
        return hash(self._digest)

    def __eq__(self, other) -> bool:
        return isinstance(other, SparsePattern) and other._digest == self._digest

    def csr(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((np.asarray(data, dtype=np.float64), self.indices, self.indptr),
                             shape=(self.n, self.n))

    def upper_csr(self, data: np.ndarray) -> sp.csr_matrix:
        """The upper triangle as CSR (what symmetric factorisations such as Pardiso take)."""
        up = self.upper
        counts = np.bincount(self.rows[up], minlength=self.n)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return sp.csr_matrix((np.asarray(data)[up], self.indices[up], indptr), shape=(self.n, self.n))


def pattern_by_digest(digest: str) -> SparsePattern:
    """A live pattern with content ``digest`` (what a compiled solve names), or LookupError."""
    with _STORES_LOCK:
        store = _STORES.get(digest)
    for p in list(store.patterns) if store is not None else []:
        return p
    raise LookupError(f"no live sparsity pattern {digest[:12]}…: the problem this compiled solve "
                      "was built for has been garbage-collected")


class HostBackend(abc.ABC):
    """A direct solver for matrices with one fixed pattern.

    Subclasses implement :meth:`_factorize` and :meth:`_solve`; this class keeps the last
    factorisation and refactorises only when the values change.
    """

    name: str = "abstract"

    def __init__(self, pattern: SparsePattern):
        self.pattern = pattern
        self._key = None
        self._lock = threading.Lock()
        self.last_error: str | None = None
        self.factorizations = 0  # counters, for tests and benchmarks
        self.refinements = 0

    @abc.abstractmethod
    def _factorize(self, data: np.ndarray) -> None: ...

    def release(self) -> None:
        """Free the factors now (subclasses holding native memory free that too)."""
        self._key = None

    def apply_held(self, b: np.ndarray) -> np.ndarray:
        """Solve with the matrix factorised last (its checked solve: refinement repairs
        perturbed pivots of an indefinite LDLᵀ); NaN if none is held, or if it fails."""
        with self._lock:
            if self._key is None:
                return np.full(np.shape(b), np.nan)
            try:
                return np.asarray(self._solve(np.asarray(b, np.float64)), dtype=np.float64)
            except (RuntimeError, ValueError, np.linalg.LinAlgError, ArithmeticError):
                return np.full(np.shape(b), np.nan)

    def _apply_factors(self, b: np.ndarray) -> np.ndarray:
        """The held factors applied to ``b`` (a refinement step: no checks of its own)."""
        return self._solve(b)

    @abc.abstractmethod
    def _solve(self, b: np.ndarray) -> np.ndarray: ...

    def factorize(self, data: np.ndarray) -> None:
        data = np.ascontiguousarray(data, dtype=np.float64)
        key = hashlib.sha1(data.tobytes()).digest()
        if key != self._key:
            self._key = None
            self._factorize(data)
            self._key = key
            self.factorizations += 1

    def solve(self, data: np.ndarray, b: np.ndarray, reuse: bool = False, rtol: float | None = None) -> np.ndarray:
        """Solve ``K(data) x = b`` for one right-hand side (n,) or several (n, m).

        With ``reuse``, a factorisation of *other* values is kept and used as a preconditioner
        for iterative refinement on ``K(data)`` (the adjoint/tangent solve at the converged state
        reuses the factors of Newton's last iterate, whose tangent differs from the converged one
        by the last, tiny step); only if refinement stalls is ``K(data)`` factorised. ``rtol``
        (with ``reuse``): the relative residual that suffices — an inexact Newton direction
        (lagged factors) — reached within a few refinement steps or else refactorised.
        """
        b = np.asarray(b, dtype=np.float64)
        data = np.ascontiguousarray(data, dtype=np.float64)
        with self._lock:
            # One convention for failure: a singular or unsolvable tangent returns NaN (the
            # reason is kept in ``last_error``); Newton then stops with status NOT_FINITE and
            # ``solve`` raises ConvergenceError instead of continuing on a wrong direction.
            try:
                if reuse and self._key is not None:
                    x = self._refine(data, b) if rtol is None else \
                        self._krylov(data, b, rtol=max(float(rtol), 1e-13))
                    if x is not None:
                        return x
                self.factorize(data)
                return np.asarray(self._solve(b), dtype=np.float64)
            except (RuntimeError, ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._key = None
                return np.full(b.shape, np.nan)

    #: inner iterations an inexact (lagged-factor) solve may take before it refactorises
    krylov_max_iter: int = 20

    def _krylov(self, data, b, rtol: float):
        """An inexact solve of ``K(data) x = b`` to relative residual ``rtol`` by GMRES
        preconditioned with the held factors (of an earlier tangent: lagged-factor
        Newton–Krylov); None when that takes more than :attr:`krylov_max_iter` iterations — the
        held factors are too far from K(data) and it is time to refactorise."""
        if b.ndim != 1:
            return None
        key = hashlib.sha1(data.tobytes()).digest()
        if key == self._key:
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
        key = hashlib.sha1(data.tobytes()).digest()
        x = np.asarray(self._solve(b), dtype=np.float64)
        if key == self._key:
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
            rn = rn_new
        return None


class SuperLUBackend(HostBackend):
    """scipy's SuperLU with a minimum-degree ordering on A + Aᵀ (right for symmetric FE matrices)."""

    name = "superlu"

    def _factorize(self, data):
        A = self.pattern.csr(data).tocsc()
        self._lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True})

    def _solve(self, b):
        return self._lu.solve(b)

    def release(self):
        self._lu = None
        super().release()


BACKENDS: dict[str, type[HostBackend]] = {"superlu": SuperLUBackend}


def register_backend(cls: type[HostBackend]) -> type[HostBackend]:
    BACKENDS[cls.name] = cls
    return cls


def default_backend_name() -> str:
    """The fastest correct backend installed here (measurements: benchmarks/bench_linear.py).

    ``JAXMORPH_LINEAR_SOLVER`` in the environment overrides the choice.
    """
    import os

    from jaxmorph.solve.backends import PREFERENCE

    env = os.environ.get("JAXMORPH_LINEAR_SOLVER", "").strip()
    if env and env != "auto":
        return env
    return next((name for name in PREFERENCE if name in BACKENDS), "superlu")


def make_backend(name: str | None, pattern: SparsePattern) -> HostBackend:
    name = default_backend_name() if name in (None, "auto") else name
    try:
        cls = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown linear solver {name!r}; available here: {sorted(BACKENDS)}") from None
    return cls(pattern)


# registers the optional backends (pardiso, mumps, cholmod, klu) that import here; at the bottom
# because backends.py imports this module
import jaxmorph.solve.backends  # noqa: E402,F401
