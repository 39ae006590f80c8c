"""Additional host direct solvers for :mod:`jaxmorph.solve.linear`, each registered only if its
package imports here.

=============  ==========================================  ===================================
name           package (pip)                                method
=============  ==========================================  ===================================
``pardiso``    ``pypardiso`` (pulls ``mkl``; x86-64 only)   MKL Pardiso on the upper triangle:
                                                            Cholesky (mtype 2), symmetric
                                                            indefinite LDLᵀ (mtype −2) when the
                                                            matrix is not positive definite;
                                                            METIS ordering once per pattern
                                                            (phase 11), numeric factorisation
                                                            per values (phase 22)
``mumps``      ``python-mumps`` (needs libmumps-seq-dev)    sequential MUMPS, symmetric LDLᵀ,
                                                            analysis once per pattern
``cholmod``    ``scikit-sparse`` (needs libsuitesparse-dev) CHOLMOD supernodal LLᵀ, symbolic
                                                            analysis once; LU fallback when
                                                            the matrix is not positive definite
``klu``        ``klujax``                                   KLU (SuiteSparse), symbolic
                                                            analysis once (slow on 3-D FE)
``superlu``    scipy                                        SuperLU, replaces the entry of
                                                            :mod:`linear`: same ordering, a
                                                            diagonal pivot threshold of 0.01
                                                            (not 0), and the checks below
=============  ==========================================  ===================================

Every backend here checks each solution (one sparse mat-vec): a solution that is not finite, a
normwise backward error ``‖Ax − b‖ / (‖A‖ ‖x‖ + ‖b‖)`` above
:attr:`CheckedBackend.backward_error_limit` after up to two steps of iterative refinement, or a
growth ``‖A‖ ‖x‖ / ‖b‖`` (a lower bound of the condition number) above
:attr:`CheckedBackend.growth_limit` raises :class:`SingularMatrixError` instead of returning
garbage. A singular system that is *consistent* (``b`` in the range of ``A``) may be solved
anyway: the answer then satisfies ``Ax = b`` to working precision.

Errors are raised from ``_factorize`` / ``_solve``; :meth:`HostBackend.solve` turns those of the
factorisation into an all-NaN answer (its convention for Newton), those of the solve propagate.

See ``benchmarks/bench_linear.py`` for the measurements behind :func:`linear.default_backend_name`.
"""

from __future__ import annotations

import ctypes
import threading
import weakref

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxmorph.errors import JaxmorphError
from jaxmorph.solve.linear import (
    BACKENDS,
    HostBackend,
    SparsePattern,
    SuperLUBackend,
    register_backend,
)

__all__ = [
    "LinearSolverError",
    "SingularMatrixError",
    "CheckedBackend",
    "CheckedSuperLUBackend",
    "available_backends",
]


class LinearSolverError(JaxmorphError, RuntimeError):
    """A sparse direct solver failed (out of memory, bad input, internal error)."""


class SingularMatrixError(JaxmorphError, ValueError):
    """The tangent matrix is singular or numerically singular to working precision.

    Typical causes: missing Dirichlet conditions (a rigid-body mode), an element that has
    collapsed, or a Newton iterate at a bifurcation point.
    """


# --------------------------------------------------------------------------- common checks


class CheckedBackend(HostBackend):
    """A :class:`HostBackend` that verifies every solution it returns.

    Subclasses implement :meth:`_factor_values` (numeric factorisation; the symbolic analysis is
    in :meth:`analyze`, done once per instance) and :meth:`_raw_solve`.
    """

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

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        self._analysed = False
        self._A = None
        self._anorm = 0.0
        self.solves = 0
        self.refinement_steps = 0

    # -- to implement
    def _analyze(self) -> None:
        """Symbolic analysis (ordering) of the fixed pattern; default: nothing to do."""

    def _factor_values(self, data: np.ndarray) -> None:
        raise NotImplementedError

    def _raw_solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _perturbed(self) -> bool:
        """Whether the last factorisation replaced tiny pivots (static pivoting)."""
        return False

    # -- HostBackend interface
    def analyze(self) -> None:
        """Run the symbolic analysis now (otherwise done by the first factorisation)."""
        if not self._analysed:
            self._analyze()
            self._analysed = True

    def _factorize(self, data):
        self.analyze()
        if not np.all(np.isfinite(data)):
            raise ValueError(f"{self.name}: the matrix has non-finite entries")
        # keep a private copy: the caller may reuse its buffer
        self._A = self.pattern.csr(np.array(data, dtype=np.float64, copy=True))
        self._anorm = float(abs(self._A).sum(axis=1).max()) if self.pattern.nnz else 0.0
        if self._anorm == 0.0:
            raise SingularMatrixError(f"{self.name}: the matrix is zero")
        self._factor_values(self._A.data)

    def _solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.pattern.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, the matrix {self.pattern.n}")
        self.solves += 1
        if b.ndim == 2 and b.shape[1] == 0:
            return np.zeros_like(b)
        x = np.asarray(self._raw_solve(b), dtype=np.float64).reshape(b.shape)
        return self._check(x, b)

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
            if eta <= self.refine_above or step == self.max_refine:
                break
            x = x + np.asarray(self._raw_solve(r), dtype=np.float64).reshape(b.shape)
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

    def release(self) -> None:
        self._A = None
        super().release()

    def _apply_factors(self, b):
        b = np.asarray(b, dtype=np.float64)
        return np.asarray(self._raw_solve(b), dtype=np.float64).reshape(b.shape)

    def info(self) -> dict:
        """Diagnostics of the last factorisation (for benchmarks and logs)."""
        return dict(name=self.name, n=self.pattern.n, nnz=self.pattern.nnz,
                    factorizations=self.factorizations, solves=self.solves,
                    checked_refinement_steps=self.refinement_steps)


# --------------------------------------------------------------------------- SuperLU


class CheckedSuperLUBackend(CheckedBackend):
    """scipy SuperLU with the checks of :class:`CheckedBackend`.

    Ordering: ``MMD_AT_PLUS_A`` was the fastest of scipy's four on the benchmark matrices (see
    ``benchmarks/results/linear.json``); the diagonal pivot threshold 0.01 keeps the symmetric
    mode's diagonal pivots unless one is very small (indefinite matrices), which a threshold of 0
    would take blindly.
    """

    name = "superlu"
    permc_spec = "MMD_AT_PLUS_A"
    diag_pivot_thresh = 0.01

    def _factor_values(self, data):
        # CSR of a symmetric matrix is its CSC: no transposition needed
        A = sp.csc_matrix((data, self.pattern.indices, self.pattern.indptr),
                          shape=(self.pattern.n, self.pattern.n))
        try:
            self._lu = spla.splu(A, permc_spec=self.permc_spec,
                                 diag_pivot_thresh=self.diag_pivot_thresh,
                                 options={"SymmetricMode": True})
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SingularMatrixError(f"{self.name}: {exc} (n = {self.pattern.n})") from None

    def _raw_solve(self, b):
        return self._lu.solve(b)

    def release(self):
        self._lu = None
        super().release()


register_backend(CheckedSuperLUBackend)

#: variants that lost the benchmark, not registered: ``bench_linear.py --extra`` runs them
EXTRA_BACKENDS: dict[str, type[HostBackend]] = {"superlu-plain": SuperLUBackend}

for _spec in ("COLAMD", "MMD_ATA"):
    _cls = type(f"SuperLU{_spec}Backend", (CheckedSuperLUBackend,),
                {"name": f"superlu-{_spec.lower()}", "permc_spec": _spec, "__module__": __name__,
                 "__doc__": f"SuperLU with the {_spec} ordering (benchmark only)."})
    EXTRA_BACKENDS[_cls.name] = _cls


# --------------------------------------------------------------------------- MKL Pardiso

_PARDISO_ERRORS = {
    -1: "input inconsistent",
    -2: "not enough memory",
    -3: "reordering problem",
    -4: "zero or negative pivot: the matrix is singular (or, for mtype 2, not positive definite)",
    -5: "unclassified (internal) error",
    -6: "reordering failed",
    -7: "diagonal matrix is singular",
    -8: "32-bit integer overflow problem",
    -9: "not enough memory for out-of-core",
    -10: "error opening out-of-core files",
    -11: "read/write error with out-of-core files",
    -12: "pardiso_64 called from 32-bit library",
}

_MKL = None


def _load_mkl():
    """The mkl_rt library, found the way pypardiso finds it (env var, ld path, sys.prefix)."""
    global _MKL
    if _MKL is None:
        from pypardiso import PyPardisoSolver  # raises ImportError without mkl_rt

        lib = PyPardisoSolver().libmkl
        fn = lib.pardiso
        i32p = ctypes.POINTER(ctypes.c_int32)
        fn.argtypes = [ctypes.POINTER(ctypes.c_int64), i32p, i32p, i32p, i32p, i32p,
                       ctypes.c_void_p, i32p, i32p, i32p, i32p, i32p, i32p,
                       ctypes.c_void_p, ctypes.c_void_p, i32p]
        fn.restype = None
        _MKL = lib
    return _MKL


def mkl_threads() -> int:
    """How many threads MKL will use (``MKL_NUM_THREADS`` / ``OMP_NUM_THREADS``, else cores)."""
    f = _load_mkl().MKL_Get_Max_Threads
    f.restype = ctypes.c_int
    return int(f())


def _i32(x):
    return ctypes.byref(ctypes.c_int32(int(x)))


def _pardiso_release(pt, iparm, mtype, n):
    """Phase −1: free everything Pardiso holds for this handle (finaliser; must not raise).

    ``iparm`` must be the handle's own: phase −1 reads it (with iparm[23] = 1, a zeroed array
    here made MKL 2026.2 crash)."""
    if not pt.any():
        return
    try:
        lib = _load_mkl()
        dummy_i = np.zeros(1, dtype=np.int32)
        err = ctypes.c_int32(0)
        i32p = ctypes.POINTER(ctypes.c_int32)
        lib.pardiso(pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), _i32(1), _i32(1),
                    _i32(mtype), _i32(-1), _i32(n), None, dummy_i.ctypes.data_as(i32p),
                    dummy_i.ctypes.data_as(i32p), None, _i32(1), iparm.ctypes.data_as(i32p),
                    _i32(0), None, None, ctypes.byref(err))
        pt[:] = 0
    except Exception:  # noqa: BLE001 - interpreter shutdown
        pass


class _PardisoHandle:
    """One Pardiso instance (``pt``, ``iparm``) of a given ``mtype`` on a shared matrix layout."""

    def __init__(self, lib, mtype: int, n: int, ia, ja, a):
        self.lib, self.mtype, self.n = lib, mtype, n
        self.ia, self.ja, self.a = ia, ja, a
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = self._default_iparm(mtype)
        self.perm = np.zeros(n, dtype=np.int32)
        self.analysed = False
        self.finalizer = weakref.finalize(self, _pardiso_release, self.pt, self.iparm, mtype, n)

    @staticmethod
    def _default_iparm(mtype):
        ip = np.zeros(64, dtype=np.int32)
        ip[0] = 1    # use the values below, not the defaults
        ip[1] = 2    # METIS nested dissection (3, OpenMP METIS, was not faster on 2 cores)
        ip[3] = 0    # no iterative CGS solve
        ip[4] = 0    # no user permutation
        ip[5] = 0    # solution in x, b untouched
        ip[7] = 0    # iterative refinement: automatic (2 steps when pivots were perturbed)
        ip[9] = 8    # pivot perturbation 1e-8 ‖A‖ (mtype −2)
        ip[10] = 0   # no scaling (would make the analysis depend on the values)
        ip[12] = 0   # no weighted matching (idem)
        ip[17] = -1  # report nnz(L)
        ip[18] = -1  # report Mflops of the factorisation
        ip[20] = 1 if mtype == -2 else 0  # Bunch–Kaufman 1x1 and 2x2 pivoting for mtype −2
        ip[23] = 0   # classic one-level parallel factorisation
        ip[26] = 0   # no matrix checker (the pattern is built here)
        ip[34] = 1   # zero-based indexing
        return ip

    def call(self, phase, b=None, x=None, nrhs=1):
        i32p = ctypes.POINTER(ctypes.c_int32)
        err = ctypes.c_int32(0)
        self.lib.pardiso(
            self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), _i32(1), _i32(1),
            _i32(self.mtype), _i32(phase), _i32(self.n),
            self.a.ctypes.data, self.ia.ctypes.data_as(i32p), self.ja.ctypes.data_as(i32p),
            self.perm.ctypes.data_as(i32p), _i32(nrhs), self.iparm.ctypes.data_as(i32p),
            _i32(0), None if b is None else b.ctypes.data, None if x is None else x.ctypes.data,
            ctypes.byref(err))
        return err.value

    def check(self, code, phase):
        if code != 0:
            msg = _PARDISO_ERRORS.get(code, "unknown error")
            text = (f"pardiso (mtype {self.mtype}) phase {phase}: {msg} (error {code}, "
                    f"n = {self.n})")
            raise (SingularMatrixError if code in (-4, -7) else LinearSolverError)(text)

    def analyse(self):
        if not self.analysed:
            self.check(self.call(11), 11)
            self.analysed = True

    def free_factors(self):
        """Phase 0: release L and U, keep the analysis."""
        if self.analysed and self.pt.any():
            self.call(0)

    def release(self):
        self.finalizer()
        self.analysed = False


class PardisoBackend(CheckedBackend):
    """MKL Pardiso through ctypes (the library that ``pypardiso`` ships and finds).

    * Cholesky first (``mtype = 2``, 20–30 % faster than LDLᵀ on the benchmark matrices); when
      that meets a non-positive pivot (error −4: the matrix is not positive definite) the same
      values are factorised as real symmetric indefinite (``mtype = −2``: Bunch–Kaufman
      pivoting within supernodes, small pivots perturbed to ``1e-8 ‖A‖`` and repaired by
      iterative refinement). After an indefinite matrix the next factorisation goes straight
      to LDLᵀ, until one has no negative eigenvalue and no perturbed pivot. The LDLᵀ gives the
      inertia (number of negative eigenvalues) in :meth:`info`.
    * Only the upper triangle is passed, zero-based, column indices sorted in each row (the
      pattern stores every diagonal entry, which Pardiso needs for a symmetric matrix).
    * Phase 11 (METIS nested dissection, purely structural since scaling/matching are off)
      once per pattern and mtype, phase 22 per new values, phase 33 per solve (several
      right-hand sides in one call). The handle not in use has its factors freed (phase 0);
      phase −1 frees everything when the backend is garbage collected (or :meth:`release`).
    * Threads: MKL's default, one per core (``MKL_NUM_THREADS`` overrides).
    """

    name = "pardiso"
    #: the mtypes tried in order; ``(-2,)`` for LDLᵀ only, ``(2,)`` for SPD only
    mtypes: tuple[int, ...] = (2, -2)

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        lib = _load_mkl()
        n = pattern.n
        up = pattern.upper  # SparsePattern guarantees every diagonal entry is in the pattern
        r, c = pattern.rows[up], pattern.indices[up]
        order = np.lexsort((c, r))  # Pardiso wants sorted column indices in each row
        self._src = np.ascontiguousarray(up[order])
        ja = np.ascontiguousarray(c[order], dtype=np.int32)
        ia = np.ascontiguousarray(np.concatenate([[0], np.cumsum(np.bincount(r, minlength=n))]),
                                  dtype=np.int32)
        self._a = np.zeros(ja.size, dtype=np.float64)
        self._handles = {m: _PardisoHandle(lib, m, n, ia, ja, self._a) for m in self.mtypes}
        self._try_spd = 2 in self.mtypes
        self._active: _PardisoHandle | None = None
        self.indefinite_factorizations = 0

    def _analyze(self):
        # the first handle now; the LDLᵀ one only when a matrix turns out indefinite
        self._handles[self.mtypes[0]].analyse()

    def _run(self, h: _PardisoHandle):
        h.analyse()
        code = h.call(22)
        if code == 0:
            for other in self._handles.values():
                if other is not h:
                    other.free_factors()
            self._active = h
        return code

    def _factor_values(self, data):
        np.take(data, self._src, out=self._a)
        self._active = None
        if self._try_spd and 2 in self._handles:
            code = self._run(self._handles[2])
            if code == 0:
                return
            if code != -4 or -2 not in self._handles:
                self._handles[2].check(code, 22)
        h = self._handles[-2]
        h.check(self._run(h), 22)
        self.indefinite_factorizations += 1
        ip = h.iparm
        # back to Cholesky first once the matrix is positive definite again
        self._try_spd = bool(ip[22] == 0 and ip[13] == 0)

    def _raw_solve(self, b):
        # Pardiso wants column-major right-hand sides; an (n, m) C array is that after .T
        bt = np.ascontiguousarray(b.T)
        xt = np.zeros_like(bt)
        h = self._active
        h.check(h.call(33, bt, xt, nrhs=1 if b.ndim == 1 else b.shape[1]), 33)
        return xt.T

    def _perturbed(self):
        h = self._active
        return h is not None and h.mtype == -2 and bool(h.iparm[13] > 0)

    def info(self):
        h = self._active
        out = dict(super().info(), threads=mkl_threads(),
                   indefinite_factorizations=self.indefinite_factorizations)
        if h is not None:
            ip = h.iparm
            ldl = h.mtype == -2
            out.update(mtype=h.mtype, nnz_factor=int(ip[17]), mflops=int(ip[18]),
                       perturbed_pivots=int(ip[13]) if ldl else 0,
                       positive_eigenvalues=int(ip[21]) if ldl else self.pattern.n,
                       negative_eigenvalues=int(ip[22]) if ldl else 0,
                       refinement_steps=int(ip[6]))
        return out

    def release(self):
        """Free Pardiso's memory now (also done automatically on garbage collection)."""
        for h in self._handles.values():
            h.release()
        self._active = None
        self._analysed = False
        self._key = None


class PardisoLDLBackend(PardisoBackend):
    """Pardiso LDLᵀ (mtype −2) always. Benchmark only."""

    name = "pardiso-ldl"
    mtypes = (-2,)


class PardisoSPDBackend(PardisoBackend):
    """Pardiso Cholesky (mtype 2) only. Benchmark only: fails on indefinite matrices."""

    name = "pardiso-spd"
    mtypes = (2,)
    supports_indefinite = False


try:
    _load_mkl()
except (ImportError, OSError):  # pypardiso / mkl not installed here
    pass
else:
    register_backend(PardisoBackend)
    EXTRA_BACKENDS[PardisoSPDBackend.name] = PardisoSPDBackend
    EXTRA_BACKENDS[PardisoLDLBackend.name] = PardisoLDLBackend


# --------------------------------------------------------------------------- MUMPS

try:
    import mumps as _mumps
except (ImportError, OSError):  # python-mumps not installed (or built for another numpy)
    _mumps = None


# sequential MUMPS links a stub MPI with process-global state: two instances must never run at
# once (two threads each with their own backend segfaulted in test_release_and_threads)
_MUMPS_LOCK = threading.RLock()


class MumpsBackend(CheckedBackend):
    """Sequential MUMPS (python-mumps), symmetric LDLᵀ with threshold pivoting (``sym = 2``).

    The analysis (ordering) is done once; every factorisation writes the new values into the
    array MUMPS already holds and reruns only the numeric phase.
    """

    name = "mumps"
    ordering = "auto"

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        up = pattern.upper
        self._up = up
        coo = sp.coo_array((np.ones(up.size), (pattern.rows[up], pattern.indices[up])),
                           shape=(pattern.n, pattern.n))
        with _MUMPS_LOCK:
            self._ctx = _mumps.Context()
            self._ctx.set_matrix(coo, symmetric=True)
        # set_matrix keeps the (1-based) arrays it handed to MUMPS; new values are written into
        # its data array in place, which needs its entries in our order
        ctx = self._ctx
        if not (np.array_equal(np.asarray(ctx.row) - 1, pattern.rows[up])
                and np.array_equal(np.asarray(ctx.col) - 1, pattern.indices[up])):
            raise LinearSolverError("mumps: python-mumps reordered the matrix entries")

    def _analyze(self):
        try:
            with _MUMPS_LOCK:
                self._ctx.analyze(ordering=self.ordering)
        except _mumps.MUMPSError as exc:
            raise LinearSolverError(f"mumps analysis: {exc}") from None

    def _factor_values(self, data):
        self._ctx.data[:] = data[self._up]
        try:
            with _MUMPS_LOCK:
                self._ctx.factor(reuse_analysis=True)
        except _mumps.MUMPSError as exc:
            code = self._ctx.mumps_instance.infog[1]
            if code == -10:
                raise SingularMatrixError(f"mumps: numerically singular matrix "
                                          f"(n = {self.pattern.n})") from None
            raise LinearSolverError(f"mumps factorisation: {exc}") from None

    def _raw_solve(self, b):
        with _MUMPS_LOCK:
            return self._ctx.solve(np.array(b, dtype=np.float64, order="F"))

    def release(self):
        """Free MUMPS's memory now (also done when the backend is garbage collected).

        Not ``Context.__exit__``: in python-mumps 0.0.4 it sets ``job`` on the wrong object and
        reruns the previous job (a solve on a freed right-hand side: heap corruption). Dropping
        the instance runs MUMPS's ``job = -2`` in its ``__dealloc__``.
        """
        with _MUMPS_LOCK:  # the instance's job = -2 runs here, not in a garbage collection elsewhere
            if self._ctx is not None:
                self._ctx.mumps_instance = None
                self._ctx = None
                self._analysed = False
                self._key = None

    def __del__(self):
        if getattr(self, "_ctx", None) is not None:
            self.release()


if _mumps is not None:
    register_backend(MumpsBackend)


# --------------------------------------------------------------------------- CHOLMOD

try:
    from sksparse import cholmod as _cholmod
except (ImportError, OSError):  # scikit-sparse not installed
    _cholmod = None


class CholmodBackend(CheckedBackend):
    """CHOLMOD supernodal Cholesky (scikit-sparse): symbolic analysis once per pattern,
    ``cholesky_inplace`` per new values.

    CHOLMOD has no pivoting LDLᵀ for indefinite matrices; when a matrix is not positive
    definite this backend factorises it with SuperLU (LU with partial pivoting) instead and
    says so in :meth:`info` (``fallback``).
    """

    name = "cholmod"
    ordering_method = "metis"

    def _csc(self, data):
        return sp.csc_matrix((data, self.pattern.indices, self.pattern.indptr),
                             shape=(self.pattern.n, self.pattern.n))

    def _analyze(self):
        A = self._csc(np.ones(self.pattern.nnz))
        try:
            self._factor = _cholmod.analyze(A, mode="supernodal",
                                            ordering_method=self.ordering_method)
        except _cholmod.CholmodError:
            self._factor = _cholmod.analyze(A, mode="supernodal")
        self._fallback = None

    def _factor_values(self, data):
        self._fallback = None
        try:
            self._factor.cholesky_inplace(self._csc(data))
        except _cholmod.CholmodNotPositiveDefiniteError:
            lu = CheckedSuperLUBackend(self.pattern)
            lu._factor_values(data)
            self._fallback = lu

    def _raw_solve(self, b):
        if self._fallback is not None:
            return self._fallback._raw_solve(b)
        return self._factor.solve_A(b)

    def info(self):
        return dict(super().info(), fallback=None if self._fallback is None else "superlu")


if _cholmod is not None:
    register_backend(CholmodBackend)


# --------------------------------------------------------------------------- KLU (klujax)

try:
    import klujax as _klujax
except (ImportError, OSError):
    _klujax = None


class KLUBackend(CheckedBackend):
    """KLU (SuiteSparse, via klujax): symbolic analysis once, numeric factorisation per values.

    klujax's functions are JAX operations (FFI custom calls); here they run eagerly on the
    host. KLU has no supernodes and does not use BLAS: fine for circuit-like matrices, slow on
    3-D finite-element ones (see the benchmark).
    """

    name = "klu"

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        self._Ai = np.ascontiguousarray(pattern.rows, dtype=np.int32)
        self._Aj = np.ascontiguousarray(pattern.indices, dtype=np.int32)
        self._numeric = None

    def _analyze(self):
        self._symbolic = _klujax.analyze(self._Ai, self._Aj, self.pattern.n)

    def _factor_values(self, data):
        self._numeric = None  # frees the previous numeric factorisation
        try:
            self._numeric = _klujax.factor(self._Ai, self._Aj, np.asarray(data), self._symbolic)
        except Exception as exc:  # noqa: BLE001 - jax.errors.JaxRuntimeError from the FFI call
            msg = str(exc).splitlines()[0]
            if "singular" in msg.lower():
                raise SingularMatrixError(f"klu: {msg} (n = {self.pattern.n})") from None
            raise LinearSolverError(f"klu: {msg}") from None

    def _raw_solve(self, b):
        return np.asarray(_klujax.solve_with_numeric(self._numeric, np.asarray(b), self._symbolic))


if _klujax is not None:
    register_backend(KLUBackend)


# --------------------------------------------------------------------------- default choice

#: fastest first, from benchmarks/results/linear.json (2-core x86-64, P1/P2 elasticity 5k–100k DOFs)
PREFERENCE = ("pardiso", "mumps", "cholmod", "superlu")


def available_backends() -> list[str]:
    """The registered backend names, in the order of the default choice, then the others."""
    first = [n for n in PREFERENCE if n in BACKENDS]
    return first + sorted(n for n in BACKENDS if n not in first)
