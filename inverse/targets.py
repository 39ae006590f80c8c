"""Targets and losses: measured width ratios (CSV), bending angles, target shapes.

Width-ratio CSV columns: ``stage, tissue, left_width, right_width[, left_sd, right_sd]`` (tissue
``endoderm`` or ``mesoderm``; widths in any one unit). Several rows of one tissue are averaged;
the ratio's standard deviation follows from first-order error propagation. The example file in
``inverse/data/`` is ILLUSTRATIVE (made up to show the format), not measured data.

Metric CSV: ``metric,value[,sigma]`` (an empty sigma means 1). Shape targets: a point cloud
(.csv/.txt/.xyz of x,y[,z], optionally under a header row) or a mesh; jaxmorph's VTU outputs give
their deformed outer surface (:func:`read_points`). Every reader validates its file completely —
before a model is built (:func:`load_target`) — and reports a problem as a ParameterError naming
the file, row, column and value.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.io.confined import input_file


@dataclass(frozen=True)
class Target:
    """One scalar target: metric name, value, standard deviation (weight 1/σ)."""

    metric: str
    value: float
    sigma: float = 1.0


def _read_text(path, what: str) -> str:
    """The text of a target file; a missing, unreadable or empty file is a ParameterError."""
    p = input_file(path, f"{what} file")  # a folder, pipe or device is refused before it is opened
    try:
        text = p.read_text()
    except UnicodeDecodeError as err:
        raise ParameterError(f"{what} file {p}: not a text file ({err})") from None
    except OSError as err:
        raise ParameterError(f"{what} file {p}: cannot be read ({err})") from None
    if not text.strip():
        raise ParameterError(f"{what} file {p}: is empty ({p.stat().st_size} bytes); "
                             f"{_EXPECTED.get(what, 'expected a header and data rows')}")
    return text


_METRIC_COLUMNS = ("metric", "value", "sigma")
_WIDTH_COLUMNS = ("stage", "tissue", "left_width", "right_width", "left_sd", "right_sd")
_WIDTH_NEED = ("stage", "tissue", "left_width", "right_width")
_TISSUES = ("endoderm", "mesoderm")
_EXPECTED = {
    "metric target": "expected a header metric,value[,sigma] and one row per target",
    "width target": "expected a header stage,tissue,left_width,right_width[,left_sd,right_sd] and data rows",
    "point cloud": "expected rows of x,y[,z] coordinates (optionally under an x,y,z header)",
    "target": "expected a metric CSV (metric,value[,sigma]), a width CSV "
              "(stage,tissue,left_width,right_width[,left_sd,right_sd]) or a point cloud / mesh",
}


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


_POINT_SUFFIXES = (".csv", ".txt", ".xyz")
#: meshio cell types that make a file a volume mesh: tetrahedra, or triangles in a plane
_VOLUME_3D = ("tetra10", "tetra")
_VOLUME_2D = ("triangle6", "triangle")


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _table_points(p: Path):
    """Rows of numbers from a .csv (commas) / .txt / .xyz (whitespace or commas); one non-numeric
    first row (a header such as ``x,y,z``) is skipped."""
    text = _read_text(p, "point cloud")
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = [s.strip() for s in line.split(",")] if p.suffix.lower() == ".csv" else line.replace(",", " ").split()
        rows.append((lineno, f))
    header = None
    if rows and not all(_is_number(s) for s in rows[0][1]):
        header = rows.pop(0)
    if not rows:
        raise ParameterError(f"point cloud file {p}: no coordinate rows"
                             + (f" under the header {','.join(header[1])!r}" if header else ""))
    ncol = len(rows[0][1])
    out = np.empty((len(rows), ncol))
    for i, (lineno, f) in enumerate(rows):
        if len(f) != ncol:
            raise ParameterError(f"point cloud file {p}: line {lineno} has {len(f)} columns, the first "
                                 f"coordinate row {ncol}")
        for j, s in enumerate(f):
            try:
                out[i, j] = float(s)
            except ValueError:
                col = header[1][j] if header and j < len(header[1]) else f"column {j + 1}"
                raise ParameterError(f"point cloud file {p}: line {lineno}, {col!r}: {s!r} is not a number") from None
    return out, f"{len(out)} points from {p.name}"


def _mesh_points(p: Path):
    """Points of a meshio-readable file: deformed (points + ``displacement``) when the file carries
    a displacement; of a volume mesh only the nodes of the outer boundary surface."""
    import meshio

    from jaxmorph.errors import MeshError
    from jaxmorph.mesh.topology import FROM_MESHIO, boundary_facets

    input_file(p, "shape target file")
    if p.stat().st_size == 0:
        raise ParameterError(f"shape target file {p}: is empty (0 bytes); {_EXPECTED['target']}")
    try:
        m = meshio.read(p)
    except (Exception, SystemExit) as err:  # meshio calls sys.exit on some malformed files
        raise ParameterError(f"shape target file {p}: cannot be read as a mesh or point cloud "
                             f"({type(err).__name__}: {err}); {_EXPECTED['target']}") from None
    ref = np.asarray(m.points, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[0] == 0 or ref.shape[1] not in (2, 3):
        raise ParameterError(f"shape target file {p}: points of shape {ref.shape}, expected (N, 2) or (N, 3)")
    planar = ref.shape[1] == 2 or bool(np.all(ref[:, 2] == 0))
    key = next((k for k in m.point_data if k.lower() == "displacement"), None)
    pts = ref.copy()
    if key is not None:
        d = np.asarray(m.point_data[key], dtype=np.float64)
        if d.ndim != 2 or d.shape[0] != len(ref) or d.shape[1] not in (2, 3):
            raise ParameterError(f"shape target file {p}: point data {key!r} of shape {d.shape}, "
                                 f"expected ({len(ref)}, 2 or 3)")
        if d.shape[1] > pts.shape[1]:
            pts = np.pad(pts, ((0, 0), (0, d.shape[1] - pts.shape[1])))
        pts[:, : d.shape[1]] += d
    types = [b.type for b in m.cells]
    vol = sorted({t for t in types if t in _VOLUME_3D or (planar and t in _VOLUME_2D)})
    if any(t in _VOLUME_3D for t in vol):
        vol = [t for t in vol if t in _VOLUME_3D]
    if not vol:  # a point cloud or a surface mesh: every point
        what = "deformed (points + displacement)" if key else "points"
        return (pts[:, :2] if planar and key is None else pts), f"{len(pts)} {what} from {p.name}"
    if len(vol) > 1:
        raise ParameterError(f"shape target file {p}: mixes cell types {vol}; give one cell type")
    if key is None:
        raise ParameterError(f"shape target file {p}: is a volume mesh ({len(ref)} nodes, {vol[0]} cells) in its "
                             f"reference configuration (no 'displacement' point data); give a deformed surface "
                             f"or point cloud (e.g. a VTU written by jaxmorph, which carries the displacement)")
    cells = np.concatenate([np.asarray(b.data) for b in m.cells if b.type == vol[0]]).astype(np.int64)
    nodes, how = None, "whole boundary (no 'outer' facet set in the file)"
    if "facet:outer" in m.point_data:  # jaxmorph's solution files flag the facet-set nodes
        nodes, how = np.nonzero(np.asarray(m.point_data["facet:outer"]).ravel() > 0)[0], "'outer' facet set"
    elif any(k == "facet_set" or k.startswith("facet:") for k in m.cell_data):
        from jaxmorph.mesh import read_mesh

        try:
            mesh = read_mesh(p)
        except MeshError as err:
            raise ParameterError(f"shape target file {p}: {err}") from None
        if "outer" in mesh.facets:
            used = np.zeros(len(ref), dtype=bool)
            used[cells.ravel()] = True  # read_mesh drops the points no cell uses: map its indices back
            nodes, how = np.nonzero(used)[0][np.unique(np.asarray(mesh.facets["outer"]))], "'outer' facet set"
    if nodes is None:
        try:
            fac, _, _ = boundary_facets(cells, FROM_MESHIO[vol[0]])
        except MeshError as err:
            raise ParameterError(f"shape target file {p}: {err}") from None
        nodes = np.unique(fac)
    pts = pts[nodes]
    return (pts[:, :2] if planar else pts), (f"{len(nodes)} deformed nodes of the {how} of the volume mesh "
                                             f"{p.name} ({len(ref)} nodes)")


def _read_points(path, dim: int | None = None):
    p = Path(path)
    if p.suffix.lower() in _POINT_SUFFIXES:
        pts, note = _table_points(p)
    else:
        pts, note = _mesh_points(p)
    if pts.shape[1] < (dim or 2):
        raise ParameterError(f"shape target file {p}: {pts.shape[1]} coordinate column(s), need at least "
                             f"{dim or 2} (x,y{',z' if (dim or 2) == 3 else ''})")
    if pts.shape[1] > 3:
        raise ParameterError(f"shape target file {p}: {pts.shape[1]} coordinate columns, expected x,y[,z]")
    bad = np.nonzero(~np.all(np.isfinite(pts), axis=1))[0]
    if bad.size:
        raise ParameterError(f"shape target file {p}: point {int(bad[0])} has a non-finite coordinate "
                             f"{pts[bad[0]].tolist()} ({bad.size} such points)")
    if dim == 2 and pts.shape[1] == 3:
        if np.any(pts[:, 2] != 0):
            raise ParameterError(f"shape target file {p}: 3D points (z ≠ 0) for a 2D model")
        pts = pts[:, :2]
    return np.ascontiguousarray(pts), note


def read_points(path, dim: int | None = None) -> np.ndarray:
    """Target points (n, d) from a point cloud (.csv / .txt / .xyz of x,y[,z], an optional header
    row) or a meshio-readable mesh.

    A mesh with a ``displacement`` point field (jaxmorph's VTU outputs) gives its DEFORMED points;
    of a volume mesh (tetrahedra, or planar triangles) only the nodes of the outer surface are
    kept: the ``outer`` facet set of a jaxmorph mesh file, else the boundary facets (used by one
    cell). A volume mesh without a displacement is its reference configuration, not a shape
    target: refused. ``dim``: the model's dimension (fewer columns, or z ≠ 0 for 2D, refused).
    Non-finite coordinates and unreadable files are ParameterErrors naming the file."""
    return _read_points(path, dim)[0]


def load_target(path, dim: int | None = None):
    """``(kind, data, note)`` for a target file, validated (nothing is built or solved):
    ``("metrics", [Target], note)`` for a metric or width CSV, ``("shape", points, note)`` for a
    point cloud or mesh. A .csv is told apart by its header: metric,value[,sigma]; stage,tissue,
    left_width,...; x,y[,z] or numbers (points); anything else is a ParameterError."""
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
    pts, note = _read_points(p, dim)
    return "shape", pts, note


def chamfer(x, target):
    """Symmetric mean squared closest-point distance between point sets (n, d) and (m, d);
    differentiable in ``x`` (dense pairwise distances: fine for a few thousand points)."""
    x = jnp.asarray(x)
    target = jnp.asarray(target)[:, : x.shape[1]]
    d2 = jnp.sum((x[:, None, :] - target[None, :, :]) ** 2, axis=-1)
    return 0.5 * (jnp.mean(jnp.min(d2, axis=1)) + jnp.mean(jnp.min(d2, axis=0)))


def chamfer_residuals(x, target):
    """Closest-point distances both ways, scaled so that ½‖r‖² equals :func:`chamfer`
    (a residual vector for Gauss–Newton)."""
    x = jnp.asarray(x)
    target = jnp.asarray(target)[:, : x.shape[1]]
    d2 = jnp.sum((x[:, None, :] - target[None, :, :]) ** 2, axis=-1)
    # sqrt of a min of squares is smooth away from ties; the floor keeps its gradient finite
    a = jnp.sqrt(jnp.min(d2, axis=1) + 1e-300) / jnp.sqrt(x.shape[0])
    b = jnp.sqrt(jnp.min(d2, axis=0) + 1e-300) / jnp.sqrt(target.shape[0])
    return jnp.concatenate([a, b])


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


def shape_summary(n_model: int, n_target: int, residuals) -> list[str]:
    """Lines summarising a shape fit from its Chamfer residuals (:func:`chamfer_residuals` of
    ``n_model`` model surface nodes and ``n_target`` target points): RMS and largest closest-point
    distance, each way."""
    r = np.asarray(residuals, dtype=float).ravel()
    a, b = r[:n_model], r[n_model:]
    out = [f"shape target: {n_target} points; model surface: {n_model} nodes"]
    for what, v, n in (("model -> target", a, n_model), ("target -> model", b, n_target)):
        if v.size and np.all(np.isfinite(v)):
            out.append(f"  {what}: RMS distance {np.sqrt(np.sum(v ** 2)):.4g}, max {np.max(v) * np.sqrt(n):.4g}")
        else:
            out.append(f"  {what}: distances not available (non-finite residuals)")
    return out
