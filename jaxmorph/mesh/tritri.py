"""Triangle–triangle intersection of linear triangle sets in 3-D (numpy, not differentiated).

:func:`triangle_intersections` finds every intersecting pair with a grid-hash broad phase
(:func:`_grid_pairs`) and an exact, vectorised narrow phase (:func:`_narrow`: Möller 1997
interval test, a 2-D test for coplanar pairs and a segment test for degenerate triangles).

Triangles are closed sets: touching counts as intersecting, and a gap (or signed distance) up to
``tol`` times the length scale (the bounding-box size of the points) counts as zero. In a
self-test, triangles that share a vertex index (mesh neighbours, which touch by construction) are
not tested.
"""

from __future__ import annotations

import numpy as np

__all__ = ["triangle_intersections"]

_EDGES = ((0, 1), (1, 2), (2, 0))
_TINY = 1e-300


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
