"""The O-grid patch over the lung cap's pole (:class:`CapPatch`) and the quad splitting of its
lattice (:func:`split_quads`): no converging meridians at the tip. Used by
:meth:`jaxmorph.scenarios.lung.geometry.LungGeometry.cap_patch` and
:func:`jaxmorph.scenarios.lung.meshes.cap_lattice`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CapPatch", "split_quads"]


#: how far the O-grid's inner curve goes from a circle (0) to a square (1): its corners must not be
#: flat (a circle's: the inner block's corner cells would flatten), its sides' distance from ψ1
#: not much more than at the corners (the transition cells there would be long); and the transition
#: layer's thickness at the corners, in ring-cell widths q1 π/n_theta. Both chosen by the smallest
#: angle of the patch's triangles over TINY/coarse/medium/fine, cases 1 and 4 (the worst of the 8
#: meshes: 29° at 0.2 and 0.6; 16° at 0.5 with a mean thickness of one width; 25–29° at 0.1–0.2
#: and 0.5–0.7)
_INNER_SQUARENESS = 0.2
_CORNER_THICKNESS = 0.6


@dataclass(frozen=True)
class CapPatch:
    """The O-grid patch over the cap's pole, in the flattened polar coordinates
    (u, v) = q (cos θ, sin θ), q = π/2 − ψ (rad), of the cap's scaled unit sphere
    (x/a, y/b, (z − ℓ)/c) = (cos ψ cos θ, cos ψ sin θ, sin ψ), bounded by the lattice line ψ1.

    * a transition layer of n_theta quads: the ψ1 ring's vertices θ_i = iπ/n_theta joined
      radially (along their meridians) to the vertices of an inner curve, a blend of the circle
      and the square with corners on the rays θa = kπ/n_theta and π − θa
      (:data:`_INNER_SQUARENESS`), its corners :data:`_CORNER_THICKNESS` ring cells inside ψ1;
    * the inner block, a half square of (n_theta − 2k) × k quads whose three sides carry the inner
      curve's k, n_theta − 2k, k segments and whose fourth side lies on the symmetry line v = 0
      (y = 0) through the pole; its vertices by discrete transfinite (Coons) interpolation of
      its sides, exactly mirror-symmetric in u (x → −x), so its middle grid line is θ = π/2.

    Why not one Coons block bounded by ψ1 itself: at the corners θa its two sides form one smooth
    arc, the map's Jacobian vanishes there, and the corner cells flatten with refinement (the
    smallest angle fell from 32° to 17.5° from coarse to fine; 33–36° with the layer).

    Edges are straight in (u, v), except those along ψ1, which are the ring's arcs (midpoint at
    the mean θ); (u, v) → the sphere (the azimuthal equidistant map) is smooth, the pole included.

    Attributes: j1 (index of ψ1 in the s lattice), s1 = ℓ + c ψ1 (µm), k, n_theta, and the
    tube length ℓ and cap height c (µm) that map q to s.
    """

    j1: int
    s1: float
    k: int
    n_theta: int
    tube_length: float
    cap: float

    @property
    def n_long(self) -> int:
        """Cells along u of the inner block (its long side and the symmetry line), n_theta − 2k (even)."""
        return self.n_theta - 2 * self.k

    @property
    def q1(self) -> float:
        return 0.5 * np.pi - (self.s1 - self.tube_length) / self.cap

    @property
    def theta_a(self) -> float:
        return self.k * np.pi / self.n_theta

    def _mirrored(self, i, f) -> np.ndarray:
        """f(θ_j) (M, 2) for j = min(i, n − i), mirrored (u → −u) where i > n/2, with u = 0
        exactly at θ = π/2 and v = 0 at θ = 0, π (no round-off off the symmetry lines)."""
        i = np.asarray(i)
        n = self.n_theta
        j = np.minimum(i, n - i)
        uv = f(j * np.pi / n)
        u = np.where(2 * j == n, 0.0, uv[..., 0])
        v = np.where(j == 0, 0.0, uv[..., 1])
        return np.stack([np.where(i > n - i, -u, u), v], -1)

    def ring_uv(self, i) -> np.ndarray:
        """(u, v) (M, 2) of the ring vertices θ_i on ψ1."""
        return self._mirrored(i, lambda th: self.q1 * np.stack([np.cos(th), np.sin(th)], -1))

    def inner_radius(self) -> float:
        """Size r_c (rad) of the inner curve, its corners' distance from the pole: the transition
        layer is :data:`_CORNER_THICKNESS` ring-cell widths thick there."""
        return self.q1 * (1.0 - _CORNER_THICKNESS * np.pi / self.n_theta)

    def inner_uv(self, i) -> np.ndarray:
        """(u, v) (M, 2) of the inner curve's vertices (on the rays θ_i)."""
        ta, b, rc = self.theta_a, _INNER_SQUARENESS, self.inner_radius()

        def f(th):  # th ≤ π/2: the right side (th ≤ θa) or the top side of the unit square
            sq = np.where(th[..., None] <= ta, np.stack([np.full_like(th, np.cos(ta)), np.cos(ta) * np.tan(th)], -1),
                          np.stack([np.sin(ta) / np.tan(np.maximum(th, 1e-300)), np.full_like(th, np.sin(ta))], -1))
            return rc * ((1.0 - b) * np.stack([np.cos(th), np.sin(th)], -1) + b * sq)

        return self._mirrored(i, f)

    def grid_uv(self) -> np.ndarray:
        """(u, v) (N + 1, k + 1, 2) of the inner block's vertex grid (N = n_long; p along u from
        −u to +u, q along v): the inner curve on its three sides, Coons inside."""
        N, k, n = self.n_long, self.k, self.n_theta
        T = self.inner_uv(n - k - np.arange(N + 1))  # top, p = 0 at θ = π − θa
        R = self.inner_uv(np.arange(k + 1))  # right, q = 0 at θ = 0
        Lf = self.inner_uv(n - np.arange(k + 1))  # left
        B = np.stack([T[:, 0] * R[0, 0] / T[-1, 0], np.zeros(N + 1)], -1)  # bottom: the top's u spacing
        xi = (np.arange(N + 1) / N)[:, None, None]
        eta = (np.arange(k + 1) / k)[None, :, None]
        G = ((1 - eta) * B[:, None] + eta * T[:, None] + (1 - xi) * Lf[None] + xi * R[None]
             - ((1 - xi) * (1 - eta) * B[0] + xi * (1 - eta) * B[-1] + (1 - xi) * eta * T[0] + xi * eta * T[-1]))
        G = 0.5 * (G + G[::-1] * np.array([-1.0, 1.0]))  # exact mirror symmetry: u = 0 on the middle line
        G[:, 0, 1] = 0.0  # the symmetry line (no −0.0: atan2 would give −π)
        G[:, k], G[N, :], G[0, :] = T, R, Lf
        return G

    def params(self, uv: np.ndarray) -> np.ndarray:
        """(θ, s) (M, 2) of flattened points (u, v) (M, 2): θ = atan2(v, u) (0 at the pole),
        s = ℓ + c (π/2 − q)."""
        uv = np.asarray(uv, float)
        q = np.hypot(uv[:, 0], uv[:, 1])
        th = np.where(q > 0, np.arctan2(uv[:, 1], uv[:, 0]), 0.0)
        return np.stack([th, self.tube_length + self.cap * (0.5 * np.pi - q)], -1)

    def midpoints(self, chart, a, b) -> np.ndarray:
        """(θ, s) (M, 2) of the midpoints of edges with ends a, b (M, 4) = (θ, s, u, v) in a cell
        of ``chart`` (M,) (0 ring, 1 patch): the mean (θ, s) on the ring and along ψ1 (both ends
        at s1), else the image of the mean (u, v)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        out = 0.5 * (a[:, :2] + b[:, :2])
        tol = 1e-12 * max(self.s1, 1.0)
        flat = (np.asarray(chart) > 0.5) & ~((np.abs(a[:, 1] - self.s1) <= tol) & (np.abs(b[:, 1] - self.s1) <= tol))
        if np.any(flat):
            out[flat] = self.params(0.5 * (a[flat, 2:4] + b[flat, 2:4]))
        return out


def _min_angles(X: np.ndarray) -> np.ndarray:
    """Smallest interior angle (rad) of each triangle X (T, 3, 3)."""
    out = np.full(X.shape[0], np.pi)
    for i in range(3):
        a, b = X[:, (i + 1) % 3] - X[:, i], X[:, (i + 2) % 3] - X[:, i]
        cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
        out = np.minimum(out, np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def split_quads(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Triangles (2Q, 3) of the quads of a vertex-id grid G (P + 1, Q' + 1) that is mirror-symmetric
    under p -> P − p: the quads of the half p ≥ P/2 (P even) take the diagonal that gives the
    larger smallest angle on the points X (V, 3), the other half their mirror images."""
    P, Q = G.shape[0] - 1, G.shape[1] - 1
    p, q = np.meshgrid(np.arange(P // 2, P), np.arange(Q), indexing="ij")
    p, q = p.ravel(), q.ravel()
    d00, d10, d11, d01 = G[p, q], G[p + 1, q], G[p + 1, q + 1], G[p, q + 1]
    split_a = np.minimum(_min_angles(X[np.stack([d00, d10, d11], 1)]), _min_angles(X[np.stack([d00, d11, d01], 1)]))
    split_b = np.minimum(_min_angles(X[np.stack([d00, d10, d01], 1)]), _min_angles(X[np.stack([d10, d11, d01], 1)]))
    use_a = split_a >= split_b
    tris = []
    for pp, a in ((p, use_a), (P - 1 - p, ~use_a)):  # the mirror image of 00–11 is 10–01
        g = np.stack([G[pp, q], G[pp + 1, q], G[pp + 1, q + 1], G[pp, q + 1]], 1)  # (Q, 4)
        for tt in (np.where(a[:, None], [0, 1, 2], [0, 1, 3]), np.where(a[:, None], [0, 2, 3], [1, 2, 3])):
            tris.append(np.take_along_axis(g, tt, 1))
    return np.concatenate(tris)
