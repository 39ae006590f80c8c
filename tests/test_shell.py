"""The thick shell (quadratic-director 3D-shell on P2 triangles): the exact cases of SHELL.md.

Default suite: growth patch test, rigid modes, membrane patch test, strip → arc, Timoshenko
bilayer, autodiff. ``-m slow``: the shell obstacle course (Scordelis–Lo, pinched cylinder,
pinched hemisphere), the comparison with P2 tetrahedra, and gradients through the equilibrium.
"""

import equinox as eqx
import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy.optimize import brentq

import jaxmorph  # noqa: F401
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.materials import MooneyRivlin, NeoHookean
from jaxmorph.shell import (ORDER_RULE, ShellMesh, blend_isotropic, capped_tube, clamp, cube_sphere, cylinder,
                            default_order, fix, follower_pressure, hemisphere, plate, point_load, pole_weight,
                            pressure, shell_frames, shell_problem, strip, symmetry_plane)
from jaxmorph.shell.extrude import extrude_tets
from jaxmorph.solve import NewtonOptions, linear_response, solve

MAT = NeoHookean.from_E_nu(1.0, 0.3)


# compiled once per problem shape (op-by-op evaluation of the shell energy is slow)
_energy = eqx.filter_jit(lambda p, u: p.energy(u))
_residual = eqx.filter_jit(lambda p, u: p.residual(u))
_hessian_values = eqx.filter_jit(lambda p, u: p.hessian_values(u))
_dense_hessian = eqx.filter_jit(lambda p, u: jax.hessian(p.energy)(u))
_element_hessians = eqx.filter_jit(lambda p, u: (p.element_hessians(u), p.element_hessians_autodiff(u)))


def _dense_K(p, u=None):
    u = jnp.zeros(p.n_free) if u is None else u
    return p.pattern.csr(np.asarray(_hessian_values(p, u))).toarray()


def _random_rotation(seed):
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


# ------------------------------------------------------------------------------------------
# meshes
# ------------------------------------------------------------------------------------------
def test_generators_give_oriented_meshes_with_analytic_normals():
    tube = capped_tube((1.0, 0.6), 2.0, None, 8, 4, 3, 0.1)  # elliptical, closed seam, pole
    assert tube.nodes("pole").size == 1
    # the half-ellipsoid cap meets the tube with the same normal; normals are unit and outward
    X, n = tube.points, tube.normals
    g = np.column_stack([X[:, 0] / 1.0**2, X[:, 1] / 0.6**2, np.zeros(len(X))])
    cap = X[:, 2] > 2.0
    g[cap, 2] = (X[cap, 2] - 2.0) / 0.8**2
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    np.testing.assert_allclose(n, g, atol=1e-12)
    # closed surface: no boundary edge except the base ring
    be = tube.boundary_edges()
    assert np.allclose(X[be.ravel(), 2], 0.0)
    for m in (cylinder(1.0, 1.0, 8, 2, 0.1), hemisphere(10.0, 4, 4, 0.04), plate(1, 1, 3, 3, 0.1, distort=0.3)):
        assert m.n_cells > 0  # the constructor checked the orientation
    with pytest.raises(MeshError):
        m = plate(1, 1, 1, 1, 0.1)
        ShellMesh(m.points, m.cells[:, [0, 2, 1, 5, 4, 3]], m.normals, m.thickness)


def test_cube_sphere_is_pole_free_with_nodes_and_normals_on_the_sphere():
    R = 2.0
    for region, n_cells, cuts in (("sphere", 6 * 72, ()), ("hemisphere", 3 * 72, (2,)),
                                  ("octant", 3 * 9 * 2, (0, 1, 2))):
        m = cube_sphere(R, 6, 0.2, region)
        assert m.n_cells == n_cells  # the constructor checked the orientation along the normals
        np.testing.assert_allclose(np.linalg.norm(m.points, axis=1), R, rtol=1e-15)  # midpoints too
        np.testing.assert_allclose(m.normals, m.points / R, atol=1e-15)
        th, ph = m.params.T
        np.testing.assert_allclose(m.points, R * np.column_stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th),
                                                                  np.cos(ph)]), atol=1e-14)
        # no slivers: every triangle of vertices has angles in [30°, 120°] and areas within √2
        P = m.points[m.cells[:, :3]]
        e = [P[:, (i + 2) % 3] - P[:, (i + 1) % 3] for i in range(3)]
        cos = [-np.sum(e[(i + 1) % 3] * e[(i + 2) % 3], 1) / np.linalg.norm(e[(i + 1) % 3], axis=1) /
               np.linalg.norm(e[(i + 2) % 3], axis=1) for i in range(3)]
        ang = np.degrees(np.arccos(np.array(cos)))
        assert ang.min() > 30.0 and ang.max() < 120.0
        area = np.linalg.norm(np.cross(e[0], e[1]), axis=1)
        assert area.max() / area.min() < np.sqrt(2)
        # the boundary is exactly the cut planes, each with its node and edge set
        be = m.boundary_edges()
        on_cut = np.zeros(be.shape[0], bool)
        for c, names in ((0, ("x0", "theta1")), (1, ("y0", "theta0")), (2, ("z0", "equator"))):
            if c not in cuts:
                assert not any(k in m.node_sets for k in names)
                continue
            for k in names:
                assert np.all(m.points[m.nodes(k), c] == 0.0)
                assert np.all(m.points[m.edges(k), c] == 0.0)
            assert np.sum(m.points[:, c] == 0.0) == m.nodes(names[0]).size
            on_cut |= np.all(m.points[be, c] == 0.0, axis=1)
        assert np.all(on_cut) and (be.shape[0] > 0) == bool(cuts)
    # the closed sphere: Euler characteristic V − E + F = 2 on the vertices
    m = cube_sphere(1.0, 4)
    verts = np.unique(m.cells[:, :3])
    assert verts.size - (m.n_points - verts.size) + m.n_cells == 2
    with pytest.raises(ValueError):
        cube_sphere(1.0, 5, region="octant")


def test_curvature_estimate_and_the_default_order():
    np.testing.assert_allclose(cube_sphere(3.0, 4, 0.1, "octant").curvature(), 1 / 3.0, rtol=1e-12)
    np.testing.assert_allclose(cylinder(2.0, 1.0, 8, 2, 0.1).curvature(), 0.5, rtol=1e-12)  # the hoop direction
    assert np.all(plate(1, 1, 2, 2, 0.1).curvature() == 0.0)
    # p from the largest H/R: 2 on thin shells, 3 to 0.4, 4 to 0.8 (ORDER_RULE)
    assert [lim for lim, _ in ORDER_RULE] == sorted(lim for lim, _ in ORDER_RULE)
    for hr, p in ((0.0, 2), (0.1, 2), (0.19, 2), (0.25, 3), (0.39, 3), (0.5, 4), (0.75, 4), (0.9, 5), (1.2, 6)):
        m = plate(1, 1, 1, 1, 0.1) if hr == 0 else cube_sphere(1.0, 2, hr, "octant")
        assert default_order(m) == p, hr
    m = cube_sphere(1.0, 2, 0.75, "octant")
    assert shell_problem(m, MAT).order == 4 and shell_problem(m, MAT, order=2).order == 2  # explicit p honoured
    # the thickest node decides
    H = np.where(m.points[:, 2] > 0.9, 0.3, 0.1)
    assert default_order(m.with_thickness(H)) == 3


def test_thickness_beyond_the_radius_of_curvature_is_rejected():
    with pytest.raises(MeshError, match="det"):
        shell_problem(cylinder(0.1, 1.0, 8, 2, 0.25), MAT)


def test_shell_frames_are_hoop_axial_normal_on_a_cylinder():
    m = cylinder(2.0, 1.0, 8, 2, 0.2, theta=(0.0, np.pi))
    p = shell_problem(m, MAT, axis=(0.0, 0.0, 1.0))
    Fr = np.asarray(p.growth.frames)
    X = np.asarray(p.quadrature_points()).reshape(Fr.shape[:2] + (3,))
    er = X * [1, 1, 0]
    er /= np.linalg.norm(er, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(Fr[..., 2] * er, -1)), 1.0, atol=1e-3)  # n radial (P2 geometry)
    np.testing.assert_allclose(Fr[..., 1], np.broadcast_to([0, 0, 1.0], X.shape), atol=1e-12)  # e_z axial
    np.testing.assert_allclose(np.einsum("epki,epkj->epij", Fr, Fr), np.broadcast_to(np.eye(3), Fr.shape), atol=1e-12)
    # an umbilic (axis ∥ n) still gets an orthonormal frame
    f = shell_frames(np.eye(3)[None], axis=(0.0, 0.0, 1.0))[0]
    np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-12)


def test_isotropic_blend_near_a_pole_keeps_the_area_growth():
    lam = np.array([[1.4, 1.1, 0.9], [1.4, 1.1, 0.9]])
    w = pole_weight(np.array([[0.0, 0.0, 1.0], [0.0, 2.0, 1.0]]), (0.0, 0.0, 1.0), 0.5)
    np.testing.assert_allclose(w, [0.0, 1.0])
    b = np.asarray(blend_isotropic(lam, w))
    np.testing.assert_allclose(b[0], [np.sqrt(1.54), np.sqrt(1.54), 0.9])
    np.testing.assert_allclose(b[1], lam[1])
    np.testing.assert_allclose(b[:, 0] * b[:, 1], lam[:, 0] * lam[:, 1])


def test_pressure_and_point_loads_have_the_right_resultant():
    m = cylinder(1.0, 2.0, 8, 2, 0.2, theta=(0.0, np.pi / 2))
    p = shell_problem(m, MAT, loads=[pressure(3.0, "apical"), point_load([0, 1], (0.0, 0.0, 2.0))], order=3)
    f = np.asarray(p.load).reshape(m.n_points, 4, 3)
    # resultant of the apical pressure on the inner quarter cylinder r = 0.9: p r L (1, 1, 0)
    total = f[:, 0].sum(axis=0) - [0, 0, 4.0]
    np.testing.assert_allclose(total, [3.0 * 0.9 * 2.0, 3.0 * 0.9 * 2.0, 0.0], rtol=1e-4, atol=1e-9)
    # the work-conjugate of u^k of a load on the surface ζ = −1 is (−1)^k times that of u⁰
    press = shell_problem(m, MAT, loads=[pressure(3.0, "apical")], order=3)
    fp = np.asarray(press.load).reshape(m.n_points, 4, 3)
    np.testing.assert_allclose(fp[:, 1:], (-1.0) ** np.arange(1, 4)[None, :, None] * fp[:, :1], atol=1e-12)


# ------------------------------------------------------------------------------------------
# exact cases
# ------------------------------------------------------------------------------------------
def _lame_radial_displacement(a, b, p, E, nu, r):
    """Lamé's thick sphere (linear elasticity): inner radius a, outer b, internal pressure p.
    u_r = A r + B/r² with σ_rr = 3K A − 4μ B/r³, σ_rr(a) = −p, σ_rr(b) = 0."""
    mu, K = E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu))
    A = p * a**3 / (3 * K * (b**3 - a**3))
    B = p * a**3 * b**3 / (4 * mu * (b**3 - a**3))
    return A * r + B / r**2


@pytest.mark.parametrize("h_over_r", [0.25, 0.75])
def test_thick_sphere_under_internal_pressure_matches_lame_with_defaults(h_over_r):
    # octant of a pole-free sphere, three symmetry planes; a small dead pressure on the reference
    # inner surface along the reference normal is the linear theory's internal pressure
    R, H, pr = 1.0, h_over_r, 1e-4
    m = cube_sphere(R, 8, H, "octant")
    bcs = [symmetry_plane("x0", 0), symmetry_plane("y0", 1), symmetry_plane("z0", 2)]
    for nu in (0.3, 0.2):
        p = shell_problem(m, NeoHookean.from_E_nu(1.0, nu), bcs, [pressure(pr, "apical")])  # default order
        u = linear_response(p)
        for zeta in (-1.0, 0.0, 1.0):
            ur = np.sum((np.asarray(p.surface(u, zeta)) - np.asarray(p.reference_surface(zeta))) * m.normals, axis=1)
            exact = _lame_radial_displacement(R - H / 2, R + H / 2, pr, 1.0, nu, R + zeta * H / 2)
            assert np.abs(ur.mean() / exact - 1) < 3e-3, (nu, zeta, ur.mean() / exact - 1)
            assert np.ptp(ur) < 5e-3 * exact, (nu, zeta, np.ptp(ur) / exact)  # uniform around the sphere
            # and purely radial
            ut = (np.asarray(p.surface(u, zeta)) - np.asarray(p.reference_surface(zeta))) - ur[:, None] * m.normals
            assert np.max(np.linalg.norm(ut, axis=1)) < 5e-3 * exact


def _octant_sphere(n, H, loads, nu=0.3):
    m = cube_sphere(1.0, n, H, "octant")
    bcs = [symmetry_plane("x0", 0), symmetry_plane("y0", 1), symmetry_plane("z0", 2)]
    return m, shell_problem(m, NeoHookean.from_E_nu(1.0, nu), bcs, loads)


@pytest.mark.slow  # cold-cache compilation ~20-35 s: the default suite was 12.3 min on a fresh clone
def test_follower_pressure_is_the_dead_pressure_to_first_order_with_an_exact_tangent():
    m, dead = _octant_sphere(2, 0.25, [pressure(1e-3)])
    _, fol = _octant_sphere(2, 0.25, [follower_pressure(1e-3)])
    u0 = jnp.zeros(fol.n_free)
    assert abs(float(_energy(fol, u0))) < 1e-15  # −p (V − V_ref): zero in the reference state
    # the same residual at the reference, hence the same linear response
    np.testing.assert_allclose(_residual(fol, u0), _residual(dead, u0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(linear_response(fol), linear_response(dead), rtol=1e-12, atol=1e-18)
    # the enclosed volume (1/3)∫ x·n da of the apical surface converges to the octant of the ball
    # of radius a = R − H/2 like the P2 geometry, O(h⁴) (measured −5.6e-3 at n = 2, −4.5e-4 at n = 4)
    errs = []
    for n in (2, 4):
        q = fol if n == 2 else _octant_sphere(4, 0.25, [follower_pressure(1e-3)])[1]
        V = jnp.sum(jax.vmap(q._enclosed_volumes)(q.nodal_unknowns(jnp.zeros(q.n_free))[q.cells]))
        errs.append(abs(float(V) / (np.pi / 6 * 0.875**3) - 1))
    assert errs[1] < 1e-3 and errs[0] / errs[1] > 8
    # the tangent (load stiffness included) is the autodiff Hessian, away from the reference
    u = jnp.asarray(np.random.default_rng(1).normal(size=fol.n_free)) * 1e-2
    Ka, Kb = _element_hessians(fol, u)
    np.testing.assert_allclose(Ka, Kb, rtol=0, atol=1e-12 * float(jnp.abs(Kb).max()))
    K = _dense_K(fol, u)
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-13 * np.abs(K).max())  # conservative
    # the follower load's work on a uniform radial move Δ of the apical surface is p ΔV, the dead
    # load's p A Δ: the energies differ by p (V(a + Δ) − V(a) − A(a) Δ) = p π/6 (3aΔ² + Δ³)
    a, d = 0.875, 0.01
    w = np.zeros((m.n_points, fol.order + 1, 3))
    w[:, 0] = d * m.normals
    uf = jnp.asarray(w.reshape(-1)[np.asarray(fol.free)])
    gap = float(_energy(dead, uf) - _energy(fol, uf))
    assert gap == pytest.approx(1e-3 * np.pi / 6 * (3 * a * d**2 + d**3), rel=2e-2)


def _neo_hookean_sphere_inflation(a, b, p, mu, lam, degree=10, n_quad=40):
    """Inner and outer radii of a compressible neo-Hookean thick sphere (W = μ/2 (I1 − 3) − μ ln J
    + λ/2 ln² J) under pressure p on its deformed inner surface, by an independent 1D radial
    model: r(R) = R + Σ c_k P_k(s) (Legendre, s ∈ [−1, 1] across [a, b]) minimising
    ∫ W R² dR − p (r(a)³ − a³)/3 (per 4π), Newton in c."""
    s, w = np.polynomial.legendre.leggauss(n_quad)
    R = 0.5 * (a + b) + 0.5 * (b - a) * s
    V = np.polynomial.legendre.legvander(s, degree)
    dV = np.stack([np.polynomial.legendre.legval(s, np.polynomial.legendre.legder(e)) for e in np.eye(degree + 1)],
                  1) * 2 / (b - a)
    Va, Vb = np.polynomial.legendre.legvander(np.array([-1.0, 1.0]), degree)

    def energy(c):
        r, dr = R + V @ c, 1.0 + dV @ c
        lnJ = jnp.log(dr * (r / R) ** 2)
        W = 0.5 * mu * (dr**2 + 2 * (r / R) ** 2 - 3) - mu * lnJ + 0.5 * lam * lnJ**2
        return 0.5 * (b - a) * jnp.sum(w * W * R**2) - p / 3 * ((a + Va @ c) ** 3 - a**3)

    c, grad, hess = jnp.zeros(degree + 1), jax.jit(jax.grad(energy)), jax.jit(jax.hessian(energy))
    for _ in range(40):
        dc = jnp.linalg.solve(hess(c), -grad(c))
        c = c + dc
        if float(jnp.abs(dc).max()) < 1e-14:
            break
    return float(a + Va @ c), float(b + Vb @ c)


@pytest.mark.slow  # ~17 s with an empty cache; the first-order follower test keeps the path in the default suite
def test_follower_pressure_inflates_a_sphere_like_the_exact_neo_hookean_answer():
    # H/R = 0.1, p = 0.03 E: the inner radius grows by 17.7 %; a dead load of the same size is
    # 4.6 % short of it (measured), the follower load within 1e-4 (n = 4: 4e-5, n = 8: 3e-6)
    H, pr = 0.1, 0.03
    m, p = _octant_sphere(4, H, [follower_pressure(pr)])
    ra, rb = _neo_hookean_sphere_inflation(1 - H / 2, 1 + H / 2, pr, float(MAT.mu), float(MAT.lmbda))
    assert ra / (1 - H / 2) > 1.15  # finite strain
    r = solve(p, steps=2, opts=NewtonOptions(rtol=1e-11))
    assert r.converged
    u = jnp.asarray(r.u_free)
    for zeta, exact in ((-1.0, ra), (1.0, rb)):
        radius = np.linalg.norm(np.asarray(p.surface(u, zeta)), axis=1)
        assert np.abs(radius / exact - 1).max() < 1e-3, zeta
        assert abs(radius.mean() / exact - 1) < 1e-4, zeta


def test_growth_patch_test_on_a_curved_mesh():
    """G = 1.3 I on an elliptical capped tube (curved, with a pole; two thickness layers) ⇒
    x = 1.3 X, zero energy."""
    m = capped_tube((1.0, 0.7), 1.0, None, 4, 2, 2, 0.2, theta=(0.0, np.pi / 2))
    bcs = [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), symmetry_plane("base", 2)]
    p = shell_problem(m, MAT, bcs, order=2, layers=[0.3], stretches=[1.3, 1.3, 1.3])
    r = solve(p, steps=1, opts=NewtonOptions(rtol=1e-12))
    U = np.asarray(p.nodal_unknowns(jnp.asarray(r.u_free)))
    U_exact = 1.3 * np.asarray(p.reference_unknowns())
    assert r.converged
    assert np.abs(U - U_exact).max() < 1e-10
    muV = float(MAT.mu) * float(p.volume)
    assert abs(r.energy) / muV < 1e-12
    # and the exact state itself, inserted directly, has zero energy
    dev = (U_exact - np.asarray(p.reference_unknowns())).reshape(-1)[np.asarray(p.free)]
    assert abs(float(_energy(p, jnp.asarray(dev)))) / muV < 1e-12


def test_rigid_motion_of_a_curved_shell_has_zero_energy():
    m = hemisphere(1.0, 4, 3, 0.15, hole_deg=20.0)
    p = shell_problem(m, MAT, order=3)
    Q, c = _random_rotation(3), np.array([0.3, -1.0, 2.0])
    Uref = np.asarray(p.reference_unknowns())
    U = Uref @ Q.T
    U[:, 0] += c
    dev = jnp.asarray((U - Uref).reshape(-1))
    assert abs(float(_energy(p, dev))) < 1e-13 * float(MAT.mu) * float(p.volume)
    assert np.abs(np.asarray(_residual(p, dev))).max() < 1e-12 * float(p.force_scale())


@pytest.mark.parametrize("plane", ["full", "reduced"])
def test_free_element_and_free_patch_have_exactly_six_zero_modes(plane):
    patch = cylinder(1.0, 0.5, 2, 1, 0.2, theta=(0.0, np.pi / 2))
    used = np.unique(patch.cells[:1])
    one = ShellMesh(patch.points[used], np.searchsorted(used, patch.cells[:1]), patch.normals[used],
                    patch.thickness[used])
    for m in (one, patch):
        ev = np.linalg.eigvalsh(_dense_K(shell_problem(m, MAT, order=2, plane=plane)))
        small = np.abs(ev) < 1e-9 * ev[-1]
        assert small.sum() == 6, ev[:8] / ev[-1]
        assert ev[6] > 1e-6 * ev[-1]


def test_membrane_patch_test_on_a_distorted_flat_patch():
    """Boundary fibres moved affinely in plane (x_α = (F0 X)_α) ⇒ affine midsurface, director
    λ3 H/2 n with σ33 = 0, u² = 0 — to round-off.

    The lateral boundary condition is on the whole fibre's in-plane motion (u⁰ = F0 X and the
    in-plane parts of u¹, u² zero). Prescribing u⁰ alone is *not* enough: the free ζ²-term of
    the boundary fibres then feels the lateral traction ∫ ζ² P·N dζ ≠ 0 and the edges warp
    (measured: |u²| ≈ 0.25 H/2 at the edge), so the affine state is not the discrete solution.
    """
    F0 = np.array([[1.2, 0.15, 0.0], [0.05, 0.9, 0.0], [0.0, 0.0, 1.0]])
    mu, lm = float(MAT.mu), float(MAT.lmbda)
    j0 = np.linalg.det(F0)
    l3 = brentq(lambda l: mu * (l - 1 / l) + lm * np.log(j0 * l) / l, 0.3, 3.0)  # P33 = 0
    H = 0.1
    m = plate(1.0, 1.0, 4, 4, H, distort=0.25, distort_mid=0.08, seed=3)
    edge = np.unique(m.boundary_edges())
    bcs = [fix(edge, 0, None, lambda X: X @ F0.T - X), fix(edge, [1, 2], [0, 1], 0.0)]
    p = shell_problem(m, MAT, bcs, order=2)
    r = solve(p, steps=2, opts=NewtonOptions(rtol=1e-13))
    U = np.asarray(p.nodal_unknowns(jnp.asarray(r.u_free)))
    assert r.converged
    assert np.abs(U[:, 0] - m.points @ F0.T).max() < 1e-10
    assert np.abs(U[:, 1] - [0.0, 0.0, l3 * H / 2]).max() / (H / 2) < 1e-10
    assert np.abs(U[:, 2]).max() / (H / 2) < 1e-10


def _strip_arc(n, material=MAT, order=2):
    """Strip [0, 1] × [0, 0.1] (half of width 0.2), H = 0.1, λ_axial = λ0 + a ζ with
    κ = 2a/(λ0 H) = π: the modelled unit length becomes a half circle. Symmetry planes X = 0,
    Y = 0 and u⁰_z pinned at the origin (the translation normal to the strip)."""
    L, W, H, lam0, kappa = 1.0, 0.1, 0.1, 1.0, np.pi
    a = kappa * lam0 * H / 2
    m = strip(L, W, n, 2, H)
    o = m.nearest_node((0.0, 0.0, 0.0))
    bcs = [symmetry_plane("xmin", 0), symmetry_plane("ymin", 1), fix([o], 0, 2)]
    stretch = lambda X, z, l: np.stack(np.broadcast_arrays(1.0, lam0 + a * z[None, None, :], 1.0), -1) \
        * np.ones(X.shape[:-1] + (1,))
    p = shell_problem(m, material, bcs, order=order, axis=(1.0, 0.0, 0.0), stretches=stretch)
    r = solve(p, steps=4)
    x = np.asarray(p.surface(jnp.asarray(r.u_free)))
    R = 1.0 / kappa
    # circle fit of the deformed midsurface nodes in the xz-plane
    A = np.column_stack([2 * x[:, 0], 2 * x[:, 2], np.ones(len(x))])
    c = np.linalg.lstsq(A, x[:, 0] ** 2 + x[:, 2] ** 2, rcond=None)[0]
    R_fit = np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
    phi = lam0 * m.points[:, 0] / R
    exact = np.column_stack([R * np.sin(phi), m.points[:, 1], -R + R * np.cos(phi)])
    tip = m.nodes("xmax")
    return dict(converged=r.converged, energy=r.energy, radius_error=abs(R_fit - R) / R,
                tip_error=np.abs(x[tip] - exact[tip]).max() / L, muV=float(p.energy_scale()))


def test_strip_grows_into_a_stress_free_arc():
    coarse, fine = _strip_arc(8), _strip_arc(16)
    assert coarse["converged"] and fine["converged"]
    assert fine["radius_error"] < 2e-3, fine
    assert fine["tip_error"] < 1e-3, fine
    assert coarse["energy"] / fine["energy"] >= 8.0, (coarse["energy"], fine["energy"])
    assert fine["energy"] < 1e-5 * fine["muV"]


def _timoshenko(m, n, h, de):
    return 6 * de * (1 + m) ** 2 / (h * (3 * (1 + m) ** 2 + (1 + m * n) * (m**2 + 1 / (m * n))))


@pytest.mark.parametrize("m, n", [(1.0, 1.0), (0.5, 2.0)])
def test_bilayer_curvature_matches_timoshenko(m, n):
    """ν = 0, Δε = 1e-3 axial eigenstrain in the apical layer (h1/h2 = m, E1/E2 = n), H = 0.05,
    L/H = 20 (half modelled); the full finite-strain solve, curvature from a circle fit of the
    deformed midsurface away from the free end (x ≤ L/2 − 2H)."""
    H, L, de = 0.05, 1.0, 1e-3
    zi = -1.0 + 2.0 * m / (1.0 + m)
    mats = [NeoHookean.from_E_nu(n, 0.0), NeoHookean.from_E_nu(1.0, 0.0)]
    mesh = strip(L / 2, 0.05, 10, 1, H)
    o = mesh.nearest_node((0.0, 0.0, 0.0))
    bcs = [symmetry_plane("xmin", 0), symmetry_plane("ymin", 1), fix([o], 0, 2)]
    stretch = lambda X, z, l: np.stack(np.broadcast_arrays(1.0, np.where(l == 0, 1 + de, 1.0)[None, None, :], 1.0),
                                       -1) * np.ones(X.shape[:-1] + (1,))
    p = shell_problem(mesh, mats, bcs, order=2, layers=[zi], axis=(1.0, 0.0, 0.0), stretches=stretch)
    r = solve(p, steps=1)
    x = np.asarray(p.surface(jnp.asarray(r.u_free)))
    sel = mesh.points[:, 0] <= L / 2 - 2 * H + 1e-12
    A = np.column_stack([2 * x[sel, 0], 2 * x[sel, 2], np.ones(sel.sum())])
    c = np.linalg.lstsq(A, x[sel, 0] ** 2 + x[sel, 2] ** 2, rcond=None)[0]
    kappa = 1.0 / np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
    k_ex = _timoshenko(m, n, H, de)
    assert r.converged
    assert abs(kappa - k_ex) / k_ex < 1e-3, (kappa, k_ex)
    # the linearised (small-strain) solution agrees too
    d = np.asarray(p.full_displacement(linear_response(p)))
    Ap = np.column_stack([np.ones(sel.sum()), mesh.points[sel, 0] ** 2])
    k_lin = abs(2 * np.linalg.lstsq(Ap, d[sel, 2], rcond=None)[0][1])
    assert abs(k_lin - k_ex) / k_ex < 1e-3, (k_lin, k_ex)


# ------------------------------------------------------------------------------------------
# derivatives
# ------------------------------------------------------------------------------------------
def _small_layered_problem():
    m = cylinder(1.0, 0.5, 1, 1, 0.2, theta=(0.0, np.pi / 2))
    rng = np.random.default_rng(0)
    mats = [NeoHookean.from_E_nu(1.0, 0.3), NeoHookean.from_E_nu(2.0, 0.2)]
    p = shell_problem(m, mats, [symmetry_plane("theta0", 1)], [pressure(0.01)], order=3, layers=[0.2],
                      stretches=lambda X, z, l: 1 + 0.1 * rng.random(X.shape[:-1] + (3,)))
    u = 0.02 * jnp.asarray(rng.normal(size=p.n_free))
    return p, u


def test_gradient_matches_finite_differences_and_hessian_is_exact_and_symmetric():
    p, u = _small_layered_problem()
    g = np.asarray(_residual(p, u))
    rng = np.random.default_rng(5)
    for _ in range(3):
        v = rng.normal(size=u.shape)
        h = 1e-6
        fd = float(_energy(p, u + h * v) - _energy(p, u - h * v)) / (2 * h)
        assert abs(fd - g @ v) <= 1e-6 * abs(g @ v)
    H = np.asarray(_dense_hessian(p, u))
    K = _dense_K(p, u)
    np.testing.assert_allclose(K, H, atol=1e-12 * np.abs(H).max())
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()
    Kc, Ka = (np.asarray(a) for a in _element_hessians(p, u))
    np.testing.assert_allclose(Kc, Ka, atol=1e-12 * np.abs(Ka).max())


def test_energy_is_differentiable_in_growth_material_and_thickness():
    p, u = _small_layered_problem()
    s = p.growth.stretches
    f = eqx.filter_jit(lambda s: p.with_stretches(s).energy(u))
    g = np.asarray(eqx.filter_jit(jax.grad(f))(s))
    v = np.random.default_rng(1).normal(size=s.shape)
    h = 1e-6
    fd = float(f(s + h * v) - f(s - h * v)) / (2 * h)
    assert abs(fd - np.sum(g * v)) <= 1e-6 * abs(np.sum(g * v))
    fH = eqx.filter_jit(lambda H: eqx.tree_at(lambda q: q.thickness, p, H).energy(u))
    gH = np.asarray(eqx.filter_jit(jax.grad(fH))(p.thickness))
    w = np.random.default_rng(2).normal(size=gH.shape)
    fdH = float(fH(p.thickness + h * w) - fH(p.thickness - h * w)) / (2 * h)
    assert abs(fdH - gH @ w) <= 1e-6 * abs(gH @ w)


def test_inverted_state_has_infinite_energy_and_bad_inputs_raise():
    m = plate(1.0, 1.0, 1, 1, 0.1)
    p = shell_problem(m, MAT)
    U = np.asarray(p.reference_unknowns()).copy()
    U[:, 1] *= -1.0  # flip the director: det F < 0 everywhere
    dev = jnp.asarray((U - np.asarray(p.reference_unknowns())).reshape(-1))
    assert np.isinf(float(_energy(p, dev)))
    with pytest.raises(ParameterError):
        shell_problem(m, [MAT, MooneyRivlin(0.3, 0.1, 10.0)], layers=[0.0])
    with pytest.raises(ParameterError):
        shell_problem(m, MAT, [clamp("all")])
    with pytest.raises(ParameterError):
        shell_problem(m, MAT, order=0)


def test_extruded_tetrahedra_fill_the_shell_body():
    m = cylinder(1.0, 1.0, 3, 2, 0.3, theta=(0.0, np.pi / 2))
    solid, zeta, node = extrude_tets(m, 4)
    from jaxmorph.elements import element_geometry

    vol = element_geometry(solid).wdet.sum()
    assert abs(vol - np.pi / 2 * 1.0 * 0.3 * 1.0) < 1e-3 * vol  # (π/2) R H L
    np.testing.assert_allclose(solid.points, m.points[node] + zeta[:, None] * 0.5 * m.thickness[node, None]
                               * m.normals[node], atol=1e-14)


# ------------------------------------------------------------------------------------------
# slow: the obstacle course, the solid twin, gradients through the equilibrium
# ------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("case, n, ref, tol", [("scordelis_lo", 16, 0.3024, 0.02),
                                               ("pinched_cylinder", 32, 1.8248e-5, 0.05),
                                               ("pinched_hemisphere", 32, 0.0924, 0.05)])
def test_shell_obstacle_course(case, n, ref, tol):
    from jaxmorph.scenarios import shells as sp

    make = dict(scordelis_lo=sp.scordelis_lo_problem, pinched_cylinder=sp.pinched_cylinder_problem,
                pinched_hemisphere=sp.pinched_hemisphere_problem)[case]
    _, p, measure = make(n)
    value = measure(linear_response(p))
    assert abs(value - ref) / ref < tol, (case, n, value, ref)


def thick_tube_comparison(order, n_plane=8, n_layers=4, thickness=0.25):
    """A thick quarter tube (R = 1, L = 1, H = 0.25) clamped at z = 0, symmetry planes x = 0 and
    y = 0, growth λh = 1 + 0.15 (1+ζ)/2 · z/L, λz = 1 + 0.1 (1−ζ)/2: the shell against the same
    body meshed with tet10 (``n_layers`` through the thickness) on the shell's X(ξ, ζ).
    Returns max |u_shell − u_solid| / max |u_solid| over the nodes of ζ = −1, 0, 1."""
    from jaxmorph.constraints import fix as sfix
    from jaxmorph.elements import element_geometry, get_element
    from jaxmorph.solid import solid_problem

    R, L = 1.0, 1.0

    def lam(X, z):
        s = X[..., 2] / L
        return np.stack([1 + 0.15 * (1 + z) / 2 * s, 1 + 0.10 * (1 - z) / 2 + 0 * s, np.ones_like(s)], -1)

    mesh = cylinder(R, L, n_plane, n_plane, thickness, theta=(0.0, np.pi / 2))
    p = shell_problem(mesh, MAT, [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), clamp("z0")],
                      order=order, axis=(0.0, 0.0, 1.0), stretches=lambda X, z, l: lam(X, z[None, None, :]))
    r = solve(p, steps=2)
    solid, zs, a = extrude_tets(mesh, n_layers)
    geo = element_geometry(solid)
    el = get_element("tet10")
    zq = np.einsum("qa,ea->eq", el.N(el.rule(None)[0]), zs[solid.cells])
    n = geo.xq * [1, 1, 0]
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    ez = np.broadcast_to([0.0, 0.0, 1.0], n.shape)
    frames = np.stack([np.cross(n, ez), ez, n], -1)
    on = lambda name: np.nonzero(np.isin(a, mesh.nodes(name)))[0]
    q = solid_problem(solid, MAT, [sfix(on("theta0"), 1), sfix(on("theta1"), 0), sfix(on("z0"), None)],
                      stretches=lam(geo.xq, zq), frames=frames)
    rs = solve(q, steps=2)
    us = np.asarray(rs.u)
    index = {(int(i), round(float(z), 9)): k for k, (i, z) in enumerate(zip(a, zs))}
    err = 0.0
    for z in (-1.0, 0.0, 1.0):
        ush = np.asarray(p.surface(jnp.asarray(r.u_free), z)) - np.asarray(p.reference_surface(z))
        k = np.array([index[(i, z)] for i in range(mesh.n_points)])
        err = max(err, np.abs(ush - us[k]).max())
    return dict(error=err / np.abs(us).max(), max_displacement=float(np.abs(us).max()), shell_dofs=p.n_free,
                solid_dofs=q.n_free, converged=r.converged and rs.converged)


@pytest.mark.slow
@pytest.mark.parametrize("order", [3, 4])
def test_shell_agrees_with_p2_tetrahedra_on_a_thick_tube(order):
    res = thick_tube_comparison(order)
    assert res["converged"]
    assert res["error"] < 0.01, res


@pytest.mark.slow
def test_gradient_through_the_equilibrium_matches_finite_differences():
    from jaxmorph.solve.implicit import equilibrium

    m = cylinder(1.0, 1.0, 2, 2, 0.2, theta=(0.0, np.pi / 2))
    p = shell_problem(m, MAT, [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), clamp("z0")],
                      axis=(0.0, 0.0, 1.0), stretches=[1.05, 1.0, 1.0])
    s0 = p.growth.stretches

    def tip(s):
        q = p.with_stretches(s)
        return jnp.sum(q.surface(equilibrium(q), 1.0)[:, 0])

    g = jax.grad(tip)(s0)
    v = 0.1 * np.random.default_rng(0).normal(size=s0.shape)
    h = 1e-5
    fd = float(tip(s0 + h * v) - tip(s0 - h * v)) / (2 * h)
    assert abs(fd - float(jnp.sum(g * v))) <= 1e-6 * abs(fd)
