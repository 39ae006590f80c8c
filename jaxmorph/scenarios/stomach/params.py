"""Parameters of the stomach models: mesh resolutions, the 3D tube's and the 2D section's
assumed geometry (µm) and material (Pa), and their checks before anything is built."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

from jaxmorph.errors import ParameterError
from jaxmorph.scenarios.checks import check_material, check_positive_fields

__all__ = ["Resolution", "Resolution2D", "RESOLUTIONS", "RESOLUTIONS_2D", "Stomach3DParams", "Stomach2DParams", "CHOICES_2D",
           "validate_params3d", "validate_params2d"]


@dataclass(frozen=True)
class Resolution:
    """Mesh resolution of the half tube: cells over the half circumference, per layer through the
    thickness, along the axis; element type (tet10: quadratic, needed for bending)."""

    n_theta: int
    n_endoderm: int
    n_mesoderm: int
    n_axial: int
    cell_type: str = "tet10"

    def scaled(self, f: int) -> "Resolution":
        return Resolution(self.n_theta * f, self.n_endoderm * f, self.n_mesoderm * f, self.n_axial * f, self.cell_type)


#: named resolutions; "coarse" is the CLI default (fig4.22 in well under a minute on 2 cores).
#: level1/2/3 are the uniform refinement family of the convergence study (h, h/2, h/3);
#: medium = level2, fine = level3.
RESOLUTIONS: dict[str, Resolution] = {
    "coarse": Resolution(12, 2, 1, 10),
    "level1": Resolution(8, 2, 1, 8),
    "medium": Resolution(16, 4, 2, 16),
    "fine": Resolution(24, 6, 3, 24),
}
RESOLUTIONS["level2"] = RESOLUTIONS["medium"]
RESOLUTIONS["level3"] = RESOLUTIONS["fine"]


@dataclass(frozen=True)
class Resolution2D:
    """Angular cells around the ring and radial cells per layer; element type."""

    n_theta: int
    n_endoderm: int
    n_mesoderm: int
    n_liver: int
    cell_type: str = "tri6"


RESOLUTIONS_2D = {
    "coarse": Resolution2D(48, 2, 1, 2),
    "medium": Resolution2D(96, 4, 2, 3),
    "fine": Resolution2D(192, 8, 4, 6),
}


class _NamedResolution:
    """What both parameter sets share: a ``resolution`` field holding a name of ``_RESOLUTIONS``
    or a resolution itself, and a JSON-ready dict (the inputs recorded with every result)."""

    _RESOLUTIONS: ClassVar[dict]
    _RESOLUTION_TYPE: ClassVar[type]

    def mesh_resolution(self):
        if isinstance(self.resolution, self._RESOLUTION_TYPE):
            return self.resolution
        try:
            return self._RESOLUTIONS[self.resolution]
        except KeyError:
            raise ParameterError(f"unknown resolution {self.resolution!r}; known: {sorted(self._RESOLUTIONS)}") from None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["resolution"] = asdict(self.mesh_resolution()) | {"name": self.resolution if isinstance(self.resolution, str) else "custom"}
        d["units"] = dict(length="um", modulus="Pa")
        return d


@dataclass(frozen=True)
class Stomach3DParams(_NamedResolution):
    """Assumed geometry and material of the 3D tube (the thesis gives neither).

    Lengths in µm, moduli in Pa. Defaults: lumen radius 25 µm, endoderm 50 µm (the larger
    tissue, thesis Fig. 4.7), mesoderm 25 µm (outer radius 100 µm: the ~200 µm stomach diameter
    of section 4.2), length 400 µm; E = 100 Pa in both layers (the control of the 2D stiffness
    test), ν = 0.45 (compressible neo-Hookean); widths measured at mid-length.
    """

    _RESOLUTIONS: ClassVar[dict] = RESOLUTIONS
    _RESOLUTION_TYPE: ClassVar[type] = Resolution

    r_lumen: float = 25.0
    t_endoderm: float = 50.0
    t_mesoderm: float = 25.0
    length: float = 400.0
    E_endoderm: float = 100.0
    E_mesoderm: float = 100.0
    nu: float = 0.45
    material: str = "neo-hookean"  # or "nearly-incompressible"
    frames: str = "analytic"  # or "laplace"
    station: float = 0.5  # axial station of the width measurement, fraction of the length
    resolution: str | Resolution = "coarse"

    @property
    def radii(self) -> tuple[float, float, float]:
        """Lumen, endoderm/mesoderm interface and outer radius (µm)."""
        return (self.r_lumen, self.r_lumen + self.t_endoderm, self.r_lumen + self.t_endoderm + self.t_mesoderm)


@dataclass(frozen=True)
class Stomach2DParams(_NamedResolution):
    """Assumed geometry (µm) and material (Pa) of the 2D section, and every modelling choice the
    thesis leaves open (see :mod:`.section2d`); defaults are the reading the runner always used.

    Geometry: ``width`` × ``height`` ellipse (the thesis's "approximately 200 by 400 µm");
    ``t_endoderm`` 40 µm > ``t_mesoderm`` 20 µm (the endoderm is the larger tissue, thesis
    Fig. 4.7), the outer ``t_boundary`` of the mesoderm being the boundary layer of Fig. 4.5.

    Modelling choices (each a reading the excerpt does not fix):

    - ``plane``: ``"strain"`` (F₃₃ = 1: a thin slice of a long organ whose axial length is held —
      the default, as the stomach is a tube much longer than its section is wide) or
      ``"stress"`` (σ₃₃ = 0: a free thin sheet; the out-of-plane stretch adapts).
    - ``liver``: ``"glued"`` (the liver cap shares nodes with the mesoderm over
      ``liver_theta_deg``, modulus ``E_liver``) or ``"absent"`` (no liver cells). A liver that
      touches but slides is not modelled (it needs contact).
    - ``liver_support``: ``"free"`` (only the rigid-motion pins) or ``"clamped"`` (the liver's
      outer edge fixed: the liver anchored to the body wall); clamped needs ``liver="glued"``.
    - ``pins``: which nodes remove the rigid motions when ``liver_support="free"``:
      ``"dorsal-ventral"`` (mid-dorsal outer node u = 0, mid-ventral lumen node u_x = 0) or
      ``"right-lateral"`` (the right wall's outer node u = 0 and lumen node u_y = 0). Both are
      statically determinate, so they carry no load and the measures (rigid-invariant) agree.
    - ``growth_mode``: ``"isotropic"`` (G = λ in both in-plane directions), ``"circumferential"``
      (λ along the wall, 1 through its thickness) or ``"thickness"`` (1 along the wall, λ through
      it), in the frame of the concentric ellipses (tangent, outward normal).
    - ``out_of_plane_growth``: also λ along the organ's axis (G₃₃ = λ) instead of 1.
    - What "curve" is measured on is not a parameter of the model: every run reports both the
      section's midline curvature (turning angle) and the left wall's own convexity change
      (within ±``wall_arc_deg`` of y = 0), and the verdicts are given by each.
    """

    _RESOLUTIONS: ClassVar[dict] = RESOLUTIONS_2D
    _RESOLUTION_TYPE: ClassVar[type] = Resolution2D

    width: float = 200.0  # left-right extent (x)
    height: float = 400.0  # long-axis extent (y)
    t_endoderm: float = 40.0
    t_mesoderm: float = 20.0  # including the boundary layer
    t_boundary: float = 5.0  # outermost mesoderm sub-layer (boundary growth test)
    t_liver: float = 50.0
    liver_theta_deg: tuple[float, float] = (-150.0, -30.0)
    E_endoderm: float = 100.0
    E_mesoderm: float = 100.0
    E_liver: float = 100.0
    nu: float = 0.45
    material: str = "neo-hookean"
    out_of_plane_growth: bool = False
    liver_support: str = "free"  # "free" (statically determinate pins only) or "clamped" (liver's outer edge fixed)
    wall_arc_deg: float = 45.0  # half-angle of the lateral wall arcs whose own curvature is measured
    plane: str = "strain"  # "strain" (F33 = 1) or "stress" (sigma33 = 0)
    liver: str = "glued"  # or "absent"
    pins: str = "dorsal-ventral"  # or "right-lateral"
    growth_mode: str = "isotropic"  # or "circumferential", "thickness"
    resolution: str | Resolution2D = "coarse"


#: the allowed values of the 2D model's named choices (the first is the default)
CHOICES_2D: dict[str, tuple[str, ...]] = {
    "plane": ("strain", "stress"),
    "liver": ("glued", "absent"),
    "liver_support": ("free", "clamped"),
    "pins": ("dorsal-ventral", "right-lateral"),
    "growth_mode": ("isotropic", "circumferential", "thickness"),
}


def validate_params3d(params: Stomach3DParams) -> None:
    """Check ``params`` before anything is built (ParameterError naming the field): resolution,
    positive finite dimensions and moduli, -1 < ν < 0.5, material, frames, station."""
    res = params.mesh_resolution()
    if res.n_theta % 2:
        raise ParameterError(f"stomach3d: resolution n_theta = {res.n_theta} must be even")
    check_positive_fields("stomach3d", params, ("r_lumen", "t_endoderm", "t_mesoderm", "length", "E_endoderm",
                                                "E_mesoderm"))
    check_material("stomach3d", params.nu, params.material)
    if params.frames not in ("analytic", "laplace"):
        raise ParameterError(f"stomach3d: unknown frames {params.frames!r}; use 'analytic' or 'laplace'")
    if not 0.0 <= float(params.station) <= 1.0:
        raise ParameterError(f"stomach3d: station must lie in [0, 1] (a fraction of the length), got {params.station!r}")


def validate_params2d(params: Stomach2DParams) -> None:
    """Check ``params`` before anything is built (ParameterError naming the field): resolution,
    positive finite dimensions and moduli, layer thicknesses, -1 < ν < 0.5, material, support."""
    res = params.mesh_resolution()
    if res.n_theta % 4:
        raise ParameterError(f"stomach2d: resolution n_theta = {res.n_theta} must be a multiple of 4")
    check_positive_fields("stomach2d", params, ("width", "height", "t_endoderm", "t_mesoderm", "t_boundary",
                                                "t_liver", "E_endoderm", "E_mesoderm", "E_liver", "wall_arc_deg"))
    if not params.t_boundary < params.t_mesoderm or params.t_endoderm + params.t_mesoderm >= 0.5 * min(
            params.width, params.height):
        raise ParameterError(f"stomach2d: layer thicknesses must satisfy 0 < t_boundary < t_mesoderm and "
                             f"t_endoderm + t_mesoderm < half the width ({0.5 * min(params.width, params.height)} µm)")
    check_material("stomach2d", params.nu, params.material)
    for name, allowed in CHOICES_2D.items():
        if getattr(params, name) not in allowed:
            raise ParameterError(f"stomach2d: {name} must be one of {', '.join(map(repr, allowed))}, "
                                 f"got {getattr(params, name)!r}")
    if params.liver_support == "clamped" and params.liver == "absent":
        raise ParameterError("stomach2d: liver_support 'clamped' needs liver 'glued' (it fixes the liver's outer edge)")
