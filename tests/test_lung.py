"""Lung-bud experiments (thesis ch. 5): ROI geometry, flux patterns, flux-driven shell growth,
self-intersection, differentiability, CLI."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401  (x64)
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import box, check_mesh, to_quadratic
from jaxmorph.metrics import surfaces_self_intersection
from jaxmorph.scenarios.lung import run as lr
from jaxmorph.scenarios.lung.geometry import LungGeometry, LungResolution, epithelium_mesh, match_nodes, roi_mesh
from jaxmorph.scenarios.lung.model import LungModel, LungParams
from jaxmorph.scenarios.lung.pattern import classify_flux, flux_on_shell
from jaxmorph.transport import facet_quadrature, solve_diffusion

TINY = LungResolution(n_theta=6, n_tube=2, n_cap=6, n_rho=3)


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
    return LungModel(LungParams(geometry=LungGeometry(case=1, L=20.0), resolution=TINY))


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
    changes = {}
    for phi in (15.0, 5.0):
        mdl = LungModel(LungParams(geometry=LungGeometry(case=3, L=20.0, thickness=phi), resolution=TINY))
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
    from jaxmorph.inverse.models import make_model
    from jaxmorph.inverse.sensitivity import sensitivity_matrix

    model = make_model("lung", names=("beta", "D"),
                       params=LungParams(geometry=LungGeometry(case=3, L=20.0), resolution=TINY))
    s = sensitivity_matrix(model, np.array([0.1, 1.0]), fd_check=0)
    J = np.asarray(s["jacobian"])
    i_tip = s["metrics"].index("tip_extension")
    assert J[i_tip, 0] > 0  # more growth, longer tip
    assert np.allclose(J[:, 1], 0.0, atol=1e-8)  # no dependence on a uniform diffusivity
    assert np.allclose(s["fd_check"]["fd"], s["fd_check"]["implicit"], rtol=1e-5, atol=1e-9)


def test_run_many_resumes_runs_and_transitions(tmp_path):
    plist = [LungParams(geometry=LungGeometry(case=1, L=L), resolution=TINY) for L in (10.0, 30.0)]
    recs, tr = lr.run_many(plist, tmp_path, plot=False, transitions=True, say=lambda *_: None)
    assert [r["flux_pattern"] for r in recs] == [classify_flux(*flux_on_shell(p.geometry, TINY), p.geometry).pattern
                                                 for p in plist]
    assert tr["case1_phi15"]["L_star"] is not None
    said = []
    recs2, tr2 = lr.run_many(plist, tmp_path, resume=True, plot=False, transitions=True, say=said.append)
    assert sum("done already" in s for s in said) == 3  # two runs and the transition
    assert tr2 == json.loads(json.dumps(tr)) and [r["name"] for r in recs2] == [r["name"] for r in recs]
    rows = (tmp_path / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("name,case,L_um") and len(rows) == 3
