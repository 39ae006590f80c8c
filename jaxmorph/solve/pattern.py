"""The sparsity pattern of the Newton step ``K d = -r`` and the registry of host solvers.

* :class:`SparsePattern`: a fixed symmetric CSR pattern; it owns the host solvers built on it
  (``pattern.solver(name)``), so their symbolic analysis and factors live as long as the
  problems and compiled code that hold the pattern.
* :data:`BACKENDS`: the host solvers installed here by name (scipy/MKL/SuiteSparse
  factorisations and pyamg multigrid, one module per family in :mod:`jaxmorph.solve.backends`),
  the default choice (:func:`default_backend_name`: direct, multigrid above a size) and
  :func:`make_backend`.

Compiled code reaches them through :func:`jaxmorph.solve.linear_solve.linear_solve` (an XLA custom
call, :mod:`jaxmorph.solve.hostcall`); the JAX-native Krylov solver is :mod:`jaxmorph.solve.conjugate_gradients`.
"""

from __future__ import annotations

import hashlib
import threading
import weakref

import numpy as np
import scipy.sparse as sp

from jaxmorph.solve.backends import INSTALLED, HostBackend, LinearSolverError, SingularMatrixError

__all__ = ["AMG_MIN_DOFS", "BACKENDS", "HostBackend", "LinearSolverError", "PREFERENCE", "SingularMatrixError",
           "SparsePattern", "available_backends", "default_backend_name", "make_backend",
           "pattern_by_digest", "register_backend", "set_default_backend"]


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

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray,
                 dof_coordinates: np.ndarray | None = None, dof_components: np.ndarray | None = None):
        self.n = int(n)
        # int32 where it fits (every mesh here): half the memory of int64 (83 of the 166 MiB
        # the fine stomach's pattern took), and what scipy and Pardiso take without a copy
        itype = np.int32 if max(self.n, int(np.asarray(indptr)[-1])) < 2**31 - 1 else np.int64
        self.indptr = np.ascontiguousarray(indptr, dtype=itype)
        self.indices = np.ascontiguousarray(indices, dtype=itype)
        self.nnz = int(self.indices.size)
        h = hashlib.sha1()
        h.update(np.int64(self.n).tobytes())
        h.update(self.indptr.tobytes())
        h.update(self.indices.tobytes())
        self._digest = h.hexdigest()
        rows = self.rows
        #: positions of the upper triangle (col >= row) within the CSR data, in CSR order
        self.upper = np.nonzero(self.indices >= rows)[0].astype(itype)
        #: position of each diagonal entry within the CSR data
        self.diag = np.nonzero(self.indices == rows)[0].astype(itype)
        del rows
        if self.diag.size != self.n:
            raise ValueError("pattern lacks diagonal entries")
        #: where each row's DOF sits (n, d) and which displacement component it is (n,), when the
        #: unknowns are nodal displacements; the AMG backend builds its rigid-body modes from them.
        #: Not part of the content hash: equal patterns share solvers, and a preconditioner built
        #: from another equal pattern's coordinates only converges differently, never wrongly.
        self.dof_coordinates = None if dof_coordinates is None else np.asarray(dof_coordinates, np.float64)
        self.dof_components = None if dof_components is None else np.asarray(dof_components, np.int8)
        if self.dof_coordinates is not None and (self.dof_coordinates.shape[0] != self.n or
                                                 self.dof_components is None or
                                                 self.dof_components.shape != (self.n,)):
            raise ValueError("dof_coordinates must be (n, d) with dof_components (n,)")
        with _STORES_LOCK:
            store = _STORES.get(self._digest)
            if store is None:
                store = _STORES[self._digest] = _SolverStore()
        self._store = store  # strong: the store lives while a pattern with this content does
        store.patterns.add(self)

    @property
    def rows(self) -> np.ndarray:
        """The row of each stored entry, (nnz,): computed when asked, not kept (as large as
        ``indices``)."""
        return np.repeat(np.arange(self.n, dtype=self.indices.dtype), np.diff(self.indptr))

    @property
    def digest(self) -> str:
        """The content hash (SHA-1 of n, indptr, indices): stable across processes."""
        return self._digest

    def solver(self, name: str | None = "auto") -> "HostBackend":
        """The host backend ``name`` (``"auto"``: the default) on this pattern, built on first use."""
        name = default_backend_name(self) if name in (None, "auto") else name
        st = self._store
        with st.lock:
            if name not in st.solvers:
                st.solvers[name] = make_backend(name, self)
            return st.solvers[name]

    def solver_errors(self) -> dict[str, str]:
        """The last error of each solver held for this pattern that has one (for messages)."""
        with self._store.lock:
            held = list(self._store.solvers.items())
        return {name: s.last_error for name, s in held if s.last_error}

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


def pattern_by_digest(digest: str) -> SparsePattern:
    """A live pattern with content ``digest`` (what a compiled solve names), or LookupError."""
    with _STORES_LOCK:
        store = _STORES.get(digest)
    for p in list(store.patterns) if store is not None else []:
        return p
    raise LookupError(f"no live sparsity pattern {digest[:12]}…: the problem this compiled solve "
                      "was built for has been garbage-collected")


#: the host backends by name: those installed here, and any :func:`register_backend` adds
BACKENDS: dict[str, type[HostBackend]] = dict(INSTALLED)

#: fastest first, from benchmarks/results/linear.json (2-core x86-64, P1/P2 elasticity 5k–100k DOFs)
PREFERENCE = ("pardiso", "mumps", "cholmod", "superlu")


def register_backend(cls: type[HostBackend]) -> type[HostBackend]:
    """Add a :class:`HostBackend` subclass to :data:`BACKENDS` under its ``name``."""
    BACKENDS[cls.name] = cls
    return cls


def available_backends() -> list[str]:
    """The registered backend names, in the order of the default choice, then the others."""
    first = [n for n in PREFERENCE if n in BACKENDS]
    return first + sorted(n for n in BACKENDS if n not in first)


#: free DOFs from which the automatic choice is the AMG backend, for a displacement field
#: (a pattern with :attr:`SparsePattern.dof_coordinates`). Growth cube, benchmarks/README.md
#: ("Large meshes"): AMG peaks lower at every size (2.0 vs 3.3 GiB at 118k DOFs; 5.8 GiB at
#: 499k, where Pardiso passed 12 GiB and was killed) but is 3.5–5x slower up to 118k; Pardiso's
#: time per iteration grows as ~n^1.7, AMG's as ~n. At 250k Pardiso would peak near twice
#: AMG's memory at ~1.5-2x its speed: on a shared 24 GB machine the memory decides. Re-measured
#: with float32 Pardiso factors at 292k DOFs: Pardiso 245 s / 5.5 GiB, AMG 309 s / 3.0 GiB.
AMG_MIN_DOFS = 250_000


#: the process default of the automatic choice (None: measured preference below); set by
#: :func:`jaxmorph.configure` (the CLI passes ``JAXMORPH_LINEAR_SOLVER`` there), never read from
#: the environment by the library
_PROCESS_DEFAULT: dict = {"name": None}


def set_default_backend(name: str | None) -> None:
    """Make ``name`` what ``Auto()`` resolves to in this process (None / ``"auto"``: the measured
    choice); ValueError for a backend not installed here."""
    if name in (None, "", "auto"):
        _PROCESS_DEFAULT["name"] = None
        return
    if name not in BACKENDS:
        raise ValueError(f"unknown linear solver {name!r}; available here: {available_backends()}")
    _PROCESS_DEFAULT["name"] = name


def default_backend_name(pattern: SparsePattern | None = None) -> str:
    """The fastest correct backend installed here for ``pattern`` (measurements:
    benchmarks/bench_linear.py, benchmarks/README.md "Large meshes").

    A direct factorisation (the first of :data:`PREFERENCE` installed); the AMG backend for a
    displacement pattern of at least :data:`AMG_MIN_DOFS` rows (without ``pattern``: the
    direct choice). A process default set by :func:`set_default_backend` overrides the choice.
    """
    if _PROCESS_DEFAULT["name"] is not None:
        return _PROCESS_DEFAULT["name"]
    if (pattern is not None and "amg" in BACKENDS and pattern.n >= AMG_MIN_DOFS
            and pattern.dof_coordinates is not None):
        return "amg"
    return next((name for name in PREFERENCE if name in BACKENDS), "superlu")


def make_backend(name: str | None, pattern: SparsePattern) -> HostBackend:
    """A new host backend ``name`` (None / ``"auto"``: the default for ``pattern``) on
    ``pattern``; ValueError for a name not registered here."""
    name = default_backend_name(pattern) if name in (None, "auto") else name
    try:
        cls = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown linear solver {name!r}; available here: {sorted(BACKENDS)}") from None
    return cls(pattern)
