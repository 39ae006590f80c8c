"""Cost of gradients through the equilibrium, and sweep throughput (batched vs a Python loop).

    python benchmarks/bench_inverse.py [--model stomach3d|bilayer2d] [--points 8]

* gradient: median wall time of ``jax.grad`` of one metric (forward solve + one adjoint solve
  reusing the factors) against the forward solve alone, both compiled and warm; the ratio
  (grad − forward) / forward is the extra cost of the gradient.
* sweep: the same points through one compiled ``vmap`` (batch = all points) and through a loop of
  single compiled solves.
Writes benchmarks/results/inverse_<model>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).resolve().parent


def median(f, repeat=5):
    jax.block_until_ready(f())
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="bilayer2d")
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--resolution", default="coarse")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE.parent))
    from inverse.models import make_model
    from jaxmorph.io import atomic_write_json, environment

    kw = {}
    if args.model == "stomach3d":
        from jaxmorph.scenarios.stomach3d import Stomach3DParams

        kw["params"] = Stomach3DParams(resolution=args.resolution)
    model = make_model(args.model, **kw)
    n = len(model.param_names)
    theta = jnp.asarray([1 / 1.2, 1.0, 1.2][:n] if n == 3 else [1.0, 1.1][:n])
    first = next(k for k in model.metrics(theta) if k != "ok")
    fwd = jax.jit(lambda th: model.metrics(th)[first])
    grad = jax.jit(jax.grad(lambda th: model.metrics(th)[first]))
    t_f = median(lambda: fwd(theta))
    t_g = median(lambda: grad(theta))
    rows = dict(model=args.model, dofs=int(model.mesh.n_points * model.mesh.dim), metric=first,
                forward_s=t_f, forward_plus_gradient_s=t_g, gradient_extra_ratio=(t_g - t_f) / t_f)
    print(rows, flush=True)

    rng = np.random.default_rng(0)
    pts = jnp.asarray(theta[None, :] * np.exp(rng.uniform(-0.05, 0.05, (args.points, n))))
    batched = jax.jit(jax.vmap(lambda th: model.metrics(th)[first]))
    single = jax.jit(lambda th: model.metrics(th)[first])
    t_b = median(lambda: batched(pts), repeat=3)
    t_l = median(lambda: jnp.stack([single(p) for p in pts]), repeat=3)
    vb = np.asarray(batched(pts))
    vl = np.asarray(jnp.stack([single(p) for p in pts]))
    rows.update(sweep_points=args.points, sweep_batched_s=t_b, sweep_loop_s=t_l,
                sweep_batched_over_loop=t_b / t_l, sweep_points_per_s_batched=args.points / t_b,
                sweep_points_per_s_loop=args.points / t_l, sweep_max_abs_difference=float(np.abs(vb - vl).max()))
    print(rows, flush=True)
    atomic_write_json(HERE / "results" / f"inverse_{args.model}.json", dict(rows=[rows], environment=environment()))


if __name__ == "__main__":
    main()
