"""Shape of the bud tip: a flattening (shouldering) index and a two-lobe measure (thesis §5.3).

Both are read off the *profile* of the basal (outer) epithelial surface, ζ = +1, in each symmetry
plane of the ROI, as a polyline through the shell's nodes (P2: vertices and edge midpoints):

* ``xz`` — the cut plane y = 0: meridian θ = π (x < 0) up to the tip, then θ = 0 back down;
  lateral coordinate x. Split flux spots of cases 2–4 lie in this plane (``split_axis`` x).
* ``yz`` — the plane x = 0: meridian θ = π/2 and its mirror image across y = 0; lateral
  coordinate y. Deformed points are projected onto the plane (their x is zero by the x → −x
  symmetry of every case up to the mesh's own asymmetry).

Profile points p_i = (lateral, z) are ordered from −lateral to +lateral over the tip. At a
point the curvature is the signed Menger curvature of it and its second neighbours on either side,

    κ_i = −2 (p_i − p_{i−2}) × (p_{i+2} − p_i) / (|p_i − p_{i−2}| |p_{i+2} − p_i| |p_{i+2} − p_{i−2}|)

(1/µm): the curvature of the circle through the three points, > 0 where the profile is convex
(a dome), < 0 where it is concave (a dimple). It is exact on a circle whatever the spacing, and
converges like h² on smooth profiles with smoothly varying spacing (h where the spacing jumps).
Second neighbours, not first: P2 vertices and edge midpoints carry errors of different size, and
a three-point curvature multiplies them by 1/h²; consecutive triples oscillate by ±1 % node to
node on the deformed lung cap (case 1, L = 20 µm: F = 0.972 / 0.980 / 0.984 on the coarse /
medium / fine meshes), same-parity triples do not (0.987 / 0.990 / 0.990).
The *cap* points are those whose reference parameter s ≥ ℓ (the tube's length); only cap points
whose stencil lies on the cap carry a κ here, so the straight tube never enters.

Measures (per plane; dimensionless unless noted):

* **flattening index** F = κ_tip / max_cap κ: 1 when the tip is the most curved point of the cap
  (a dome: a sphere, or the short-axis profile of the ellipsoidal cap); < 1 when some point off
  the tip is more curved than the tip — a flattened tip with shoulders; ≤ 0 a flat or dimpled
  tip. The undeformed caps: F = 1 exactly (to round-off) on the sphere of cases 1 and 2 (both
  planes) and in the yz plane of the ellipsoidal cap (a, b, c) of cases 3 and 4 (its tip is its
  most curved point there); in xz the parallel surface at distance d of the ellipse with
  semi-axes a (x) and c (z) has κ/(1 + d κ) with κ = c/a² at the tip and κ → a/c² at the
  equator, F → (c/a²)/(1 + d c/a²) · (1 + d a/c²)/(a/c²) = 0.578 for the defaults (Φ = 15 µm),
  approached like h as the first stencil point nears the equator (0.588 coarse, 0.580 fine). A
  reference value ``*_ref`` is therefore reported beside each deformed one: growth flattens the
  tip where F < F_ref.
* **shoulder angle** (degrees): the angle from the tip, along the cap (90° − ψ, ψ the cap
  latitude), of the most curved point; among points within 1e-9 of the largest κ the one nearest
  the tip (so 0 on a sphere).
* **lobe depth** (µm): max_profile z − z_tip ≥ 0, the depth of the dip at the tip below the
  highest points of the profile: 0 while the tip is the highest point; > 0 once two lobes rise
  on either side of it. **lobe offset** (µm): |lateral| of that highest point (0 without lobes).

:func:`tip_shape` evaluates all of these on a :class:`~jaxmorph.scenarios.lung.model.LungModel`'s
deformed and reference shells; the rest are small numpy functions of their arguments.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.errors import ParameterError

__all__ = ["PLANES", "profile_nodes", "profile_points", "menger_curvature", "flattening", "lobes", "profile_shape",
           "tip_shape"]

#: symmetry planes of the half ROI in which the tip profile is read: (meridian θ of the −lateral
#: branch, θ of the +lateral branch, coordinate of the lateral axis, sign of the −lateral branch)
PLANES = {"xz": (np.pi, 0.0, 0, 1.0), "yz": (0.5 * np.pi, 0.5 * np.pi, 1, -1.0)}

#: two curvatures closer than this (relative) count as equal when locating the shoulder
_TIE = 1e-9


def profile_nodes(params: np.ndarray, pole: int, plane: str, s_tube: float, tol: float = 1e-9):
    """Nodes of the tip profile in ``plane`` (see :data:`PLANES`), ordered from −lateral to +lateral.

    Args:
        params: (N, 2) node parameters (θ, s) of an epithelium mesh (θ ∈ [0, π], s up to the pole).
        pole: index of the tip node. plane: ``"xz"`` or ``"yz"``. s_tube: ℓ, where the cap starts.
        tol: tolerance on θ (radians).

    Returns:
        (idx (M,), sign (M,), on_cap (M,) bool): node indices, the factor (±1) that maps each
        node's lateral coordinate onto the profile's lateral axis, and whether its s ≥ ℓ.
    """
    if plane not in PLANES:
        raise ParameterError(f"tip profile: unknown plane {plane!r}; known: {', '.join(PLANES)}")
    P = np.asarray(params, float)
    th_lo, th_hi, _, sign_lo = PLANES[plane]
    not_pole = np.arange(P.shape[0]) != pole

    def branch(th):
        i = np.nonzero(not_pole & np.isclose(P[:, 0], th, rtol=0.0, atol=tol))[0]
        return i[np.argsort(P[i, 1], kind="stable")]

    lo, hi = branch(th_lo), branch(th_hi)
    if lo.size < 2 or hi.size < 2:
        raise ParameterError(f"tip profile {plane}: the mesh has no meridian at θ = {th_lo:.4g} and {th_hi:.4g} "
                             f"(an epithelium mesh of the lung's (θ, s) lattice is needed)")
    idx = np.concatenate([lo, [pole], hi[::-1]])
    sign = np.concatenate([np.full(lo.size, sign_lo), [1.0], np.ones(hi.size)])
    s_tol = tol * max(1.0, float(np.max(np.abs(P[:, 1]))))
    return idx, sign, P[idx, 1] >= s_tube - s_tol


def profile_points(x: np.ndarray, idx: np.ndarray, sign: np.ndarray, plane: str) -> np.ndarray:
    """(M, 2) profile points (lateral, z) in µm from node positions ``x`` (N, 3)."""
    x = np.asarray(x, float)
    return np.stack([sign * x[idx, PLANES[plane][2]], x[idx, 2]], axis=1)


def menger_curvature(p: np.ndarray, stride: int = 1) -> np.ndarray:
    """Signed curvature (1/length) of the circle through p[j − stride], p[j], p[j + stride] for
    every j with both neighbours in the polyline ``p`` (M, 2), (M − 2 stride,); > 0 where the
    polyline turns clockwise (a convex dome traversed from −lateral to +lateral). Coincident
    points raise."""
    p = np.asarray(p, float)
    m = len(p) - stride
    a, b = p[stride:m] - p[:m - stride], p[2 * stride:] - p[stride:m]
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    lc = np.linalg.norm(p[2 * stride:] - p[:m - stride], axis=1)
    if np.any(la * lb * lc == 0.0):
        raise ParameterError("tip profile: two profile points coincide (a degenerate deformed shell?)")
    return -2.0 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / (la * lb * lc)


def flattening(p: np.ndarray, on_cap: np.ndarray, tip: int, stride: int = 2) -> tuple[float, float, int]:
    """(F, κ_tip, j) of the profile ``p`` (M, 2) with cap mask ``on_cap`` (M,) and the tip's
    position ``tip`` in it: the flattening index F = κ_tip / max κ over the cap points whose
    stencil (± ``stride``) is on the cap too, and j the position of the most curved point
    (nearest the tip among ties). F is NaN when no cap point is convex."""
    on_cap = np.asarray(on_cap, bool)
    s = int(stride)
    if not (s <= tip < len(p) - s and on_cap[tip - s:tip + s + 1].all()):
        raise ParameterError(f"tip profile: the tip needs {s} cap points on either side")
    k = np.full(len(p), -np.inf)
    inner = on_cap[:-2 * s] & on_cap[s:-s] & on_cap[2 * s:]
    k[s:-s] = np.where(inner, menger_curvature(p, s), -np.inf)
    k_max = float(np.max(k))
    near = np.nonzero(k >= k_max - _TIE * abs(k_max))[0]
    j = int(near[np.argmin(np.abs(near - tip))])
    F = float(k[tip] / k_max) if k_max > 0 else float("nan")
    return F, float(k[tip]), j


def lobes(p: np.ndarray, tip: int) -> tuple[float, float]:
    """(depth, offset) in the units of ``p``: how far the highest point of the profile rises above
    the tip (≥ 0) and its lateral distance from the tip (0 when the tip is the highest point)."""
    p = np.asarray(p, float)
    j = int(np.argmax(p[:, 1]))
    if p[j, 1] <= p[tip, 1]:
        return 0.0, 0.0
    return float(p[j, 1] - p[tip, 1]), float(abs(p[j, 0] - p[tip, 0]))


def profile_shape(p: np.ndarray, on_cap: np.ndarray, tip: int, psi_deg: np.ndarray) -> dict[str, float]:
    """All measures of one profile: ``flattening``, ``tip_curvature`` (1/µm), ``shoulder_deg``
    (angle from the tip of the most curved point, from the reference cap latitudes ``psi_deg``
    (M,) of the profile's nodes), ``lobe_depth_um``, ``lobe_offset_um``."""
    F, k_tip, j = flattening(p, on_cap, tip)
    depth, offset = lobes(p, tip)
    return dict(flattening=F, tip_curvature=k_tip, shoulder_deg=float(90.0 - psi_deg[j]), lobe_depth_um=depth,
                lobe_offset_um=offset)


def tip_shape(model, u, zeta: float = 1.0) -> dict[str, float]:
    """The tip-shape measures of a solved lung shell (module docstring), as plain floats.

    Args:
        model: a :class:`~jaxmorph.scenarios.lung.model.LungModel`.
        u: the shell's free DOFs (what ``model.solve()`` returns as ``u_free``, or
            ``model.equilibrium(theta)``).
        zeta: the surface read (+1 basal, the default; −1 apical; 0 mid).

    Returns:
        For each plane P in (xz, yz): ``flattening_P``, ``flattening_P_ref`` (undeformed),
        ``tip_curvature_P`` (1/µm), ``shoulder_deg_P``, ``lobe_depth_P_um``, ``lobe_offset_P_um``.
    """
    prob, g = model.base_problem, model.geometry
    P = np.asarray(model.shell_mesh.params)
    x = np.asarray(prob.surface(u, zeta))
    X = np.asarray(prob.reference_surface(zeta))
    psi = np.degrees(np.clip((P[:, 1] - g.tube_length) / g.cap, 0.0, 0.5 * np.pi))
    out = {}
    for plane in PLANES:
        idx, sign, cap = profile_nodes(P, model.pole, plane, g.tube_length)
        tip = int(np.nonzero(idx == model.pole)[0][0])
        cur = profile_shape(profile_points(x, idx, sign, plane), cap, tip, psi[idx])
        ref = flattening(profile_points(X, idx, sign, plane), cap, tip)[0]
        out.update({f"flattening_{plane}": cur["flattening"], f"flattening_{plane}_ref": ref,
                    f"tip_curvature_{plane}": cur["tip_curvature"], f"shoulder_deg_{plane}": cur["shoulder_deg"],
                    f"lobe_depth_{plane}_um": cur["lobe_depth_um"], f"lobe_offset_{plane}_um": cur["lobe_offset_um"]})
    return out
