"""Moving set-up data into JAX arrays without compiling anything.

In this JAX, ``jnp.asarray(numpy_array)`` and every eager ``jnp`` operation on concrete values
compile a small XLA program (one per shape and dtype). Building a problem used to compile ~25
of them: ~1 s on 2 cores, and ~50 MiB of resident memory that XLA and LLVM keep for the rest
of the process (benchmarks/README.md, "Memory: where the peak goes"). Set-up code therefore
computes in numpy and moves the result with ``jax.device_put`` (a copy, no program), and uses
``jnp`` only where a value is traced (inside jit/grad/vmap), where it must stay differentiable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["is_traced", "array_module", "device_array", "broadcast_device"]


def is_traced(*values) -> bool:
    """True if any of ``values`` (or a leaf of it) is a tracer of a JAX transformation."""
    return any(isinstance(leaf, jax.core.Tracer) for v in values for leaf in jax.tree_util.tree_leaves(v))


def array_module(*values):
    """``jax.numpy`` if any of ``values`` is traced (the result must stay differentiable), else
    ``numpy`` (no XLA program)."""
    return jnp if is_traced(*values) else np


def device_array(value, dtype=None):
    """``value`` as a JAX array of ``dtype``: traced values and JAX arrays through ``jnp.asarray``
    (no program when the dtype already matches), anything else converted by numpy and copied
    with ``jax.device_put``."""
    if isinstance(value, jax.Array):  # tracers included
        return value if dtype is None or value.dtype == dtype else jnp.asarray(value, dtype)
    return jax.device_put(np.asarray(value, dtype=dtype))


def broadcast_device(value, shape: tuple, dtype=np.float64):
    """``value`` broadcast to ``shape`` as a JAX array (materialised, contiguous); concrete values
    are broadcast by numpy, traced ones by ``jnp`` (differentiable)."""
    if isinstance(value, jax.core.Tracer):
        return jnp.broadcast_to(jnp.asarray(value, dtype), shape)
    a = np.asarray(value, dtype=dtype) if not isinstance(value, jax.Array) else np.asarray(value).astype(dtype)
    return jax.device_put(np.ascontiguousarray(np.broadcast_to(a, shape)))
