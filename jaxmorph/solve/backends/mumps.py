"""Sequential MUMPS (``python-mumps``, needs libmumps-seq-dev); registered only where it imports."""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp

from jaxmorph.solve.backends.base import HostBackend, LinearSolverError, SingularMatrixError

try:
    import mumps as _mumps
except (ImportError, OSError):  # python-mumps not installed (or built for another numpy)
    _mumps = None

__all__ = ["MumpsBackend"]

# sequential MUMPS links a stub MPI with process-global state: two instances must never run at
# once (two threads each with their own backend segfaulted in test_release_and_threads)
_MUMPS_LOCK = threading.RLock()


class MumpsBackend(HostBackend):
    """Sequential MUMPS (python-mumps), symmetric LDLᵀ with threshold pivoting (``sym = 2``).

    The analysis (ordering) is done once; every factorisation writes the new values into the
    array MUMPS already holds and reruns only the numeric phase.
    """

    name = "mumps"
    ordering = "auto"

    def __init__(self, pattern):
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

    def _free(self):
        """Free MUMPS's memory now (also done when the backend is garbage collected).

        Not ``Context.__exit__``: in python-mumps 0.0.4 it sets ``job`` on the wrong object and
        reruns the previous job (a solve on a freed right-hand side: heap corruption). Dropping
        the instance runs MUMPS's ``job = -2`` in its ``__dealloc__``.
        """
        with _MUMPS_LOCK:  # the instance's job = -2 runs here, not in a garbage collection elsewhere
            if self._ctx is not None:
                self._ctx.mumps_instance = None
                self._ctx = None

    def __del__(self):
        if getattr(self, "_ctx", None) is not None:
            self.release()


BACKENDS = (MumpsBackend,) if _mumps is not None else ()
EXTRAS: tuple = ()
