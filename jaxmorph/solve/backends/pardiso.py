"""MKL Pardiso through ctypes (the ``mkl_rt`` library that ``pypardiso`` ships and finds).

Registered only where ``pypardiso`` and MKL import (x86-64). The ctypes handle
(:class:`_PardisoHandle`: ``pt``, ``iparm``, phases 11/22/33/0/−1) is separate from the backend,
which keeps one handle per matrix type it may try (Cholesky, then LDLᵀ).
"""

from __future__ import annotations

import ctypes
import weakref

import numpy as np

from jaxmorph.solve.backends.base import HostBackend, LinearSolverError, SingularMatrixError, variant

__all__ = ["PardisoBackend", "mkl_threads"]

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


class PardisoBackend(HostBackend):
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

    def __init__(self, pattern):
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

    def _info(self):
        h = self._active
        out = dict(threads=mkl_threads(), indefinite_factorizations=self.indefinite_factorizations)
        if h is not None:
            ip = h.iparm
            ldl = h.mtype == -2
            out.update(mtype=h.mtype, nnz_factor=int(ip[17]), mflops=int(ip[18]),
                       perturbed_pivots=int(ip[13]) if ldl else 0,
                       positive_eigenvalues=int(ip[21]) if ldl else self.pattern.n,
                       negative_eigenvalues=int(ip[22]) if ldl else 0,
                       refinement_steps=int(ip[6]))
        return out

    def _free(self):
        """Free Pardiso's memory now (also done automatically on garbage collection)."""
        for h in self._handles.values():
            h.release()
        self._active = None


try:
    _load_mkl()
except (ImportError, OSError):  # pypardiso / mkl not installed here
    BACKENDS: tuple = ()
    EXTRAS: tuple = ()
else:
    BACKENDS = (PardisoBackend,)
    #: benchmark-only variants, one matrix type each
    EXTRAS = (
        variant(PardisoBackend, "pardiso-spd", "Pardiso Cholesky (mtype 2) only. Benchmark only: "
                "fails on indefinite matrices.", mtypes=(2,), supports_indefinite=False),
        variant(PardisoBackend, "pardiso-ldl", "Pardiso LDLᵀ (mtype −2) always. Benchmark only.",
                mtypes=(-2,)),
    )
