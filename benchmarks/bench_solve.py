"""Full Newton solves of the benchmark problems at several mesh sizes, one subprocess each
(so that peak memory is per case), and the per-iteration overhead at ~500 DOFs.

    python benchmarks/bench_solve.py            # all sizes, writes benchmarks/results/solve.json
    python benchmarks/bench_solve.py --one cube 10 tet4   # a single case, JSON on stdout
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# compilation is part of what is measured: no persistent cache in this process (or its children,
# unless they are given a cache folder of their own)
os.environ.setdefault("JAXMORPH_CACHE_DIR", "off")
sys.path.insert(0, str(HERE))

SIZES = {"cube": [10, 16, 24, 33], "beam": [4, 8, 12, 16]}


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_one(problem: str, n: int, cell_type: str, solver: str, rtol: float, steps: int = 1,
            predictor: bool = False, once: bool = False) -> dict:
    import numpy as np

    from jaxmorph.solve import NewtonOptions, solve
    from problems import PROBLEMS

    make_mesh, make_problem = PROBLEMS[problem]
    if os.environ.get("BENCH_LOG"):  # timings of the phases on stderr (large meshes)
        import logging

        logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(message)s")
    t0 = time.perf_counter()
    mesh = make_mesh(n, cell_type)
    p = make_problem(mesh)
    setup = time.perf_counter() - t0
    print(f"[bench] problem built in {setup:.1f} s, {p.n_free} free DOFs, peak {rss_mib():.0f} MiB",
          file=sys.stderr, flush=True)
    rss_before = rss_mib()
    opts = NewtonOptions(rtol=rtol, linear_solver=solver)
    # The first solve traces and compiles; the second, on the same shapes, is the solve alone.
    # ``once`` (large meshes): one solve, split at the start of its execution.
    t0 = time.perf_counter()
    r = solve(p, opts=opts, steps=steps, predictor=predictor)
    first_s = time.perf_counter() - t0
    if once:
        compile_s, solve_s = r.compile_seconds, first_s - r.compile_seconds
    else:
        t0 = time.perf_counter()
        r = solve(p, opts=opts, steps=steps, predictor=predictor)
        solve_s = time.perf_counter() - t0
        compile_s = max(first_s - solve_s, 0.0)
    x = mesh.points + r.u
    from jaxmorph.solve.pattern import default_backend_name

    name = default_backend_name(p.pattern) if solver == "auto" else solver
    out = dict(problem=problem, n=n, cell_type=cell_type, steps=steps, predictor=predictor,
               solver=name, rtol=rtol, dofs=mesh.n_points * 3,
               free_dofs=p.n_free, nnz=p.pattern.nnz, setup_s=setup, compile_s=compile_s, solve_s=solve_s,
               newton_iterations=r.iterations,
               continuation_steps=len(r.accepted), rejected_steps=len(r.steps) - len(r.accepted),
               s_per_iteration=solve_s / max(r.iterations, 1), peak_rss_mib=rss_mib(),
               rss_before_solve_mib=rss_before)
    info = p.pattern.solver(name).info() if name != "cg" else {}
    out["linear_solver_info"] = {k: v for k, v in info.items() if k not in ("name", "n", "nnz")}
    if problem == "cube":
        out["max_nodal_error"] = float(np.abs(x - mesh.points * [2.0, 0.5, 1.0]).max())
    else:
        tip = np.isclose(mesh.points[:, 0], 10.0)
        out["tip_displacement_mean"] = r.u[tip].mean(axis=0).tolist()
    return out


def overhead(repeat: int = 20) -> list[dict]:
    """Per-Newton-iteration cost at ~500 DOFs (what sweeps and fits pay thousands of times):
    median over ``repeat`` warm solves of wall time / iterations."""
    import numpy as np

    from jaxmorph.constraints import symmetry
    from jaxmorph.materials import NeoHookean
    from jaxmorph.mesh import box, unit_square
    from jaxmorph.solid import solid_problem
    from jaxmorph.solve import NewtonOptions, solve
    from jaxmorph.solve.pattern import default_backend_name

    rows = []
    cases = [("square tri3 16x16", unit_square(16), [symmetry("left", 0), symmetry("bottom", 1)], [2.0, 0.5, 1.0]),
             ("cube tet4 5x5x5", box(5, 5, 5), [symmetry("xmin", 0), symmetry("ymin", 1), symmetry("zmin", 2)],
              [2.0, 0.5, 1.0])]
    for name, mesh, bcs, lam in cases:
        p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), bcs, stretches=lam)
        for solver in ("auto", "superlu"):
            opts = NewtonOptions(linear_solver=solver)
            solve(p, opts=opts)
            per = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                r = solve(p, opts=opts)
                per.append((time.perf_counter() - t0) / r.iterations)
            rows.append(dict(case=name, free_dofs=p.n_free, solver=default_backend_name(p.pattern) if solver == "auto" else solver,
                             iterations=r.iterations, ms_per_iteration_median=1e3 * float(np.median(per)),
                             ms_per_iteration_min=1e3 * float(np.min(per))))
            print(rows[-1], flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--one", nargs=3, metavar=("PROBLEM", "N", "CELL"))
    ap.add_argument("--solver", default="auto")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--steps", type=int, default=1, help="initial continuation steps (1/dt)")
    ap.add_argument("--predictor", action="store_true", help="continuation with the tangent predictor")
    ap.add_argument("--once", action="store_true", help="one solve (compile time from its start of execution)")
    ap.add_argument("--sizes", default=None, help="e.g. cube=10,16;beam=4,8")
    ap.add_argument("--out", default=str(HERE / "results" / "solve.json"))
    ap.add_argument("--overhead", action="store_true", help="only the per-iteration overhead at ~500 DOFs")
    ap.add_argument("--merge", action="store_true", help="append to the existing results file")
    args = ap.parse_args()
    if args.overhead:
        from jaxmorph.io import atomic_write_json, environment

        atomic_write_json(HERE / "results" / "overhead.json", dict(rows=overhead(), environment=environment()))
        return
    if args.one:
        prob, n, ct = args.one
        print(json.dumps(run_one(prob, int(n), ct, args.solver, args.rtol, args.steps, args.predictor, args.once)))
        return
    sizes = SIZES
    if args.sizes:
        sizes = {k: [int(v) for v in vs.split(",")] for k, vs in (s.split("=") for s in args.sizes.split(";"))}
    from jaxmorph.io import atomic_write_json, environment

    rows = []
    if args.merge and Path(args.out).exists():
        rows = json.loads(Path(args.out).read_text())["rows"]
    for prob, ns in sizes.items():
        for n in ns:
            cmd = [sys.executable, __file__, "--one", prob, str(n), "tet4", "--solver", args.solver,
                   "--rtol", str(args.rtol), "--steps", str(args.steps)] + (["--predictor"] if args.predictor else [])
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                row = dict(problem=prob, n=n, error=res.stderr[-2000:])
            else:
                row = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(json.dumps(row), flush=True)
            atomic_write_json(args.out, dict(rows=rows, environment=environment()))


if __name__ == "__main__":
    main()
