"""Stomach bending (thesis chapter 4) at full resolution, and a mesh-convergence study.

    python benchmarks/bench_stomach.py                 # everything -> benchmarks/results/stomach.json
    python benchmarks/bench_stomach.py --part convergence
    python benchmarks/bench_stomach.py --part scenarios --resolution fine

Parts (each written into the JSON atomically as soon as it finishes, so a killed run keeps what
is done; ``--resume`` reuses the parts already in the file):

* ``convergence``: the fig4.22 bending angle (and curvature, width ratios) on the uniform
  refinement family level1/level2/level3 (h, h/2, h/3 in every direction; tet10), with the
  relative change of each refinement step and an observed order.
* ``scenarios``: all thirteen scenarios (figures 4.11-4.23) at ``--resolution`` (default medium
  = level2), with the thesis's verdict and whether the mechanics agrees.
* ``stomach2d``: the four 2D studies at medium resolution.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "stomach.json"


sys.path.insert(0, str(HERE))
from common import rss_mib  # noqa: E402


def convergence(levels=("level1", "level2", "level3"), scenario="fig4.22") -> dict:
    from jaxmorph.scenarios import stomach
    from jaxmorph.scenarios.stomach import run3d as s3

    rows = []
    for lev in levels:
        t0 = time.perf_counter()
        model = stomach.stomach3d(params=stomach.Stomach3DParams(resolution=lev))
        setup = time.perf_counter() - t0
        r = s3.run_scenario(scenario, model, progress=print)
        res = model.params.mesh_resolution()
        rows.append(dict(level=lev, resolution=vars(res) if hasattr(res, "__dict__") else str(res),
                         dofs=r["n_dofs"], cells=r["n_cells"], bending_angle_deg=r["bending_angle_deg"],
                         curvature_per_um=r["curvature_per_um"], endoderm_ratio=r["width_ratios"]["endoderm"],
                         mesoderm_ratio=r["width_ratios"]["mesoderm"], iterations=r["iterations"],
                         solve_seconds=r["seconds"], setup_seconds=setup, peak_rss_mib=rss_mib()))
        print(f"[bench] {lev}: {r['n_dofs']} DOFs, angle {r['bending_angle_deg']:.4f}°, "
              f"{r['seconds']:.1f} s", flush=True)
    a = [row["bending_angle_deg"] for row in rows]
    rel = [abs(a[i + 1] - a[i]) / abs(a[i + 1]) for i in range(len(a) - 1)]
    # h_k = h_1 / k for level k: observed order from three levels, p = ln(e12/e23) / ln(r) is only
    # valid for a constant ratio; use the generalised form for h, h/2, h/3
    order = None
    if len(a) == 3 and a[1] != a[2] and (a[0] - a[1]) * (a[1] - a[2]) > 0:
        f = lambda p: (a[0] - a[1]) / (a[1] - a[2]) - (1 - 2.0**-p) / (2.0**-p - 3.0**-p)
        lo, hi = 0.1, 10.0
        if f(lo) * f(hi) < 0:
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
            order = 0.5 * (lo + hi)
    extrap = None
    if order is not None:
        # Richardson with h3 = h/3, h2 = h/2: a* = a3 + (a3 - a2) / ((3/2)^p - 1)
        extrap = a[2] + (a[2] - a[1]) / ((1.5) ** order - 1)
    return dict(scenario=scenario, levels=rows, relative_change=rel,
                relative_change_finest_step=rel[-1] if rel else None, observed_order=order,
                richardson_extrapolated_angle_deg=extrap)


def scenarios(resolution="medium") -> dict:
    from jaxmorph.scenarios import stomach
    from jaxmorph.scenarios.stomach import run3d as s3

    params = stomach.Stomach3DParams(resolution=resolution)
    t0 = time.perf_counter()
    recs = s3.run_many(list(stomach.SCENARIOS), params, out_dir=None, progress=print)
    total = time.perf_counter() - t0
    print(s3.format_table(recs), flush=True)
    return dict(resolution=resolution, params=params.to_dict(), total_seconds=total, peak_rss_mib=rss_mib(),
                table=s3.summary_rows(recs), records=recs)


def stomach2d(resolution="medium") -> dict:
    from jaxmorph.scenarios import stomach
    from jaxmorph.scenarios.stomach import run2d as s2

    params = stomach.Stomach2DParams(resolution=resolution)
    model = stomach.Stomach2DModel(params)
    recs = []
    for st in stomach.STUDIES:
        recs += s2.run_study(st, params, model=model, plot=False, progress=None)
    print(s2.format_table(recs), flush=True)
    return dict(resolution=resolution, params=params.to_dict(), table=s2.summary_rows(recs))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", action="append", choices=["convergence", "scenarios", "stomach2d"])
    ap.add_argument("--resolution", default="medium", help="resolution of the thirteen scenarios (default medium)")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--resume", action="store_true", help="keep parts already present in --out")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(HERE.parent))
    import jaxmorph  # noqa: F401
    from jaxmorph import compilation_cache
    from common import run_parts

    compilation_cache.enable()
    fns = {"convergence": convergence, "scenarios": lambda: scenarios(args.resolution), "stomach2d": stomach2d}
    run_parts(Path(args.out), {k: fns[k] for k in (args.part or list(fns))}, args.resume)
    return 0


if __name__ == "__main__":
    sys.exit(main())
