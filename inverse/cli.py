"""``jaxmorph fit | sensitivity | sweep`` (registered into the main ``jaxmorph`` command)."""

from __future__ import annotations

import time
from pathlib import Path


def _model(args, names):
    from inverse.models import make_model

    kw = {}
    if args.model == "stomach3d":
        from jaxmorph.scenarios.stomach3d import Stomach3DParams

        kw["params"] = Stomach3DParams(resolution=args.resolution)
    return make_model(args.model, names=names, **kw)


def _load_target(path: Path):
    """("metrics", [Target]) for a width/metric CSV, else ("shape", points)."""
    from inverse.targets import read_points, read_targets

    if path.suffix.lower() == ".csv":
        head = path.read_text().splitlines()[0].lower()
        if "left_width" in head or head.startswith("metric"):
            return "metrics", read_targets(path)
    return "shape", read_points(path)


def cmd_fit(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from inverse.fit import fit, metric_residual, shape_residual, theta_from_z
    from inverse.params import parse_param_spec
    from jaxmorph.errors import ParameterError
    from jaxmorph.io import atomic_write_json, environment

    params = parse_param_spec(args.params, volume_conserving=args.volume_conserving,
                              bounds=tuple(args.bounds) if args.bounds else None)
    if len(params.free) != 1:
        raise ParameterError("fit: give the free stretch ratios of one group, e.g. left:lR,lh,lz")
    group = next(iter(params.free))
    model = _model(args, ("lR", "lh", "lz"))
    kind, target = _load_target(Path(args.target))
    if kind == "metrics":
        print(f"[fit] targets: {[(t.metric, t.value, t.sigma) for t in target]}")
        residual = metric_residual(model, target)
    else:
        print(f"[fit] shape target: {len(target)} points; model surface: {len(model.surface_nodes)} nodes")
        residual = shape_residual(model, target)
    starts = [{group: (1.0, 1.0, 1.0)}]
    rng = np.random.default_rng(0)
    for _ in range(args.starts - 1):
        starts.append({group: tuple(float(v) for v in np.exp(rng.uniform(-0.15, 0.15, 3)))})
    t0 = time.perf_counter()
    rep = fit(model, params, residual, initial=starts, method=args.method, max_steps=args.max_steps, group=group)
    rep["wall_seconds"] = time.perf_counter() - t0
    z = jnp.asarray(rep["best"]["z"])
    rep["metrics"] = {k: float(v) for k, v in model.metrics(theta_from_z(params, model, z, group)).items()}
    rep.update(target=str(args.target), target_kind=kind, model=args.model, environment=environment())
    out = Path(args.out)
    atomic_write_json(out / "fit.json", rep)
    b = rep["best"]
    print(f"[fit] best: λ = {b['stretches']}  loss {b['loss']:.3e}  solver calls {rep['total_solver_calls']}  "
          f"{rep['wall_seconds']:.1f} s")
    print(f"[fit] metrics at the fit: {rep['metrics']}")
    print(f"[fit] singular values of the residual Jacobian: {rep['identifiability']['singular_values']}")
    und = rep["identifiability"]["undetermined_directions"]
    print(f"[fit] undetermined parameter directions (log λ): {und if und else 'none'}")
    print(f"[fit] written {out / 'fit.json'}")
    return 0 if np.isfinite(b["loss"]) else 1


def cmd_sensitivity(args) -> int:
    import numpy as np

    from inverse.sensitivity import sensitivity_matrix
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.scenarios.stomach3d import resolve_scenario

    sc = resolve_scenario(args.scenario)
    model = _model(args, ("lR", "lh", "lz"))
    print(f"[sensitivity] {sc.name} λ = {sc.lambdas} on {model.mesh.n_points * model.mesh.dim} DOFs")
    t0 = time.perf_counter()
    s = sensitivity_matrix(model, np.asarray(sc.lambdas), fd_check=args.fd_column)
    s.update(scenario=sc.name, wall_seconds=time.perf_counter() - t0, environment=environment())
    out = Path(args.out)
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
    from inverse.sweep import parse_grid, read_results, run_sweep

    names, pts = parse_grid(args.grid)
    model = _model(args, names)
    out = Path(args.out)
    print(f"[sweep] {len(pts)} points over {names} on model {args.model}; batch {args.batch}")
    recs = run_sweep(model.metrics, names, pts, out / "sweep.jsonl", batch_size=args.batch, resume=args.resume)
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
    f.add_argument("--starts", type=int, default=1, help="multi-start: number of initial guesses")
    f.add_argument("--max-steps", type=int, default=40)
    f.add_argument("--volume-conserving", action="store_true", help="constrain λR λh λz = 1")
    f.add_argument("--bounds", type=float, nargs=2, metavar=("LO", "HI"))
    common(f)
    f.set_defaults(func=cmd_fit)
    s = sub.add_parser("sensitivity", help="normalised sensitivities d log metric / d log λ")
    s.add_argument("--scenario", default="fig4.22")
    s.add_argument("--fd-column", type=int, default=2)
    common(s)
    s.set_defaults(func=cmd_sensitivity)
    w = sub.add_parser("sweep", help="batched, resumable parameter sweep")
    w.add_argument("--grid", required=True, help="e.g. 'lz=0.8:1.3:11,lr=0.8:1.2:5'")
    w.add_argument("--batch", type=int, default=4)
    w.add_argument("--resume", action="store_true")
    common(w)
    w.set_defaults(func=cmd_sweep)
