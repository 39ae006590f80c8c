"""Closed-form determinant and inverse of 3×3 matrices, batched over leading axes.

Why not ``jnp.linalg.det``/``inv``: on CPU they call jaxlib's LAPACK LU kernel, which splits a
large batch over XLA's intra-op thread pool and waits for the pieces. Two such kernels running
at once in one program can occupy every pool thread while waiting for each other: on a 2-core
machine a thick-shell solve (p = 4, the batched J0 of every point) hung forever that way. The
cofactor formulas are a few fused multiply-adds, differentiable to any order, and faster at 3×3.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["det3", "inv3"]


def _cofactors(A):
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    # rows of the adjugate (the transposed cofactor matrix)
    adj = jnp.stack([jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e], -1),
                     jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f], -1),
                     jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d], -1)], -2)
    det = a * adj[..., 0, 0] + b * adj[..., 1, 0] + c * adj[..., 2, 0]
    return det, adj


def det3(A: Float[Array, "*batch 3 3"]) -> Float[Array, " *batch"]:
    """det A by cofactor expansion along the first row."""
    return _cofactors(A)[0]


def inv3(A: Float[Array, "*batch 3 3"]) -> Float[Array, "*batch 3 3"]:
    """A⁻¹ = adj(A) / det A (inf/NaN entries where A is singular, as for any inverse)."""
    det, adj = _cofactors(A)
    return adj / det[..., None, None]
