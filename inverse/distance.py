"""Distances between points and flat-simplex surfaces, traced and differentiable: exact
point-to-triangle (2D: point-to-segment), the nearest of a surface's simplices through host-side
k-d tree candidates, the varifold kernel distance between two surfaces, Chamfer distances between
point sets, and uniform samples of a surface."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.mesh.surface import simplex_measures

__all__ = ["point_simplex_sqdist", "nearest_candidates", "surface_sqdist", "varifold_sqdist", "chamfer",
           "chamfer_residuals", "sample_surface", "CANDIDATES", "BLOCK"]

#: candidate simplices per target point (the nearest centroids): a point's nearest triangle is
#: among the few nearest centroids on a conforming surface mesh; checked against all simplices
#: in the tests
CANDIDATES = 12
#: target points per block of the traced distance (bounds memory for 10⁵ points)
BLOCK = 8192


def _seg_sqdist(p, a, b):
    ab = b - a
    t = jnp.sum((p - a) * ab, axis=-1) / jnp.maximum(jnp.sum(ab * ab, axis=-1), 1e-300)
    t = jnp.clip(t, 0.0, 1.0)
    r = p - a - t[..., None] * ab
    return jnp.sum(r * r, axis=-1)


def point_simplex_sqdist(p, s):
    """Squared distance from points ``p`` (..., d) to flat simplices ``s`` (..., d, d) (triangles
    in 3D, segments in 2D), exact: the projection onto the triangle's plane where it falls inside,
    else the nearest of its three edges."""
    if s.shape[-1] == 2:
        return _seg_sqdist(p, s[..., 0, :], s[..., 1, :])
    a, b, c = s[..., 0, :], s[..., 1, :], s[..., 2, :]
    ab, ac, ap = b - a, c - a, p - a
    n = jnp.cross(ab, ac)
    nn = jnp.sum(n * n, axis=-1)
    ok = nn > 0
    nn_ = jnp.where(ok, nn, 1.0)
    v = jnp.sum(jnp.cross(ap, ac) * n, axis=-1) / nn_
    w = jnp.sum(jnp.cross(ab, ap) * n, axis=-1) / nn_
    inside = ok & (v >= 0) & (w >= 0) & (v + w <= 1)
    plane = jnp.sum(ap * n, axis=-1) ** 2 / nn_
    edges = jnp.minimum(jnp.minimum(_seg_sqdist(p, a, b), _seg_sqdist(p, b, c)), _seg_sqdist(p, c, a))
    return jnp.where(inside, plane, edges)


def _nearest_host(args, rets, attrs):
    from scipy.spatial import cKDTree

    centroids, points = args
    k = rets[0].shape[1]
    _, idx = cKDTree(centroids).query(points, k=k)
    rets[0][...] = np.asarray(idx, dtype=np.int64).reshape(rets[0].shape)


def nearest_candidates(centroids, points, k: int):
    """Indices (M, k) of the ``k`` centroids nearest each point: a k-d tree on the host, called
    from traced code (no derivative: the choice of candidates is piecewise constant)."""
    from jaxmorph.solve import hostcall

    hostcall.register("jaxmorph_nearest_candidates", _nearest_host)
    c = jax.lax.stop_gradient(jnp.asarray(centroids, jnp.float64))
    p = jax.lax.stop_gradient(jnp.asarray(points, jnp.float64))
    return hostcall.call("jaxmorph_nearest_candidates", jax.ShapeDtypeStruct((p.shape[0], k), jnp.int64), c, p)


def surface_sqdist(points, simplices, k: int = CANDIDATES):
    """Squared distance (M,) from each of ``points`` (M, d) to the nearest of ``simplices``
    (T, d, d): exact over the ``k`` simplices with the nearest centroids, in blocks of
    :data:`BLOCK` points."""
    T = simplices.shape[0]
    k = int(min(k, T))
    cent = jnp.mean(simplices, axis=1)
    idx = nearest_candidates(cent, points, k)
    M = points.shape[0]
    if M <= BLOCK:
        return jnp.min(point_simplex_sqdist(points[:, None, :], simplices[idx]), axis=1)
    nb = -(-M // BLOCK)
    pad = nb * BLOCK - M
    P = jnp.pad(points, ((0, pad), (0, 0))).reshape(nb, BLOCK, -1)
    I = jnp.pad(idx, ((0, pad), (0, 0))).reshape(nb, BLOCK, k)
    d2 = jax.lax.map(lambda pi: jnp.min(point_simplex_sqdist(pi[0][:, None, :], simplices[pi[1]]), axis=1), (P, I))
    return d2.reshape(-1)[:M]


def varifold_sqdist(s1, s2, width: float, relative: bool = False):
    """‖S₁ − S₂‖² of two flat-simplex surfaces as unoriented varifolds: Gaussian kernel of ``width``
    on centres, (n₁·n₂)² on unit normals, weighted by the simplices' measures (``relative``: the
    pair (‖S₁ − S₂‖², ‖S₂‖²))."""
    def parts(s):
        a, n = simplex_measures(s)
        return jnp.mean(s, axis=1), n, a

    def inner(x, y):
        (c1, n1, a1), (c2, n2, a2) = x, y
        rows = int(max(1, min(1024, 4_000_000 // max(c2.shape[0], 1))))  # a block holds ≤ 4e6 pairs
        nb = -(-c1.shape[0] // rows)
        pad = nb * rows - c1.shape[0]
        C1 = jnp.pad(c1, ((0, pad), (0, 0))).reshape(nb, rows, -1)
        N1 = jnp.pad(n1, ((0, pad), (0, 0))).reshape(nb, rows, -1)
        A1 = jnp.pad(a1, (0, pad)).reshape(nb, rows)

        def block(b):
            c, n, a = b
            d2 = jnp.sum((c[:, None, :] - c2[None, :, :]) ** 2, axis=-1)
            return jnp.sum(a[:, None] * a2[None, :] * jnp.exp(-d2 / width ** 2) * (n @ n2.T) ** 2)

        return jnp.sum(jax.lax.map(block, (C1, N1, A1)))

    p1, p2 = parts(s1), parts(s2)
    t2 = inner(p2, p2)
    d2 = inner(p1, p1) - 2 * inner(p1, p2) + t2
    return (d2, t2) if relative else d2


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


def sample_surface(simplices, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points drawn uniformly by area (2D: length) on flat ``simplices`` (T, d, d): a point
    cloud of a known surface at any density (targets for tests and benchmarks)."""
    s = np.asarray(simplices, dtype=float)
    rng = np.random.default_rng(seed)
    meas, _ = simplex_measures(s)
    k = rng.choice(len(s), size=int(n), p=meas / meas.sum())
    if s.shape[-1] == 2:
        t = rng.random((int(n), 1))
        return s[k, 0] + t * (s[k, 1] - s[k, 0])
    r1, r2 = rng.random((2, int(n), 1))
    q = np.sqrt(r1)
    return (1 - q) * s[k, 0] + q * (1 - r2) * s[k, 1] + q * r2 * s[k, 2]
