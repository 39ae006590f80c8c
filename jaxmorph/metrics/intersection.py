"""Self-intersection of a deformed thick shell (a post-processing check, numpy, not differentiated).

A converged equilibrium is not necessarily a physical one: a shell may pass through itself (thesis
Fig. 5.19, "converges but self-intersects"). This module linearises the apical (ζ = −1) and basal
(ζ = +1) P2 surfaces of a shell into triangles (:func:`p2_to_linear`), finds every intersecting
triangle pair with a grid-hash broad phase and an exact, vectorised triangle–triangle narrow phase
(:func:`triangle_intersections`, Möller 1997 interval test with a 2D test for coplanar pairs and
a segment test for degenerate triangles), and reports apical–apical, basal–basal, apical–basal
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

__all__ = ["p2_to_linear", "triangle_intersections", "IntersectionReport", "SelfIntersectionWarning",
           "surfaces_self_intersection", "shell_self_intersection", "INTERSECTION_KINDS"]

#: the kinds of :class:`IntersectionReport.n_pairs`
INTERSECTION_KINDS = ("apical", "basal", "apical-basal", "mirror")

# the 4 sub-triangles of a tri6 on its own nodes (VTK order: midsides 3 = 01, 4 = 12, 5 = 20),
# oriented like the cell
_SUB2 = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])
_EDGES = ((0, 1), (1, 2), (2, 0))
_TINY = 1e-300


# ----------------------------------------------------------------------------------------------
# P2 surface -> linear triangles
# ----------------------------------------------------------------------------------------------
def _p2_shape(L1: np.ndarray, L2: np.ndarray) -> np.ndarray:
    """tri6 shape functions at (ξ1, ξ2) = (L1, L2): (m,) -> (m, 6)."""
    L0 = 1.0 - L1 - L2
    return np.stack([L0 * (2 * L0 - 1), L1 * (2 * L1 - 1), L2 * (2 * L2 - 1), 4 * L0 * L1, 4 * L1 * L2,
                     4 * L2 * L0], axis=1)


def _lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Lattice points (i, j), i + j ≤ n, of the reference triangle ((n+1)(n+2)/2, 2) and its n²
    sub-triangles in local lattice indices (n², 3), oriented like the cell."""
    ij = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {p: k for k, p in enumerate(ij)}
    tris = []
    for j in range(n):
        for i in range(n - j):
            tris.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if i + j < n - 1:
                tris.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    return np.array(ij, dtype=np.int64), np.array(tris, dtype=np.int64)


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
    X = np.einsum("ma,eai->emi", _p2_shape(ij[:, 0] / n, ij[:, 1] / n), P[cells])  # (E, m, 3)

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
# broad phase: uniform grid hash of axis-aligned boxes
# ----------------------------------------------------------------------------------------------
def _grid_pairs(lo: np.ndarray, hi: np.ndarray, label: np.ndarray | None, max_pairs: int = 1 << 22):
    """Candidate pairs of overlapping boxes (lo, hi: (T, 3)).

    ``label`` None: self-test, pairs (i, j) with i < j. Otherwise boxes of label 0 (set A) against
    boxes of label 1 (set B), pairs (i, j) of global box indices with label[i] = 0, label[j] = 1.
    Every overlapping pair is returned exactly once (it is kept only in the grid cell holding the
    lower corner of the boxes' intersection).
    """
    T = lo.shape[0]
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if T < 2:
        return empty
    origin = lo.min(axis=0)
    ext = (hi - lo).max(axis=1)
    s = float(np.median(ext))
    span = float((hi.max(axis=0) - origin).max())
    s = max(s, span * 1e-6, _TINY)
    budget = 32 * T + 1024
    while True:
        lc = np.floor((lo - origin) / s).astype(np.int64)
        hc = np.floor((hi - origin) / s).astype(np.int64)
        nc = hc - lc + 1
        cnt = np.prod(nc, axis=1)
        if cnt.sum() <= budget or s >= span:
            break
        s *= 2.0
    dims = hc.max(axis=0) + 1
    total = int(cnt.sum())
    box = np.repeat(np.arange(T, dtype=np.int64), cnt)
    start = np.cumsum(cnt) - cnt
    k = np.arange(total, dtype=np.int64) - np.repeat(start, cnt)
    nx, ny = nc[box, 0], nc[box, 1]
    cx = lc[box, 0] + k % nx
    cy = lc[box, 1] + (k // nx) % ny
    cz = lc[box, 2] + k // (nx * ny)
    key = (cx * dims[1] + cy) * dims[2] + cz
    if label is None:
        order = np.argsort(key, kind="stable")  # within a cell: ascending box index
    else:
        order = np.lexsort((label[box], key))  # within a cell: set A first
    key, box = key[order], box[order]
    cell = np.stack([cx[order], cy[order], cz[order]], axis=1)

    bound = np.flatnonzero(np.diff(key)) + 1
    gstart = np.concatenate([[0], bound])
    gend = np.concatenate([bound, [total]])
    gsize = gend - gstart
    g_of = np.repeat(np.arange(gstart.size), gsize)
    pos = np.arange(total, dtype=np.int64)
    if label is None:
        first = pos + 1
        last = gend[g_of]
    else:
        isA = label[box] == 0
        nA = np.add.reduceat(isA.astype(np.int64), gstart)
        first = np.repeat(gstart + nA, gsize)
        last = gend[g_of]
        first = np.where(isA, first, last)  # B entries start no pairs
    npair = np.maximum(last - first, 0)

    out_i, out_j = [], []
    csum = np.cumsum(npair)
    # blocks of entries producing at most ~max_pairs candidate pairs each
    cuts = np.searchsorted(csum, np.arange(max_pairs, int(csum[-1]) + max_pairs, max_pairs), side="right")
    cuts = np.unique(np.concatenate([[0], np.minimum(cuts, total), [total]]))
    for a, b in zip(cuts[:-1], cuts[1:]):
        cnt_ab = npair[a:b]
        P = int(cnt_ab.sum())
        if P == 0:
            continue
        src = np.repeat(np.arange(a, b, dtype=np.int64), cnt_ab)
        off = np.arange(P, dtype=np.int64) - np.repeat(np.cumsum(cnt_ab) - cnt_ab, cnt_ab)
        dst = first[src] + off
        bi, bj = box[src], box[dst]
        ok = np.all((lo[bi] <= hi[bj]) & (lo[bj] <= hi[bi]), axis=1)
        bi, bj, src = bi[ok], bj[ok], src[ok]
        ref = np.floor((np.maximum(lo[bi], lo[bj]) - origin) / s).astype(np.int64)
        ok = np.all(ref == cell[src], axis=1)
        out_i.append(bi[ok])
        out_j.append(bj[ok])
    if not out_i:
        return empty
    return np.concatenate(out_i), np.concatenate(out_j)


# ----------------------------------------------------------------------------------------------
# narrow phase: exact triangle-triangle test, vectorised over pairs
# ----------------------------------------------------------------------------------------------
def _unit(v):
    n = np.linalg.norm(v, axis=-1)
    return v / np.where(n > 0, n, 1.0)[..., None]


def _snap(d, eps):
    return np.where(np.abs(d) <= eps, 0.0, d)


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _drop_axis(X, normal):
    """Project 3D points (K, ..., 3) onto the coordinate plane most parallel to each plane
    (dropping the largest component of ``normal`` (K, 3)): (K, ..., 2)."""
    keep = np.array([[1, 2], [0, 2], [0, 1]])[np.argmax(np.abs(normal), axis=1)]  # (K, 2)
    shape = (X.shape[0],) + (1,) * (X.ndim - 2) + (2,)
    return np.take_along_axis(X, keep.reshape(shape), axis=-1)


def _in_tri_2d(p, T, eps):
    """Point p (K, 2) in the closed 2D triangle T (K, 3, 2), up to a distance eps."""
    s = np.sign(_cross2(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]))
    ok = np.ones(p.shape[0], bool)
    for a, b in _EDGES:
        e = T[:, b] - T[:, a]
        le = np.maximum(np.linalg.norm(e, axis=-1), _TINY)
        ok &= s * _cross2(e, p - T[:, a]) / le >= -eps
    return ok


def _seg_seg_2d(a, b, c, d, eps):
    """Closed 2D segments ab, cd (K, 2) intersect (within eps); one of them has length > 0."""
    swap = (np.linalg.norm(d - c, axis=-1) > np.linalg.norm(b - a, axis=-1))[:, None]
    a, b, c, d = np.where(swap, c, a), np.where(swap, d, b), np.where(swap, a, c), np.where(swap, b, d)
    e, f = b - a, d - c
    le = np.maximum(np.linalg.norm(e, axis=-1), _TINY)
    lf = np.maximum(np.linalg.norm(f, axis=-1), _TINY)
    o1, o2 = _snap(_cross2(e, c - a) / le, eps), _snap(_cross2(e, d - a) / le, eps)
    o3, o4 = _snap(_cross2(f, a - c) / lf, eps), _snap(_cross2(f, b - c) / lf, eps)
    col = (o1 == 0) & (o2 == 0)
    proper = (o1 * o2 <= 0) & (o3 * o4 <= 0) & ~col
    u = e / le[:, None]
    tc, td = np.sum((c - a) * u, -1), np.sum((d - a) * u, -1)
    over = np.maximum(0.0, np.minimum(tc, td)) <= np.minimum(le, np.maximum(tc, td)) + eps
    return proper | (col & over)


def _coplanar(U, V, normal, eps):
    """Coplanar triangles U, V (K, 3, 3) overlap (closed, within eps), in the plane of ``normal``."""
    U2, V2 = _drop_axis(U, normal), _drop_axis(V, normal)
    hit = np.zeros(U.shape[0], bool)
    for a, b in _EDGES:
        for c, d in _EDGES:
            hit |= _seg_seg_2d(U2[:, a], U2[:, b], V2[:, c], V2[:, d], eps)
    for a in range(3):
        hit |= _in_tri_2d(U2[:, a], V2, eps) | _in_tri_2d(V2[:, a], U2, eps)
    return hit


def _interval(T, d, D):
    """Interval (lo, hi) of a triangle T (K, 3, 3) on the line of direction D (K, 3) where it
    crosses the other plane, from its vertices' signed distances d (K, 3) to that plane."""
    p = np.einsum("kai,ki->ka", T, D)
    lo = np.where(d == 0, p, np.inf).min(axis=1)
    hi = np.where(d == 0, p, -np.inf).max(axis=1)
    for a, b in _EDGES:
        da, db = d[:, a], d[:, b]
        crosses = da * db < 0
        w = da / np.where(crosses, da - db, 1.0)
        x = p[:, a] + (p[:, b] - p[:, a]) * w
        lo = np.where(crosses, np.minimum(lo, x), lo)
        hi = np.where(crosses, np.maximum(hi, x), hi)
    return lo, hi


def _tri_tri(U, V, eps):
    """Non-degenerate triangles U, V (K, 3, 3) intersect: Möller's interval test, coplanar pairs
    by a 2D overlap test."""
    nU = _unit(np.cross(U[:, 1] - U[:, 0], U[:, 2] - U[:, 0]))
    nV = _unit(np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]))
    du = _snap(np.einsum("kai,ki->ka", U - V[:, :1], nV), eps)
    dv = _snap(np.einsum("kai,ki->ka", V - U[:, :1], nU), eps)
    sep = (np.all(du > 0, 1) | np.all(du < 0, 1) | np.all(dv > 0, 1) | np.all(dv < 0, 1))
    copU, copV = np.all(du == 0, 1), np.all(dv == 0, 1)
    cop = (copU | copV) & ~sep
    gen = ~sep & ~cop
    hit = np.zeros(U.shape[0], bool)
    if gen.any():
        D = _unit(np.cross(nU[gen], nV[gen]))
        loU, hiU = _interval(U[gen], du[gen], D)
        loV, hiV = _interval(V[gen], dv[gen], D)
        hit[gen] = np.maximum(loU, loV) <= np.minimum(hiU, hiV) + eps
    if cop.any():
        hit[cop] = _coplanar(U[cop], V[cop], np.where(copU[cop, None], nV[cop], nU[cop]), eps)
    return hit


def _seg_tri(P0, P1, V, eps):
    """Closed segments P0P1 (K, 3) meet non-degenerate triangles V (K, 3, 3) (within eps)."""
    nV = _unit(np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]))
    d0 = _snap(np.sum((P0 - V[:, 0]) * nV, -1), eps)
    d1 = _snap(np.sum((P1 - V[:, 0]) * nV, -1), eps)
    cop = (d0 == 0) & (d1 == 0)
    gen = (d0 * d1 <= 0) & ~cop
    hit = np.zeros(P0.shape[0], bool)
    if gen.any():
        a, b = d0[gen], d1[gen]
        w = a / np.where(a != b, a - b, 1.0)
        x = P0[gen] + (P1[gen] - P0[gen]) * w[:, None]
        n = nV[gen]
        hit[gen] = _in_tri_2d(_drop_axis(x[:, None], n)[:, 0], _drop_axis(V[gen], n), eps)
    if cop.any():
        n = nV[cop]
        V2 = _drop_axis(V[cop], n)
        S2 = _drop_axis(np.stack([P0[cop], P1[cop]], 1), n)
        h = _in_tri_2d(S2[:, 0], V2, eps)
        for a, b in _EDGES:
            h |= _seg_seg_2d(S2[:, 0], S2[:, 1], V2[:, a], V2[:, b], eps)
        hit[cop] = h
    return hit


def _seg_seg_dist(p1, q1, p2, q2):
    """Distance between 3D segments p1q1, p2q2 (K, 3) (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1), np.sum(d2 * r, -1)
    c, b = np.sum(d1 * r, -1), np.sum(d1 * d2, -1)
    tiny = 1e-300
    denom = a * e - b * b
    a_, e_ = np.maximum(a, tiny), np.maximum(e, tiny)
    s = np.where(denom > 1e-14 * np.maximum(a * e, tiny), np.clip((b * f - c * e) / np.maximum(denom, tiny), 0, 1),
                 0.0)
    t = (b * s + f) / e_
    s = np.where(t < 0, np.clip(-c / a_, 0, 1), np.where(t > 1, np.clip((b - c) / a_, 0, 1), s))
    t = np.clip(t, 0, 1)
    # degenerate segments (points)
    pa, pe = a <= tiny, e <= tiny
    s = np.where(pa, 0.0, np.where(pe, np.clip(-c / np.maximum(a, tiny), 0, 1), s))
    t = np.where(pe, 0.0, np.where(pa, np.clip(f / np.maximum(e, tiny), 0, 1), t))
    return np.linalg.norm(p1 + d1 * s[:, None] - p2 - d2 * t[:, None], axis=-1)


def _degenerate(T, eps):
    """(degenerate (K,), the endpoints (K, 2, 3) of the longest edge): a triangle is degenerate
    when its height over the longest edge is at most eps (it is then that segment, within eps)."""
    e = np.stack([T[:, b] - T[:, a] for a, b in _EDGES], 1)
    L = np.linalg.norm(e, axis=-1)
    k = np.argmax(L, axis=1)
    lmax = L[np.arange(T.shape[0]), k]
    area2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=-1)
    deg = area2 <= eps * lmax
    ends = np.stack([T[np.arange(T.shape[0]), k], T[np.arange(T.shape[0]), (k + 1) % 3]], 1)
    return deg, ends


def _narrow(U, V, eps):
    """Closed triangles U, V (K, 3, 3) intersect (gap ≤ eps counts as touching): (K,) bool."""
    hit = np.zeros(U.shape[0], bool)
    if U.shape[0] == 0:
        return hit
    dU, sU = _degenerate(U, eps)
    dV, sV = _degenerate(V, eps)
    m = ~dU & ~dV
    if m.any():
        hit[m] = _tri_tri(U[m], V[m], eps)
    m = dU & ~dV
    if m.any():
        hit[m] = _seg_tri(sU[m, 0], sU[m, 1], V[m], eps)
    m = ~dU & dV
    if m.any():
        hit[m] = _seg_tri(sV[m, 0], sV[m, 1], U[m], eps)
    m = dU & dV
    if m.any():
        hit[m] = _seg_seg_dist(sU[m, 0], sU[m, 1], sV[m, 0], sV[m, 1]) <= eps
    return hit


def triangle_intersections(pa, ta, pb=None, tb=None, tol: float = 1e-9, scale: float | None = None,
                           chunk: int = 1 << 18) -> np.ndarray:
    """Every intersecting pair of triangles (proper crossing, touching or coplanar overlap).

    Args:
        pa: (Na, 3) points, ta: (Ta, 3) int triangles of set A. pb, tb: set B, or None for the
            self-test of A.
        tol: signed distances and gaps below ``tol * scale`` count as zero.
        scale: the length scale of ``tol``; default the largest bounding-box side of the points.
        chunk: pairs per vectorised narrow-phase batch (memory bound).

    Returns:
        (K, 2) int array of pairs (i in A, j in B), sorted lexicographically. Self-test: i < j,
        and pairs sharing a vertex index (mesh neighbours) are skipped.

    Broad phase: axis-aligned boxes (padded by tol·scale) hashed on a uniform grid; narrow phase:
    Möller's (1997) interval test, a 2D overlap test for coplanar pairs, a segment test for
    degenerate (sliver) triangles; all vectorised over candidate pairs.
    """
    pa = np.asarray(pa, dtype=np.float64)
    ta = np.asarray(ta, dtype=np.int64).reshape(-1, 3)
    self_test = pb is None
    if self_test != (tb is None):
        raise ValueError("give both pb and tb, or neither (self-test)")
    if self_test:
        pb, tb = pa, ta
    else:
        pb = np.asarray(pb, dtype=np.float64)
        tb = np.asarray(tb, dtype=np.int64).reshape(-1, 3)
    empty = np.zeros((0, 2), np.int64)
    if ta.shape[0] == 0 or tb.shape[0] == 0:
        return empty
    A, B = pa[ta], pb[tb]
    if scale is None:
        allp = np.concatenate([A.reshape(-1, 3), B.reshape(-1, 3)])
        scale = float(np.max(np.ptp(allp, axis=0)))
    eps = float(tol) * float(scale)

    if self_test:
        lo, hi = A.min(axis=1) - eps, A.max(axis=1) + eps
        i, j = _grid_pairs(lo, hi, None)
        share = (ta[i][:, :, None] == ta[j][:, None, :]).any(axis=(1, 2))
        i, j = i[~share], j[~share]
    else:
        lo = np.concatenate([A.min(axis=1), B.min(axis=1)]) - eps
        hi = np.concatenate([A.max(axis=1), B.max(axis=1)]) + eps
        label = np.concatenate([np.zeros(ta.shape[0], np.int8), np.ones(tb.shape[0], np.int8)])
        i, j = _grid_pairs(lo, hi, label)
        j = j - ta.shape[0]
    keep = np.zeros(i.size, bool)
    for a in range(0, i.size, chunk):
        keep[a:a + chunk] = _narrow(A[i[a:a + chunk]], B[j[a:a + chunk]], eps)
    pairs = np.stack([i[keep], j[keep]], axis=1)
    if pairs.size == 0:
        return empty
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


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
