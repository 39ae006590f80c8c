"""Shape-target fits on the coarse 3D stomach (issue 24): a target made on a FINER mesh at a λ* of
no scenario, fitted from λ = (1, 1, 1) by each shape distance, at three target densities, in
another pose (``align="rigid"``), and as a whole organ (mirrored across the symmetry plane).

    python benchmarks/bench_shape.py                      # writes benchmarks/results/shape.json
    python benchmarks/bench_shape.py --target-resolution medium   # quicker target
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

LAMBDA = {"left:lR": 0.93, "left:lh": 1.04, "left:lz": 1.13}  # no thesis scenario, no example of the project


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--target-resolution", default="fine")
    ap.add_argument("--only", default=None, help="comma-separated case names")
    args = ap.parse_args()
    import jaxmorph

    jaxmorph.configure(cache=True)
    from scipy.spatial.transform import Rotation

    from jaxmorph.inverse.fit import fit
    from jaxmorph.inverse.shape import sample_surface, shape_data
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.mesh.surface import surface_map
    from jaxmorph.models import stomach3d

    names = list(LAMBDA)
    out = dict(environment=environment(), lambda_true=LAMBDA, resolution=args.resolution,
               target_resolution=args.target_resolution, rows=[])
    path = HERE / "results" / "shape.json"
    if args.only and path.exists():  # rerun some cases: keep the others' rows
        import json

        old = json.loads(path.read_text())
        if old.get("target_resolution") == args.target_resolution and old.get("resolution") == args.resolution:
            out["rows"] = old.get("rows", [])
    t0 = time.perf_counter()
    fine = stomach3d(resolution=args.target_resolution)
    u, st = fine.solve(LAMBDA)
    assert bool(st.converged)
    f, ft = fine.surface_facets
    x = np.asarray(fine.deformed(LAMBDA, u))
    curved = np.asarray(surface_map(f, ft, 4).simplices(x))  # the target surface, on its quadratic facets
    flat = np.asarray(surface_map(f, ft, 2).simplices(x))  # its mesh: each tri6 facet cut at its midpoints
    nodes = x[np.unique(f)]
    out["target"] = dict(dofs=int(fine.setup.mesh.n_points * 3), surface_nodes=int(len(nodes)),
                         seconds=time.perf_counter() - t0)
    print(f"target: {out['target']}", flush=True)

    rng_rot = Rotation.from_rotvec(np.radians(4.0) * np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8]))
    shift = np.array([3.0, -2.0, 2.5])

    def moved(P):
        c = P.mean(axis=0)
        return (P - c) @ rng_rot.as_matrix().T + c + shift

    P4000 = sample_surface(curved, 4000, 2)
    whole = np.vstack([P4000, P4000 * [1, -1, 1]])
    cases = [
        ("surface, 1000 points", shape_data(sample_surface(curved, 1000, 1)), {}),
        ("surface, 4000 points", shape_data(P4000), {}),
        ("surface, 16000 points", shape_data(sample_surface(curved, 16000, 3)), {}),
        ("surface, the finer mesh (area-weighted)", shape_data(nodes, flat), {}),
        ("chamfer, the finer mesh's nodes", shape_data(nodes), dict(distance="chamfer")),
        ("varifold, the finer mesh", shape_data(nodes, flat), dict(distance="varifold")),
        ("surface, 4000 points rotated 4° + shifted, --align rigid", shape_data(moved(P4000)), dict(align="rigid")),
        ("surface, whole organ (8000 points, mirrored), rotated + shifted, --align rigid", shape_data(moved(whole)),
         dict(align="rigid")),
    ]
    only = set(args.only.split(",")) if args.only else None
    model = stomach3d(resolution=args.resolution)
    for name, data, opts in cases:
        if only and not any(o in name for o in only):
            continue
        load0 = os.getloadavg()[0]
        t1 = time.perf_counter()
        rep = fit(model, data, names, start=dict.fromkeys(names, 1.0), shape=opts, max_steps=40, progress=None)
        wall = time.perf_counter() - t1
        lam = {n: rep["parameters"][n]["value"] for n in names}
        err = {n: lam[n] / LAMBDA[n] - 1 for n in names}
        row = dict(case=name, points=int(len(data.points)), options=opts, lambda_fit=lam, rel_error=err,
                   max_abs_rel_error=float(max(abs(v) for v in err.values())), converged=rep["converged"],
                   stop=rep["best"]["stop"], solver_calls=rep["total_solver_calls"], seconds=wall,
                   target_to_model_rms=rep["shape"]["target_to_model"]["rms"],
                   model_to_target_rms=rep["shape"]["model_to_target"]["rms"],
                   mirrored=bool(rep["shape"]["model_surface"]["mirrored_across"]),
                   std={n: rep["parameters"][n]["std"] for n in names}, load_average=[load0, os.getloadavg()[0]])
        if "transform" in rep["shape"]:
            tr = rep["shape"]["transform"]
            row["transform"] = dict(rotation_degrees=tr["rotation_degrees"], translation=tr["translation"])
        out["rows"] = [r for r in out["rows"] if r["case"] != name] + [row]
        print({k: row[k] for k in ("case", "max_abs_rel_error", "converged", "stop", "solver_calls", "seconds")},
              flush=True)
        atomic_write_json(path, out)
    dens = [r for r in out["rows"] if r["case"].startswith("surface, ") and "points" in r["case"]
            and "align" not in r["case"]]
    if len(dens) == 3:
        out["density_spread"] = {n: float(np.ptp([r["lambda_fit"][n] / LAMBDA[n] for r in dens])) for n in names}
    atomic_write_json(path, out)


if __name__ == "__main__":
    main()
