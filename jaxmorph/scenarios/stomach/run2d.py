"""The 2D studies (``jaxmorph stomach2d``, thesis Figs. 4.3-4.6): solve each case of a study on
one section model; write per case ``<study>/<case>/{<case>.vtu, <case>.png, result.json}``, the
study figure ``<study>/<study>.png`` (the cases side by side, one colour scale) and
``<study>/summary.{json,csv}`` after each case (resumable, :class:`jaxmorph.study.Study`)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from jaxmorph.errors import ConvergenceError
from jaxmorph.fields import solution_fields, vtu_cell_data
from jaxmorph.io import atomic_write_json, atomic_write_text, prepare_output_dir, write_solution
from jaxmorph.io.records import NUMBER
from jaxmorph.scenarios.stomach.params import Stomach2DParams, validate_params2d
from jaxmorph.scenarios.stomach.section2d import STUDIES, Case2D, Stomach2DModel, compare_with_thesis, resolve_study
from jaxmorph.solve import NewtonOptions, solve
from jaxmorph.study import Column, Study, Table, Task, csv_text, sayer, step_reporter, yes_no

__all__ = ["run_case", "run_study", "format_table", "summary_rows", "COLUMNS_2D"]


def _measures(case: Case2D, model: Stomach2DModel, m: dict) -> dict:
    """A case's record from the section metrics ``m`` (curvatures 1/µm, angles °, widths µm, Pa)."""
    ref = model.reference["wall_curvatures"]
    return dict(case=case.name, label=case.label, grow={k: v for k, v in case.grow}, E_endoderm=case.E_endoderm,
                E_mesoderm=case.E_mesoderm, thesis=case.thesis,
                curvature_per_um=m["curvature"], turning_angle_deg=m["turning_angle_deg"],
                left_wall_curvature_per_um=m["wall_curvatures"]["left"],
                right_wall_curvature_per_um=m["wall_curvatures"]["right"],
                left_wall_curvature_change=m["wall_curvatures"]["left"] / ref["left"] - 1,
                right_wall_curvature_change=m["wall_curvatures"]["right"] / ref["right"] - 1,
                deflection_um=m["deflection"], width_ratios=m["width_ratios"], widths_um=m["widths"],
                area_ratio=m["volume_ratio"], region_area_ratios=m["region_volume_ratios"],
                max_principal_stress_Pa=m["max_principal_stress"])


def run_case(case: Case2D, model: Stomach2DModel, progress=print, opts: NewtonOptions = NewtonOptions()):
    """Solve one case; returns (its record, the problem, the continuation result)."""
    say = sayer(progress)
    p = model.problem(case)
    t0 = time.perf_counter()
    try:
        res = solve(p, opts=opts, steps=2, progress=step_reporter("stomach2d", say))
    except ConvergenceError as exc:
        raise ConvergenceError(f"stomach2d case {case.name}: {exc}", exc.result) from exc
    sec = time.perf_counter() - t0
    m = model.metrics.evaluate(model.mesh.points + res.u, p)
    rec = dict(_measures(case, model, m), iterations=res.iterations, continuation_steps=len(res.accepted),
               seconds=sec, compile_seconds=res.compile_seconds, n_dofs=model.mesh.n_points * 2, converged=True)
    say(f"[stomach2d] {case.name}: section curvature {rec['curvature_per_um']:+.3e} /µm (turning "
        f"{rec['turning_angle_deg']:+.2f}°), left wall convexity {100 * rec['left_wall_curvature_change']:+.1f} %, "
        f"L/R endoderm {rec['width_ratios']['endoderm']:.3f}, mesoderm {rec['width_ratios']['mesoderm']:.3f}; "
        f"{rec['iterations']} iterations, {sec:.1f} s")
    return rec, p, res


def _shape(x):
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return "ragged or not numeric"
    return a.shape if np.all(np.isfinite(a)) else "non-finite"


#: what a previous case's result.json must hold to be reused by ``--resume``; one that lacks any
#: (a truncated or foreign file) is run again
RESUME_KEYS = {"case": str, "params": dict, "converged": bool, "u": list, "curvature_per_um": NUMBER,
               "turning_angle_deg": NUMBER, "left_wall_curvature_change": NUMBER, "width_ratios.endoderm": NUMBER,
               "width_ratios.mesoderm": NUMBER, "area_ratio": NUMBER, "max_principal_stress_Pa": NUMBER,
               "iterations": int}


def _write_case(d: Path, case: Case2D, model, rec, res, fields, plot: bool, say) -> None:
    write_solution(d / f"{case.name}.vtu", model.mesh, res.u, cell_data=vtu_cell_data(fields))
    if plot:
        try:
            from jaxmorph.plot import plot_section

            plot_section(model.mesh, res.u, fields["first_principal_stress"], d / f"{case.name}.png",
                         align=model.align_nodes, title=f"{case.label}: curvature {rec['curvature_per_um']:+.2e} /µm")
        except ImportError as exc:
            say(f"[stomach2d] no figure: {exc}")
    atomic_write_json(d / "result.json", dict(rec, u=res.u, solve=res.summary()))


def run_study(study: str, params: Stomach2DParams = Stomach2DParams(), out_dir=None, plot: bool = True,
              progress=print, resume: bool = False, model: Stomach2DModel | None = None,
              opts: NewtonOptions = NewtonOptions()) -> list[dict]:
    """Run the cases of one study (or ``"all"``); with ``out_dir`` write the files of the module
    docstring, each atomically as it finishes."""
    if study == "all":
        return [r for s in STUDIES for r in run_study(s, params, out_dir, plot, progress, resume, model, opts)]
    cases = resolve_study(study)
    say = sayer(progress)
    if model is None:
        validate_params2d(params)
    if out_dir is not None:
        prepare_output_dir(out_dir)  # before the model is built and the cases solved
    model = model or Stomach2DModel(params)
    base = Path(out_dir) / study if out_dir is not None else None
    shape = (model.mesh.n_points, model.mesh.dim)

    def check(old, path):
        return None if _shape(old["u"]) == shape else f"{path}: 'u' has shape {_shape(old['u'])}, not {shape}"

    runner = Study("stomach2d", base, resume, RESUME_KEYS, say=progress, check=check,
                   inputs_of=lambda old: old.get("params"))
    tasks = [Task(case.name, params.to_dict(), case) for case in cases]
    stresses = {}  # case -> first principal stress per cell (E,) of its panel in the study figure

    def run_task(task: Task) -> dict:
        case = task.item
        rec, p, res = run_case(case, model, progress, opts)
        rec["study"] = study
        rec["params"] = params.to_dict()
        fields = solution_fields(p, res.u)  # once: the VTU, the figures
        stresses[case.name] = (res.u, fields["first_principal_stress"])
        if base is not None:
            _write_case(base / case.name, case, model, rec, res, fields, plot, say)
        return rec

    def after(recs):
        compare_with_thesis([r.values for r in recs])
        if base is not None:
            _write_study_summary(base, study, [r.values for r in recs])

    say(f"[stomach2d] study {study}: {STUDIES[study][0]} ({model.mesh.n_points * 2} DOFs, {model.mesh.cell_type})")
    done = runner.run(tasks, run_task, after)
    records = [r.values for r in done]
    if base is not None and plot and records:
        _plot_study(base, study, cases, done, model, stresses, say)
    for r in records:
        r.pop("u", None)
        r.pop("solve", None)
    return compare_with_thesis(records)


def _plot_study(base: Path, study: str, cases, done, model, stresses: dict, say) -> None:
    """The study figure: every case's deformed section, one colour scale (reused cases from
    their result's displacement)."""
    panels = []
    for case, r in zip(cases, done):
        if r.reused:
            u = np.asarray(r.values["u"])
            stresses[case.name] = (u, solution_fields(model.problem(case), u)["first_principal_stress"])
        u, s1 = stresses[case.name]
        panels.append(dict(mesh=model.mesh, u=u, values=s1, title=case.label, align=model.align_nodes))
    try:
        from jaxmorph.plot import plot_sections

        plot_sections(panels, base / f"{study}.png", title=STUDIES[study][0])
    except ImportError as exc:
        say(f"[stomach2d] no figure: {exc}")


COLUMNS_2D = ["study", "case", "label", "E_endoderm", "E_mesoderm", "curvature_per_um", "turning_angle_deg",
              "deflection_um", "left_wall_curvature_change", "right_wall_curvature_change", "endoderm_ratio",
              "mesoderm_ratio", "area_ratio", "max_principal_stress_Pa", "iterations", "seconds", "thesis",
              "section_bending", "agrees_section", "left_wall_bending", "agrees_left_wall"]


def summary_rows(records):
    """The summary's rows: :data:`COLUMNS_2D` of each record (width ratios flattened)."""
    out = []
    for r in records:
        row = {k: r.get(k) for k in COLUMNS_2D}
        row.update(endoderm_ratio=r["width_ratios"]["endoderm"], mesoderm_ratio=r["width_ratios"]["mesoderm"])
        out.append(row)
    return out


def _write_study_summary(base: Path, study: str, records: list[dict]) -> None:
    rows = summary_rows(records)
    atomic_write_json(base / "summary.json", dict(study=study, description=STUDIES[study][0], cases=rows))
    atomic_write_text(base / "summary.csv", csv_text(rows, COLUMNS_2D))


TABLE = Table([
    Column("study", 10, lambda r: r.get("study", ""), left=True),
    Column("case", 17, lambda r: r["case"], left=True),
    Column("κ sect 1/µm", 11, lambda r: f"{r['curvature_per_um']:+.3e}"),
    Column("turn°", 7, lambda r: f"{r['turning_angle_deg']:+.2f}"),
    Column("Δκ left", 8, lambda r: f"{100 * r['left_wall_curvature_change']:+.1f}%"),
    Column("endo L/R", 8, lambda r: f"{r['width_ratios']['endoderm']:.3f}"),
    Column("meso L/R", 8, lambda r: f"{r['width_ratios']['mesoderm']:.3f}"),
    Column("area", 6, lambda r: f"{r['area_ratio']:.3f}"),
    Column("σ1max", 7, lambda r: f"{r['max_principal_stress_Pa']:.2f}"),
    Column("thesis", 15, lambda r: str(r.get("thesis") or "-")),
    Column("sect", 4, lambda r: yes_no(r.get("agrees_section"))),
    Column("wall", 4, lambda r: yes_no(r.get("agrees_left_wall"))),
    Column("it", 3, lambda r: str(r["iterations"])),
])


def format_table(records: list[dict]) -> str:
    """The fixed-width table the command prints."""
    return TABLE.format(records)
