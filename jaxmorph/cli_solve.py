"""``jaxmorph solve MODEL``: one equilibrium of any model — a user's TOML model file or a built-in
model — at its defaults and ``--set`` values; writes ``solution.vtu`` (solids: displacement,
stresses, regions) and ``result.json`` (parameters, measures, the solve's counts)."""

from __future__ import annotations

import time

from jaxmorph.cli_args import start_run


def cmd_solve(args) -> int:
    from jaxmorph.errors import ConvergenceError, ParameterError
    from jaxmorph.fields import solution_fields, vtu_cell_data
    from jaxmorph.io import atomic_write_json, environment, prepare_output_dir, write_solution
    from jaxmorph.model import RegionalSolid, parse_assignments
    from jaxmorph.models import build
    from jaxmorph.solve import solve
    from jaxmorph.study import step_reporter

    try:
        values = parse_assignments(args.set) if args.set else {}
    except ParameterError as exc:
        raise ParameterError(f"--set: {exc}") from None
    out = prepare_output_dir(args.out, "--out")
    model = build(args.model, **({"resolution": args.resolution} if args.resolution else {}))
    theta = model.complete(values)
    start_run(args)
    print(f"[solve] model {args.model}: {model.n_free} free DOFs; " +
          ", ".join(f"{k} = {float(v):g}" for k, v in theta.items() if getattr(v, "ndim", 0) == 0))
    problem = model.problem(theta)
    t0 = time.perf_counter()
    try:
        result = solve(problem, opts=model.opts, policy=model.policy, progress=step_reporter("solve", print))
    except ConvergenceError as exc:
        raise ConvergenceError(f"model {args.model}: {exc}", exc.result) from exc
    seconds = time.perf_counter() - t0
    import numpy as np

    measures = {k: float(v) for k, v in model.metrics_at_jit(theta, result.u_free).items()}
    rec = dict(model=str(args.model), parameters={k: np.asarray(v).tolist() for k, v in theta.items()},
               measures=measures, iterations=result.iterations, seconds=seconds, converged=True,
               environment=environment())
    if isinstance(model, RegionalSolid):
        fields = solution_fields(problem, result.u)
        rec["files"] = {"vtu": str(write_solution(out / "solution.vtu", model.mesh, result.u,
                                                  cell_data=vtu_cell_data(fields)))}
    atomic_write_json(out / "result.json", rec)
    for k, v in measures.items():
        print(f"[solve]   {k:<28} {v:.6g}")
    print(f"[solve] {result.iterations} Newton iterations, {seconds:.1f} s; written {out / 'result.json'}")
    return 0


def register(sub) -> None:
    s = sub.add_parser("solve", help="one equilibrium of a model file (model.toml) or a built-in model")
    s.add_argument("model", help="a TOML model file (see jaxmorph/models/user.py) or stomach3d|stomach2d|bilayer2d|lung")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter's value, e.g. --set left:lz=1.2 (repeatable)")
    s.add_argument("--resolution", default=None, help="mesh of a built-in model (coarse, medium, fine)")
    s.add_argument("--out", default="out/solve", help="output folder (default out/solve)")
    s.set_defaults(func=cmd_solve)
