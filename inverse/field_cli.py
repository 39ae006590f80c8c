"""``jaxmorph fit --field NAME --bands N|cells|nodal [--smooth W]``: a growth-field fit from the
command line (:func:`~jaxmorph.inverse.field_fit.fit_field`), its report and files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from jaxmorph.cli_args import start_run
from jaxmorph.errors import ParameterError

__all__ = ["fit_field_command"]


def _field_kind(text: str):
    t = str(text).strip().lower()
    if t in ("cells", "nodal"):
        return t, None
    try:
        n = int(t)
    except ValueError:
        raise ParameterError(f"--bands {text!r}: a number of bands (1..10000), 'cells' or 'nodal'") from None
    if not 1 <= n <= 10_000 or str(n) != t.lstrip("+"):
        raise ParameterError(f"--bands {text!r}: a number of bands (1..10000), 'cells' or 'nodal'")
    return "bands", n


def fit_field_command(args, model, kind: str, target, note: str, out: Path, start: dict) -> int:
    """Fit, write fit.json, field.csv, field.vtu and field.png; 0 for a converged fit, else 1.
    ``start``: the ``--start`` assignments (name → value)."""
    from jaxmorph.inverse.field import growth_field
    from jaxmorph.inverse.field_fit import fit_field
    from jaxmorph.inverse.field_report import write_field_outputs
    from jaxmorph.io import atomic_write_json, environment
    from jaxmorph.model import check_known, parse_names

    fkind, n = _field_kind(args.bands)
    fnames = check_known(model, parse_names(args.field))
    fields = [growth_field(model, name, fkind, n or 8) for name in fnames]
    params = check_known(model, parse_names(args.params)) if args.params else []
    both = sorted(set(params) & set(fnames))
    if both:
        raise ParameterError(f"fit: {', '.join(both)} is both a --field and a --params name")
    start = {model.canonical(k): v for k, v in start.items()}
    model.complete(start)
    unknown = sorted(set(start) - set(params) - set(fnames))
    if unknown:
        raise ParameterError(f"fit: --start names {', '.join(unknown)}, which neither --field nor --params fits; "
                             f"use --set for fixed values")
    shape = None
    if kind == "shape":
        shape = dict(distance=args.distance, sigma=args.sigma, mirror=args.mirror, subdivision=args.subdivision)
        if args.distance == "varifold":
            raise ParameterError("fit --field: use the surface or chamfer distance (a field needs one residual "
                                 "per point)")
    elif args.sigma is not None:
        raise ParameterError(f"fit: --sigma applies to shape targets; {args.target} holds metric targets")
    start_run(args)
    print(f"[fit] target: {note}")
    for f in fields:
        extra = f" along {np.round(f.axis, 4).tolist()}" if f.axis is not None else ""
        print(f"[fit] field {f.name}: {f.kind}, {f.n} coefficients on {len(f.cells)} cells{extra}")
    t0 = time.perf_counter()
    rep = fit_field(model, target, fields, params=params, start=start, smooth=args.smooth, shape=shape,
                    max_iter=max(args.max_steps, 200))
    rep.pop("equilibrium", None)
    rep["wall_seconds"] = time.perf_counter() - t0
    rep.update(target=str(args.target), target_kind=kind, target_note=note, model=str(args.model),
               environment=environment())
    atomic_write_json(out / "fit.json", rep)
    files = write_field_outputs(out, model, fields, rep)
    for name, r in rep["fields"].items():
        if r["kind"] == "bands":
            for i, b in enumerate(r["bands"]):
                print(f"[fit]   {name} band {i}: [{b['z_min']:.4g}, {b['z_max']:.4g}]  {b['value']:.5f} ± "
                      f"{b['std']:.2g}")
        else:
            v, s = np.asarray(r["values"]), np.asarray(r["std"])
            print(f"[fit]   {name}: {r['n']} values in [{v.min():.4f}, {v.max():.4f}], median std {np.median(s):.2g}")
    for name, d in rep["parameters"].items():
        print(f"[fit]   {name}: {d['value']:.6g} ± {d['std']:.2g}")
    sig = (f"σ estimated {rep['sigma_estimated']:.3g}" if rep["sigma_estimated"] is not None else "σ as given")
    print(f"[fit] weight {rep['alpha']:.3g} ({rep['alpha_chosen_by']}); χ² {rep['chi2']:.4g} over {rep['n_data']} "
          f"data; {rep['data_informed_directions']} of {rep['n_coefficients']} directions informed by the data; "
          f"{sig}; {rep['total_solver_calls']} solves, {rep['wall_seconds']:.1f} s")
    print(f"[fit] written {out / 'fit.json'}, " + ", ".join(str(Path(p)) for p in files))
    if rep["converged"]:
        print("[fit] converged: L-BFGS-B met its tolerance at the chosen weight")
        return 0
    last = rep["alpha_path"][-1]
    print(f"[fit] NOT CONVERGED: L-BFGS-B stopped ({last['message']}) after {last['iterations']} iterations; "
          f"raise --max-steps")
    return 1
