"""Shape targets: distances between the model's deformed outer surface and a measured surface that
shares neither its sampling nor its pose.

Distances (``distance=``):

* ``"surface"`` (the default): the distance from each target point to the model's surface — the
  quadratic facets subdivided into flat triangles (:mod:`jaxmorph.mesh.surface`), the exact
  point-to-triangle (2D: point-to-segment) distance to the nearest of them. At the true shape every
  distance is zero (up to the subdivision's chord error, ~h²κ/(8k²)) whatever the two samplings,
  so the minimum is unbiased; a mesh target's points are weighted by their share of its area
  (a surface integral, independent of the target's density), a point cloud's equally. A target
  that covers only part of the organ is compared where it is. Candidates (the K triangles with
  the nearest centroids) are found on the host by a k-d tree; the distance to them is traced,
  so the residuals are differentiable and jit-compiled, and memory is bounded by K per point.
* ``"varifold"``: the squared kernel distance between the two surfaces as unoriented varifolds
  (Charon & Trouvé 2013; Kaltenmark, Charlier & Charon 2017): Gaussian kernel of width
  ``kernel_width`` (default 5 % of the target's size) on positions, (n·m)² on unit normals,
  relative to the target's own norm. No correspondences, tolerates holes, needs triangles on both
  sides (a mesh target); one scalar, fitted by L-BFGS.
* ``"chamfer"``: mean squared closest-point distances between the model's surface nodes and the
  target points, both ways. Kept for comparison: its minimum depends on the two densities.

Why ``surface`` is the default, measured (``benchmarks/bench_shape.py``, coarse stomach, a target
made on the fine mesh): it recovers λ to 0.14 % in 9 solves at any of three target densities
(1,000–16,000 points; spread 0.016 %); the varifold is as accurate but needs 62 solves and 20× the
time (one scalar residual: L-BFGS, and a dense kernel sum); Chamfer is 2 % off after 53 solves.

Pose (``align=``): ``"rigid"`` fits a rotation and a translation of the target into the model's
frame jointly with the growth parameters, ``"similarity"`` a scale as well; ``"none"`` takes the
target as given. Where the model is a part cut by symmetry planes (:attr:`Model.symmetry_planes`),
its surface is mirrored across the planes the target crosses (``mirror="auto"``), so that a
whole-organ target fits a half model; a target of the half alone is compared with the half.

Noise: with ``sigma`` (a length, the per-point measurement error) the residuals are distances over
σ and their squares sum to χ²; without it, σ is estimated from the residuals at the fit
(Σ w d² / (M − P)) and the reported standard deviations use that estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.distance import (chamfer, chamfer_residuals, point_simplex_sqdist, sample_surface,
                                       surface_sqdist, varifold_sqdist)
from jaxmorph.inverse.pose import pose_labels, pose_transform, transform_report
from jaxmorph.mesh.surface import SurfaceMap, simplex_measures, surface_map

__all__ = ["ShapeData", "ShapeResidual", "shape_data", "shape_residual", "point_simplex_sqdist", "chamfer",
           "chamfer_residuals", "surface_sqdist", "varifold_sqdist", "sample_surface", "transform_report",
           "pose_labels", "DISTANCES", "ALIGNS"]

DISTANCES = ("surface", "varifold", "chamfer")
ALIGNS = ("none", "rigid", "similarity")


# -- targets ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ShapeData:
    """A shape target: points (M, d), per-point weights (M,) (mean 1: area shares of a mesh target,
    1 for a point cloud) and, for a mesh target, its flat simplices (T, d, d) (triangles in 3D,
    segments in 2D) in the target's own frame and units."""

    points: np.ndarray
    weights: np.ndarray
    simplices: np.ndarray | None = None
    note: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    def digest(self) -> str:
        import hashlib

        h = hashlib.sha1(np.ascontiguousarray(self.points).tobytes())
        h.update(np.ascontiguousarray(self.weights).tobytes())
        if self.simplices is not None:
            h.update(np.ascontiguousarray(self.simplices).tobytes())
        return h.hexdigest()


def shape_data(points, simplices=None, note: str = "", source: str = "shape target") -> ShapeData:
    """A validated :class:`ShapeData` of ``points`` (M, d) and optional flat ``simplices``
    (T, d, d) whose vertices the points are (area-weighted). Refused with a ParameterError naming
    ``source``: non-finite coordinates, fewer than d + 1 points, a flat or degenerate cloud (all
    points on a plane in 3D, on a line in 2D, or one point), simplices of zero total measure."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ParameterError(f"{source}: points of shape {pts.shape}, expected (M, 2) or (M, 3)")
    bad = np.nonzero(~np.all(np.isfinite(pts), axis=1))[0]
    if bad.size:
        raise ParameterError(f"{source}: point {int(bad[0])} has a non-finite coordinate {pts[bad[0]].tolist()} "
                             f"({bad.size} such points)")
    d = pts.shape[1]
    if len(pts) < d + 1:
        raise ParameterError(f"{source}: {len(pts)} point(s); a {d}D shape needs at least {d + 1}")
    c = pts - pts.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if not s[0] > 0:
        raise ParameterError(f"{source}: all {len(pts)} points coincide at {pts[0].tolist()}: not a shape")
    if s[-1] <= 1e-6 * s[0]:
        what = "a plane" if d == 3 else "a line"
        raise ParameterError(f"{source}: the {len(pts)} points lie on {what} (spread {s[-1] / s[0]:.1e} of the "
                             f"largest across it): a flat or degenerate cloud, not a {d}D surface")
    if simplices is None:
        w = np.ones(len(pts))
        tri = None
    else:
        tri = np.ascontiguousarray(np.asarray(simplices, dtype=np.float64))
        meas, _ = simplex_measures(tri)
        if not np.all(np.isfinite(meas)) or not meas.sum() > 0:
            raise ParameterError(f"{source}: its surface cells have zero total {'area' if d == 3 else 'length'}")
        w = np.asarray(_vertex_weights(pts, tri, meas))
    w = w / w.mean()
    return ShapeData(pts, w, tri, note)


def _vertex_weights(pts, tri, meas):
    """Each point's share of the simplices' measure (lumped: 1/(d) of each simplex it is a vertex
    of); the points are matched to simplex vertices by coordinates."""
    from scipy.spatial import cKDTree

    tree = cKDTree(pts)
    v = tri.reshape(-1, tri.shape[-1])
    dist, idx = tree.query(v)
    w = np.zeros(len(pts))
    np.add.at(w, idx, np.repeat(meas / tri.shape[1], tri.shape[1]))
    if not np.all(w > 0):  # points that are no simplex's vertex (a cloud given with a mesh): equal share
        w = np.where(w > 0, w, np.mean(w[w > 0]))
    return w


# -- the residual ----------------------------------------------------------------------------------
def _mirror(s, planes):
    out = [s]
    for o, n in planes:
        o = jnp.asarray(o, jnp.float64)
        n = jnp.asarray(n, jnp.float64) / jnp.linalg.norm(jnp.asarray(n, jnp.float64))
        out += [x - 2 * jnp.sum((x - o) * n, axis=-1, keepdims=True) * n for x in out]
    return jnp.concatenate(out, axis=0)


class ShapeResidual:
    """``(theta, u, e) -> residuals`` of a shape target (module docstring): ``e`` holds the pose
    coordinates (:func:`pose_labels`). Attributes used by the fit: ``n_extra``, ``extra_labels``,
    ``extra_start`` (the identity pose), ``floor`` (the loss at which a fit is exact),
    ``resolution`` (a loss change below it is noise), ``sigma`` and ``sigma_given``."""

    def __init__(self, model, data: ShapeData, distance: str = "surface", align: str = "none",
                 sigma: float | None = None, mirror: bool | str | None = "auto", subdivision: int | None = None,
                 kernel_width: float | None = None):
        if distance not in DISTANCES:
            raise ParameterError(f"unknown shape distance {distance!r}; use one of {', '.join(DISTANCES)}")
        if align not in ALIGNS:
            raise ParameterError(f"unknown --align {align!r}; use one of {', '.join(ALIGNS)}")
        facets, ftype = model.surface_facets if model.surface_facets is not None else (None, None)
        if facets is None:
            raise ParameterError(f"a shape target needs a model with an outer surface; {type(model).__name__} has none")
        dim = int(np.asarray(model.setup.base.points).shape[1])
        if data.dim != dim:
            raise ParameterError(f"the shape target has {data.dim}D points, the model is {dim}D")
        if sigma is not None and not (np.isfinite(sigma) and sigma > 0):
            raise ParameterError(f"--sigma must be a finite length > 0, got {sigma}")
        if distance == "varifold" and data.simplices is None:
            raise ParameterError("the varifold distance needs a target mesh (triangles / segments); "
                                 "this target is a point cloud: use --distance surface")
        self.model, self.data, self.distance, self.align = model, data, distance, align
        self.dim = dim
        self.surface: SurfaceMap = surface_map(facets, ftype, subdivision)
        size = float(np.linalg.norm(np.ptp(data.points, axis=0)))
        self.size = size
        self.pose_length = 0.1 * size
        if mirror not in (None, True, False, "auto", "on", "off"):
            raise ParameterError(f"mirror must be 'auto', 'on' or 'off', got {mirror!r}")
        self.planes = self._planes(model, data, facets, mirror)
        self.sigma_given = sigma is not None
        # without a measurement error the residuals are in units of 1e-3 of the target's size; σ
        # is then estimated at the fit
        self.sigma = float(sigma) if sigma is not None else 1e-3 * size
        self.kernel_width = float(kernel_width) if kernel_width else 0.05 * size
        self.center = np.average(data.points, axis=0, weights=data.weights)
        self.extra_labels = pose_labels(dim, align)
        self.n_extra = len(self.extra_labels)
        self.extra_start = np.zeros(self.n_extra)
        self.floor = 0.5 * (1e-9 * size / self.sigma) ** 2 * len(data.points)
        self.resolution = 1e-3 if self.sigma_given else None
        self.estimate_sigma = not self.sigma_given and distance != "varifold"
        self.nodes = self.surface.nodes
        self.n_nodes = len(self.nodes)
        # the same surface on the surface nodes alone (numbered 0..n_s-1)
        self.local = SurfaceMap(np.searchsorted(self.nodes, self.surface.facets), self.surface.weights,
                                self.surface.local, self.surface.facet_type, self.surface.k)

    @staticmethod
    def _planes(model, data: ShapeData, facets, mirror) -> tuple:
        """The symmetry planes to mirror across: all of the model's (``on``), none (``off``), or
        (``auto``) those the target crosses — more than a tenth of its weight on the far side of
        the plane from the model (beyond 2 % of the target's size). A target of the half alone is
        then compared with the half: mirrored, a half tube could turn about its axis onto the
        other half unseen."""
        planes = tuple(model.symmetry_planes)
        if mirror in (False, "off") or not planes:
            return ()
        if mirror in (True, "on"):
            return planes
        X = np.asarray(model.setup.base.points)[np.unique(facets)]
        size = float(np.linalg.norm(np.ptp(data.points, axis=0)))
        keep = []
        for o, n in planes:
            o, n = np.asarray(o, float), np.asarray(n, float) / np.linalg.norm(n)
            side = np.sign(np.median((X - o) @ n)) or 1.0
            far = side * ((data.points - o) @ n) < -0.02 * size
            if np.sum(data.weights[far]) > 0.1 * np.sum(data.weights):
                keep.append((tuple(o.tolist()), tuple(n.tolist())))
        return tuple(keep)

    # the residual in two parts: the model's surface nodes (through the equilibrium: compiled once
    # per model and parameters, whatever the target), then the distance to the target (a small
    # program per target). The fit's Jacobian is their chain (WarmResidual).
    @property
    def feature_key(self):
        """What :meth:`features` depends on besides theta and u (its compiled programs are shared
        by every target with the same key)."""
        return ("surface-nodes", self.nodes.tobytes())

    def features(self, theta, u, model=None):
        """The deformed surface nodes (n_s, d) at the equilibrium ``u``, differentiable in theta
        through the implicit tangent (``model``: this residual's model, or one of the same set-up)."""
        m = self.model if model is None else model
        return m.deformed(theta, m.equilibrium_at(theta, u))[self.nodes]

    def surface_simplices(self, xs, mirrored: bool = True):
        """Flat simplices of the model's surface from its nodes ``xs`` (:meth:`features`)."""
        s = self.local.simplices(xs)
        return _mirror(s, self.planes) if (mirrored and self.planes) else s

    def from_features(self, xs, e):
        """The residuals from the surface nodes ``xs`` and the pose coordinates ``e``."""
        p, s = self.target_points(e)
        sig = self.sigma * s  # the measurement error is in the target's units
        if self.distance == "varifold":
            # relative to the target's own norm: a dimensionless residual of order one
            d2, t2 = varifold_sqdist(self.surface_simplices(xs), self.target_simplices(e), self.kernel_width, True)
            return jnp.sqrt(2 * jnp.maximum(d2, 0.0) / t2 + 1e-30)[None]
        if self.distance == "chamfer":
            x = _mirror(xs[:, None, :], self.planes)[:, 0, :] if self.planes else xs
            return chamfer_residuals(x, p) * np.sqrt(len(self.data.points)) / sig
        d2 = surface_sqdist(p, self.surface_simplices(xs))
        # √w·√(d² + tiny): the gradient stays finite at an exact fit
        return jnp.sqrt(jnp.asarray(self.data.weights)) * jnp.sqrt(d2 + (1e-12 * self.size) ** 2) / sig

    def target_points(self, e):
        R, t, s = pose_transform(jnp.asarray(e), self.dim, self.align, self.center, self.pose_length)
        c = jnp.asarray(self.center)
        return s * (jnp.asarray(self.data.points) - c) @ R.T + c + t, s

    def target_simplices(self, e):
        R, t, s = pose_transform(jnp.asarray(e), self.dim, self.align, self.center, self.pose_length)
        c = jnp.asarray(self.center)
        return s * (jnp.asarray(self.data.simplices) - c) @ R.T + c + t

    def __call__(self, theta, u, e=None):
        e = jnp.zeros(0) if e is None else e
        return self.from_features(self.features(theta, u), e)

    def translation_start(self, theta, u) -> np.ndarray:
        """Pose coordinates that match the target's centroid with the (mirrored) model surface's
        area-weighted centroid, no rotation: a second start for the pose when the target is offset."""
        s = self.surface_simplices(self.model.deformed(theta, u)[self.nodes])
        a, _ = simplex_measures(s)
        cm = np.asarray(jnp.sum(a[:, None] * jnp.mean(s, axis=1), axis=0) / jnp.sum(a))
        e = np.zeros(self.n_extra)
        nr = 3 if self.dim == 3 else 1
        e[nr:nr + self.dim] = (cm - self.center) / self.pose_length
        return e

    # reports (numpy, after the fit)
    def distances(self, theta, u, e) -> dict:
        """Distances at a fit: target → model (per target point) and model → target (per model
        surface vertex, unmirrored), in the target's length unit."""
        from scipy.spatial import cKDTree

        e = jnp.asarray(e)
        p, s = self.target_points(e)
        s = float(s)
        xs = self.model.deformed(theta, u)[self.nodes]
        t2m = np.sqrt(np.asarray(surface_sqdist(p, self.surface_simplices(xs)))) / s
        verts, cells = self.local.mesh_arrays(xs)
        if self.data.simplices is not None:
            m2t = np.sqrt(np.asarray(surface_sqdist(jnp.asarray(verts), self.target_simplices(e)))) / s
        else:
            m2t = cKDTree(np.asarray(p)).query(verts)[0] / s
        w = self.data.weights
        return dict(target_to_model=t2m, model_to_target=m2t, surface_points=verts, surface_cells=cells,
                    target_in_model_frame=np.asarray(p),
                    summary=dict(target_to_model=dict(rms=float(np.sqrt(np.average(t2m ** 2, weights=w))),
                                                      max=float(t2m.max()), n=int(t2m.size)),
                                 model_to_target=dict(rms=float(np.sqrt(np.mean(m2t ** 2))), max=float(m2t.max()),
                                                      n=int(m2t.size),
                                                      note="unmirrored model surface; to the target's "
                                                           + ("surface" if self.data.simplices is not None
                                                              else "nearest point"))))

    def sigma_estimate(self, residuals, n_params: int) -> float | None:
        """σ̂ (length) from the residuals at the fit: √(Σ w d² / (M − P))."""
        r = np.asarray(residuals, dtype=float)
        dof = max(r.size - n_params, 1)
        return float(self.sigma * np.sqrt(np.sum(r ** 2) / dof)) if np.all(np.isfinite(r)) else None


def shape_residual(model, data: ShapeData, **options) -> ShapeResidual:
    """The :class:`ShapeResidual` of ``data`` on ``model``, kept with the model's set-up so that
    a second fit to the same target and options reuses its compiled programs."""
    memo = model.setup.memo.setdefault("shape_residuals", {})
    defaults = tuple((k, np.asarray(v).tobytes()) for k, v in model.values.items())
    key = (data.digest(), tuple(sorted(options.items())), defaults)
    if key not in memo:
        memo[key] = ShapeResidual(model, data, **options)
    return memo[key]
