"""``jaxmorph lung``: run the lung-bud experiments, write fields, figures and the summary table.

One run = (case, L, Φ): transport on the ROI, flux pattern, flux-driven growth of the epithelial
shell, equilibrium, measures (tip extension, top-view aspect-ratio change, the tip's flattening
index and lobe depth from :mod:`~jaxmorph.scenarios.lung.shape`, self-intersection); with
``p_check``, the same measures again at the next through-thickness order p + 1.
Each run writes ``<out>/<name>/result.json`` last (atomically); ``--resume`` skips runs whose
result exists with the same inputs. The summary (``summary.json``/``summary.csv``) is rewritten
atomically after every run, so a killed sweep loses at most the run in progress.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxmorph.errors import ConvergenceError, MeshError, ParameterError
from jaxmorph.io.records import NUMBER
from jaxmorph.scenarios.lung.geometry import LungGeometry
from jaxmorph.scenarios.lung.model import LungModel, LungParams
from jaxmorph.scenarios.lung.pattern import RING_TOL, SINGLE_TOL, classify_flux, flux_on_shell, transition_L
from jaxmorph.scenarios.lung.shape import tip_shape
from jaxmorph.scenarios.lung.verdicts import format_verdicts, verdicts
from jaxmorph.study import Column, Study, Table, Task, csv_text, sayer

__all__ = ["run_name", "run_one", "run_many", "format_table", "SUMMARY_COLUMNS", "FIG519"]

#: thesis Fig. 5.19: cross-section axes 40 µm × 20 µm with Φ = 15 µm "converges but self-intersects";
#: read here as the *midsurface* axes (see LungGeometry.axes_of), case 3 (elliptical in circular ROI)
FIG519 = dict(case=3, thickness=15.0, lumen_elliptical=(20.0, 10.0), axes_of="mid")

SUMMARY_COLUMNS = ["name", "case", "L_um", "thickness_um", "axes_of", "flux_pattern", "flux_dip", "azimuthal_contrast",
                   "split_axis", "spot_angle_deg", "q_tip", "q_max", "tip_extension_um", "aspect_ratio_change",
                   "flattening_xz", "flattening_xz_ref", "flattening_yz", "flattening_yz_ref", "shoulder_deg_xz",
                   "shoulder_deg_yz", "lobe_depth_xz_um", "lobe_depth_yz_um", "order", "p_change_tip",
                   "p_change_aspect", "p_change_flattening_xz", "p_change_flattening_yz", "self_intersection", "self_intersection_kinds", "max_stretch", "newton_iterations",
                   "seconds_transport", "seconds_mechanics", "seconds", "transport_nodes", "shell_dofs", "status"]


def run_name(geom: LungGeometry) -> str:
    tag = "" if geom.axes_of == "apical" else "_mid"
    return f"case{geom.case}_L{geom.L:g}_phi{geom.thickness:g}{tag}"


def _write_vtu(path: Path, points, cells, point_data: dict, cell_data: dict | None = None, cell_type="triangle6"):
    """Atomic VTU of one cell block (meshio)."""
    import meshio

    from jaxmorph.io import write_meshio

    m = meshio.Mesh(np.asarray(points, float), [(cell_type, np.asarray(cells))],
                    point_data={k: np.asarray(v, float) for k, v in point_data.items()},
                    cell_data={k: [np.asarray(v)] for k, v in (cell_data or {}).items()},
                    field_data={"units:length:um": np.array([0, 0])})
    write_meshio(path, m)


def _shell_vtu(path: Path, prob, u, q, lam_nodes):
    """Apical, mid and basal surfaces of the shell in one file (cell data ``surface`` = ζ)."""
    n = prob.n_points
    pts, disp, cells, zs = [], [], [], []
    for k, z in enumerate((-1.0, 0.0, 1.0)):
        X = np.asarray(prob.reference_surface(z))
        x = np.asarray(prob.surface(u, z))
        pts.append(X)
        disp.append(x - X)
        cells.append(np.asarray(prob.cells) + k * n)
        zs.append(np.full(prob.n_cells, z))
    _write_vtu(path, np.vstack(pts), np.vstack(cells),
               {"displacement": np.vstack(disp), "flux": np.tile(q, 3), "growth_stretch": np.tile(lam_nodes, 3)},
               {"surface": np.concatenate(zs)})


def _reference_curves(shell, g: LungGeometry) -> list[np.ndarray]:
    """Reference midsurface polylines for the figures: the x and y meridians (mirrored through
    the pole) and the cap's base ring (mirrored)."""
    P = np.asarray(shell.params)
    X = np.asarray(shell.points)
    flip = np.array([1.0, -1.0, 1.0])
    curves = []
    for th_a, th_b in ((0.0, np.pi), (np.pi / 2, np.pi / 2)):
        a = np.nonzero(np.isclose(P[:, 0], th_a))[0]
        b = np.nonzero(np.isclose(P[:, 0], th_b))[0]
        pole = shell.node_sets["pole"]
        A = X[np.concatenate([a[np.argsort(P[a, 1])], pole])]
        B = X[b[np.argsort(-P[b, 1])]] * (flip if th_b == th_a else 1.0)
        curves.append(np.vstack([A, B]))
    ring = np.nonzero(np.isclose(P[:, 1], g.tube_length))[0]
    ring = X[ring[np.argsort(P[ring, 0])]]
    curves.append(np.vstack([ring, (ring * flip)[::-1]]))
    return curves


#: what a previous run's result.json must hold to be reused by ``--resume`` (the summary table is
#: built from these); one that lacks any (a truncated or foreign file) is run again
RESUME_KEYS = {"name": str, "inputs": dict, "status": str, "flux_pattern": str, "flux_dip": NUMBER,
               "azimuthal_contrast": NUMBER, "seconds": NUMBER}


def ran(rec: dict) -> bool:
    """Whether a run's record counts as done: its ``status`` is not a failure (a self-intersecting
    reference body, whose mechanics is not run, is a finished result)."""
    return not str(rec.get("status", "failed")).startswith("failed")


def check_growth(params: LungParams, q, name: str = "") -> None:
    """Refuse a growth law whose stretch λ = 1 + β w(ζ) q/q_ref (0 ≤ w ≤ 1) reaches 0 or below
    at a shell node, given the flux ``q`` there (ParameterError naming β and its admissible range).
    The flux is known only after the transport solve, so this runs between it and the mechanics."""
    qn = np.asarray(q, dtype=float) / params.reference_flux
    b = float(params.beta)
    lam_min = 1.0 + min(0.0, b * float(qn.min()), b * float(qn.max()))
    if lam_min <= 0:
        lo = -1.0 / float(qn.max()) if qn.max() > 0 else -np.inf
        hi = -1.0 / float(qn.min()) if qn.min() < 0 else np.inf
        where = f"{name}: " if name else ""
        raise ParameterError(f"lung {where}--beta {b:g} makes the growth stretch λ = 1 + β q/q_ref reach "
                             f"{lam_min:.3g} ≤ 0 (q/q_ref spans {qn.min():.3g} … {qn.max():.3g} on this geometry); "
                             f"β must lie in ({lo:.3g}, {hi:.3g})")


def headline(model: LungModel, u) -> dict:
    """The measures a run reports of its equilibrium ``u`` (free DOFs): tip extension (µm),
    aspect-ratio change and :func:`~jaxmorph.scenarios.lung.shape.tip_shape`."""
    return dict(tip_extension_um=float(model.tip_extension(u)), aspect_ratio_change=float(model.aspect_change(u)),
                **tip_shape(model, u))


#: below this |aspect-ratio change| (a fraction) its relative change from p to p + 1 is not
#: reported: the axisymmetric case 1 has none to converge (round-off ~1e-7)
ASPECT_FLOOR = 1e-4


def p_change(at_p: dict, at_p1: dict) -> dict:
    """How the headline numbers move from p to p + 1: relative for the tip extension and the
    aspect-ratio change (None where |ΔAR| < :data:`ASPECT_FLOOR`), absolute for the flattening
    indices (dimensionless already)."""
    ar = at_p["aspect_ratio_change"]
    return dict(p_change_tip=(at_p1["tip_extension_um"] - at_p["tip_extension_um"]) / abs(at_p["tip_extension_um"]),
                p_change_aspect=None if abs(ar) < ASPECT_FLOOR else (at_p1["aspect_ratio_change"] - ar) / abs(ar),
                p_change_flattening_xz=at_p1["flattening_xz"] - at_p["flattening_xz"],
                p_change_flattening_yz=at_p1["flattening_yz"] - at_p["flattening_yz"])


def run_one(params: LungParams, out_dir=None, plot: bool = True, say=print, p_check: bool = False) -> dict:
    """One (case, L, Φ) run; returns its record (see :data:`SUMMARY_COLUMNS`). With ``p_check``
    the shell is solved again at order p + 1 and the record holds the headline numbers there
    (``at_p_plus_1``) and their change (:func:`p_change`)."""
    from jaxmorph.io import atomic_write_json
    from jaxmorph.metrics import SelfIntersectionWarning, shell_self_intersection, surfaces_self_intersection

    g = params.geometry
    name = run_name(g)
    rec = {"name": name, "case": g.case, "L_um": g.L, "thickness_um": g.thickness, "axes_of": g.axes_of,
           "inputs": run_inputs(params, p_check), "status": "ok"}
    tic = time.perf_counter()
    if out_dir is not None:
        from jaxmorph.io import prepare_output_dir

        prepare_output_dir(out_dir)  # before the solves, not after them
    out = None if out_dir is None else Path(out_dir) / name

    # transport (independent of the shell: runs even where the shell body is invalid)
    t0 = time.perf_counter()
    shell_mesh, q = flux_on_shell(g, params.resolution, params.D, params.k)
    check_growth(params, q, name)  # a β that makes λ ≤ 0 is refused here, before the shell is built
    q = q / params.k  # report in units of the pleural production
    fp = classify_flux(shell_mesh, q, g)
    rec.update(flux_pattern=fp.pattern, flux_dip=fp.dip, azimuthal_contrast=fp.azimuthal_contrast,
               split_axis=fp.axis, spot_angle_deg=fp.spot_latitude_deg, q_tip=fp.q_tip, q_max=fp.q_max,
               q_mean=fp.q_mean, seconds_transport=time.perf_counter() - t0)
    if out is not None:
        basal = shell_mesh.surface_points(1.0)
        _write_vtu(out / "flux.vtu", basal, shell_mesh.cells, {"flux": q})
        if plot:
            from jaxmorph.plot.lung import plot_flux_map

            plot_flux_map(shell_mesh, q, out / "flux.png", f"{g.info.label}, L = {g.L:g} µm, Φ = {g.thickness:g} µm",
                          g, fp)

    # reference body: does the apical surface fold over itself before any growth? (Fig. 5.19)
    P = np.asarray(shell_mesh.params)
    ref_rep = surfaces_self_intersection(g.surface(P, -1.0), g.surface(P, 1.0), np.asarray(shell_mesh.cells),
                                         mirror_planes=[(1, 0.0)], warn=False)
    rec["apical_fold_ratio"] = g.apical_fold_ratio()
    if ref_rep.intersects:
        msg = (f"{name}: the reference shell already self-intersects ({ref_rep}); apical fold ratio "
               f"Φ/2·κ_max = {g.apical_fold_ratio():.2f} ≥ 1: half the thickness exceeds the smallest radius "
               f"of curvature of the midsurface")
        warnings.warn(msg, SelfIntersectionWarning, stacklevel=2)
        say(f"[lung] WARNING {msg}")
        rec.update(self_intersection=True, self_intersection_kinds=ref_rep.n_pairs, intersection_state="reference",
                   status="self-intersecting reference body: mechanics not run (det J0 <= 0 inside the shell)")
        rec["seconds"] = time.perf_counter() - tic
        if out is not None:
            atomic_write_json(out / "result.json", rec)
        return rec

    # mechanics
    t0 = time.perf_counter()
    try:
        model = LungModel(params)
        rec.update(model.sizes())
        prob, res = model.solve()
    except (ConvergenceError, MeshError) as exc:
        rec.update(status=f"failed: {exc}", seconds=time.perf_counter() - tic)
        if out is not None:
            atomic_write_json(out / "result.json", rec)
        return rec
    u = res.u_free
    import jax.numpy as jnp

    uj = jnp.asarray(u)
    lam = np.asarray(prob.growth.stretches)
    q_nodes = np.asarray(model.flux(params.D, params.k)) / params.reference_flux
    lam_nodes = 1.0 + params.beta * q_nodes
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SelfIntersectionWarning)
        rep = shell_self_intersection(prob, uj, mirror_planes=[(1, 0.0)], warn=False)
    rec.update(headline(model, uj), self_intersection=bool(rep.intersects), self_intersection_kinds=rep.n_pairs,
               intersection_state="deformed", min_thickness_ratio=rep.min_thickness_ratio,
               max_stretch=float(lam.max()), min_stretch=float(lam.min()),
               newton_iterations=int(sum(s.iterations for s in res.steps)), energy=float(res.energy),
               seconds_mechanics=time.perf_counter() - t0)
    if p_check:
        status = _p_check(params, model, rec)
        if status is not None:
            rec["status"] = status
    if rep.intersects:
        msg = f"{name}: the deformed shell self-intersects ({rep})"
        warnings.warn(msg, SelfIntersectionWarning, stacklevel=2)
        say(f"[lung] WARNING {msg}")
    if out is not None:
        _shell_vtu(out / "shell.vtu", prob, uj, q_nodes, lam_nodes)
        _write_vtu(out / "transport.vtu", model.roi.points, model.roi.cells,
                   {"concentration": np.asarray(model.concentration(params.D, params.k))}, cell_type="tetra10")
        if plot:
            from jaxmorph.plot.lung import plot_shell

            plot_shell(prob.reference_surface(0.0), prob.surface(uj, 0.0), prob.cells, lam_nodes, out / "shell.png",
                       f"{g.info.label}, L = {g.L:g} µm, Φ = {g.thickness:g} µm, β = {params.beta:g}: tip "
                       f"{rec['tip_extension_um']:+.2f} µm, aspect ratio {100 * rec['aspect_ratio_change']:+.1f} %",
                       ref_curves=_reference_curves(model.shell_mesh, g))
    rec["seconds"] = time.perf_counter() - tic
    if out is not None:
        atomic_write_json(out / "result.json", rec)
    return rec


def run_inputs(params: LungParams, p_check: bool = False) -> dict:
    """The inputs that decide whether ``--resume`` may reuse a run (the p-check adds a solve)."""
    return dict(params.to_dict(), p_check=True) if p_check else params.to_dict()


def _p_check(params: LungParams, model: LungModel, rec: dict) -> str | None:
    """Solve again at p + 1 and add ``at_p_plus_1`` and the :func:`p_change` entries to ``rec``;
    returns a failure status if that solve does not converge (the p result is kept)."""
    import jax.numpy as jnp

    t0 = time.perf_counter()
    try:
        m1 = LungModel(replace(params, order=model.order + 1))
        _, res1 = m1.solve()
    except ConvergenceError as exc:
        return f"failed: p-check at order {model.order + 1}: {exc}"
    at1 = headline(m1, jnp.asarray(res1.u_free))
    rec["at_p_plus_1"] = dict(at1, order=m1.order, shell_dofs=m1.base_problem.n_free,
                              seconds=time.perf_counter() - t0)
    rec.update(p_change(rec, at1))
    return None


def _cell(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return ";".join(f"{k}={n}" for k, n in v.items() if n)
    return v


def summary_csv(records: list[dict]) -> str:
    return csv_text(records, SUMMARY_COLUMNS, _cell)


def _opt(key: str, fmt):
    """A cell that is "-" where the record lacks ``key`` (mechanics not run)."""
    return lambda r: "-" if r.get(key) is None else fmt(r[key])


def _pair(r: dict, key: str) -> str:
    """"F/F_ref" of a flattening index, "-" where the mechanics did not run."""
    if r.get(key) is None:
        return "-"
    return f"{r[key]:.3f}/{r[key + '_ref']:.3f}"


TABLE = Table([
    Column("run", 22, lambda r: r["name"], left=True),
    Column("pattern", 12, lambda r: r.get("flux_pattern", "?"), left=True),
    Column("dip%", 5, lambda r: f"{100 * r.get('flux_dip', float('nan')):.1f}"),
    Column("azim%", 6, lambda r: f"{100 * r.get('azimuthal_contrast', float('nan')):.1f}"),
    Column("tip µm", 7, _opt("tip_extension_um", lambda v: f"{v:+.2f}")),
    Column("ΔAR%", 6, _opt("aspect_ratio_change", lambda v: f"{100 * v:+.2f}")),
    Column("F xz/ref", 11, lambda r: _pair(r, "flattening_xz")),
    Column("F yz/ref", 11, lambda r: _pair(r, "flattening_yz")),
    Column("lobe µm", 7, lambda r: "-" if r.get("lobe_depth_xz_um") is None
           else f"{max(r['lobe_depth_xz_um'], r['lobe_depth_yz_um']):.2f}"),
    Column("p", 2, _opt("order", str)),
    Column("p+1: tip%", 9, _opt("p_change_tip", lambda v: f"{100 * v:+.3f}")),
    Column("ΔAR%", 6, _opt("p_change_aspect", lambda v: f"{100 * v:+.2f}")),
    Column("self-int", 8, lambda r: "YES" if r.get("self_intersection") else "no"),
    Column("it", 3, _opt("newton_iterations", str)),
    Column("s", 6, lambda r: f"{r.get('seconds', float('nan')):.1f}"),
])


def format_table(records: list[dict], transitions: dict | None = None) -> str:
    """The fixed-width table the command prints: a row per run (and its status where it is not
    "ok"), then the L at which each case's flux pattern changes, then the thesis's verdicts the
    runs cover (:mod:`~jaxmorph.scenarios.lung.verdicts`)."""
    lines = TABLE.header()
    for r in records:
        lines.append(TABLE.row(r))
        if r.get("status") != "ok":
            lines.append(f"{'':<22} {r['status'][:100]}")
    if transitions:
        lines.append("")
        lines.append("pattern change with L (dip > 1 % below L*):")
        for key, tr in transitions.items():
            Ls = "no change in range" if tr["L_star"] is None else f"L* = {tr['L_star']:.2f} µm"
            lines.append(f"  {key}: {Ls}; below: {tr['below']}, above: {tr['above']}")
    rows = verdicts(records)
    if rows:
        lines += ["", "thesis verdicts (F = flattening index of the tip, F_ref undeformed):", format_verdicts(rows)]
    return "\n".join(lines)


def write_summary(out_dir: Path, records: list[dict], transitions: dict | None = None) -> None:
    from jaxmorph.io import atomic_write_json, atomic_write_text

    atomic_write_json(Path(out_dir) / "summary.json",
                      dict(single_tol=SINGLE_TOL, ring_tol=RING_TOL, records=records, transitions=transitions or {},
                           verdicts=verdicts(records)))
    atomic_write_text(Path(out_dir) / "summary.csv", summary_csv(records))


def run_many(param_list: Sequence[LungParams], out_dir, resume: bool = False, plot: bool = True, say=print,
             transitions: bool = False, p_check: bool = False) -> tuple[list[dict], dict]:
    """Run several (case, L, Φ) combinations; summary after each. With ``transitions``, also the
    pleural distance L* at which each case's flux pattern changes (transport only, bisection);
    with ``p_check``, every run also at order p + 1 (:func:`run_one`)."""
    from jaxmorph.io import prepare_output_dir

    out_dir = prepare_output_dir(out_dir)  # before any transport or shell is built
    say = sayer(say)
    study = Study("lung", out_dir, resume, RESUME_KEYS, say=say, ok_of=ran)
    tasks = [Task(run_name(p.geometry), run_inputs(p, p_check), p) for p in param_list]

    def run_task(task: Task) -> dict:
        # p_check passed only when set: run_one stand-ins (tests, other studies) keep the old signature
        rec = run_one(task.item, out_dir, plot=plot, say=say, **({"p_check": True} if p_check else {}))
        tip = rec.get("tip_extension_um")
        F = rec.get("flattening_xz")
        say(f"[lung]   {rec['flux_pattern']}, tip {'-' if tip is None else f'{tip:+.2f} µm'}, "
            + ("" if F is None else f"F xz {F:.3f} (ref {rec['flattening_xz_ref']:.3f}), p = {rec['order']}, ")
            + f"self-intersection {'YES' if rec.get('self_intersection') else 'no'}, {rec['seconds']:.1f} s"
            + ("" if rec["status"] == "ok" else f" ({rec['status'][:80]})"))
        return rec

    records = [r.values for r in study.run(tasks, run_task, lambda recs: write_summary(out_dir, [r.values for r in recs]))]
    tr = {}
    if transitions:
        tr = _transitions(param_list, out_dir, resume, say)
        write_summary(out_dir, records, tr)
    return records, tr


def _transitions(param_list: Sequence[LungParams], out_dir: Path, resume: bool, say) -> dict:
    """The L* of each (case, Φ) of ``param_list``, reused from the previous summary with ``resume``."""
    from jaxmorph.io import read_json_record

    old_tr = {}
    if resume and (out_dir / "summary.json").exists():
        summ, why = read_json_record(out_dir / "summary.json", {"transitions": dict})
        if summ is None:
            say(f"[lung] previous summary unusable ({why}); pattern transitions computed again")
        else:
            old_tr = {k: v for k, v in summ["transitions"].items()
                      if isinstance(v, dict) and {"L_star", "below", "above", "inputs"} <= v.keys()}
    tr = {}
    for p in param_list:
        g = p.geometry
        key = f"case{g.case}_phi{g.thickness:g}{'' if g.axes_of == 'apical' else '_mid'}"
        if key in tr:
            continue
        inputs = json.loads(json.dumps(dict(geometry={k: v for k, v in g.to_dict().items()
                                                      if k not in ("L", "height", "tip_z")},
                                            resolution=p.resolution if isinstance(p.resolution, str)
                                            else vars(p.resolution))))
        if key in old_tr and old_tr[key].get("inputs") == inputs:
            say(f"[lung] pattern transition for {key}: done already (resume)")
            tr[key] = old_tr[key]
            continue
        say(f"[lung] pattern transition in L for {key} (transport only) ...")
        tr[key] = dict(transition_L(g, p.resolution), inputs=inputs)
    return tr
