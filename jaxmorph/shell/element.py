"""The quadratic-director 3D-shell element on P2 triangles (see ``shared/design/SHELL.md``).

Reference body and current body of a cell with nodes a = 0..5:

    X(ξ, ζ) = Σ_a N_a(ξ) [X_a + ζ (H_a/2) n_a]          x(ξ, ζ) = Σ_a N_a(ξ) Σ_{k=0..p} ζ^k u_a^k

    F = [x,ξ1  x,ξ2  x,ζ] · [X,ξ1  X,ξ2  X,ζ]⁻¹            (exact 3D kinematics, shifter included)

    Π_e = Σ_q Σ_g w_q w_g det(J0) · det(G) W(F G⁻¹)        (the solid's energy density, unchanged)

Quadrature: a triangle rule in ξ (6-point degree 4 by default, 3-point degree 2 as the
anti-locking option) times Gauss–Legendre points through every thickness layer (the thickness is
split at each material/growth discontinuity). Points are ordered in-plane-major: index
``q * T + g`` for in-plane point q and thickness point g (T thickness points in all).

``F`` is linear in the element unknowns: ``F_iK = Σ_A U_Ai b_AK`` with A = (node, power) and
``b = D · J0⁻¹``, ``D_{A m} = (∂N_a/∂ξ1 ζ^k, ∂N_a/∂ξ2 ζ^k, N_a k ζ^{k−1})``. The element Hessian is
therefore the same contraction as the solid's, ``Σ w b_AK (∂²ψ/∂F∂F)_{iKjL} b_BL``.
"""

from __future__ import annotations

from typing import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxmorph.elements.quadrature import quadrature
from jaxmorph.elements.reference import tri6_gradient, tri6_shape
from jaxmorph.errors import ParameterError

__all__ = ["ShellQuadrature", "shell_quadrature", "thickness_rule", "reference_state", "reference_jacobians",
           "cell_jacobians", "shape_table", "deformation_gradients", "shell_frames"]


def thickness_rule(n_gauss: int, layers: Sequence[float] | None = None):
    """Gauss–Legendre points through the thickness, ``n_gauss`` per layer.

    ``layers``: interior interface positions in ζ ∈ (−1, 1) (sorted), e.g. ``[0.0]`` for two
    equal layers. Returns (ζ (T,), weights (T,) summing to 2, layer index (T,)).
    """
    cuts = np.concatenate([[-1.0], np.sort(np.asarray(layers if layers is not None else [], float)), [1.0]])
    if np.any(np.diff(cuts) <= 0) or cuts[0] < -1 or cuts[-1] > 1:
        raise ParameterError(f"layer interfaces must be strictly inside (-1, 1) and increasing, got {layers}")
    g, w = np.polynomial.legendre.leggauss(int(n_gauss))
    z, wz, lid = [], [], []
    for l in range(cuts.size - 1):
        a, b = cuts[l], cuts[l + 1]
        z.append(0.5 * (a + b) + 0.5 * (b - a) * g)
        wz.append(0.5 * (b - a) * w)
        lid.append(np.full(g.size, l))
    return np.concatenate(z), np.concatenate(wz), np.concatenate(lid)


class ShellQuadrature(eqx.Module):
    """The product rule of one cell: in-plane points × thickness points (P = Q·T points).

    Attributes:
        xi (Q, 2), w_plane (Q,): triangle rule on {ξ1, ξ2 ≥ 0, ξ1 + ξ2 ≤ 1} (weights sum to 1/2).
        zeta (T,), w_thick (T,): thickness points and weights (sum 2); layer (T,) their layer.
        N (Q, 6), dN (Q, 6, 2): tri6 shape functions and ξ-derivatives at the in-plane points.
        D (P, 6(p+1), 3): the table D_{A m} above, A = a (p+1) + k.
        weights (P,): w_q w_g.
    """

    xi: np.ndarray
    w_plane: np.ndarray
    zeta: np.ndarray
    w_thick: np.ndarray
    layer: np.ndarray
    N: np.ndarray
    dN: np.ndarray
    D: np.ndarray
    weights: np.ndarray
    order: int = eqx.field(static=True)

    @property
    def n_plane(self) -> int:
        return int(self.N.shape[0])

    @property
    def n_layers(self) -> int:
        return int(self.layer.max()) + 1

    @property
    def n_thick(self) -> int:
        return int(self.zeta.shape[0])

    @property
    def n_points(self) -> int:
        return self.n_plane * self.n_thick


def shape_table(N: np.ndarray, dN: np.ndarray, zeta: np.ndarray, order: int) -> np.ndarray:
    """D (Q·T, 6(p+1), 3): ∂x/∂(ξ1, ξ2, ζ) = Σ_A U_A ⊗ D_A at every point."""
    k = np.arange(order + 1)
    zk = zeta[:, None] ** k  # (T, p+1)
    dzk = np.where(k > 0, k * zeta[:, None] ** np.maximum(k - 1, 0), 0.0)  # (T, p+1)
    Q, T = N.shape[0], zeta.size
    D = np.empty((Q, T, 6, order + 1, 3))
    D[..., 0] = dN[:, None, :, None, 0] * zk[None, :, None, :]
    D[..., 1] = dN[:, None, :, None, 1] * zk[None, :, None, :]
    D[..., 2] = N[:, None, :, None] * dzk[None, :, None, :]
    return D.reshape(Q * T, 6 * (order + 1), 3)


def shell_quadrature(order: int = 2, plane: str | int = "full", layers: Sequence[float] | None = None,
                     n_gauss: int | None = None) -> ShellQuadrature:
    """The product rule for through-thickness order ``order`` (p ≥ 1; p = 2 is the minimum that
    does not lock in thickness/Poisson).

    ``plane``: "full" (6-point, degree 4), "reduced" (3-point, degree 2) or a degree (1, 2, 4).
    ``n_gauss``: Gauss points per layer (default p + 1). ``layers``: see :func:`thickness_rule`.
    """
    if int(order) < 1:
        raise ParameterError(f"through-thickness order p must be >= 1, got {order}")
    deg = {"full": 4, "reduced": 2}.get(plane, plane)
    xi, wq = quadrature("triangle", int(deg))
    N, dN = tri6_shape(xi), tri6_gradient(xi)
    zeta, wz, lid = thickness_rule(order + 1 if n_gauss is None else n_gauss, layers)
    D = shape_table(N, dN, zeta, order)
    return ShellQuadrature(xi=xi, w_plane=wq, zeta=zeta, w_thick=wz, layer=lid, N=N, dN=dN, D=D,
                           weights=(wq[:, None] * wz[None, :]).ravel(), order=int(order))


def reference_state(points, normals, thickness, order: int):
    """Nodal unknowns of the reference state: u⁰ = X, u¹ = H n / 2, u^k = 0 (k ≥ 2); (N, p+1, 3)."""
    U = jnp.zeros((points.shape[0], order + 1, 3), dtype=jnp.result_type(points, float))
    U = U.at[:, 0].set(points)
    return U.at[:, 1].set(0.5 * thickness[:, None] * normals)


def reference_jacobians(Xe, ne, He, N, dN, zeta):
    """J0 = [X,ξ1  X,ξ2  X,ζ] (columns) at every point of one cell, (Q·T, 3, 3).

    Xe, ne: (6, 3) nodal positions and normals; He (6,); N (Q, 6), dN (Q, 6, 2); zeta (T,).
    """
    d = 0.5 * He[:, None] * ne  # (6, 3)
    t = jnp.einsum("qam,ai->qim", dN, Xe)[:, None] + zeta[None, :, None, None] * jnp.einsum("qam,ai->qim", dN, d)[:, None]
    xz = jnp.einsum("qa,ai->qi", N, d)  # (Q, 3)
    Q, T = N.shape[0], zeta.shape[0]
    J = jnp.concatenate([t, jnp.broadcast_to(xz[:, None, :, None], (Q, T, 3, 1))], axis=-1)
    return J.reshape(Q * T, 3, 3)


def cell_jacobians(mesh, quad: ShellQuadrature, zeta) -> np.ndarray:
    """J0 = [X,ξ1  X,ξ2  X,ζ] at the in-plane points × ``zeta`` of every cell of ``mesh`` (numpy,
    for the set-up), (E, Q, Z, 3, 3)."""
    c = np.asarray(mesh.cells)
    X, d = mesh.points[c], 0.5 * mesh.thickness[c][..., None] * mesh.normals[c]
    zeta = np.asarray(zeta, float)
    t = np.einsum("qam,eai->eqim", quad.dN, X)[:, :, None] + \
        zeta[None, None, :, None, None] * np.einsum("qam,eai->eqim", quad.dN, d)[:, :, None]
    xz = np.einsum("qa,eai->eqi", quad.N, d)
    xz = np.broadcast_to(xz[:, :, None, :, None], t.shape[:-1] + (1,))
    return np.concatenate([t, xz], axis=-1)


def deformation_gradients(Ue, D, J0inv):
    """F (P, 3, 3) from the element unknowns Ue (6(p+1), 3), the table D (P, 6(p+1), 3) and J0⁻¹."""
    return jnp.einsum("Ai,pAm,pmK->piK", Ue, D, J0inv)


def shell_frames(J0: np.ndarray, axis=None) -> np.ndarray:
    """Growth frames at the points, columns (e_h, e_z, n) as in SHELL.md:

    n = (X,ξ1 × X,ξ2)/|·| from the reference tangents at the point, e_z the unit projection of
    ``axis`` onto the tangent plane (the tube's centreline direction; default the global x axis),
    e_h = n × e_z. ``axis``: (3,) or per point (..., 3) matching J0's leading axes. Where the
    projection vanishes (an umbilic such as a cap's pole) an arbitrary tangent direction is used:
    there in-plane growth should be isotropic (see :func:`jaxmorph.shell.growth.blend_isotropic`).
    Returns (..., 3, 3).
    """
    J0 = np.asarray(J0, float)
    n = np.cross(J0[..., :, 0], J0[..., :, 1])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    a = np.broadcast_to(np.asarray([1.0, 0.0, 0.0] if axis is None else axis, float), n.shape)
    ez = a - np.sum(a * n, -1, keepdims=True) * n
    nz = np.linalg.norm(ez, axis=-1, keepdims=True)
    # fallback: the first reference tangent
    t1 = J0[..., :, 0] - np.sum(J0[..., :, 0] * n, -1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    small = nz < 1e-8 * np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-300)
    ez = np.where(small, t1, ez / np.where(small, 1.0, nz))
    eh = np.cross(n, ez)
    return np.stack([eh, ez, n], axis=-1)
