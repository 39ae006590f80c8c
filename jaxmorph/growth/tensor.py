"""The growth field: per-quadrature-point frames and stretch ratios.

``G = Q diag(λ1, λ2, λ3) Qᵀ`` with Q's columns the local orthonormal basis (e.g. e_R, e_h, e_z).
Continuation scales the growth as ``λ^t`` (t from 0 to 1), so ``G(t)``, ``G(t)⁻¹`` and
``det G(t)`` are all closed-form and no matrix is inverted numerically.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import device_array, is_traced
from jaxmorph.errors import ParameterError
from jaxmorph.materials.base import is_concrete


#: largest |QᵀQ − I| accepted for a growth frame
FRAME_TOL = 1e-8


class Growth(eqx.Module):
    """Growth at every quadrature point.

    Attributes:
        frames: orthonormal frames, shape (E, Q, 3, 3); column k is the k-th local direction.
        stretches: stretch ratios λ along those directions, shape (E, Q, 3), dimensionless, > 0.
    """

    frames: Float[Array, "E Q 3 3"]
    stretches: Float[Array, "E Q 3"]

    def __check_init__(self):
        if is_concrete(self.stretches):
            s = np.asarray(self.stretches)
            if not np.all(np.isfinite(s)):
                e = int(np.argwhere(~np.isfinite(s))[0][0])
                raise ParameterError(f"growth stretch ratio is NaN/inf (first in cell {e})")
            if not np.all(s > 0):
                e = int(np.argwhere(~(s > 0))[0][0])
                raise ParameterError(f"growth stretch ratio λ must be > 0, got {s.min():g} (cell {e})")
        if is_concrete(self.frames):
            Q = np.asarray(self.frames)
            if not np.all(np.isfinite(Q)):
                raise ParameterError("growth frames contain NaN/inf")
            # G = Q diag(λ) Qᵀ is a stretch by λ only for orthonormal Q; 2·I would silently grow
            # the body by λ·4 (tested)
            err = np.abs(np.einsum("...ki,...kj->...ij", Q, Q) - np.eye(3)).max(axis=(-2, -1))
            if err.size and err.max() > FRAME_TOL:
                e = np.unravel_index(int(np.argmax(err)), err.shape)
                raise ParameterError(f"growth frames must be orthonormal (QᵀQ = I): |QᵀQ − I| = {err.max():.3g} at "
                                     f"cell {int(e[0])}" + (f", quadrature point {int(e[1])}" if len(e) > 1 else "")
                                     + "; normalise the frame columns")

    def at(self, t=1.0):
        """(G, G⁻¹, det G) at continuation parameter ``t``; shapes (E,Q,3,3), (E,Q,3,3), (E,Q)."""
        lam = self.stretches ** t
        return growth_tensor(self.frames, lam), growth_tensor(self.frames, 1.0 / lam), jnp.prod(lam, axis=-1)


def growth_tensor(frames: Float[Array, "... 3 3"], stretches: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
    """``Q diag(λ) Qᵀ`` batched over leading axes."""
    return jnp.einsum("...ik,...k,...jk->...ij", frames, stretches, frames)


def stretches_by_region(mesh, n_quad: int, values: Mapping[str, Sequence[float]],
                        default: Sequence[float] = (1.0, 1.0, 1.0)) -> Float[Array, "E Q 3"]:
    """Per-quadrature-point stretch ratios from per-region triples (later regions win on overlap).

    ``values`` maps a region name to (λ1, λ2, λ3) (any array-like, may be traced, so that the
    result is differentiable with respect to them). Unknown region names raise RegionError.
    """
    # numpy unless a value is traced (a fit differentiates through it): no XLA program per call
    traced = is_traced(default, list(values.values()))
    xp = jnp if traced else np
    out = xp.broadcast_to(xp.asarray(default, dtype=np.float64), (mesh.n_cells, n_quad, 3))
    out = out if traced else out.copy()
    for name, lam in values.items():
        cells = mesh.region(name)
        lam = xp.asarray(lam, dtype=np.float64)
        if is_concrete(lam):
            a = np.asarray(lam)
            if a.shape[-1:] != (3,):
                raise ParameterError(f"region {name!r}: need three stretch ratios, got shape {a.shape}")
            if not np.all(np.isfinite(a)) or not np.all(a > 0):
                raise ParameterError(f"region {name!r}: stretch ratios must be finite and > 0, got {a.tolist()}")
        if traced:
            out = out.at[cells].set(lam)
        else:
            out[cells] = lam
    out = out if traced else device_array(out)
    return out
