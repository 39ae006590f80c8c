"""Thesis section 4.3: the 3D half-domain stomach tube and the thirteen growth hypotheses.

Geometry (all lengths in µm; the thesis does not give the 3D dimensions, these are documented
defaults, see :class:`Stomach3DParams`): a straight tube about the z axis, lumen radius
``r_lumen``, an inner endoderm layer and an outer mesoderm layer, length ``length``; each layer
split into a LEFT half (x < 0) and a RIGHT half (x > 0). Only the half y ≥ 0 is modelled.

Boundary conditions (thesis Fig. 4.9):
    * the two cut faces (y = 0: facet sets ``start`` at θ = 0 on the right, ``end`` at θ = π on
      the left): symmetry, u_y = 0;
    * the two posterior faces (z = 0, left and right halves, facet set ``bottom``): no normal
      displacement, u_z = 0 (attachment to the surrounding tissue), free in-plane;
    * one pinned point: the posterior mid-dorsal node (0, r_outer, 0) has u_x = 0. Its other
      components are already fixed by the posterior condition (u_z) or left free (u_y) — pinning
      u_y there too would be a redundant support that carries a spurious point load; together
      with the conditions above it removes exactly the remaining rigid motions (the thesis's
      "no displacement and no rotation" of the point);
    * everything else traction free.

Growth: ``G = Q diag(λR, λh, λz) Qᵀ`` in the cylindrical frame (e_R, e_h, e_z) about the tube
axis (``frames="analytic"``; ``"laplace"`` derives the frame with the thesis's Laplace method
of section 3.1.2 from the two cut faces) on the LEFT endoderm and mesoderm; the right side has
G = I. Material: compressible neo-Hookean (``W = μ/2 (I1 − 3) − μ ln J + Λ/2 (ln J)²``) with
E = 100 Pa and ν = 0.45 by default (``material="nearly-incompressible"`` switches to the
isochoric/volumetric split with the bulk modulus of that E, ν).

Measures (:mod:`jaxmorph.metrics.stomach`): the signed bending angle (end-face rotation; positive
= the anticipated direction, left wall convex), the centreline curvature, the left/right
endoderm, mesoderm and whole-wall width ratios at mid-length (Davis et al. 2017), volume change
and the largest first principal stress.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ConvergenceError, ParameterError
from jaxmorph.growth import cylindrical_frames, stretches_by_region
from jaxmorph.materials import NearlyIncompressibleNeoHookean, NeoHookean
from jaxmorph.mesh import Mesh, tube
from jaxmorph.metrics.stomach import tube_metrics
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, solve

LAYERS = ("endoderm", "mesoderm")
LEFT_REGIONS = ("endoderm_left", "mesoderm_left")
#: |bending angle| below this counts as "no bending" when comparing with the thesis's verdicts
BEND_TOL_DEG = 1.0
#: a left/right width ratio within 1 ± this counts as "no change in thickness"
WALL_TOL = 0.03


# ----------------------------------------------------------------------------------------------
# parameters
# ----------------------------------------------------------------------------------------------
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
class Stomach3DParams:
    """Assumed geometry and material of the 3D tube (the thesis gives neither).

    Lengths in µm, moduli in Pa. Defaults: lumen radius 25 µm, endoderm 50 µm (the larger
    tissue, thesis Fig. 4.7), mesoderm 25 µm (outer radius 100 µm: the ~200 µm stomach diameter
    of section 4.2), length 400 µm; E = 100 Pa in both layers (the control of the 2D stiffness
    test), ν = 0.45 (compressible neo-Hookean); widths measured at mid-length.
    """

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
        return (self.r_lumen, self.r_lumen + self.t_endoderm, self.r_lumen + self.t_endoderm + self.t_mesoderm)

    def mesh_resolution(self) -> Resolution:
        if isinstance(self.resolution, Resolution):
            return self.resolution
        try:
            return RESOLUTIONS[self.resolution]
        except KeyError:
            raise ParameterError(f"unknown resolution {self.resolution!r}; known: {sorted(RESOLUTIONS)}") from None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["resolution"] = asdict(self.mesh_resolution()) | {"name": self.resolution if isinstance(self.resolution, str) else "custom"}
        d["units"] = dict(length="um", modulus="Pa")
        return d


# ----------------------------------------------------------------------------------------------
# the thirteen scenarios
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """A named growth hypothesis (left side (λR, λh, λz), right side G = I) and the thesis's verdict.

    ``thesis_bending``: "anticipated", "none", "opposite", "not-anticipated" (none or opposite) or
    "unknown"; ``thesis_wall``: the left/right endoderm width the caption reports ("thinner",
    "thicker" (whole wall), "not-thinner") or None.
    """

    name: str
    lambdas: tuple[float, float, float]
    verdict: str
    thesis_bending: str
    thesis_wall: str | None = None
    note: str = ""

    @property
    def mechanics_expectation(self) -> str:
        """The issue's a-priori expectation: anticipated where λz > 1, opposite where λz < 1,
        no bending where λz = 1."""
        lz = self.lambdas[2]
        return "anticipated" if lz > 1 + 1e-12 else "opposite" if lz < 1 - 1e-12 else "none"


_S = 1.2
_R = math.sqrt(1.2)
SCENARIOS: dict[str, Scenario] = {s.name: s for s in [
    Scenario("fig4.11", (_S, _S, _S), "slight bending in the biologically anticipated direction", "anticipated"),
    Scenario("fig4.12", (_S, 1.0, 1.0), "left wall thickens, no bending", "none", "thicker"),
    Scenario("fig4.13", (1.0, _S, 1.0), "extends dorsal-ventrally, no bending in the anticipated direction",
             "not-anticipated"),
    Scenario("fig4.14", (1.0, 1.0, _S), "bends left over to right (anticipated), but no radial thinning",
             "anticipated", "not-thinner"),
    Scenario("fig4.15", (_S, 1.0, 1 / _S), "right side crosses into the left: not consistent", "opposite",
             note="'crossing into the left' read as bending toward the left (opposite)"),
    Scenario("fig4.16", (_S, 1 / _S, 1.0), "(caption cut in the excerpt)", "unknown"),
    Scenario("fig4.17", (_S, 1 / _R, 1 / _R), "right side crosses into the left: not consistent", "opposite",
             note="'crossing into the left' read as bending toward the left (opposite)"),
    Scenario("fig4.18", (1.0, _S, 1 / _S), "bends opposite to the anticipated direction", "opposite"),
    Scenario("fig4.19", (1 / _S, _S, 1.0), "bends opposite, less than 4.18", "opposite"),
    Scenario("fig4.20", (1 / _R, _S, 1 / _R), "bends opposite", "opposite"),
    Scenario("fig4.21", (1.0, 1 / _S, _S), "anticipated direction (caption prints λR = 1.2, which would not "
             "conserve volume; λR = 1 used)", "anticipated"),
    Scenario("fig4.22", (1 / _S, 1.0, _S), "anticipated direction AND the thinner left wall of [Dav17]: best match",
             "anticipated", "thinner"),
    Scenario("fig4.23", (1 / _R, 1 / _R, _S), "anticipated direction", "anticipated"),
]}
DEFAULT_SCENARIO = "fig4.22"


def resolve_scenario(name: str) -> Scenario:
    """A scenario by name (``fig4.22``, ``4.22``, ``Fig4.22``); unknown names raise ParameterError."""
    key = str(name).strip().lower()
    if not key.startswith("fig"):
        key = "fig" + key
    if key not in SCENARIOS:
        raise ParameterError(f"unknown stomach3d scenario {name!r}; known: {', '.join(SCENARIOS)} "
                             "(or pass stretch ratios, e.g. --lambdas 1.0,1.0,1.2)")
    return SCENARIOS[key]


def user_scenario(lambdas: Sequence[float]) -> Scenario:
    """A scenario for an arbitrary (λR, λh, λz) triple (no thesis verdict)."""
    lam = tuple(float(v) for v in lambdas)
    if len(lam) != 3 or not all(np.isfinite(lam)) or not all(v > 0 for v in lam):
        raise ParameterError(f"need three finite positive stretch ratios λR, λh, λz, got {lambdas!r}")
    name = "lambdas_" + "_".join(f"{v:.6g}" for v in lam)
    return Scenario(name, lam, "(user-defined growth)", "unknown")


def parse_lambdas(text: str) -> tuple[float, float, float]:
    """'1.0,1.0,1.2' -> (1.0, 1.0, 1.2); each value a decimal number, a fraction such as 1/1.2 or
    sqrt(x) (:mod:`jaxmorph.io.parse`: read by a strict parser, never evaluated as code), finite
    and > 0. Anything else is a ParameterError naming the value."""
    from jaxmorph.io.parse import parse_number, split_values

    parts = split_values(text)
    if len(parts) != 3:
        raise ParameterError(f"--lambdas needs three values λR,λh,λz, got {len(parts)} in {str(text)!r}")
    vals = []
    for name, p in zip(("λR", "λh", "λz"), parts):
        if not p:
            raise ParameterError(f"--lambdas {name}: empty value in {str(text)!r}")
        v = parse_number(p, f"--lambdas {name}")
        if not v > 0:
            raise ParameterError(f"--lambdas {name}: stretch ratio {p!r} must be > 0")
        vals.append(v)
    return tuple(vals)


def validate_params(params: Stomach3DParams) -> None:
    """Check ``params`` before anything is built (ParameterError naming the field): resolution,
    positive finite dimensions and moduli, -1 < ν < 0.5, material, frames, station."""
    from jaxmorph.scenarios.checks import check_material, check_positive_fields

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


# ----------------------------------------------------------------------------------------------
# classification
# ----------------------------------------------------------------------------------------------
def bending_class(angle_deg: float, tol: float = BEND_TOL_DEG) -> str:
    return "anticipated" if angle_deg > tol else "opposite" if angle_deg < -tol else "none"


def wall_class(ratio: float, tol: float = WALL_TOL) -> str:
    return "thinner" if ratio < 1 - tol else "thicker" if ratio > 1 + tol else "unchanged"


def agrees(thesis: str, model: str) -> bool | None:
    if thesis == "unknown":
        return None
    if thesis == "not-anticipated":
        return model in ("none", "opposite")
    return thesis == model


def wall_agrees(thesis_wall: str | None, ratios: dict) -> bool | None:
    if thesis_wall is None:
        return None
    if thesis_wall == "thinner":
        return wall_class(ratios["endoderm"]) == "thinner"
    if thesis_wall == "not-thinner":
        return wall_class(ratios["endoderm"]) != "thinner"
    if thesis_wall == "thicker":
        return wall_class(ratios["wall"]) == "thicker"
    raise ValueError(thesis_wall)


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------
def build_mesh(params: Stomach3DParams) -> Mesh:
    """The half tube (θ ∈ [0, π], y ≥ 0) with regions endoderm/mesoderm(_left/_right) in µm."""
    res = params.mesh_resolution()
    if res.n_theta % 2:
        raise ParameterError("n_theta must be even (the pinned mid-dorsal node and the left/right split "
                             "lie on the θ = π/2 grid line)")
    m = tube(params.r_lumen, [params.t_endoderm, params.t_mesoderm], params.length, res.n_theta,
             [res.n_endoderm, res.n_mesoderm], res.n_axial, theta_range=(0.0, math.pi),
             cell_type=res.cell_type, layer_names=LAYERS, split_left_right=True)
    return Mesh(m.points, m.cells, m.cell_type, m.regions, m.facets, "um")


def material_for(mesh: Mesh, params) -> object:
    E = np.full(mesh.n_cells, float(params.E_endoderm))
    E[mesh.region("mesoderm")] = float(params.E_mesoderm)
    if params.material == "neo-hookean":
        return NeoHookean.from_E_nu(E, params.nu)
    if params.material == "nearly-incompressible":
        return NearlyIncompressibleNeoHookean.from_E_nu(E, params.nu)
    raise ParameterError(f"unknown material {params.material!r}; use 'neo-hookean' or 'nearly-incompressible'")


class Stomach3DModel:
    """Mesh, frames, boundary conditions and metrics of the 3D tube, built once; ``problem(λ)``
    swaps only the growth so every scenario reuses the compiled Newton solver."""

    def __init__(self, params: Stomach3DParams = Stomach3DParams()):
        self.params = params
        self.mesh = mesh = build_mesh(params)
        geo = element_geometry(mesh)
        self.n_quad = geo.wdet.shape[1]
        if params.frames == "analytic":
            self.frames = cylindrical_frames(geo.xq, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        elif params.frames == "laplace":
            from jaxmorph.growth.laplace import laplace_tube_frames

            self.frames = laplace_tube_frames(mesh, "start", "end")
        else:
            raise ParameterError(f"unknown frames {params.frames!r}; use 'analytic' or 'laplace'")
        r_out = params.radii[2]
        self.pin_node = nearest_node(mesh, (0.0, r_out, 0.0))
        self.bcs = [symmetry("start", 1), symmetry("end", 1), fix("bottom", 2),
                    fix(np.array([self.pin_node]), 0)]
        self.material = material_for(mesh, params)
        self.base = solid_problem(mesh, self.material, self.bcs, frames=self.frames)
        self.metrics = tube_metrics(mesh, params.radii, LAYERS, station=params.station * params.length,
                                    axis=2, lateral=0)

    def stretches(self, lambdas):
        lam = tuple(float(v) for v in lambdas)
        return stretches_by_region(self.mesh, self.n_quad, {r: lam for r in LEFT_REGIONS})

    def problem(self, lambdas):
        return self.base.with_stretches(self.stretches(lambdas))

    def solve(self, lambdas, opts: NewtonOptions = NewtonOptions(), progress=None, steps: int = 2):
        p = self.problem(lambdas)
        # the grown-but-undeformed tube (one half grown) is prestressed and its tangent
        # indefinite: the continuation's tangent predictor (on by default) takes fig4.11 from
        # 112 Newton iterations to 10
        return p, solve(p, opts=opts, steps=steps, progress=progress)


# ----------------------------------------------------------------------------------------------
# running and recording
# ----------------------------------------------------------------------------------------------
def _fmt_lam(lam) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in lam) + ")"


def evaluate(model: Stomach3DModel, scenario: Scenario, problem, result, seconds: float) -> dict:
    x = model.mesh.points + result.u
    m = model.metrics.evaluate(x, problem)
    from jaxmorph.fields import solution_fields

    fields = solution_fields(problem, result.u)
    cls = bending_class(m["bending_angle_deg"])
    rec = dict(
        scenario=scenario.name, lambdas=list(scenario.lambdas),
        lambda_R=scenario.lambdas[0], lambda_h=scenario.lambdas[1], lambda_z=scenario.lambdas[2],
        bending_angle_deg=m["bending_angle_deg"], turning_angle_deg=m["turning_angle_deg"],
        curvature_per_um=m["curvature"], deflection_um=m["deflection"],
        centreline_length_um=m["centreline_length"],
        width_ratios=m["width_ratios"], widths_um=m["widths"],
        volume_ratio=m["volume_ratio"], region_volume_ratios=m["region_volume_ratios"],
        max_principal_stress_Pa=m["max_principal_stress"],
        dorsal_extent_ratio=float(np.max(x[:, 1]) / model.params.radii[2]),
        min_principal_stress_Pa=float(np.min(fields["principal_stress"][:, 2])),
        model_bending=cls, model_wall=wall_class(m["width_ratios"]["endoderm"]),
        thesis_verdict=scenario.verdict, thesis_bending=scenario.thesis_bending, thesis_wall=scenario.thesis_wall,
        note=scenario.note,
        mechanics_expectation=scenario.mechanics_expectation,
        matches_mechanics=cls == scenario.mechanics_expectation,
        iterations=result.iterations, continuation_steps=len(result.accepted),
        rejected_steps=len(result.steps) - len(result.accepted),
        seconds=seconds, compile_seconds=result.compile_seconds,
        n_dofs=model.mesh.n_points * 3, n_free=int(problem.n_free), n_cells=model.mesh.n_cells,
        converged=True,
    )
    b = agrees(scenario.thesis_bending, cls)
    w = wall_agrees(scenario.thesis_wall, m["width_ratios"])
    rec["agrees_bending"] = b
    rec["agrees_wall"] = w
    rec["agrees_with_thesis"] = None if b is None else bool(b and (w is None or w))
    return rec


def run_scenario(scenario: Scenario | str | Sequence[float], model: Stomach3DModel | None = None,
                 out_dir=None, plot: bool = True, progress: Callable[[str], None] | None = print,
                 opts: NewtonOptions = NewtonOptions()) -> dict:
    """Solve one scenario and return its record; with ``out_dir`` write ``<name>.vtu``,
    ``<name>.png`` and ``result.json`` under ``out_dir/<name>/`` (each atomically).

    Raises ConvergenceError naming the scenario if the continuation cannot reach full growth.
    """
    if isinstance(scenario, str):
        scenario = resolve_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        scenario = user_scenario(scenario)
    if out_dir is not None:
        from jaxmorph.io import prepare_output_dir

        prepare_output_dir(out_dir)  # before the solve, not after it
    model = model or Stomach3DModel()
    say = progress or (lambda s: None)
    say(f"[stomach3d] {scenario.name}: (λR, λh, λz) = {_fmt_lam(scenario.lambdas)} on {model.mesh.n_points * 3} DOFs "
        f"({model.mesh.cell_type}, {model.mesh.n_cells} cells)")

    def step(rec):
        state = "converged" if rec.status == 0 else "failed, cutting the step"
        say(f"[stomach3d]   t = {rec.t:.4g}: {state} after {rec.iterations} Newton iterations ({rec.seconds:.1f} s)")

    t0 = time.perf_counter()
    try:
        problem, result = model.solve(scenario.lambdas, opts=opts, progress=step)
    except ConvergenceError as exc:
        raise ConvergenceError(f"stomach3d scenario {scenario.name} {_fmt_lam(scenario.lambdas)}: {exc}",
                               exc.result) from exc
    seconds = time.perf_counter() - t0
    rec = evaluate(model, scenario, problem, result, seconds)
    rec["params"] = model.params.to_dict()
    say(f"[stomach3d] {scenario.name}: bending {rec['bending_angle_deg']:+.2f}° ({rec['model_bending']}), "
        f"L/R endoderm {rec['width_ratios']['endoderm']:.3f}, mesoderm {rec['width_ratios']['mesoderm']:.3f}; "
        f"{rec['iterations']} iterations, {seconds:.1f} s")
    if out_dir is not None:
        rec["files"] = write_outputs(model, scenario, problem, result, rec, Path(out_dir), plot=plot, say=say)
    return rec


def write_outputs(model, scenario, problem, result, rec, out_dir: Path, plot=True, say=print) -> dict:
    from jaxmorph.fields import solution_fields, vtu_cell_data
    from jaxmorph.io import atomic_write_json, write_solution

    d = out_dir / scenario.name
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    fields = solution_fields(problem, result.u)
    vtu = write_solution(d / f"{scenario.name}.vtu", model.mesh, result.u, cell_data=vtu_cell_data(fields))
    files["vtu"] = str(vtu)
    if plot:
        try:
            from jaxmorph.plot import plot_tube

            s1 = fields["first_principal_stress"]
            title = (f"{scenario.name}: left (λR, λh, λz) = {_fmt_lam(scenario.lambdas)}, "
                     f"bending {rec['bending_angle_deg']:+.1f}°, L/R endoderm {rec['width_ratios']['endoderm']:.2f}")
            png = plot_tube(model.mesh, result.u, s1, d / f"{scenario.name}.png", title=title,
                            station=model.params.station * model.params.length)
            files["png"] = str(png)
        except ImportError as exc:
            say(f"[stomach3d] no figure: {exc}")
    from jaxmorph.io.records import environment

    full = dict(rec, files=files, solve=result.summary(), environment=environment(),
                mesh=dict(cell_type=model.mesh.cell_type, n_points=model.mesh.n_points, n_cells=model.mesh.n_cells,
                          units="um"))
    atomic_write_json(d / "result.json", full)
    files["json"] = str(d / "result.json")
    return files


SUMMARY_COLUMNS = ["scenario", "lambda_R", "lambda_h", "lambda_z", "bending_angle_deg", "curvature_per_um",
                   "endoderm_ratio", "mesoderm_ratio", "wall_ratio", "volume_ratio", "max_principal_stress_Pa",
                   "iterations", "seconds", "model_bending", "thesis_bending", "thesis_verdict",
                   "agrees_with_thesis", "mechanics_expectation", "matches_mechanics", "converged"]


def finalize(records: list[dict]) -> list[dict]:
    """Cross-scenario checks: fig4.19 must bend opposite and less than fig4.18."""
    by = {r["scenario"]: r for r in records}
    r19, r18 = by.get("fig4.19"), by.get("fig4.18")
    if r19 is not None and r19.get("converged") and r18 is not None and r18.get("converged"):
        less = abs(r19["bending_angle_deg"]) < abs(r18["bending_angle_deg"])
        r19["agrees_relative"] = bool(less)
        r19["agrees_with_thesis"] = bool(r19.get("agrees_bending") and less)
    return records


def summary_rows(records: list[dict]) -> list[dict]:
    rows = []
    for r in records:
        wr = r.get("width_ratios") or {}
        row = {k: r.get(k) for k in SUMMARY_COLUMNS}
        row.update(endoderm_ratio=wr.get("endoderm"), mesoderm_ratio=wr.get("mesoderm"), wall_ratio=wr.get("wall"))
        rows.append(row)
    return rows


def summary_csv(records: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in summary_rows(records):
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def format_table(records: list[dict]) -> str:
    head = (f"{'scenario':<10} {'λR':>6} {'λh':>6} {'λz':>6} {'angle°':>8} {'endo L/R':>8} {'meso L/R':>8} "
            f"{'model':>12} {'thesis':>16} {'agrees':>6} {'mech.':>6} {'it':>4} {'s':>6}")
    lines = [head, "-" * len(head)]
    for r in records:
        if not r.get("converged"):
            lines.append(f"{r['scenario']:<10} FAILED: {r.get('error', '')[:80]}")
            continue
        wr = r["width_ratios"]
        ag = {True: "yes", False: "NO", None: "-"}[r.get("agrees_with_thesis")]
        mm = {True: "yes", False: "NO", None: "-"}[r.get("matches_mechanics")]
        lines.append(f"{r['scenario']:<10} {r['lambda_R']:>6.3f} {r['lambda_h']:>6.3f} {r['lambda_z']:>6.3f} "
                     f"{r['bending_angle_deg']:>+8.2f} {wr['endoderm']:>8.3f} {wr['mesoderm']:>8.3f} "
                     f"{r['model_bending']:>12} {r['thesis_bending']:>16} {ag:>6} {mm:>6} {r['iterations']:>4} "
                     f"{r['seconds']:>6.1f}")
    return "\n".join(lines)


def write_summary(out_dir: Path, records: list[dict], params: Stomach3DParams) -> None:
    from jaxmorph.io import atomic_write_json, atomic_write_text

    records = finalize(records)
    atomic_write_json(out_dir / "summary.json", dict(params=params.to_dict(), bend_tol_deg=BEND_TOL_DEG,
                                                     wall_tol=WALL_TOL, scenarios=summary_rows(records),
                                                     records=records))
    atomic_write_text(out_dir / "summary.csv", summary_csv(records))


#: what a previous scenario's result.json must hold to be reused by ``--resume`` (the summary
#: table and files are built from these); one that lacks any is run again
RESUME_KEYS = {"scenario": str, "lambdas": list, "params": dict, "converged": bool, "lambda_R": (int, float),
               "lambda_h": (int, float), "lambda_z": (int, float), "bending_angle_deg": (int, float),
               "width_ratios.endoderm": (int, float), "width_ratios.mesoderm": (int, float),
               "width_ratios.wall": (int, float), "model_bending": str, "thesis_bending": str,
               "iterations": int, "seconds": (int, float)}


def _same_inputs(old: dict, scenario: Scenario, params: Stomach3DParams) -> bool:
    try:
        return (np.allclose(old["lambdas"], scenario.lambdas, rtol=0, atol=1e-12)
                and json.loads(json.dumps(old["params"])) == json.loads(json.dumps(params.to_dict()))
                and old.get("converged", False))
    except Exception:
        return False


def run_many(scenarios: Sequence[Scenario | str], params: Stomach3DParams = Stomach3DParams(), out_dir=None,
             resume: bool = False, plot: bool = True, progress=print, opts: NewtonOptions = NewtonOptions(),
             model: Stomach3DModel | None = None) -> list[dict]:
    """Run several scenarios on one model, writing each result and the summary as it finishes.

    With ``resume``, scenarios whose ``out_dir/<name>/result.json`` exists with the same inputs
    are loaded instead of re-run. A scenario that fails to converge is recorded (converged
    False, the error message) and the others still run.
    """
    from jaxmorph.io import prepare_output_dir, read_json_record

    say = progress or (lambda s: None)
    scs = [resolve_scenario(s) if isinstance(s, str) else s if isinstance(s, Scenario) else user_scenario(s)
           for s in scenarios]
    if model is None:
        validate_params(params)
    out = prepare_output_dir(out_dir) if out_dir is not None else None  # before the model is built
    model = model or Stomach3DModel(params)
    records = []
    for k, sc in enumerate(scs):
        prev = out / sc.name / "result.json" if out is not None else None
        if resume and prev is not None and prev.exists():
            old, why = read_json_record(prev, RESUME_KEYS)
            if old is None:
                say(f"[stomach3d] {sc.name}: previous result unusable ({why}); running it again")
            elif _same_inputs(old, sc, params):
                say(f"[stomach3d] {sc.name}: already done ({prev}), skipped (--resume)")
                records.append({k2: v for k2, v in old.items() if k2 not in ("solve", "environment")})
                continue
        say(f"[stomach3d] scenario {k + 1}/{len(scs)}")
        try:
            rec = run_scenario(sc, model, out_dir=out, plot=plot, progress=progress, opts=opts)
        except ConvergenceError as exc:
            say(f"[stomach3d] {sc.name}: FAILED: {exc}")
            rec = dict(scenario=sc.name, lambdas=list(sc.lambdas), lambda_R=sc.lambdas[0], lambda_h=sc.lambdas[1],
                       lambda_z=sc.lambdas[2], converged=False, error=str(exc), thesis_verdict=sc.verdict,
                       thesis_bending=sc.thesis_bending, mechanics_expectation=sc.mechanics_expectation)
        records.append(rec)
        if out is not None:
            write_summary(out, records, params)
    return finalize(records)
