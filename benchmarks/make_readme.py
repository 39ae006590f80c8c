"""Regenerate the tables of benchmarks/README.md from benchmarks/results/*.json.

    python benchmarks/make_readme.py
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
R = HERE / "results"
START, END = "<!-- tables:start -->", "<!-- tables:end -->"


GRID = "lz=1.0:1.3:8,lr=0.8:1.0:8"


def load(name):
    p = R / name
    return json.loads(p.read_text()) if p.exists() else None


def fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def env_line(d):
    e = (d or {}).get("environment", {})
    return f"_jax {e.get('jax')}, numpy {e.get('numpy')}, {e.get('machine')}, {e.get('cpu_count')} cores_"


def main():
    parts = []
    d = load("fenicsx_compare.json")
    if d:
        rows = []
        for r in d["rows"]:
            jm, fx = r.get("jaxmorph", {}), r.get("fenicsx", {})
            jc = r.get("jaxmorph_cached", {})
            cfg = f"{r['jaxmorph_steps']}{' + predictor' if r.get('jaxmorph_predictor') else ''}"
            rows.append([r["problem"], r["dofs"], cfg, jm.get("newton_iterations"), jm.get("solve_s"),
                         jm.get("compile_s"), jm.get("peak_rss_mib"), jc.get("solve_s"), jc.get("compile_s"),
                         jc.get("peak_rss_mib"), fx.get("newton_iterations"), fx.get("solve_s"),
                         fx.get("peak_rss_mib"), r.get("ratio_solve_s"), r.get("ratio_s_per_iteration"),
                         r.get("ratio_peak_rss"), r.get("ratio_peak_rss_cached")])
        parts.append("### jaxmorph vs FEniCSx (same meshes, energy, tolerance; run back to back)\n\n"
                     "jm: no compilation cache (compile included in the peak); jm cached: the same run again from a "
                     "filled compilation cache. \"compile s\" / \"1st-solve extra s\": the first solve's time minus "
                     "the second's (compilation or loading, and the sparse solver's symbolic analysis).\n\n" + table(
            ["problem", "DOFs", "jm continuation", "jm Newton its", "jm solve s", "jm compile s", "jm peak MiB",
             "jm cached solve s", "jm cached 1st-solve extra s", "jm cached peak MiB",
             "FEniCSx its", "FEniCSx solve s", "FEniCSx peak MiB", "solve ratio", "s/iteration ratio",
             "memory ratio", "memory ratio (cached)"], rows) + "\n\n" + env_line(d))
    d = load("solve.json")
    if d:
        rows = [[r["problem"], r.get("dofs"), r.get("free_dofs"), r.get("solver"), r.get("newton_iterations"),
                 r.get("continuation_steps"), r.get("compile_s"), r.get("solve_s"), r.get("s_per_iteration"),
                 r.get("peak_rss_mib"), r.get("max_nodal_error", r.get("tip_displacement_mean"))]
                for r in d["rows"] if "error" not in r]
        parts.append("### Newton solves (tet4)\n\n" + table(
            ["problem", "DOFs", "free", "linear solver", "Newton its", "steps", "compile s", "solve s", "s/it",
             "peak MiB", "check (cube: max nodal error; beam: mean tip u)"], rows) + "\n\n" + env_line(d))
    d = load("overhead.json")
    if d:
        rows = [[r["case"], r["free_dofs"], r["solver"], r["iterations"], r["ms_per_iteration_median"],
                 r["ms_per_iteration_min"]] for r in d["rows"]]
        parts.append("### Per-iteration overhead at ~500 DOFs\n\n" + table(
            ["case", "free DOFs", "linear solver", "Newton its", "ms/iteration (median of 20)", "min"], rows)
            + "\n\n" + env_line(d))
    d = load("assembly.json")
    if d:
        rows = [[r["cell_type"], r["cells"], r["dofs"], r["energy_grad_s"], r["tangent_s"],
                 r["tangent_jax_hessian_s"], r["cells_per_s_energy_grad_tangent"]] for r in d["rows"]]
        parts.append("### Assembly throughput\n\n" + table(
            ["element", "cells", "DOFs", "energy+gradient s", "tangent s", "tangent via jax.hessian s",
             "cells/s (energy+gradient+tangent)"], rows) + "\n\n" + env_line(d))
    d = load("linear.json")
    if d:
        rows = []
        for r in d["results"]:
            if "factor_s" in r:
                rows.append([r.get("size"), r.get("ndof"), r["backend"], r.get("analysis_s"),
                             r.get("factor_min_s", r.get("factor_s")), r.get("solve_s"), r.get("residual"),
                             r.get("rss_increase_mb"), r.get("loadavg_1min_before")])
        parts.append("### Sparse direct solvers (one factorisation of the cube tangent)\n\n" + table(
            ["matrix", "DOFs", "backend", "analysis s", "factor s (min)", "solve s", "rel. residual", "RSS + MB",
             "load avg"],
            rows) + "\n\n" + env_line(d))
    d = load("large.json")
    if d:
        rows = []
        for r in sorted(d["rows"], key=lambda r: (r["n"], r["solver"])):
            if "error" in r:
                rows.append([r.get("dofs", 3 * (r["n"] + 1) ** 3), "–", r["solver"], "–", "–", "–", "–", "–", "–", "–",
                             r.get("peak_rss_mib_time_v"), r["error"].splitlines()[-1][:60], " ".join(r["loadavg_start"])])
                continue
            info = r.get("linear_solver_info", {})
            its = info.get("krylov_iterations")
            krylov = f"{sum(its)} ({max(its)})" if its else "–"
            rows.append([r["dofs"], r["free_dofs"], r["solver"], r["newton_iterations"],
                         f"{r['continuation_steps']} ({r['rejected_steps']})", krylov,
                         info.get("setup_seconds"), r["compile_s"], r["solve_s"], r["s_per_iteration"],
                         r["peak_rss_mib_time_v"], r["max_nodal_error"], " ".join(r["loadavg_start"])])
        parts.append("### Large meshes: AMG vs Pardiso (tet4 growth cube, `bench_large.py`)\n\n" + table(
            ["DOFs", "free", "linear solver", "Newton its", "steps (rejected)", "Krylov its (max/solve)", "AMG set-up s (last)",
             "compile s", "solve s", "s/it", "peak MiB (time -v)", "max nodal error", "load avg at start"],
            rows) + "\n\n" + env_line(d))
    d = load("inverse.json")
    if d:
        rows = []
        g = d.get("gradient")
        if g:
            rows.append(["jax.grad of the bending angle through the equilibrium",
                         f"forward {fmt(g['forward_s'])} s, forward + gradient {fmt(g['forward_plus_gradient_s'])} s",
                         f"extra {fmt(g['gradient_extra_ratio'])} × forward", "≤ 0.15×", g["load_average"][0]])
        lo, sw = d.get("loop"), d.get("sweep")
        if lo and sw:
            default = sw["default"]
            rows.append([f"64-point sweep `{GRID}`, default flags, whole command (cache filled)",
                         f"{fmt(default['seconds'])} s ({default['warm']}/{default['points']} path-followed, "
                         f"median {fmt(default['median_iterations'])} Newton its/point); loop of 64 cold "
                         f"metrics(θ): {fmt(lo['seconds'])} s",
                         f"loop / sweep = {fmt(lo['seconds'] / default['seconds'])}×", "≥ 3×", sw["load_average"][0]])
            rows.append(["same sweep, first run with an empty compilation cache",
                         f"{fmt(sw['default_first_run_empty_cache_s'])} s",
                         f"loop / sweep = {fmt(lo['seconds'] / sw['default_first_run_empty_cache_s'])}×", "–",
                         sw["load_average"][0]])
            w1, w2 = sw["workers1_threads1"], sw["workers2_threads1"]
            rows.append(["`--workers 2 --threads 1` vs `--workers 1 --threads 1`",
                         f"{fmt(w2['seconds'])} s vs {fmt(w1['seconds'])} s",
                         f"{fmt(sw['workers2_over_workers1_speedup'])}×", "≥ 1.7×", sw["load_average"][0]])
        f = d.get("fit")
        if f:
            a = f["after_compilation"]
            rows.append(["Gauss–Newton fit to (endoderm ratio, mesoderm ratio, bending angle) of λ* = "
                         + ", ".join(f"{v:g}" for v in f["truth"]),
                         f"{fmt(a['seconds'])} s after compilation ({fmt(f['first_run']['seconds'])} s first), "
                         f"{a['solver_calls']} solves, {a['steps']} steps ({a['stop']})",
                         f"max rel. error of λ {fmt(a['max_rel_error'])}", "≤ 15 s, 1e-6", f["load_average"][0]])
        se = d.get("sensitivity")
        if se:
            rows.append(["`jaxmorph sensitivity --scenario fig4.22` (3 params × 5 metrics)",
                         f"Jacobian {fmt(se['jacobian_s'])} s on a compiled forward of {fmt(se['compiled_forward_s'])} s",
                         f"(forward + Jacobian) / forward = {fmt(se['forward_plus_jacobian_over_forward'])}×",
                         "≤ 3×", se["load_average"][0]])
        be = d.get("beam")
        if be:
            rows.append([f"bilayer beam, {be['dofs']} DOFs, default `solve(problem)`",
                         f"{be['iterations']} Newton its, {be['continuation_steps']} steps, {fmt(be['solve_s'])} s",
                         f"{be['iterations']} its", "≤ 45", be["load_average"][0]])
        parts.append("### The inverse loop (coarse 3D stomach, 11,025 DOFs; `bench_inverse.py`)\n\n" + table(
            ["measure", "measured", "result", "goal", "load avg (1 min)"], rows) + "\n\n" + env_line(d))
    d = load("fit.json")
    if d and "recovery" in d:
        r = d["recovery"]
        rows = [["recovery from a finer-mesh shape", r["fit_dofs"], r["target_dofs"],
                 ", ".join(f"{v:.4f}" for v in r["lambda_fit"]), ", ".join(f"{v:.4f}" for v in r["lambda_true"]),
                 r["max_rel_error"], r["solver_calls"], r["seconds"]]]
        w = d.get("width_ratios")
        if w:
            rows.append(["width ratios 0.7 / 0.9", r["fit_dofs"], "–", ", ".join(f"{v:.4f}" for v in w["lambda_fit"]),
                         "–", w["max_abs_error"], w["solver_calls"], w["seconds"]])
        parts.append("### Fits (3D stomach, Gauss–Newton)\n\n" + table(
            ["fit", "fit DOFs", "target DOFs", "fitted (λR, λh, λz)", "true", "max rel. error (ratios: abs.)",
             "solver calls", "seconds"], rows) + "\n\n" + env_line(d))
    d = load("shape.json")
    if d and d.get("rows"):
        lt = d["lambda_true"]
        rows = [[r["case"], r["points"], ", ".join(f"{r['lambda_fit'][n]:.4f}" for n in lt),
                 ", ".join(f"{100 * r['rel_error'][n]:+.2f}" for n in lt), "yes" if r["converged"] else "NO",
                 r["stop"], r["solver_calls"], r["seconds"], r["target_to_model_rms"],
                 f"{r['transform']['rotation_degrees']:.2f}°" if r.get("transform") else "–",
                 f"{r['load_average'][0]:.1f}"] for r in d["rows"]]
        spread = d.get("density_spread")
        note = ("\n\nThe first row's seconds include compiling the model's programs; each later row compiles only "
                "its target's small distance program."
                + ("" if not spread else " Spread of λ/λ* over the three densities: "
                   + ", ".join(f"{n} {100 * v:.3f} %" for n, v in spread.items()) + "."))
        parts.append(f"### Shape targets (coarse 3D stomach; target made on the {d['target_resolution']} mesh, "
                     f"{d['target']['dofs']:,} DOFs, at λ* = ({', '.join(f'{v:g}' for v in lt.values())}); "
                     f"`bench_shape.py`)\n\n" + table(
            ["target and distance", "points", "fitted (λR, λh, λz)", "error %", "converged", "stop", "solves",
             "seconds", "RMS target → model", "fitted rotation (applied 4°)", "load"], rows) + note + "\n\n"
            + env_line(d))
    d = load("field.json")
    if d:
        blocks = []
        if d.get("gradient"):
            rows = [[r["field"], r["P"], r["gradient_s_median"], r["warm_solve_s_median"], r["ratio"],
                     f"{r['load']:.1f}"] for r in d["gradient"]]
            blocks.append("Adjoint gradient of a shape misfit (4,000 points) at a known equilibrium, against the warm "
                          "solve before it (medians of 5):\n\n" + table(
                              ["field", "P", "gradient s", "warm solve s", "gradient / solve", "load"], rows))
        if d.get("smooth"):
            rows = [[r["field"], r["rms_error"], r["max_error"], f"{r['within_3_std']}/{r['P']}",
                     "yes" if r["converged"] else "NO", r["solves"], r["seconds"], r["alpha"], r["sigma_estimated"],
                     r["informed"], f"{r['load']:.1f}"] for r in d["smooth"]]
            blocks.append(f"A smooth axial λz profile (1.1 + 0.125 cos πs) on the left wall, target made on the "
                          f"{d['target_resolution']} mesh, fitted on the {d['resolution']} one (errors against the "
                          f"profile's band means, or at the cell centroids):\n\n" + table(
                              ["field", "RMS error", "max error", "within 3 std", "converged", "solves", "seconds",
                               "weight α", "σ estimated (µm)", "informed directions", "load"], rows))
        b = d.get("bands")
        if b:
            rows = [[i, t, f, e, z] for i, (t, f, e, z) in enumerate(zip(b["true"], b["fitted"], b["error"],
                                                                        b["z_scores"]))]
            blocks.append(f"A piecewise-constant 8-band λz made on the {d['target_resolution']} mesh: RMS error "
                          f"{b['rms_error']:.4f}, {b['outside_3_std']} band(s) outside 3 std, {b['solves']} solves, "
                          f"{b['seconds']:.0f} s, σ estimated {b['sigma_estimated']:.3g} µm. The Laplace stds know "
                          f"only the noise σ estimated from the residual; the mesh difference between target and "
                          f"model is a correlated error they do not include (issue 25 is open on this):\n\n"
                          + table(["band", "true", "fitted", "error", "error / std"], rows))
        parts.append("### Growth fields (coarse 3D stomach, left:lz; `bench_field.py`)\n\n" + "\n\n".join(blocks)
                     + "\n\n" + env_line(d))
    d = load("stomach.json")
    if d and "convergence" in d:
        c = d["convergence"]
        rows = [[l["level"], l["dofs"], l["bending_angle_deg"], l["endoderm_ratio"], l["iterations"],
                 l["solve_seconds"], l["peak_rss_mib"]] for l in c["levels"]]
        parts.append("### Stomach fig4.22: mesh convergence of the bending angle (tet10)\n\n" + table(
            ["level", "DOFs", "bending angle °", "endoderm L/R", "Newton its", "solve s", "peak MiB"], rows)
            + "\n\n" + env_line(d))
        t = d["scenarios"]["table"]
        rows = [[r["scenario"], f"{r['lambda_R']:.4g}, {r['lambda_h']:.4g}, {r['lambda_z']:.4g}", r["bending_angle_deg"],
                 r["endoderm_ratio"], r["mesoderm_ratio"], r["model_bending"], r["thesis_bending"],
                 r["agrees_with_thesis"], r["iterations"], r["seconds"]] for r in t]
        parts.append(f"### Stomach: the thirteen scenarios ({d['scenarios']['resolution']} resolution)\n\n" + table(
            ["fig", "λR, λh, λz", "angle °", "endoderm L/R", "mesoderm L/R", "model", "thesis", "agrees",
             "Newton its", "s"], rows))
    d = load("lung.json")
    if d and "cases" in d:
        c = d["cases"]

        def pct(v):
            return None if v is None else f"{100 * v:+.2f}"

        def flat(r, plane):
            v = r.get(f"flattening_{plane}")
            return None if v is None else f"{v:.3f} ({r[f'flattening_{plane}_ref']:.3f})"

        def dp(v, nd=3):
            return None if v is None else f"{100 * v:+.{nd}f}"

        rows = [[r["name"], r.get("flux_pattern"), r.get("split_axis") or "–", f"{100 * r['flux_dip']:.1f}",
                 f"{100 * r['azimuthal_contrast']:.1f}", r.get("tip_extension_um"), pct(r.get("aspect_ratio_change")),
                 flat(r, "xz"), flat(r, "yz"),
                 None if r.get("lobe_depth_xz_um") is None else f"{max(r['lobe_depth_xz_um'], r['lobe_depth_yz_um']):.2f}",
                 r.get("order"), dp(r.get("p_change_tip")), dp(r.get("p_change_aspect")),
                 None if r.get("p_change_flattening_xz") is None else f"{r['p_change_flattening_xz']:+.5f}",
                 "YES" if r.get("self_intersection") else "no", r.get("newton_iterations"), r.get("transport_nodes"),
                 r.get("shell_dofs"), r.get("seconds_transport"), r.get("seconds_mechanics"),
                 (r.get("at_p_plus_1") or {}).get("seconds"), r.get("seconds")]
                for r in c["rows"]]
        parts.append(f"### Lung bud: every case ({c['resolution']} meshes; `jaxmorph lung --all"
                     f"{' --p-check' if c.get('p_check') else ''}`)\n\n" + table(
            ["run", "flux pattern", "split along", "dip %", "azimuthal contrast %", "tip extension µm",
             "aspect-ratio change %", "F xz (undeformed)", "F yz (undeformed)", "lobe depth µm", "p",
             "p→p+1 tip %", "p→p+1 ΔAR %", "p→p+1 F xz", "self-intersection", "Newton its",
             "transport nodes (tet10)", "shell DOFs", "transport s", "mechanics s", "p+1 s", "total s"], rows)
            + "\n\n" + env_line(d))
        if c.get("verdicts"):
            rows = [[v["figure"], v["case"], v["thesis"], v["jaxmorph"], "yes" if v["agrees"] else "NO"]
                    for v in c["verdicts"]]
            parts.append("### Lung bud: the thesis's verdicts (from the rows above; "
                         "`jaxmorph/scenarios/lung/verdicts.py`)\n\n"
                         + table(["figure", "case", "the thesis", "jaxmorph", "agrees"], rows))
        rows = [[k, t.get("L_star"), t.get("below"), t.get("above")] for k, t in c["transitions"].items()]
        parts.append("### Lung bud: the pleural distance L* where the single hot spot splits\n\n" + table(
            ["case, Φ", "L* µm (dip > 1 % below)", "pattern below L*", "above"], rows))
    if d and "convergence" in d:
        rows = [[r["case"], r["level"], r["transport_nodes"], r["shell_dofs"], r["pattern_L10"], f"{100 * r['dip_L10']:.2f}",
                 f"{100 * r['contrast_L10']:.2f}", r["L_star"], r["tip_extension_L20"],
                 None if r["aspect_change_L20"] is None else f"{100 * r['aspect_change_L20']:+.3f}",
                 None if r.get("aspect_change_L20_phi5") is None else f"{100 * r['aspect_change_L20_phi5']:+.3f}",
                 "YES" if r.get("self_intersection_L20") else "no", r["newton_iterations"], r["seconds_transport"], r["seconds_run_L20"], r["peak_rss_mib"]]
                for r in d["convergence"]["rows"]]
        p2 = "" if "order" in d["convergence"]["rows"][0] else "; p = 2, before the thickness rule"
        parts.append(f"### Lung bud: mesh convergence (Φ = 15 µm unless noted{p2})\n\n" + table(
            ["case", "mesh", "transport nodes", "shell DOFs", "pattern at L = 10", "dip % (L = 10)",
             "azimuthal contrast % (L = 10)", "L* µm", "tip extension µm (L = 20)", "aspect change % (L = 20)",
             "aspect change % (L = 20, Φ = 5)", "self-intersection", "Newton its", "transport s (L = 10)", "run s (L = 20)", "peak MiB"], rows))
    if d and "order" in d:
        def num(v, spec):
            return None if v is None else format(v, spec)

        rows = [[r["case"], r["L"], r["level"], r["order"], r["rule_order"], r["shell_dofs"],
                 num(r["tip_extension_um"], ".4f"), num(None if r["aspect_ratio_change"] is None
                                                        else 100 * r["aspect_ratio_change"], "+.3f"),
                 num(r["flattening_xz"], ".4f"), num(r["flattening_yz"], ".4f"), r["newton_iterations"],
                 r["seconds_mechanics"]] for r in d["order"]["rows"]]
        parts.append("### Lung bud: through-thickness order p and mesh (Φ = 15 µm)\n\n" + table(
            ["case", "L µm", "mesh", "p", "p of the rule", "shell DOFs", "tip extension µm", "aspect change %",
             "F xz", "F yz", "Newton its", "mechanics s"], rows))
    text = (HERE / "README.md").read_text()
    i, j = text.index(START) + len(START), text.index(END)
    (HERE / "README.md").write_text(text[:i] + "\n\n" + "\n\n".join(parts) + "\n\n" + text[j:])


if __name__ == "__main__":
    main()
