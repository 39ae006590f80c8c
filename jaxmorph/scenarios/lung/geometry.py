"""Region-of-interest (ROI) geometry around one lung-bud tip (thesis §5.2.2, §5.3.1, Fig. 5.8).

A capped epithelial tubule rises from the bottom of the ROI (z = 0) towards the pleural
(mesothelial) surface at the top (z = H). The epithelium is a shell of constant thickness Φ; its
*apical* surface (facing the lumen) is an elliptic cylinder x²/a² + y²/b² = 1 for 0 ≤ z ≤ ℓ closed
by the half ellipsoid with semi-axes (a, b, c). Mid and basal surfaces are its parallel surfaces at
distance Φ/2 and Φ along the outward normal, so the shell body is valid for every Φ (inward
offsets of a curved surface are not). ``axes_of="mid"`` makes (a, b, c) the midsurface instead
(the apical surface then lies Φ/2 inside it and folds where Φ/2 exceeds the radius of curvature,
the self-intersecting body of Fig. 5.19). The mesenchyme fills the ROI outside the basal surface.

    L   distance from the basal tip (z = ℓ + c + Φ) to the pleural surface: H = ℓ + c + Φ + L.
    ROI cross-section: a circle or an ellipse (major axis along x) whose area is ``area_ratio``
        (default 4, thesis "1:4") times the area enclosed by the basal cross-section.
    Half domain y ≥ 0 with the symmetry plane y = 0 (thesis Fig. 5.9).

The thesis does not give the tubule's dimensions. Defaults (assumed, documented): the elliptical
lumen has full axes 40 µm × 20 µm (semi-axes 20, 10) — the Fig. 5.19 cross-section, read as the
lumen's, the only reading for which Φ = 15 µm leaves a lumen — and the circular lumen has the same
area (radius √(20·10) ≈ 14.1 µm); cap height c = √(a b); straight part ℓ = 30 µm; elliptical ROI
aspect ratio 2.

Both meshes come from one surface lattice and the parameters (θ ∈ [0, π], s, ρ): s = z on the tube
and s = ℓ + c ψ on the cap (ψ the cap latitude, the pole at ψ = π/2); ρ ∈ [0, 1] runs along
straight lines from the basal surface to the ROI boundary (side wall, then the pleural top). The
shell mesh is the P2 triangulation of the lattice; the transport mesh (tet10, mapped curved
midpoints) is that triangulation extruded over the ρ layers, so every shell node sits exactly Φ/2
inside one transport node of the epithelial boundary.

The lattice (:func:`cap_lattice`): the (θ, s) grid for the tube and the cap up to a latitude line
ψ1 (at or above the ROI's wall–top corner line, so the pleura/sides split stays a lattice line),
and above it an O-grid patch (:class:`CapPatch`) in the flattened polar coordinates
(u, v) = (π/2 − ψ)(cos θ, sin θ) of the ellipsoid's scaled unit sphere: one transition layer from
the ψ1 ring to an inner curve, then a mapped half square whose three sides carry the curve's k,
n_theta − 2k, k segments, its fourth side the symmetry line y = 0 through the pole, with a grid
line on θ = π/2. No meridians converge at the pole: every vertex has valence ≤ 8 (the polar
lattice's pole n_theta + 1) and the cap's triangles no longer thin out towards the tip (smallest
angle above the wall–top corner, case 1, (12, 4, 10, 6)/medium/fine: 14.0/10.8/7.4° polar, 34.5/34.5/33.6°
O-grid; smallest tet mean ratio there 0.184/0.138/0.099 against 0.248/0.199/0.196; the coarse default
(12, 4, 14, 6): 30.2°, 0.300). Node
parameters stay (θ, s) everywhere (θ = atan2 in the scaled coordinates, 0 at the pole), so the
profiles θ = 0, π, π/2 are node lines and ``surface(params, ζ)`` places every node.
``LungResolution(cap="polar")`` gives the former lattice (the (θ, s) grid up to the pole).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.mesh import Mesh, boundary_facets, check_mesh, merge_points, to_quadratic
from jaxmorph.mesh.structured import StructuredGrid
from jaxmorph.mesh.topology import p1_signed_volumes
from jaxmorph.shell.generators import surface_from_map, surface_from_params
from jaxmorph.shell.mesh import ShellMesh

__all__ = ["CASES", "LungCase", "LungGeometry", "LungResolution", "RESOLUTIONS", "CapPatch", "CapLattice",
           "cap_lattice", "roi_mesh", "epithelium_mesh", "match_nodes", "ellipse_perimeter"]


@dataclass(frozen=True)
class LungCase:
    """One of the thesis's four cross-section combinations (§5.3.3–5.3.6)."""

    number: int
    epithelium: str  # "circular" | "elliptical"
    roi: str  # "circular" | "elliptical"
    thesis: str  # the flux patterns the thesis ([GL18]) reports

    @property
    def label(self) -> str:
        return f"case {self.number}: {self.epithelium} epithelium in {self.roi} ROI"


CASES = {
    1: LungCase(1, "circular", "circular", "single spot at large L, ring at small L (Fig. 5.10/5.11)"),
    2: LungCase(2, "circular", "elliptical", "single spot at large L, split spots at small L (Fig. 5.12/5.13)"),
    3: LungCase(3, "elliptical", "circular", "single spot at large L, split spots at small L (Fig. 5.14/5.15)"),
    4: LungCase(4, "elliptical", "elliptical", "single spot at large L, split spots at small L (Fig. 5.16/5.17)"),
}


@dataclass(frozen=True)
class LungResolution:
    """Grid cells: n_theta (even) over the half circumference, n_tube along the straight part, n_cap
    over the cap's latitude (split between the wall-facing and the pleura-facing parts; with the
    O-grid cap the rows above ψ1 give way to the patch, :meth:`LungGeometry.cap_patch`), n_rho
    across the mesenchyme (graded towards the epithelium by ``rho_grading``: ρ_i = (i/n)^grading)."""

    n_theta: int = 12
    n_tube: int = 4
    n_cap: int = 14
    n_rho: int = 6
    rho_grading: float = 1.6
    #: "ogrid" (default): an O-grid patch over the pole (:class:`CapPatch`); "polar": the (θ, s)
    #: lattice up to the pole (meridians converge there: slivers; kept for comparison)
    cap: str = "ogrid"

    def __post_init__(self):
        if self.cap not in ("ogrid", "polar"):
            raise ParameterError(f"lung resolution: cap must be 'ogrid' or 'polar', got {self.cap!r}")
        for name in ("n_theta", "n_tube", "n_cap", "n_rho"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ParameterError(f"lung resolution: {name} must be an integer >= 1, got {v!r}")
        if self.n_theta < 4 or self.n_theta % 2:
            # θ = π/2 (the yz profile, and the patch's grid line through the pole) must be a lattice line
            raise ParameterError(f"lung resolution: n_theta must be even and >= 4, got {self.n_theta}")


RESOLUTIONS = {
    # coarse: 14 cap rows (was 10) put the outline's widest nodes, just above the tube-cap
    # junction, close enough to converge the aspect-ratio change to 0.2 % of fine (case 4,
    # L 10 and 20; 1.1 % below with 10 rows); benchmarks/README.md, "the pole-free cap"
    "coarse": LungResolution(12, 4, 14, 6),
    "medium": LungResolution(16, 5, 14, 8),
    "fine": LungResolution(24, 8, 20, 11),
}


def ellipse_perimeter(a: float, b: float, n: int = 4096) -> float:
    """Perimeter of the ellipse with semi-axes a, b (periodic trapezoid rule: spectrally accurate)."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return float(np.mean(np.hypot(a * np.sin(t), b * np.cos(t))) * 2 * np.pi)


@dataclass(frozen=True)
class LungGeometry:
    """Dimensions of the ROI in µm (see the module docstring for the defaults' provenance).

    Attributes:
        case: 1–4 (:data:`CASES`).
        L: basal tip to pleural surface (thesis: 10, 20, 30 µm).
        thickness: epithelial thickness Φ (thesis: 15 or 5 µm).
        lumen_elliptical: semi-axes (a, b) of the elliptical lumen (apical surface), a along x.
        lumen_radius: radius of the circular lumen (default: the ellipse's equal-area radius).
        cap_height: the apical cap's semi-axis c along z (default √(a b)).
        tube_length: ℓ, the straight part of the tubule inside the ROI.
        area_ratio: ROI cross-section area / area inside the basal cross-section (thesis 4).
        roi_aspect: major/minor axis ratio of an elliptical ROI (major along x).
        axes_of: which surface the lumen axes describe: ``"apical"`` (default; every Φ gives a
            valid body) or ``"mid"`` (the midsurface; the apical surface, Φ/2 inside it, folds
            over itself where Φ/2 exceeds the radius of curvature — thesis Fig. 5.19, see
            :meth:`apical_fold_ratio`).
    """

    case: int = 1
    L: float = 20.0
    thickness: float = 15.0
    lumen_elliptical: tuple[float, float] = (20.0, 10.0)
    lumen_radius: float | None = None
    cap_height: float | None = None
    tube_length: float = 30.0
    area_ratio: float = 4.0
    roi_aspect: float = 2.0
    axes_of: str = "apical"
    units: str = field(default="um")

    def __post_init__(self):
        if self.case not in CASES:
            raise ParameterError(f"unknown lung case {self.case!r}; known: 1, 2, 3, 4")
        for name in ("L", "thickness", "tube_length", "area_ratio", "roi_aspect"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"lung geometry: {name} must be a finite number > 0, got {v!r}")
        if self.area_ratio <= 1.0:
            raise ParameterError(f"lung geometry: area_ratio must exceed 1 (the ROI contains the tubule), "
                                 f"got {self.area_ratio}")
        if self.axes_of not in ("apical", "mid"):
            raise ParameterError(f"lung geometry: axes_of must be 'apical' or 'mid', got {self.axes_of!r}")
        if self.roi_aspect < 1.0:
            raise ParameterError(f"lung geometry: roi_aspect is major/minor and must be >= 1, got {self.roi_aspect}")
        a, b = self.lumen_elliptical
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise ParameterError(f"lung geometry: lumen semi-axes must be > 0, got {self.lumen_elliptical}")
        for name in ("lumen_radius", "cap_height"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ParameterError(f"lung geometry: {name} must be > 0, got {v!r}")
        A, B = self.roi_axes
        ea, eb = self.basal_extent
        if A <= ea * 1.05 or B <= eb * 1.05:
            raise ParameterError(f"lung geometry: the ROI (semi-axes {A:.3g}, {B:.3g}) does not contain the "
                                 f"epithelium (basal half-widths {ea:.3g}, {eb:.3g}) with a margin; raise "
                                 f"area_ratio or lower roi_aspect")

    # -- derived dimensions -----------------------------------------------------------------
    @property
    def info(self) -> LungCase:
        return CASES[self.case]

    @property
    def lumen_axes(self) -> tuple[float, float]:
        """Semi-axes (a, b) of the apical cross-section."""
        if self.info.epithelium == "elliptical":
            return tuple(float(v) for v in self.lumen_elliptical)
        r = self.lumen_radius if self.lumen_radius is not None else math.sqrt(
            self.lumen_elliptical[0] * self.lumen_elliptical[1])
        return (float(r), float(r))

    @property
    def cap(self) -> float:
        a, b = self.lumen_axes
        return float(self.cap_height) if self.cap_height is not None else math.sqrt(a * b)

    @property
    def apical_offset(self) -> float:
        """Signed distance from the ellipse/ellipsoid the axes describe to the apical surface."""
        return 0.0 if self.axes_of == "apical" else -0.5 * self.thickness

    @property
    def basal_offset(self) -> float:
        return self.apical_offset + self.thickness

    @property
    def basal_extent(self) -> tuple[float, float]:
        """Half-widths of the basal cross-section along x and y (a + d, b + d), d the basal offset."""
        a, b = self.lumen_axes
        return a + self.basal_offset, b + self.basal_offset

    @property
    def basal_area(self) -> float:
        """Area inside the basal cross-section: Steiner's formula A + P d + π d² for the parallel
        curve at distance d of the ellipse (area A, perimeter P)."""
        a, b = self.lumen_axes
        d = self.basal_offset
        return math.pi * a * b + ellipse_perimeter(a, b) * d + math.pi * d ** 2

    def apical_fold_ratio(self) -> float:
        """(inward offset of the apical surface) × (largest principal curvature of the described
        surface). ≥ 1: the apical surface folds over itself — the shell body self-intersects before
        any growth. The largest curvature of the half ellipsoid (a, b, c) is max/min² of its
        semi-axes, at the end of its longest axis (which the cap contains)."""
        a, b = self.lumen_axes
        ax = (a, b, self.cap)
        return max(0.0, -self.apical_offset) * max(ax) / min(ax) ** 2

    @property
    def roi_axes(self) -> tuple[float, float]:
        """Semi-axes (A, B) of the ROI cross-section."""
        area = self.area_ratio * self.basal_area
        asp = self.roi_aspect if self.info.roi == "elliptical" else 1.0
        return math.sqrt(area * asp / math.pi), math.sqrt(area / (asp * math.pi))

    @property
    def tip_z(self) -> float:
        """z of the basal tip."""
        return self.tube_length + self.cap + self.basal_offset

    @property
    def height(self) -> float:
        """H: z of the pleural surface."""
        return self.tip_z + self.L

    @property
    def s_max(self) -> float:
        return self.tube_length + self.cap * math.pi / 2

    def psi_corner(self) -> float:
        """Cap latitude whose ray meets the ROI's wall–top corner: the cap's share of the boundary
        contour split by the mean lengths of wall (H − ℓ) and top (mean ROI half-width)."""
        wall = self.height - self.tube_length
        top = 0.5 * sum(self.roi_axes)
        return 0.5 * math.pi * wall / (wall + top)

    def replace(self, **kw) -> "LungGeometry":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(lumen_axes=list(self.lumen_axes), cap=self.cap, roi_axes=list(self.roi_axes), height=self.height,
                 tip_z=self.tip_z, basal_area=self.basal_area, label=self.info.label,
                 apical_fold_ratio=self.apical_fold_ratio())
        return d

    # -- the maps (θ, s) -> surfaces, (θ, s, ρ) -> mesenchyme -----------------------------------
    def _anchor_and_normal(self, th, s):
        a, b = self.lumen_axes
        c, ell = self.cap, self.tube_length
        psi = np.clip((s - ell) / c, 0.0, np.pi / 2)
        cp, sp = np.cos(psi), np.sin(psi)
        # the pole is θ-independent; snap round-off so coincident points merge exactly
        cp = np.where(np.isclose(psi, np.pi / 2, rtol=0, atol=1e-13), 0.0, cp)
        X = np.stack([a * cp * np.cos(th), b * cp * np.sin(th), np.minimum(s, ell) + c * sp], -1)
        n = np.stack([cp * np.cos(th) / a, cp * np.sin(th) / b, sp / c], -1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return X, n

    def surface(self, params: np.ndarray, zeta: float) -> np.ndarray:
        """Points (M, 3) of the epithelial surface ζ ∈ [−1, 1] (−1 apical, 0 mid, +1 basal)."""
        X, n = self._anchor_and_normal(params[:, 0], params[:, 1])
        return X + (self.apical_offset + 0.5 * (zeta + 1.0) * self.thickness) * n

    def normal(self, params: np.ndarray) -> np.ndarray:
        return self._anchor_and_normal(params[:, 0], params[:, 1])[1]

    def outer(self, params: np.ndarray) -> np.ndarray:
        """The ROI boundary point (M, 3) matched with the basal point of the same (θ, s)."""
        th, s = params[:, 0], params[:, 1]
        A, B = self.roi_axes
        ell, c, H = self.tube_length, self.cap, self.height
        psi = np.clip((s - ell) / c, 0.0, np.pi / 2)
        pc = self.psi_corner()
        z_wall = np.where(s <= ell, s, ell + (H - ell) * np.minimum(psi / pc, 1.0))
        r = np.where(psi <= pc, 1.0, (np.pi / 2 - psi) / (np.pi / 2 - pc))
        r = np.where(np.isclose(psi, np.pi / 2, rtol=0, atol=1e-13), 0.0, r)
        z = np.where(psi <= pc, z_wall, H)
        return np.stack([r * A * np.cos(th), r * B * np.sin(th), z], -1)

    def mesenchyme_map(self, ref: np.ndarray) -> np.ndarray:
        """(θ, s, ρ) (M, 3) -> points (M, 3): straight lines from the basal surface (ρ = 0) to the
        ROI boundary (ρ = 1)."""
        B = self.surface(ref[:, :2], 1.0)
        O = self.outer(ref[:, :2])
        return B + ref[:, 2:3] * (O - B)

    def grid(self, res: LungResolution) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Vertex coordinates (θ, s, ρ) of the parameter grid and the index of the corner s-line."""
        th = np.linspace(0.0, np.pi, res.n_theta + 1)
        ell, c = self.tube_length, self.cap
        pc = self.psi_corner()
        n_side = max(1, int(round(res.n_cap * pc / (np.pi / 2))))
        n_top = max(1, res.n_cap - n_side)
        s_tube = np.linspace(0.0, ell, res.n_tube + 1)
        s_side = ell + c * np.linspace(0.0, pc, n_side + 1)
        s_top = ell + c * np.linspace(pc, np.pi / 2, n_top + 1)
        s = np.concatenate([s_tube, s_side[1:], s_top[1:]])
        rho = np.linspace(0.0, 1.0, res.n_rho + 1) ** res.rho_grading
        return th, s, rho, res.n_tube + n_side

    def cap_patch(self, res: LungResolution | str = "coarse") -> "CapPatch | None":
        """The O-grid patch that replaces the polar rows above ψ1 (None for ``res.cap == "polar"``).

        k = ⌊(n_theta + 1)/4⌋ ring segments on each short side (n_theta − 2k, even, on the long
        one: the patch has a grid line on θ = π/2); ψ1 the lattice line at or above the wall–top
        corner whose patch cells come nearest in area to squares of the ring's row height Δψ
        just below ψ1 (on the scaled unit sphere: (π q1²/2)/(n_theta + (n_theta − 2k) k) against
        Δψ²). Not the ring cells' own area, (π/n_theta) sin q1 Δψ: the θ widths shrink towards
        the pole, and that choice made the patch coarser than the rows it replaces (coarse, case 1:
        ψ1 45° instead of 54°; at L 10 the flux's azimuthal noise around the axis 1.3 % instead of
        0.45 %, at L 30 q_tip 0.6 % instead of 0.3 % above fine).
        """
        res = RESOLUTIONS[res] if isinstance(res, str) else res
        if res.cap == "polar":
            return None
        _, s, _, i_corner = self.grid(res)
        n = res.n_theta
        k = max(1, (n + 1) // 4)
        psi = (s - self.tube_length) / self.cap
        best = None
        for j1 in range(i_corner, len(s) - 1):  # at least one polar row replaced; ψ1 ≥ ψ_corner
            q1 = 0.5 * np.pi - psi[j1]
            a_patch = 0.5 * np.pi * q1 ** 2 / (n + (n - 2 * k) * k)
            a_ring = (psi[j1] - psi[j1 - 1]) ** 2
            score = abs(math.log(a_patch / a_ring))
            if best is None or score < best[0]:
                best = (score, j1)
        j1 = best[1]
        return CapPatch(j1=j1, s1=float(s[j1]), k=k, n_theta=n, tube_length=self.tube_length, cap=self.cap)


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


def _split_quads(G: np.ndarray, X: np.ndarray) -> np.ndarray:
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


@dataclass(frozen=True)
class CapLattice:
    """The vertex triangulation shared by the shell and the mesenchyme (O-grid cap).

    Attributes:
        params: (V, 2) (θ, s) of every vertex (θ rad, s µm); the pole has θ = 0.
        uv: (V, 2) flattened coordinates (u, v) (rad) of the patch's vertices (NaN off it).
        tris: (T, 3) vertex indices of the triangles; ring triangles first.
        chart: (T,) 0 for the (θ, s) ring, 1 for the patch.
        patch: the :class:`CapPatch`.
    """

    params: np.ndarray
    uv: np.ndarray
    tris: np.ndarray
    chart: np.ndarray
    patch: CapPatch

    def vertex_ref(self) -> np.ndarray:
        """(V, 4) (θ, s, u, v) of every vertex, the ends' data of :meth:`CapPatch.midpoints`."""
        return np.concatenate([self.params, self.uv], 1)

    def tri6_params(self) -> np.ndarray:
        """(6T, 2) (θ, s) of the six P2 nodes of every triangle (VTK order), each edge midpoint
        from its triangle's chart."""
        R = self.vertex_ref()[self.tris]  # (T, 3, 4)
        mids = [self.patch.midpoints(self.chart, R[:, i], R[:, j]) for i, j in ((0, 1), (1, 2), (2, 0))]
        return np.concatenate([R[..., :2], np.stack(mids, 1)], axis=1).reshape(-1, 2)


def cap_lattice(geom: LungGeometry, res: LungResolution | str = "coarse") -> CapLattice:
    """The O-grid lattice: the (θ, s) lattice (checkerboard diagonals) up to ψ1, then the
    :class:`CapPatch` (each quad split along the diagonal that gives the larger smallest angle
    on the midsurface; the half x < 0 mirrors the half x > 0, so that the lattice is symmetric
    under x → −x)."""
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    patch = geom.cap_patch(res)
    if patch is None:
        raise ParameterError("cap_lattice: the resolution asks for the polar cap (cap='polar')")
    th, s, _, _ = geom.grid(res)
    n, j1, k, N = res.n_theta, patch.j1, patch.k, patch.n_long
    # ring: vertices (i, j), i over θ, j over s up to ψ1
    I, J = np.meshgrid(np.arange(n + 1), np.arange(j1 + 1), indexing="ij")
    ring_id = lambda i, j: j * (n + 1) + i  # noqa: E731
    nv_ring = (n + 1) * (j1 + 1)
    ci, cj = np.meshgrid(np.arange(n), np.arange(j1), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    flip = (ci + cj) % 2 == 1
    c00, c10, c11, c01 = (ring_id(ci + a, cj + b) for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)))
    ring_tris = np.concatenate([np.stack([c00, c10, np.where(flip, c01, c11)], 1),
                                np.stack([np.where(flip, c10, c00), c11, c01], 1)])
    # the patch: the inner curve's n + 1 vertices, then the inner block's own
    inner_id = nv_ring + np.arange(n + 1)
    G = -np.ones((N + 1, k + 1), np.int64)
    G[:, k] = inner_id[n - k - np.arange(N + 1)]
    G[N, :] = inner_id[np.arange(k + 1)]
    G[0, :] = inner_id[n - np.arange(k + 1)]
    own = G < 0
    G[own] = nv_ring + n + 1 + np.arange(int(own.sum()))
    guv = patch.grid_uv()
    iuv = patch.inner_uv(np.arange(n + 1))
    params = np.concatenate([np.stack([th[I.ravel(order="F")], s[J.ravel(order="F")]], -1),
                             patch.params(iuv), patch.params(guv[own])])
    uv = np.full(params.shape, np.nan)
    uv[ring_id(np.arange(n + 1), j1)] = patch.ring_uv(np.arange(n + 1))
    uv[inner_id] = iuv
    uv[G[own]] = guv[own]
    X = geom.surface(params, 0.0)
    # the transition layer: quads (ring_i, ring_i+1, inner_i+1, inner_i), a grid mirror-symmetric in i
    Gt = np.stack([ring_id(np.arange(n + 1), j1), inner_id], 1)[::-1]  # p = n − i: u increasing, like G
    ptris = np.concatenate([_split_quads(Gt, X), _split_quads(G, X)])
    tris = np.concatenate([ring_tris, ptris])
    chart = np.concatenate([np.zeros(len(ring_tris), np.int64), np.ones(len(ptris), np.int64)])
    return CapLattice(params, uv, tris, chart, patch)


#: prism (v0 < v1 < v2 at the bottom, primes on top) -> 3 tets, for the diagonals v0–v1', v0–v2',
#: v1–v2' that the lower-index rule puts on the side faces (positions: 0–2 bottom, 3–5 top)
_PRISM_TETS = np.array([[0, 1, 2, 5], [0, 1, 5, 4], [0, 3, 4, 5]])


def roi_mesh(geom: LungGeometry, res: LungResolution | str = "coarse", quadratic: bool = True) -> Mesh:
    """The mesenchyme of the half-domain ROI as a tet10 (or tet4) mesh, in µm.

    O-grid cap (default): the shell's vertex triangulation (:func:`cap_lattice`) extruded along
    the lines of :meth:`LungGeometry.mesenchyme_map` over the ρ layers; each prism is cut into 3
    tets by the diagonals that run from the lower-index bottom vertex of each side face (one
    rule for both cells of a face, so the tets are conforming). Midpoints are the images of the
    parameter midpoints in each cell's chart ((θ, s, ρ) on the ring; over the patch (u, v, ρ),
    with the ring's arcs along ψ1: :meth:`CapPatch.midpoints`), so both sides of the ψ1 surface
    agree. ``res.cap == "polar"``: the structured (θ, s, ρ) grid.

    Facet sets: ``epithelium`` (the basal surface, c = 0), ``pleura`` (the top, n·D∇c = k),
    ``sides`` (the ROI wall), ``bottom`` (z = 0), ``symmetry`` (y = 0); region ``mesenchyme``.
    ``mesh.params`` is not stored; :func:`match_nodes` pairs shell and transport nodes by position.
    """
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    if res.cap == "polar":
        return _roi_mesh_polar(geom, res, quadratic)
    lat = cap_lattice(geom, res)
    _, _, rho, _ = geom.grid(res)
    nl, V = len(rho) - 1, lat.params.shape[0]
    bot = np.sort(lat.tris, axis=1)  # (T, 3) v0 < v1 < v2
    T, layer = len(bot), np.arange(nl)
    # prism nodes (T, L, 6): bottom then top, global index layer * V + vertex
    pn = np.concatenate([bot[:, None, :] + (layer * V)[None, :, None],
                         bot[:, None, :] + ((layer + 1) * V)[None, :, None]], axis=2)
    cells = pn[:, :, _PRISM_TETS].reshape(-1, 4)
    # per-cell reference (chart, θ, s, u, v, ρ) of the 4 vertices, for the midpoints' charts
    vref = lat.vertex_ref()[bot]  # (T, 3, 4)
    pref = np.concatenate([np.broadcast_to(lat.chart[:, None, None, None], (T, nl, 6, 1)).astype(float),
                           np.broadcast_to(np.concatenate([vref, vref], 1)[:, None], (T, nl, 6, 4)),
                           np.concatenate([np.broadcast_to(rho[:-1][None, :, None], (T, nl, 3)),
                                           np.broadcast_to(rho[1:][None, :, None], (T, nl, 3))], 2)[..., None]], -1)
    cell_ref = pref[:, :, _PRISM_TETS].reshape(-1, 4, 6)
    vparams = np.tile(lat.params, (nl + 1, 1))
    vrho = np.repeat(rho, V)
    X = geom.mesenchyme_map(np.column_stack([vparams, vrho]))
    neg = p1_signed_volumes(X, cells) < 0
    cells[neg] = cells[neg][:, [0, 2, 1, 3]]
    cell_ref[neg] = cell_ref[neg][:, [0, 2, 1, 3]]
    # boundary facets (outward), sorted into the sets by their vertices' layer and parameters
    fac, _, _ = boundary_facets(cells, "tet4")
    lay, vv = fac // V, fac % V
    P = lat.params[vv]  # (F, 3, 2)
    tol = 1e-9 * geom.s_max
    _, s, _, i_corner = geom.grid(res)
    ep = np.all(lay == 0, 1)
    out = np.all(lay == nl, 1)
    top = out & np.all(P[..., 1] >= s[i_corner] - tol, 1)
    bottom = ~ep & ~out & np.all(np.abs(P[..., 1]) <= tol, 1)
    on_y0 = (np.abs(P[..., 0]) <= 1e-12) | (np.abs(P[..., 0] - np.pi) <= 1e-12)
    sym = ~ep & ~out & ~bottom & np.all(on_y0, 1)
    if not np.all(ep | out | bottom | sym):
        bad = int(np.nonzero(~(ep | out | bottom | sym))[0][0])
        raise MeshError(f"roi_mesh: boundary facet {fac[bad].tolist()} belongs to no boundary part")
    facets = {"epithelium": fac[ep], "bottom": fac[bottom], "symmetry": fac[sym], "pleura": fac[top],
              "sides": fac[out & ~top]}
    mesh = Mesh(X, cells, "tet4", {"mesenchyme": np.arange(cells.shape[0])}, facets, units=geom.units)
    if quadratic:
        def midpoint(ra, rb):  # -> (θ, s, ρ) of the edge midpoints
            return np.column_stack([lat.patch.midpoints(ra[:, 0], ra[:, 1:5], rb[:, 1:5]), 0.5 * (ra[:, 5] + rb[:, 5])])

        mesh = to_quadratic(mesh, geom.mesenchyme_map, cell_reference=cell_ref, midpoint_rule=midpoint)
    check_mesh(mesh)
    return mesh


def _pole_rule(s_max: float):
    """Midpoint of an edge ending at the pole (polar cap): along the other vertex's meridian (θ of
    that vertex), so that one geometric edge gets one midpoint whichever cell it comes from."""

    def rule(ra, rb):
        ra, rb = ra.copy(), rb.copy()
        pa = np.isclose(ra[:, 1], s_max, rtol=0, atol=1e-12 * max(s_max, 1.0))
        pb = np.isclose(rb[:, 1], s_max, rtol=0, atol=1e-12 * max(s_max, 1.0))
        ra[pa, 0] = rb[pa, 0]
        rb[pb, 0] = ra[pb, 0]
        return 0.5 * (ra + rb)

    return rule


def _roi_mesh_polar(geom: LungGeometry, res: LungResolution, quadratic: bool = True) -> Mesh:
    """:func:`roi_mesh` on the structured (θ, s, ρ) grid up to the pole (the polar cap)."""
    th, s, rho, i_corner = geom.grid(res)
    grid = StructuredGrid([th, s, rho])
    nt, nr = len(th) - 1, len(rho) - 1
    preds = {"epithelium": [(2, 0)], "outer": [(2, nr)], "bottom": [(1, 0)], "symmetry": [(0, 0), (0, nt)]}
    lin = grid.build("tet4", preds)
    ref = np.asarray(lin.points)  # reference (θ, s, ρ) of every vertex
    X = geom.mesenchyme_map(ref)
    scale = float(np.max(np.ptp(X, axis=0)))
    inv, first = merge_points(X, 1e-9 * scale)  # the pole line collapses over θ
    cells = inv[np.asarray(lin.cells)]
    ok = np.array([len(set(c)) == 4 for c in cells.tolist()])
    cells = cells[ok]
    facets = {}
    for name, f in lin.facets.items():
        f = inv[np.asarray(f)]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
        facets[name] = f
    ref_u = ref[first]
    # split the outer boundary into the side wall and the pleural top at the corner s-line
    s_corner = s[i_corner]
    outer = facets.pop("outer")
    top = np.all(ref_u[outer][:, :, 1] >= s_corner - 1e-9 * geom.s_max, axis=1)
    facets["pleura"], facets["sides"] = outer[top], outer[~top]
    mesh = Mesh(X[first], cells, "tet4", {"mesenchyme": np.arange(cells.shape[0])}, facets, units=geom.units)
    if quadratic:
        mesh = to_quadratic(mesh, geom.mesenchyme_map, ref_u, midpoint_rule=_pole_rule(geom.s_max))
    check_mesh(mesh)
    return mesh


def epithelium_mesh(geom: LungGeometry, res: LungResolution | str = "coarse") -> ShellMesh:
    """The epithelial midsurface (P2 triangles on the lattice of :func:`roi_mesh`: the (θ, s)
    lattice and, by default, the O-grid patch over the pole, :func:`cap_lattice`), thickness Φ,
    normals apical → basal (lumen → mesenchyme). ``params`` (N, 2) are (θ, s) for every node
    (the pole has θ = 0).

    Node sets: ``symmetry0`` (θ = 0: y = 0, x ≥ 0, the pole included), ``symmetry1`` (θ = π),
    ``base`` (z = 0), ``pole`` (the tip).
    """
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    if res.cap == "polar":
        return _epithelium_mesh_polar(geom, res)
    lat = cap_lattice(geom, res)
    tol = 1e-9 * max(np.pi, geom.s_max)
    sets = {"symmetry0": lambda P: np.abs(P[:, 0]) <= tol, "symmetry1": lambda P: np.abs(P[:, 0] - np.pi) <= tol,
            "base": lambda P: np.abs(P[:, 1]) <= tol, "pole": lambda P: np.abs(P[:, 1] - geom.s_max) <= tol}
    return surface_from_params(lat.tri6_params(), lambda p: geom.surface(p, 0.0), geom.normal, geom.thickness,
                               sets, units=geom.units)


def _epithelium_mesh_polar(geom: LungGeometry, res: LungResolution) -> ShellMesh:
    """:func:`epithelium_mesh` on the (θ, s) lattice up to the pole (the polar cap)."""
    th, s, _, _ = geom.grid(res)
    return surface_from_map(th, s, lambda p: geom.surface(p, 0.0), geom.normal, geom.thickness,
                            diagonal="alternate", pole="s2max",
                            side_names=("symmetry0", "symmetry1", "base", "pole"), units=geom.units)


def match_nodes(shell: ShellMesh, roi: Mesh, geom: LungGeometry) -> np.ndarray:
    """For every shell node, the index of the transport node on the ``epithelium`` facets at the
    same basal point (shell node + Φ/2 n). Raises MeshError if any node has no partner."""
    from scipy.spatial import cKDTree

    ep = np.unique(np.asarray(roi.facets["epithelium"]))
    basal = np.asarray(shell.points) + 0.5 * np.asarray(shell.thickness)[:, None] * np.asarray(shell.normals)
    d, j = cKDTree(np.asarray(roi.points)[ep]).query(basal)
    tol = 1e-7 * geom.height
    if np.any(d > tol):
        k = int(np.argmax(d))
        raise MeshError(f"shell node {k} has no transport node on the epithelial boundary (distance {d[k]:.3e})")
    if ep.size != shell.n_points:
        raise MeshError(f"the epithelial boundary has {ep.size} nodes, the shell {shell.n_points}: the meshes "
                        f"do not share a lattice")
    return ep[j]
