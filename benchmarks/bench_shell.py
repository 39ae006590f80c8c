"""The thick shell's verification numbers: exact cases (with refinement), the shell obstacle course
for both in-plane rules and several meshes, and the comparison with P2 tetrahedra.

    python benchmarks/bench_shell.py             # everything, writes benchmarks/results/shell.json
    python benchmarks/bench_shell.py --only obstacle solid

The JSON is rewritten atomically after every case, so a killed run keeps what finished. The case
code is the test suite's own (``tests/test_shell.py``): these are the numbers the tests assert.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

OUT = HERE / "results" / "shell.json"


def _strip(records):
    from test_shell import _strip_arc

    prev = None
    for n in (4, 8, 16, 32):
        t0 = time.perf_counter()
        r = _strip_arc(n)
        rec = dict(case="strip_to_arc", n_along=n, seconds=time.perf_counter() - t0, radius_error=r["radius_error"],
                   tip_error_over_L=r["tip_error"], energy=r["energy"], energy_over_muV=r["energy"] / r["muV"],
                   energy_ratio_to_previous=None if prev is None else prev / r["energy"], converged=r["converged"],
                   tolerances=dict(radius_error=2e-3, tip_error_over_L=1e-3, energy_ratio=8.0, at_n=16))
        prev = r["energy"]
        records.append(rec)
        yield rec


def _bilayer(records):
    import jax.numpy as jnp
    import numpy as np

    from jaxmorph.materials import NeoHookean
    from jaxmorph.shell import fix, shell_problem, strip, symmetry_plane
    from jaxmorph.solve import linear_response, solve
    from test_shell import _timoshenko

    H, L, de = 0.05, 1.0, 1e-3
    for m, n in ((1.0, 1.0), (0.5, 2.0), (2.0, 0.5)):
        for order in (2, 3):
            t0 = time.perf_counter()
            zi = -1.0 + 2.0 * m / (1.0 + m)
            mesh = strip(L / 2, 0.05, 10, 1, H)
            o = mesh.nearest_node((0.0, 0.0, 0.0))
            bcs = [symmetry_plane("xmin", 0), symmetry_plane("ymin", 1), fix([o], 0, 2)]
            st = lambda X, z, l: np.stack(np.broadcast_arrays(1.0, np.where(l == 0, 1 + de, 1.0)[None, None, :], 1.0),
                                          -1) * np.ones(X.shape[:-1] + (1,))
            p = shell_problem(mesh, [NeoHookean.from_E_nu(n, 0.0), NeoHookean.from_E_nu(1.0, 0.0)], bcs, order=order,
                              layers=[zi], axis=(1.0, 0.0, 0.0), stretches=st)
            r = solve(p, steps=1)
            x = np.asarray(p.surface(jnp.asarray(r.u_free)))
            sel = mesh.points[:, 0] <= L / 2 - 2 * H + 1e-12
            A = np.column_stack([2 * x[sel, 0], 2 * x[sel, 2], np.ones(sel.sum())])
            c = np.linalg.lstsq(A, x[sel, 0] ** 2 + x[sel, 2] ** 2, rcond=None)[0]
            k = 1.0 / np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
            d = np.asarray(p.full_displacement(linear_response(p)))
            Ap = np.column_stack([np.ones(sel.sum()), mesh.points[sel, 0] ** 2])
            kl = abs(2 * np.linalg.lstsq(Ap, d[sel, 2], rcond=None)[0][1])
            ke = _timoshenko(m, n, H, de)
            rec = dict(case="timoshenko_bilayer", m=m, n=n, order=order, kappa_exact=ke, kappa_finite_strain=k,
                       rel_error_finite_strain=abs(k - ke) / ke, kappa_linearised=kl,
                       rel_error_linearised=abs(kl - ke) / ke, tolerance=1e-3, seconds=time.perf_counter() - t0)
            records.append(rec)
            yield rec


def _obstacle(records):
    from jaxmorph.scenarios import shells as sp
    from jaxmorph.solve import linear_response

    cases = [("scordelis_lo", sp.scordelis_lo_problem, 0.3024, 0.02, (4, 8, 16, 32)),
             ("pinched_cylinder", sp.pinched_cylinder_problem, 1.8248e-5, 0.05, (8, 16, 32)),
             ("pinched_hemisphere", sp.pinched_hemisphere_problem, 0.0924, 0.05, (8, 16, 32))]
    for name, make, ref, tol, sizes in cases:
        for plane in ("full", "reduced"):
            for n in sizes:
                t0 = time.perf_counter()
                _, p, measure = make(n, plane=plane)
                t1 = time.perf_counter()
                v = measure(linear_response(p))
                rec = dict(case=name, plane=plane, n_per_side=n, order=p.order, dofs=p.n_free, value=v, reference=ref,
                           normalised=v / ref, rel_error=abs(v - ref) / ref, tolerance=tol,
                           setup_seconds=t1 - t0, solve_seconds=time.perf_counter() - t1)
                records.append(rec)
                yield rec


def _solid(records):
    from test_shell import thick_tube_comparison

    for thickness in (0.25, 0.5):
        for order in (2, 3, 4):
            t0 = time.perf_counter()
            r = thick_tube_comparison(order, thickness=thickness)
            rec = dict(case="shell_vs_tet10", thickness_over_radius=thickness, order=order, n_plane=8, n_layers=4,
                       rel_max_displacement_difference=r["error"], max_displacement=r["max_displacement"],
                       shell_dofs=r["shell_dofs"], solid_dofs=r["solid_dofs"], converged=r["converged"],
                       tolerance=0.01, seconds=time.perf_counter() - t0)
            records.append(rec)
            yield rec


CASES = dict(strip=_strip, bilayer=_bilayer, obstacle=_obstacle, solid=_solid)


def main(argv=None):
    from jaxmorph.io.records import atomic_write_json, environment

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=sorted(CASES), default=None)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    records: list[dict] = []
    doc = dict(environment=environment(), records=records)
    for name in args.only or list(CASES):
        for rec in CASES[name](records):
            print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in rec.items()}, flush=True)
            atomic_write_json(args.out, doc)
    atomic_write_json(args.out, doc)


if __name__ == "__main__":
    main()
