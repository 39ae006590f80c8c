"""The ``jaxmorph`` command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _cmd_verify(args) -> int:
    from jaxmorph.verify import format_table, run_verification

    records = run_verification(args.out, cases=args.case or None)
    print(format_table(records))
    failed = [r for r in records if not r["passed"]]
    print(f"\n{len(records) - len(failed)}/{len(records)} records passed; written to {Path(args.out) / 'verify.json'}")
    return 1 if failed else 0


def _cmd_stomach3d(args) -> int:
    """Thesis section 4.3: the 3D half tube under the thirteen growth hypotheses (or a user triple)."""
    from jaxmorph.errors import ParameterError
    from jaxmorph.scenarios import stomach3d as s3

    try:
        if args.lambdas is not None:
            scenarios = [s3.user_scenario(s3.parse_lambdas(args.lambdas))]
        elif args.scenario.lower() == "all":
            scenarios = list(s3.SCENARIOS.values())
        else:
            scenarios = [s3.resolve_scenario(name) for name in args.scenario.split(",")]
        params = s3.Stomach3DParams(resolution=args.resolution, frames=args.frames, nu=args.nu,
                                    material=args.material)
        params.mesh_resolution()
    except ParameterError as exc:
        print(f"jaxmorph stomach3d: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(f"[stomach3d] {len(scenarios)} scenario(s), resolution {args.resolution}, frames {args.frames}; "
          f"writing to {out}")
    records = s3.run_many(scenarios, params, out_dir=out, resume=args.resume, plot=not args.no_plot)
    print()
    print(s3.format_table(records))
    print(f"\nsummary: {out / 'summary.json'}, {out / 'summary.csv'}")
    return 1 if any(not r.get("converged") for r in records) else 0


def _cmd_stomach2d(args) -> int:
    """Thesis section 4.2: the plane-strain section studies."""
    from jaxmorph.errors import ParameterError
    from jaxmorph.scenarios import stomach2d as s2

    try:
        studies = list(s2.STUDIES) if args.study == "all" else [args.study]
        for st in studies:
            s2.resolve_study(st)
        params = s2.Stomach2DParams(resolution=args.resolution, nu=args.nu)
        params.mesh_resolution()
    except ParameterError as exc:
        print(f"jaxmorph stomach2d: error: {exc}", file=sys.stderr)
        return 2
    model = s2.Stomach2DModel(params)
    records = []
    for st in studies:
        records += s2.run_study(st, params, out_dir=args.out, plot=not args.no_plot, resume=args.resume, model=model)
    print()
    print(s2.format_table(records))
    print(f"\nresults under {Path(args.out)} (per study: summary.json, summary.csv, <study>.png)")
    return 0


def _add_stomach_parsers(sub) -> None:
    s3 = sub.add_parser("stomach3d", help="thesis 4.3: 3D stomach tube, figures 4.11-4.23 (default fig4.22)",
                        description="Bend the 3D half-domain stomach tube by growing its left side. "
                                    "Scenarios: fig4.11 ... fig4.23 (thesis figures), 'all', or --lambdas.")
    s3.add_argument("--scenario", default="fig4.22",
                    help="fig4.11 ... fig4.23, a comma-separated list, or 'all' (default fig4.22)")
    s3.add_argument("--lambdas", default=None, metavar="LR,LH,LZ",
                    help="a user growth triple λR,λh,λz for the left side, e.g. 1.0,1.0,1.2 (overrides --scenario)")
    s3.add_argument("--resolution", default="coarse", help="coarse|medium|fine (or level1|level2|level3)")
    s3.add_argument("--frames", default="analytic", choices=["analytic", "laplace"],
                    help="growth frame: analytic cylindrical or the thesis's Laplace method")
    s3.add_argument("--material", default="neo-hookean", choices=["neo-hookean", "nearly-incompressible"])
    s3.add_argument("--nu", type=float, default=0.45, help="Poisson ratio (default 0.45)")
    s3.add_argument("--out", default="out/stomach3d", help="output folder (default out/stomach3d)")
    s3.add_argument("--resume", action="store_true", help="skip scenarios already finished in --out")
    s3.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    s3.set_defaults(func=_cmd_stomach3d)

    s2 = sub.add_parser("stomach2d", help="thesis 4.2: 2D stomach section studies",
                        description="Plane-strain stomach section: stiffness, growth location, domain versus "
                                    "boundary growth, stretch ratio.")
    s2.add_argument("--study", default="lambda", choices=["stiffness", "location", "domain", "lambda", "all"])
    s2.add_argument("--resolution", default="coarse", help="coarse|medium|fine")
    s2.add_argument("--nu", type=float, default=0.45, help="Poisson ratio (default 0.45)")
    s2.add_argument("--out", default="out/stomach2d", help="output folder (default out/stomach2d)")
    s2.add_argument("--resume", action="store_true", help="skip cases already finished in --out")
    s2.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    s2.set_defaults(func=_cmd_stomach2d)


def _cmd_lung(args) -> int:
    """Thesis chapter 5: morphogen flux on the lung-bud epithelium and the shell's growth."""
    from jaxmorph.errors import ParameterError
    from jaxmorph.scenarios.lung.geometry import LungGeometry
    from jaxmorph.scenarios.lung.model import LungParams
    from jaxmorph.scenarios.lung import run as lr

    def params(**geo):
        base = dict(case=args.case, L=args.L, thickness=args.thickness, axes_of=args.axes_of,
                    tube_length=args.tube_length, area_ratio=args.area_ratio, roi_aspect=args.roi_aspect)
        if args.lumen_axes is not None:
            base["lumen_elliptical"] = args.lumen_axes
        g = LungGeometry(**{**base, **geo})
        return LungParams(geometry=g, resolution=args.resolution, beta=args.beta, profile=args.profile, nu=args.nu)

    try:
        if args.lumen_axes is not None:
            args.lumen_axes = tuple(float(v) for v in args.lumen_axes.split(","))
            if len(args.lumen_axes) != 2:
                raise ParameterError(f"--lumen-axes needs two semi-axes A,B, got {args.lumen_axes}")
        if args.all:
            plist = [params(case=c, L=L, thickness=t, axes_of="apical") for c in (1, 2, 3, 4)
                     for t in (15.0, 5.0) for L in (10.0, 20.0, 30.0)]
            plist.append(params(L=20.0, **lr.FIG519))
        elif args.fig519:
            plist = [params(**lr.FIG519)]
        else:
            plist = [params()]
    except (ParameterError, ValueError) as exc:
        print(f"jaxmorph lung: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(f"[lung] {len(plist)} run(s), resolution {args.resolution}, β = {args.beta:g}, profile {args.profile}; "
          f"writing to {out}")
    records, tr = lr.run_many(plist, out, resume=args.resume, plot=not args.no_plot,
                              transitions=args.all or args.transition)
    print()
    print(lr.format_table(records, tr))
    print(f"\nsummary: {out / 'summary.json'}, {out / 'summary.csv'}")
    return 1 if any(r["status"].startswith("failed") for r in records) else 0


def _add_lung_parser(sub) -> None:
    lp = sub.add_parser("lung", help="thesis ch. 5: lung-bud flux patterns and epithelial shell growth",
                        description="Morphogen transport in the mesenchyme ROI around a lung-bud tip, the flux "
                                    "pattern on the epithelium (single spot / ring / split), flux-driven growth "
                                    "of the thick epithelial shell, and self-intersection detection.")
    lp.add_argument("--case", type=int, default=1, choices=[1, 2, 3, 4],
                    help="1 circular/circular, 2 circular epithelium in elliptical ROI, 3 elliptical in "
                         "circular, 4 elliptical in elliptical (default 1)")
    lp.add_argument("--L", type=float, default=20.0, help="basal tip to pleural surface, µm (thesis 10, 20, 30)")
    lp.add_argument("--thickness", type=float, default=15.0, help="epithelial thickness Φ, µm (thesis 15, 5)")
    lp.add_argument("--axes-of", default="apical", choices=["apical", "mid"],
                    help="the surface the lumen axes describe (default apical: valid for every Φ)")
    lp.add_argument("--lumen-axes", default=None, metavar="A,B",
                    help="semi-axes of the elliptical lumen, µm (default 20,10; the circular lumen has the same area)")
    lp.add_argument("--tube-length", type=float, default=30.0, help="straight part of the tubule, µm (default 30)")
    lp.add_argument("--area-ratio", type=float, default=4.0,
                    help="ROI cross-section area / area inside the basal cross-section (default 4)")
    lp.add_argument("--roi-aspect", type=float, default=2.0, help="aspect ratio of an elliptical ROI (default 2)")
    lp.add_argument("--all", action="store_true",
                    help="cases 1-4 × L 10, 20, 30 × Φ 15, 5, the Fig. 5.19 geometry, and the L at which each "
                         "flux pattern changes")
    lp.add_argument("--fig519", action="store_true",
                    help="the Fig. 5.19 geometry: midsurface axes 40 × 20 µm, Φ = 15 µm (self-intersects)")
    lp.add_argument("--transition", action="store_true", help="also locate the L at which the pattern changes")
    lp.add_argument("--beta", type=float, default=0.1, help="growth law λ = 1 + β q/k (default 0.1)")
    lp.add_argument("--profile", default="uniform", choices=["uniform", "basal", "apical"],
                    help="through-thickness weight of the growth (default uniform)")
    lp.add_argument("--nu", type=float, default=0.45, help="Poisson ratio of the epithelium (default 0.45)")
    lp.add_argument("--resolution", default="coarse", help="coarse|medium|fine")
    lp.add_argument("--out", default="out/lung", help="output folder (default out/lung)")
    lp.add_argument("--resume", action="store_true", help="skip runs already finished in --out")
    lp.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    lp.set_defaults(func=_cmd_lung)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxmorph", description="Differentiable morphoelasticity in JAX")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="thesis chapter 3: verification against exact answers")
    v.add_argument("--out", default="out/verify", help="output folder (default: out/verify)")
    v.add_argument("--case", action="append", help="run only this case (repeatable)")
    v.set_defaults(func=_cmd_verify)
    _add_stomach_parsers(sub)
    _add_lung_parser(sub)
    from inverse.cli import register as _add_inverse_parsers

    _add_inverse_parsers(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from jaxmorph import compilation_cache

    compilation_cache.enable()
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
