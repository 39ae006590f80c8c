"""inverse/: parameterisations, sweeps (resume, failures, several devices), fits, sensitivities."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401
from inverse.fit import fit, metric_residual
from inverse.models import Bilayer2D
from inverse.params import StretchParams, parse_param_spec
from inverse.sensitivity import sensitivity_matrix
from inverse.sweep import parse_grid, read_results, run_sweep
from inverse.targets import Target, chamfer, read_width_ratios
from jaxmorph.errors import ParameterError

ROOT = Path(__file__).resolve().parents[1]


# -- parameterisations -----------------------------------------------------------------------
def test_log_parameterisation_round_trip_and_volume_conservation():
    p = parse_param_spec("left:lR,lh,lz")
    lam = {"left": (1 / 1.2, 1.0, 1.2)}
    np.testing.assert_allclose(p.stretches(p.z_from(lam))["left"], lam["left"], rtol=1e-14)
    v = StretchParams(free={"left": ("lR", "lh", "lz")}, volume_conserving=True)
    assert v.size == 2
    s = v.stretches(jnp.array([0.3, -0.1]))["left"]
    assert abs(float(jnp.prod(s)) - 1.0) < 1e-14
    b = StretchParams(free={"left": ("lz",)}, bounds=(0.5, 2.0))
    assert 0.5 < float(b.stretches(jnp.array([40.0]))["left"][2]) <= 2.0
    with pytest.raises(ParameterError, match="unknown stretch component"):
        parse_param_spec("left:lx")


def test_parse_grid():
    names, pts = parse_grid("lz=0.8:1.3:11,lr=0.8:1.2:5")
    assert names == ["lz", "lr"] and pts.shape == (55, 2)
    assert pts[:, 0].min() == 0.8 and pts[:, 1].max() == 1.2
    with pytest.raises(ParameterError):
        parse_grid("lz=0.8:1.3")


# -- sweeps ----------------------------------------------------------------------------------
_SLOW_SWEEP = textwrap.dedent("""
    import sys, time, jax, jax.numpy as jnp, numpy as np
    import jaxmorph
    from inverse.sweep import parse_grid, run_sweep
    def slow(x):
        time.sleep(0.3)
        return x
    def point(th):
        y = jax.pure_callback(slow, jax.ShapeDtypeStruct(th.shape, th.dtype), th, vmap_method="sequential")
        return dict(f=jnp.sum(y ** 2), ok=jnp.all(y < 1.25))
    names, pts = parse_grid("a=0.8:1.3:6,b=1:2:2")
    run_sweep(point, names, pts, sys.argv[1], batch_size=2, resume=len(sys.argv) > 2, progress=False)
""")


def test_killed_sweep_resumes_without_loss_or_duplicates(tmp_path):
    out = tmp_path / "sweep.jsonl"
    script = tmp_path / "s.py"
    script.write_text(_SLOW_SWEEP)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, str(script), str(out)], env=env)
    t0 = time.time()
    while time.time() - t0 < 120:
        if out.exists() and len(out.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(read_results(out))
    assert 0 < n_before < 12
    with open(out, "a") as f:  # a kill in mid-write leaves a truncated line
        f.write('{"key": "a=0.9;b=1", "par')
    subprocess.run([sys.executable, str(script), str(out), "--resume"], env=env, check=True)
    recs = read_results(out)
    keys = [r["key"] for r in recs]
    assert len(keys) == 12 and len(set(keys)) == 12
    failed = [r for r in recs if not r["ok"]]
    assert failed and all("did not converge" in r["reason"] for r in failed)  # a ≥ 1.3 "fails"
    for r in recs:
        a, b = r["params"]["a"], r["params"]["b"]
        assert abs(r["metrics"]["f"] - (a * a + b * b)) < 1e-12
    with pytest.raises(FileExistsError):
        run_sweep(lambda th: dict(f=th[0]), ["a"], np.array([[1.0]]), out, progress=False)


@pytest.fixture(scope="module")
def bilayer():
    return Bilayer2D(names=("lR", "lh"))


def test_batched_sweep_matches_single_solves_and_records_failures(tmp_path, bilayer):
    names, pts = parse_grid("lR=1.0:1.0:1,lh=1.0:1.2:3")
    pts = np.vstack([pts, [[1.0, -0.5]]])  # λ < 0: the solve cannot succeed
    recs = run_sweep(bilayer.metrics, names, pts, tmp_path / "s.jsonl", batch_size=4, progress=False)
    assert [r["ok"] for r in recs] == [True, True, True, False]
    assert recs[-1]["reason"]
    single = bilayer.metrics(jnp.asarray(pts[2]))
    assert abs(recs[2]["metrics"]["tip_deflection"] - float(single["tip_deflection"])) < 1e-10


def test_sweep_over_four_host_devices(tmp_path):
    code = textwrap.dedent(f"""
        import json, jax, numpy as np
        import jaxmorph
        from inverse.models import Bilayer2D
        from inverse.sweep import parse_grid, run_sweep
        assert len(jax.devices()) == 4
        m = Bilayer2D(names=("lh",))
        names, pts = parse_grid("lh=1.0:1.15:4")
        recs = run_sweep(m.metrics, names, pts, "{tmp_path / 'multi.jsonl'}", batch_size=4, progress=False)
        print(json.dumps([r["metrics"]["tip_deflection"] for r in recs]))
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT), XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    multi = json.loads(out.stdout.strip().splitlines()[-1])
    m = Bilayer2D(names=("lh",))
    ref = [float(m.metrics(jnp.array([v]))["tip_deflection"]) for v in np.linspace(1.0, 1.15, 4)]
    np.testing.assert_allclose(multi, ref, rtol=1e-9, atol=1e-12)


# -- fitting and sensitivities ---------------------------------------------------------------
def test_gauss_newton_fit_recovers_known_stretches(bilayer):
    true = bilayer.metrics(jnp.array([0.9, 1.15]))
    targets = [Target("tip_deflection", float(true["tip_deflection"])),
               Target("thickness_ratio", float(true["thickness_ratio"]))]
    p = StretchParams(free={"left": ("lR", "lh")})
    rep = fit(bilayer, p, metric_residual(bilayer, targets), method="gauss-newton", progress=None)
    np.testing.assert_allclose(rep["best"]["stretches"]["left"][:2], [0.9, 1.15], rtol=1e-6)
    assert rep["best"]["loss"] < 1e-12
    assert len(rep["identifiability"]["singular_values"]) == 2
    assert rep["total_solver_calls"] > 0


def test_gauss_newton_stops_at_the_misfit_floor(bilayer):
    # three metrics of two stretches, one of them inconsistent: the loss has a floor > 0
    true = bilayer.metrics(jnp.array([0.9, 1.15]))
    targets = [Target("tip_deflection", float(true["tip_deflection"])),
               Target("thickness_ratio", float(true["thickness_ratio"])),
               Target("tip_extension", float(true["tip_extension"]) + 0.02)]
    p = StretchParams(free={"left": ("lR", "lh")})
    rep = fit(bilayer, p, metric_residual(bilayer, targets), method="gauss-newton", progress=None, max_steps=50)
    best = rep["best"]
    assert best["stop"] in ("ftol", "xtol")  # converged onto the floor, not max_steps
    h = best["loss_history"]
    assert len(h) < 25 and h[-1] > 1e-8
    assert (h[-2] - h[-1]) <= 1e-6 * h[-2]  # a genuine floor: the last step no longer helps


def test_sensitivity_matrix_fd_check(bilayer):
    s = sensitivity_matrix(bilayer, jnp.array([1.0, 1.1]), fd_check=1)
    assert s["fd_check"]["max_rel_error"] < 1e-6
    S = np.asarray(s["normalised"])
    assert S.shape == (3, 2) and np.all(np.isfinite(S))


def test_width_ratio_csv_and_chamfer(tmp_path):
    csv = tmp_path / "w.csv"
    csv.write_text("stage,tissue,left_width,right_width,left_sd,right_sd\n"
                   "39,endoderm,7,10,0.5,0.5\n39,mesoderm,9,10,0.5,0.5\n")
    t = {x.metric: x for x in read_width_ratios(csv)}
    assert abs(t["endoderm_ratio"].value - 0.7) < 1e-12 and t["endoderm_ratio"].sigma > 0
    a = np.random.default_rng(0).normal(size=(20, 3))
    assert float(chamfer(a, a)) == 0.0
    c = float(chamfer(a, a + [0.1, 0, 0]))  # each point is at most 0.1 from its shifted twin
    assert 0 < c <= 0.01 + 1e-15
