"""Targets and losses: measured width ratios (CSV), bending angles, target shapes.

Width-ratio CSV columns: ``stage, tissue, left_width, right_width[, left_sd, right_sd]`` (tissue
``endoderm`` or ``mesoderm``; widths in any one unit). Several rows of one tissue are averaged;
the ratio's standard deviation follows from first-order error propagation. The example file in
``inverse/data/`` is ILLUSTRATIVE (made up to show the format), not measured data.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError


@dataclass(frozen=True)
class Target:
    """One scalar target: metric name, value, standard deviation (weight 1/σ)."""

    metric: str
    value: float
    sigma: float = 1.0


def read_width_ratios(path, stage: str | None = None) -> list[Target]:
    """Targets ``endoderm_ratio`` / ``mesoderm_ratio`` from a width CSV (optionally one stage)."""
    rows = list(csv.DictReader(Path(path).read_text().splitlines()))
    need = {"stage", "tissue", "left_width", "right_width"}
    if not rows or not need <= set(rows[0]):
        raise ParameterError(f"{path}: need columns {sorted(need)} (+ optional left_sd, right_sd)")
    if stage is not None:
        rows = [r for r in rows if r["stage"].strip() == str(stage)]
        if not rows:
            raise ParameterError(f"{path}: no rows for stage {stage!r}")
    out = []
    for tissue in sorted({r["tissue"].strip().lower() for r in rows}):
        rs = [r for r in rows if r["tissue"].strip().lower() == tissue]
        L = np.array([float(r["left_width"]) for r in rs])
        R = np.array([float(r["right_width"]) for r in rs])
        if np.any(~(L > 0)) or np.any(~(R > 0)):
            raise ParameterError(f"{path}: widths of {tissue} must be > 0")
        ratio = float(np.mean(L / R))
        if "left_sd" in rs[0] and rs[0].get("left_sd") not in (None, ""):
            sl = np.array([float(r["left_sd"]) for r in rs])
            sr = np.array([float(r["right_sd"]) for r in rs])
            sig = float(np.sqrt(np.mean((L / R) ** 2 * ((sl / L) ** 2 + (sr / R) ** 2)) / len(rs)))
        else:
            sig = 1.0
        out.append(Target(f"{tissue}_ratio", ratio, sig))
    return out


def read_targets(path) -> list[Target]:
    """A CSV of ``metric,value[,sigma]`` rows, or a width-ratio CSV (detected by its columns)."""
    head = Path(path).read_text().splitlines()[0].lower()
    if "left_width" in head:
        return read_width_ratios(path)
    rows = list(csv.DictReader(Path(path).read_text().splitlines()))
    return [Target(r["metric"], float(r["value"]), float(r.get("sigma") or 1.0)) for r in rows]


def weighted_residuals(metrics: dict, targets: list[Target]):
    """``(m_i − t_i) / σ_i`` as a vector; unknown metric names raise."""
    res = []
    for t in targets:
        if t.metric not in metrics:
            raise ParameterError(f"target metric {t.metric!r} not produced by the model "
                                 f"(has {sorted(k for k in metrics if k != 'ok')})")
        res.append((metrics[t.metric] - t.value) / t.sigma)
    return jnp.stack(res)


def read_points(path) -> np.ndarray:
    """Target points from any meshio-readable surface mesh / point cloud, or a .csv/.txt of x,y[,z]."""
    p = Path(path)
    if p.suffix.lower() in (".csv", ".txt", ".xyz"):
        return np.loadtxt(p, delimiter="," if p.suffix.lower() == ".csv" else None, ndmin=2)
    import meshio

    return np.asarray(meshio.read(p).points, dtype=np.float64)


def chamfer(x, target):
    """Symmetric mean squared closest-point distance between point sets (n, d) and (m, d);
    differentiable in ``x`` (dense pairwise distances: fine for a few thousand points)."""
    x = jnp.asarray(x)
    target = jnp.asarray(target)[:, : x.shape[1]]
    d2 = jnp.sum((x[:, None, :] - target[None, :, :]) ** 2, axis=-1)
    return 0.5 * (jnp.mean(jnp.min(d2, axis=1)) + jnp.mean(jnp.min(d2, axis=0)))


def landmark_loss(x, indices, points):
    """Mean squared distance of the nodes ``indices`` from their landmark ``points``."""
    return jnp.mean(jnp.sum((jnp.asarray(x)[jnp.asarray(indices)] - jnp.asarray(points)) ** 2, axis=-1))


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
