"""Thesis section 4.2: the cross-section of the stomach (plane strain by default) and its four studies.

Geometry (µm; the thesis gives only "approximately 400 µm by 200 µm" and the five regions, so
the rest are documented defaults in
:class:`~jaxmorph.scenarios.stomach.params.Stomach2DParams`): an elliptical ring 200 µm across
(x, left-right) and 400 µm long (y, its long axis, dorsal-ventral), around a slit-like lumen. From
the lumen out: the endoderm (inner, 40 µm, the larger tissue, thesis Fig. 4.7), the mesoderm
(outer, 20 µm, whose outermost 5 µm sub-layer is the "boundary" of the boundary-growth test) and
the liver (50 µm thick cap over the ventral end, θ ∈ [−150°, −30°], glued to the mesoderm). Each
stomach layer is split into a LEFT half (x < 0) and a RIGHT half (x > 0). The ring is a polar grid
r ∈ [r_lumen, r_out], θ ∈ [0, 2π) mapped to the ellipse by ``x = (a − d) cos θ,
y = (b − d) sin θ`` with d the depth below the stomach's outer surface (concentric ellipses whose
layers have the given thickness at the lateral and dorsal/ventral extremes).

Growth: isotropic in the section plane, ``G = diag(λ, λ, 1)`` (plane strain; the out-of-plane
stretch is 1 by default, ``out_of_plane_growth=True`` uses λ there too), on the left regions a
study names (every such choice is a field of ``Stomach2DParams``; the ``readings`` study of
:mod:`.readings` varies them one at a time); everything else G = I. Boundary conditions: none
but the three statically determinate pins that remove the rigid motions (the mid-dorsal outer
node: u_x = u_y = 0; the mid-ventral lumen node: u_x = 0); they carry no load, so the section
deforms freely. Material:
compressible neo-Hookean, ν = 0.45, E per region (endoderm/mesoderm 100 Pa, liver 100 Pa).

Measures: the signed curvature of the section's midline (midpoints of mirror-image points of the
left and right outer surface, from ventral to dorsal; positive = the left wall convex, the
anticipated direction), its turning angle, the left/right endoderm and mesoderm widths at y = 0,
area change and the largest first principal stress.

Studies (thesis Figs. 4.3-4.6): ``stiffness`` (E inside/outside 1000/100, 100/100, 100/1000 Pa,
left mesoderm grown), ``location`` (left endoderm only, both, mesoderm only), ``domain`` (the
whole left mesoderm versus only its outer boundary layer) and ``lambda`` (left mesoderm
λ = 1, 1.25, 1.5). The growing studies use λ = 1.25 (assumed) unless they vary it.
"""


from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxmorph.constraints import fix
from jaxmorph.errors import ParameterError
from jaxmorph.model import RegionalSolid, regional_setup
from jaxmorph.scenarios.stomach.geometry import section_mesh
from jaxmorph.scenarios.stomach.hypotheses import BEND_TOL_DEG
from jaxmorph.scenarios.stomach.metrics import section_metrics
from jaxmorph.scenarios.stomach.model import material_law
from jaxmorph.scenarios.stomach.params import Stomach2DParams
from jaxmorph.solid import solid_problem

__all__ = ["Case2D", "LAMBDA", "STUDIES", "WALL_CURVATURE_TOL", "compare_with_thesis", "growth_stretches",
           "resolve_study",
           "Stomach2D", "Stomach2DModel"]


@dataclass(frozen=True)
class Case2D:
    """One 2D run: grown regions with their (isotropic, in-plane) λ, the moduli, and what the
    thesis's caption says about it (``thesis``: "anticipated", "opposite", "not-anticipated",
    "largest" (anticipated and the most curved of its study) or None when it says nothing)."""

    name: str
    grow: tuple[tuple[str, float], ...]
    E_endoderm: float = 100.0
    E_mesoderm: float = 100.0
    label: str = ""
    thesis: str | None = None


LAMBDA = 1.25
STUDIES: dict[str, tuple[str, list[Case2D]]] = {
    "stiffness": ("Fig. 4.3: stiffness, left mesoderm grown (λ = 1.25)", [
        Case2D("A_E1000in_100out", (("mesoderm_left", LAMBDA),), 1000.0, 100.0, "(A) E = 1000 Pa inside, 100 outside"),
        Case2D("B_E100_100", (("mesoderm_left", LAMBDA),), 100.0, 100.0, "(B) E = 100 Pa both"),
        Case2D("C_E100in_1000out", (("mesoderm_left", LAMBDA),), 100.0, 1000.0, "(C) E = 100 Pa inside, 1000 outside"),
    ]),
    "location": ("Fig. 4.4: growth location on the left side (λ = 1.25)", [
        Case2D("A_endoderm", (("endoderm_left", LAMBDA),), label="(A) left endoderm grown", thesis="opposite"),
        Case2D("B_both", (("endoderm_left", LAMBDA), ("mesoderm_left", LAMBDA)), label="(B) left endoderm and mesoderm",
               thesis="anticipated"),
        Case2D("C_mesoderm", (("mesoderm_left", LAMBDA),), label="(C) left mesoderm grown", thesis="largest"),
    ]),
    "domain": ("Fig. 4.5: domain versus boundary growth (λ = 1.25)", [
        Case2D("A_domain", (("mesoderm_left", LAMBDA),), label="(A) left mesoderm (domain)", thesis="anticipated"),
        Case2D("B_boundary", (("boundary_left", LAMBDA),), label="(B) left boundary layer only",
               thesis="not-anticipated"),
    ]),
    "lambda": ("Fig. 4.6: isotropic stretch ratio of the left mesoderm", [
        Case2D("lambda_1", (("mesoderm_left", 1.0),), label="(A) λ = 1"),
        Case2D("lambda_1.25", (("mesoderm_left", 1.25),), label="(B) λ = 1.25"),
        Case2D("lambda_1.5", (("mesoderm_left", 1.5),), label="(C) λ = 1.5"),
    ]),
}
#: a change of the left wall's curvature below this fraction of its reference value, or a section
#: turning angle below BEND_TOL_DEG, counts as "no change" when comparing with the thesis
WALL_CURVATURE_TOL = 0.02


def _direction(value: float, tol: float) -> str:
    return "anticipated" if value > tol else "opposite" if value < -tol else "none"


def compare_with_thesis(records: list[dict]) -> list[dict]:
    """Add, per case, the direction of the two curvature measures and whether each matches the
    thesis's caption: the section's bending (midline turning angle) and the left wall's own
    convexity change (κ_left / κ_left,0 − 1); "largest" also needs the case to be the most
    curved of its study by that measure. Returns the records (modified in place)."""
    by_study: dict[str, list[dict]] = {}
    for r in records:
        by_study.setdefault(r.get("study", ""), []).append(r)
    for rs in by_study.values():
        for r in rs:
            r["section_bending"] = _direction(r["turning_angle_deg"], BEND_TOL_DEG)
            r["left_wall_bending"] = _direction(r["left_wall_curvature_change"], WALL_CURVATURE_TOL)
            th = r.get("thesis")
            for key, val in (("section", "turning_angle_deg"), ("left_wall", "left_wall_curvature_change")):
                d = r[f"{key}_bending"]
                if th is None:
                    ok = None
                elif th == "not-anticipated":
                    ok = d != "anticipated"
                elif th == "largest":
                    ok = d == "anticipated" and r[val] >= max(q[val] for q in rs)
                else:
                    ok = d == th
                r[f"agrees_{key}"] = ok
    return records


def growth_stretches(params: Stomach2DParams, lam: float) -> tuple[float, float, float]:
    """The stretch ratios (along frame axes 1, 2, 3) of a region grown by ``lam`` under the
    reading ``params``: in-plane by ``growth_mode`` (isotropic: global axes; otherwise the wall's
    tangent, normal), out of plane λ if ``out_of_plane_growth`` else 1."""
    in_plane = {"isotropic": (lam, lam), "circumferential": (lam, 1.0), "thickness": (1.0, lam)}
    return in_plane[params.growth_mode] + (lam if params.out_of_plane_growth else 1.0,)


def resolve_study(name: str) -> list[Case2D]:
    """The cases of a study (ParameterError naming the known ones for another name)."""
    if name not in STUDIES:
        raise ParameterError(f"unknown stomach2d study {name!r}; known: {', '.join(STUDIES)}, all")
    return STUDIES[name][1]


class Stomach2D(RegionalSolid):
    """The section as a Model (built by :class:`Stomach2DModel`, ``.forward``): parameters
    ``left:*`` and ``right:*`` stretches (the stomach halves; the liver never grows), ``endoderm:E``,
    ``mesoderm:E``, ``liver:E``, ``all:nu``; every region (``mesoderm_left``, ``boundary_left``,
    ...) may override its group. Frame: the global axes for isotropic growth (``lR`` along x,
    ``lh`` along y), else the wall's (``lR`` through the wall, ``lh`` along it); ``lz`` out of plane.

    Measures: ``curvature`` (1/µm) and ``turning_angle`` (rad) of the section's midline,
    ``left_wall_curvature_change``, ``endoderm_ratio``, ``mesoderm_ratio`` (left/right widths),
    ``area_ratio``."""

    @property
    def default_group(self) -> str:
        return "left"

    def measures(self, theta, u) -> dict:
        m = self.setup.metrics
        x = self.deformed(theta, u)
        wall = m.wall_curvatures(x)
        out = dict(curvature=m.curvature(x), turning_angle=m.turning_angle(x),
                   left_wall_curvature_change=wall["left"] / self.setup.reference_left_curvature - 1.0,
                   area_ratio=m.volume_ratio(x))
        out.update({f"{k}_ratio": v for k, v in m.width_ratios(x).items()})
        return out


class Stomach2DModel:
    """Mesh, pins and metrics of the section, built once, and its Model (``forward``,
    :class:`Stomach2D`); ``problem(case)`` is the Model's problem at the case's parameters
    (:meth:`case_theta`; same pattern and shapes, so every case reuses the compiled solver)."""

    def __init__(self, params: Stomach2DParams = Stomach2DParams()):
        self.params = params
        self.mesh, self.marks = section_mesh(params)
        if params.liver_support == "free" and params.pins == "right-lateral":
            self.bcs = [fix(np.array([self.marks["pin_right_outer"]]), (0, 1)),
                        fix(np.array([self.marks["pin_right_lumen"]]), 1)]
        elif params.liver_support == "free":
            self.bcs = [fix(np.array([self.marks["pin_dorsal"]]), (0, 1)),
                        fix(np.array([self.marks["pin_ventral"]]), 0)]
        elif params.liver_support == "clamped":
            self.bcs = [fix("liver_outer")]
        else:
            raise ParameterError(f"liver_support must be 'free' or 'clamped', got {params.liver_support!r}")
        self.metrics = section_metrics(self.mesh, self.marks["midline_pairs"], self.marks["walls"],
                                       [("endoderm", "endoderm_left", "endoderm_right"),
                                        ("mesoderm", "mesoderm_left", "mesoderm_right")], lateral=0, axial=1,
                                       arcs=self.marks["arcs"])
        self.reference = self.metrics.evaluate(self.mesh.points)
        #: figures are drawn rigidly fitted on the right (never grown) stomach half
        self.align_nodes = np.unique(self.mesh.cells[np.concatenate([self.mesh.region("endoderm_right"),
                                                                     self.mesh.region("mesoderm_right")])])
        # wall frames only where growth is anisotropic: isotropic in-plane growth is the same in
        # any frame, and the global axes keep the default reading's numbers bit for bit. The wall
        # frame's columns are (tangent, normal, z); the Model's are (e_R, e_h, e_z) = (normal,
        # tangent, z)
        self.wall_frame = params.growth_mode != "isotropic"
        frames = np.asarray(self.marks["wall_frames"])[..., [1, 0, 2]] if self.wall_frame else None
        self.base = solid_problem(self.mesh, self._material(100.0, 100.0), self.bcs, frames=frames,
                                  plane=params.plane)
        self.n_quad = self.base.wdet.shape[1]
        law = params.material
        liver = ("liver",) if self.mesh.region("liver").size else ()
        setup = regional_setup(self.mesh, self.base, lambda E, nu: material_law(E, nu, law),
                               {"left": ("endoderm_left", "mesoderm_left"), "right": ("endoderm_right", "mesoderm_right"),
                                "endoderm": ("endoderm_left", "endoderm_right"),
                                "mesoderm": ("mesoderm_left", "mesoderm_right"), "all": tuple(self.mesh.regions)},
                               {"lR": ("left", "right"), "lh": ("left", "right"), "lz": ("left", "right"),
                                "E": ("endoderm", "mesoderm") + liver, "nu": ("all",)},
                               metrics=self.metrics, reference_left_curvature=float(self.reference["wall_curvatures"]["left"]))
        values = {f"{g}:{q}": np.float64(1.0) for g in ("left", "right") for q in ("lR", "lh", "lz")}
        values |= {"endoderm:E": np.float64(params.E_endoderm), "mesoderm:E": np.float64(params.E_mesoderm),
                   "all:nu": np.float64(params.nu)} | ({"liver:E": np.float64(params.E_liver)} if liver else {})
        self.forward = Stomach2D(values=values, setup=setup)

    def _material(self, E_in, E_out):
        p = self.params
        E = np.full(self.mesh.n_cells, float(E_in))
        E[self.mesh.region("mesoderm")] = float(E_out)
        E[self.mesh.region("liver")] = float(p.E_liver)
        return material_law(E, p.nu, p.material)

    def case_theta(self, case: Case2D) -> dict:
        """The Model's parameters of ``case``: its regions' stretches (:func:`growth_stretches`, in
        the Model's frame order) and the layers' moduli."""
        th = {"endoderm:E": case.E_endoderm, "mesoderm:E": case.E_mesoderm}
        for reg, lam in case.grow:
            a1, a2, a3 = growth_stretches(self.params, lam)
            lR, lh = (a2, a1) if self.wall_frame else (a1, a2)
            th.update({f"{reg}:lR": lR, f"{reg}:lh": lh, f"{reg}:lz": a3})
        return th

    def problem(self, case: Case2D):
        return self.forward.problem(self.case_theta(case))
