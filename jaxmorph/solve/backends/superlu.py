"""scipy's SuperLU: always installed, the fallback of the default choice."""

from __future__ import annotations

import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxmorph.solve.backends.base import HostBackend, SingularMatrixError, variant

__all__ = ["SuperLUBackend"]


class SuperLUBackend(HostBackend):
    """scipy SuperLU in symmetric mode, every solution checked (:class:`HostBackend`).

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

    def _free(self):
        self._lu = None


BACKENDS = (SuperLUBackend,)
#: variants that lost the benchmark, not registered: ``bench_linear.py --extra`` runs them
EXTRAS = (
    variant(SuperLUBackend, "superlu-plain", "SuperLU with a zero pivot threshold, solutions "
            "unchecked (benchmark only).", diag_pivot_thresh=0.0, check_solutions=False),
    *(variant(SuperLUBackend, f"superlu-{spec.lower()}", f"SuperLU with the {spec} ordering "
              "(benchmark only).", permc_spec=spec) for spec in ("COLAMD", "MMD_ATA")),
)
