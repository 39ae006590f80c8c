"""The 3D study (``jaxmorph stomach3d``): solve growth hypotheses on one tube model, record
their measures, write per scenario ``<out>/<name>/{<name>.vtu, <name>.png, result.json}`` and
the summary ``<out>/summary.{json,csv}`` after each (resumable, :class:`jaxmorph.study.Study`).

Measures (:mod:`.metrics`): the signed bending angle (end-face rotation; positive = the
anticipated direction, left wall convex), the centreline curvature, the left/right endoderm,
mesoderm and whole-wall width ratios at mid-length (Davis et al. 2017), volume change and the
largest first principal stress.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from jaxmorph.errors import ConvergenceError
from jaxmorph.fields import solution_fields, vtu_cell_data
from jaxmorph.io import atomic_write_json, atomic_write_text, prepare_output_dir, write_solution
from jaxmorph.io.records import NUMBER, environment
from jaxmorph.scenarios.stomach.hypotheses import (BEND_TOL_DEG, WALL_TOL, Scenario, agrees, as_scenario,
                                                   bending_class, wall_agrees, wall_class)
from jaxmorph.scenarios.stomach.model import Stomach3D, stomach3d, stretch_theta
from jaxmorph.scenarios.stomach.params import Stomach3DParams, validate_params3d
from jaxmorph.solve import NewtonOptions, solve
from jaxmorph.study import Column, Study, Table, Task, csv_text, sayer, step_reporter, yes_no

__all__ = ["evaluate", "run_scenario", "run_many", "format_table", "summary_rows", "SUMMARY_COLUMNS"]


def _fmt_lam(lam) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in lam) + ")"


def _scenario_inputs(sc: Scenario) -> dict:
    return dict(scenario=sc.name, lambdas=list(sc.lambdas), lambda_R=sc.lambdas[0], lambda_h=sc.lambdas[1],
                lambda_z=sc.lambdas[2])


def evaluate(model: Stomach3D, scenario: Scenario, problem, result, seconds: float,
             fields: dict | None = None) -> dict:
    """The record of one solved scenario: its measures (µm, degrees, Pa), the classification
    against the thesis, the solve's counts and timings. ``fields``: the solution's
    :func:`jaxmorph.fields.solution_fields`, computed here if not given."""
    x = model.mesh.points + result.u
    m = model.metrics_operator.evaluate(x, problem)
    fields = solution_fields(problem, result.u) if fields is None else fields
    cls = bending_class(m["bending_angle_deg"])
    rec = dict(
        **_scenario_inputs(scenario),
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


def run_scenario(scenario: Scenario | str | Sequence[float], model: Stomach3D | None = None,
                 out_dir=None, plot: bool = True, progress: Callable[[str], None] | None = print,
                 opts: NewtonOptions = NewtonOptions()) -> dict:
    """Solve one scenario and return its record; with ``out_dir`` write ``<name>.vtu``,
    ``<name>.png`` and ``result.json`` under ``out_dir/<name>/`` (each atomically).

    Raises ConvergenceError naming the scenario if the continuation cannot reach full growth.
    """
    scenario = as_scenario(scenario)
    if out_dir is not None:
        prepare_output_dir(out_dir)  # before the solve, not after it
    model = model or stomach3d()
    say = sayer(progress)
    say(f"[stomach3d] {scenario.name}: (λR, λh, λz) = {_fmt_lam(scenario.lambdas)} on {model.mesh.n_points * 3} DOFs "
        f"({model.mesh.cell_type}, {model.mesh.n_cells} cells)")
    t0 = time.perf_counter()
    try:
        # the scenario's left stretches on the model (right side and moduli at the model's values);
        # the grown-but-undeformed tube is prestressed and its tangent indefinite: the
        # continuation's tangent predictor (on by default) takes fig4.11 from 112 Newton
        # iterations to 10
        problem = model.problem(stretch_theta(scenario.lambdas))
        result = solve(problem, opts=opts, steps=2, progress=step_reporter("stomach3d", say))
    except ConvergenceError as exc:
        raise ConvergenceError(f"stomach3d scenario {scenario.name} {_fmt_lam(scenario.lambdas)}: {exc}",
                               exc.result) from exc
    seconds = time.perf_counter() - t0
    fields = solution_fields(problem, result.u)  # once: the record, the VTU and the figure
    rec = evaluate(model, scenario, problem, result, seconds, fields)
    rec["params"] = model.params.to_dict()
    say(f"[stomach3d] {scenario.name}: bending {rec['bending_angle_deg']:+.2f}° ({rec['model_bending']}), "
        f"L/R endoderm {rec['width_ratios']['endoderm']:.3f}, mesoderm {rec['width_ratios']['mesoderm']:.3f}; "
        f"{rec['iterations']} iterations, {seconds:.1f} s")
    if out_dir is not None:
        rec["files"] = write_outputs(model, scenario, result, rec, fields, Path(out_dir), plot=plot, say=say)
    return rec


def write_outputs(model, scenario, result, rec, fields, out_dir: Path, plot=True, say=print) -> dict:
    """``<out>/<name>/{<name>.vtu, <name>.png, result.json}``; returns their paths by kind."""
    d = out_dir / scenario.name
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    vtu = write_solution(d / f"{scenario.name}.vtu", model.mesh, result.u, cell_data=vtu_cell_data(fields))
    files["vtu"] = str(vtu)
    if plot:
        try:
            from jaxmorph.plot import plot_tube

            title = (f"{scenario.name}: left (λR, λh, λz) = {_fmt_lam(scenario.lambdas)}, "
                     f"bending {rec['bending_angle_deg']:+.1f}°, L/R endoderm {rec['width_ratios']['endoderm']:.2f}")
            png = plot_tube(model.mesh, result.u, fields["first_principal_stress"], d / f"{scenario.name}.png",
                            title=title, station=model.params.station * model.params.length)
            files["png"] = str(png)
        except ImportError as exc:
            say(f"[stomach3d] no figure: {exc}")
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
    """The summary's rows: :data:`SUMMARY_COLUMNS` of each record (width ratios flattened)."""
    rows = []
    for r in records:
        wr = r.get("width_ratios") or {}
        row = {k: r.get(k) for k in SUMMARY_COLUMNS}
        row.update(endoderm_ratio=wr.get("endoderm"), mesoderm_ratio=wr.get("mesoderm"), wall_ratio=wr.get("wall"))
        rows.append(row)
    return rows


def _ratio(key: str):
    return lambda r: f"{r['width_ratios'][key]:.3f}"


TABLE = Table([
    Column("scenario", 10, lambda r: r["scenario"], left=True),
    *(Column(title, 6, lambda r, k=key: f"{r[k]:.3f}") for title, key in
      (("λR", "lambda_R"), ("λh", "lambda_h"), ("λz", "lambda_z"))),
    Column("angle°", 8, lambda r: f"{r['bending_angle_deg']:+.2f}"),
    Column("endo L/R", 8, _ratio("endoderm")),
    Column("meso L/R", 8, _ratio("mesoderm")),
    Column("model", 12, lambda r: r["model_bending"]),
    Column("thesis", 16, lambda r: r["thesis_bending"]),
    Column("agrees", 6, lambda r: yes_no(r.get("agrees_with_thesis"))),
    Column("mech.", 6, lambda r: yes_no(r.get("matches_mechanics"))),
    Column("it", 4, lambda r: str(r["iterations"])),
    Column("s", 6, lambda r: f"{r['seconds']:.1f}"),
])


def format_table(records: list[dict]) -> str:
    """The fixed-width table the command prints (a failed scenario: its error)."""
    lines = TABLE.header()
    for r in records:
        lines.append(TABLE.row(r) if r.get("converged") else f"{r['scenario']:<10} FAILED: {r.get('error', '')[:80]}")
    return "\n".join(lines)


def write_summary(out_dir: Path, records: list[dict], params: Stomach3DParams) -> None:
    records = finalize(records)
    atomic_write_json(out_dir / "summary.json", dict(params=params.to_dict(), bend_tol_deg=BEND_TOL_DEG,
                                                     wall_tol=WALL_TOL, scenarios=summary_rows(records),
                                                     records=records))
    atomic_write_text(out_dir / "summary.csv", csv_text(summary_rows(records), SUMMARY_COLUMNS))


#: what a previous scenario's result.json must hold to be reused by ``--resume`` (the summary
#: table and files are built from these); one that lacks any is run again
RESUME_KEYS = {"scenario": str, "lambdas": list, "params": dict, "converged": bool, "lambda_R": NUMBER,
               "lambda_h": NUMBER, "lambda_z": NUMBER, "bending_angle_deg": NUMBER,
               "width_ratios.endoderm": NUMBER, "width_ratios.mesoderm": NUMBER,
               "width_ratios.wall": NUMBER, "model_bending": str, "thesis_bending": str,
               "iterations": int, "seconds": NUMBER}


def _failed(sc: Scenario, exc: Exception) -> dict:
    return dict(_scenario_inputs(sc), converged=False, error=str(exc), thesis_verdict=sc.verdict,
                thesis_bending=sc.thesis_bending, mechanics_expectation=sc.mechanics_expectation)


def run_many(scenarios: Sequence[Scenario | str], params: Stomach3DParams = Stomach3DParams(), out_dir=None,
             resume: bool = False, plot: bool = True, progress=print, opts: NewtonOptions = NewtonOptions(),
             model: Stomach3D | None = None) -> list[dict]:
    """Run several scenarios on one model, writing each result and the summary as it finishes.

    With ``resume``, scenarios whose ``out_dir/<name>/result.json`` exists with the same inputs
    (growth and parameters) are loaded instead of re-run. A scenario that fails to converge is
    recorded (converged False, the error message) and the others still run.
    """
    say = sayer(progress)
    scs = [as_scenario(s) for s in scenarios]
    if model is None:
        validate_params3d(params)
    out = prepare_output_dir(out_dir) if out_dir is not None else None  # before the model is built
    model = model or stomach3d(params=params)
    study = Study("stomach3d", out, resume, RESUME_KEYS, say=progress,
                  inputs_of=lambda old: dict(lambdas=old["lambdas"], params=old["params"]),
                  load=lambda old: {k: v for k, v in old.items() if k not in ("solve", "environment")})
    tasks = [Task(sc.name, dict(lambdas=list(sc.lambdas), params=params.to_dict()), sc) for sc in scs]

    def run_task(task: Task) -> dict:
        sc = task.item
        try:
            return run_scenario(sc, model, out_dir=out, plot=plot, progress=progress, opts=opts)
        except ConvergenceError as exc:
            say(f"[stomach3d] {sc.name}: FAILED: {exc}")
            return _failed(sc, exc)

    after = None if out is None else (lambda recs: write_summary(out, [r.values for r in recs], params))
    return finalize([r.values for r in study.run(tasks, run_task, after)])
