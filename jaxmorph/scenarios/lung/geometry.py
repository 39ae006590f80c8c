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

The meshes are built in :mod:`jaxmorph.scenarios.lung.meshes` (the O-grid patch over the pole:
:mod:`jaxmorph.scenarios.lung.cap`). Both come from one surface lattice and the parameters (θ ∈ [0, π], s, ρ): s = z on the tube
and s = ℓ + c ψ on the cap (ψ the cap latitude, the pole at ψ = π/2); ρ ∈ [0, 1] runs along
straight lines from the basal surface to the ROI boundary (side wall, then the pleural top). The
shell mesh is the P2 triangulation of the lattice; the transport mesh (tet10, mapped curved
midpoints) is that triangulation extruded over the ρ layers, so every shell node sits exactly Φ/2
inside one transport node of the epithelial boundary.

The lattice (:func:`~jaxmorph.scenarios.lung.meshes.cap_lattice`): the (θ, s) grid for the tube and the cap up to a latitude line
ψ1 (at or above the ROI's wall–top corner line, so the pleura/sides split stays a lattice line),
and above it an O-grid patch (:class:`~jaxmorph.scenarios.lung.cap.CapPatch`) in the flattened polar coordinates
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

from jaxmorph.errors import ParameterError
from jaxmorph.scenarios.lung.cap import CapPatch

__all__ = ["CASES", "LungCase", "LungGeometry", "LungResolution", "RESOLUTIONS", "ellipse_perimeter"]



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
