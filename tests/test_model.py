"""The model layer: one contract every Model meets, names of any group and quantity, parameters
recovered from targets made on another mesh, undetermined directions reported as such, and a
user's own mesh as a model file."""

import json
import textwrap

import jax
import numpy as np
import pytest

import jaxmorph
from jaxmorph.errors import ParameterError
from jaxmorph.inverse.fit import fit
from jaxmorph.inverse.targets import Target
from jaxmorph.mesh import Mesh, box, write_mesh
from jaxmorph.model import Model
from jaxmorph.models import bilayer2d, from_mesh, load_model_file, lung, stomach2d, stomach3d
from jaxmorph.scenarios.lung.geometry import LungGeometry, LungResolution
from jaxmorph.scenarios.lung.model import LungParams


def _free_box(n=2):
    """A unit tet4 box with two regions (x below / above 0.5) held by three symmetry planes."""
    m = box(n, n, n, cell_type="tet4")
    xc = m.points[m.cells].mean(axis=1)[:, 0]
    mesh = Mesh(m.points, m.cells, m.cell_type, {"a": np.flatnonzero(xc < 0.5), "b": np.flatnonzero(xc >= 0.5)},
                m.facets)
    bcs = [dict(facets="xmin", components=[0]), dict(facets="ymin", components=[1]),
           dict(facets="zmin", components=[2])]
    return mesh, bcs


MODELS = {
    "bilayer2d": lambda: bilayer2d(),
    "stomach3d": lambda: stomach3d("level1"),
    "stomach2d": lambda: stomach2d(),
    "lung": lambda: lung(LungParams(geometry=LungGeometry(case=3, L=20.0),
                                    resolution=LungResolution(n_theta=6, n_tube=2, n_cap=6, n_rho=3), order=2)),
    "from_mesh": lambda: from_mesh(_free_box()[0], {"E": 10.0, "nu": 0.3}, {"a": {"growth": [1.1, 1.0, 1.0]}},
                                   bcs=_free_box()[1]),
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_model_meets_the_contract(name):
    """Names and defaults, shapes, unknown names refused with the model's names, a warm start that
    agrees with a cold solve, and ∂metrics/∂θ (implicit) against central differences."""
    model = MODELS[name]()
    assert isinstance(model, Model) and isinstance(model, jaxmorph.Model)
    params = model.parameters
    assert list(params) == list(model.values) and set(params) <= set(model.names)
    assert all(np.ndim(v) == 0 for v in params.values())
    with pytest.raises(ParameterError, match="unknown parameter 'nope:lz'.*" + list(params)[0]):
        model.complete({"nope:lz": 1.0})
    u0, st = model.solve()
    assert bool(st.converged)
    m0 = model.metrics_at_jit({}, u0)
    assert all(np.ndim(v) == 0 and np.isfinite(float(v)) for v in m0.values())
    # one scalar parameter of each model, differentiated through the equilibrium (the implicit
    # tangent at the known equilibrium: what fits and sensitivities use)
    p = next(n for n in params if model.quantity(n) in ("lh", "lz", "beta"))
    x0 = float(params[p])
    keys = list(m0)
    grad = jax.jacfwd(lambda v: {k: model.metrics_at({p: v}, u0)[k] for k in keys})(x0)
    h = 1e-5 * abs(x0)
    fd = {}
    for sgn in (1, -1):
        u, s = model.solve({p: x0 + sgn * h}, start=({}, u0))
        assert bool(s.converged) and bool(s.warm)
        fd[sgn] = model.metrics_at_jit({p: x0 + sgn * h}, u)
    for k in keys:
        d = (float(fd[1][k]) - float(fd[-1][k])) / (2 * h)
        assert abs(float(grad[k]) - d) <= 1e-5 * max(abs(d), 1e-6) + 1e-9, (name, p, k, float(grad[k]), d)
    # a warm start from a nearby equilibrium lands on the cold solve's equilibrium
    u, _ = model.solve({p: x0 + h})
    cold = model.metrics_at_jit({p: x0 + h}, u)
    for k in keys:
        assert abs(float(fd[1][k]) - float(cold[k])) <= 1e-8 * max(abs(float(cold[k])), 1e-6)


def test_metrics_is_a_pure_differentiable_function():
    """``metrics`` (a cold solve) under ``jax.grad``: implicit derivatives against differences."""
    model = bilayer2d()
    f = lambda v: model.metrics({"lower:lh": v})["tip_deflection"]  # noqa: E731
    g = float(jax.grad(f)(1.1))
    d = (float(f(1.1 + 1e-5)) - float(f(1.1 - 1e-5))) / 2e-5
    assert abs(g - d) <= 1e-6 * abs(d) and bool(model.metrics()["ok"])


def test_names_groups_aliases_and_overrides():
    m = stomach3d("level1")
    assert {"left:lz", "right:lz", "endoderm:E", "mesoderm:E", "all:nu"} <= set(m.parameters)
    assert m.canonical("lz") == "left:lz" and m.canonical("λR") == "left:lR" and m.canonical("nu") == "all:nu"
    assert m.canonical("right:lambda_z") == "right:lz" and m.canonical("endoderm_left:lz") == "endoderm_left:lz"
    with pytest.raises(ParameterError, match="given twice"):
        m.complete({"lz": 1.1, "left:lz": 1.2})
    for bad, what in (({"right:lz": 0.0}, "> 0"), ({"all:nu": 0.5}, r"\(-1, 0.5\)"), ({"left:lz": np.nan}, "> 0"),
                      ({"mesoderm:E": -1.0}, "> 0")):
        with pytest.raises(ParameterError, match=what):
            m.complete(bad)
    # a region overrides its group; a per-cell array is one value per cell of its group
    base = m.problem()
    left = np.asarray(m.setup.cells["left"])
    endo_l = np.asarray(m.setup.cells["endoderm_left"])
    lam = np.asarray(m.problem({"endoderm_left:lz": 1.5}).growth.stretches)[:, 0, 2]
    assert np.all(lam[endo_l] == 1.5) and np.all(lam[np.setdiff1d(left, endo_l)] == 1.2)
    field = np.linspace(1.0, 1.3, left.size)
    lam = np.asarray(m.problem({"left:lz": field}).growth.stretches)[:, 0, 2]
    np.testing.assert_array_equal(lam[left], field)
    assert np.all(lam[np.asarray(m.setup.cells["right"])] == 1.0)
    with pytest.raises(ParameterError, match="shape"):
        m.complete({"left:lz": np.ones(3)})
    # the moduli per layer reach the material
    mu = np.asarray(m.problem({"mesoderm:E": 300.0}).material.mu)
    meso = np.asarray(m.setup.cells["mesoderm"])
    assert np.allclose(mu[meso], 300.0 / 2.9) and np.allclose(np.delete(mu, meso), 100.0 / 2.9)
    assert np.asarray(base.material.mu).shape == mu.shape
    # two overrides of equal size sharing cells cannot both hold; a more specific one wins
    mesh, bcs = _free_box()
    u = from_mesh(mesh, groups={"g1": ["a"], "g2": ["a"], "ab": ["a", "b"]}, bcs=bcs)
    with pytest.raises(ParameterError, match="g1:lz and g2:lz both set lz"):
        u.problem({"g1:lz": 1.1, "g2:lz": 1.2})
    lam = np.asarray(u.problem({"ab:lz": 1.1, "g1:lz": 1.2}).growth.stretches)[:, 0, 2]
    a_cells = np.asarray(u.setup.cells["a"])
    assert np.all(lam[a_cells] == 1.2) and np.all(np.delete(lam, a_cells) == 1.1)


def test_stomach3d_replace_keeps_one_compiled_solver():
    m = stomach3d("level1")
    m2 = m.replace({"right:lz": 1.1})
    assert float(m2.parameters["right:lz"]) == 1.1 and float(m.parameters["right:lz"]) == 1.0
    assert m2.setup is m.setup
    with pytest.raises(ParameterError, match="region overrides"):
        m.replace({"endoderm_left:lz": 1.1})


@pytest.fixture(scope="module")
def stomach_targets():
    """Metric targets made on the coarse stomach (not the fitted mesh) at right:lz = 1.07."""
    fine = stomach3d("coarse").metrics({"right:lz": 1.07})
    return [Target(k, float(fine[k]), 0.01) for k in ("bending_angle", "endoderm_ratio", "mesoderm_ratio")]


def test_right_side_stretch_recovered_from_another_mesh(stomach_targets):
    """The right side's λz, which the old inverse side could not reach, from targets made on a
    finer mesh; the left side keeps the scenario's values (fig4.22), not 1."""
    model = stomach3d("level1")
    rep = fit(model, stomach_targets, ["right:lz"], start={"right:lz": 1.0}, progress=None)
    assert rep["converged"]
    got = rep["parameters"]["right:lz"]["value"]
    assert abs(got / 1.07 - 1) < 0.01, got
    assert rep["parameters"]["right:lz"]["determined"] and rep["parameters"]["right:lz"]["std"] > 0


def test_per_layer_modulus_recovered_from_a_finer_mesh():
    """A per-layer stiffness (upper:E) of the bilayer from targets made on a twice finer mesh."""
    true = bilayer2d(n=24).metrics({"upper:E": 3.0})
    targets = [Target(k, float(true[k]), 1e-3) for k in ("tip_deflection", "tip_extension")]
    rep = fit(bilayer2d(n=12), targets, ["upper:E"], start={"upper:E": 1.0}, progress=None)
    assert rep["converged"] and abs(rep["parameters"]["upper:E"]["value"] / 3.0 - 1) < 0.005


def test_three_parameters_from_two_data_report_the_undetermined_direction():
    model = bilayer2d()
    true = model.metrics({"lower:lR": 0.95, "lower:lh": 1.15})
    targets = [Target(k, float(true[k])) for k in ("tip_deflection", "thickness_ratio")]
    rep = fit(model, targets, "lower:lR,lh,lz", progress=None)
    idf = rep["identifiability"]
    assert len(idf["undetermined_directions"]) == 1
    params = rep["parameters"]
    assert any(not d["determined"] for d in params.values())
    for d in params.values():  # std is None exactly where the data do not determine the parameter
        assert (d["std"] is None) == (not d["determined"])
    json.dumps(params)  # the report is JSON-ready


def test_user_model_file_grows_a_box_exactly(tmp_path):
    """A TOML model file over a user's mesh: isotropic growth 1.1 of a body held only by symmetry
    planes gives volume ratio 1.1³ exactly; a region's own default overrides the body's."""
    mesh, _ = _free_box()
    write_mesh(tmp_path / "box.vtu", mesh)
    (tmp_path / "model.toml").write_text(textwrap.dedent("""
        [mesh]
        file = "box.vtu"
        [material]
        E = 10.0
        nu = 0.3
        [regions.a]
        E = 20.0
        [[bc]]
        facets = "xmin"
        components = [0]
        [[bc]]
        facets = "ymin"
        components = [1]
        [[bc]]
        facets = "zmin"
        components = [2]
    """))
    m = load_model_file(tmp_path / "model.toml")
    assert {"all:lR", "all:E", "a:E"} <= set(m.parameters) and float(m.parameters["a:E"]) == 20.0
    met = m.metrics({"all:lR": 1.1, "all:lh": 1.1, "all:lz": 1.1})
    assert abs(float(met["volume_ratio"]) - 1.331) < 1e-9 and abs(float(met["volume_ratio_a"]) - 1.331) < 1e-9
    (tmp_path / "bad.toml").write_text('[mesh]\nfile = "box.vtu"\n[regions.c]\nE = 1.0\n')
    with pytest.raises(ParameterError, match="regions.c: unknown region"):
        load_model_file(tmp_path / "bad.toml")
    (tmp_path / "out.toml").write_text('[mesh]\nfile = "../elsewhere/box.vtu"\n')
    with pytest.raises(ParameterError, match="leaves its folder"):
        load_model_file(tmp_path / "out.toml")


def test_jaxmorph_solve_runs_a_model_file(tmp_path, capsys):
    from jaxmorph.cli import main

    mesh, _ = _free_box()
    write_mesh(tmp_path / "box.vtu", mesh)
    (tmp_path / "m.toml").write_text('[mesh]\nfile = "box.vtu"\n[material]\nE = 5.0\n'
                                     '[[bc]]\nfacets = "xmin"\ncomponents = [0]\n[[bc]]\nfacets = "ymin"\n'
                                     'components = [1]\n[[bc]]\nfacets = "zmin"\ncomponents = [2]\n')
    rc = main(["solve", str(tmp_path / "m.toml"), "--set", "lR=1.2", "--set", "lh=1.2", "--set", "lz=1.2",
               "--out", str(tmp_path / "o")])
    assert rc == 0
    rec = json.loads((tmp_path / "o" / "result.json").read_text())
    assert abs(rec["measures"]["volume_ratio"] - 1.728) < 1e-9 and (tmp_path / "o" / "solution.vtu").exists()
    assert main(["solve", str(tmp_path / "m.toml"), "--set", "b:lz=0", "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "b:lz" in err[0] and "> 0" in err[0]


def test_import_sets_float64_and_nothing_else():
    import subprocess
    import sys

    code = ("import jaxmorph, jax; from jaxmorph import malloc; from jaxmorph.solve import pattern as linear; "
            "print(jax.config.jax_enable_x64, jax.config.jax_compilation_cache_dir, malloc._enabled, "
            "linear._PROCESS_DEFAULT['name'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["True", "None", "False", "None"], out.stdout + out.stderr


def test_a_bad_value_gives_the_same_message_under_jit():
    """The domain check of a parameter runs on traced values too (jit, grad): not "did not converge"."""
    import equinox as eqx

    model = bilayer2d()
    with pytest.raises(ParameterError, match="parameter lower:lh: must be finite and > 0"):
        model.complete({"lower:lh": -1.0})
    f = jax.jit(lambda v: model.complete({"lower:lh": v})["lower:lh"] * 2)
    assert float(f(1.5)) == 3.0
    with pytest.raises(Exception, match="parameter lower:lh: must be finite and > 0"):
        jax.block_until_ready(f(-1.0))
    g = jax.jit(lambda v: model.complete({"all:nu": v})["all:nu"])
    with pytest.raises(Exception, match=r"parameter all:nu: must be in \(-1, 0.5\)"):
        jax.block_until_ready(g(0.5))
    assert eqx  # equinox's runtime errors carry the message
