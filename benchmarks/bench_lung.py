"""Lung-bud experiments (thesis chapter 5): every case, timings, mesh sizes and mesh convergence.

    python benchmarks/bench_lung.py                          # -> benchmarks/results/lung.json
    python benchmarks/bench_lung.py --part convergence
    python benchmarks/bench_lung.py --work out/lung --resume # reuse runs `jaxmorph lung --all --out out/lung` finished
    python benchmarks/bench_lung.py --p-check --work out/lung --resume   # ... of `jaxmorph lung --all --p-check`
    python benchmarks/bench_lung.py --part order             # p/mesh convergence only
    python benchmarks/bench_lung.py --part cap --out benchmarks/results/lung_cap.json   # issue 13: O-grid cap

Parts (each written into the JSON atomically when it finishes; ``--resume`` keeps parts already there):

* ``cases``: cases 1–4 × L = 10, 20, 30 µm × Φ = 15, 5 µm and the Fig. 5.19 geometry at
  ``--resolution`` (default coarse), exactly as ``jaxmorph lung --all`` (same code path: its
  ``run_many``), with the L at which each flux pattern changes. Timings are per run, from the run
  records (transport, mechanics, total). With ``--p-check`` every run is solved again at p + 1
  (``jaxmorph lung --all --p-check``) and the rows hold the change of the headline numbers.
* ``convergence``: the flux measures (dip and azimuthal contrast at L = 10 µm, the transition L*)
  and the tip extension / aspect-ratio change at L = 20 µm (Φ = 15 and 5 µm) on coarse, medium
  and fine meshes, for case 1 and case 4.
* ``order``: the tip extension, aspect-ratio change and flattening indices of case 1 (L = 20 µm)
  and case 4 (L = 10 µm), Φ = 15 µm, at through-thickness orders p = 2..5 on the three meshes,
  beside the order the shell's rule picks (``default_order``).
* ``cap`` (issue 13): the O-grid cap against the polar lattice (``LungResolution(cap=...)``): mesh
  quality above the wall–top corner, and case 4 (L = 10 µm, coarse/medium/fine; L = 20 µm) and
  case 1 (L = 20 µm) at p = 4, both lattices, plus candidate coarse resolutions (O-grid).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "lung.json"


sys.path.insert(0, str(HERE))
from common import rss_mib  # noqa: E402


def cases(resolution: str, work: Path, resume: bool, p_check: bool = False) -> dict:
    from jaxmorph.scenarios.lung import run as lr
    from jaxmorph.scenarios.lung.geometry import LungGeometry
    from jaxmorph.scenarios.lung.model import LungParams

    def params(**geo):
        return LungParams(geometry=LungGeometry(**geo), resolution=resolution)

    plist = [params(case=c, L=L, thickness=t) for c in (1, 2, 3, 4) for t in (15.0, 5.0) for L in (10.0, 20.0, 30.0)]
    plist.append(params(L=20.0, **lr.FIG519))
    records, tr = lr.run_many(plist, work, resume=resume, plot=False, transitions=True, p_check=p_check)
    keep = [k for k in lr.SUMMARY_COLUMNS] + ["q_mean", "apical_fold_ratio", "min_thickness_ratio", "shell_nodes",
                                               "transport_cells", "at_p_plus_1"]
    rows = [{k: r.get(k) for k in keep} for r in records]
    from jaxmorph.scenarios.lung.verdicts import verdicts

    return dict(resolution=resolution, rows=rows, transitions=tr, p_check=p_check, verdicts=verdicts(records),
                peak_rss_mib=rss_mib())


def convergence(levels=("coarse", "medium", "fine"), case_list=(1, 4)) -> dict:
    from jaxmorph.scenarios.lung import run as lr
    from jaxmorph.scenarios.lung.geometry import LungGeometry
    from jaxmorph.scenarios.lung.model import LungParams
    from jaxmorph.scenarios.lung.pattern import classify_flux, flux_on_shell, transition_L

    rows = []
    for case in case_list:
        for lev in levels:
            g10 = LungGeometry(case=case, L=10.0)
            t0 = time.perf_counter()
            shell, q = flux_on_shell(g10, lev)
            fp = classify_flux(shell, q, g10)
            t_flux = time.perf_counter() - t0
            tr = transition_L(LungGeometry(case=case), lev)
            rec = lr.run_one(LungParams(geometry=LungGeometry(case=case, L=20.0), resolution=lev), None, plot=False)
            thin = lr.run_one(LungParams(geometry=LungGeometry(case=case, L=20.0, thickness=5.0), resolution=lev),
                              None, plot=False)
            rows.append(dict(case=case, level=lev, pattern_L10=fp.pattern, dip_L10=fp.dip,
                             contrast_L10=fp.azimuthal_contrast, L_star=tr["L_star"], below=tr["below"],
                             tip_extension_L20=rec.get("tip_extension_um"),
                             aspect_change_L20=rec.get("aspect_ratio_change"),
                             aspect_change_L20_phi5=thin.get("aspect_ratio_change"),
                             self_intersection_L20=rec.get("self_intersection") or thin.get("self_intersection"),
                             transport_nodes=rec.get("transport_nodes"),
                             shell_dofs=rec.get("shell_dofs"), seconds_transport=t_flux,
                             seconds_run_L20=rec.get("seconds"), newton_iterations=rec.get("newton_iterations"),
                             peak_rss_mib=rss_mib()))
            print(f"[bench] case {case} {lev}: L10 {fp.pattern} dip {fp.dip:.4f}, L* {tr['L_star']}, "
                  f"tip {rec.get('tip_extension_um')}, {rec.get('seconds'):.1f} s", flush=True)
    return dict(rows=rows)


def order(levels=("coarse", "medium", "fine"), orders=(2, 3, 4, 5), runs=((1, 20.0), (4, 10.0))) -> dict:
    from jaxmorph.scenarios.lung import run as lr
    from jaxmorph.scenarios.lung.geometry import LungGeometry
    from jaxmorph.scenarios.lung.meshes import epithelium_mesh
    from jaxmorph.scenarios.lung.model import LungParams
    from jaxmorph.shell import default_order

    rows = []
    for case, L in runs:
        g = LungGeometry(case=case, L=L)
        for lev in levels:
            rule = default_order(epithelium_mesh(g, lev))
            for p in orders:
                rec = lr.run_one(LungParams(geometry=g, resolution=lev, order=p), None, plot=False, say=lambda *_: None)
                rows.append(dict(case=case, L=L, level=lev, order=p, rule_order=rule, shell_dofs=rec.get("shell_dofs"),
                                 **{k: rec.get(k) for k in ("tip_extension_um", "aspect_ratio_change", "flattening_xz",
                                                            "flattening_xz_ref", "flattening_yz", "newton_iterations",
                                                            "seconds_mechanics", "status")}))
                print(f"[bench] case {case} L {L:g} {lev} p {p}: tip {rec.get('tip_extension_um')}, "
                      f"AR {rec.get('aspect_ratio_change')}, F {rec.get('flattening_xz')}, "
                      f"{rec.get('seconds_mechanics', float('nan')):.1f} s", flush=True)
    return dict(rows=rows, peak_rss_mib=rss_mib())


def _cap_quality(g, res) -> dict:
    """Mesh quality above the wall–top corner latitude: the shell's smallest triangle angle
    (vertices, deg) and largest vertex valence, the mesenchyme's smallest tet mean ratio over the
    basal corner ring."""
    import math

    import numpy as np

    from jaxmorph.mesh import cell_quality
    from jaxmorph.scenarios.lung.meshes import epithelium_mesh, roi_mesh

    sh, roi = epithelium_mesh(g, res), roi_mesh(g, res)
    P, c, X = np.asarray(sh.params), np.asarray(sh.cells), np.asarray(sh.points)
    top = ((P[:, 1] - g.tube_length) / g.cap >= g.psi_corner() - 1e-12)[c].all(axis=1)
    T = X[c[top, :3]]
    ang = min(float(np.degrees(np.arccos(np.clip(np.sum(a * b, -1) / np.linalg.norm(a, axis=-1)
                                                   / np.linalg.norm(b, axis=-1), -1, 1))).min())
              for a, b in ((T[:, (i + 1) % 3] - T[:, i], T[:, (i + 2) % 3] - T[:, i]) for i in range(3)))
    edges = np.unique(np.sort(np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]]), axis=1), axis=0)
    Y = np.asarray(roi.points)[np.asarray(roi.cells)[:, :4]]
    above = Y[..., 2].mean(axis=1) >= g.tube_length + g.cap * math.sin(g.psi_corner()) + g.thickness
    return dict(min_angle_deg=ang, max_valence=int(np.bincount(edges.ravel()).max()),
                min_tet_mean_ratio=float(cell_quality(roi)[above].min()))


#: the runs of the ``cap`` part: (case, L µm, resolution), each on both lattices
CAP_RUNS = [(4, 10.0, "coarse"), (4, 10.0, "medium"), (4, 10.0, "fine"), (1, 20.0, "coarse"), (1, 20.0, "fine"),
            (4, 20.0, "coarse"), (4, 20.0, "fine")]
#: candidate coarse resolutions (n_theta, n_tube, n_cap, n_rho; O-grid only), on case 4 at L = 10 and 20 µm
CAP_CANDIDATES = [(12, 4, 11, 6), (12, 4, 12, 6), (12, 4, 14, 6), (12, 4, 16, 6), (16, 4, 10, 6), (12, 6, 10, 6),
                  (12, 4, 10, 8)]


def cap(order_p: int = 4) -> dict:
    """Issue 13, the pole-free (O-grid) cap against the polar lattice: mesh quality, the tip
    extension and aspect-ratio change at p = 4 on coarse/medium/fine (the polar numbers are the
    "before"), and candidate coarse resolutions."""
    import os
    from dataclasses import replace

    from jaxmorph.scenarios.lung import run as lr
    from jaxmorph.scenarios.lung.geometry import RESOLUTIONS, LungGeometry, LungResolution
    from jaxmorph.scenarios.lung.model import LungParams

    quality = [dict(case=case, level=level, cap=kind, **_cap_quality(LungGeometry(case=case, L=10.0),
                                                                       replace(RESOLUTIONS[level], cap=kind)))
               for case in (1, 4) for level in ("coarse", "medium", "fine") for kind in ("polar", "ogrid")]
    runs = [(case, L, level, replace(RESOLUTIONS[level], cap=kind)) for case, L, level in CAP_RUNS
            for kind in ("polar", "ogrid")]
    runs += [(4, L, "candidate", LungResolution(*n)) for n in CAP_CANDIDATES for L in (10.0, 20.0)]
    rows = []
    for case, L, level, res in runs:
        rec = lr.run_one(LungParams(geometry=LungGeometry(case=case, L=L), resolution=res, order=order_p), None,
                         plot=False, say=lambda *_: None)
        n = [res.n_theta, res.n_tube, res.n_cap, res.n_rho]
        rows.append(dict(case=case, L=L, level=level, resolution=n, cap=res.cap, order=order_p, load=os.getloadavg()[0],
                         **{k: rec.get(k) for k in ("tip_extension_um", "aspect_ratio_change", "flattening_xz",
                                                    "flattening_yz", "shell_dofs", "transport_nodes",
                                                    "seconds_transport", "seconds_mechanics", "status")}))
        print(f"[bench] cap: case {case} L {L:g} {level} {n} {res.cap}: tip {rec.get('tip_extension_um')}, "
              f"AR {rec.get('aspect_ratio_change')}", flush=True)
    return dict(quality=quality, rows=rows, peak_rss_mib=rss_mib())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", action="append", choices=["cases", "convergence", "order", "cap"])
    ap.add_argument("--p-check", action="store_true", help="cases: every run also at p + 1")
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--work", default=None, help="run folder for the cases (default: a temporary one)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)

    sys.path.insert(0, str(HERE))
    import jaxmorph  # noqa: F401
    from common import run_parts
    from jaxmorph import compilation_cache

    compilation_cache.enable()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="jaxmorph_lung_"))
    fns = {"cases": lambda: cases(args.resolution, work, args.resume, args.p_check), "convergence": convergence,
           "order": order, "cap": cap}
    # the default run: the parts of lung.json (``cap`` writes its own file, see the module doc)
    run_parts(Path(args.out), {k: fns[k] for k in (args.part or ["cases", "convergence", "order"])}, args.resume,
              always=("cases",))
    return 0


if __name__ == "__main__":
    sys.exit(main())
