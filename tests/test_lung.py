"""Lung-bud experiments (thesis ch. 5): ROI geometry, flux patterns, flux-driven shell growth,
self-intersection, differentiability, CLI."""

import json
import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401  (x64)
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import box, cell_quality, check_mesh, to_quadratic
from jaxmorph.metrics import surfaces_self_intersection
from jaxmorph.scenarios.lung import run as lr
from jaxmorph.scenarios.lung import shape as ls
from jaxmorph.scenarios.lung.geometry import RESOLUTIONS, LungGeometry, LungResolution
from jaxmorph.scenarios.lung.meshes import epithelium_mesh, match_nodes, roi_mesh
from jaxmorph.scenarios.lung.model import LungModel, LungParams
from jaxmorph.scenarios.lung.pattern import classify_flux, flux_on_shell
from jaxmorph.transport import facet_quadrature, solve_diffusion

TINY = LungResolution(n_theta=6, n_tube=2, n_cap=6, n_rho=3)
#: the solves below pin p = 2: they test the chain (gradients, symmetry, outputs), which does not
#: depend on p, and the thickness rule's p = 4-6 doubles their compile and run time; the default
#: order itself is tested without a solve, and p + 1 by the slow p-check test
P2 = 2


def test_roi_mesh_volume_and_areas_exact_for_the_axisymmetric_case():
    g = LungGeometry(case=1, L=10.0, thickness=15.0)
    m = roi_mesh(g, "coarse")
    info = check_mesh(m)  # positive Jacobians everywhere, incl. the collapsed pole line
    (A, B), Rb = g.roi_axes, g.lumen_axes[0] + g.thickness
    # half ROI cylinder minus half of (cylinder of the basal radius + hemisphere of the basal radius)
    exact = 0.5 * math.pi * A * B * g.height - 0.5 * (math.pi * Rb ** 2 * g.tube_length + 2 / 3 * math.pi * Rb ** 3)
    assert info["volume"] == pytest.approx(exact, rel=2e-5)
    assert facet_quadrature(m, "pleura").measure == pytest.approx(0.5 * math.pi * A * B, rel=1e-4)
    epi = 0.5 * (2 * math.pi * Rb * g.tube_length + 2 * math.pi * Rb ** 2)
    assert facet_quadrature(m, "epithelium").measure == pytest.approx(epi, rel=1e-4)
    # ROI area ratio 1:4 with the basal cross-section
    assert math.pi * A * B == pytest.approx(4 * math.pi * Rb ** 2, rel=1e-12)


def _cap_quality(g, res):
    """(smallest angle (deg) of the shell's vertex triangles above the wall–top corner latitude,
    largest vertex valence of the shell, smallest tet mean ratio in the mesenchyme above the
    basal corner ring)."""
    sh, roi = epithelium_mesh(g, res), roi_mesh(g, res)
    P, c, X = np.asarray(sh.params), np.asarray(sh.cells), np.asarray(sh.points)
    top = ((P[:, 1] - g.tube_length) / g.cap >= g.psi_corner() - 1e-12)[c].all(axis=1)
    T = X[c[top, :3]]
    ang = []
    for i in range(3):
        a, b = T[:, (i + 1) % 3] - T[:, i], T[:, (i + 2) % 3] - T[:, i]
        ang.append(np.degrees(np.arccos(np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1))))
    edges = np.unique(np.sort(np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]]), axis=1), axis=0)
    Y = np.asarray(roi.points)[np.asarray(roi.cells)[:, :4]]
    above = Y[..., 2].mean(axis=1) >= g.tube_length + g.cap * math.sin(g.psi_corner()) + g.thickness
    return float(np.min(ang)), int(np.bincount(edges.ravel()).max()), float(cell_quality(roi)[above].min())


@pytest.mark.parametrize("case", [1, 4])
def test_the_o_grid_cap_has_no_pole_slivers(case):
    g = LungGeometry(case=case, L=10.0)
    polar = replace(RESOLUTIONS["coarse"], cap="polar")
    ang0, val0, q0 = _cap_quality(g, polar)
    ang, val, q = _cap_quality(g, "coarse")
    # the polar lattice: n_theta + 1 edges at the pole, its triangles' apex angle 180°/n_theta
    # = 15° and the thinner ones next to them (case 1: 14.0°, case 4: 11.5°; tets 0.221, 0.221)
    assert val0 == RESOLUTIONS["coarse"].n_theta + 1 and ang0 < 15.0
    # the O-grid: the (θ, s) lattice's valences (4 and 8) everywhere, angles 30.2°/22.2° (the flattest
    # now ring cells of the 14-row cap, 34.5°/31.4° with 10 rows), tets 0.300/0.264 (0.248/0.232)
    assert val <= 8 and ang > 20.0 and q > 0.25 and q > q0
    patch = g.cap_patch("coarse")
    _, s, _, i_corner = g.grid(RESOLUTIONS["coarse"])
    assert patch.j1 >= i_corner and patch.s1 == s[patch.j1]  # ψ1: a lattice line at or above the corner
    assert patch.n_long % 2 == 0 and patch.n_long + 2 * patch.k == RESOLUTIONS["coarse"].n_theta


@pytest.mark.parametrize("case,axes_of,res", [(1, "apical", "tiny"), (4, "apical", "tiny"), (3, "mid", "tiny"),
                                              (2, "apical", "medium"), (4, "apical", "coarse")])
def test_the_o_grid_lattice_is_mirror_symmetric_with_exact_symmetry_sets(case, axes_of, res):
    g = LungGeometry(case=case, L=20.0, thickness=15.0 if axes_of == "apical" else 5.0, axes_of=axes_of)
    res = TINY if res == "tiny" else res
    sh, roi = epithelium_mesh(g, res), roi_mesh(g, res)
    match_nodes(sh, roi, g)
    X, P = np.asarray(sh.points), np.asarray(sh.params)
    # every node (midpoints included) at its (θ, s): the parameters are a chart of the whole shell
    assert np.allclose(g.surface(P, 0.0), X, rtol=0, atol=1e-12 * g.height)
    # x -> −x maps the lattice onto itself (node for node)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(X).query(X * np.array([-1.0, 1.0, 1.0]))
    assert d.max() < 1e-9 * g.height
    y0 = np.nonzero(np.abs(X[:, 1]) <= 1e-12 * g.height)[0]
    s0, s1 = sh.node_sets["symmetry0"], sh.node_sets["symmetry1"]
    assert np.array_equal(np.union1d(s0, s1), y0) and np.intersect1d(s0, s1).size == 0
    assert np.all(X[s0, 0] >= 0) and np.all(X[s1, 0] < 0) and sh.node_sets["pole"][0] in s0
    # the meridian θ = π/2 runs through the patch to the pole on x = 0
    on = np.nonzero(np.isclose(P[:, 0], 0.5 * np.pi, rtol=0, atol=1e-12))[0]
    assert np.allclose(X[on, 0], 0.0, atol=1e-12 * g.height) and P[on, 1].max() > g.cap_patch(res).s1
    Y = np.asarray(roi.points)
    assert np.allclose(Y[np.unique(roi.facets["symmetry"]), 1], 0.0, atol=1e-12 * g.height)
    assert np.allclose(Y[np.unique(roi.facets["bottom"]), 2], 0.0, atol=1e-12 * g.height)


@pytest.mark.parametrize("case", [2, 3, 4])
def test_elliptical_geometries_are_valid_and_share_the_shell_lattice(case):
    g = LungGeometry(case=case, L=20.0, thickness=5.0)
    m = roi_mesh(g, TINY)
    check_mesh(m)
    A, B = g.roi_axes
    assert A * B == pytest.approx(g.area_ratio * g.basal_area / math.pi, rel=1e-12)
    if g.info.roi == "elliptical":
        assert A / B == pytest.approx(g.roi_aspect)
    shell = epithelium_mesh(g, TINY)
    idx = match_nodes(shell, m, g)  # raises if any shell node lacks its transport partner
    assert np.unique(idx).size == shell.n_points
    z_top = np.asarray(m.points)[np.unique(m.facets["pleura"]), 2]
    assert np.allclose(z_top, g.height)
    tip = np.asarray(shell.points)[shell.node_sets["pole"][0]]
    assert tip[2] + 0.5 * g.thickness == pytest.approx(g.height - g.L)


def test_p1_flux_projection_is_exact_for_a_linear_field_and_conserves_the_total():
    m = to_quadratic(box(3, 3, 3, cell_type="tet4"))
    sol = solve_diffusion(m, 2.0, {"xmin": 0.0, "xmax": 1.0})
    for space in ("P1", "P2"):
        phi = sol.flux_density("xmin", space)
        nodes = m.facet_nodes("xmin")
        # c = x, D = 2: n·D∇c = −2 on x = 0 (outward normal −x), at every node
        assert np.allclose(phi[nodes], -2.0, atol=1e-10)
    g = LungGeometry(case=3, L=10.0)
    roi = roi_mesh(g, TINY)
    sol = solve_diffusion(roi, 1.0, {"epithelium": 0.0}, {"pleura": 1.0})
    fq = facet_quadrature(roi, "epithelium")
    phi = sol.flux_density("epithelium", "P1")
    integral = np.einsum("fq,qa,fa->", fq.wdet, fq.N, phi[fq.facets])
    # everything produced on the pleura is absorbed by the epithelium
    assert integral == pytest.approx(-facet_quadrature(roi, "pleura").measure, rel=1e-10)


@pytest.mark.parametrize("case,L,pattern,axis", [(1, 30.0, "single spot", None), (1, 10.0, "ring", None),
                                                 (3, 10.0, "split", "x"), (4, 20.0, "single spot", None)])
def test_flux_patterns_follow_the_thesis(case, L, pattern, axis):
    g = LungGeometry(case=case, L=L)
    shell, q = flux_on_shell(g, "coarse")
    fp = classify_flux(shell, q, g)
    assert fp.pattern == pattern
    assert fp.axis == axis
    if pattern == "ring":
        assert fp.azimuthal_contrast < 0.02 and fp.dip > 0.02


def test_flux_contrast_inside_the_o_grid_patch_is_read_along_the_latitude_line():
    # q(ψ, θ) = (1 − 0.25 (ψ − ψ*)²)(1 + ε cos 2θ) with its ring of maxima at ψ* inside the patch,
    # off the lattice's rings (about the curvature of the thesis's ring, a 5 % dip over 27°; a
    # 1.4 % dip here): the contrast along ψ* is 2ε/(1 + ε); ε = 0 a ring, contrast 0
    g = LungGeometry(case=1, L=10.0)
    sh = epithelium_mesh(g, "coarse")
    P = np.asarray(sh.params)
    psi = np.clip((P[:, 1] - g.tube_length) / g.cap, 0.0, 0.5 * np.pi)
    psi_star = 0.5 * (0.5 * np.pi + (g.cap_patch("coarse").s1 - g.tube_length) / g.cap)
    for eps, pattern in ((0.0, "ring"), (0.1, "split")):
        q = (1.0 - 0.25 * (psi - psi_star) ** 2) * (1.0 + eps * np.cos(2 * P[:, 0]))
        fp = classify_flux(sh, q, g)
        assert fp.pattern == pattern
        assert fp.spot_latitude_deg == pytest.approx(np.degrees(0.5 * np.pi - psi_star), abs=3.0)
        # P1 interpolation on the P2 nodes: errors of h²/8 |q''| ≈ 0.1²/8 · 0.5 = 6e-4
        assert fp.azimuthal_contrast == pytest.approx(2 * eps / (1 + eps), abs=1e-3)


def test_fig519_geometry_self_intersects_and_is_reported(tmp_path):
    g = LungGeometry(L=20.0, **lr.FIG519)
    assert g.apical_fold_ratio() == pytest.approx(1.5)  # Φ/2 = 7.5 µm > radius b²/a = 5 µm
    shell = epithelium_mesh(g, TINY)
    P = np.asarray(shell.params)
    rep = surfaces_self_intersection(g.surface(P, -1.0), g.surface(P, 1.0), np.asarray(shell.cells),
                                     mirror_planes=[(1, 0.0)], warn=False)
    assert rep.intersects and rep.n_pairs["apical"] > 0 and rep.n_pairs["basal"] == 0
    ok = g.replace(thickness=5.0)  # Φ/2 = 2.5 µm < 5 µm: a valid body
    rep5 = surfaces_self_intersection(ok.surface(P, -1.0), ok.surface(P, 1.0), np.asarray(shell.cells),
                                      mirror_planes=[(1, 0.0)], warn=False)
    assert not rep5.intersects
    from jaxmorph.metrics import SelfIntersectionWarning

    with pytest.warns(SelfIntersectionWarning):
        rec = lr.run_one(LungParams(geometry=g, resolution=TINY), tmp_path, plot=False, say=lambda *_: None)
    assert rec["self_intersection"] is True and rec["intersection_state"] == "reference"
    assert json.loads((tmp_path / lr.run_name(g) / "result.json").read_text())["self_intersection"] is True


@pytest.fixture(scope="module")
def tiny_model():
    return LungModel(LungParams(geometry=LungGeometry(case=1, L=20.0), resolution=TINY, order=P2))


def test_jax_flux_matches_the_numpy_transport(tiny_model):
    m = tiny_model
    q = np.asarray(m.flux(1.0, 1.0))
    sol = m.transport_solution()
    assert np.allclose(q, -sol.flux_density("epithelium", "P1")[m.partner], atol=1e-12)
    # linear in k, independent of a uniform D (c scales as k/D, the flux as k)
    assert np.allclose(np.asarray(m.flux(3.0, 2.0)), 2 * q, rtol=1e-10, atol=1e-12)


def test_growth_solve_gradients_through_transport_and_shell(tiny_model):
    m = tiny_model
    th = m.theta()

    def tip(beta, D):
        return m.tip_extension(m.equilibrium(dict(th, beta=beta, D=D)))

    val, (g_beta, g_D) = jax.value_and_grad(tip, argnums=(0, 1))(th["beta"], th["D"])
    assert float(val) > 0  # the tip grows towards the pleura
    h = 1e-4
    fd = (tip(th["beta"] + h, th["D"]) - tip(th["beta"] - h, th["D"])) / (2 * h)
    assert float(g_beta) == pytest.approx(float(fd), rel=1e-5)
    assert abs(float(g_D)) < 1e-8 * abs(float(g_beta))  # the shape does not depend on a uniform D
    # gradient with respect to the production k equals beta/k * d/dbeta (λ depends on β k)
    g_k = jax.grad(lambda k: m.tip_extension(m.equilibrium(dict(th, k=k))))(th["k"])
    assert float(g_k) == pytest.approx(float(th["beta"] / th["k"] * g_beta), rel=1e-6)


def test_axisymmetric_case_keeps_its_aspect_ratio_and_thin_shells_change_it_more(tiny_model):
    from jaxmorph.metrics import shell_self_intersection

    prob, res = tiny_model.solve()
    u = jnp.asarray(res.u_free)
    assert abs(float(tiny_model.aspect_change(u))) < 1e-3
    # the half model stays on its side of the symmetry plane (the tip node included) and is clean
    for z in (-1.0, 0.0, 1.0):
        assert float(jnp.min(prob.surface(u, z)[:, 1])) > -1e-12
    assert float(prob.surface(u, 0.0)[tiny_model.pole, 1]) == 0.0
    assert not shell_self_intersection(prob, u, mirror_planes=[(1, 0.0)], warn=False).intersects
    # around each full ring of nodes on the cap above the wall–top corner (ψ1, the O-grid patch's
    # boundary, among them) |u| varies by < 0.5 % (0.14 % here, at ψ1: the lattice's and the
    # transport's own asymmetry; 0.22 % on the polar lattice, 0.03 % on either coarse lattice)
    g, P = tiny_model.geometry, np.asarray(tiny_model.shell_mesh.params)
    mag = np.linalg.norm(np.asarray(prob.surface(u, 0.0) - prob.reference_surface(0.0)), axis=1)
    n_ring = int(np.sum(np.abs(P[:, 1] - g.tube_length) <= 1e-9))
    rings = [np.nonzero(np.abs(P[:, 1] - s) <= 1e-9)[0] for s in np.unique(P[:, 1])
             if (s - g.tube_length) / g.cap >= g.psi_corner()]
    rings = [r for r in rings if r.size >= n_ring]
    assert any(np.all(np.abs(P[r, 1] - g.cap_patch(TINY).s1) <= 1e-9) for r in rings)
    assert max(np.ptp(mag[r]) / np.mean(mag[r]) for r in rings) < 5e-3
    # axisymmetric: the two profiles agree (to the 6-cell lattice's own asymmetry, 3e-3 here; 2e-4
    # on the coarse mesh), F < 1 after growth, 1 on the sphere before it
    s = ls.tip_shape(tiny_model, u)
    assert s["flattening_xz"] == pytest.approx(s["flattening_yz"], abs=1e-2) and s["flattening_xz"] < 1.0
    assert s["flattening_xz_ref"] == pytest.approx(1.0, abs=1e-12)
    changes = {}
    for phi in (15.0, 5.0):
        mdl = LungModel(LungParams(geometry=LungGeometry(case=3, L=20.0, thickness=phi), resolution=TINY, order=P2))
        _, r = mdl.solve()
        changes[phi] = float(mdl.aspect_change(jnp.asarray(r.u_free)))
    assert changes[5.0] > changes[15.0] > 0


def test_bad_lung_input_is_named():
    with pytest.raises(ParameterError, match="case"):
        LungGeometry(case=5)
    with pytest.raises(ParameterError, match="L must"):
        LungGeometry(L=-1.0)
    with pytest.raises(ParameterError, match="area_ratio"):
        LungGeometry(area_ratio=0.9)
    with pytest.raises(ParameterError, match="profile"):
        LungParams(profile="lateral")
    with pytest.raises(ParameterError, match="Poisson"):
        LungParams(nu=0.5)
    with pytest.raises(ParameterError, match="stretch <= 0"):
        LungModel(LungParams(geometry=LungGeometry(), resolution=TINY, beta=-5.0)).solve()


def test_lung_cli_writes_outputs_and_resumes(tmp_path, capsys):
    from jaxmorph.cli import main

    from jaxmorph.metrics import SelfIntersectionWarning

    out = tmp_path / "lung"
    with pytest.warns(SelfIntersectionWarning):
        assert main(["lung", "--fig519", "--out", str(out), "--no-plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["records"][0]["self_intersection"] is True
    assert (out / "case3_L20_phi15_mid" / "flux.vtu").exists()
    assert "YES" in capsys.readouterr().out


def test_inverse_sensitivity_through_the_lung_chain():
    from jaxmorph.inverse.sensitivity import sensitivity_matrix
    from jaxmorph.models import lung

    model = lung(LungParams(geometry=LungGeometry(case=3, L=20.0), resolution=TINY, order=P2))
    s = sensitivity_matrix(model, ["beta", "D"], at={"beta": 0.1, "D": 1.0}, fd_check=0)
    J = np.asarray(s["jacobian"])
    i_tip = s["metrics"].index("tip_extension")
    assert J[i_tip, 0] > 0  # more growth, longer tip
    assert np.allclose(J[:, 1], 0.0, atol=1e-8)  # no dependence on a uniform diffusivity
    assert np.allclose(s["fd_check"]["fd"], s["fd_check"]["implicit"], rtol=1e-5, atol=1e-9)


def test_run_many_resumes_runs_and_transitions(tmp_path):
    plist = [LungParams(geometry=LungGeometry(case=1, L=L), resolution=TINY, order=P2) for L in (10.0, 30.0)]
    recs, tr = lr.run_many(plist, tmp_path, plot=False, transitions=True, say=lambda *_: None)
    assert [r["flux_pattern"] for r in recs] == [classify_flux(*flux_on_shell(p.geometry, TINY), p.geometry).pattern
                                                 for p in plist]
    assert tr["case1_phi15"]["L_star"] is not None
    said = []
    recs2, tr2 = lr.run_many(plist, tmp_path, resume=True, plot=False, transitions=True, say=said.append)
    assert sum("done already" in s for s in said) == 3  # two runs and the transition
    assert tr2 == json.loads(json.dumps(tr)) and [r["name"] for r in recs2] == [r["name"] for r in recs]
    rows = (tmp_path / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("name,case,L_um") and len(rows) == 3 and "flattening_xz" in rows[0].split(",")
    # the ring (L = 10) flattens the tip more than the single spot (L = 30); a sphere before growth
    assert recs[0]["flux_pattern"] == "ring" and recs[0]["flattening_xz"] < recs[1]["flattening_xz"] <= 1.0
    assert recs[0]["flattening_xz_ref"] == pytest.approx(1.0, abs=1e-12)


# -- tip shape (jaxmorph.scenarios.lung.shape) ---------------------------------------------------

def _circumcircle_curvature(a, b, c):
    """Curvature of the circle through three points, from its centre (a linear solve), signed
    > 0 when the middle point lies on the far side of the chord from the centre (a dome)."""
    A = 2 * np.array([b - a, c - a])
    centre = np.linalg.solve(A, [b @ b - a @ a, c @ c - a @ a])
    r = np.linalg.norm(b - centre)
    mid = 0.5 * (a + c)
    return (1 if (b - mid) @ (mid - centre) > 0 else -1) / r


def test_tip_curvature_and_flattening_are_exact_on_a_circle_with_uneven_spacing():
    R = 7.3
    t = np.concatenate([-np.geomspace(1.2, 0.05, 9), [0.0], np.linspace(0.11, 1.3, 7)])  # the tip at t = 0
    p = np.stack([R * np.sin(t), 2.0 + R * np.cos(t)], axis=1)
    for stride in (1, 2):
        assert np.allclose(ls.menger_curvature(p, stride), 1 / R, rtol=1e-12, atol=0)
    tip = 9
    F, k_tip, j = ls.flattening(p, np.ones(len(p), bool), tip)
    assert F == pytest.approx(1.0, abs=1e-12) and k_tip == pytest.approx(1 / R, rel=1e-12) and j == tip
    assert ls.lobes(p, tip) == (0.0, 0.0)
    # traversed the other way round the circle is concave: κ = −1/R
    assert np.allclose(ls.menger_curvature(p[::-1], 2), -1 / R, rtol=1e-12)


def test_flattening_of_an_elliptical_cap_converges_to_the_parallel_curve_values():
    d = 15.0  # the basal surface: parallel curve at distance d of the ellipse (lateral semi-axis A, height C)

    def cap(A, C, n):
        t = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 2 * n + 1)
        e = np.stack([A * np.sin(t), C * np.cos(t)], axis=1)
        nrm = np.stack([np.sin(t) / A, np.cos(t) / C], axis=1)
        return e + d * nrm / np.linalg.norm(nrm, axis=1, keepdims=True), n

    # short lateral axis (the yz plane of cases 3-4): the tip is the most curved point, F = 1 exactly
    p, tip = cap(10.0, math.sqrt(200.0), 20)
    assert ls.flattening(p, np.ones(len(p), bool), tip)[0] == 1.0
    # long lateral axis (xz): the tip curvature converges like h² to κ/(1 + dκ), κ = C/A², and F to
    # its ratio with the equator's a/c² / (1 + d a/c²)
    A, C = 20.0, math.sqrt(200.0)
    k_tip = (C / A ** 2) / (1 + d * C / A ** 2)
    F_exact = k_tip / ((A / C ** 2) / (1 + d * A / C ** 2))
    assert F_exact == pytest.approx(0.57758, abs=1e-5)
    err_k, err_F = [], []
    for n in (16, 32, 64):
        p, tip = cap(A, C, n)
        F, k, _ = ls.flattening(p, np.ones(len(p), bool), tip)
        err_k.append(abs(k - k_tip))
        err_F.append(abs(F - F_exact))
    assert err_k[0] / err_k[1] == pytest.approx(4.0, rel=0.05) and err_k[1] / err_k[2] == pytest.approx(4.0, rel=0.05)
    assert err_F[2] < 0.6 * err_F[1] < 0.36 * err_F[0] and err_F[2] < 5e-3


def test_two_lobes_give_the_dip_depth_and_a_negative_flattening():
    H, k, d = 3.0, 0.02, 4.0  # z = H − k (x² − d²)²: lobes at x = ±d, z = H; the tip at z = H − k d⁴
    x = np.linspace(-2 * d, 2 * d, 17)  # nodes on ±d
    p = np.stack([x, H - k * (x ** 2 - d ** 2) ** 2], axis=1)
    tip = 8
    depth, offset = ls.lobes(p, tip)
    assert depth == pytest.approx(k * d ** 4, rel=1e-12) and offset == pytest.approx(d, rel=1e-12)
    F, k_tip, j = ls.flattening(p, np.ones(len(p), bool), tip)
    assert k_tip == pytest.approx(_circumcircle_curvature(p[6], p[8], p[10]), rel=1e-12) and k_tip < 0
    assert F < 0 and abs(x[j]) > 0  # the most curved points are off the tip (on the lobes)
    with pytest.raises(ParameterError, match="cap points on either side"):
        ls.flattening(p, np.arange(17) > 7, tip)


def test_tip_profile_nodes_and_the_undeformed_sphere_cap(tiny_model):
    m = tiny_model
    P = np.asarray(m.shell_mesh.params)
    X = np.asarray(m.base_problem.reference_surface(1.0))
    patch = m.geometry.cap_patch(TINY)
    # P2 cells a side over the cap: the ring's rows up to ψ1, the O-grid's transition layer, then the
    # inner block's grid line to the pole (along y = 0 half its long side, along x = 0 its k cells)
    ring_rows = patch.j1 - TINY.n_tube + 1
    for plane, patch_cells in (("xz", patch.n_long // 2), ("yz", patch.k)):
        idx, sign, cap = ls.profile_nodes(P, m.pole, plane, m.geometry.tube_length)
        prof = ls.profile_points(X, idx, sign, plane)
        assert np.all(np.diff(prof[cap, 0]) > 0)  # ordered over the cap, −lateral to +lateral
        assert np.all(np.diff(prof[~cap, 1][: (~cap).sum() // 2]) > 0)  # up the tube, then down
        assert idx[len(idx) // 2] == m.pole and cap.sum() == 2 * 2 * (ring_rows + patch_cells) + 1
        assert np.allclose(X[idx, {"xz": 1, "yz": 0}[plane]], 0.0, atol=1e-12)  # the nodes lie in the plane
    with pytest.raises(ParameterError, match="unknown plane"):
        ls.profile_nodes(P, m.pole, "xy", 0.0)
    s = ls.tip_shape(m, jnp.zeros(m.base_problem.n_free))
    R = m.geometry.lumen_axes[0] + m.geometry.thickness  # the basal surface: a sphere of radius r + Φ
    for plane in ls.PLANES:
        assert s[f"flattening_{plane}"] == pytest.approx(1.0, abs=1e-12) and s[f"flattening_{plane}_ref"] == s[f"flattening_{plane}"]
        assert s[f"tip_curvature_{plane}"] == pytest.approx(1 / R, rel=1e-12)
        assert s[f"lobe_depth_{plane}_um"] == 0.0 and s[f"shoulder_deg_{plane}"] == pytest.approx(0.0, abs=1e-9)
    assert all(isinstance(v, float) for v in s.values())


def test_p_change_is_relative_for_tip_and_aspect_and_absolute_for_flattening():
    a = dict(tip_extension_um=5.0, aspect_ratio_change=0.08, flattening_xz=0.5, flattening_yz=0.9)
    b = dict(tip_extension_um=5.1, aspect_ratio_change=0.078, flattening_xz=0.49, flattening_yz=0.91)
    c = lr.p_change(a, b)
    assert c["p_change_tip"] == pytest.approx(0.02) and c["p_change_aspect"] == pytest.approx(-0.025)
    assert c["p_change_flattening_xz"] == pytest.approx(-0.01) and c["p_change_flattening_yz"] == pytest.approx(0.01)
    assert lr.p_change(dict(a, aspect_ratio_change=3e-7), b)["p_change_aspect"] is None  # case 1: nothing to converge


def test_thesis_verdicts_follow_their_readings():
    from jaxmorph.scenarios.lung.verdicts import PERCEPTIBLE, verdicts

    def rec(case, L, phi, **kw):
        small = L == 10.0
        r = dict(case=case, L_um=L, thickness_um=phi, axes_of="apical",
                 flux_pattern=("ring" if case == 1 else "split") if small else "single spot",
                 tip_extension_um=6.0 + 0.03 * L, aspect_ratio_change=0.0 if case == 1 else (0.1 if phi == 5 else 0.05),
                 flattening_xz=0.9 if small else 0.97, flattening_xz_ref=1.0, flattening_yz=1.0, flattening_yz_ref=1.0,
                 lobe_depth_xz_um=0.0, lobe_depth_yz_um=0.0)
        return {**r, **kw}

    def sweep(changes=None):
        return [rec(c, L, t, **(changes or {}).get((c, L, t), {})) for c in (1, 2, 3, 4) for t in (15.0, 5.0)
                for L in (10.0, 20.0, 30.0)]

    def agree(records):
        return {r["key"]: r["agrees"] for r in verdicts(records)}

    base = agree(sweep())
    assert len(base) == 7 and sum(base.values()) == 6  # all but the tip splitting (no lobes)
    # each reading, just across its threshold
    assert not agree(sweep({(1, 10.0, 15.0): dict(flattening_xz=1 - PERCEPTIBLE - 1e-9)}))["5.11"]
    assert not agree(sweep({(1, 10.0, 15.0): dict(lobe_depth_yz_um=0.01)}))["5.11"]
    assert not agree(sweep({(4, 30.0, 15.0): dict(flattening_xz=0.995)}))["5.17"]
    assert not agree(sweep({(3, 20.0, 15.0): dict(tip_extension_um=5.0)}))["5.15"]
    assert not agree(sweep({(2, 30.0, 5.0): dict(aspect_ratio_change=0.074)}))["5.18"]
    assert agree(sweep({(2, 30.0, 5.0): dict(aspect_ratio_change=0.076)}))["5.18"]
    assert not base["GL18-splitting"] and agree(sweep({(4, 10.0, 5.0): dict(lobe_depth_xz_um=0.2)}))["GL18-splitting"]
    assert not agree(sweep({(3, 10.0, 15.0): dict(flattening_xz=0.98)}))["GL18-flattening"]
    # rows whose runs are missing are left out (no case 4: no 5.17, 5.18, GL18 flattening)
    assert [r["key"] for r in verdicts([r for r in sweep() if r["case"] != 4])] == ["5.11", "5.13", "5.15",
                                                                                     "GL18-splitting"]


def test_lung_order_defaults_to_the_shells_thickness_rule():
    from jaxmorph.shell import default_order

    for case, phi, p in ((1, 15.0, 4), (3, 15.0, 6), (3, 5.0, 4)):  # Φκ = 0.69, 1.19, 0.66 (ORDER_RULE)
        m = LungModel(LungParams(geometry=LungGeometry(case=case, thickness=phi), resolution=TINY))
        assert m.order == default_order(m.shell_mesh) == p == m.base_problem.order
        assert m.sizes()["order"] == p and m.base_problem.dofs_per_node == 3 * (p + 1)
    assert LungModel(LungParams(resolution=TINY, order=3)).base_problem.order == 3
    for bad in (1, 0, 2.5):
        with pytest.raises(ParameterError, match="order"):
            LungParams(order=bad)


@pytest.mark.slow
def test_p_check_solves_again_at_the_next_order(tmp_path):
    # ~30 s with an empty cache (two shell compiles)
    g = LungGeometry(case=4, L=10.0)
    rec = lr.run_one(LungParams(geometry=g, resolution=TINY, order=P2), None, plot=False, p_check=True)
    at1 = rec["at_p_plus_1"]
    assert rec["order"] == 2 and at1["order"] == 3 and at1["shell_dofs"] > rec["shell_dofs"]
    m3 = LungModel(LungParams(geometry=g, resolution=TINY, order=3))
    _, r3 = m3.solve()
    assert at1["tip_extension_um"] == pytest.approx(float(m3.tip_extension(jnp.asarray(r3.u_free))), rel=1e-10)
    assert rec["p_change_tip"] == pytest.approx(at1["tip_extension_um"] / rec["tip_extension_um"] - 1, rel=1e-12)
    # p 2 -> 3 on case 4: the tip moves by ~0.2 %, the aspect-ratio change by ~3.5 % (coarse mesh)
    assert 0 < rec["p_change_tip"] < 0.01 and -0.1 < rec["p_change_aspect"] < -0.005
    assert lr.run_inputs(LungParams(), True)["p_check"] is True and "p_check" not in lr.run_inputs(LungParams())
