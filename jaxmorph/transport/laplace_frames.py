"""Local growth frames from a Laplace potential (thesis section 3.1.2) and about a curve.

Here, not in :mod:`jaxmorph.growth`: the potential is a diffusion solve (:mod:`jaxmorph.transport`).

The thesis's method: solve ``∇²q = 0`` with ``q = 1`` on an inlet facet set, ``q = 0`` on an
outlet set and ``n·∇q = 0`` elsewhere. The streamlines of ``∇q`` follow the curve of the domain,
so the first basis vector is ``e1 = ∇q / |∇q|`` (pointing from the inlet towards the outlet:
``−∇q`` direction, see ``toward``), the second a given direction made orthogonal to it
(Gram-Schmidt), the third their cross product. Frames are returned in the engine's layout
(E, Q, 3, 3) with columns (e1, e2, e3), ready for :func:`jaxmorph.solid.solid_problem`.

On a tube sector with its two cut faces as inlet and outlet, ``e1`` is the hoop direction, ``e2``
the axis and ``e3 = e1 × e2`` the (signed) radial direction; :func:`laplace_tube_frames`
reorders them to the (e_R, e_h, e_z) convention of the stomach model. A growth tensor
``Q diag(λ) Qᵀ`` does not depend on the signs of the columns.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import Mesh
from jaxmorph.transport.diffusion import solve_diffusion

__all__ = ["laplace_potential", "frames_from_first_direction", "laplace_frames", "laplace_tube_frames",
           "curve_frames"]


def laplace_potential(mesh: Mesh, inlet, outlet):
    """Nodal potential q (N,) with q = 1 on ``inlet``, q = 0 on ``outlet`` (facet-set names, node
    indices or predicates), no flux elsewhere; returns the :class:`DiffusionSolution`."""
    return solve_diffusion(mesh, 1.0, [(inlet, 1.0), (outlet, 0.0)])


def frames_from_first_direction(v, direction=(0.0, 0.0, 1.0), fallback=(1.0, 0.0, 0.0),
                                min_norm: float = 0.0) -> np.ndarray:
    """Orthonormal frames (…, 3, 3) with columns (e1 = v/|v|, e2 = direction ⟂ e1, e3 = e1 × e2).

    ``v`` (…, 2 or 3): first directions (2D vectors get a zero third component). ``direction``:
    one 3-vector or one per point (…, 3); where it is (nearly) parallel to e1, ``fallback`` is
    used instead. Raises ParameterError if some |v| ≤ ``min_norm`` (no direction defined).
    """
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1] == 2:
        v = np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    bad = ~(nv[..., 0] > min_norm)
    if np.any(bad):
        raise ParameterError(f"the first direction vanishes at {int(bad.sum())} points (|∇q| = 0): the inlet and "
                             "outlet do not drive a flow there (disconnected region or a stagnation point)")
    e1 = v / nv
    d = np.broadcast_to(np.asarray(direction, dtype=np.float64), e1.shape)
    d2 = d - np.sum(d * e1, axis=-1, keepdims=True) * e1
    n2 = np.linalg.norm(d2, axis=-1, keepdims=True)
    par = n2[..., 0] < 1e-8 * np.linalg.norm(d, axis=-1)
    if np.any(par):
        fb = np.broadcast_to(np.asarray(fallback, dtype=np.float64), e1.shape)
        f2 = fb - np.sum(fb * e1, axis=-1, keepdims=True) * e1
        if np.any(np.linalg.norm(f2, axis=-1)[par] < 1e-8):
            raise ParameterError("both the given direction and the fallback are parallel to e1 somewhere")
        d2 = np.where(par[..., None], f2, d2)
        n2 = np.linalg.norm(d2, axis=-1, keepdims=True)
    e2 = d2 / n2
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def laplace_frames(mesh: Mesh, inlet, outlet, direction=(0.0, 0.0, 1.0), quad_degree: int | None = None,
                   per_element: bool = False, toward: str = "outlet", return_potential: bool = False):
    """The thesis's Laplace frames at the quadrature points, (E, Q, 3, 3) as a JAX array.

    Args:
        mesh: any tri3/tri6/tet4/tet10 mesh (2D meshes: ∇q lies in the plane, the default
            ``direction`` z is out of plane, e3 = e1 × z in the plane).
        inlet, outlet: where q = 1 and q = 0 (facet-set names, node indices or predicates).
        direction: the second direction (made orthogonal to e1).
        quad_degree: quadrature of the solid problem the frames are for (default the element's).
        per_element: one frame per cell (from the volume-mean gradient), broadcast over Q.
        toward: ``"outlet"`` (e1 = −∇q/|∇q|, inlet → outlet) or ``"inlet"`` (e1 = +∇q/|∇q|).
        return_potential: also return the :class:`DiffusionSolution` of q.
    """
    sol = laplace_potential(mesh, inlet, outlet)
    geo = element_geometry(mesh, quad_degree)
    g = np.einsum("ea,eqad->eqd", sol.c[np.asarray(mesh.cells)], geo.dNdX)
    if per_element:
        w = geo.wdet / geo.wdet.sum(axis=1, keepdims=True)
        g = np.broadcast_to(np.einsum("eq,eqd->ed", w, g)[:, None, :], g.shape)
    if toward not in ("outlet", "inlet"):
        raise ParameterError(f"toward must be 'outlet' or 'inlet', got {toward!r}")
    sign = -1.0 if toward == "outlet" else 1.0
    scale = 1e-12 / max(np.ptp(mesh.points, axis=0).max(), 1e-300)
    frames = jnp.asarray(frames_from_first_direction(sign * g, direction, min_norm=scale))
    return (frames, sol) if return_potential else frames


def laplace_tube_frames(mesh: Mesh, inlet, outlet, axis=(0.0, 0.0, 1.0), **kw):
    """Laplace frames of a tube sector reordered to (e_R, e_h, e_z): e_h = e1 (from the Laplace
    flow between the two cut faces), e_z = the axis made orthogonal, e_R = e_h × e_z."""
    F = laplace_frames(mesh, inlet, outlet, direction=axis, **kw)
    return F[..., [2, 0, 1]]


def curve_frames(xq, curve, up=None) -> jnp.ndarray:
    """Analytic (e_R, e_h, e_z) frames about a polyline centreline ``curve`` (M, 3).

    For each point the nearest point on the polyline gives the tangent e_z (segment direction)
    and the radial direction e_R (the point's offset from the curve, made orthogonal to e_z);
    e_h = e_z × e_R. For a straight two-point curve this is
    :func:`jaxmorph.growth.cylindrical_frames`. Points on the curve itself get the radial
    direction ``up`` made orthogonal (default: any normal).
    """
    x = np.asarray(xq, dtype=np.float64)
    if x.shape[-1] == 2:
        x = np.concatenate([x, np.zeros(x.shape[:-1] + (1,))], axis=-1)
    c = np.asarray(curve, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] < 2 or c.shape[1] != 3:
        raise ParameterError(f"curve must be (M ≥ 2, 3) points, got shape {c.shape}")
    a, b = c[:-1], c[1:]
    seg = b - a
    L2 = np.sum(seg**2, axis=1)
    if np.any(L2 <= 0):
        raise ParameterError("curve has repeated points (zero-length segment)")
    shp = x.shape[:-1]
    p = x.reshape(-1, 3)
    best_d = np.full(p.shape[0], np.inf)
    best_t = np.zeros((p.shape[0], 3))
    best_c = np.zeros((p.shape[0], 3))
    for i in range(seg.shape[0]):  # polylines are short: loop over segments, vectorise over points
        s = np.clip((p - a[i]) @ seg[i] / L2[i], 0.0, 1.0)
        q = a[i] + s[:, None] * seg[i]
        d = np.sum((p - q) ** 2, axis=1)
        upd = d < best_d
        best_d[upd], best_c[upd] = d[upd], q[upd]
        best_t[upd] = seg[i] / np.sqrt(L2[i])
    ez = best_t
    r = p - best_c
    r = r - np.sum(r * ez, axis=1, keepdims=True) * ez
    nr = np.linalg.norm(r, axis=1, keepdims=True)
    ref = np.array(up if up is not None else [1.0, 0.0, 0.0], dtype=np.float64)
    alt = ref - np.sum(ref * ez, axis=1, keepdims=True) * ez if ref.ndim == 1 else ref
    small = np.linalg.norm(alt, axis=1) < 1e-8
    alt[small] = np.cross(ez[small], [0.0, 1.0, 0.0])
    eR = np.where(nr > 1e-12, r / np.where(nr > 1e-12, nr, 1.0), alt / np.linalg.norm(alt, axis=1, keepdims=True))
    eh = np.cross(ez, eR)
    F = np.stack([eR, eh, ez], axis=-1).reshape(shp + (3, 3))
    return jnp.asarray(F)
