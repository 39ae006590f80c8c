"""Self-intersection detection of deformed shells (jaxmorph.mesh.intersection).

Narrow phase against independent brute-force tests, broad phase against O(n²), reference shells
(nothing), interpenetrating states built by hand (the right kind), mirror planes, the warning, and
the P2 → linear subdivision (no duplicates, edge-manifold).
"""

import json
import warnings

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

import jaxmorph  # noqa: F401
from jaxmorph.materials import NeoHookean
from jaxmorph.metrics import (IntersectionReport, SelfIntersectionWarning, p2_to_linear, shell_self_intersection,
                              surfaces_self_intersection, triangle_intersections)
from jaxmorph.mesh.intersection import _shell_surfaces
from jaxmorph.mesh.tritri import _grid_pairs, _narrow
from jaxmorph.shell import capped_tube, cylinder, hemisphere, plate, shell_problem

MAT = NeoHookean.from_E_nu(1.0, 0.3)
T0 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])


def _pair(U, V, tol=1e-9):
    """Do two single triangles intersect (public API, set A vs set B)?"""
    r = triangle_intersections(np.asarray(U, float), [[0, 1, 2]], np.asarray(V, float), [[0, 1, 2]], tol=tol)
    assert r.shape[1] == 2
    return r.shape[0] == 1


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


# ----------------------------------------------------------------------------------------------
# independent brute force (generic position: no tolerance needed)
# ----------------------------------------------------------------------------------------------
def _seg_tri_mt(p, q, T):
    """Möller–Trumbore: segments pq (K, 3) cross triangles T (K, 3, 3)."""
    d, e1, e2 = q - p, T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    h = np.cross(d, e2)
    det = np.sum(e1 * h, -1)
    f = 1.0 / det
    s = p - T[:, 0]
    u = f * np.sum(s * h, -1)
    qv = np.cross(s, e1)
    v = f * np.sum(d * qv, -1)
    t = f * np.sum(e2 * qv, -1)
    return (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _brute_3d(U, V):
    """Two triangles in general position intersect iff an edge of one crosses the other."""
    hit = np.zeros(U.shape[0], bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        hit |= _seg_tri_mt(U[:, a], U[:, b], V) | _seg_tri_mt(V[:, a], V[:, b], U)
    return hit


def _brute_2d(U, V):
    """Coplanar (2D) triangles overlap iff two edges cross or a vertex lies in the other."""
    cr = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    hit = np.zeros(U.shape[0], bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        for c, d in ((0, 1), (1, 2), (2, 0)):
            p, r, q, s = U[:, a], U[:, b] - U[:, a], V[:, c], V[:, d] - V[:, c]
            den = cr(r, s)
            t, u = cr(q - p, s) / den, cr(q - p, r) / den
            hit |= (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)

    def inside(P, T):
        M = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]], -1)  # (K, 2, 2)
        lam = np.linalg.solve(M, (P - T[:, 0])[..., None])[..., 0]
        return (lam >= 0).all(-1) & (lam.sum(-1) <= 1)

    for a in range(3):
        hit |= inside(U[:, a], V) | inside(V[:, a], U)
    return hit


# ----------------------------------------------------------------------------------------------
# narrow phase
# ----------------------------------------------------------------------------------------------
def test_two_triangles():
    assert _pair(T0, [[0.2, 0.2, -1], [0.3, 0.2, 1], [0.2, 0.3, 1]])  # crossing
    assert not _pair(T0, T0 + [0, 0, 0.1])  # parallel, separated
    assert not _pair(T0, [[0.2, 0.2, 1e-6], [0.3, 0.2, 1], [0.2, 0.3, 1]])  # vertex just above
    assert _pair(T0, [[0.2, 0.2, 1e-12], [0.3, 0.2, 1], [0.2, 0.3, 1]])  # vertex touches within tol
    assert _pair(T0, [[0.2, 0.2, 0.0], [0.3, 0.2, 1], [0.2, 0.3, 1]])  # vertex touches exactly
    assert _pair(T0, [[0, -1e-12, 0], [1, -1e-12, 0], [0.5, -1, 0.3]])  # edge on edge within tol
    assert not _pair(T0, [[0, -1e-6, 0], [1, -1e-6, 0], [0.5, -1, 0.3]])
    assert _pair(T0, [[1.0, 0, 0], [2, 0, 0], [1, 1, 1]])  # corner to corner
    assert _pair(T0, [[0.2, 0.2, 0], [2, 0.2, 0], [0.2, 2, 0]])  # coplanar overlapping
    assert _pair(T0, [[0.1, 0.1, 0], [0.2, 0.1, 0], [0.1, 0.2, 0]])  # coplanar nested
    assert _pair(T0, [[0.5, 0.5, 0], [1, 1, 0], [0.3, 1.2, 0]])  # coplanar touching at a vertex
    assert not _pair(T0, [[1.0, 1, 0], [2, 1, 0], [1, 2, 0]])  # coplanar disjoint
    assert not _pair(T0, [[0.6, 0.6, 0], [2, 1, 0], [1, 2, 0]])  # coplanar, across the hypotenuse
    # degenerate (sliver / point) triangles are segments and points
    assert _pair(T0, [[0.2, 0.2, -1], [0.2, 0.2, 1], [0.2, 0.2, 0.5]])
    assert not _pair(T0, [[2.2, 0.2, -1], [2.2, 0.2, 1], [2.2, 0.2, 0.5]])
    assert _pair([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0.5, -1, 0], [0.5, 1, 0], [0.5, 0, 0]])
    assert not _pair([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0.5, -1, 0.1], [0.5, 1, 0.1], [0.5, 0, 0.1]])
    assert _pair(T0, [[0.3, 0.3, 0]] * 3) and not _pair(T0, [[0.3, 0.3, 1e-3]] * 3)


def test_narrow_phase_matches_brute_force():
    rng = np.random.default_rng(0)
    K = 3000
    U, V = rng.uniform(size=(K, 3, 3)), rng.uniform(size=(K, 3, 3))
    ref = _brute_3d(U, V)
    assert 0.1 < ref.mean() < 0.9
    np.testing.assert_array_equal(_narrow(U, V, 1e-9), ref)
    np.testing.assert_array_equal(_narrow(V, U, 1e-9), ref)
    # coplanar pairs in random planes
    U2, V2 = rng.uniform(size=(K, 3, 2)), rng.uniform(size=(K, 3, 2)) + [0.4, 0.0]
    ref = _brute_2d(U2, V2)
    assert 0.1 < ref.mean() < 0.9
    R, off = _rotation(rng), rng.normal(size=3)
    lift = lambda X: np.concatenate([X, np.full(X.shape[:-1] + (1,), 0.3)], -1) @ R.T + off
    np.testing.assert_array_equal(_narrow(lift(U2), lift(V2), 1e-9), ref)


def _soup(rng, n, size=0.12):
    c = rng.uniform(size=(n, 1, 3))
    s = np.where(rng.uniform(size=(n, 1, 1)) < 0.05, 5 * size, size)  # a few large ones
    P = (c + s * rng.normal(size=(n, 3, 3))).reshape(-1, 3)
    t = np.arange(3 * n).reshape(n, 3)
    # share some vertex indices (neighbours in the sense of the self-test)
    k = rng.choice(n, n // 5, replace=False)
    t[k, 0] = t[rng.choice(n, k.size), 1]
    return P, t


def test_broad_phase_matches_brute_force():
    rng = np.random.default_rng(1)
    P, t = _soup(rng, 300)
    n = t.shape[0]
    I, J = np.triu_indices(n, 1)
    share = (t[I][:, :, None] == t[J][:, None, :]).any((1, 2))
    I, J = I[~share], J[~share]
    hit = _narrow(P[t[I]], P[t[J]], 1e-9 * np.ptp(P, 0).max())
    ref = np.stack([I[hit], J[hit]], 1)
    assert ref.shape[0] > 50
    np.testing.assert_array_equal(triangle_intersections(P, t), ref)
    # set A against set B
    Q, s = _soup(rng, 250)
    I, J = np.meshgrid(np.arange(n), np.arange(s.shape[0]), indexing="ij")
    I, J = I.ravel(), J.ravel()
    sc = np.ptp(np.concatenate([P, Q]), 0).max()
    hit = _narrow(P[t[I]], Q[s[J]], 1e-9 * sc)
    np.testing.assert_array_equal(triangle_intersections(P, t, Q, s), np.stack([I[hit], J[hit]], 1))
    # the grid hash alone, in small blocks: every overlapping box pair exactly once
    A = P[t]
    lo, hi = A.min(1), A.max(1)
    i, j = _grid_pairs(lo, hi, None, max_pairs=97)
    I, J = np.triu_indices(n, 1)
    over = np.all((lo[I] <= hi[J]) & (lo[J] <= hi[I]), 1)
    got = np.sort(i * n + j)
    np.testing.assert_array_equal(got, np.sort(I[over] * n + J[over]))


# ----------------------------------------------------------------------------------------------
# P2 -> linear
# ----------------------------------------------------------------------------------------------
def _edges(tris):
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    return e


@pytest.mark.parametrize("n", [3, 4])
def test_p2_to_linear_subdivided_cap(n):
    m = hemisphere(radius=1.0, n_theta=12, n_phi=4, thickness=0.05, hole_deg=0.0, theta=(0.0, 2 * np.pi))
    pts, tris = p2_to_linear(m.points, m.cells, n)
    E = m.cells.shape[0]
    assert tris.shape == (n * n * E, 3)
    assert np.array_equal(np.unique(tris), np.arange(pts.shape[0]))  # all points used
    assert cKDTree(pts).query_pairs(1e-9).__len__() == 0  # no duplicate points
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, atol=2e-3)  # on the P2 cap
    e = _edges(tris)
    _, cnt = np.unique(np.sort(e, 1), axis=0, return_counts=True)
    assert cnt.max() == 2  # edge-manifold
    n_bnd = m.boundary_edges().shape[0]
    assert n_bnd == 12 and np.sum(cnt == 1) == n * n_bnd  # the equator, n segments per P2 edge
    assert np.unique(e, axis=0).shape[0] == e.shape[0]  # consistently oriented
    V, Ed = pts.shape[0], cnt.size
    assert V - Ed + tris.shape[0] == 1  # a disc
    if n % 2 == 0:  # even lattices contain every P2 node
        d, _ = cKDTree(pts).query(m.points)
        assert d.max() < 1e-12
    # subdivide = 2: the 6 nodes, no new points
    p2, t2 = p2_to_linear(m.points, m.cells, 2)
    assert p2.shape == m.points.shape and t2.shape == (4 * E, 3)
    _, c2 = np.unique(np.sort(_edges(t2), 1), axis=0, return_counts=True)
    assert c2.max() == 2 and np.sum(c2 == 1) == 2 * 12


# ----------------------------------------------------------------------------------------------
# shells
# ----------------------------------------------------------------------------------------------
def _state(p, phi):
    """Free unknowns whose apical/basal surfaces are phi of the reference ones (order-2 shell)."""
    X, H = np.asarray(p.points), 0.5 * np.asarray(p.thickness)[:, None] * np.asarray(p.normals)
    a, b = phi(X - H), phi(X + H)
    dev = np.zeros((p.n_points, p.order + 1, 3))
    dev[:, 0] = 0.5 * (a + b) - X
    dev[:, 1] = 0.5 * (b - a) - H
    u = dev.reshape(-1)[np.asarray(p.free)]
    sa, sb, ra, rb = (np.asarray(s) for s in _shell_surfaces(p, jnp.asarray(u), jnp.asarray(1.0)))
    np.testing.assert_allclose(sa, a, atol=1e-12)
    np.testing.assert_allclose(sb, b, atol=1e-12)
    np.testing.assert_allclose(ra, X - H, atol=1e-14)
    return u


def _push(d, half_width=1.0):
    """Push the half y > 0 down by d·cos²(πx / 2a) (|x| < a)."""
    def phi(x):
        g = np.cos(0.5 * np.pi * np.clip(x[:, 0] / half_width, -1, 1)) ** 2
        return np.c_[x[:, 0], x[:, 1] - np.where(x[:, 1] > 0, d * g, 0.0), x[:, 2]]
    return phi


def _clean(r: IntersectionReport):
    assert not r.intersects and all(v == 0 for v in r.n_pairs.values()) and r.locations.shape == (0, 3)


@pytest.mark.parametrize("mesh", [
    cylinder(1.0, 2.0, 16, 4, 0.1),
    capped_tube(1.0, 2.0, n_theta=12, n_z=3, n_cap=3, thickness=0.15),
    hemisphere(radius=1.0, n_theta=12, n_phi=4, thickness=0.1, hole_deg=0.0, theta=(0.0, 2 * np.pi)),
], ids=["cylinder", "capped_tube", "hemisphere"])
def test_reference_shells_do_not_intersect(mesh):
    p = shell_problem(mesh, MAT)
    u0 = np.zeros(p.n_free)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SelfIntersectionWarning)
        for n in (2, 3):
            r = shell_self_intersection(p, u0, subdivide=n)
            _clean(r)
            assert r.min_thickness_ratio == pytest.approx(1.0)
    assert set(r.n_pairs) == {"apical", "basal", "apical-basal", "mirror"}
    assert "no self-intersection" in str(r)


def test_cylinder_pushed_through_itself():
    p = shell_problem(cylinder(1.0, 1.0, 24, 3, 0.1), MAT)
    _clean(shell_self_intersection(p, _state(p, _push(1.5)), warn=False))  # dented, not through
    with pytest.warns(SelfIntersectionWarning, match="self-intersects"):
        r = shell_self_intersection(p, _state(p, _push(2.5)))
    assert r.intersects and r.n_pairs["apical"] > 0 and r.n_pairs["basal"] > 0 and r.n_pairs["apical-basal"] > 0
    assert r.n_pairs["mirror"] == 0
    assert 0 < r.locations.shape[0] <= 20 and r.locations.shape[1] == 3
    assert np.all(r.locations[:, 1] < -0.7)  # where the upper wall passes the lower one (y ≈ −1)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["intersects"] is True and d["n_pairs"] == r.n_pairs and len(d["locations"]) == r.locations.shape[0]
    # no warning when asked not to, and finer linearisation finds it too
    with warnings.catch_warnings():
        warnings.simplefilter("error", SelfIntersectionWarning)
        assert shell_self_intersection(p, _state(p, _push(2.5)), subdivide=3, warn=False).intersects


def test_shell_problem_self_intersections_counts_what_the_check_finds():
    """ShellProblem.self_intersections (what solve() warns on; numpy, from the full nodal
    deviations) against shell_self_intersection (from the free unknowns through the problem's own
    surface maps): the same pair counts, 0 for the reference and the dented cylinder."""
    p = shell_problem(cylinder(1.0, 1.0, 24, 3, 0.1), MAT)
    for d, through in ((0.0, False), (1.5, False), (2.5, True)):
        u = _state(p, _push(d)) if d else np.zeros(p.n_free)
        r = shell_self_intersection(p, u, warn=False)
        n = p.self_intersections(np.asarray(p.full_displacement(jnp.asarray(u))))
        assert n == sum(v for k, v in r.n_pairs.items() if k != "mirror")
        assert (n > 0) == through


def test_apical_surfaces_pushed_past_each_other_across_lumen():
    # flattened tube: apical surfaces at y ≈ ±0.25 across the lumen, basal at ±0.35
    p = shell_problem(cylinder((1.0, 0.3), 1.0, 48, 3, 0.1), MAT)
    _clean(shell_self_intersection(p, _state(p, _push(0.45)), warn=False))  # lumen narrowed, open
    r = shell_self_intersection(p, _state(p, _push(0.55)), warn=False)  # apical past apical only
    assert r.intersects and r.n_pairs["apical"] > 0
    assert r.n_pairs["basal"] == 0 and r.n_pairs["apical-basal"] == 0 and r.n_pairs["mirror"] == 0
    r = shell_self_intersection(p, _state(p, _push(0.65)), warn=False)  # now into the other wall
    assert r.n_pairs["apical"] > 0 and r.n_pairs["apical-basal"] > 0


def _fold(x, r=0.2, alpha=0.5, at=2.0):
    """A plate z = 0 bent up by π + α around a radius r at x = `at`, the flap then straight: maps
    (x, y, z) (z through the thickness) to the folded body; the flap passes through the plate."""
    s = x[:, 0]
    phi = np.clip((s - at) / r, 0.0, np.pi + alpha)
    straight = np.maximum(s - at - r * (np.pi + alpha), 0.0)
    cx = np.where(s <= at, s, at + r * np.sin(phi)) + straight * np.cos(phi)
    cz = np.where(s <= at, 0.0, r * (1 - np.cos(phi))) + straight * np.sin(phi)
    tx, tz = np.cos(phi), np.sin(phi)
    return np.c_[cx - x[:, 2] * tz, x[:, 1], cz + x[:, 2] * tx]


def test_plate_folded_through_itself_plain_arrays():
    m = plate(4.0, 1.0, 40, 4, thickness=0.1)
    H = m.thickness[:, None] * m.normals / 2
    ra, rb = m.points - H, m.points + H
    # folded without crossing (shorter flap): nothing; folded through: every kind but mirror
    r = surfaces_self_intersection(_fold(ra, alpha=-0.3), _fold(rb, alpha=-0.3), m.cells, reference=(ra, rb))
    _clean(r)
    assert r.min_thickness_ratio == pytest.approx(1.0)
    with pytest.warns(SelfIntersectionWarning):
        r = surfaces_self_intersection(_fold(ra), _fold(rb), m.cells, reference=(ra, rb))
    assert r.n_pairs["apical"] > 0 and r.n_pairs["basal"] > 0 and r.n_pairs["apical-basal"] > 0
    assert r.n_pairs["mirror"] == 0
    assert np.all(np.abs(r.locations[:, 2]) < 0.2) and np.all((r.locations[:, 0] > 0.7) & (r.locations[:, 0] < 1.9))
    # crushing: basal moved half way to the apical surface
    r = surfaces_self_intersection(ra, 0.5 * (ra + rb), m.cells, reference=(ra, rb), warn=False)
    assert not r.intersects and r.min_thickness_ratio == pytest.approx(0.5)
    assert surfaces_self_intersection(ra, rb, m.cells).to_dict()["min_thickness_ratio"] is None


def test_mirror_plane():
    p = shell_problem(cylinder(1.0, 1.0, 12, 3, 0.1, theta=(0.0, np.pi)), MAT)  # y ≥ 0, plane y = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", SelfIntersectionWarning)
        _clean(shell_self_intersection(p, np.zeros(p.n_free), mirror_planes=[(1, 0.0)]))
    down = _state(p, lambda x: x - [0.0, 0.3, 0.0])
    with pytest.warns(SelfIntersectionWarning, match="mirror"):
        r = shell_self_intersection(p, down, mirror_planes=[("y", 0.0)])
    assert r.n_pairs["mirror"] > 0 and np.all(r.locations[:, 1] < 0.3)
    assert r.n_pairs["apical"] == r.n_pairs["basal"] == r.n_pairs["apical-basal"] == 0  # a rigid motion
    # without the plane the translated half cylinder is fine; a plane it does not cross: fine
    _clean(shell_self_intersection(p, down, warn=False))
    _clean(shell_self_intersection(p, down, mirror_planes=[(1, -2.0)], warn=False))
    # a full cylinder is symmetric about y = 0: no side to keep
    m = cylinder(1.0, 1.0, 12, 2, 0.1)
    H = m.thickness[:, None] * m.normals / 2
    with pytest.raises(ValueError, match="mirror plane"):
        surfaces_self_intersection(m.points - H, m.points + H, m.cells, mirror_planes=[(1, 0.0)])
