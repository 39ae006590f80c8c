"""Local orthonormal frames at quadrature points (columns: first, second, third direction)."""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import broadcast_device, device_array


def cartesian_frames(n_cells: int, n_quad: int, rotation=None) -> Float[Array, "E Q 3 3"]:
    """The global axes (or one fixed rotation ``rotation`` (3,3)) at every point."""
    R = np.eye(3) if rotation is None else rotation
    return broadcast_device(R, (n_cells, n_quad, 3, 3))


def cylindrical_frames(xq: Float[np.ndarray, "E Q dim"], origin=(0.0, 0.0, 0.0),
                       axis=(0.0, 0.0, 1.0)) -> Float[Array, "E Q 3 3"]:
    """Frames (e_R, e_h, e_z) about the line through ``origin`` along ``axis``.

    e_R: radial (away from the axis), e_h: hoop (= e_z × e_R), e_z: the axis. In 2D (xq with two
    columns) the axis is out of plane and the frame is (e_r, e_θ, e_3). Points on the axis get an
    arbitrary (but orthonormal) radial direction.
    """
    xq = np.asarray(xq, dtype=np.float64)
    if xq.shape[-1] == 2:
        xq = np.concatenate([xq, np.zeros(xq.shape[:-1] + (1,))], axis=-1)
    ez = np.asarray(axis, dtype=np.float64)
    ez = ez / np.linalg.norm(ez)
    d = xq - np.asarray(origin, dtype=np.float64)
    r = d - (d @ ez)[..., None] * ez
    nr = np.linalg.norm(r, axis=-1, keepdims=True)
    # a fallback radial direction for points on the axis
    trial = np.array([1.0, 0.0, 0.0]) if abs(ez[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    fallback = trial - (trial @ ez) * ez
    fallback /= np.linalg.norm(fallback)
    eR = np.where(nr > 1e-14, r / np.where(nr > 1e-14, nr, 1.0), fallback)
    eh = np.cross(ez, eR)
    return device_array(np.stack([eR, eh, np.broadcast_to(ez, eR.shape)], axis=-1))
