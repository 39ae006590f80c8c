"""Shape metrics of the bending stomach, as pure JAX functions of the deformed coordinates.

Every metric is a function of ``x`` (N, dim), the deformed nodal positions, with the node and
cell selections precomputed once in numpy (:func:`tube_metrics`, :func:`section_metrics`), so
that ``jax.grad`` / ``jax.jacfwd`` of a metric with respect to ``x`` — and through the implicit
equilibrium ``x(θ)`` with respect to growth parameters — works.

Sign convention ("positive = the biologically anticipated direction"): the stomach's LEFT wall
becomes the convex greater curvature. With the model's left side at negative ``lateral``
coordinate (x < 0), a positive bending angle / curvature means the tube turns toward +x (the
centre of curvature lies on the right, the left wall is convex); negative means it turns toward
its left side (left wall concave).

Measures
    * ``bending_angle`` (3D tube): the rotation of the anterior end cross-section relative to the
      posterior one in the (lateral, axial) plane, from least-squares fits of the deformed end-face
      nodes — for a tube whose sections stay plane, the total turning angle of its centreline.
    * ``curvature`` / ``turning_angle``: a parabola fitted to the centreline in the frame of its
      chord; the curvature at the chord midpoint and the turning angle between its two ends.
    * ``deflection``: lateral offset of the centreline's middle from its chord (signed, positive
      toward the left = bowing of the convex left wall) — in length units.
    * ``widths``: lengths of material lines across each wall layer at the lateral-most points of a
      station (the left/right endoderm and mesoderm widths of Davis et al. 2017), and the
      left/right ``width ratios``.
    * ``volume_ratio``: deformed / reference volume (area in plane strain), total and per region.
    * ``max_principal_stress``: the largest cell-mean first principal Cauchy stress
      (:func:`jaxmorph.fields.max_principal_stress`).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.elements import element_geometry
from jaxmorph.elements.linalg3 import det3
from jaxmorph.errors import MeshError
from jaxmorph.fields import max_principal_stress
from jaxmorph.mesh import Mesh

__all__ = [
    "BendingMetrics",
    "centreline_fit",
    "face_tilt",
    "tube_metrics",
    "section_metrics",
]


# ----------------------------------------------------------------------------------------------
# pure functions on point sets
# ----------------------------------------------------------------------------------------------
def centreline_fit(P):
    """Parabola fit of an ordered planar curve ``P`` (K, 2) = (lateral, axial) coordinates.

    In the chord frame (s along first → last point, h along the chord's +lateral normal) fits
    ``h = c0 + c1 s + c2 s²``. Returns dict(curvature = signed curvature at the chord midpoint,
    turning_angle = atan h'(L) − atan h'(0) (radians), deflection = −(h at the midpoint) i.e. the
    bow toward −lateral, length = chord length, arc_length = polyline length). Positive values:
    the curve bends toward +lateral (centre of curvature on the + side).
    """
    P = jnp.asarray(P)
    d = P[-1] - P[0]
    L = jnp.linalg.norm(d)
    t = d / L
    n = jnp.array([t[1], -t[0]])  # +lateral normal of the chord (t = (0, 1) -> n = (1, 0))
    Q = P - P[0]
    s = Q @ t
    h = Q @ n
    sn = s / L  # scaled for conditioning
    A = jnp.stack([jnp.ones_like(sn), sn, sn**2], axis=1)
    coef = jnp.linalg.solve(A.T @ A, A.T @ h)
    c0, c1, c2 = coef[0], coef[1] / L, coef[2] / L**2
    sm = 0.5 * L
    slope_mid = c1 + 2 * c2 * sm
    curvature = 2 * c2 / (1 + slope_mid**2) ** 1.5
    turning = jnp.arctan(c1 + 2 * c2 * L) - jnp.arctan(c1)
    deflection = -(c0 + c1 * sm + c2 * sm**2)
    arc = jnp.sum(jnp.linalg.norm(jnp.diff(P, axis=0), axis=1))
    return dict(curvature=curvature, turning_angle=turning, deflection=deflection, length=L, arc_length=arc)


def face_tilt(Pf):
    """Tilt angle (radians) of a face's nodes ``Pf`` (n, 2) = (lateral, axial): the rotation of
    the face normal from +axial toward +lateral, from the least-squares slope d(axial)/d(lateral)."""
    Pf = jnp.asarray(Pf)
    c = Pf - jnp.mean(Pf, axis=0)
    slope = jnp.sum(c[:, 0] * c[:, 1]) / jnp.sum(c[:, 0] ** 2)
    return jnp.arctan(-slope)


# ----------------------------------------------------------------------------------------------
# the metric bundle
# ----------------------------------------------------------------------------------------------
class BendingMetrics(eqx.Module):
    """Precomputed selections for the bending and wall metrics of one mesh.

    Fields (arrays are pytree leaves, names static):
        cl_idx, cl_w: (K, M) node indices and weights (rows sum to 1) of the K centreline points.
        face0, face1: node indices of the posterior / anterior end faces (empty in 2D sections).
        wall_inner, wall_outer: (n_walls, P) node-index pairs of the material lines across each wall.
        cells, dNdX, wdet, region_w: for volumes (degree-4 quadrature; region_w (n_regions, E)).
    """

    cl_idx: jnp.ndarray
    cl_w: jnp.ndarray
    face0: jnp.ndarray
    face1: jnp.ndarray
    wall_inner: jnp.ndarray
    wall_outer: jnp.ndarray
    cells: jnp.ndarray
    dNdX: jnp.ndarray
    wdet: jnp.ndarray
    region_w: jnp.ndarray
    arc_idx: jnp.ndarray  # (n_arcs, K) ordered boundary nodes of walls whose own curvature is measured
    arc_sign: jnp.ndarray  # (n_arcs,) +1 where the +lateral side is the wall's inside
    lateral: int = eqx.field(static=True)
    axial: int = eqx.field(static=True)
    wall_names: tuple = eqx.field(static=True)
    ratio_pairs: tuple = eqx.field(static=True)  # ((name, left wall, right wall), ...)
    region_names: tuple = eqx.field(static=True)
    arc_names: tuple = eqx.field(static=True, default=())

    # -- centreline ------------------------------------------------------------------------
    def centreline(self, x):
        """(K, 2) centreline points in (lateral, axial) coordinates."""
        x = device_array(x)
        P = jnp.einsum("km,kmd->kd", self.cl_w, x[self.cl_idx])
        return jnp.stack([P[:, self.lateral], P[:, self.axial]], axis=1)

    def centreline_fit(self, x):
        return centreline_fit(self.centreline(x))

    def curvature(self, x):
        """Signed centreline curvature (1/length) at the middle; > 0 = anticipated direction."""
        return self.centreline_fit(x)["curvature"]

    def turning_angle(self, x):
        """Signed turning angle (radians) of the fitted centreline between its ends."""
        return self.centreline_fit(x)["turning_angle"]

    def bending_angle(self, x):
        """Signed bending angle (radians): the end-face rotation (3D tube) if end faces are
        known, else the fitted centreline's turning angle."""
        if self.face0.shape[0] == 0:
            return self.turning_angle(x)
        x = device_array(x)
        pick = lambda idx: jnp.stack([x[idx, self.lateral], x[idx, self.axial]], axis=1)
        return face_tilt(pick(self.face1)) - face_tilt(pick(self.face0))

    # -- walls -----------------------------------------------------------------------------
    def widths(self, x):
        """Wall widths (length unit), dict name -> scalar (mean over the material lines)."""
        x = device_array(x)
        w = jnp.linalg.norm(x[self.wall_outer] - x[self.wall_inner], axis=-1).mean(axis=1)
        return {name: w[i] for i, name in enumerate(self.wall_names)}

    def width_ratios(self, x):
        """Left/right width ratios, dict name -> scalar (e.g. endoderm = left / right endoderm)."""
        w = self.widths(x)
        return {name: w[a] / w[b] for name, a, b in self.ratio_pairs}

    def wall_curvatures(self, x):
        """Curvature (1/length) of each measured wall arc, positive = convex outward (the wall
        bulges away from the lumen), dict name -> scalar."""
        x = device_array(x)
        out = {}
        for i, name in enumerate(self.arc_names):
            P = jnp.stack([x[self.arc_idx[i], self.lateral], x[self.arc_idx[i], self.axial]], axis=1)
            out[name] = self.arc_sign[i] * centreline_fit(P)["curvature"]
        return out

    # -- volumes ---------------------------------------------------------------------------
    def volumes(self, x):
        """Deformed volume (area in 2D) of each region (``region_names`` order) and the total."""
        x = device_array(x)
        F = jnp.einsum("ead,eqak->eqdk", x[self.cells], self.dNdX)
        dv = jnp.sum(self.wdet * det3(F), axis=1)  # (E,)
        return self.region_w @ dv, jnp.sum(dv)

    def volume_ratio(self, x, reference=None):
        """Total deformed / reference volume (pass ``reference`` = X to reuse; default from the
        reference volumes stored in ``wdet``)."""
        _, V = self.volumes(x)
        return V / jnp.sum(self.wdet)

    def region_volume_ratios(self, x):
        Vr, _ = self.volumes(x)
        V0 = self.region_w @ jnp.sum(self.wdet, axis=1)
        return {name: Vr[i] / V0[i] for i, name in enumerate(self.region_names)}

    # -- everything ------------------------------------------------------------------------
    def all_metrics(self, x) -> dict:
        """Every metric as a dict of JAX scalars (one traceable function of ``x``)."""
        fit = self.centreline_fit(x)
        return dict(bending_angle=self.bending_angle(x), turning_angle=fit["turning_angle"],
                    curvature=fit["curvature"], deflection=fit["deflection"], centreline_length=fit["arc_length"],
                    widths=self.widths(x), width_ratios=self.width_ratios(x), volume_ratio=self.volume_ratio(x),
                    region_volume_ratios=self.region_volume_ratios(x), wall_curvatures=self.wall_curvatures(x))

    def evaluate(self, x, problem=None) -> dict:
        """All metrics as Python floats (angles in degrees), computed by one compiled function."""
        m = jax.tree.map(float, _all_metrics_jit(self, device_array(x)))
        out = dict(bending_angle_deg=float(np.degrees(m["bending_angle"])),
                   turning_angle_deg=float(np.degrees(m["turning_angle"])),
                   curvature=m["curvature"], deflection=m["deflection"], centreline_length=m["centreline_length"],
                   widths=m["widths"], width_ratios=m["width_ratios"], volume_ratio=m["volume_ratio"],
                   region_volume_ratios=m["region_volume_ratios"], wall_curvatures=m["wall_curvatures"])
        if problem is not None:
            out["max_principal_stress"] = float(_max_principal_jit(problem, device_array(x)))
        return out


_all_metrics_jit = eqx.filter_jit(lambda metrics, x: metrics.all_metrics(x))
_max_principal_jit = eqx.filter_jit(lambda problem, x: max_principal_stress(problem, x))


def _volume_parts(mesh: Mesh, regions: Sequence[str]):
    geo = element_geometry(mesh, 4, check=False)
    W = np.zeros((len(regions), mesh.n_cells))
    for i, r in enumerate(regions):
        W[i, mesh.region(r)] = 1.0
    return dict(cells=device_array(mesh.cells), dNdX=device_array(geo.dNdX), wdet=device_array(geo.wdet),
                region_w=device_array(W), region_names=tuple(regions))


def _nearest(points, target, tol, what):
    d = np.linalg.norm(points - np.asarray(target), axis=1)
    i = int(np.argmin(d))
    if d[i] > tol:
        raise MeshError(f"no mesh node at {what} {np.round(target, 6).tolist()} (nearest {d[i]:.3g} away): "
                        "the metric needs a node there (use an even angular resolution)")
    return i


def _pad_rows(rows: list[np.ndarray], weights: list[np.ndarray]):
    M = max(len(r) for r in rows)
    idx = np.zeros((len(rows), M), np.int64)
    w = np.zeros((len(rows), M))
    for k, (r, ww) in enumerate(zip(rows, weights)):
        idx[k, : len(r)] = r
        w[k, : len(r)] = ww
    return idx, w


def tube_metrics(mesh: Mesh, radii: Sequence[float], layer_names: Sequence[str], station: float,
                 axis: int = 2, lateral: int = 0, regions: Sequence[str] | None = None,
                 rel_tol: float = 1e-6) -> BendingMetrics:
    """Metrics of a straight layered tube (or half tube) about the ``axis`` coordinate axis
    through the origin, bending in the (lateral, axis) plane.

    Args:
        radii: layer boundary radii, inner first (len(layer_names) + 1 values).
        layer_names: e.g. ("endoderm", "mesoderm"); walls ``<layer>_left`` (at −lateral) and
            ``<layer>_right`` (+lateral), and with several layers ``wall_left/right`` (the whole
            wall), are measured along the radial material line through the
            lateral-most points at axial coordinate ``station`` (a node plane of the mesh).
        regions: regions for per-region volume ratios (default: the mesh's regions).
    Centreline: the unweighted mean of the nodes of each distinct axial node plane (the
    reference mesh is symmetric about the lateral axis, so the mean lies on the axis).
    End faces: the nodes at the minimum and maximum axial coordinate.
    """
    X = np.asarray(mesh.points)
    span = float(np.ptp(X, axis=0).max())
    tol = rel_tol * span
    z = X[:, axis]
    levels = np.unique(np.round(z / tol) * tol)
    # group nearly-equal levels
    groups, cur = [], [levels[0]]
    for v in levels[1:]:
        if v - cur[-1] <= 2 * tol:
            cur.append(v)
        else:
            groups.append(np.mean(cur))
            cur = [v]
    groups.append(np.mean(cur))
    rows, ws = [], []
    for g in groups:
        r = np.nonzero(np.abs(z - g) <= 2 * tol)[0]
        rows.append(r)
        ws.append(np.full(len(r), 1.0 / len(r)))
    cl_idx, cl_w = _pad_rows(rows, ws)
    face0 = np.nonzero(np.abs(z - z.min()) <= 2 * tol)[0]
    face1 = np.nonzero(np.abs(z - z.max()) <= 2 * tol)[0]

    # the station: the node plane nearest the requested axial coordinate
    zs = groups[int(np.argmin(np.abs(np.asarray(groups) - station)))]
    inner, outer, names = [], [], []
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        for i, layer in enumerate(layer_names):
            a = np.zeros(3)
            b = np.zeros(3)
            a[lateral], a[axis] = sgn * radii[i], zs
            b[lateral], b[axis] = sgn * radii[i + 1], zs
            inner.append([_nearest(X, a, 10 * tol, f"{layer}_{side} inner point")])
            outer.append([_nearest(X, b, 10 * tol, f"{layer}_{side} outer point")])
            names.append(f"{layer}_{side}")
        if len(layer_names) > 1:  # the whole wall, inner surface to outer surface
            inner.append(inner[-len(layer_names)])
            outer.append(outer[-1])
            names.append(f"wall_{side}")
    ratios = tuple((layer, f"{layer}_left", f"{layer}_right") for layer in layer_names)
    if len(layer_names) > 1:
        ratios += (("wall", "wall_left", "wall_right"),)
    vol = _volume_parts(mesh, list(mesh.regions) if regions is None else regions)
    return BendingMetrics(cl_idx=device_array(cl_idx), cl_w=device_array(cl_w), face0=device_array(face0),
                          face1=device_array(face1), wall_inner=device_array(inner), wall_outer=device_array(outer),
                          lateral=lateral, axial=axis, wall_names=tuple(names), ratio_pairs=ratios,
                          arc_idx=device_array(np.zeros((0, 3), np.int64)), arc_sign=device_array(np.zeros(0)), **vol)


def section_metrics(mesh: Mesh, midline_pairs: np.ndarray, walls: Mapping[str, tuple[int, int]],
                    ratio_pairs: Sequence[tuple[str, str, str]], lateral: int = 0, axial: int = 1,
                    regions: Sequence[str] | None = None,
                    arcs: Mapping[str, tuple[np.ndarray, float]] | None = None) -> BendingMetrics:
    """Metrics of a 2D section: the midline is the sequence of midpoints of node pairs
    ``midline_pairs`` (K, 2) (mirror-image points of the left and right boundary, ordered along
    the long axis); ``walls`` maps a wall name to its (inner node, outer node) material line;
    ``ratio_pairs`` = ((ratio name, left wall, right wall), ...); ``arcs`` maps a wall name to
    (ordered boundary nodes along +axial, sign) whose own curvature is measured (sign +1 where
    the wall's inside is toward +lateral, i.e. a left wall; all arcs the same length)."""
    arcs = arcs or {}
    arc_names = tuple(arcs)
    arc_idx = np.array([np.asarray(arcs[n][0], np.int64) for n in arc_names]).reshape(len(arc_names), -1) \
        if arcs else np.zeros((0, 3), np.int64)
    arc_sign = np.array([float(arcs[n][1]) for n in arc_names])
    pairs = np.asarray(midline_pairs, dtype=np.int64)
    names = tuple(walls)
    inner = np.array([[walls[n][0]] for n in names], dtype=np.int64)
    outer = np.array([[walls[n][1]] for n in names], dtype=np.int64)
    vol = _volume_parts(mesh, list(mesh.regions) if regions is None else regions)
    empty = jnp.zeros(0, dtype=jnp.int64)
    return BendingMetrics(cl_idx=jnp.asarray(pairs), cl_w=jnp.full(pairs.shape, 0.5), face0=empty, face1=empty,
                          wall_inner=jnp.asarray(inner), wall_outer=jnp.asarray(outer), lateral=lateral,
                          axial=axial, wall_names=names, ratio_pairs=tuple(tuple(r) for r in ratio_pairs),
                          arc_idx=jnp.asarray(arc_idx), arc_sign=jnp.asarray(arc_sign), arc_names=arc_names, **vol)
