"""Volumes and simple geometric fits of deformed configurations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.elements import element_geometry
from jaxmorph.elements.linalg3 import det3
from jaxmorph.solid import deformation_gradient


def deformed_volume(mesh, u, degree: int = 4):
    """Volume (area in 2D) of the deformed body ∫ det F dV, integrated with a degree-4 rule
    (exact for P2 elements, whose det F is cubic). Differentiable in ``u`` (N, dim)."""
    geo = element_geometry(mesh, degree)
    u = device_array(u, np.float64).reshape(mesh.n_points, mesh.dim)
    return _deformed_volume(u, device_array(mesh.cells), device_array(geo.dNdX), device_array(geo.wdet))


@jax.jit
def _deformed_volume(u, cells, dNdX, wdet):
    F = jax.vmap(deformation_gradient)(u[cells], dNdX)
    return jnp.sum(wdet * det3(F))


def fit_circle(points) -> tuple[np.ndarray, float]:
    """Least-squares circle through 2D points (Kåsa fit): (centre (2,), radius)."""
    p = np.asarray(points, dtype=np.float64)[:, :2]
    A = np.c_[2 * p, np.ones(len(p))]
    b = np.sum(p**2, axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:2]
    return c, float(np.sqrt(sol[2] + c @ c))
