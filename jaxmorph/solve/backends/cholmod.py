"""CHOLMOD (``scikit-sparse``, needs libsuitesparse-dev); registered only where it imports."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from jaxmorph.solve.backends.base import HostBackend
from jaxmorph.solve.backends.superlu import SuperLUBackend

try:
    from sksparse import cholmod as _cholmod
except (ImportError, OSError):  # scikit-sparse not installed
    _cholmod = None

__all__ = ["CholmodBackend"]


class CholmodBackend(HostBackend):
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
            lu = SuperLUBackend(self.pattern)
            lu._factor_values(data)
            self._fallback = lu

    def _raw_solve(self, b):
        if self._fallback is not None:
            return self._fallback._raw_solve(b)
        return self._factor.solve_A(b)

    def _info(self):
        return dict(fallback=None if getattr(self, "_fallback", None) is None else "superlu")


BACKENDS = (CholmodBackend,) if _cholmod is not None else ()
EXTRAS: tuple = ()
