"""Volumes and simple geometric fits of deformed configurations."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxmorph.elements import element_geometry
from jaxmorph.elements.linalg3 import det3
from jaxmorph.solid import deformation_gradient


def deformed_volume(mesh, u, degree: int = 4):
    """Volume (area in 2D) of the deformed body ∫ det F dV, integrated with a degree-4 rule
    (exact for P2 elements, whose det F is cubic). Differentiable in ``u`` (N, dim)."""
    geo = element_geometry(mesh, degree)
    u = jnp.asarray(u).reshape(mesh.n_points, mesh.dim)
    ue = u[jnp.asarray(mesh.cells)]
    import jax

    F = jax.vmap(deformation_gradient)(ue, jnp.asarray(geo.dNdX))
    return jnp.sum(jnp.asarray(geo.wdet) * det3(F))


def fit_circle(points) -> tuple[np.ndarray, float]:
    """Least-squares circle through 2D points (Kåsa fit): (centre (2,), radius)."""
    p = np.asarray(points, dtype=np.float64)[:, :2]
    A = np.c_[2 * p, np.ones(len(p))]
    b = np.sum(p**2, axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:2]
    return c, float(np.sqrt(sol[2] + c @ c))
