"""Growth-field fits on the coarse 3D stomach (issue 25).

1. Gradient cost against the number of field coefficients P (bands 1, 8, 64, one per cell): the
   adjoint gradient of a shape misfit at a known equilibrium, median of 5, against a warm solve.
2. A smooth axial λz profile on the left wall (1.1 + 0.125 cos(π s), 25 % amplitude), target made
   on the MEDIUM mesh (4,000 surface points, no noise: the residual is the mesh difference), fitted
   on the coarse mesh with 8 bands and one value per cell (the weight by the evidence, σ estimated).
3. A piecewise-constant 8-band λz made on the medium mesh, fitted with 8 bands: errors against the
   reported standard deviations.

    python benchmarks/bench_field.py            # writes benchmarks/results/field.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--target-resolution", default="medium")
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: gradient,smooth,bands")
    ap.add_argument("--cells", action="store_true", help="also the per-cell fit of the smooth profile (long)")
    args = ap.parse_args()
    import jax.numpy as jnp

    import jaxmorph

    jaxmorph.configure(cache=True)
    from jaxmorph.inverse.field import growth_field
    from jaxmorph.inverse.field_fit import FieldVector, fit_field
    from jaxmorph.inverse.fit import _as_residual
    from jaxmorph.inverse.shape import sample_surface, shape_data
    from jaxmorph.inverse.warm import WarmResidual
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.mesh.surface import surface_map
    from jaxmorph.models import stomach3d

    skip = set(filter(None, args.skip.split(",")))
    path = HERE / "results" / "field.json"
    out = dict(environment=environment(), resolution=args.resolution, target_resolution=args.target_resolution)
    model = stomach3d(resolution=args.resolution)
    fine = stomach3d(resolution=args.target_resolution)

    def target_of(theta_fn, n=4000, seed=0):
        th = theta_fn(fine)
        u, st = fine.solve(th)
        assert bool(st.converged)
        f, ft = fine.surface_facets
        S = np.asarray(surface_map(f, ft, 4).simplices(np.asarray(fine.deformed(th, u))))
        return shape_data(sample_surface(S, n, seed))

    if args.skip and path.exists():  # a partial rerun keeps the other parts' results
        import json

        out.update({k: v for k, v in json.loads(path.read_text()).items() if k in skip})
    if "gradient" not in skip:
        data = target_of(lambda m: {"left:lz": 1.15})
        rows = []
        for kind, n in (("bands", 1), ("bands", 8), ("bands", 64), ("cells", None)):
            f = growth_field(model, "left:lz", kind, n or 8)
            res, _ = _as_residual(model, data, {})
            w = WarmResidual(model, FieldVector(None, [f]), res)
            z = np.full(f.n, np.log(1.1))
            t = time.perf_counter()
            r, u = w.evaluate(jnp.asarray(z))
            w.accept(jnp.asarray(z), u)
            first = time.perf_counter() - t
            times, solves = [], []
            for k in range(6):
                # as in a fit: a warm solve at a new point, then the gradient there (the solve's
                # factorisation is the adjoint's)
                zz = z + 1e-3 * (k + 1)
                t = time.perf_counter()
                r, uu = w.evaluate(jnp.asarray(zz))
                solves.append(time.perf_counter() - t)
                w.accept(jnp.asarray(zz), uu)
                t = time.perf_counter()
                v, g = w.value_and_grad(jnp.asarray(zz), uu)
                g.block_until_ready()
                times.append(time.perf_counter() - t)
            rows.append(dict(field=f"{kind} {f.n}", P=f.n, gradient_s_median=float(np.median(times[1:])),
                             warm_solve_s_median=float(np.median(solves[1:])), first_evaluation_s=first,
                             ratio=float(np.median(times[1:]) / np.median(solves[1:])), load=os.getloadavg()[0]))
            print(rows[-1], flush=True)
        out["gradient"] = rows
        atomic_write_json(path, out)

    def profile(s):
        return 1.1 + 0.125 * np.cos(np.pi * s)

    if "smooth" not in skip:
        def smooth_theta(m):
            f = growth_field(m, "left:lz", "bands", 1)  # for the axis and the group's extent
            from jaxmorph.elements import element_geometry

            xq = element_geometry(m.setup.mesh).xq[f.cells]
            s = (xq @ f.axis - f.s_edges[0]) / (f.s_edges[-1] - f.s_edges[0])
            return {"left:lz": jnp.asarray(profile(s))}

        data = target_of(smooth_theta, seed=1)
        out["smooth"] = []
        for kind, n in (("bands", 8), ("cells", None)) if args.cells else (("bands", 8),):
            f = growth_field(model, "left:lz", kind, n or 8)
            t = time.perf_counter()
            rep = fit_field(model, data, [f], start={"left:lz": 1.1}, progress=print)
            wall = time.perf_counter() - t
            r = rep["fields"]["left:lz"]
            if kind == "bands":
                e = np.asarray(f.s_edges)
                ss = np.linspace(0, 1, 2001)
                means = [float(np.mean(profile(ss[(ss >= (e[i] - e[0]) / (e[-1] - e[0])) &
                                                 (ss <= (e[i + 1] - e[0]) / (e[-1] - e[0]))]))) for i in range(f.n)]
                err = np.asarray(r["values"]) - means
                sd = np.asarray(r["std"])
            else:
                a = growth_field(model, "left:lz", "bands", 1)  # the axis and the group's extent
                s_c = (f.centroids @ a.axis - a.s_edges[0]) / (a.s_edges[-1] - a.s_edges[0])
                err = np.asarray(r["values"]) - profile(s_c)
                sd = np.asarray(r["std"])
            row = dict(field=f"{kind} {f.n}", P=f.n, rms_error=float(np.sqrt(np.mean(err ** 2))),
                       max_error=float(np.max(np.abs(err))), within_3_std=int(np.sum(np.abs(err) <= 3 * sd)),
                       converged=rep["converged"], solves=rep["total_solver_calls"], seconds=wall,
                       alpha=rep["alpha"], sigma_estimated=rep["sigma_estimated"],
                       informed=rep["data_informed_directions"], load=os.getloadavg()[0])
            out["smooth"].append(row)
            print(row, flush=True)
            atomic_write_json(path, out)

    if "bands" not in skip:
        true = np.array([1.02, 1.10, 1.22, 1.15, 1.05, 1.18, 1.25, 1.08])

        def band_theta(m):
            f = growth_field(m, "left:lz", "bands", 8)
            return {"left:lz": f.values(jnp.asarray(true))}

        data = target_of(band_theta, seed=2)
        f = growth_field(model, "left:lz", "bands", 8)
        t = time.perf_counter()
        rep = fit_field(model, data, [f], start={"left:lz": 1.1}, progress=print)
        wall = time.perf_counter() - t
        v, sd = np.asarray(rep["fields"]["left:lz"]["values"]), np.asarray(rep["fields"]["left:lz"]["std"])
        err = v - true
        out["bands"] = dict(true=true.tolist(), fitted=v.tolist(), std=sd.tolist(), error=err.tolist(),
                            z_scores=(err / sd).tolist(), rms_error=float(np.sqrt(np.mean(err ** 2))),
                            outside_3_std=int(np.sum(np.abs(err) > 3 * sd)), converged=rep["converged"],
                            solves=rep["total_solver_calls"], seconds=wall, alpha=rep["alpha"],
                            sigma_estimated=rep["sigma_estimated"], load=os.getloadavg()[0])
        print(out["bands"], flush=True)
        atomic_write_json(path, out)


if __name__ == "__main__":
    main()
