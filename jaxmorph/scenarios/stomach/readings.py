"""The readings study (``jaxmorph stomach2d --study readings``): the thesis's four verdict rows of
Figs. 4.4-4.5 under each named choice of the 2D model, one factor at a time from the default.

A *reading* is a :class:`~jaxmorph.scenarios.stomach.params.Stomach2DParams` differing from the
default in one field (:data:`READINGS`), or in the layers' moduli of the four cases
(``E_layers``: Fig. 4.4 does not state them; the default is Fig. 4.3's control, 100/100 Pa).
Under each, the four growth cases the verdicts need are solved (left endoderm, both layers, left
mesoderm, left boundary layer; λ = 1.25) and classified
by :func:`verdicts` with :func:`~jaxmorph.scenarios.stomach.section2d.compare_with_thesis`, by
both measures (the section's turning angle, the left wall's convexity change). Writes per reading
``readings/<reading>/result.json`` (resumable, :class:`jaxmorph.study.Study`), and
``readings/summary.{json,csv}`` and ``readings/readings.png`` (the verdict map).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxmorph.io import atomic_write_json, atomic_write_text, prepare_output_dir
from jaxmorph.scenarios.stomach.params import Stomach2DParams, validate_params2d
from jaxmorph.scenarios.stomach.run2d import run_case
from jaxmorph.scenarios.stomach.section2d import STUDIES, Stomach2DModel, compare_with_thesis
from jaxmorph.study import Study, Task, csv_text, sayer

__all__ = ["READINGS", "CASE_FIELDS", "ROWS", "MEASURES", "verdicts", "run_readings", "format_map"]

#: one factor at a time from the default reading: (name, the fields it changes)
READINGS: list[tuple[str, dict]] = [
    ("default", {}),
    ("plane_stress", dict(plane="stress")),
    ("no_liver", dict(liver="absent")),
    ("liver_clamped", dict(liver_support="clamped")),
    ("liver_soft_10Pa", dict(E_liver=10.0)),
    ("liver_stiff_1000Pa", dict(E_liver=1000.0)),
    ("pins_right_lateral", dict(pins="right-lateral")),
    ("growth_circumferential", dict(growth_mode="circumferential")),
    ("growth_thickness", dict(growth_mode="thickness")),
    ("out_of_plane_growth", dict(out_of_plane_growth=True)),
    ("endoderm_20um", dict(t_endoderm=20.0)),
    ("endoderm_60um", dict(t_endoderm=60.0)),
    ("mesoderm_40um", dict(t_mesoderm=40.0)),
    # the moduli of Fig. 4.4's cases are not stated; the default is Fig. 4.3's control (100/100 Pa)
    ("moduli_100in_1000out", dict(E_layers=(100.0, 1000.0))),
    ("moduli_1000in_100out", dict(E_layers=(1000.0, 100.0))),
]
#: a reading's change that is not a field of Stomach2DParams: the cases' (endoderm, mesoderm) moduli (Pa)
CASE_FIELDS = ("E_layers",)

#: the verdict rows: (row, study, case) of :data:`~jaxmorph.scenarios.stomach.section2d.STUDIES`
ROWS: list[tuple[str, str, str]] = [("4.4 A", "location", "A_endoderm"), ("4.4 B", "location", "B_both"),
                                    ("4.4 C", "location", "C_mesoderm"), ("4.5 B", "domain", "B_boundary")]
#: the two measures of a case's curving and the record keys compare_with_thesis writes for them
MEASURES = {"section": ("turning_angle_deg", "agrees_section"),
            "left_wall": ("left_wall_curvature_change", "agrees_left_wall")}


def _cases():
    """The (study, case) pairs a reading solves: location's three and domain's boundary case."""
    return [("location", c) for c in STUDIES["location"][1]] + \
        [("domain", c) for c in STUDIES["domain"][1] if c.name == "B_boundary"]


def verdicts(measures: dict[str, dict[str, float]]) -> dict[str, dict[str, bool]]:
    """Which verdict rows hold, by each measure.

    ``measures[case]`` holds the case's ``turning_angle_deg`` (°) and
    ``left_wall_curvature_change`` (fraction) for the cases of :data:`ROWS`. Returns
    ``{row: {"section": bool, "left_wall": bool}}`` by the rule of
    :func:`~jaxmorph.scenarios.stomach.section2d.compare_with_thesis` (4.4 C "largest" is among
    the location study's three cases)."""
    recs = [dict(measures[c.name], study=s, case=c.name, thesis=c.thesis) for s, c in _cases()]
    by_case = {(r["study"], r["case"]): r for r in compare_with_thesis(recs)}
    return {row: {m: bool(by_case[(s, c)][key]) for m, (_, key) in MEASURES.items()} for row, s, c in ROWS}


def _reading_params(base: Stomach2DParams, changes: dict) -> Stomach2DParams:
    return dataclasses.replace(base, **{k: v for k, v in changes.items() if k not in CASE_FIELDS})


def _reading_cases(changes: dict):
    """The (study, case) pairs of :func:`_cases` with a reading's case-level changes applied."""
    E = changes.get("E_layers")
    return [(s, c if E is None else dataclasses.replace(c, E_endoderm=float(E[0]), E_mesoderm=float(E[1])))
            for s, c in _cases()]


RESUME_KEYS = {"reading": str, "params": dict, "converged": bool, "verdicts": dict, "measures": dict}


def run_readings(base: Stomach2DParams = Stomach2DParams(), out_dir=None, resume: bool = False,
                 plot: bool = True, progress=print, readings=None) -> list[dict]:
    """Solve the four verdict cases under each reading (default :data:`READINGS`) and classify
    them; with ``out_dir`` write the files of the module docstring. Returns one record per
    reading: ``reading``, ``changes``, ``measures[case]`` (° and fraction), ``verdicts``
    (:func:`verdicts`), ``all_hold`` per measure, ``seconds``."""
    readings = READINGS if readings is None else readings
    say = sayer(progress)
    for _, changes in readings:
        validate_params2d(_reading_params(base, changes))
    if out_dir is not None:
        prepare_output_dir(out_dir)
    folder = Path(out_dir) / "readings" if out_dir is not None else None
    runner = Study("stomach2d", folder, resume, RESUME_KEYS, say=progress, inputs_of=lambda old: old.get("params"))
    tasks = [Task(name, dict(_reading_params(base, ch).to_dict(), E_layers=ch.get("E_layers", (100.0, 100.0))),
                  (name, ch)) for name, ch in readings]

    def run_task(task: Task) -> dict:
        name, changes = task.item
        model = Stomach2DModel(_reading_params(base, changes))
        measures = {}
        for _, case in _reading_cases(changes):
            rec, _, _ = run_case(case, model, progress=None)
            measures[case.name] = {k: rec[k] for k in ("turning_angle_deg", "left_wall_curvature_change",
                                                       "curvature_per_um", "iterations")}
        v = verdicts(measures)
        out = dict(reading=name, changes=changes, params=task.inputs, measures=measures, verdicts=v,
                   all_hold={m: all(v[r][m] for r, _, _ in ROWS) for m in MEASURES}, converged=True)
        say(f"[stomach2d] reading {name}: " + ", ".join(
            f"{r} {'/'.join('y' if v[r][m] else 'n' for m in MEASURES)}" for r, _, _ in ROWS) + " (section/wall)")
        if folder is not None:
            atomic_write_json(folder / name / "result.json", out)
        return out

    def after(recs):
        if folder is not None:
            _write_summary(folder, [r.values for r in recs])

    done = [r.values for r in runner.run(tasks, run_task, after)]
    if folder is not None and plot and done:
        _plot_map(folder / "readings.png", done, say)
    return done


def summary_rows(records: list[dict]) -> list[dict]:
    """One flat row per reading: each row × measure verdict, and the turning angles (°)."""
    rows = []
    for r in records:
        row = dict(reading=r["reading"], changes=";".join(f"{k}={v}" for k, v in r["changes"].items()))
        for name, _, case in ROWS:
            row[f"{name} turn_deg"] = r["measures"][case]["turning_angle_deg"]
            for m in MEASURES:
                row[f"{name} {m}"] = r["verdicts"][name][m]
        row.update({f"all {m}": r["all_hold"][m] for m in MEASURES})
        rows.append(row)
    return rows


def _write_summary(folder: Path, records: list[dict]) -> None:
    rows = summary_rows(records)
    atomic_write_json(folder / "summary.json", dict(study="readings", rows=rows, records=records))
    atomic_write_text(folder / "summary.csv", csv_text(rows, list(rows[0])))


def format_map(records: list[dict]) -> str:
    """The verdict map as a fixed-width table: per reading and row, section/wall as y or n."""
    head = f"{'reading':24s}" + "".join(f"{name:>9s}" for name, _, _ in ROWS) + "   all"
    lines = [head, "-" * len(head)]
    for r in records:
        cells = "".join(f"{'/'.join('y' if r['verdicts'][n][m] else 'n' for m in MEASURES):>9s}" for n, _, _ in ROWS)
        lines.append(f"{r['reading']:24s}{cells}   {'/'.join('y' if r['all_hold'][m] else 'n' for m in MEASURES)}")
    return "\n".join(lines + ["(each cell: by section turning angle / by left-wall convexity)"])


def _plot_map(path: Path, records: list[dict], say) -> None:
    """A readings × (row, measure) grid: green where the thesis's verdict holds, red where not,
    each cell labelled with the case's turning angle (°) or wall convexity change (%)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        say(f"[stomach2d] no figure: {exc}")
        return
    cols = [(n, c, m) for n, _, c in ROWS for m in MEASURES]
    fig, ax = plt.subplots(figsize=(1.1 * len(cols) + 2.5, 0.42 * len(records) + 1.4))
    for i, r in enumerate(records):
        for j, (n, c, m) in enumerate(cols):
            val = r["measures"][c][MEASURES[m][0]]
            ax.add_patch(plt.Rectangle((j, i), 1, 1, color="#8fd18f" if r["verdicts"][n][m] else "#f09a9a"))
            ax.text(j + 0.5, i + 0.5, f"{val:+.1f}°" if m == "section" else f"{100 * val:+.0f}%", ha="center",
                    va="center", fontsize=7)
    ax.set_xlim(0, len(cols))
    ax.set_ylim(len(records), 0)
    ax.set_xticks([j + 0.5 for j in range(len(cols))], [f"{n}\n{m}" for n, _, m in cols], fontsize=7)
    ax.set_yticks([i + 0.5 for i in range(len(records))], [r["reading"] for r in records], fontsize=7)
    ax.set_title("stomach2d readings: thesis verdict holds (green) / fails (red)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
