"""Self-intersection of a deformed thick shell (a post-processing check, numpy, not differentiated).

A converged equilibrium is not necessarily a physical one: a shell may pass through itself (thesis
Fig. 5.19, "converges but self-intersects"). This module linearises the apical (ζ = −1) and basal
(ζ = +1) P2 surfaces of a shell into triangles (:func:`p2_to_linear`), finds every intersecting
triangle pair with a grid-hash broad phase and an exact, vectorised triangle–triangle narrow phase
(:func:`jaxmorph.mesh.tritri.triangle_intersections`, Möller 1997 interval test with a 2D test
for coplanar pairs and a segment test for degenerate triangles), and reports apical–apical, basal–basal, apical–basal
crossings and, for half-domain models, crossings of symmetry planes into the mirror image
(:func:`surfaces_self_intersection`, :func:`shell_self_intersection`).

Triangles are closed sets: touching counts as intersecting, and a gap (or signed distance) up to
``tol`` times the length scale (the bounding-box size of the points) counts as zero. In a
self-test, triangles that share a vertex index (mesh neighbours, which touch by construction) are
not tested.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxmorph.elements import get_element
from jaxmorph.mesh.surface import triangle_lattice as _lattice
from jaxmorph.mesh.tritri import triangle_intersections

__all__ = ["p2_to_linear", "IntersectionReport", "SelfIntersectionWarning", "surfaces_self_intersection",
           "shell_self_intersection", "INTERSECTION_KINDS"]

#: the kinds of :class:`IntersectionReport.n_pairs`
INTERSECTION_KINDS = ("apical", "basal", "apical-basal", "mirror")

# the 4 sub-triangles of a tri6 on its own nodes (VTK order: midsides 3 = 01, 4 = 12, 5 = 20),
# oriented like the cell
_SUB2 = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])


# ----------------------------------------------------------------------------------------------
# P2 surface -> linear triangles
# ----------------------------------------------------------------------------------------------
def p2_to_linear(points, cells6, subdivide: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Linear triangles approximating a P2 triangle surface.

    Args:
        points: (N, 3) nodal positions. cells6: (E, 6) tri6 cells, VTK order (corners 0, 1, 2;
            midsides 3 on 0–1, 4 on 1–2, 5 on 2–0).
        subdivide: n ≥ 1. n = 1: the corner triangles (E triangles); n = 2: the 4 sub-triangles on
            the 6 nodes, no new points (returns ``points`` itself); n > 2: the P2 map evaluated on a
            lattice of (n+1)(n+2)/2 points per cell, n² sub-triangles per cell.

    Returns:
        pts (M, 3), tris (n² E, 3) int, oriented like their cells. For n > 2 the points are built
        topologically: a corner is one point per mesh vertex, the n − 1 interior points of an edge
        are shared by the cells on that edge (an edge is identified by its midside node), so the
        linear mesh has no duplicate points and keeps the adjacency (and manifoldness) of the P2
        mesh. Points not used by any cell are dropped for n > 2.
    """
    P = np.asarray(points, dtype=np.float64)
    cells = np.asarray(cells6, dtype=np.int64)
    n = int(subdivide)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {P.shape}")
    if cells.ndim != 2 or cells.shape[1] != 6:
        raise ValueError(f"cells6 must be (E, 6), got {cells.shape}")
    if n < 1:
        raise ValueError(f"subdivide must be >= 1, got {subdivide}")
    if n == 1:
        return P, cells[:, :3].copy()
    if n == 2:
        return P, cells[:, _SUB2].reshape(-1, 3)

    E = cells.shape[0]
    ij, ltri = _lattice(n)
    m = ij.shape[0]
    X = np.einsum("ma,eai->emi", get_element("tri6").N(ij / n), P[cells])  # (E, m, 3)

    _, vinv = np.unique(cells[:, :3], return_inverse=True)
    vid = vinv.reshape(E, 3)
    nv = int(vid.max()) + 1 if E else 0
    _, minv = np.unique(cells[:, 3:], return_inverse=True)
    eid = minv.reshape(E, 3)
    ne = int(eid.max()) + 1 if E else 0
    n_int = (n - 1) * (n - 2) // 2

    i, j = ij[:, 0], ij[:, 1]
    gid = np.empty((E, m), dtype=np.int64)
    corner = {(0, 0): 0, (n, 0): 1, (0, n): 2}
    # (local edge, its start and end corners, step k from the start) of every edge lattice point
    on_edge = [(0, 0, 1, (j == 0) & (i > 0) & (i < n), i),
               (1, 1, 2, (i + j == n) & (j > 0) & (j < n), j),
               (2, 2, 0, (i == 0) & (j > 0) & (j < n), n - j)]
    interior = (i > 0) & (j > 0) & (i + j < n)
    for (ci, cj), c in corner.items():
        gid[:, np.nonzero((i == ci) & (j == cj))[0][0]] = vid[:, c]
    for e, a, b, sel, k in on_edge:
        cols = np.nonzero(sel)[0]
        forward = (vid[:, a] < vid[:, b])[:, None]
        kk = np.where(forward, k[cols][None, :], n - k[cols][None, :])
        gid[:, cols] = nv + eid[:, e][:, None] * (n - 1) + (kk - 1)
    cols = np.nonzero(interior)[0]
    gid[:, cols] = nv + ne * (n - 1) + np.arange(E)[:, None] * n_int + np.arange(n_int)[None, :]

    M = nv + ne * (n - 1) + E * n_int
    pts = np.empty((M, 3))
    pts[gid.ravel()] = X.reshape(-1, 3)
    return pts, gid[:, ltri].reshape(-1, 3)


# ----------------------------------------------------------------------------------------------
# the shell check
# ----------------------------------------------------------------------------------------------
class SelfIntersectionWarning(UserWarning):
    """A deformed shell passes through itself (or through a symmetry plane into its mirror image)."""


@dataclass
class IntersectionReport:
    """Result of a self-intersection check.

    Attributes:
        intersects: any intersection of any kind.
        n_pairs: by kind: "apical" (apical–apical triangle pairs), "basal", "apical-basal", and
            "mirror" (surface triangles with a vertex past a symmetry plane).
        locations: (k, 3), k ≤ ~20, example locations (midpoints of the two centroids of a pair;
            triangle centroids for "mirror").
        min_thickness_ratio: min over nodes of |x(+1) − x(−1)| / |X(+1) − X(−1)| (current over
            reference thickness, a cheap indicator of crushing); NaN without a reference.
    """

    intersects: bool
    n_pairs: dict[str, int]
    locations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    min_thickness_ratio: float = float("nan")

    def to_dict(self) -> dict:
        """JSON-serialisable dict (NaN thickness ratio as None)."""
        r = float(self.min_thickness_ratio)
        return {"intersects": bool(self.intersects),
                "n_pairs": {str(k): int(v) for k, v in self.n_pairs.items()},
                "locations": np.asarray(self.locations, float).reshape(-1, 3).tolist(),
                "min_thickness_ratio": r if np.isfinite(r) else None}

    def __str__(self) -> str:
        ratio = ("" if not np.isfinite(self.min_thickness_ratio)
                 else f"; min thickness ratio {self.min_thickness_ratio:.3g}")
        if not self.intersects:
            return f"no self-intersection{ratio}"
        counts = ", ".join(f"{v} {k}" for k, v in self.n_pairs.items() if v)
        loc = np.asarray(self.locations).reshape(-1, 3)
        where = "; ".join("(" + ", ".join(f"{c:.4g}" for c in p) + ")" for p in loc[:3])
        more = f" and {loc.shape[0] - 3} more" if loc.shape[0] > 3 else ""
        return (f"shell self-intersects: {counts} (triangle pairs; 'mirror': triangles past a symmetry "
                f"plane){ratio}; e.g. near {where}{more}")


def _axis(a) -> int:
    if isinstance(a, str):
        return "xyz".index(a.lower())
    a = int(a)
    if a not in (0, 1, 2):
        raise ValueError(f"mirror plane axis must be 0, 1, 2 or 'x', 'y', 'z', got {a}")
    return a


def _spread(x: np.ndarray, k: int) -> np.ndarray:
    if x.shape[0] <= k:
        return x
    return x[np.unique(np.linspace(0, x.shape[0] - 1, k).round().astype(int))]


def surfaces_self_intersection(apical_pts, basal_pts, cells6, subdivide: int = 2,
                               mirror_planes: Sequence[tuple] = (), reference=None, tol: float = 1e-9,
                               warn: bool = True, max_locations: int = 20) -> IntersectionReport:
    """Self-intersection check of a thick shell given by its apical and basal P2 surfaces.

    Args:
        apical_pts, basal_pts: (N, 3) current nodal positions of the ζ = −1 and ζ = +1 surfaces.
        cells6: (E, 6) tri6 cells (VTK order) shared by both surfaces.
        subdivide: linearisation of each P2 cell (:func:`p2_to_linear`).
        mirror_planes: (axis, value) symmetry planes of a half-domain model (axis 0/1/2 or
            "x"/"y"/"z"); the model lies on the side holding the reference body's centroid, and
            a surface triangle with a vertex more than tol·scale past a plane counts as "mirror".
        reference: optional (apical (N, 3), basal (N, 3)) reference positions, for the thickness
            ratio and the side of the mirror planes (default: the current centroid).
        tol: relative tolerance (times the bounding-box size of both surfaces).
        warn: emit a :class:`SelfIntersectionWarning` when anything intersects.
        max_locations: the number of example locations kept.

    Apical–apical and basal–basal are self-tests (mesh neighbours skipped); apical–basal tests
    every pair, except pairs meeting at a node where the shell is pinched to zero thickness
    (current |x(+1) − x(−1)| ≤ tol·scale; the thickness ratio reports that).
    """
    ap = np.asarray(apical_pts, dtype=np.float64)
    ba = np.asarray(basal_pts, dtype=np.float64)
    cells = np.asarray(cells6, dtype=np.int64)
    if ap.shape != ba.shape:
        raise ValueError(f"apical and basal points differ in shape: {ap.shape} vs {ba.shape}")
    pa, tris = p2_to_linear(ap, cells, subdivide)
    pb, tris_b = p2_to_linear(ba, cells, subdivide)
    assert np.array_equal(tris, tris_b)
    scale = float(np.max(np.ptp(np.concatenate([pa, pb]), axis=0)))
    eps = tol * scale

    aa = triangle_intersections(pa, tris, tol=tol, scale=scale)
    bb = triangle_intersections(pb, tris, tol=tol, scale=scale)
    ab = triangle_intersections(pa, tris, pb, tris, tol=tol, scale=scale)
    pinched = np.linalg.norm(pb - pa, axis=1) <= eps
    if pinched.any() and ab.size:
        ti, tj = tris[ab[:, 0]], tris[ab[:, 1]]
        shared = ((ti[:, :, None] == tj[:, None, :]) & pinched[ti][:, :, None]).any(axis=(1, 2))
        ab = ab[~shared]

    ca, cb = pa[tris].mean(axis=1), pb[tris].mean(axis=1)
    examples = {"apical": 0.5 * (ca[aa[:, 0]] + ca[aa[:, 1]]),
                "basal": 0.5 * (cb[bb[:, 0]] + cb[bb[:, 1]]),
                "apical-basal": 0.5 * (ca[ab[:, 0]] + cb[ab[:, 1]])}
    n_pairs = {"apical": int(aa.shape[0]), "basal": int(bb.shape[0]), "apical-basal": int(ab.shape[0]),
               "mirror": 0}

    if reference is not None:
        ra, rb = (np.asarray(r, dtype=np.float64) for r in reference)
        centroid = 0.5 * (ra + rb).mean(axis=0)
        H0 = np.linalg.norm(rb - ra, axis=1)
        used = np.unique(cells)
        ok = used[H0[used] > 0]
        ratio = (float(np.min(np.linalg.norm(ba[ok] - ap[ok], axis=1) / H0[ok])) if ok.size
                 else float("nan"))
    else:
        centroid = 0.5 * (ap + ba)[np.unique(cells)].mean(axis=0)
        ratio = float("nan")

    if mirror_planes:
        bad_a = np.zeros(tris.shape[0], bool)
        bad_b = np.zeros(tris.shape[0], bool)
        for plane in mirror_planes:
            axis, value = _axis(plane[0]), float(plane[1])
            side = centroid[axis] - value
            if abs(side) <= eps:
                raise ValueError(f"the reference centroid lies on the mirror plane x[{axis}] = {value}: "
                                 f"cannot tell the model's side")
            sgn = np.sign(side)
            bad_a |= (sgn * (pa[:, axis] - value) < -eps)[tris].any(axis=1)
            bad_b |= (sgn * (pb[:, axis] - value) < -eps)[tris].any(axis=1)
        n_pairs["mirror"] = int(bad_a.sum() + bad_b.sum())
        examples["mirror"] = np.concatenate([ca[bad_a], cb[bad_b]])

    found = [k for k, v in examples.items() if v.shape[0]]
    per = -(-int(max_locations) // max(len(found), 1))
    locs = [_spread(examples[k], per) for k in found]
    locations = np.concatenate(locs)[:max_locations] if locs else np.zeros((0, 3))
    report = IntersectionReport(intersects=any(n_pairs.values()), n_pairs=n_pairs, locations=locations,
                                min_thickness_ratio=ratio)
    if report.intersects and warn:
        warnings.warn(str(report), SelfIntersectionWarning, stacklevel=2)
    return report


@eqx.filter_jit
def _shell_surfaces(problem, u_free, t):
    """Current apical, basal and reference apical, basal nodal positions, (N, 3) each (one
    compiled call instead of op-by-op evaluation)."""
    return (problem.surface(u_free, -1.0, t), problem.surface(u_free, 1.0, t), problem.reference_surface(-1.0),
            problem.reference_surface(1.0))


def shell_self_intersection(problem, u_free, t=1.0, subdivide: int = 2, mirror_planes: Sequence[tuple] = (),
                            warn: bool = True, tol: float = 1e-9) -> IntersectionReport:
    """Self-intersection check of a deformed :class:`~jaxmorph.shell.ShellProblem` state.

    Args:
        problem: the shell problem. u_free: (n_free,) free unknowns. t: load/growth parameter
            (prescribed values are scaled by it).
        subdivide, mirror_planes, tol: as in :func:`surfaces_self_intersection` (the reference
            body's side of each mirror plane from the reference midsurface centroid).
        warn: emit a :class:`SelfIntersectionWarning` when anything intersects.

    The apical (ζ = −1) and basal (ζ = +1) surfaces come from ``problem.surface``; the thickness
    ratio uses ``problem.reference_surface``.
    """
    ap, ba, ra, rb = (np.asarray(x) for x in _shell_surfaces(problem, jnp.asarray(u_free),
                                                              jnp.asarray(t, dtype=jnp.float64)))
    ref = (ra, rb)
    report = surfaces_self_intersection(ap, ba, np.asarray(problem.cells), subdivide=subdivide,
                                        mirror_planes=mirror_planes, reference=ref, tol=tol, warn=False)
    if report.intersects and warn:
        warnings.warn(str(report), SelfIntersectionWarning, stacklevel=2)
    return report
