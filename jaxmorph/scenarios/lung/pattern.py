"""Classify the morphogen-flux pattern on the epithelial cap: single spot, ring or split spots.

Measure (documented, thresholds exposed):

* ``dip = 1 − q_tip / q_max`` over the cap (q the flux into the epithelium at the shell nodes,
  q_tip at the pole). ``dip ≤ single_tol`` (default 1 %): the tip is the hot spot —
  **single spot** ([GL18]: the tip extends).
* otherwise the hot spot sits off the tip at latitude ψ*; along that latitude line (its ring of
  nodes on the (θ, s) lattice; inside the O-grid patch over the pole, where nodes do not line up
  on latitudes, q interpolated along the line) the azimuthal contrast ``(max − min) / max`` of q
  decides: ``≤ ring_tol`` (default 5 %) — **ring** (an annulus
  of high flux, [GL18]: the tip flattens); larger — **split** spots (two hot spots, one at θ* and
  its mirror image across the symmetry plane; [GL18]: the tip splits). ``axis`` says along which
  cross-section axis the split spots lie (θ* = 0 or π: x, the major axis; π/2: y).

The thresholds are resolution-aware only in that the ring contrast must exceed the mesh's own
azimuthal noise (for the axisymmetric case 1 at L = 10 µm, coarse/medium/fine: 0.45/0.44/0.14 %
on the O-grid cap, whose patch holds the ring of maxima; 0.11/0.05/0.02 % along the rings of the
polar lattice).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.scenarios.lung.geometry import LungGeometry, LungResolution
from jaxmorph.scenarios.lung.meshes import epithelium_mesh, match_nodes, roi_mesh

__all__ = ["FluxPattern", "classify_flux", "SINGLE_TOL", "RING_TOL", "flux_on_shell", "transition_L"]

SINGLE_TOL = 0.01
RING_TOL = 0.05


@dataclass
class FluxPattern:
    pattern: str  # "single spot" | "ring" | "split"
    dip: float
    azimuthal_contrast: float
    q_tip: float
    q_max: float
    spot_latitude_deg: float  # angle of the hot spot from the tip, along the cap (0: at the tip)
    spot_theta_deg: float  # azimuth of the hot spot (0: +x)
    axis: str | None  # "x" | "y" | None: where split spots lie
    q_mean: float  # mean flux over the epithelium (area-weighted nodal mean on the shell lattice)

    def to_dict(self) -> dict:
        return asdict(self)


def classify_flux(shell, q: np.ndarray, geom: LungGeometry, single_tol: float = SINGLE_TOL,
                  ring_tol: float = RING_TOL) -> FluxPattern:
    """Classify q (n_shell,) on the epithelium of ``shell`` (an :func:`epithelium_mesh`)."""
    q = np.asarray(q, float)
    P = np.asarray(shell.params)
    ell, c = geom.tube_length, geom.cap
    psi = np.clip((P[:, 1] - ell) / c, 0.0, np.pi / 2)
    on_cap = P[:, 1] >= ell - 1e-9 * geom.s_max
    pole = int(shell.node_sets["pole"][0])
    cap_nodes = np.nonzero(on_cap)[0]
    i = cap_nodes[int(np.argmax(q[cap_nodes]))]
    q_tip, q_max = float(q[pole]), float(q[i])
    dip = 1.0 - q_tip / q_max if q_max > 0 else 0.0
    lat = float(np.degrees(np.pi / 2 - psi[i]))
    if dip <= single_tol:
        pattern, contrast, axis, lat, th = "single spot", 0.0, None, 0.0, 0.0
    else:
        q_ring = _latitude_values(shell, q, geom, i)
        contrast = float((q_ring.max() - q_ring.min()) / q_ring.max())
        th = float(np.degrees(P[i, 0]))
        if contrast <= ring_tol:
            pattern, axis = "ring", None
        else:
            pattern = "split"
            axis = "y" if abs(np.sin(P[i, 0])) > abs(np.cos(P[i, 0])) else "x"
    # area-weighted mean over the P2 triangles (vertex-rule free: centroid value × area)
    X = np.asarray(shell.points)
    cells = np.asarray(shell.cells)
    a = 0.5 * np.linalg.norm(np.cross(X[cells[:, 1]] - X[cells[:, 0]], X[cells[:, 2]] - X[cells[:, 0]]), axis=1)
    qc = q[cells[:, 3:]].mean(axis=1)
    return FluxPattern(pattern, float(dip), float(contrast), q_tip, q_max, lat,
                       float(th) if pattern != "single spot" else 0.0, axis, float(np.sum(a * qc) / np.sum(a)))


#: interpolation points per ring segment of the lattice where no ring of nodes carries the latitude
_SAMPLES_PER_SEGMENT = 4
#: the sub-triangles of a P2 triangle (vertices 0–2, midpoints 3–5: edges 01, 12, 20)
_TRI6_SPLIT = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])


def _latitude_values(shell, q: np.ndarray, geom: LungGeometry, i: int) -> np.ndarray:
    """q along the latitude line through node i, θ ∈ [0, π]: the nodes of that ring where the
    (θ, s) lattice has one (every node at node i's s, from θ = 0 to π); above the O-grid patch's
    line ψ1, where nodes do not lie on latitude lines, q interpolated at points of the line (node
    i's θ among them, 4 a ring segment), piecewise linearly on the 4 sub-triangles of each P2 triangle in the
    flattened coordinates (u, v) = (π/2 − ψ)(cos θ, sin θ)."""
    P = np.asarray(shell.params)
    tol = 1e-9 * geom.s_max
    ring = np.nonzero(np.abs(P[:, 1] - P[i, 1]) <= tol)[0]
    n_ring = int(np.sum(np.abs(P[:, 1] - geom.tube_length) <= tol))  # P2 nodes of a lattice ring (the cap's base)
    if ring.size >= n_ring:
        return q[ring]
    psi = np.clip((P[:, 1] - geom.tube_length) / geom.cap, 0.0, np.pi / 2)
    r = 0.5 * np.pi - psi
    uv = np.stack([r * np.cos(P[:, 0]), r * np.sin(P[:, 0])], -1)
    cells = np.asarray(shell.cells)
    cells = cells[(P[cells, 1] >= geom.tube_length).all(axis=1)]
    sub = cells[:, _TRI6_SPLIT].reshape(-1, 3)
    ts = np.union1d(np.linspace(0.0, np.pi, _SAMPLES_PER_SEGMENT * max(n_ring // 2, 1) + 1), [P[i, 0]])
    pts = r[i] * np.stack([np.cos(ts), np.sin(ts)], -1)
    A, B, C = uv[sub[:, 0]], uv[sub[:, 1]], uv[sub[:, 2]]
    det = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (B[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0])
    d = pts[:, None, :] - A[None]
    l1 = (d[..., 0] * (C[:, 1] - A[:, 1]) - d[..., 1] * (C[:, 0] - A[:, 0])) / det
    l2 = ((B[:, 0] - A[:, 0]) * d[..., 1] - (B[:, 1] - A[:, 1]) * d[..., 0]) / det
    lam = np.stack([1.0 - l1 - l2, l1, l2], -1)  # (M, S, 3)
    inside = np.all(lam >= -1e-9, axis=-1)
    if not np.all(inside.any(axis=1)):
        raise ParameterError("flux pattern: a point of the latitude line lies in no cap triangle")
    k = np.argmax(inside, axis=1)
    w = lam[np.arange(len(ts)), k]
    return np.einsum("ma,ma->m", w, q[sub[k]])


def flux_on_shell(geom: LungGeometry, res: LungResolution | str = "coarse", D: float = 1.0, k: float = 1.0):
    """Transport only: (shell mesh, q at its nodes) for one geometry (numpy path, no mechanics)."""
    from jaxmorph.transport import solve_diffusion

    roi = roi_mesh(geom, res)
    shell = epithelium_mesh(geom, res)
    sol = solve_diffusion(roi, D, {"epithelium": 0.0}, {"pleura": k})
    q = -sol.flux_density("epithelium", "P1")[match_nodes(shell, roi, geom)]
    return shell, q


def transition_L(geom: LungGeometry, res: LungResolution | str = "coarse", L_range=(5.0, 40.0), tol: float = 0.25,
                 single_tol: float = SINGLE_TOL, ring_tol: float = RING_TOL) -> dict:
    """The pleural distance L* below which the single hot spot gives way to a ring/split pattern:
    bisection on ``dip(L) − single_tol`` between the ends of ``L_range`` (µm, to ``tol`` µm).
    Returns {"L_star", "below", "above", "evaluations"}; L_star is None if the pattern does not
    change over the range."""
    evals = []

    def dip(L):
        shell, q = flux_on_shell(geom.replace(L=float(L)), res)
        fp = classify_flux(shell, q, geom.replace(L=float(L)), single_tol, ring_tol)
        evals.append({"L": float(L), "pattern": fp.pattern, "dip": fp.dip})
        return fp

    lo, hi = float(L_range[0]), float(L_range[1])
    f_lo, f_hi = dip(lo), dip(hi)
    if (f_lo.pattern == "single spot") == (f_hi.pattern == "single spot"):
        return {"L_star": None, "below": f_lo.pattern, "above": f_hi.pattern, "evaluations": evals}
    if f_lo.pattern == "single spot":  # single at small L, not at large: report as is
        return {"L_star": None, "below": f_lo.pattern, "above": f_hi.pattern, "evaluations": evals}
    below = f_lo.pattern  # the pattern just below L*, updated as the bracket shrinks
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        fm = dip(mid)
        if fm.pattern == "single spot":
            hi = mid
        else:
            lo, below = mid, fm.pattern
    return {"L_star": 0.5 * (lo + hi), "below": below, "above": "single spot", "evaluations": evals}
