"""``jaxmorph fit | sensitivity | sweep`` (registered into the main ``jaxmorph`` command)."""

from __future__ import annotations

import time
from pathlib import Path

from jaxmorph.cli_args import finite, integer, positive, start_run


def _check_model_args(args) -> None:
    """The model's own arguments, checked before anything is built (ParameterError)."""
    if args.model == "stomach3d":
        from jaxmorph.scenarios.stomach import Stomach3DParams

        Stomach3DParams(resolution=args.resolution).mesh_resolution()


def _check_out(args) -> Path:
    from jaxmorph.io import prepare_output_dir

    return prepare_output_dir(args.out, "--out")


def _model(args, names):
    from jaxmorph.inverse.models import make_model

    kw = {}
    if args.model == "stomach3d":
        from jaxmorph.scenarios.stomach import Stomach3DParams

        kw["params"] = Stomach3DParams(resolution=args.resolution)
    return make_model(args.model, names=names, **kw)


def cmd_fit(args) -> int:
    """Fit, write ``fit.json`` and print every parameter with its uncertainty, the weak and
    undetermined directions and a per-target table. Returns 0 for a converged fit, 1 otherwise
    (the last printed line says which, and why it stopped). Arguments and the target file are
    validated before the model is built."""
    import math

    import numpy as np

    from jaxmorph.inverse.fit import fit, metric_residual, shape_residual
    from jaxmorph.inverse.params import COMPONENTS, parse_param_spec
    from jaxmorph.inverse.targets import load_target, shape_summary, target_table
    from jaxmorph.errors import ParameterError
    from jaxmorph.io import atomic_write_json, environment

    lr = float(getattr(args, "lr", 0.02))
    if not args.max_steps >= 1:
        raise ParameterError(f"fit: --max-steps must be ≥ 1, got {args.max_steps}")
    if not args.starts >= 1:
        raise ParameterError(f"fit: --starts must be ≥ 1, got {args.starts}")
    if not (math.isfinite(lr) and lr > 0):
        raise ParameterError(f"fit: --lr must be a finite number > 0, got {lr}")
    params = parse_param_spec(args.params, volume_conserving=args.volume_conserving,
                              bounds=tuple(args.bounds) if args.bounds else None)
    if len(params.free) != 1:
        raise ParameterError("fit: give the free stretch ratios of one group, e.g. left:lR,lh,lz")
    group = next(iter(params.free))
    _check_model_args(args)
    # the target is read and checked before the (slow) model is built
    kind, target, note = load_target(Path(args.target), dim={"stomach3d": 3, "bilayer2d": 2}.get(args.model))
    out = _check_out(args)
    start_run(args)
    print(f"[fit] target: {note}")
    model = _model(args, ("lR", "lh", "lz"))
    if kind == "metrics":
        residual = metric_residual(model, target)
    else:
        print(f"[fit] model surface: {len(model.surface_nodes)} nodes")
        if "whole boundary" in note:
            print(f"[fit] WARNING: the target is every boundary node of {Path(args.target).name}, the model "
                  f"is compared by its surface nodes only: boundary parts the model's surface lacks (an inner "
                  f"wall, cut or symmetry planes) bias the fit; give the outer surface as a point cloud or a "
                  f"mesh file with an 'outer' facet set")
        residual = shape_residual(model, target)
    starts = [{group: (1.0, 1.0, 1.0)}]
    rng = np.random.default_rng(0)
    for _ in range(args.starts - 1):
        starts.append({group: tuple(float(v) for v in np.exp(rng.uniform(-0.15, 0.15, 3)))})
    t0 = time.perf_counter()
    rep = fit(model, params, residual, initial=starts, method=args.method, max_steps=args.max_steps, lr=lr,
              group=group)
    rep["wall_seconds"] = time.perf_counter() - t0
    rep.update(target=str(args.target), target_kind=kind, target_note=note, model=args.model,
               environment=environment())
    atomic_write_json(out / "fit.json", rep)

    b, idf = rep["best"], rep["identifiability"]
    steps = len(b["loss_history"]) - 1
    print(f"[fit] best of {len(rep['runs'])} start(s): loss {b['loss']:.3e} after {steps} step(s) (stop: {b['stop']}); "
          f"solver calls {rep['total_solver_calls']}, {rep['wall_seconds']:.1f} s")
    coord = "z" if params.bounds else "log λ"
    std, det = idf["std_log_lambda"], idf["determined"]
    lam = b["stretches"][group]
    comps = params.free[group]
    w = max(len(f"{group}:{c}") for c in comps)
    print(f"[fit] {'parameter':<{w + 2}} {'fitted λ':>12}  std({coord})")
    for c in comps:
        name = f"{group}:{c}"
        value = lam[COMPONENTS.index(c)]
        if name not in params.names:  # the component eliminated by λR λh λz = 1
            s = "(from λR λh λz = 1)"
        else:
            i = params.names.index(name)
            if std[i] is None or not det[i]:
                s = "undetermined"
            else:
                s = f"{std[i]:.3g}" + ("  (weak)" if std[i] > idf["weak_std"] else "")
        print(f"[fit]   {name:<{w}} {value:12.6g}  {s}")
    if params.bounds:
        print("[fit] (with --bounds the uncertainties are in the unbounded coordinate z, "
              "log λ = a + (b − a) sigmoid(z), not in log λ)")

    def along(d):
        return " ".join(f"{v:+.3f} {k}" for k, v in d.items())

    weak, und = idf["weak_directions"], idf["undetermined_directions"]
    if not weak and not und:
        print(f"[fit] weak or undetermined directions: none (every direction has std ≤ {idf['weak_std']:g} "
              f"in {coord})")
    for d in weak:
        print(f"[fit] weak direction: std {d['std_log_lambda']:.3g} in {coord} (singular value "
              f"{d['singular_value']:.3g}) along {along(d['direction'])}")
    for d in und:
        print(f"[fit] undetermined direction: std ∞ (the data do not constrain it) along {along(d)}")
    if idf.get("note"):
        print(f"[fit] identifiability: {idf['note']}")
    if kind == "metrics":
        for line in target_table(target, rep["metrics"], rep["residuals"]):
            print(f"[fit]   {line}")
        other = {k: v for k, v in rep["metrics"].items() if k not in {t.metric for t in target}}
        if other:
            print("[fit] other metrics at the fit: " + ", ".join(f"{k} {v:.6g}" for k, v in other.items()))
    else:
        for line in shape_summary(len(model.surface_nodes), len(target), rep["residuals"]):
            print(f"[fit] {line}")
        n_pts = min(len(model.surface_nodes), len(target))
        print(f"[fit] (shape residuals are closest-point distances / √(number of points), without a measurement "
              f"sigma: the stds above assume an error of 1 in each such residual; for a per-point distance error "
              f"e (length units) multiply them by about e/√n, n ≈ {n_pts})")
    print(f"[fit] written {out / 'fit.json'}")
    why = {"tol": "the loss reached tol", "ftol": "the loss stopped decreasing (the misfit floor: relative "
                                                  "decrease < ftol on two steps in a row)",
           "xtol": "the step became shorter than xtol", "gtol": "the gradient vanished"}
    if rep["converged"] and np.isfinite(b["loss"]):
        print(f"[fit] converged: {why.get(b['stop'], b['stop'])} (stop: {b['stop']}) after {steps} step(s)")
        return 0
    hint = {"max_steps": f"it used all --max-steps {args.max_steps} without meeting a convergence test; "
                         f"raise --max-steps" + (" or --lr" if args.method == "adam" else ""),
            "no decrease": "no damped step lowered the loss any further",
            "line search failed": "the line search found no decrease"}.get(b["stop"], b["stop"])
    print(f"[fit] NOT CONVERGED: stopped on {b['stop']!r} after {steps} step(s): {hint}; the values above "
          f"are the best iterate, not a converged fit")
    return 1


def cmd_sensitivity(args) -> int:
    import numpy as np

    from jaxmorph.inverse.sensitivity import sensitivity_matrix
    from jaxmorph.errors import ParameterError
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.scenarios.stomach import resolve_scenario

    sc = resolve_scenario(args.scenario)
    if not 0 <= args.fd_column < 3:
        raise ParameterError(f"sensitivity: --fd-column must be 0, 1 or 2 (the column of λR, λh, λz), "
                             f"got {args.fd_column}")
    _check_model_args(args)
    out = _check_out(args)
    start_run(args)
    model = _model(args, ("lR", "lh", "lz"))
    print(f"[sensitivity] {sc.name} λ = {sc.lambdas} on {model.mesh.n_points * model.mesh.dim} DOFs")
    t0 = time.perf_counter()
    s = sensitivity_matrix(model, np.asarray(sc.lambdas), fd_check=args.fd_column)
    s.update(scenario=sc.name, wall_seconds=time.perf_counter() - t0, environment=environment())
    atomic_write_json(out / "sensitivity.json", s)
    head = "metric".ljust(22) + "".join(f"{p:>12}" for p in s["params"])
    print(head)
    for name, row in zip(s["metrics"], s["normalised"]):
        print(name.ljust(22) + "".join(f"{v:12.4f}" for v in row))
    fd = s["fd_check"]
    print(f"[sensitivity] finite-difference check of column {fd['param']}: max rel error {fd['max_rel_error']:.2e}")
    try:
        from jaxmorph.plot.figures import sensitivity_heatmap

        sensitivity_heatmap(s, out / "sensitivity.png")
        print(f"[sensitivity] figure {out / 'sensitivity.png'}")
    except Exception as exc:  # matplotlib is an optional extra
        print(f"[sensitivity] no figure ({exc})")
    return 0


def cmd_sweep(args) -> int:
    import os

    from jaxmorph.inverse.models import canonical_names
    from jaxmorph.inverse.sweep import ModelSpec, parse_grid, read_results, run_sweep
    from jaxmorph.errors import ParameterError

    names, pts = parse_grid(args.grid)
    canonical_names(names)  # unknown stretch names fail here, before any worker starts
    if args.workers is not None and args.workers < 0:
        raise ParameterError(f"--workers must be ≥ 0, got {args.workers}")
    if args.threads < 1 or (args.chunk is not None and args.chunk < 1):
        raise ParameterError("--threads and --chunk must be ≥ 1")
    workers = (os.cpu_count() or 1) // args.threads if args.workers is None else args.workers
    _check_model_args(args)
    out = _check_out(args)
    if (out / "sweep.jsonl").is_dir():
        raise ParameterError(f"--out {out}: {out / 'sweep.jsonl'} is a folder, not a sweep file")
    if (out / "sweep.jsonl").exists() and not args.resume:
        raise ParameterError(f"--out {out}: {out / 'sweep.jsonl'} exists; pass --resume to continue that sweep, "
                             f"or choose another --out")
    start_run(args)
    kw = {}
    if args.model == "stomach3d":
        from jaxmorph.scenarios.stomach import Stomach3DParams

        kw["params"] = Stomach3DParams(resolution=args.resolution)
    spec = ModelSpec.of(args.model, names, **kw)
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else (
        f"{workers} local Dask workers × {args.threads} thread(s)" if workers else "this process")
    print(f"[sweep] {len(pts)} points over {names} on model {args.model}, path-followed, on {where}")
    recs = run_sweep(spec, names, pts, out / "sweep.jsonl", resume=args.resume, workers=workers, threads=args.threads,
                     scheduler=args.scheduler, chunk_size=args.chunk)
    allr = read_results(out / "sweep.jsonl")
    n_fail = sum(not r["ok"] for r in allr)
    print(f"[sweep] this run: {len(recs)} points; file: {len(allr)} points, {n_fail} failed -> {out / 'sweep.jsonl'}")
    return 0


def register(sub) -> None:
    def common(p):
        p.add_argument("--model", default="stomach3d", choices=["stomach3d", "bilayer2d"])
        p.add_argument("--resolution", default="coarse", help="stomach3d mesh: coarse|medium|fine")
        p.add_argument("--out", required=True)

    f = sub.add_parser("fit", help="fit stretch ratios to width ratios, metrics or a target shape")
    f.add_argument("--target", required=True, help="width CSV, metric CSV (metric,value,sigma) or a point cloud/mesh")
    f.add_argument("--params", default="left:lR,lh,lz", help="free stretch ratios, e.g. left:λR,λh,λz")
    f.add_argument("--method", default="gauss-newton", choices=["gauss-newton", "lbfgs", "adam"])
    f.add_argument("--starts", type=integer(), default=1, help="multi-start: number of initial guesses (≥ 1)")
    f.add_argument("--max-steps", type=integer(), default=40, help="optimiser steps per start (≥ 1)")
    f.add_argument("--lr", type=finite, default=0.02, help="Adam's learning rate (> 0; --method adam)")
    f.add_argument("--volume-conserving", action="store_true", help="constrain λR λh λz = 1")
    f.add_argument("--bounds", type=positive, nargs=2, metavar=("LO", "HI"),
                   help="bounds 0 < LO < HI on every fitted λ")
    common(f)
    f.set_defaults(func=cmd_fit)
    s = sub.add_parser("sensitivity", help="normalised sensitivities d log metric / d log λ")
    s.add_argument("--scenario", default="fig4.22")
    s.add_argument("--fd-column", type=integer(), default=2,
                   help="column (0 λR, 1 λh, 2 λz) checked by finite differences (default 2)")
    common(s)
    s.set_defaults(func=cmd_sensitivity)
    w = sub.add_parser("sweep", help="path-following, resumable parameter sweep on Dask")
    w.add_argument("--grid", required=True, help="e.g. 'lz=0.8:1.3:11,lr=0.8:1.2:5'")
    w.add_argument("--workers", type=integer(), default=None,
                   help="local Dask worker processes (default: one per core / --threads; 0: in this process)")
    w.add_argument("--threads", type=integer(), default=1, help="threads per worker (MKL and XLA), default 1")
    w.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (e.g. tcp://host:8786)")
    w.add_argument("--chunk", type=integer(), default=None,
                   help="points per task, path-followed inside (default: about four tasks per worker)")
    w.add_argument("--resume", action="store_true")
    common(w)
    w.set_defaults(func=cmd_sweep)
