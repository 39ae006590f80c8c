"""JAX-native preconditioned conjugate gradients on the fixed pattern (vmappable, GPU-friendly).

Use for very large problems, batched sweeps on accelerators, or where no host solver is wanted.
CG needs a positive-definite tangent: near equilibrium of a stable configuration it is.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def csr_matvec(pattern, data, x):
    """y = K x for CSR ``data`` on ``pattern``."""
    rows = jnp.asarray(pattern.rows)
    cols = jnp.asarray(pattern.indices)
    return jax.ops.segment_sum(data * x[cols], rows, num_segments=pattern.n, indices_are_sorted=True)


def diagonal(pattern, data):
    return data[jnp.asarray(pattern.diag)]


def cg_solve(pattern, data, b, rtol: float = 1e-12, maxiter: int | None = None):
    """Jacobi-preconditioned CG for ``K(data) x = b``; NaN if it did not reach ``rtol``."""
    d = diagonal(pattern, data)
    inv_d = jnp.where(d > 0, 1.0 / jnp.where(d > 0, d, 1.0), 1.0)
    maxiter = maxiter or 10 * pattern.n
    x, _ = jax.scipy.sparse.linalg.cg(lambda v: csr_matvec(pattern, data, v), b, tol=rtol,
                                      maxiter=maxiter, M=lambda r: inv_d * r)
    res = jnp.linalg.norm(csr_matvec(pattern, data, x) - b)
    ok = res <= 10 * rtol * jnp.linalg.norm(b) + 1e-300
    # An unconverged inner solve is reported as NaN; the Newton loop then stops with NOT_FINITE
    # instead of continuing on a wrong direction.
    return jnp.where(ok, x, jnp.nan)
