"""Assembly throughput: element energies + gradient + tangent per second (tet4, tet10).

    python benchmarks/bench_assembly.py   # writes benchmarks/results/assembly.json
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from jaxmorph.io import atomic_write_json, environment  # noqa: E402
from problems import cube_mesh, cube_problem  # noqa: E402


def median_time(f, *args, repeat=7):
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    rows = []
    grad = eqx.filter_jit(lambda p, u: jax.value_and_grad(p.energy)(u))
    tangent = eqx.filter_jit(lambda p, u: p.hessian_values(u))
    tangent_ad = eqx.filter_jit(lambda p, u: p.element_hessians_autodiff(u))
    for ct, n in (("tet4", 16), ("tet4", 30), ("tet10", 8), ("tet10", 15)):
        mesh = cube_mesh(n, ct)
        p = cube_problem(mesh)
        u = 0.01 * jnp.sin(jnp.arange(p.n_free, dtype=jnp.float64))
        E = mesh.n_cells
        t_grad = median_time(grad, p, u)
        t_tan = median_time(tangent, p, u)
        t_ad = median_time(tangent_ad, p, u) if E <= 30000 else float("nan")
        row = dict(cell_type=ct, n=n, cells=E, dofs=mesh.n_points * 3, nnz=p.pattern.nnz,
                   energy_grad_s=t_grad, tangent_s=t_tan, tangent_jax_hessian_s=t_ad,
                   cells_per_s_energy_grad=E / t_grad, cells_per_s_tangent=E / t_tan,
                   cells_per_s_energy_grad_tangent=E / (t_grad + t_tan))
        rows.append(row)
        print(row, flush=True)
    atomic_write_json(HERE / "results" / "assembly.json", dict(rows=rows, environment=environment()))


if __name__ == "__main__":
    main()
