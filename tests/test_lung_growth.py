"""Iterated lung-bud growth (``jaxmorph lung --growth-steps N``): accumulated growth against the
one-step equilibrium, the transport on the moved mesh against the numpy solve, the moving
mesenchyme's boundary conditions, derivatives through the chain, the command line."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401  (x64)
from jaxmorph import cli
from jaxmorph.cli import main
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import check_mesh
from jaxmorph.scenarios.lung import growth_steps as gs
from jaxmorph.scenarios.lung import run as lr
from jaxmorph.scenarios.lung.geometry import LungGeometry, LungResolution
from jaxmorph.scenarios.lung.model import LungModel, LungParams
from jaxmorph.solve.continuation import Start
from jaxmorph.solve.implicit import equilibrium_with_status
from jaxmorph.transport import facet_quadrature, solve_diffusion

TINY = LungResolution(n_theta=6, n_tube=2, n_cap=6, n_rho=3)
PARAMS = LungParams(geometry=LungGeometry(case=4, L=10.0), resolution=TINY)


@pytest.fixture(scope="module")
def model():
    return LungModel(PARAMS)


@pytest.fixture(scope="module")
def resolved(model):
    """Three growth steps with the transport solved again before each."""
    return gs.grow(model, None, 3)


def test_frozen_transport_steps_reach_the_one_step_equilibrium(model):
    th = model.theta()
    states = gs.grow(model, th, 3, freeze_transport=True)
    one = model.problem(th)  # the one-step problem, built by the model's own growth law
    u1, status = equilibrium_with_status(one, Start.cold(one))
    assert bool(status.converged)
    lam1 = np.asarray(one.growth.stretches)[..., 0].reshape(np.shape(states[-1].stretch))
    # the three increments multiply to the one-step stretch, step by step as λ^(k/3)
    for k, s in enumerate(states):
        assert np.allclose(np.asarray(s.stretch), lam1 ** (k / 3), rtol=1e-14, atol=0)
    assert float(jnp.max(jnp.abs(states[1].u - u1))) > 0.5 * float(jnp.max(jnp.abs(u1)))  # a third of the way
    # ... and the warm-started chain ends at the one-step equilibrium (Newton rtol 1e-10)
    assert float(jnp.max(jnp.abs(states[-1].u - u1))) <= 1e-9 * float(jnp.max(jnp.abs(u1)))
    assert float(model.tip_extension(states[-1].u)) == pytest.approx(float(model.tip_extension(u1)), rel=1e-10)


def test_moved_mesh_follows_the_epithelium_and_keeps_its_boundaries(model, resolved):
    X = np.asarray(model.roi.points)
    assert np.allclose(np.asarray(resolved[1].points), X, rtol=0, atol=1e-12)  # step 1: the reference mesh
    s = resolved[2]
    x = np.asarray(s.points)
    prev = resolved[1]
    basal = np.asarray(prev.problem.surface(prev.u, 1.0))
    assert np.allclose(x[model.partner], basal, rtol=0, atol=1e-9)  # the epithelium is where the shell is
    held = np.unique(np.concatenate([model.roi.facet_set(n) for n in ("pleura", "sides")]))
    assert np.array_equal(x[held], X[held])
    for name, c in (("symmetry", 1), ("bottom", 2)):  # sliding: the normal coordinate is kept
        n = np.unique(model.roi.facet_set(name))
        assert np.allclose(x[n, c], X[n, c], rtol=0, atol=1e-12)
    inner = np.setdiff1d(np.arange(model.roi.n_points), np.unique(model.roi.facet_set("epithelium")))
    assert np.max(np.abs(x[inner] - X[inner])) > 0.1  # the displacement reaches into the mesenchyme
    moved = eqx.tree_at(lambda m: m.points, model.roi, x)
    check_mesh(moved)  # no inverted tet (quadrature points and vertices)
    assert 0 < float(s.tet_ratio) < 1


def test_transport_on_the_moved_mesh_matches_the_numpy_solve_and_conserves(model, resolved):
    s = resolved[2]
    moved = eqx.tree_at(lambda m: m.points, model.roi, np.asarray(s.points))
    sol = solve_diffusion(moved, 1.0, {"epithelium": 0.0}, {"pleura": 1.0})
    q_np = -sol.flux_density("epithelium", "P1")[model.partner]
    assert np.allclose(np.asarray(s.q), q_np, rtol=0, atol=1e-10 * np.max(np.abs(q_np)))
    # what the pleura produces the moved epithelium absorbs: ∫ q dA over the *current* basal surface
    fq = facet_quadrature(moved, "epithelium")
    qa = np.zeros(model.roi.n_points)
    qa[model.partner] = np.asarray(s.q)
    absorbed = np.einsum("fq,qa,fa->", fq.wdet, fq.N, qa[fq.facets])
    assert absorbed == pytest.approx(facet_quadrature(model.roi, "pleura").measure, rel=1e-9)


def test_resolving_the_transport_changes_the_result(model, resolved):
    q0 = np.asarray(model.flux(1.0, 1.0))
    assert np.allclose(np.asarray(resolved[1].q), q0, rtol=0, atol=1e-10 * np.max(q0))  # step 1: the same flux
    dq = np.max(np.abs(np.asarray(resolved[3].q) - q0)) / np.max(q0)
    assert dq > 0.02  # the grown bud sees another flux
    frozen = gs.grow(model, None, 3, freeze_transport=True)
    tip_r, tip_f = float(model.tip_extension(resolved[-1].u)), float(model.tip_extension(frozen[-1].u))
    assert abs(tip_r - tip_f) > 0.01 * abs(tip_f)
    # the accumulated stretch is the product of each step's increment from its own flux
    lam = np.prod([np.asarray(model.in_plane_stretch(jnp.asarray(s.q), 0.1)) ** (1 / 3) for s in resolved[1:]], 0)
    assert np.allclose(np.asarray(resolved[-1].stretch), lam, rtol=1e-13, atol=0)


@pytest.mark.slow
def test_gradient_through_the_growth_chain(model):
    th = model.theta()

    def tip(beta):
        return model.tip_extension(gs.grow(model, dict(th, beta=beta), 2)[-1].u)

    g = float(jax.grad(tip)(th["beta"]))
    h = 1e-4
    fd = (float(tip(th["beta"] + h)) - float(tip(th["beta"] - h))) / (2 * h)
    assert g == pytest.approx(fd, rel=1e-5)
    assert g > 0


def test_run_growth_writes_steps_and_resumes(tmp_path):
    rec = gs.run_growth(PARAMS, 2, tmp_path, plot=False, say=lambda *_: None)
    assert rec["status"] == "ok" and [r["step"] for r in rec["steps"]] == [0, 1, 2]
    assert rec["steps"][1]["flux_pattern"] in ("single spot", "ring", "split")
    assert rec["steps"][2]["tip_extension_um"] > rec["steps"][1]["tip_extension_um"] > 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["records"][0]["steps"] == json.loads(json.dumps(rec["steps"]))
    assert len((tmp_path / "summary.csv").read_text().splitlines()) == 4  # header + steps 0..2
    said = []
    again = gs.run_growth(PARAMS, 2, tmp_path, resume=True, plot=False, say=said.append)
    assert any("done already" in s for s in said) and again["steps"] == summary["records"][0]["steps"]
    table = gs.format_steps(rec).splitlines()
    assert len(table) == 6 and table[-1].split()[:2] == ["2", rec["steps"][2]["flux_pattern"].split()[0]]


@pytest.mark.parametrize("value,why", [("0", "must be ≥ 1"), ("-3", "must be ≥ 1"), ("2.5", "not an integer"),
                                       ("two", "not an integer")])
def test_bad_growth_steps_is_one_line(value, why, capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "_enable_cache", lambda: None)
    monkeypatch.setattr(gs, "run_growth", lambda *a, **k: pytest.fail("the growth run was started"))
    monkeypatch.setattr(lr, "LungModel", lambda *a, **k: pytest.fail("the lung shell was built"))
    rc = main(["lung", "--growth-steps", value, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "--growth-steps" in err[0] and why in err[0] and "Traceback" not in err[0]


def test_growth_steps_with_a_sweep_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "_enable_cache", lambda: None)
    monkeypatch.setattr(gs, "run_growth", lambda *a, **k: pytest.fail("the growth run was started"))
    rc = main(["lung", "--growth-steps", "2", "--all", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--growth-steps" in err[0] and "--all" in err[0]


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_grow_refuses_a_bad_step_count(model, n):
    with pytest.raises(ParameterError, match="growth-steps must be an integer"):
        gs.grow(model, None, n)


def test_a_tip_driven_into_the_pleura_fails_naming_the_step(tmp_path):
    rec = gs.run_growth(LungParams(geometry=PARAMS.geometry, resolution=TINY, beta=0.35), 4, tmp_path, plot=False,
                        say=lambda *_: None)
    assert rec["status"].startswith("failed: growth step 3: a tet of the mesenchyme inverts")
    assert [r["step"] for r in rec["steps"]] == [0, 1, 2]  # the steps before it are kept
    assert json.loads((tmp_path / rec["name"] / "result.json").read_text())["status"] == rec["status"]
