"""Recovery and width-ratio fits on the 3D stomach (issue 4's acceptance studies).

1. Recovery: the outer surface of the forward model at λ* = (1/1.2, 1, 1.2) on the LEFT side,
   computed on a FINER mesh (``--target-resolution``), is the target point cloud; the fit starts
   from λ = (1, 1, 1) on the coarse mesh (Gauss–Newton on the point-to-surface distance; the shape
   distances compared in bench_shape.py).
2. Width ratios: target endoderm and mesoderm L/R ratios 0.7 and 0.9, three free stretch ratios
   (two data): the fit must reproduce both to 1e-3 and report the undetermined direction.

    python benchmarks/bench_fit.py   # writes benchmarks/results/fit.json
"""

from __future__ import annotations

import argparse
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
    args = ap.parse_args()
    from jaxmorph.inverse.fit import fit
    from jaxmorph.inverse.targets import Target
    from jaxmorph.models import stomach3d
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.scenarios.stomach import Stomach3DParams

    out = dict(environment=environment())
    lam_true = np.array([1 / 1.2, 1.0, 1.2])
    t0 = time.perf_counter()
    left = ("left:lR", "left:lh", "left:lz")
    fine = stomach3d(params=Stomach3DParams(resolution=args.target_resolution))
    th = dict(zip(left, lam_true))
    u, st = fine.solve(th)
    assert bool(st.converged)
    target = np.asarray(fine.deformed(th, u))[fine.surface_nodes]
    t_target = time.perf_counter() - t0
    print(f"target: {len(target)} surface points from {fine.mesh.n_points * 3} DOFs in {t_target:.1f} s", flush=True)

    coarse = stomach3d(params=Stomach3DParams(resolution=args.resolution))
    ones = dict.fromkeys(left, 1.0)
    rep = fit(coarse, target, list(left), start=ones, method="gauss-newton", max_steps=30)
    lam = np.array([rep["parameters"][n]["value"] for n in left])
    err = np.abs(lam - lam_true) / lam_true
    out["recovery"] = dict(lambda_true=lam_true.tolist(), lambda_fit=lam.tolist(), rel_error=err.tolist(),
                           max_rel_error=float(err.max()), within_2_percent=bool(err.max() <= 0.02),
                           target_dofs=int(fine.mesh.n_points * 3), fit_dofs=int(coarse.mesh.n_points * 3),
                           target_points=int(len(target)), loss=rep["best"]["loss"],
                           steps=len(rep["best"]["loss_history"]) - 1, stop=rep["best"]["stop"],
                           loss_history=rep["best"]["loss_history"], solver_calls=rep["total_solver_calls"],
                           seconds=rep["total_seconds"],
                           singular_values=rep["identifiability"]["singular_values"])
    print(out["recovery"], flush=True)
    atomic_write_json(HERE / "results" / "fit.json", out)

    targets = [Target("endoderm_ratio", 0.7), Target("mesoderm_ratio", 0.9)]
    rep = fit(coarse, targets, list(left), start=ones, method="gauss-newton", max_steps=30)
    m = rep["metrics"]
    out["width_ratios"] = dict(targets={t.metric: t.value for t in targets},
                               fitted={k: m[k] for k in ("endoderm_ratio", "mesoderm_ratio", "bending_angle")},
                               max_abs_error=float(max(abs(m[t.metric] - t.value) for t in targets)),
                               lambda_fit=[rep["parameters"][n]["value"] for n in left], stop=rep["best"]["stop"],
                               steps=len(rep["best"]["loss_history"]) - 1, solver_calls=rep["total_solver_calls"],
                               seconds=rep["total_seconds"], identifiability=rep["identifiability"])
    print(out["width_ratios"], flush=True)
    atomic_write_json(HERE / "results" / "fit.json", out)


if __name__ == "__main__":
    main()
