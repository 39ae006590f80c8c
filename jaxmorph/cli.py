"""The ``jaxmorph`` command.

Errors and exit codes (README "Errors and exit codes"): an error caused by the input or the
environment prints one line ``jaxmorph <command>: error: <message>`` to stderr, naming the input
and the problem, and exits with

* 2: the command line was refused before any work started (argparse, a value out of range, an
  unknown name, an unusable ``--out``, a bad input file, an unknown ``JAXMORPH_LINEAR_SOLVER``);
* 1: a run started and failed (no convergence, a file error during the run, an input that could
  only be judged once the run had begun) — or, as before, finished with failed records;
* 130: interrupted (Ctrl-C).

``--debug`` (before or after the command) shows the traceback instead. Programming errors
(anything that is not a :class:`~jaxmorph.errors.JaxmorphError`, an ``OSError``, a JSON/UTF-8
decoding error or a runtime error raised inside compiled code by jaxmorph's own checks) always
show theirs.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from jaxmorph.cli_args import integer, number_in, poisson, start_run
from jaxmorph.cli_errors import INTERRUPTED, TERMINATED, USAGE, _one_line, error_message, exit_code
from jaxmorph.errors import JaxmorphError, ParameterError, Terminated
from jaxmorph.io.paths import prepare_output_dir



# ----------------------------------------------------------------------------------------------
# the error boundary
# ----------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``jaxmorph <command>: error: <message> (see --help)``, exit 2."""

    def error(self, message):
        self.exit(USAGE, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        ns, extra = self.parse_known_args(args, namespace)
        if extra:  # reported by the command's parser, which names the command
            sub = next((a.choices.get(getattr(ns, a.dest, None)) for a in self._actions
                        if isinstance(a, argparse._SubParsersAction)), None)
            (sub or self).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns


def refuse(args, exc: BaseException) -> int:
    """Report an input error found while validating ``args`` (one line, exit 2); ``--debug``
    re-raises it. For commands that validate themselves and return the exit code."""
    msg = error_message(exc)
    if msg is None or getattr(args, "debug", False):
        raise exc
    print(f"jaxmorph {args.command}: error: {msg}", file=sys.stderr)
    return USAGE


def check_environment() -> None:
    """The command's process settings (:func:`jaxmorph.configure`): malloc tuning, and the linear
    solver of ``JAXMORPH_LINEAR_SOLVER`` — checked here, at start, not deep inside a solve. The
    compilation cache is turned on when the run starts (:func:`start_run`)."""
    from jaxmorph.settings import configure

    name = os.environ.get("JAXMORPH_LINEAR_SOLVER", "").strip()
    if not name or name == "auto":
        configure(cache=False, malloc=True, linear_solver="auto")
        return
    from jaxmorph.solve.pattern import available_backends

    known = available_backends()
    if name not in known:
        hint = (" ('cg', the JAX-native solver, is chosen with NewtonOptions(linear_solver=CG()), not through "
                "this variable, which names a host direct solver)") if name == "cg" else ""
        raise ParameterError(f"environment variable JAXMORPH_LINEAR_SOLVER={name!r} names no linear solver "
                             f"installed here; known here: {', '.join(known + ['auto'])} (or unset it){hint}")
    configure(cache=False, malloc=True, linear_solver=name)


# ----------------------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------------------
def _cmd_verify(args) -> int:
    from jaxmorph.verify import check_cases, format_table, run_verification

    try:
        cases = check_cases(args.case or None)
        prepare_output_dir(args.out, "--out")
    except (JaxmorphError, OSError) as exc:
        return refuse(args, exc)
    start_run(args)
    records = run_verification(args.out, cases=cases)
    print(format_table(records))
    failed = [r for r in records if not r["passed"]]
    print(f"\n{len(records) - len(failed)}/{len(records)} records passed; written to {Path(args.out) / 'verify.json'}")
    return 1 if failed else 0


def _begin(args, line: str) -> None:
    """The run starts (see :func:`start_run`) and says so in one line."""
    start_run(args)
    print(line)


def _report(table: str, out: Path) -> None:
    """A study's table and where its summary files are."""
    print()
    print(table)
    print(f"\nsummary: {out / 'summary.json'}, {out / 'summary.csv'}")


def _cmd_stomach3d(args) -> int:
    """Thesis section 4.3: the 3D half tube under the thirteen growth hypotheses (or a user triple)."""
    from jaxmorph.scenarios import stomach as s3
    from jaxmorph.scenarios.stomach import run3d

    try:
        if args.lambdas is not None:
            scenarios = [s3.user_scenario(s3.parse_lambdas(args.lambdas))]
        elif args.scenario.strip().lower() == "all":
            scenarios = list(s3.SCENARIOS.values())
        else:
            scenarios = [s3.resolve_scenario(name) for name in args.scenario.split(",")]
        params = s3.Stomach3DParams(resolution=args.resolution, frames=args.frames, nu=args.nu,
                                    material=args.material)
        s3.validate_params3d(params)
        out = prepare_output_dir(args.out, "--out")
    except (JaxmorphError, OSError) as exc:
        return refuse(args, exc)
    _begin(args, f"[stomach3d] {len(scenarios)} scenario(s), resolution {args.resolution}, frames {args.frames}; "
                 f"writing to {out}")
    records = run3d.run_many(scenarios, params, out_dir=out, resume=args.resume, plot=not args.no_plot)
    _report(run3d.format_table(records), out)
    return 1 if any(not r.get("converged") for r in records) else 0


def _cmd_stomach2d(args) -> int:
    """Thesis section 4.2: the section studies (plane strain), or the readings study."""
    from jaxmorph.scenarios import stomach as s2
    from jaxmorph.scenarios.stomach import run2d

    try:
        studies = [] if args.study == "readings" else list(s2.STUDIES) if args.study == "all" else [args.study]
        for st in studies:
            s2.resolve_study(st)
        params = s2.Stomach2DParams(resolution=args.resolution, nu=args.nu)
        s2.validate_params2d(params)
        prepare_output_dir(args.out, "--out")
    except (JaxmorphError, OSError) as exc:
        return refuse(args, exc)
    start_run(args)
    if args.study == "readings":
        from jaxmorph.scenarios.stomach import readings

        recs = readings.run_readings(params, out_dir=args.out, resume=args.resume, plot=not args.no_plot)
        print()
        print(readings.format_map(recs))
        print(f"\nresults under {Path(args.out) / 'readings'} (summary.json, summary.csv, readings.png)")
        return 0
    model = s2.Stomach2DModel(params)
    records = []
    for st in studies:
        records += run2d.run_study(st, params, out_dir=args.out, plot=not args.no_plot, resume=args.resume, model=model)
    print()
    print(run2d.format_table(records))
    print(f"\nresults under {Path(args.out)} (per study: summary.json, summary.csv, <study>.png)")
    return 0


def _add_stomach_parsers(sub) -> None:
    s3 = sub.add_parser("stomach3d", help="thesis 4.3: 3D stomach tube, figures 4.11-4.23 (default fig4.22)",
                        description="Bend the 3D half-domain stomach tube by growing its left side. "
                                    "Scenarios: fig4.11 ... fig4.23 (thesis figures), 'all', or --lambdas.")
    s3.add_argument("--scenario", default="fig4.22",
                    help="fig4.11 ... fig4.23, a comma-separated list, or 'all' (default fig4.22)")
    s3.add_argument("--lambdas", default=None, metavar="LR,LH,LZ",
                    help="a user growth triple λR,λh,λz > 0 for the left side, e.g. 1.0,1.0,1.2; each a number, "
                         "a fraction a/b or sqrt(x), e.g. 1/1.2,1,sqrt(1.2) (overrides --scenario)")
    s3.add_argument("--resolution", default="coarse", help="coarse|medium|fine (or level1|level2|level3)")
    s3.add_argument("--frames", default="analytic", choices=["analytic", "laplace"],
                    help="growth frame: analytic cylindrical or the thesis's Laplace method")
    s3.add_argument("--material", default="neo-hookean", choices=["neo-hookean", "nearly-incompressible"])
    s3.add_argument("--nu", type=poisson, default=0.45, help="Poisson ratio, -1 < ν < 0.5 (default 0.45)")
    s3.add_argument("--out", default="out/stomach3d", help="output folder (default out/stomach3d)")
    s3.add_argument("--resume", action="store_true", help="skip scenarios already finished in --out")
    s3.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    s3.set_defaults(func=_cmd_stomach3d)

    s2 = sub.add_parser("stomach2d", help="thesis 4.2: 2D stomach section studies",
                        description="Stomach section (plane strain): stiffness, growth location, domain versus "
                                    "boundary growth, stretch ratio.")
    s2.add_argument("--study", default="lambda", choices=["stiffness", "location", "domain", "lambda", "all", "readings"],
                    help="a thesis study, all four, or 'readings': the verdicts of Figs. 4.4-4.5 under each "
                         "modelling choice of the 2D model, one at a time")
    s2.add_argument("--resolution", default="coarse", help="coarse|medium|fine")
    s2.add_argument("--nu", type=poisson, default=0.45, help="Poisson ratio, -1 < ν < 0.5 (default 0.45)")
    s2.add_argument("--out", default="out/stomach2d", help="output folder (default out/stomach2d)")
    s2.add_argument("--resume", action="store_true", help="skip cases already finished in --out")
    s2.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    s2.set_defaults(func=_cmd_stomach2d)


def _cmd_lung(args) -> int:
    """Thesis chapter 5: morphogen flux on the lung-bud epithelium and the shell's growth."""
    from jaxmorph.io.parse import parse_numbers
    from jaxmorph.scenarios.lung import run as lr
    from jaxmorph.scenarios.lung.geometry import LungGeometry
    from jaxmorph.scenarios.lung.model import LungParams

    def params(**geo):
        base = dict(case=args.case, L=args.L, thickness=args.thickness, axes_of=args.axes_of,
                    tube_length=args.tube_length, area_ratio=args.area_ratio, roi_aspect=args.roi_aspect)
        if args.lumen_axes is not None:
            base["lumen_elliptical"] = args.lumen_axes
        g = LungGeometry(**{**base, **geo})
        return LungParams(geometry=g, resolution=args.resolution, beta=args.beta, profile=args.profile, nu=args.nu,
                          order=args.order)

    try:
        if args.lumen_axes is not None and not isinstance(args.lumen_axes, tuple):
            text = args.lumen_axes
            args.lumen_axes = tuple(parse_numbers(text, "--lumen-axes (semi-axes A,B)", count=2))
            if not all(v > 0 for v in args.lumen_axes):
                raise ParameterError(f"--lumen-axes: the semi-axes must be > 0, got {text!r}")
        if args.growth_steps is not None and (args.all or args.fig519 or args.transition):
            flag = "--all" if args.all else "--fig519" if args.fig519 else "--transition"
            raise ParameterError(f"--growth-steps runs one geometry; it cannot be combined with {flag}")
        if args.all:
            plist = [params(case=c, L=L, thickness=t, axes_of="apical") for c in (1, 2, 3, 4)
                     for t in (15.0, 5.0) for L in (10.0, 20.0, 30.0)]
            plist.append(params(L=20.0, **lr.FIG519))
        elif args.fig519:
            plist = [params(**lr.FIG519)]
        else:
            plist = [params()]
        out = prepare_output_dir(args.out, "--out")
    except (JaxmorphError, OSError) as exc:
        return refuse(args, exc)
    if args.growth_steps is not None:
        from jaxmorph.scenarios.lung import growth_steps as gs

        _begin(args, f"[lung] {args.growth_steps} growth step(s), transport re-solved on the grown shape, resolution "
                     f"{args.resolution}, β = {args.beta:g}, profile {args.profile}; writing to {out}")
        rec = gs.run_growth(plist[0], args.growth_steps, out, resume=args.resume, plot=not args.no_plot)
        _report(gs.format_steps(rec), out)
        return 0 if rec["status"] == "ok" else 1
    _begin(args, f"[lung] {len(plist)} run(s), resolution {args.resolution}, β = {args.beta:g}, profile "
                 f"{args.profile}; writing to {out}")
    records, tr = lr.run_many(plist, out, resume=args.resume, plot=not args.no_plot,
                              transitions=args.all or args.transition, p_check=args.p_check)
    _report(lr.format_table(records, tr), out)
    return 1 if any(r["status"].startswith("failed") for r in records) else 0


def _add_lung_parser(sub) -> None:
    lp = sub.add_parser("lung", help="thesis ch. 5: lung-bud flux patterns and epithelial shell growth",
                        description="Morphogen transport in the mesenchyme ROI around a lung-bud tip, the flux "
                                    "pattern on the epithelium (single spot / ring / split), flux-driven growth "
                                    "of the thick epithelial shell, and self-intersection detection.")
    lp.add_argument("--case", type=integer(), default=1, choices=[1, 2, 3, 4],
                    help="1 circular/circular, 2 circular epithelium in elliptical ROI, 3 elliptical in "
                         "circular, 4 elliptical in elliptical (default 1)")
    lp.add_argument("--L", type=number_in(0, 1e4), default=20.0, help="basal tip to pleural surface, µm (thesis 10, 20, 30)")
    lp.add_argument("--thickness", type=number_in(0, 1e4), default=15.0, help="epithelial thickness Φ, µm (thesis 15, 5)")
    lp.add_argument("--axes-of", default="apical", choices=["apical", "mid"],
                    help="the surface the lumen axes describe (default apical: valid for every Φ)")
    lp.add_argument("--lumen-axes", default=None, metavar="A,B",
                    help="semi-axes of the elliptical lumen, µm (default 20,10; the circular lumen has the same area)")
    lp.add_argument("--tube-length", type=number_in(0, 1e5), default=30.0, help="straight part of the tubule, µm (default 30)")
    lp.add_argument("--area-ratio", type=number_in(0, 1e4), default=4.0,
                    help="ROI cross-section area / area inside the basal cross-section (default 4)")
    lp.add_argument("--roi-aspect", type=number_in(0, 1e3), default=2.0, help="aspect ratio of an elliptical ROI (default 2)")
    lp.add_argument("--all", action="store_true",
                    help="cases 1-4 × L 10, 20, 30 × Φ 15, 5, the Fig. 5.19 geometry, and the L at which each "
                         "flux pattern changes")
    lp.add_argument("--fig519", action="store_true",
                    help="the Fig. 5.19 geometry: midsurface axes 40 × 20 µm, Φ = 15 µm (self-intersects)")
    lp.add_argument("--transition", action="store_true", help="also locate the L at which the pattern changes")
    lp.add_argument("--beta", type=number_in(-1e3, 1e3, lo_open=False), default=0.1,
                    help="growth law λ = 1 + β q/k (default 0.1; a β < 0 must keep λ > 0 where the flux is largest)")
    lp.add_argument("--profile", default="uniform", choices=["uniform", "basal", "apical"],
                    help="through-thickness weight of the growth (default uniform)")
    lp.add_argument("--nu", type=poisson, default=0.45, help="Poisson ratio of the epithelium, -1 < ν < 0.5 (default 0.45)")
    lp.add_argument("--growth-steps", type=integer(1, 1000), default=None, metavar="N",
                    help="iterated growth (beyond the thesis): the growth in N steps, the transport solved again "
                         "on the grown shape before each; per-step summary and tip-profile figure")
    lp.add_argument("--order", type=integer(2, 12), default=None,
                    help="through-thickness order p of the shell (default: from the thickness, the shell's rule)")
    lp.add_argument("--p-check", action="store_true",
                    help="solve every run again at p + 1 and report how its tip extension, aspect-ratio change "
                         "and flattening move")
    lp.add_argument("--resolution", default="coarse", help="coarse|medium|fine")
    lp.add_argument("--out", default="out/lung", help="output folder (default out/lung)")
    lp.add_argument("--resume", action="store_true", help="skip runs already finished in --out")
    lp.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    lp.set_defaults(func=_cmd_lung)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxmorph", description="Differentiable morphoelasticity in JAX",
                epilog="Exit codes: 0 success, 1 a failed run, 2 a refused command line, 130 interrupted. "
                       "An input error prints one line; --debug shows the traceback.")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error instead of one line")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="thesis chapter 3: verification against exact answers")
    v.add_argument("--out", default="out/verify", help="output folder (default: out/verify)")
    v.add_argument("--case", action="append", help="run only this case (repeatable)")
    v.set_defaults(func=_cmd_verify)
    _add_stomach_parsers(sub)
    _add_lung_parser(sub)
    from jaxmorph.cli_solve import register as _add_solve_parser
    from jaxmorph.inverse.cli import register as _add_inverse_parsers

    _add_solve_parser(sub)
    _add_inverse_parsers(sub)
    for sp in sub.choices.values():  # --debug after the command works too
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error instead of one line")
    return p


def _enable_cache() -> None:
    from jaxmorph import compilation_cache

    compilation_cache.enable()


def main(argv=None) -> int:
    """Run the ``jaxmorph`` command line ``argv``; returns the exit code (see the module docstring)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or an argparse error (2, its line already printed)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else USAGE)
    prog = f"jaxmorph {args.command}"
    args._started = False
    args._on_start = _enable_cache
    from jaxmorph.solve import pattern as linear

    saved = dict(linear._PROCESS_DEFAULT)  # a command's solver choice ends with it (main() in tests)
    try:
        check_environment()
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        if args.debug:
            raise
        print(f"{prog}: {'terminated' if isinstance(exc, Terminated) else 'interrupted'}", file=sys.stderr)
        return exit_code(exc, args._started)
    except Exception as exc:
        from jaxmorph.solve.hostcall import stop_requested

        sig = stop_requested()
        if sig is not None and not args.debug:  # a signal stopped a computation in flight
            term = sig == signal.SIGTERM
            print(f"{prog}: {'terminated' if term else 'interrupted'}", file=sys.stderr)
            return exit_code(Terminated() if term else KeyboardInterrupt(), args._started)
        msg = error_message(exc)
        if msg is None or args.debug:
            raise
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return exit_code(exc, args._started)
    finally:
        linear._PROCESS_DEFAULT.update(saved)


def _on_signal(signum, frame):
    from jaxmorph.solve import hostcall

    hostcall.request_stop(signum)  # a computation in flight fails at its host call instead of running on
    if hostcall.in_host_call(threading.get_ident()):
        return  # raising inside a ctypes callback is swallowed; the call fails instead (main() maps it)
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def run() -> None:
    """The console entry point: :func:`main` with SIGINT and SIGTERM turned into a clean stop
    (finished results kept, temporary files removed by the code they unwind through, exit 130 /
    143). After a signal the process leaves with ``os._exit``: XLA threads of a computation that
    was in flight must not run on while the interpreter is torn down (that ended in SIGSEGV)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_signal)
        signal.signal(signal.SIGTERM, _on_signal)
    code = main()
    if code in (INTERRUPTED, TERMINATED):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
