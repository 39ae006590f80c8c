"""Per-mesh element geometry: physical shape-function gradients and quadrature weights."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Float

from jaxmorph.elements.reference import get_element
from jaxmorph.errors import MeshError


class ElementGeometry(eqx.Module):
    """Precomputed once per mesh (the reference configuration never changes).

    Attributes:
        dNdX: physical gradients ∂N_a/∂X at each quadrature point, shape (E, Q, n_nodes, dim).
        wdet: quadrature weight × det(∂X/∂ξ), shape (E, Q): reference volume (area in 2D) per point.
        xq: reference coordinates of the quadrature points, shape (E, Q, dim).
        N: shape functions at the quadrature points, shape (Q, n_nodes).
    """

    dNdX: Float[np.ndarray, "E Q n dim"]
    wdet: Float[np.ndarray, "E Q"]
    xq: Float[np.ndarray, "E Q dim"]
    N: Float[np.ndarray, "Q n"]


def jacobians(mesh, xi: np.ndarray) -> np.ndarray:
    """∂X/∂ξ at reference points ``xi`` (Q, dim) of every cell -> (E, Q, dim, dim)."""
    el = get_element(mesh.cell_type)
    dN = el.dN(xi)  # (Q, n, dim)
    Xe = mesh.points[mesh.cells]  # (E, n, dim)
    return np.einsum("ead,qak->eqdk", Xe, dN)


def element_geometry(mesh, degree: int | None = None, check: bool = True) -> ElementGeometry:
    """Gradients and weights for ``mesh`` with the element's quadrature of ``degree``.

    Raises MeshError naming the first cell whose Jacobian is not positive at a quadrature point
    (inverted or degenerate), unless ``check`` is False.
    """
    el = get_element(mesh.cell_type)
    xi, w = el.rule(degree)
    dN = el.dN(xi)
    J = jacobians(mesh, xi)
    det = np.linalg.det(J)
    if check:
        scale = np.max(np.ptp(mesh.points, axis=0)) ** mesh.dim if mesh.n_points else 1.0
        bad = np.nonzero(~(det > 1e-12 * scale))
        if bad[0].size:
            e, q = int(bad[0][0]), int(bad[1][0])
            kind = "inverted" if det[e, q] < 0 else "degenerate (zero volume)" if np.isfinite(det[e, q]) else "NaN"
            raise MeshError(f"cell {e} is {kind}: det(dX/dxi) = {det[e, q]:.3e} at quadrature point {q} "
                            f"(nodes {mesh.cells[e].tolist()}); {bad[0].size} bad points in all")
    Jinv = np.linalg.inv(J)
    dNdX = np.einsum("qak,eqkd->eqad", dN, Jinv)
    N = el.N(xi)
    xq = np.einsum("qa,ead->eqd", N, mesh.points[mesh.cells])
    return ElementGeometry(dNdX=dNdX, wdet=det * w[None, :], xq=xq, N=N)
