"""``jaxmorph fit | sensitivity | sweep`` (registered into the main ``jaxmorph`` command)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from jaxmorph.cli_args import integer, number_in, start_run


def _check_model_args(args) -> None:
    """The model's own arguments, checked before anything is built (ParameterError)."""
    from jaxmorph.errors import ParameterError

    name = str(args.model)
    if args.scenario is not None:
        from jaxmorph.scenarios.stomach import resolve_scenario

        resolve_scenario(args.scenario)
    if name.endswith(".toml"):
        if args.resolution is not None or args.scenario is not None:
            raise ParameterError("--resolution and --scenario belong to the built-in models, not to a model file")
        return
    from jaxmorph.models import NAMES

    if name not in NAMES:
        raise ParameterError(f"unknown --model {name!r}; known: {', '.join(NAMES)}, or a model file (.toml)")
    if args.scenario is not None and name != "stomach3d":
        raise ParameterError("--scenario belongs to --model stomach3d")
    if name == "stomach3d":
        from jaxmorph.scenarios.stomach import Stomach3DParams, resolve_scenario

        Stomach3DParams(resolution=args.resolution or "coarse").mesh_resolution()
        resolve_scenario(args.scenario or "fig4.22")
    elif name == "bilayer2d" and args.resolution is not None:
        raise ParameterError("--resolution does not apply to --model bilayer2d")


def _check_out(args) -> Path:
    from jaxmorph.io import prepare_output_dir

    return prepare_output_dir(args.out, "--out")


def _model_options(args) -> dict:
    name = str(args.model)
    if name.endswith(".toml") or name == "bilayer2d":
        return {}
    return {"resolution": args.resolution} | ({"scenario": args.scenario} if name == "stomach3d" else {})


def _assignments(texts, what: str) -> dict:
    """NAME=VALUE pairs of the option ``what`` (--set, --start, --at); an error names the option."""
    from jaxmorph.errors import ParameterError
    from jaxmorph.model import parse_assignments

    try:
        return parse_assignments(texts) if texts else {}
    except ParameterError as exc:
        raise ParameterError(f"{what}: {exc}") from None


def _model(args):
    """The model of ``--model`` with the defaults of ``--set`` (names and values checked)."""
    from jaxmorph.models import build

    model = build(args.model, **_model_options(args))
    values = _assignments(args.set, "--set")
    return model.replace(values) if values else model


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def cmd_fit(args) -> int:  # noqa: C901
    """Fit, write ``fit.json`` and print every parameter with its uncertainty, the weak and
    undetermined directions and a per-target table. Returns 0 for a converged fit, 1 otherwise
    (the last printed line says which, and why it stopped). Arguments and the target file are
    validated before the model is built."""
    import math

    import numpy as np

    from jaxmorph.inverse.fit import default_params, fit
    from jaxmorph.inverse.params import parameter_vector
    from jaxmorph.model import check_known, parse_names
    from jaxmorph.inverse.targets import load_target, target_table
    from jaxmorph.errors import ParameterError
    from jaxmorph.io import atomic_write_json, environment

    lr = float(getattr(args, "lr", 0.02))
    if not args.max_steps >= 1:
        raise ParameterError(f"fit: --max-steps must be ≥ 1, got {args.max_steps}")
    if not args.starts >= 1:
        raise ParameterError(f"fit: --starts must be ≥ 1, got {args.starts}")
    if not (math.isfinite(lr) and lr > 0):
        raise ParameterError(f"fit: --lr must be a finite number > 0, got {lr}")
    _check_model_args(args)
    # the target is read and checked before the (slow) model is built
    dim = {"stomach3d": 3, "bilayer2d": 2, "stomach2d": 2}.get(str(args.model))
    kind, target, note = load_target(Path(args.target), dim=dim, voxel_size=args.voxel_size)
    if not getattr(args, "field", None) and (args.bands != "8" or args.smooth is not None):
        raise ParameterError("fit: --bands and --smooth belong to a growth-field fit (--field NAME)")
    out = _check_out(args)
    if getattr(args, "field", None):
        if args.align != "none" or args.volume_conserving or args.bounds or args.method != "gauss-newton" \
                or args.starts != 1:
            raise ParameterError("fit --field: --align, --volume-conserving, --bounds, --method and --starts do "
                                 "not apply to a growth-field fit (L-BFGS-B with a smoothness prior)")
        model = _model(args)
        from jaxmorph.inverse.field_cli import fit_field_command

        return fit_field_command(args, model, kind, target, note, out, _assignments(args.start, "--start"))
    model = _model(args)
    names = check_known(model, parse_names(args.params)) if args.params else default_params(model)
    start = {model.canonical(k): v for k, v in _assignments(args.start, "--start").items()}
    model.complete(start)
    not_fitted = sorted(set(start) - set(names))
    if not_fitted:
        raise ParameterError(f"fit: --start names {', '.join(not_fitted)}, which --params does not fit; "
                             f"use --set for fixed values")
    pv = parameter_vector(model, names, args.volume_conserving, tuple(args.bounds) if args.bounds else None,
                          values=start)
    base = {n: model.value(n, start) for n in pv.free}
    pv.z_from(base)  # a start outside the bounds is refused here
    shape_opts = dict(distance=args.distance, align=args.align, sigma=args.sigma, mirror=args.mirror,
                      subdivision=args.subdivision)
    if kind == "shape":
        from jaxmorph.inverse.shape import shape_residual

        residual = shape_residual(model, target, **shape_opts)  # checks the model, σ and distance
        n_coords = pv.size + residual.n_extra
        if args.distance != "varifold" and len(target.points) < n_coords:
            raise ParameterError(f"fit: the shape target has {len(target.points)} points, fewer than the {n_coords} "
                                 f"coordinates fitted ({', '.join(pv.labels + residual.extra_labels)})")
    else:
        for opt, v in (("--align", args.align != "none"), ("--sigma", args.sigma is not None),
                       ("--distance", args.distance != "surface"), ("--voxel-size", args.voxel_size is not None)):
            if v:
                raise ParameterError(f"fit: {opt} applies to shape targets; {args.target} holds metric targets")
        residual = target
    start_run(args)
    print(f"[fit] target: {note}")
    print(f"[fit] model {args.model}: fitting {', '.join(names)}" + (f" from {start}" if start else ""))
    if kind == "shape":
        mirrored = (f", mirrored across {len(residual.planes)} symmetry plane(s) for the distance"
                    if residual.planes else "")
        print(f"[fit] model surface: {residual.n_nodes} nodes, {residual.surface.n_simplices} flat "
              f"{'triangles' if residual.dim == 3 else 'segments'} (quadratic facets cut {residual.surface.k}× per "
              f"edge){mirrored}; distance {args.distance}, pose {args.align}, σ "
              + (f"{args.sigma:g}" if args.sigma is not None else "estimated from the residuals"))
        if "whole boundary" in note:
            print(f"[fit] WARNING: the target is the whole boundary of {Path(args.target).name}: boundary parts the "
                  f"model's outer surface lacks (an inner wall, cut or symmetry planes) bias the fit; give the outer "
                  f"surface as a surface mesh, a point cloud or a mesh file with an 'outer' facet set")
    starts = [dict(start)]
    rng = np.random.default_rng(0)
    for _ in range(args.starts - 1):
        z = np.asarray(pv.z_from(base)) + rng.uniform(-0.15, 0.15, pv.size)
        starts.append({n: np.asarray(v).tolist() for n, v in pv.theta(z).items() if n in pv.free})
    t0 = time.perf_counter()
    rep = fit(model, residual, names, start=start, initial=starts, method=args.method, max_steps=args.max_steps,
              lr=lr, volume_conserving=args.volume_conserving, bounds=tuple(args.bounds) if args.bounds else None)
    rep.pop("equilibrium", None)
    fields = rep.pop("shape_fields", None)
    rep["wall_seconds"] = time.perf_counter() - t0
    rep.update(target=str(args.target), target_kind=kind, target_note=note, model=str(args.model),
               model_values={k: np.asarray(v).tolist() for k, v in model.parameters.items()},
               environment=environment())
    atomic_write_json(out / "fit.json", rep)
    if fields is not None:
        from jaxmorph.inverse.shape_report import write_shape_outputs

        write_shape_outputs(out, fields, rep, units=getattr(model.setup, "mesh", None) and model.setup.mesh.units)

    b, idf = rep["best"], rep["identifiability"]
    steps = len(b["loss_history"]) - 1
    print(f"[fit] best of {len(rep['runs'])} start(s): loss {b['loss']:.3e} after {steps} step(s) (stop: {b['stop']}); "
          f"solver calls {rep['total_solver_calls']}, {rep['wall_seconds']:.1f} s")
    w = max(len(n) for n in rep["parameters"])
    print(f"[fit] {'parameter':<{w + 2}} {'fitted':>12}  std")
    for n, d in rep["parameters"].items():
        if d["eliminated"]:
            sd = "(from λR λh λz = 1)"
        elif isinstance(d["std"], list):
            sd = "per entry in fit.json"
        elif d["std"] is None:
            sd = "undetermined"
        else:
            sd = f"{d['std']:.3g}"
        print(f"[fit]   {n:<{w}} {_fmt(d['value']):>12}  {sd}")
    coord = "z"
    if args.bounds:
        print("[fit] (with --bounds, directions are in the unbounded coordinate z, log λ = a + (b − a) sigmoid(z))")

    def along(d):
        return " ".join(f"{v:+.3f} {k}" for k, v in d.items())

    weak, und = idf["weak_directions"], idf["undetermined_directions"]
    if not weak and not und:
        print(f"[fit] weak or undetermined directions: none (every direction has std ≤ {idf['weak_std']:g} "
              f"in {coord}: log of positive parameters)")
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
        sh = rep["shape"]
        for what in ("target_to_model", "model_to_target"):
            d = sh[what]
            print(f"[fit] distance {what.replace('_', ' ')}: RMS {d['rms']:.4g}, max {d['max']:.4g} over {d['n']} points")
        if sh.get("transform"):
            tr = sh["transform"]
            print(f"[fit] pose (target -> model frame): rotation {tr['rotation_degrees']:.3g}°, translation "
                  f"{_fmt(tr['translation'])}, scale {tr['scale']:.6g}")
        if sh["sigma"] is None:
            print(f"[fit] σ estimated from the residuals: {sh['sigma_estimated']:.3g} (the stds use it; give "
                  f"--sigma for a known measurement error)")
        print(f"[fit] written {out / 'fitted_surface.vtu'} and {out / 'target.vtu'} (distance point fields)")
    print(f"[fit] written {out / 'fit.json'}")
    why = {"tol": "the loss reached the solver's noise floor (an exact fit) or --tol",
           "stationary": "no step lowers the loss and Gauss-Newton predicts no decrease (a stationary misfit)", "ftol": "the loss stopped decreasing (the misfit floor: relative "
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
    from jaxmorph.inverse.fit import default_params
    from jaxmorph.inverse.sensitivity import sensitivity_matrix
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.model import check_known, parse_names

    _check_model_args(args)
    out = _check_out(args)
    model = _model(args)
    at = {model.canonical(k): v for k, v in _assignments(args.at, "--at").items()}
    model.complete(at)
    names = check_known(model, parse_names(args.params)) if args.params else default_params(model)
    col = args.fd_column
    if col is None:
        col = len(names) - 1
    if not 0 <= col < len(names):
        from jaxmorph.errors import ParameterError

        raise ParameterError(f"sensitivity: --fd-column must be in 0..{len(names) - 1} (the column of one of "
                             f"{', '.join(names)}), got {col}")
    start_run(args)
    print(f"[sensitivity] model {args.model} at {({n: float(model.value(n, at)) for n in names})} "
          f"on {model.n_free} free DOFs")
    t0 = time.perf_counter()
    s = sensitivity_matrix(model, names, at=at, fd_check=col)
    s.update(model=str(args.model), wall_seconds=time.perf_counter() - t0, environment=environment())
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

    from jaxmorph.inverse.sweep import ModelSpec, parse_grid, read_results, run_sweep, store_path, sweep_identity
    from jaxmorph.io.store import RunStore
    from jaxmorph.errors import ParameterError
    from jaxmorph.model import check_known

    raw, pts = parse_grid(args.grid)
    if args.workers is not None and args.workers < 0:
        raise ParameterError(f"--workers must be ≥ 0, got {args.workers}")
    if args.threads < 1 or (args.chunk is not None and args.chunk < 1):
        raise ParameterError("--threads and --chunk must be ≥ 1")
    _check_model_args(args)
    workers = (os.cpu_count() or 1) // args.threads if args.workers is None else args.workers
    out = _check_out(args)
    if (out / "sweep.jsonl").is_dir():
        raise ParameterError(f"--out {out}: {out / 'sweep.jsonl'} is a folder, not a sweep file")
    if ((out / "sweep.jsonl").exists() or store_path(out / "sweep.jsonl").exists()) and not args.resume:
        raise ParameterError(f"--out {out}: {out / 'sweep.jsonl'} exists; pass --resume to continue that sweep, "
                             f"or choose another --out")
    from jaxmorph.solve import pattern as linear

    spec = ModelSpec.of(str(args.model), _assignments(args.set, "--set"), linear._PROCESS_DEFAULT["name"],
                        **_model_options(args))
    from jaxmorph.inverse.sweep import _BUILT

    model = _model(args)  # built once here (in-process sweeps use it), names checked before workers start
    names = check_known(model, raw)
    for j, n in enumerate(names):
        for v in np.unique(pts[:, j]):
            model.complete({n: v})  # each value in its parameter's domain
    # the store is opened (and locked) before the run starts: another run's store, a second
    # writer or a corrupt file is a refused command line (exit 2), not a failed run
    store = RunStore(store_path(out / "sweep.jsonl"), sweep_identity(spec, names, pts), resume=args.resume)
    start_run(args)
    _BUILT[spec] = model
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else (
        f"{workers} local Dask workers × {args.threads} thread(s)" if workers else "this process")
    print(f"[sweep] {len(pts)} points over {names} on model {args.model}, path-followed, on {where}")
    try:
        recs = run_sweep(spec, names, pts, out / "sweep.jsonl", resume=args.resume, workers=workers,
                         threads=args.threads, scheduler=args.scheduler, chunk_size=args.chunk, store=store)
        store.export_csv(out / "sweep.csv", names)
    finally:
        store.close()
        _BUILT.pop(spec, None)  # the model lives as long as this command
    allr = read_results(out / "sweep.jsonl")
    n_fail = sum(not r["ok"] for r in allr)
    print(f"[sweep] this run: {len(recs)} points; store: {len(allr)} points, {n_fail} failed -> "
          f"{out / 'sweep.jsonl'}, {out / 'sweep.csv'} (store {store_path(out / 'sweep.jsonl').name})")
    return 0


def _voxel_size(text: str):
    import argparse
    import math

    parts = [p.strip() for p in str(text).split(",")]
    try:
        v = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: one length or three (z,y,x), each a number") from None
    if len(v) not in (1, 3) or not all(math.isfinite(a) and 0 < a <= 1e9 for a in v):
        raise argparse.ArgumentTypeError(f"{text!r}: one length or three (z,y,x), each finite and > 0")
    return v[0] if len(v) == 1 else tuple(v)


def register(sub) -> None:
    def common(p):
        p.add_argument("--model", default="stomach3d",
                       help="stomach3d (default), stomach2d, bilayer2d, lung, or a model file (.toml)")
        p.add_argument("--resolution", default=None, help="mesh of a built-in model: coarse (default)|medium|fine")
        p.add_argument("--scenario", default=None,
                       help="stomach3d: the thesis figure whose left stretches are the defaults (fig4.22)")
        p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="a parameter's value for the whole run, e.g. --set mesoderm:E=200 (repeatable)")
        p.add_argument("--out", required=True)

    f = sub.add_parser("fit", help="fit any parameters of a model to width ratios, metrics or a target shape")
    f.add_argument("--target", required=True,
                   help="width CSV, metric CSV (metric,value,sigma), or a shape: a point cloud (.csv/.txt/.xyz), a "
                        "surface or volume mesh (a jaxmorph VTU: its deformed outer surface), a 3D mask (.npy/.tif)")
    f.add_argument("--params", default=None,
                   help="names to fit, e.g. left:lR,lh,lz or right:lz,endoderm:E (default the left stretches)")
    f.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="initial values of fitted names, e.g. right:lz=1.0 (default the model's values)")
    f.add_argument("--method", default="gauss-newton", choices=["gauss-newton", "lbfgs", "adam"])
    f.add_argument("--starts", type=integer(1, 1000), default=1, help="multi-start: number of initial guesses (≥ 1)")
    f.add_argument("--max-steps", type=integer(1, 10_000), default=40, help="optimiser steps per start (≥ 1)")
    f.add_argument("--lr", type=number_in(0, 10.0), default=0.02, help="Adam's learning rate (> 0; --method adam)")
    f.add_argument("--volume-conserving", action="store_true", help="constrain λR λh λz = 1 in each fitted group")
    f.add_argument("--bounds", type=number_in(0, 1e6), nargs=2, metavar=("LO", "HI"),
                   help="bounds 0 < LO < HI on every fitted positive parameter")
    f.add_argument("--distance", default="surface", choices=["surface", "varifold", "chamfer"],
                   help="shape targets: surface (default: target points to the model's curved surface), varifold "
                        "(a mesh target; kernel distance, no correspondences), chamfer (closest nodes both ways)")
    f.add_argument("--align", default="none", choices=["none", "rigid", "similarity"],
                   help="shape targets: fit the target's pose (rotation + translation; similarity: + scale) "
                        "jointly with the parameters (default none: the target is in the model's frame)")
    f.add_argument("--sigma", type=number_in(0, 1e9), default=None, metavar="LENGTH",
                   help="shape targets: per-point measurement error, in the target's length unit (default: "
                        "estimated from the residuals at the fit)")
    f.add_argument("--mirror", default="auto", choices=["auto", "on", "off"],
                   help="shape targets: compare with the model surface mirrored across its symmetry planes: auto "
                        "(default: the planes the target crosses, e.g. a whole-organ target of a half model), on, off")
    f.add_argument("--subdivision", type=integer(1, 16), default=None, metavar="K",
                   help="shape targets: cuts per edge of each quadratic surface facet (default 4: 16 flat triangles)")
    f.add_argument("--voxel-size", type=_voxel_size, default=None, metavar="S|Z,Y,X",
                   help="mask targets (.npy / .tif): voxel size in the model's length unit")
    f.add_argument("--field", default=None, metavar="NAMES",
                   help="fit growth components as fields, e.g. left:lz (comma-separated); --params then names "
                        "scalars fitted jointly (default none)")
    f.add_argument("--bands", default="8", metavar="N|cells|nodal",
                   help="--field: N bands along the group's long axis (default 8), one value per cell, or nodal (P1)")
    f.add_argument("--smooth", type=number_in(0, 1e15), default=None, metavar="W",
                   help="--field: the smoothness weight (default: chosen by the evidence, the marginal likelihood)")
    common(f)
    f.set_defaults(func=cmd_fit)
    s = sub.add_parser("sensitivity", help="normalised sensitivities d log metric / d log parameter")
    s.add_argument("--params", default=None, help="names, e.g. left:lz,right:lz (default the left stretches)")
    s.add_argument("--at", action="append", default=[], metavar="NAME=VALUE",
                   help="the point, e.g. right:lz=1.05 (default the model's values)")
    s.add_argument("--fd-column", type=integer(0, 10_000), default=None,
                   help="column checked by finite differences (default the last parameter)")
    common(s)
    s.set_defaults(func=cmd_sensitivity)
    w = sub.add_parser("sweep", help="path-following, resumable parameter sweep on Dask")
    w.add_argument("--grid", required=True, help="e.g. 'left:lz=0.8:1.3:11,right:lz=1:1.2:5' (lz, lr: left side)")
    w.add_argument("--workers", type=integer(0, 1024), default=None,
                   help="local Dask worker processes (default: one per core / --threads; 0: in this process)")
    w.add_argument("--threads", type=integer(1, 256), default=1, help="threads per worker (MKL and XLA), default 1")
    w.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (e.g. tcp://host:8786)")
    w.add_argument("--chunk", type=integer(1, 1_000_000), default=None,
                   help="points per task, path-followed inside (default: about four tasks per worker)")
    w.add_argument("--resume", action="store_true")
    common(w)
    w.set_defaults(func=cmd_sweep)
