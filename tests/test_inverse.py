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
from jaxmorph.inverse.fit import fit
from jaxmorph.inverse.params import parameter_vector
from jaxmorph.models import bilayer2d
from jaxmorph.inverse.sensitivity import sensitivity_matrix
from jaxmorph.inverse.sweep import parse_grid, read_results, run_sweep
from jaxmorph.inverse.shape import chamfer
from jaxmorph.inverse.targets import Target, read_width_ratios
from jaxmorph.errors import ParameterError

ROOT = Path(__file__).resolve().parents[1]


# -- parameterisations -----------------------------------------------------------------------
def test_log_parameterisation_round_trip_and_volume_conservation(bilayer):
    p = parameter_vector(bilayer, "lower:lR,lh,lz")
    assert p.names == ("lower:lR", "lower:lh", "lower:lz") and p.kinds == ("log",) * 3
    lam = {"lower:lR": 1 / 1.2, "lower:lh": 1.0, "lower:lz": 1.2}
    th = p.theta(p.z_from(lam))
    np.testing.assert_allclose([float(th[k]) for k in lam], list(lam.values()), rtol=1e-14)
    v = parameter_vector(bilayer, "lower:lR,lh,lz", volume_conserving=True)
    assert v.size == 2 and v.eliminated == ("lower:lz",)
    s = v.theta(jnp.array([0.3, -0.1]))
    assert abs(float(s["lower:lR"] * s["lower:lh"] * s["lower:lz"]) - 1.0) < 1e-14
    # two of three fitted: the third keeps the model's value in the product
    w = parameter_vector(bilayer, "lower:lR,lh", volume_conserving=True, values={"lower:lz": 1.25})
    s = w.theta(jnp.array([0.2]))
    assert abs(float(s["lower:lR"] * s["lower:lh"]) * 1.25 - 1.0) < 1e-14
    b = parameter_vector(bilayer, ["lz"], bounds=(0.5, 2.0))
    assert 0.5 < float(b.theta(jnp.array([40.0]))["lower:lz"]) <= 2.0
    nu = parameter_vector(bilayer, ["nu"])  # bounded quantity: a logistic map onto (-1, 0.5)
    assert nu.kinds == ("logit",) and -1 < float(nu.theta(jnp.array([20.0]))["all:nu"]) < 0.5
    np.testing.assert_allclose(float(nu.theta(nu.z_from({"all:nu": 0.3}))["all:nu"]), 0.3, rtol=1e-14)
    with pytest.raises(ParameterError, match="unknown parameter 'lower:lx'"):
        parameter_vector(bilayer, "lower:lx")
    with pytest.raises(ParameterError, match="repeat"):
        parameter_vector(bilayer, "lh,lower:lh")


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
    from jaxmorph.inverse.sweep import parse_grid, run_sweep
    def slow(x):
        time.sleep(0.3)
        return x
    def point(th):
        y = jax.pure_callback(slow, jax.ShapeDtypeStruct(th.shape, th.dtype), th, vmap_method="sequential")
        return dict(f=jnp.sum(y ** 2), ok=jnp.all(y < 1.25))
    names, pts = parse_grid("a=0.8:1.3:6,b=1:2:2")
    run_sweep(point, names, pts, sys.argv[1], resume=len(sys.argv) > 2, progress=False, chunk_size=2)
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
    return bilayer2d()


def _at(lR, lh):
    return {"lower:lR": lR, "lower:lh": lh}


def test_path_following_sweep_matches_cold_solves_and_records_failures(tmp_path, bilayer):
    """Warm-started (path-followed) points equal cold solves to the solver tolerance; a point that
    cannot be solved is recorded with its reason, not dropped."""
    names, pts = parse_grid("lR=0.95:1.05:2,lh=1.0:1.06:4")
    pts = np.vstack([pts, [[1.0, -0.5]]])  # λ < 0: the solve cannot succeed
    recs = run_sweep(bilayer, names, pts, tmp_path / "s.jsonl", progress=False, chunk_size=16)
    assert [r["ok"] for r in recs] == [True] * 8 + [False]
    assert "lower:lh" in recs[-1]["reason"] and "> 0" in recs[-1]["reason"]
    assert sum(r["warm"] for r in recs) >= 6  # all but the first point of the path were path-followed
    for r, p in zip(recs[:-1], pts[:-1]):
        cold = bilayer.metrics(_at(*p))
        for k, v in r["metrics"].items():
            assert abs(v - float(cold[k])) <= 1e-8 * max(abs(float(cold[k])), 1e-3), (k, v, float(cold[k]))


def test_boustrophedon_path_visits_grid_neighbours():
    from jaxmorph.inverse.sweep import path_order

    shape = (3, 4, 2)
    order = path_order(shape)
    assert sorted(order.tolist()) == list(range(24))
    idx = np.array(np.unravel_index(order, shape)).T
    steps = np.abs(np.diff(idx, axis=0)).sum(axis=1)
    assert np.all(steps == 1)


_DASK_SWEEP = textwrap.dedent("""
    import json, os, signal, sys
    import jaxmorph
    from jaxmorph.inverse.sweep import ModelSpec, parse_grid, run_sweep
    from distributed import Client, LocalCluster
    from jaxmorph.inverse.cluster import worker_env
    if __name__ == "__main__":
        names, pts = parse_grid("lR=0.95:1.05:5,lh=1.0:1.04:6")
        spec = ModelSpec.of("bilayer2d")
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, env=worker_env(1),
                               dashboard_address=None)
        client = Client(cluster)
        killed = []
        def kill_one(recs):
            if not killed:  # after the first chunk: SIGKILL a worker that is busy with another
                pid = next(iter(client.run(os.getpid).values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
        recs = run_sweep(spec, names, pts, sys.argv[1], client=client, chunk_size=3, on_chunk=kill_one,
                         progress=False)
        print(json.dumps(dict(killed=killed, n=len(recs))))
        client.close(); cluster.close()
""")


def test_dask_sweep_survives_a_killed_worker(tmp_path, bilayer):
    out = tmp_path / "dask.jsonl"
    script = tmp_path / "d.py"
    script.write_text(_DASK_SWEEP)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, str(script), str(out)], env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["killed"] and info["n"] == 30
    recs = read_results(out)
    keys = [r["key"] for r in recs]
    assert len(keys) == 30 and len(set(keys)) == 30  # nothing lost, nothing written twice
    assert all(r["ok"] for r in recs)
    r = next(r for r in recs if r["params"] == {"lR": 1.0, "lh": 1.04})
    cold = bilayer.metrics(_at(1.0, 1.04))
    assert abs(r["metrics"]["tip_deflection"] - float(cold["tip_deflection"])) <= 1e-8 * abs(float(cold["tip_deflection"]))


def test_gauss_newton_fit_recovers_known_stretches(bilayer):
    true = bilayer.metrics(_at(0.9, 1.15))
    targets = [Target("tip_deflection", float(true["tip_deflection"])),
               Target("thickness_ratio", float(true["thickness_ratio"]))]
    rep = fit(bilayer, targets, ["lR", "lh"], start=_at(1.0, 1.0), method="gauss-newton", progress=None)
    got = [rep["parameters"][k]["value"] for k in ("lower:lR", "lower:lh")]
    np.testing.assert_allclose(got, [0.9, 1.15], rtol=1e-6)
    assert rep["best"]["loss"] < 1e-12
    assert rep["converged"] and rep["best"]["stop"] == "tol"  # an exact fit is converged (noise floor)
    assert all(rep["parameters"][k]["determined"] and rep["parameters"][k]["std"] > 0 for k in ("lower:lR", "lower:lh"))
    assert len(rep["identifiability"]["singular_values"]) == 2
    assert rep["total_solver_calls"] > 0


def test_gauss_newton_stops_at_the_misfit_floor(bilayer):
    # three metrics of two stretches, one of them inconsistent: the loss has a floor > 0
    true = bilayer.metrics(_at(0.9, 1.15))
    targets = [Target("tip_deflection", float(true["tip_deflection"])),
               Target("thickness_ratio", float(true["thickness_ratio"])),
               Target("tip_extension", float(true["tip_extension"]) + 0.02)]
    rep = fit(bilayer, targets, "lower:lR,lh", start=_at(1.0, 1.0), progress=None, max_steps=50)
    best = rep["best"]
    assert best["stop"] in ("ftol", "xtol", "stationary") and rep["converged"]  # converged onto the floor, not max_steps
    h = best["loss_history"]
    assert len(h) < 25 and h[-1] > 1e-8
    assert (h[-2] - h[-1]) <= 1e-6 * h[-2]  # a genuine floor: the last step no longer helps


def test_sensitivity_matrix_fd_check(bilayer):
    s = sensitivity_matrix(bilayer, "lower:lR,lh", at=_at(1.0, 1.1), fd_check=1)
    assert s["fd_check"]["max_rel_error"] < 1e-6
    S = np.asarray(s["normalised"])
    assert S.shape == (3, 2) and np.all(np.isfinite(S))
    # a modulus and a bounded quantity are columns like any other
    # (their columns are small — a uniform modulus scale does not move a growth equilibrium — so
    # the difference takes a larger step, h = 1e-3, whose truncation error is O(h²))
    for col in (0, 1):
        s = sensitivity_matrix(bilayer, ["upper:E", "nu"], at=_at(1.0, 1.1), fd_check=col, h=1e-3)
        assert s["params"] == ["upper:E", "all:nu"] and s["fd_check"]["max_rel_error"] < 1e-4, s["fd_check"]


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


def test_dask_chains_one_per_worker_cut_into_tasks():
    from jaxmorph.inverse.sweep import _links, default_chunk_size

    assert default_chunk_size(64, 2) == 32 and default_chunk_size(64, 1) == 64
    assert default_chunk_size(1000, 2) == 256  # long chains are cut (each chain starts cold)
    assert default_chunk_size(64, 1, distributed=False) == 32
    idx = list(range(30))
    links = _links(idx)
    assert sum(links, []) == idx and max(map(len, links)) <= 8 and len(links) == 4
    assert _links([5, 6]) == [[5, 6]]
