"""Thesis section 4.2: the plane-strain cross-section of the stomach and its four studies.

Geometry (µm; the thesis gives only "approximately 400 µm by 200 µm" and the five regions, so
the rest are documented defaults in :class:`Stomach2DParams`): an elliptical ring 200 µm across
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
study names; everything else G = I. Boundary conditions: none but the three statically
determinate pins that remove the rigid motions (the mid-dorsal outer node: u_x = u_y = 0; the
mid-ventral lumen node: u_x = 0); they carry no load, so the section deforms freely. Material:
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

import csv
import io
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from jaxmorph.constraints import fix
from jaxmorph.errors import ConvergenceError, ParameterError
from jaxmorph.growth import stretches_by_region
from jaxmorph.materials import NearlyIncompressibleNeoHookean, NeoHookean
from jaxmorph.mesh import Mesh, annulus
from jaxmorph.mesh.topology import boundary_facets
from jaxmorph.metrics.stomach import section_metrics
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, solve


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


@dataclass(frozen=True)
class Stomach2DParams:
    """Assumed geometry (µm) and material (Pa) of the 2D section; see the module docstring."""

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
    resolution: str | Resolution2D = "coarse"

    def mesh_resolution(self) -> Resolution2D:
        if isinstance(self.resolution, Resolution2D):
            return self.resolution
        try:
            return RESOLUTIONS_2D[self.resolution]
        except KeyError:
            raise ParameterError(f"unknown resolution {self.resolution!r}; known: {sorted(RESOLUTIONS_2D)}") from None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["resolution"] = asdict(self.mesh_resolution()) | {"name": self.resolution if isinstance(self.resolution, str) else "custom"}
        d["units"] = dict(length="um", modulus="Pa")
        return d


# ----------------------------------------------------------------------------------------------
# mesh
# ----------------------------------------------------------------------------------------------
def build_mesh(params: Stomach2DParams) -> tuple[Mesh, dict]:
    """The section mesh (tri6 by default, µm) and its landmarks (node indices for the metrics)."""
    res = params.mesh_resolution()
    if res.n_theta % 4:
        raise ParameterError("n_theta must be a multiple of 4 (nodes at the lateral and dorsal/ventral extremes)")
    a, b = 0.5 * params.width, 0.5 * params.height
    t_e, t_m, t_b, t_l = params.t_endoderm, params.t_mesoderm, params.t_boundary, params.t_liver
    wall = t_e + t_m
    if not 0 < t_b < t_m or wall >= min(a, b):
        raise ParameterError(f"layer thicknesses must satisfy 0 < t_boundary < t_mesoderm and t_endoderm + "
                             f"t_mesoderm < half the width ({min(a, b)} µm)")
    r0 = min(a, b) - wall  # polar grid radius of the lumen (only the grid; the map fixes the shape)
    R_s = r0 + wall
    n_sub = max(res.n_mesoderm, 1)
    m = annulus(r0, [t_e, t_m - t_b, t_b, t_l], res.n_theta, [res.n_endoderm, n_sub, 1, res.n_liver],
                cell_type=res.cell_type, layer_names=["endoderm", "mesoderm_core", "mesoderm_skin", "liver"],
                split_left_right=True)
    P = np.asarray(m.points)
    cells = np.asarray(m.cells)
    # keep the liver layer only over its angular range
    th_c = np.arctan2(P[cells[:, :3], 1].mean(axis=1), P[cells[:, :3], 0].mean(axis=1))
    lo, hi = np.radians(params.liver_theta_deg)
    keep = np.ones(m.n_cells, bool)
    liver = np.asarray(m.regions["liver"])
    keep[liver] = (th_c[liver] >= lo) & (th_c[liver] <= hi)
    new_id = -np.ones(m.n_cells, np.int64)
    new_id[keep] = np.arange(keep.sum())
    cells = cells[keep]
    used = np.unique(cells)
    node_id = -np.ones(P.shape[0], np.int64)
    node_id[used] = np.arange(used.size)
    cells = node_id[cells]
    P = P[used]
    # map the polar grid to the concentric ellipses
    r = np.hypot(P[:, 0], P[:, 1])
    th = np.arctan2(P[:, 1], P[:, 0])
    d = R_s - r
    X = np.stack([(a - d) * np.cos(th), (b - d) * np.sin(th)], axis=1)

    def region(*names):
        idx = np.concatenate([np.asarray(m.regions[n]) for n in names])
        idx = new_id[idx]
        return np.unique(idx[idx >= 0])

    regions = {
        "endoderm_left": region("endoderm_left"), "endoderm_right": region("endoderm_right"),
        "mesoderm_left": region("mesoderm_core_left", "mesoderm_skin_left"),
        "mesoderm_right": region("mesoderm_core_right", "mesoderm_skin_right"),
        "boundary_left": region("mesoderm_skin_left"), "boundary_right": region("mesoderm_skin_right"),
        "liver": region("liver"),
        "endoderm": region("endoderm"), "mesoderm": region("mesoderm_core", "mesoderm_skin"),
    }
    fac, _, _ = boundary_facets(cells, m.cell_type)
    on_lumen = np.all(np.abs(r[fac] - r0) < 1e-9 * R_s, axis=1)
    on_liver = np.all(np.abs(r[fac] - (R_s + t_l)) < 1e-9 * R_s, axis=1)
    facets = {"lumen": fac[on_lumen], "outer": fac[~on_lumen], "liver_outer": fac[on_liver]}
    mesh = Mesh(X, cells, m.cell_type, regions, facets, "um")

    # landmarks: nodes at given (depth, θ) in the polar grid
    def node(depth, theta):
        i = int(np.argmin((r - (R_s - depth)) ** 2 + (R_s * np.angle(np.exp(1j * (th - theta)))) ** 2))
        if abs(r[i] - (R_s - depth)) > 1e-6 * R_s or abs(np.angle(np.exp(1j * (th[i] - theta)))) > 1e-9:
            raise ParameterError(f"no node at depth {depth}, θ = {np.degrees(theta):.1f}°")
        return i

    walls = {}
    for side, theta in (("left", math.pi), ("right", 0.0)):
        walls[f"endoderm_{side}"] = (node(wall, theta), node(t_m, theta))
        walls[f"mesoderm_{side}"] = (node(t_m, theta), node(0.0, theta))
    n = res.n_theta
    ks = np.arange(-n // 4, n // 4 + 1)  # θ_k from −π/2 (ventral) to +π/2 (dorsal)
    pairs = np.array([[node(0.0, math.pi - 2 * math.pi * k / n), node(0.0, 2 * math.pi * k / n)] for k in ks])
    # the lateral wall arcs (outer stomach surface within ±wall_arc_deg of y = 0), ventral to dorsal
    ka = int(round(params.wall_arc_deg / 360.0 * n))
    arc = np.arange(-ka, ka + 1)
    arcs = {"left": (np.array([node(0.0, math.pi - 2 * math.pi * k / n) for k in arc]), 1.0),
            "right": (np.array([node(0.0, 2 * math.pi * k / n) for k in arc]), -1.0)}
    marks = dict(walls=walls, midline_pairs=pairs, arcs=arcs, pin_dorsal=node(0.0, math.pi / 2),
                 pin_ventral=node(wall, -math.pi / 2))
    return mesh, marks


# ----------------------------------------------------------------------------------------------
# cases and studies
# ----------------------------------------------------------------------------------------------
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
    from jaxmorph.scenarios.stomach3d import BEND_TOL_DEG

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


def validate_params(params: Stomach2DParams) -> None:
    """Check ``params`` before anything is built (ParameterError naming the field): resolution,
    positive finite dimensions and moduli, layer thicknesses, -1 < ν < 0.5, material, support."""
    from jaxmorph.scenarios.checks import check_material, check_positive_fields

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
    if params.liver_support not in ("free", "clamped"):
        raise ParameterError(f"stomach2d: liver_support must be 'free' or 'clamped', got {params.liver_support!r}")


def resolve_study(name: str) -> list[Case2D]:
    if name not in STUDIES:
        raise ParameterError(f"unknown stomach2d study {name!r}; known: {', '.join(STUDIES)}, all")
    return STUDIES[name][1]


class Stomach2DModel:
    """Mesh, pins and metrics of the section, built once; ``problem(case)`` sets growth and moduli
    (same pattern and shapes, so every case reuses the compiled solver)."""

    def __init__(self, params: Stomach2DParams = Stomach2DParams()):
        self.params = params
        self.mesh, self.marks = build_mesh(params)
        if params.liver_support == "free":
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
        self.base = solid_problem(self.mesh, self._material(100.0, 100.0), self.bcs)
        self.n_quad = self.base.wdet.shape[1]

    def _material(self, E_in, E_out):
        p = self.params
        E = np.full(self.mesh.n_cells, float(E_in))
        E[self.mesh.region("mesoderm")] = float(E_out)
        E[self.mesh.region("liver")] = float(p.E_liver)
        if p.material == "neo-hookean":
            return NeoHookean.from_E_nu(E, p.nu)
        if p.material == "nearly-incompressible":
            return NearlyIncompressibleNeoHookean.from_E_nu(E, p.nu)
        raise ParameterError(f"unknown material {p.material!r}")

    def problem(self, case: Case2D):
        oop = self.params.out_of_plane_growth
        vals = {reg: (lam, lam, lam if oop else 1.0) for reg, lam in case.grow}
        st = stretches_by_region(self.mesh, self.n_quad, vals)
        return self.base.with_material(self._material(case.E_endoderm, case.E_mesoderm)).with_stretches(st)


def run_case(case: Case2D, model: Stomach2DModel, progress=print, opts: NewtonOptions = NewtonOptions()):
    say = progress or (lambda s: None)
    p = model.problem(case)

    def step(rec):
        state = "converged" if rec.status == 0 else "failed, cutting the step"
        say(f"[stomach2d]   t = {rec.t:.4g}: {state} after {rec.iterations} Newton iterations ({rec.seconds:.1f} s)")

    t0 = time.perf_counter()
    try:
        res = solve(p, opts=opts, steps=2, progress=step)
    except ConvergenceError as exc:
        raise ConvergenceError(f"stomach2d case {case.name}: {exc}", exc.result) from exc
    sec = time.perf_counter() - t0
    x = model.mesh.points + res.u
    m = model.metrics.evaluate(x, p)
    rec = dict(case=case.name, label=case.label, grow={k: v for k, v in case.grow}, E_endoderm=case.E_endoderm,
               E_mesoderm=case.E_mesoderm, thesis=case.thesis,
               curvature_per_um=m["curvature"], turning_angle_deg=m["turning_angle_deg"],
               left_wall_curvature_per_um=m["wall_curvatures"]["left"],
               right_wall_curvature_per_um=m["wall_curvatures"]["right"],
               left_wall_curvature_change=m["wall_curvatures"]["left"] / model.reference["wall_curvatures"]["left"] - 1,
               right_wall_curvature_change=m["wall_curvatures"]["right"] / model.reference["wall_curvatures"]["right"] - 1,
               deflection_um=m["deflection"], width_ratios=m["width_ratios"], widths_um=m["widths"],
               area_ratio=m["volume_ratio"], region_area_ratios=m["region_volume_ratios"],
               max_principal_stress_Pa=m["max_principal_stress"], iterations=res.iterations,
               continuation_steps=len(res.accepted), seconds=sec, compile_seconds=res.compile_seconds,
               n_dofs=model.mesh.n_points * 2, converged=True)
    say(f"[stomach2d] {case.name}: section curvature {rec['curvature_per_um']:+.3e} /µm (turning "
        f"{rec['turning_angle_deg']:+.2f}°), left wall convexity {100 * rec['left_wall_curvature_change']:+.1f} %, "
        f"L/R endoderm {rec['width_ratios']['endoderm']:.3f}, mesoderm {rec['width_ratios']['mesoderm']:.3f}; "
        f"{rec['iterations']} iterations, {sec:.1f} s")
    return rec, p, res


def run_study(study: str, params: Stomach2DParams = Stomach2DParams(), out_dir=None, plot: bool = True,
              progress=print, resume: bool = False, model: Stomach2DModel | None = None,
              opts: NewtonOptions = NewtonOptions()) -> list[dict]:
    """Run the cases of one study (or ``"all"``); with ``out_dir`` write per case
    ``<study>/<case>/{<case>.vtu, <case>.png, result.json}``, the study figure
    ``<study>/<study>.png`` (the cases side by side, one colour scale) and
    ``<study>/summary.{json,csv}``, each atomically as it finishes."""
    from jaxmorph.fields import solution_fields, vtu_cell_data
    from jaxmorph.io import atomic_write_json, prepare_output_dir, read_json_record, write_solution

    if study == "all":
        return [r for s in STUDIES for r in run_study(s, params, out_dir, plot, progress, resume, model, opts)]
    cases = resolve_study(study)
    say = progress or (lambda s: None)
    if model is None:
        validate_params(params)
    if out_dir is not None:
        prepare_output_dir(out_dir)  # before the model is built and the cases solved
    model = model or Stomach2DModel(params)
    base = Path(out_dir) / study if out_dir is not None else None
    records, panels = [], []
    say(f"[stomach2d] study {study}: {STUDIES[study][0]} ({model.mesh.n_points * 2} DOFs, {model.mesh.cell_type})")
    for case in cases:
        d = base / case.name if base is not None else None
        if resume and d is not None and (d / "result.json").exists():
            old, why = read_json_record(d / "result.json", RESUME_KEYS)
            if old is not None and _shape(old["u"]) != (model.mesh.n_points, model.mesh.dim):
                old, why = None, f"{d / 'result.json'}: 'u' has shape {_shape(old['u'])}, not " \
                                 f"{(model.mesh.n_points, model.mesh.dim)}"
            if old is None:
                say(f"[stomach2d] {case.name}: previous result unusable ({why}); running it again")
            elif old.get("params") == json.loads(json.dumps(params.to_dict())) and old.get("converged"):
                say(f"[stomach2d] {case.name}: already done, skipped (--resume)")
                records.append(old)
                if plot:
                    prob = model.problem(case)
                    u = np.asarray(old["u"])
                    panels.append(dict(mesh=model.mesh, u=u, values=solution_fields(prob, u)["first_principal_stress"],
                                       title=case.label, align=model.align_nodes))
                continue
        rec, p, res = run_case(case, model, progress, opts)
        rec["study"] = study
        rec["params"] = params.to_dict()
        fields = solution_fields(p, res.u)
        s1 = fields["first_principal_stress"]
        if d is not None:
            write_solution(d / f"{case.name}.vtu", model.mesh, res.u, cell_data=vtu_cell_data(fields))
            if plot:
                try:
                    from jaxmorph.plot import plot_section

                    plot_section(model.mesh, res.u, s1, d / f"{case.name}.png", align=model.align_nodes,
                                 title=f"{case.label}: curvature {rec['curvature_per_um']:+.2e} /µm")
                except ImportError as exc:
                    say(f"[stomach2d] no figure: {exc}")
            atomic_write_json(d / "result.json", dict(rec, u=res.u, solve=res.summary()))
        panels.append(dict(mesh=model.mesh, u=res.u, values=s1, title=case.label, align=model.align_nodes))
        records.append(rec)
        compare_with_thesis(records)
        if base is not None:
            _write_study_summary(base, study, records)
    if base is not None and plot and panels:
        try:
            from jaxmorph.plot import plot_sections

            plot_sections(panels, base / f"{study}.png", title=STUDIES[study][0])
        except ImportError as exc:
            say(f"[stomach2d] no figure: {exc}")
    for r in records:
        r.pop("u", None)
        r.pop("solve", None)
    return compare_with_thesis(records)


def _shape(x):
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return "ragged or not numeric"
    return a.shape if np.all(np.isfinite(a)) else "non-finite"


#: what a previous case's result.json must hold to be reused by ``--resume``; one that lacks any
#: (a truncated or foreign file) is run again
_NUM = (int, float)
RESUME_KEYS = {"case": str, "params": dict, "converged": bool, "u": list, "curvature_per_um": _NUM,
               "turning_angle_deg": _NUM, "left_wall_curvature_change": _NUM, "width_ratios.endoderm": _NUM,
               "width_ratios.mesoderm": _NUM, "area_ratio": _NUM, "max_principal_stress_Pa": _NUM,
               "iterations": int}

COLUMNS_2D = ["study", "case", "label", "E_endoderm", "E_mesoderm", "curvature_per_um", "turning_angle_deg",
              "deflection_um", "left_wall_curvature_change", "right_wall_curvature_change", "endoderm_ratio",
              "mesoderm_ratio", "area_ratio", "max_principal_stress_Pa", "iterations", "seconds", "thesis",
              "section_bending", "agrees_section", "left_wall_bending", "agrees_left_wall"]


def _rows(records):
    out = []
    for r in records:
        row = {k: r.get(k) for k in COLUMNS_2D}
        row.update(endoderm_ratio=r["width_ratios"]["endoderm"], mesoderm_ratio=r["width_ratios"]["mesoderm"])
        out.append(row)
    return out


def _write_study_summary(base: Path, study: str, records: list[dict]) -> None:
    from jaxmorph.io import atomic_write_json, atomic_write_text

    rows = _rows(records)
    atomic_write_json(base / "summary.json", dict(study=study, description=STUDIES[study][0], cases=rows))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS_2D, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write_text(base / "summary.csv", buf.getvalue())


def format_table(records: list[dict]) -> str:
    yn = {True: "yes", False: "NO", None: "-"}
    head = (f"{'study':<10} {'case':<17} {'κ sect 1/µm':>11} {'turn°':>7} {'Δκ left':>8} {'endo L/R':>8} "
            f"{'meso L/R':>8} {'area':>6} {'σ1max':>7} {'thesis':>15} {'sect':>4} {'wall':>4} {'it':>3}")
    lines = [head, "-" * len(head)]
    for r in records:
        lines.append(f"{r.get('study', ''):<10} {r['case']:<17} {r['curvature_per_um']:>+11.3e} "
                     f"{r['turning_angle_deg']:>+7.2f} {100 * r['left_wall_curvature_change']:>+7.1f}% "
                     f"{r['width_ratios']['endoderm']:>8.3f} {r['width_ratios']['mesoderm']:>8.3f} "
                     f"{r['area_ratio']:>6.3f} {r['max_principal_stress_Pa']:>7.2f} {str(r.get('thesis') or '-'):>15} "
                     f"{yn[r.get('agrees_section')]:>4} {yn[r.get('agrees_left_wall')]:>4} {r['iterations']:>3}")
    return "\n".join(lines)
