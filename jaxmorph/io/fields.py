"""Derived fields of a solution: Cauchy stress, principal stresses, J, det G, per cell."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.solid import deformation_gradient


@eqx.filter_jit
def _cell_fields(problem, u_full):
    _, Ginv, detG = problem.growth.at(1.0)
    ue = u_full[problem.cells]

    def one(ue, dNdX, wdet, mat, Gi, dG):
        F = deformation_gradient(ue, dNdX)
        sig = jax.vmap(mat.cauchy)(F, Gi, dG)
        w = wdet / jnp.sum(wdet)
        J = jnp.linalg.det(F)
        return (jnp.einsum("q,qij->ij", w, sig), jnp.sum(w * J), jnp.sum(w * dG))

    return jax.vmap(one)(ue, problem.dNdX, problem.wdet, problem.material, Ginv, detG)


def solution_fields(problem, u_full) -> dict[str, np.ndarray]:
    """Cell fields (volume-weighted means over each cell's quadrature points).

    Returns ``cauchy_stress`` (E, 3, 3) and its flattened form (E, 9), ``principal_stress`` (E, 3)
    sorted descending, ``first_principal_stress`` (E,), ``J`` = det F (E,), ``det_G`` (E,).
    Stresses are in the moduli's unit (e.g. Pa).
    """
    sig, J, dG = (np.asarray(a) for a in _cell_fields(problem, jnp.asarray(u_full)))
    sig = 0.5 * (sig + np.swapaxes(sig, 1, 2))
    principal = np.linalg.eigvalsh(sig)[:, ::-1]
    return dict(cauchy_stress=sig.reshape(-1, 9), principal_stress=principal,
                first_principal_stress=principal[:, 0], J=J, det_G=dG)
