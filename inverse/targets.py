"""Targets and losses: measured width ratios (CSV), bending angles, target shapes.

Width-ratio CSV columns: ``stage, tissue, left_width, right_width[, left_sd, right_sd]`` (tissue
``endoderm`` or ``mesoderm``; widths in any one unit). Several rows of one tissue are averaged;
the ratio's standard deviation follows from first-order error propagation. The example file in
``inverse/data/`` is ILLUSTRATIVE (made up to show the format), not measured data.

Metric CSV: ``metric,value[,sigma]`` (an empty sigma means 1). Shape targets
(:func:`read_shape`): a point cloud (.csv/.txt/.xyz of x,y[,z], optionally under a header row), a
surface or volume mesh (jaxmorph's VTU outputs give their deformed outer surface), or a segmented
3D mask; their distance to the model is :mod:`jaxmorph.inverse.shape`'s. Every reader validates its file completely —
before a model is built (:func:`load_target`) — and reports a problem as a ParameterError naming
the file, row, column and value.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.target_text import _EXPECTED, _is_number, _read_text
from jaxmorph.io.confined import input_file


@dataclass(frozen=True)
class Target:
    """One scalar target: metric name, value, standard deviation (weight 1/σ)."""

    metric: str
    value: float
    sigma: float = 1.0


_METRIC_COLUMNS = ("metric", "value", "sigma")
_WIDTH_COLUMNS = ("stage", "tissue", "left_width", "right_width", "left_sd", "right_sd")
_WIDTH_NEED = ("stage", "tissue", "left_width", "right_width")
_TISSUES = ("endoderm", "mesoderm")
def _csv_rows(path, text: str):
    """(header fields lower-cased, [(line number, fields)]) of a CSV; blank and ``#`` lines skipped."""
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        rows.append((lineno, [f.strip() for f in next(csv.reader([line]))]))
    header = [f.lower() for f in rows[0][1]]
    return header, rows[1:]


def _number(path, row: int, line: int, column: str, raw: str, *, positive: bool = False,
            nonneg: bool = False) -> float:
    """``raw`` as a finite float, else a ParameterError naming file, row, line, column and value."""
    where = f"{path}: row {row} (line {line}), column {column!r}"
    try:
        v = float(raw)
    except ValueError:
        raise ParameterError(f"{where}: {raw!r} is not a number") from None
    if not np.isfinite(v):
        raise ParameterError(f"{where}: {raw!r} is not finite")
    if positive and not v > 0:
        raise ParameterError(f"{where}: {raw!r} must be > 0")
    if nonneg and not v >= 0:
        raise ParameterError(f"{where}: {raw!r} must be ≥ 0")
    return v


def _check_header(path, header, allowed, need, what):
    unknown = [h for h in header if h not in allowed]
    missing = [h for h in need if h not in header]
    dup = sorted({h for h in header if header.count(h) > 1})
    if unknown or missing or dup:
        why = "; ".join(filter(None, [f"unexpected column(s) {unknown}" if unknown else "",
                                      f"missing column(s) {missing}" if missing else "",
                                      f"repeated column(s) {dup}" if dup else ""]))
        raise ParameterError(f"{what} file {path}: header {','.join(header)!r}: {why}; {_EXPECTED[what]}")


def read_width_ratios(path, stage: str | None = None) -> list[Target]:
    """Targets ``endoderm_ratio`` / ``mesoderm_ratio`` from a width CSV (optionally one stage).

    Every value is checked: a missing column, a width that is not a finite number > 0, a standard
    deviation that is not a finite number ≥ 0 (or given on some rows of a tissue only), an unknown
    tissue: a ParameterError naming the file, row and column."""
    header, rows = _csv_rows(path, _read_text(path, "width target"))
    _check_header(path, header, _WIDTH_COLUMNS, _WIDTH_NEED, "width target")
    if not rows:
        raise ParameterError(f"width target file {path}: has a header but no data rows")
    recs = []
    for i, (line, fields) in enumerate(rows, start=1):
        if len(fields) != len(header):
            raise ParameterError(f"{path}: row {i} (line {line}) has {len(fields)} fields, the header "
                                 f"{len(header)} ({','.join(header)})")
        r = dict(zip(header, fields))
        tissue = r["tissue"].lower()
        if tissue not in _TISSUES:
            raise ParameterError(f"{path}: row {i} (line {line}), column 'tissue': {r['tissue']!r} is "
                                 f"not one of {list(_TISSUES)}")
        rec = dict(row=i, line=line, stage=r["stage"], tissue=tissue,
                   L=_number(path, i, line, "left_width", r["left_width"], positive=True),
                   R=_number(path, i, line, "right_width", r["right_width"], positive=True))
        for c in ("left_sd", "right_sd"):
            raw = r.get(c, "")
            rec[c] = None if raw == "" else _number(path, i, line, c, raw, nonneg=True)
        recs.append(rec)
    if stage is not None:
        recs = [r for r in recs if r["stage"] == str(stage)]
        if not recs:
            raise ParameterError(f"{path}: no rows for stage {stage!r}")
    out = []
    for tissue in sorted({r["tissue"] for r in recs}):
        rs = [r for r in recs if r["tissue"] == tissue]
        L = np.array([r["L"] for r in rs])
        R = np.array([r["R"] for r in rs])
        ratio = float(np.mean(L / R))
        has_sd = [r["left_sd"] is not None and r["right_sd"] is not None for r in rs]
        if any(has_sd) and not all(has_sd):
            r = rs[has_sd.index(False)]
            raise ParameterError(f"{path}: row {r['row']} (line {r['line']}): {tissue} rows give "
                                 f"left_sd and right_sd on some rows only; give both on every row or on none")
        if all(has_sd):
            sl = np.array([r["left_sd"] for r in rs])
            sr = np.array([r["right_sd"] for r in rs])
            sig = float(np.sqrt(np.mean((L / R) ** 2 * ((sl / L) ** 2 + (sr / R) ** 2)) / len(rs)))
            if not sig > 0:
                raise ParameterError(f"{path}: the {tissue} standard deviations are all 0: the ratio's "
                                     f"sigma would be 0 (give sd > 0, or leave the sd columns empty for σ = 1)")
        else:
            sig = 1.0
        out.append(Target(f"{tissue}_ratio", ratio, sig))
    return out


def read_targets(path) -> list[Target]:
    """A CSV of ``metric,value[,sigma]`` rows, or a width-ratio CSV (detected by its columns).

    Validated before any model is built: the header must be metric,value[,sigma]; every value a
    finite number, every sigma a finite number > 0 (an empty sigma means 1); errors are
    ParameterErrors naming the file, row and column."""
    text = _read_text(path, "metric target")
    header, rows = _csv_rows(path, text)
    if "left_width" in header or "tissue" in header:
        return read_width_ratios(path)
    _check_header(path, header, _METRIC_COLUMNS, ("metric", "value"), "metric target")
    if not rows:
        raise ParameterError(f"metric target file {path}: has a header but no target rows")
    out = []
    for i, (line, fields) in enumerate(rows, start=1):
        if len(fields) > len(header) or len(fields) < 2:
            raise ParameterError(f"{path}: row {i} (line {line}) has {len(fields)} fields, the header "
                                 f"{len(header)} ({','.join(header)})")
        r = dict(zip(header, fields + [""] * (len(header) - len(fields))))
        if not r["metric"]:
            raise ParameterError(f"{path}: row {i} (line {line}), column 'metric': empty metric name")
        value = _number(path, i, line, "value", r["value"])
        sigma = 1.0 if r.get("sigma", "") == "" else _number(path, i, line, "sigma", r["sigma"], positive=True)
        out.append(Target(r["metric"], value, sigma))
    return out


def weighted_residuals(metrics: dict, targets: list[Target]):
    """``(m_i − t_i) / σ_i`` as a vector; unknown metric names raise."""
    res = []
    for t in targets:
        if t.metric not in metrics:
            raise ParameterError(f"target metric {t.metric!r} not produced by the model "
                                 f"(has {sorted(k for k in metrics if k != 'ok')})")
        res.append((metrics[t.metric] - t.value) / t.sigma)
    return jnp.stack(res)


def read_shape(path, dim: int | None = None, voxel_size=None):
    """A shape target file read and validated (:func:`jaxmorph.inverse.shape_files.read_shape`)."""
    from jaxmorph.inverse.shape_files import read_shape as _read

    return _read(path, dim, voxel_size)


def read_points(path, dim: int | None = None) -> np.ndarray:
    """The points (M, d) of a shape target file (:func:`read_shape`)."""
    return read_shape(path, dim).points


def load_target(path, dim: int | None = None, voxel_size=None):
    """``(kind, data, note)`` for a target file, validated (nothing is built or solved):
    ``("metrics", [Target], note)`` for a metric or width CSV, ``("shape", ShapeData, note)`` for a
    point cloud, mesh or mask (:func:`read_shape`). A .csv is told apart by its header:
    metric,value[,sigma]; stage,tissue,left_width,...; x,y[,z] or numbers (points); anything else
    is a ParameterError."""
    p = input_file(path, "target file")
    if p.suffix.lower() == ".csv":
        header, rows = _csv_rows(p, _read_text(p, "target"))
        if any(h in header for h in _WIDTH_NEED):
            t = read_width_ratios(p)
            return "metrics", t, f"{len(t)} width-ratio target(s) from {p.name}"
        if any(h in header for h in _METRIC_COLUMNS):
            t = read_targets(p)
            return "metrics", t, f"{len(t)} metric target(s) from {p.name}"
        if not (set(header) <= {"x", "y", "z"} or all(_is_number(h) for h in header)):
            raise ParameterError(f"target file {p}: header {','.join(header)!r} is none of metric,value[,sigma] "
                                 f"(metric targets), stage,tissue,left_width,right_width[,left_sd,right_sd] "
                                 f"(width ratios), x,y[,z] (a point cloud)")
    from jaxmorph.inverse.shape_files import read_shape

    data = read_shape(p, dim, voxel_size)
    return "shape", data, data.note


def target_table(targets: list[Target], metrics: dict, residuals) -> list[str]:
    """Lines of a per-target table: name, target value, fitted value, sigma, normalised residual
    (fitted − target)/sigma (``residuals``: the fit's weighted residual vector, in target order)."""
    res = list(np.asarray(residuals, dtype=float).ravel()) if residuals is not None else []
    w = max([len("target")] + [len(t.metric) for t in targets])
    lines = [f"{'target':<{w}}  {'value':>12}  {'fitted':>12}  {'sigma':>10}  {'(fit-value)/sigma':>17}"]
    for i, t in enumerate(targets):
        fitted = metrics.get(t.metric, float("nan"))
        r = res[i] if i < len(res) else (fitted - t.value) / t.sigma
        lines.append(f"{t.metric:<{w}}  {t.value:12.6g}  {fitted:12.6g}  {t.sigma:10.4g}  {r:17.3g}")
    return lines
