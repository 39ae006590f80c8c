"""The pose of a shape target: a rotation (a rotation vector in 3D, an angle in 2D), a translation
and a log scale that map the target into the model's frame, and their report."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["pose_labels", "pose_transform", "transform_report"]


def pose_labels(dim: int, align: str) -> list[str]:
    """Labels of the pose coordinates: rotation (rad; a rotation vector in 3D), translation, log
    scale."""
    if align == "none":
        return []
    rot = ["pose:rotation_x", "pose:rotation_y", "pose:rotation_z"] if dim == 3 else ["pose:rotation"]
    out = rot + [f"pose:translation_{a}" for a in "xyz"[:dim]]
    return out + (["pose:log_scale"] if align == "similarity" else [])


def _rotation(w):
    """Rotation matrix of a rotation vector (3,) (Rodrigues; smooth through 0) or an angle (1,)."""
    if w.shape[0] == 1:
        c, s = jnp.cos(w[0]), jnp.sin(w[0])
        return jnp.array([[c, -s], [s, c]])
    th2 = jnp.sum(w * w)
    small = th2 < 1e-16
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    a = jnp.where(small, 1.0 - th2 / 6, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24, (1 - jnp.cos(th)) / jnp.where(small, 1.0, th2))
    K = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return jnp.eye(3) + a * K + b * (K @ K)


def pose_transform(e, dim: int, align: str, center, length: float = 1.0):
    """``(R, t, s)`` of the pose coordinates ``e``: target point p ↦ s R (p − c) + c + t in the
    model's frame (c: the target's centroid, about which it is rotated). The translation
    coordinates are in units of ``length`` (the fit uses a tenth of the target's size, so that
    rotation, translation and log-stretch coordinates are of one scale for its damping and trust
    region)."""
    nr = 3 if dim == 3 else 1
    if align == "none" or e.shape[0] == 0:
        return jnp.eye(dim), jnp.zeros(dim), jnp.asarray(1.0)
    R = _rotation(e[:nr])
    t = length * e[nr:nr + dim]
    s = jnp.exp(e[nr + dim]) if align == "similarity" else jnp.asarray(1.0)
    return R, t, s


def transform_report(e, dim: int, align: str, center, std=None, length: float = 1.0) -> dict:
    """The fitted pose as plain numbers: rotation matrix, angle (deg) and axis, translation, scale,
    and the homogeneous matrix that maps target coordinates into the model's frame; ``std``: the
    coordinates' standard deviations (translation ones in length units)."""
    e = jnp.asarray(e, jnp.float64)
    R, t, s = (np.asarray(a) for a in pose_transform(e, dim, align, center, length))
    c = np.asarray(center)
    A = float(s) * R
    b = c + t - A @ c
    H = np.eye(dim + 1)
    H[:dim, :dim], H[:dim, dim] = A, b
    nr = 3 if dim == 3 else 1
    rv = np.asarray(e[:nr])
    angle = float(np.linalg.norm(rv)) if dim == 3 else float(rv[0])
    out = dict(align=align, rotation=R.tolist(), rotation_degrees=float(np.degrees(abs(angle))),
               translation=t.tolist(), scale=float(s), center=c.tolist(), matrix=H.tolist(),
               coordinates=dict(zip(pose_labels(dim, align), _unit_coordinates(np.asarray(e), dim, length))))
    if dim == 3:
        out["rotation_axis"] = (rv / angle).tolist() if angle > 0 else [0.0, 0.0, 1.0]
    if std is not None:
        sd = _unit_coordinates(np.array([np.nan if v is None else v for v in std], dtype=float), dim, length)
        out["coordinates_std"] = dict(zip(pose_labels(dim, align), [None if not np.isfinite(v) else float(v)
                                                                    for v in sd]))
    return out


def _unit_coordinates(e, dim: int, length: float) -> list:
    """Pose coordinates with the translation in length units (rad, length, log scale)."""
    nr = 3 if dim == 3 else 1
    e = np.array(e, dtype=float)
    e[nr:nr + dim] *= length
    return e.tolist()
