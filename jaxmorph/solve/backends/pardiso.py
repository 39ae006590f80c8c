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
    """One Pardiso instance (``pt``, ``iparm``) of a given ``mtype`` on a shared matrix layout;
    ``single``: the factorisation and its solves in float32 (``iparm[27] = 1``: ``a``, ``b`` and
    ``x`` are then float32 arrays)."""

    def __init__(self, lib, mtype: int, n: int, ia, ja, a, single: bool = False):
        self.lib, self.mtype, self.n, self.single = lib, mtype, n, single
        self.ia, self.ja, self.a = ia, ja, a
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = self._default_iparm(mtype, single)
        self.perm = np.zeros(n, dtype=np.int32)
        self.analysed = False
        self.finalizer = weakref.finalize(self, _pardiso_release, self.pt, self.iparm, mtype, n)

    @staticmethod
    def _default_iparm(mtype, single=False):
        ip = np.zeros(64, dtype=np.int32)
        ip[0] = 1    # use the values below, not the defaults
        ip[1] = 2    # METIS nested dissection (3, OpenMP METIS, was not faster on 2 cores)
        ip[3] = 0    # no iterative CGS solve
        ip[4] = 0    # no user permutation
        ip[5] = 0    # solution in x, b untouched
        ip[7] = 0    # iterative refinement: automatic (2 steps when pivots were perturbed)
        # pivot perturbation 10^-ip[9] ‖A‖ (mtype −2); single precision cannot resolve 1e-8
        ip[9] = 6 if single else 8
        ip[10] = 0   # no scaling (would make the analysis depend on the values)
        ip[12] = 0   # no weighted matching (idem)
        ip[17] = -1  # report nnz(L)
        ip[18] = -1  # report Mflops of the factorisation
        ip[20] = 1 if mtype == -2 else 0  # Bunch–Kaufman 1x1 and 2x2 pivoting for mtype −2
        ip[23] = 0   # classic one-level parallel factorisation
        ip[26] = 0   # no matrix checker (the pattern is built here)
        ip[27] = 1 if single else 0  # float32 factors (a, b, x float32)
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

    * Mixed precision by default (``precision = "mixed"``): the factors are float32 — half the
      memory of float64 factors and about half the factorisation time (45,000-DOF cube tangent:
      2.0 s against 4.0 s, 2 cores) — and every solve is refined against the float64 matrix
      until its normwise backward error is that of a float64 solve (it stops improving, at
      ~1e-16; each step gains a factor ~κ·6e-8: 3–4 steps on the cube). Should refinement stall (κ ≳ 1e7), the same
      values are factorised again in float64, which then serves that matrix. ``"double"``: float64
      factors only (the ``pardiso-double`` backend).
    * Cholesky first (``mtype = 2``, 20–30 % faster than LDLᵀ on the benchmark matrices); when
      that meets a non-positive pivot (error −4: the matrix is not positive definite) the same
      values are factorised as real symmetric indefinite (``mtype = −2``: Bunch–Kaufman
      pivoting within supernodes, small pivots perturbed and repaired by iterative
      refinement). After an indefinite matrix the next factorisation goes straight to LDLᵀ,
      until one has no negative eigenvalue and no perturbed pivot. The LDLᵀ gives the inertia
      (number of negative eigenvalues) in :meth:`info`.
    * Only the upper triangle is passed, zero-based, column indices sorted in each row (the
      pattern stores every diagonal entry, which Pardiso needs for a symmetric matrix).
    * Phase 11 (METIS nested dissection, purely structural since scaling/matching are off)
      once per pattern, mtype and precision in use, phase 22 per new values, phase 33 per solve
      (several right-hand sides in one call). Before a factorisation the other handles have
      their (stale) factors freed (phase 0); phase −1 frees everything when the backend is
      garbage collected (or :meth:`release`).
    * Threads: MKL's default, one per core (``MKL_NUM_THREADS`` overrides).
    """

    name = "pardiso"
    #: the mtypes tried in order; ``(-2,)`` for LDLᵀ only, ``(2,)`` for SPD only
    mtypes: tuple[int, ...] = (2, -2)
    #: ``"mixed"`` (float32 factors, refined in float64) or ``"double"``
    precision: str = "mixed"
    #: mixed precision: refinement steps allowed before falling back to float64 factors
    mixed_max_steps: int = 10
    #: mixed precision: refinement goes on while it at least halves the backward error, down
    #: to this (a float64 LDLᵀ solve gives ~1e-16), and a stall is accepted below ``mixed_stall_ok``
    mixed_target: float = 1e-16
    mixed_stall_ok: float = 1e-13

    def __init__(self, pattern):
        super().__init__(pattern)
        if self.precision not in ("mixed", "double"):
            raise ValueError(f"pardiso precision must be 'mixed' or 'double', not {self.precision!r}")
        self._lib = _load_mkl()
        n = pattern.n
        up = pattern.upper  # SparsePattern guarantees every diagonal entry is in the pattern
        r, c = pattern.rows[up], pattern.indices[up]
        order = np.lexsort((c, r))  # Pardiso wants sorted column indices in each row
        self._src = np.ascontiguousarray(up[order])
        self._ja = np.ascontiguousarray(c[order], dtype=np.int32)
        self._ia = np.ascontiguousarray(np.concatenate([[0], np.cumsum(np.bincount(r, minlength=n))]),
                                        dtype=np.int32)
        self._a = np.zeros(self._ja.size, dtype=np.float64)
        self._a32 = np.zeros(self._ja.size, dtype=np.float32) if self.precision == "mixed" else None
        #: (mtype, single) -> handle, each made (and analysed) on first use
        self._handles: dict[tuple[int, bool], _PardisoHandle] = {}
        self._try_spd = 2 in self.mtypes
        self._single = self.precision == "mixed"  # float32 factors for the values held
        self._active: _PardisoHandle | None = None
        self.indefinite_factorizations = 0
        self.mixed_refinement_steps = 0
        self.double_fallbacks = 0

    def _handle(self, mtype: int, single: bool) -> _PardisoHandle:
        h = self._handles.get((mtype, single))
        if h is None:
            h = self._handles[(mtype, single)] = _PardisoHandle(
                self._lib, mtype, self.pattern.n, self._ia, self._ja, self._a32 if single else self._a, single)
        return h

    def _analyze(self):
        # the first handle now; the LDLᵀ one only when a matrix turns out indefinite
        self._handle(self.mtypes[0], self._single).analyse()

    def _run(self, h: _PardisoHandle):
        h.analyse()
        # the other handles' factors are of older values: free them before this factorisation
        # allocates its own, not after (the cube's peak held a stale LDLᵀ and a new Cholesky:
        # 848 -> 761 MiB, benchmarks/README.md "Memory at FEniCSx's on the cube")
        for other in self._handles.values():
            if other is not h:
                other.free_factors()
        code = h.call(22)
        if code == 0:
            self._active = h
        return code

    def _factor_values(self, data):
        np.take(data, self._src, out=self._a)
        self._single = self.precision == "mixed"
        if self._single:
            self._a32[:] = self._a
        self._factor_held()

    def _factor_held(self):
        """Factorise the values in ``_a``/``_a32`` in the precision ``_single`` says."""
        self._active = None
        if self._try_spd and 2 in self.mtypes:
            h = self._handle(2, self._single)
            code = self._run(h)
            if code == 0:
                return
            if code != -4 or -2 not in self.mtypes:
                h.check(code, 22)
        h = self._handle(-2, self._single)
        h.check(self._run(h), 22)
        self.indefinite_factorizations += 1
        ip = h.iparm
        # back to Cholesky first once the matrix is positive definite again
        self._try_spd = bool(ip[22] == 0 and ip[13] == 0)

    def _apply(self, h: _PardisoHandle, b):
        # Pardiso wants column-major right-hand sides; an (n, m) C array is that after .T
        bt = np.ascontiguousarray(b.T, dtype=np.float32 if h.single else np.float64)
        xt = np.zeros_like(bt)
        h.check(h.call(33, bt, xt, nrhs=1 if b.ndim == 1 else b.shape[1]), 33)
        return xt.T.astype(np.float64)

    def _raw_solve(self, b):
        h = self._active
        if not h.single:
            return self._apply(h, b)
        # float32 factors: refine against the float64 matrix to a float64 backward error
        A, anorm = self._A, self._anorm
        x = self._apply(h, b)
        binf = np.max(np.abs(b), axis=0)
        last = np.inf
        for _ in range(self.mixed_max_steps):
            r = b - A @ x
            eta = float(np.max(np.max(np.abs(r), axis=0) / (anorm * np.max(np.abs(x), axis=0) + binf + 1e-300)))
            if eta <= self.mixed_target or (not eta < 0.5 * last and eta <= self.mixed_stall_ok) \
                    or self._good_enough(r, b, eta):
                return x
            if not (eta < 0.5 * last and np.isfinite(eta)):
                break  # stalled: κ is too large for float32 factors
            last = eta
            x = x + self._apply(h, r)
            self.mixed_refinement_steps += 1
        self.double_fallbacks += 1
        self._single = False
        self._factor_held()
        return self._apply(self._active, b)

    def _perturbed(self):
        h = self._active
        return h is not None and h.mtype == -2 and bool(h.iparm[13] > 0)

    def _info(self):
        h = self._active
        out = dict(threads=mkl_threads(), indefinite_factorizations=self.indefinite_factorizations,
                   mixed_refinement_steps=self.mixed_refinement_steps, double_fallbacks=self.double_fallbacks)
        if h is not None:
            ip = h.iparm
            ldl = h.mtype == -2
            out.update(mtype=h.mtype, precision="single" if h.single else "double",
                       nnz_factor=int(ip[17]), mflops=int(ip[18]),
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
    BACKENDS = (
        PardisoBackend,
        variant(PardisoBackend, "pardiso-double", "Pardiso with float64 factors (no mixed "
                "precision): twice the factor memory and about twice the factorisation time.",
                precision="double"),
    )
    #: benchmark-only variants, one matrix type each
    EXTRAS = (
        variant(PardisoBackend, "pardiso-spd", "Pardiso Cholesky (mtype 2) only. Benchmark only: "
                "fails on indefinite matrices.", mtypes=(2,), supports_indefinite=False),
        variant(PardisoBackend, "pardiso-ldl", "Pardiso LDLᵀ (mtype −2) always. Benchmark only.",
                mtypes=(-2,)),
    )
