"""Stomach bending (thesis chapter 4) at coarse resolution: the 2D λ study and a few 3D scenarios.

Full resolution runs live in benchmarks/bench_stomach.py.
"""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import ParameterError
from jaxmorph.scenarios import stomach
from jaxmorph.scenarios.stomach import run2d as s2
from jaxmorph.scenarios.stomach import run3d as s3

#: the coarsest 3D mesh (the uniform refinement family's first level)
TEST_RES = "level1"


@pytest.fixture(scope="module")
def model3d():
    return stomach.stomach3d(params=stomach.Stomach3DParams(resolution=TEST_RES))


@pytest.fixture(scope="module")
def results3d(model3d):
    return {name: s3.run_scenario(name, model3d, progress=None) for name in ("fig4.22", "fig4.18", "fig4.12")}


def test_2d_lambda_study_curvature_grows(tmp_path):
    recs = s2.run_study("lambda", out_dir=tmp_path, progress=None, plot=False)
    k = [r["curvature_per_um"] for r in recs]
    turn = [r["turning_angle_deg"] for r in recs]
    wall = [r["left_wall_curvature_change"] for r in recs]
    assert abs(k[0]) < 1e-12 and abs(turn[0]) < 1e-9  # λ = 1: nothing happens
    assert 0 < k[1] < k[2] and 0 < turn[1] < turn[2] and 0 < wall[1] < wall[2]
    assert all(r["converged"] for r in recs)
    summ = json.loads((tmp_path / "lambda" / "summary.json").read_text())
    assert [c["case"] for c in summ["cases"]] == ["lambda_1", "lambda_1.25", "lambda_1.5"]
    assert (tmp_path / "lambda" / "lambda_1.5" / "lambda_1.5.vtu").exists()


def test_fig4_22_bends_anticipated_with_thinner_left_endoderm(results3d):
    r = results3d["fig4.22"]
    assert r["bending_angle_deg"] > 10.0
    assert r["curvature_per_um"] > 0 and r["deflection_um"] > 0
    assert r["width_ratios"]["endoderm"] < 0.95
    assert r["agrees_with_thesis"] is True and r["matches_mechanics"] is True
    # λR λh λz = 1 on the left: volume is conserved up to the elastic response
    assert abs(r["region_volume_ratios"]["endoderm_left"] - 1.0) < 0.05


def test_axial_shrinking_bends_the_other_way(results3d):
    r = results3d["fig4.18"]  # λz = 1/1.2
    assert r["bending_angle_deg"] < -10.0
    assert r["model_bending"] == "opposite" and r["agrees_with_thesis"] is True


def test_radial_growth_thickens_without_bending(results3d):
    r = results3d["fig4.12"]
    assert abs(r["bending_angle_deg"]) < stomach.BEND_TOL_DEG
    assert r["width_ratios"]["wall"] > 1.1 and r["width_ratios"]["endoderm"] > 1.1
    assert r["agrees_with_thesis"] is True


def test_metrics_are_differentiable(model3d, results3d):
    """The metrics are pure JAX functions of x: their gradient matches finite differences."""
    x = jnp.asarray(model3d.mesh.points + 0.0)
    rng = np.random.default_rng(0)
    x = x + 0.5 * jnp.asarray(rng.normal(size=x.shape))
    v = jnp.asarray(rng.normal(size=x.shape))
    m = model3d.metrics_operator
    fs = {"bending angle": lambda m, y: m.bending_angle(y), "curvature": lambda m, y: m.curvature(y),
          "endoderm ratio": lambda m, y: m.width_ratios(y)["endoderm"], "volume": lambda m, y: m.volume_ratio(y)}
    for name, f in fs.items():
        val_grad = eqx.filter_jit(lambda m, y: (f(m, y), jax.grad(f, argnums=1)(m, y)))
        _, g = val_grad(m, x)
        h = 1e-5
        fd = (val_grad(m, x + h * v)[0] - val_grad(m, x - h * v)[0]) / (2 * h)
        assert abs(float(jnp.sum(g * v)) - float(fd)) <= 1e-5 * max(abs(float(fd)), 1e-8), name


def test_unknown_scenario_is_a_clear_error():
    with pytest.raises(ParameterError, match="unknown stomach3d scenario 'fig4.99'.*fig4.11"):
        stomach.resolve_scenario("fig4.99")
    with pytest.raises(ParameterError, match="three"):
        stomach.parse_lambdas("1.0,1.2")
    assert stomach.resolve_scenario("4.22").lambdas == stomach.SCENARIOS["fig4.22"].lambdas
    assert stomach.parse_lambdas("1/1.2, 1, sqrt(1.2)") == pytest.approx((1 / 1.2, 1.0, 1.2**0.5))
    with pytest.raises(ParameterError, match="unknown stomach2d study"):
        stomach.resolve_study("nope")


def test_cli_user_triple_and_resume(tmp_path, capsys):
    from jaxmorph.cli import build_parser

    def main(argv):  # the CLI without jaxmorph.cli.main's global persistent-cache switch
        args = build_parser().parse_args(argv)
        return args.func(args)

    out = tmp_path / "run"
    args = ["stomach3d", "--lambdas", "1,1,1.1", "--resolution", TEST_RES, "--out", str(out), "--no-plot"]
    assert main(args) == 0
    summ = json.loads((out / "summary.json").read_text())
    (row,) = summ["scenarios"]
    assert row["scenario"] == "lambdas_1_1_1.1" and row["bending_angle_deg"] > 1.0
    assert (out / "lambdas_1_1_1.1" / "lambdas_1_1_1.1.vtu").exists()
    capsys.readouterr()
    assert main(args + ["--resume"]) == 0
    assert "skipped (--resume)" in capsys.readouterr().out
    assert main(["stomach3d", "--scenario", "fig9", "--out", str(out)]) == 2


@pytest.mark.slow
def test_all_thirteen_coarse(tmp_path):
    recs = s3.run_many(list(stomach.SCENARIOS), stomach.Stomach3DParams(resolution="coarse"), out_dir=tmp_path,
                       progress=None, plot=False)
    assert all(r["converged"] for r in recs)
    for r in recs:
        assert r["matches_mechanics"], r["scenario"]
    assert (tmp_path / "summary.csv").read_text().count("\n") == 14
