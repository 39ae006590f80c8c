"""Additional host direct solvers for :mod:`jaxmorph.solve.linear`, each registered only if its
package imports here.

=============  ==========================================  ===================================
name           package (pip)                                method
=============  ==========================================  ===================================
``pardiso``    ``pypardiso`` (pulls ``mkl``; x86-64 only)   MKL Pardiso, symmetric indefinite
                                                            LDLᵀ (mtype −2) on the upper
                                                            triangle, METIS ordering once per
                                                            pattern (phase 11), numeric
                                                            factorisation per values (phase 22)
``mumps``      ``python-mumps`` (needs libmumps-seq-dev)    sequential MUMPS, symmetric LDLᵀ,
                                                            analysis once per pattern
``cholmod``    ``scikit-sparse`` (needs libsuitesparse-dev) CHOLMOD supernodal LLᵀ, symbolic
                                                            analysis once; LU fallback when
                                                            the matrix is not positive definite
``klu``        ``klujax``                                   KLU (SuiteSparse), symbolic
                                                            analysis once (slow on 3-D FE)
``superlu``    scipy                                        SuperLU, replaces the entry of
                                                            :mod:`linear` with the same
                                                            factorisation plus the checks below
=============  ==========================================  ===================================

Every backend here checks each solution: not finite, a relative residual ``‖Ax − b‖ / ‖b‖``
above :attr:`CheckedBackend.residual_rtol` after up to two steps of iterative refinement, or a
growth ``‖x‖ ‖A‖ / ‖b‖`` (a lower bound of the condition number) above
:attr:`CheckedBackend.growth_limit`, raise :class:`SingularMatrixError` instead of returning
garbage. A singular system that is *consistent* (``b`` in the range of ``A``) may be solved
anyway: the answer then satisfies ``Ax = b`` to the tolerance.

See ``benchmarks/bench_linear.py`` for the measurements behind :func:`linear.default_backend_name`.
"""

from __future__ import annotations

import ctypes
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

    #: relative residual accepted after refinement
    residual_rtol: float = 1e-8
    #: refine (at most ``max_refine`` steps) when the relative residual is above this
    refine_rtol: float = 1e-12
    max_refine: int = 2
    #: ``‖x‖∞ ‖A‖∞ / ‖b‖∞`` above this (a lower bound of κ∞(A)) means numerically singular
    growth_limit: float = 1e13
    #: whether the backend factorises symmetric indefinite matrices (tests use it)
    supports_indefinite: bool = True

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        self._analysed = False
        self._A = None
        self._anorm = 0.0
        self.n_factorizations = 0
        self.n_solves = 0

    # -- to implement
    def _analyze(self) -> None:
        """Symbolic analysis (ordering) of the fixed pattern; default: nothing to do."""

    def _factor_values(self, data: np.ndarray) -> None:
        raise NotImplementedError

    def _raw_solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError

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
        # keep a private copy: the caller's buffer (a pure_callback argument) may not outlive us
        self._A = self.pattern.csr(np.array(data, dtype=np.float64, copy=True))
        self._anorm = float(abs(self._A).sum(axis=1).max()) if self.pattern.nnz else 0.0
        if self._anorm == 0.0:
            raise SingularMatrixError(f"{self.name}: the matrix is zero")
        self._factor_values(self._A.data)
        self.n_factorizations += 1

    def _solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.pattern.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, the matrix {self.pattern.n}")
        self.n_solves += 1
        if b.ndim == 2 and b.shape[1] == 0:
            return np.zeros_like(b)
        x = np.asarray(self._raw_solve(b), dtype=np.float64).reshape(b.shape)
        return self._check(x, b)

    def _check(self, x, b):
        A = self._A
        bn = np.linalg.norm(b, axis=0)
        safe_bn = np.where(bn > 0, bn, 1.0)
        rel = np.inf
        for step in range(self.max_refine + 1):
            if not np.all(np.isfinite(x)):
                raise SingularMatrixError(
                    f"{self.name}: the solution is not finite — the matrix is singular "
                    f"(n = {self.pattern.n})")
            r = b - A @ x
            rel = float(np.max(np.linalg.norm(r, axis=0) / safe_bn))
            if rel <= self.refine_rtol or step == self.max_refine:
                break
            x = x + np.asarray(self._raw_solve(r), dtype=np.float64).reshape(b.shape)
        if rel > self.residual_rtol:
            raise SingularMatrixError(
                f"{self.name}: relative residual {rel:.2e} after refinement "
                f"(tolerance {self.residual_rtol:.0e}) — the matrix is singular or numerically "
                f"singular (n = {self.pattern.n})")
        binf = np.max(np.abs(b), axis=0)
        xinf = np.max(np.abs(x), axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            growth = np.where(binf > 0, xinf * self._anorm / np.where(binf > 0, binf, 1.0), 0.0)
        if np.max(growth) > self.growth_limit:
            raise SingularMatrixError(
                f"{self.name}: ‖x‖‖A‖/‖b‖ = {np.max(growth):.1e} — the matrix is numerically "
                f"singular (condition number ≥ {np.max(growth):.0e}, n = {self.pattern.n})")
        return x

    def info(self) -> dict:
        """Diagnostics of the last factorisation (for benchmarks and logs)."""
        return dict(name=self.name, n=self.pattern.n, nnz=self.pattern.nnz,
                    factorizations=self.n_factorizations, solves=self.n_solves)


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
    -4: "zero pivot, numerical factorisation or iterative refinement problem",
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


def _pardiso_release(pt, mtype, n):
    """Phase −1: free everything Pardiso holds for this handle (finaliser; must not raise)."""
    if not pt.any():
        return
    try:
        lib = _load_mkl()
        dummy_i = np.zeros(1, dtype=np.int32)
        iparm = np.zeros(64, dtype=np.int32)
        err = ctypes.c_int32(0)
        i32p = ctypes.POINTER(ctypes.c_int32)
        lib.pardiso(pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), _i32(1), _i32(1),
                    _i32(mtype), _i32(-1), _i32(n), None, dummy_i.ctypes.data_as(i32p),
                    dummy_i.ctypes.data_as(i32p), None, _i32(1), iparm.ctypes.data_as(i32p),
                    _i32(0), None, None, ctypes.byref(err))
        pt[:] = 0
    except Exception:  # noqa: BLE001 - interpreter shutdown
        pass


class PardisoBackend(CheckedBackend):
    """MKL Pardiso through ctypes (the library that ``pypardiso`` ships and finds).

    * ``mtype = -2`` (real symmetric indefinite): Bunch–Kaufman pivoting within supernodes,
      small pivots perturbed to ``1e-8 ‖A‖`` and then fixed by (automatic) iterative
      refinement; it is as fast as the SPD Cholesky (``mtype = 2``) on the benchmark matrices
      and also gives the inertia (number of negative eigenvalues) in :meth:`info`.
    * Only the upper triangle is passed, zero-based, sorted; a missing diagonal is added as an
      explicit zero (Pardiso needs every diagonal entry of a symmetric matrix).
    * Phase 11 (METIS nested dissection, purely structural since scaling/matching are off)
      once per pattern, phase 22 per new values, phase 33 per solve (several right-hand sides
      in one call); phase −1 frees the memory when the backend is garbage collected.
    * Threads: MKL's default, one per core (``MKL_NUM_THREADS`` overrides).
    """

    name = "pardiso"
    mtype = -2

    def __init__(self, pattern: SparsePattern):
        super().__init__(pattern)
        self._lib = _load_mkl()
        n = pattern.n
        rows, cols = pattern.rows, pattern.indices
        up = pattern.upper
        # upper-triangle entries + explicit zero diagonals where missing
        has_diag = np.zeros(n, dtype=bool)
        has_diag[rows[up][cols[up] == rows[up]]] = True
        miss = np.nonzero(~has_diag)[0]
        r = np.concatenate([rows[up], miss])
        c = np.concatenate([cols[up], miss])
        src = np.concatenate([up, np.full(miss.size, -1, dtype=np.int64)])
        order = np.lexsort((c, r))
        self._src = src[order]
        self._has_missing = miss.size > 0
        self._ja = np.ascontiguousarray(c[order], dtype=np.int32)
        self._ia = np.ascontiguousarray(
            np.concatenate([[0], np.cumsum(np.bincount(r, minlength=n))]), dtype=np.int32)
        self._a = np.zeros(self._ja.size, dtype=np.float64)
        self._pt = np.zeros(64, dtype=np.int64)
        self._iparm = self._default_iparm()
        self._perm = np.zeros(n, dtype=np.int32)
        self._finalizer = weakref.finalize(self, _pardiso_release, self._pt, self.mtype, n)

    def _default_iparm(self):
        ip = np.zeros(64, dtype=np.int32)
        ip[0] = 1    # use the values below, not the defaults
        ip[1] = 2    # METIS nested dissection (3 = OpenMP METIS: not faster on 2 cores)
        ip[3] = 0    # no iterative CGS solve
        ip[4] = 0    # no user permutation
        ip[5] = 0    # solution in x, b untouched
        ip[7] = 0    # iterative refinement: automatic (2 steps when pivots were perturbed)
        ip[9] = 8 if self.mtype in (-2, 2) else 13  # pivot perturbation 1e-8 ‖A‖
        ip[10] = 0   # no scaling (would make the analysis depend on the values)
        ip[12] = 0   # no weighted matching (idem)
        ip[17] = -1  # report nnz(L)
        ip[18] = -1  # report Mflops of the factorisation
        ip[20] = 1   # Bunch–Kaufman 1x1 and 2x2 pivoting (symmetric indefinite)
        ip[23] = 0   # classic one-level parallel factorisation
        ip[26] = 0   # no matrix checker (the pattern is built here)
        ip[34] = 1   # zero-based indexing
        return ip

    def _call(self, phase, b=None, x=None, nrhs=1):
        i32p = ctypes.POINTER(ctypes.c_int32)
        err = ctypes.c_int32(0)
        self._lib.pardiso(
            self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), _i32(1), _i32(1),
            _i32(self.mtype), _i32(phase), _i32(self.pattern.n),
            self._a.ctypes.data, self._ia.ctypes.data_as(i32p), self._ja.ctypes.data_as(i32p),
            self._perm.ctypes.data_as(i32p), _i32(nrhs), self._iparm.ctypes.data_as(i32p),
            _i32(0), None if b is None else b.ctypes.data, None if x is None else x.ctypes.data,
            ctypes.byref(err))
        if err.value != 0:
            msg = _PARDISO_ERRORS.get(err.value, "unknown error")
            if err.value in (-4, -7):
                raise SingularMatrixError(
                    f"pardiso phase {phase}: {msg} (error {err.value}, n = {self.pattern.n})")
            raise LinearSolverError(
                f"pardiso phase {phase}: {msg} (error {err.value}, n = {self.pattern.n})")

    def _analyze(self):
        self._call(11)

    def _load_values(self, data):
        if self._has_missing:
            self._a[:] = np.where(self._src >= 0, data[np.maximum(self._src, 0)], 0.0)
        else:
            np.take(data, self._src, out=self._a)

    def _factor_values(self, data):
        self._load_values(data)
        self._call(22)

    def _raw_solve(self, b):
        # Pardiso wants column-major right-hand sides; an (n, m) C array is that after .T
        bt = np.ascontiguousarray(b.T)
        xt = np.zeros_like(bt)
        self._call(33, bt, xt, nrhs=1 if b.ndim == 1 else b.shape[1])
        return xt.T

    def info(self):
        ip = self._iparm
        return dict(super().info(), mtype=self.mtype, threads=mkl_threads(),
                    nnz_factor=int(ip[17]), mflops=int(ip[18]), perturbed_pivots=int(ip[13]),
                    positive_eigenvalues=int(ip[21]), negative_eigenvalues=int(ip[22]),
                    refinement_steps=int(ip[6]))

    def release(self):
        """Free Pardiso's memory now (also done automatically on garbage collection)."""
        self._finalizer()
        self._analysed = False
        self._key = None


class PardisoSPDBackend(PardisoBackend):
    """Pardiso Cholesky (mtype 2). Benchmark only: fails (zero pivot) on indefinite matrices."""

    name = "pardiso-spd"
    mtype = 2
    supports_indefinite = False

    def _default_iparm(self):
        ip = super()._default_iparm()
        ip[20] = 0
        return ip


try:
    _load_mkl()
except (ImportError, OSError):  # pypardiso / mkl not installed here
    pass
else:
    register_backend(PardisoBackend)
    EXTRA_BACKENDS[PardisoSPDBackend.name] = PardisoSPDBackend


# --------------------------------------------------------------------------- MUMPS

try:
    import mumps as _mumps
except (ImportError, OSError):  # python-mumps not installed (or built for another numpy)
    _mumps = None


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
        self._ctx = _mumps.Context()
        self._ctx.set_matrix(coo, symmetric=True)
        # set_matrix keeps the (1-based) arrays it handed to MUMPS; triu keeps our order
        if self._ctx.data.size != up.size:
            raise LinearSolverError("mumps: unexpected matrix layout")
        self._factored = False

    def _analyze(self):
        try:
            self._ctx.analyze(ordering=self.ordering)
        except _mumps.MUMPSError as exc:
            raise LinearSolverError(f"mumps analysis: {exc}") from None

    def _factor_values(self, data):
        self._ctx.data[:] = data[self._up]
        try:
            self._ctx.factor(reuse_analysis=True)
        except _mumps.MUMPSError as exc:
            code = self._ctx.mumps_instance.infog[1]
            if code == -10:
                raise SingularMatrixError(f"mumps: numerically singular matrix "
                                          f"(n = {self.pattern.n})") from None
            raise LinearSolverError(f"mumps factorisation: {exc}") from None

    def _raw_solve(self, b):
        return self._ctx.solve(np.array(b, dtype=np.float64, order="F"))

    def release(self):
        ctx, self._ctx = self._ctx, None
        if ctx is not None and ctx.mumps_instance is not None:
            ctx.__exit__(None, None, None)

    def __del__(self):
        try:
            self.release()
        except Exception:  # noqa: BLE001
            pass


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
        self._numeric = _klujax.factor(self._Ai, self._Aj, np.asarray(data), self._symbolic)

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
