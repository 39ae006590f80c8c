"""Growth inputs of the shell: stretch and frame arrays in the problem's per-point layout, and the
isotropic blend used at umbilic points (a cap's pole) where the in-plane frame is undefined."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import array_module, device_array

__all__ = ["blend_isotropic", "pole_weight", "stretch_array", "frame_array"]


def blend_isotropic(stretches, weight):
    """Blend in-plane growth (λ1, λ2) towards isotropic √(λ1 λ2) (same area growth) with
    ``weight`` ∈ [0, 1] (1: unchanged, 0: isotropic); λ3 unchanged. Log-linear blend."""
    lam = jnp.asarray(stretches)
    w = jnp.asarray(weight)[..., None]
    iso = jnp.sqrt(lam[..., 0] * lam[..., 1])[..., None]
    inplane = iso ** (1 - w) * lam[..., :2] ** w
    return jnp.concatenate([inplane, lam[..., 2:]], axis=-1)


def pole_weight(points, pole, thickness) -> np.ndarray:
    """0 at ``pole``, rising smoothly (C¹) to 1 at one ``thickness`` away — the weight for
    :func:`blend_isotropic` at an umbilic point where the in-plane frame is undefined."""
    d = np.linalg.norm(np.asarray(points) - np.asarray(pole, float), axis=-1) / thickness
    s = np.clip(d, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def stretch_array(stretches, E: int, Q: int, T: int) -> Float[Array, "E P 3"]:
    """Stretch ratios (3,), (E, 3), (E, Q, 3), (E, P, 3) or (E, Q, T, 3) as (E, P = Q·T, 3)."""
    xp = array_module(stretches)
    s = xp.asarray(stretches, np.float64)
    if s.ndim == 1:
        s = xp.broadcast_to(s, (E, Q, T, 3))
    elif s.ndim == 2:  # (E, 3) per cell
        s = xp.broadcast_to(s[:, None, None, :], (E, Q, T, 3))
    elif s.ndim == 3:
        if s.shape[1] == Q * T and T > 1:  # (E, P, 3)
            s = s.reshape(E, Q, T, 3)
        else:  # (E, Q, 3): constant through the thickness
            s = xp.broadcast_to(s[:, :, None, :], (E, Q, T, 3))
    s = xp.broadcast_to(s, (E, Q, T, 3))
    if xp is np:
        return device_array(np.ascontiguousarray(s.reshape(E, Q * T, 3)))
    return s.reshape(E, Q * T, 3)


def frame_array(frames, E: int, Q: int, T: int) -> np.ndarray:
    """Frames (3, 3), (E, 3, 3), (E, Q, 3, 3) or (E, Q, T, 3, 3) as (E, P = Q·T, 3, 3)."""
    f = np.asarray(frames, float)
    if f.ndim == 2:
        f = np.broadcast_to(f, (E, Q, T, 3, 3))
    elif f.ndim == 3:
        f = np.broadcast_to(f[:, None, None], (E, Q, T, 3, 3))
    elif f.ndim == 4:
        f = np.broadcast_to(f[:, :, None], (E, Q, T, 3, 3))
    return np.broadcast_to(f, (E, Q, T, 3, 3)).reshape(E, Q * T, 3, 3)
