"""Derived fields of a solid solution, per cell: Cauchy stress, principal stresses, J, det G.

Computed here once, above :mod:`jaxmorph.solid` (rank 5), so that the writers in
:mod:`jaxmorph.io` take plain arrays and the metrics take the stress they need from one place.
Every field is the volume-weighted mean over a cell's quadrature points of the grown body at
full growth (t = 1); stresses are in the moduli's unit (e.g. Pa).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.elements.linalg3 import det3
from jaxmorph.solid import point_deformation_gradients

__all__ = ["cell_means", "cell_principal_stresses", "max_principal_stress", "solution_fields", "vtu_cell_data"]


def cell_means(problem, u_full):
    """Cell means of the Cauchy stress (E, 3, 3), of J = det F (E,) and of det G (E,), as a
    traceable JAX function of the full displacement ``u_full`` (N, dim)."""
    _, Ginv, detG = problem.growth.at(1.0)
    ue = jnp.asarray(u_full)[problem.cells]

    def one(ue, dNdX, wdet, mat, Gi, dG):
        F = point_deformation_gradients(ue, dNdX, mat, Gi, dG, problem.plane)
        sig = jax.vmap(mat.cauchy)(F, Gi, dG)
        w = wdet / jnp.sum(wdet)
        J = det3(F)
        return jnp.einsum("q,qij->ij", w, sig), jnp.sum(w * J), jnp.sum(w * dG)

    return jax.vmap(one)(ue, problem.dNdX, problem.wdet, problem.material, Ginv, detG)


_cell_means_jit = eqx.filter_jit(cell_means)


def cell_principal_stresses(problem, x):
    """Cell-mean principal Cauchy stresses (E, 3), descending, as a JAX function of the deformed
    positions ``x`` (N, dim) (differentiable: the metrics and fits use it)."""
    sig, _, _ = cell_means(problem, jnp.asarray(x) - problem.points)
    return jnp.linalg.eigvalsh(0.5 * (sig + jnp.swapaxes(sig, 1, 2)))[:, ::-1]


def max_principal_stress(problem, x, softness: float | None = None):
    """The largest first principal stress over the cells (moduli's unit). With ``softness`` (in
    stress units) a smooth maximum ``s·logsumexp(σ1/s)`` (differentiable everywhere)."""
    s1 = cell_principal_stresses(problem, x)[:, 0]
    if softness is None:
        return jnp.max(s1)
    return softness * jax.scipy.special.logsumexp(s1 / softness)


def solution_fields(problem, u_full) -> dict[str, np.ndarray]:
    """Cell fields of the solution ``u_full`` (N, dim), as numpy arrays.

    Returns ``cauchy_stress`` (E, 9) (row-major flattened 3×3), ``principal_stress`` (E, 3)
    sorted descending, ``first_principal_stress`` (E,), ``J`` = det F (E,), ``det_G`` (E,).
    """
    sig, J, dG = (np.asarray(a) for a in _cell_means_jit(problem, device_array(u_full)))
    sig = 0.5 * (sig + np.swapaxes(sig, 1, 2))
    principal = np.linalg.eigvalsh(sig)[:, ::-1]
    return dict(cauchy_stress=sig.reshape(-1, 9), principal_stress=principal,
                first_principal_stress=principal[:, 0], J=J, det_G=dG)


def vtu_cell_data(fields: dict) -> dict[str, np.ndarray]:
    """The cell fields a solution VTU carries (those of ``cauchy_stress``,
    ``first_principal_stress``, ``J``, ``det_G`` that ``fields`` holds), picked from
    :func:`solution_fields`' dict for :func:`jaxmorph.io.write_solution`'s ``cell_data``."""
    return {k: fields[k] for k in ("cauchy_stress", "first_principal_stress", "J", "det_G") if k in fields}
