"""The inverse loop on the coarse 3D stomach: gradients, sweeps, fits, sensitivities.

    python benchmarks/bench_inverse.py [--resolution coarse] [--resume] [--only PART ...]

Parts (each written to benchmarks/results/inverse.json as it finishes):

* ``gradient``: median of ``jax.grad`` of one metric through the equilibrium against the cold
  forward solve alone (both compiled); (grad − forward) / forward is the gradient's extra cost.
* ``loop``: 64 cold ``metrics(theta)`` calls in one process, compilation excluded, over the grid
  of the sweep below — the baseline a sweep must beat.
* ``sweep``: ``jaxmorph sweep --grid 'lz=1.0:1.3:8,lr=0.8:1.0:8'`` as a user runs it, the whole
  command timed (start-up and compilation included): default flags, ``--workers 1 --threads 1``
  and ``--workers 2 --threads 1``, each with the persistent compilation cache already filled by
  an untimed first run.
* ``fit``: Gauss–Newton to (endoderm ratio, mesoderm ratio, bending angle) of λ* = (0.88, 1.05,
  1.15), from λ = 1, twice in one process: the second run is "after compilation".
* ``sensitivity``: ``jaxmorph sensitivity --scenario fig4.22`` timings from its JSON against one
  forward solve.
* ``beam``: the 19,683-DOF bilayer beam with the default ``solve(problem)``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
# compilation is part of what is measured: no persistent cache in this process (or its children,
# unless they are given a cache folder of their own)
os.environ.setdefault("JAXMORPH_CACHE_DIR", "off")
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

GRID = "lz=1.0:1.3:8,lr=0.8:1.0:8"


def _median_time(f, repeat=5):
    import jax

    jax.block_until_ready(f())
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), [float(t) for t in ts]


def _model(resolution):
    from jaxmorph.models import stomach3d

    return stomach3d(resolution)


LEFT = ("left:lR", "left:lh", "left:lz")


def _theta(names, vec):
    return {n: vec[i] for i, n in enumerate(names)}


def part_gradient(args):
    import jax
    import jax.numpy as jnp

    model = _model(args.resolution)
    theta = jnp.asarray([1 / 1.2, 1.0, 1.2])
    fwd = jax.jit(lambda th: model.metrics(_theta(LEFT, th))["bending_angle"])
    grad = jax.jit(jax.grad(lambda th: model.metrics(_theta(LEFT, th))["bending_angle"]))
    t_f, ts_f = _median_time(lambda: fwd(theta))
    t_g, ts_g = _median_time(lambda: grad(theta))
    return dict(dofs=int(model.mesh.n_points * 3), forward_s=t_f, forward_plus_gradient_s=t_g,
                gradient_extra_ratio=(t_g - t_f) / t_f, forward_runs=ts_f, gradient_runs=ts_g)


def part_loop(args):
    import jax
    import jax.numpy as jnp

    from jaxmorph.inverse.sweep import parse_grid

    names, pts = parse_grid(GRID)
    model = _model(args.resolution)
    names = [model.canonical(n) for n in names]
    f = jax.jit(lambda p: model.metrics(_theta(names, p)))
    jax.block_until_ready(f(jnp.asarray(pts[0])))  # compilation excluded
    t0 = time.perf_counter()
    ok = 0
    for p in pts:
        ok += bool(jax.block_until_ready(f(jnp.asarray(p)))["ok"])
    sec = time.perf_counter() - t0
    return dict(points=len(pts), seconds=sec, per_point_s=sec / len(pts), converged=ok)


def _run(cmd, env=None):
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
    return time.perf_counter() - t0, r


def part_sweep(args):
    exe = str(Path(sys.executable).with_name("jaxmorph"))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, JAXMORPH_CACHE_DIR=str(Path(tmp) / "xla"))
        base = [exe, "sweep", "--grid", GRID, "--resolution", args.resolution]
        t, _ = _run(base + ["--out", str(Path(tmp) / "first")], env)
        out["default_first_run_empty_cache_s"] = t
        for label, flags in [("default", []), ("workers1_threads1", ["--workers", "1", "--threads", "1"]),
                             ("workers2_threads1", ["--workers", "2", "--threads", "1"])]:
            d = Path(tmp) / label
            t, _ = _run(base + flags + ["--out", str(d)], env)
            recs = [json.loads(x) for x in (d / "sweep.jsonl").read_text().splitlines()]
            out[label] = dict(seconds=t, points=len(recs), ok=sum(r["ok"] for r in recs),
                              warm=sum(r["warm"] for r in recs),
                              median_point_s=float(np.median([r["seconds"] for r in recs])),
                              median_iterations=float(np.median([r["iterations"] for r in recs])))
    out["workers2_over_workers1_speedup"] = out["workers1_threads1"]["seconds"] / out["workers2_threads1"]["seconds"]
    return out


def part_fit(args):
    import jax.numpy as jnp

    from jaxmorph.inverse.fit import fit
    from jaxmorph.inverse.targets import Target

    model = _model(args.resolution)
    lam = (0.88, 1.05, 1.15)
    m = model.metrics(_theta(LEFT, jnp.asarray(lam)))
    targets = [Target(k, float(m[k]), 1.0) for k in ("endoderm_ratio", "mesoderm_ratio", "bending_angle")]
    runs = []
    for _ in range(2):
        t0 = time.perf_counter()
        # from λ = 1 (the start the old inverse side always took)
        rep = fit(model, targets, list(LEFT), start=dict.fromkeys(LEFT, 1.0), method="gauss-newton", max_steps=40,
                  progress=None)
        sec = time.perf_counter() - t0
        got = [rep["parameters"][n]["value"] for n in LEFT]
        err = float(np.max(np.abs(np.asarray(got) / np.asarray(lam) - 1)))
        runs.append(dict(seconds=sec, solver_calls=rep["total_solver_calls"], max_rel_error=err,
                         steps=len(rep["best"]["loss_history"]) - 1, stop=rep["best"]["stop"],
                         loss=rep["best"]["loss"]))
    return dict(truth=lam, first_run=runs[0], after_compilation=runs[1])


def part_sensitivity(args):
    exe = str(Path(sys.executable).with_name("jaxmorph"))
    with tempfile.TemporaryDirectory() as tmp:
        t, _ = _run([exe, "sensitivity", "--scenario", "fig4.22", "--resolution", args.resolution, "--out", tmp])
        s = json.loads((Path(tmp) / "sensitivity.json").read_text())
    # the forward solve in the command includes its compilation: the compiled forward time is
    # the gradient part's median (same model, same run of this script)
    done = json.loads((HERE / "results" / "inverse.json").read_text())
    fwd = done["gradient"]["forward_s"]
    return dict(command_s=t, first_forward_solve_s=s["seconds_forward"], jacobian_s=s["seconds_jacobian"],
                jacobian_compile_s=s["seconds_jacobian_compile"], compiled_forward_s=fwd,
                forward_plus_jacobian_over_forward=(fwd + s["seconds_jacobian"]) / fwd,
                fd_max_rel_error=s["fd_check"]["max_rel_error"])


def part_beam(args):
    from problems import beam_mesh, beam_problem

    from jaxmorph.solve import solve

    p = beam_problem(beam_mesh(8))
    r = solve(p)
    return dict(dofs=int(beam_mesh(8).n_points * 3), iterations=r.iterations, continuation_steps=len(r.accepted),
                rejected_steps=len(r.steps) - len(r.accepted), compile_s=r.compile_seconds,
                solve_s=r.solve_seconds - r.compile_seconds)


PARTS = dict(gradient=part_gradient, loop=part_loop, sweep=part_sweep, fit=part_fit, sensitivity=part_sensitivity,
             beam=part_beam)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--only", nargs="*", choices=sorted(PARTS))
    args = ap.parse_args()
    import jaxmorph  # noqa: F401
    from common import run_parts

    parts = {k: (lambda f=f: dict(f(args), load_average=os.getloadavg())) for k, f in PARTS.items()
             if not args.only or k in args.only}
    # --only reruns those parts and keeps the others' results; --resume skips parts already done
    run_parts(HERE / "results" / "inverse.json", parts, resume=args.resume or bool(args.only),
              always=() if args.resume else tuple(args.only or ()))


if __name__ == "__main__":
    main()
