"""KLU (SuiteSparse, via ``klujax``); registered only where it imports."""

from __future__ import annotations

import numpy as np

from jaxmorph.solve.backends.base import HostBackend, LinearSolverError, SingularMatrixError

try:
    import klujax as _klujax
except (ImportError, OSError):
    _klujax = None

__all__ = ["KLUBackend"]


class KLUBackend(HostBackend):
    """KLU (SuiteSparse, via klujax): symbolic analysis once, numeric factorisation per values.

    klujax's functions are JAX operations (FFI custom calls); here they run eagerly on the
    host. KLU has no supernodes and does not use BLAS: fine for circuit-like matrices, slow on
    3-D finite-element ones (see the benchmark).
    """

    name = "klu"

    def __init__(self, pattern):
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


BACKENDS = (KLUBackend,) if _klujax is not None else ()
EXTRAS: tuple = ()
