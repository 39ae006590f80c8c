"""Iterated flux-driven growth of the lung bud (beyond the thesis): ``jaxmorph lung --growth-steps N``.

The thesis grows the epithelium once, on the initial shape. Here the growth is applied in N
steps; before each, the morphogen transport is solved again on the shape the bud has grown to:

1. **the mesenchyme follows the epithelium**: the ROI's epithelial boundary nodes move with the
   shell's basal displacement of the previous step, and that displacement is extended into the
   mesenchyme componentwise by Laplace's equation (unit diffusivity, the existing transport
   operator on the reference mesh): fixed on the pleura and the ROI side wall, the normal
   component zero on the symmetry plane (y) and on the bottom (z), the tangential components free
   there (no flux). No tet may invert: ``det ∂x/∂ξ`` is checked at every quadrature point and
   vertex (MeshError naming the step);
2. **transport on the moved mesh** (:class:`MovedTransport`): the tet10 stiffness and the P1 mass
   of the epithelial facets are rebuilt in JAX from the moved nodes, so q_i — the flux into the
   epithelium per unit *current* basal area, at the shell nodes — is a JAX function of the
   previous shape;
3. **growth accumulates**: every step's growth is diag(λ_i, λ_i, 1) in the one reference shell
   frame, so G = G_N ⋯ G_1 is diag(Λ, Λ, 1) with Λ = λ_1 ⋯ λ_N; the step's increment is the
   one-step law split into N equal geometric parts, λ_i = (1 + β w(ζ) q_i / q_ref)^(1/N). With the
   transport frozen (q_i = q_0) the N steps multiply to the one-step stretch exactly, and reach
   the one-step equilibrium (tests/test_lung_growth.py);
4. **equilibrium** of the shell with Λ, warm-started from the previous step, by
   :func:`~jaxmorph.solve.implicit.equilibrium_with_status` (the implicit-function derivative of
   ``equilibrium``; a solve that does not converge raises, naming the step): θ = (D, k, β) ->
   final shape is differentiable through the whole chain (``jax.grad`` of :func:`grow`'s last
   state; tests/test_lung_growth.py checks it against finite differences).

After each step (outside the differentiable chain, in :func:`run_growth`): the flux pattern of that
step's flux (:func:`~jaxmorph.scenarios.lung.pattern.classify_flux`), the deformed shell's
self-intersection, and ``measures(model, u)`` (default: tip extension and aspect-ratio change).
Units: µm, and fluxes in units of the pleural production k.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.elements import get_element
from jaxmorph.elements.linalg3 import det3, inv3
from jaxmorph.errors import ConvergenceError, MeshError, ParameterError
from jaxmorph.scenarios.lung.model import FluxProjection, LungModel, LungParams, epithelial_flux
from jaxmorph.scenarios.lung.pattern import classify_flux
from jaxmorph.scenarios.lung.shape import tip_shape
from jaxmorph.solve import NewtonOptions
from jaxmorph.solve.continuation import Start
from jaxmorph.solve.implicit import equilibrium_with_status
from jaxmorph.study import Column, Study, Table, Task, csv_text, sayer
from jaxmorph.transport import DiffusionOperator, diffusion_operator, facet_quadrature

__all__ = ["GrowthState", "MeshMotion", "MovedTransport", "mesh_motion", "moved_transport", "initial_state",
           "growth_step", "grow", "default_measures", "run_growth", "format_steps", "STEP_COLUMNS"]


def default_measures(model: LungModel, u) -> dict:
    """Tip extension (µm), top-view aspect-ratio change, and the tip's flattening index and lobe
    depth in each symmetry plane (:func:`~jaxmorph.scenarios.lung.shape.tip_shape`) of the state ``u``."""
    shape = tip_shape(model, u)
    return {"tip_extension_um": model.tip_extension(u), "aspect_ratio_change": model.aspect_change(u),
            **{k: shape[k] for k in ("flattening_xz", "flattening_yz", "lobe_depth_xz_um", "lobe_depth_yz_um")}}


# ----------------------------------------------------------------------------------------------
# the moving mesenchyme
# ----------------------------------------------------------------------------------------------
class MeshMotion(eqx.Module):
    """Laplace extension of the epithelium's basal displacement d (n_shell, 3) into the ROI:
    ``__call__(d)`` -> nodal displacement (N, 3) of the transport mesh, linear in d."""

    ops: tuple  # one DiffusionOperator per component x, y, z
    slots: tuple  # (n_shell,) per component: each shell node's partner in ops[c].dirichlet_nodes

    def __call__(self, d: Float[Array, "n 3"]) -> Float[Array, "N 3"]:
        cols = []
        for c, (op, slot) in enumerate(zip(self.ops, self.slots)):
            g = jnp.zeros(op.dirichlet_nodes.shape[0]).at[slot].set(d[:, c])
            cols.append(op.solve(jnp.ones(op.cells.shape[0]), None, g))
        return jnp.stack(cols, axis=-1)


#: the boundary sets held in each component of the mesh motion (besides the epithelium's)
HELD = {0: ("pleura", "sides"), 1: ("pleura", "sides", "symmetry"), 2: ("pleura", "sides", "bottom")}


def mesh_motion(model: LungModel) -> MeshMotion:
    """The :class:`MeshMotion` of ``model``'s ROI (sets as in :data:`HELD`)."""
    ops, slots = [], []
    for c in range(3):
        op = diffusion_operator(model.roi, ["epithelium", *HELD[c]])
        dn = np.asarray(op.dirichlet_nodes)
        slot = np.searchsorted(dn, model.partner)
        if not np.array_equal(dn[np.minimum(slot, dn.size - 1)], model.partner):
            raise MeshError("mesh motion: an epithelial node is not held")  # cannot happen: they are held
        ops.append(op)
        slots.append(jnp.asarray(slot))
    return MeshMotion(tuple(ops), tuple(slots))


class MovedTransport(eqx.Module):
    """The transport operator and flux projection of ``model`` rebuilt on moved node positions
    x (N, 3), in JAX (differentiable in x): :meth:`at` -> (operator, projection)."""

    operator: DiffusionOperator
    projection: FluxProjection
    cells: Array  # (E, 10)
    dN: Array  # (Q, 10, 3) tet10 gradients at the quadrature points
    w: Array  # (Q,)
    dN_check: Array  # (Q + 4, 10, 3) gradients at the quadrature points and the vertices
    det_ref: Array  # (E, Q + 4) reference det ∂X/∂ξ there
    facets: Array  # (F, 6) the epithelial facets
    fpos: Array  # (F, 3) their corners' positions in projection.corners
    f_dN: Array  # (Qf, 6, 2) tri6 gradients at the facet quadrature points
    f_w: Array  # (Qf,)
    f_N1: Array  # (Qf, 3) P1 shape functions there

    def jacobians(self, x: Float[Array, "N 3"]) -> Float[Array, "E P"]:
        """det ∂x/∂ξ at the quadrature points and vertices of every cell."""
        return det3(jnp.einsum("ead,qak->eqdk", x[self.cells], self.dN_check))

    def jacobian_ratio(self, x: Float[Array, "N 3"]) -> Float[Array, ""]:
        """min over cells and points of det ∂x/∂ξ / det ∂X/∂ξ (≤ 0: a tet inverts)."""
        return jnp.min(self.jacobians(x) / self.det_ref)

    def at(self, x: Float[Array, "N 3"]) -> tuple[DiffusionOperator, FluxProjection]:
        """The operator with the element stiffness ∫ ∇N_a·∇N_b dV on x and the projection with the
        P1 mass of the epithelial facets on x (a dense nc × nc inverse: nc corner nodes)."""
        J = jnp.einsum("ead,qak->eqdk", x[self.cells], self.dN)
        G = jnp.einsum("qak,eqkd->eqad", self.dN, inv3(J))
        Ke = jnp.einsum("eq,eqad,eqbd->eab", det3(J) * self.w, G, G)
        T = jnp.einsum("fad,qak->fqdk", x[self.facets], self.f_dN)
        da = jnp.linalg.norm(jnp.cross(T[..., 0], T[..., 1]), axis=-1) * self.f_w  # (F, Qf)
        Me = jnp.einsum("fq,qa,qb->fab", da, self.f_N1, self.f_N1)
        nc = self.projection.corners.shape[0]
        M = jnp.zeros((nc, nc)).at[self.fpos[:, :, None], self.fpos[:, None, :]].add(Me)
        return (eqx.tree_at(lambda o: o.Ke, self.operator, Ke),
                eqx.tree_at(lambda p: p.Minv, self.projection, jnp.linalg.inv(M)))


def moved_transport(model: LungModel) -> MovedTransport:
    """The :class:`MovedTransport` of ``model`` (the same quadratures as its reference operator)."""
    el, tri = get_element(model.roi.cell_type), get_element("tri6")
    if el.name != "tet10":
        raise MeshError(f"iterated growth needs a tet10 transport mesh, got {el.name}")
    xi, w = el.rule(None)
    dN = el.dN(xi)
    dN_check = np.concatenate([dN, el.dN(el.nodes[:4])])
    X, cells = np.asarray(model.roi.points), np.asarray(model.roi.cells)
    det_ref = np.linalg.det(np.einsum("ead,qak->eqdk", X[cells], dN_check))
    fac = facet_quadrature(model.roi, "epithelium").facets
    pos = -np.ones(model.roi.n_points, np.int64)
    pos[np.asarray(model.projection.corners)] = np.arange(model.projection.corners.shape[0])
    s, fw = tri.rule(4)
    return MovedTransport(model.operator, model.projection, jnp.asarray(cells), jnp.asarray(dN), jnp.asarray(w),
                          jnp.asarray(dN_check), jnp.asarray(det_ref), jnp.asarray(fac), jnp.asarray(pos[fac[:, :3]]),
                          jnp.asarray(tri.dN(s)), jnp.asarray(fw), jnp.asarray(get_element("tri3").N(s)))


# ----------------------------------------------------------------------------------------------
# the differentiable chain
# ----------------------------------------------------------------------------------------------
class GrowthState(eqx.Module):
    """The bud after ``step`` growth steps (arrays: a pytree, differentiable).

    u: (n_free,) shell DOFs at equilibrium; stretch: (E, Q, T) accumulated in-plane stretch Λ;
    problem: the shell problem u solves; q: (n_shell,) the flux that drove the step (units of k);
    points: (N, 3) the transport mesh it was solved on (µm); tet_ratio: min det ratio of that mesh."""

    u: Array
    stretch: Array
    problem: eqx.Module
    q: Array
    points: Array
    tet_ratio: Array
    step: int = eqx.field(static=True)


def _check(value, bad, message: str, detail: Callable[[], str], error=MeshError):
    """Raise ``error(message + detail())`` where ``bad`` is concrete and true; under a trace an
    ``eqx.error_if`` on ``value`` (the message without the detail) takes its place."""
    if isinstance(bad, jax.core.Tracer):
        return eqx.error_if(value, bad, message)
    if bool(bad):
        raise error(message + detail())
    return value


def initial_state(model: LungModel) -> GrowthState:
    """The ungrown bud (step 0): u = 0, Λ = 1, the reference transport mesh."""
    prob = model.base_problem
    lam = jnp.ones((prob.n_cells, prob.n_plane, prob.n_thick))
    X = jnp.asarray(model.roi.points)
    return GrowthState(jnp.zeros(model.base_problem.n_free), lam, model.grown_problem(lam),
                       jnp.zeros(model.shell_mesh.n_points), X, jnp.asarray(1.0), 0)


@eqx.filter_jit
def _transport(motion: MeshMotion, moved: MovedTransport, X, d, D, k, frozen_q):
    """Moved transport nodes x = X + extension of d (n_shell, 3), their min det ratio, and the flux
    q (n_shell,) on them (or ``frozen_q``): one compiled program per mesh."""
    x = X + motion(d)
    q = epithelial_flux(*moved.at(x), D, k) if frozen_q is None else jnp.asarray(frozen_q)
    return x, moved.jacobian_ratio(x), q


def growth_step(model: LungModel, motion: MeshMotion, moved: MovedTransport, theta: dict, state: GrowthState,
                n_steps: int, frozen_q=None, opts: NewtonOptions = NewtonOptions()) -> GrowthState:
    """One growth step from ``state`` (module docstring, items 1–4). ``frozen_q``: use this flux
    (n_shell,) instead of re-solving the transport (e.g. step 0's: the frozen-transport check)."""
    i = state.step + 1
    d = state.problem.surface(state.u, 1.0) - model.base_problem.reference_surface(1.0)  # basal displacement
    x, ratio, q = _transport(motion, moved, jnp.asarray(model.roi.points), d, theta["D"], theta["k"], frozen_q)
    x = _check(x, ~(ratio > 0), f"growth step {i}: a tet of the mesenchyme inverts as it follows the grown "
                                "epithelium", lambda: f" (min det ratio {float(ratio):.3g}): the tip nears the "
                                                      "pleura; lower beta or use a larger L")
    base = model.in_plane_stretch(q, theta["beta"])
    base = _check(base, ~(jnp.min(base) > 0), f"growth step {i}: the growth law gives a stretch <= 0",
                  lambda: f" (min {float(jnp.min(base)):.3g}); lower |beta|", ParameterError)
    lam = state.stretch * base ** (1.0 / n_steps)
    prob = model.grown_problem(lam)
    start = Start.cold(prob) if state.step == 0 else Start(state.problem, state.u)
    u, status = equilibrium_with_status(prob, start, opts, model.policy)
    u = _check(u, ~status.converged, f"growth step {i}: the shell equilibrium did not converge",
               lambda: f" (growth fraction reached {float(status.t_reached):.3g}); use more growth steps or a "
                       "smaller beta", ConvergenceError)
    return GrowthState(u, lam, prob, q / theta["k"], x, ratio, i)


def grow(model: LungModel, theta: dict | None = None, n_steps: int = 1, freeze_transport: bool = False,
         on_step: Callable[[GrowthState], None] | None = None, opts: NewtonOptions = NewtonOptions()
         ) -> list[GrowthState]:
    """The states after 0, 1, …, ``n_steps`` steps (differentiable in ``theta``; ``on_step`` is
    called after each step, for progress and checks outside the chain)."""
    n_steps = _steps(n_steps)
    th = model.theta() if theta is None else theta
    motion, moved = mesh_motion(model), moved_transport(model)
    frozen = model.flux(th["D"], th["k"]) if freeze_transport else None
    states = [initial_state(model)]
    for _ in range(n_steps):
        states.append(growth_step(model, motion, moved, th, states[-1], n_steps, frozen, opts))
        if on_step is not None:
            on_step(states[-1])
    return states


def _steps(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"lung: --growth-steps must be an integer ≥ 1, got {n!r}")
    return int(n)


# ----------------------------------------------------------------------------------------------
# the run: per-step records, table, figure
# ----------------------------------------------------------------------------------------------
STEP_COLUMNS = ["step", "tip_extension_um", "aspect_ratio_change", "flux_pattern", "flux_dip", "azimuthal_contrast",
                "split_axis", "q_tip", "q_max", "max_stretch", "min_stretch", "tet_jacobian_ratio",
                "self_intersection", "seconds"]
#: what a step-0 record holds besides the measures
_STEP0 = {"step", "max_stretch", "min_stretch", "tet_jacobian_ratio", "self_intersection", "seconds"}


def _num(r: dict, key: str, fmt: str, scale: float = 1.0) -> str:
    return "-" if r.get(key) is None else fmt.format(scale * r[key])


TABLE = Table([
    Column("step", 4, lambda r: str(r["step"])),
    Column("pattern", 12, lambda r: r.get("flux_pattern", "-"), left=True),
    Column("dip%", 5, lambda r: f"{100 * r['flux_dip']:.1f}" if "flux_dip" in r else "-"),
    Column("azim%", 6, lambda r: f"{100 * r['azimuthal_contrast']:.1f}" if "azimuthal_contrast" in r else "-"),
    Column("tip µm", 7, lambda r: _num(r, "tip_extension_um", "{:+.2f}")),
    Column("ΔAR%", 6, lambda r: _num(r, "aspect_ratio_change", "{:+.2f}", 100.0)),
    Column("F xz", 6, lambda r: _num(r, "flattening_xz", "{:.3f}")),
    Column("F yz", 6, lambda r: _num(r, "flattening_yz", "{:.3f}")),
    Column("lobe µm", 7, lambda r: "-" if "lobe_depth_xz_um" not in r else
           f"{max(r['lobe_depth_xz_um'], r.get('lobe_depth_yz_um', 0.0)):.2f}"),
    Column("Λmax", 6, lambda r: f"{r['max_stretch']:.3f}"),
    Column("tet J", 6, lambda r: f"{r['tet_jacobian_ratio']:.2f}"),
    Column("self-int", 8, lambda r: "YES" if r.get("self_intersection") else "no"),
    Column("s", 6, lambda r: f"{r['seconds']:.1f}"),
])


def format_steps(rec: dict) -> str:
    """The per-step table of one run's record (the pattern is that of the flux driving the step)."""
    lines = [f"{rec['name']}: {rec['n_steps']} growth step(s), status {rec['status']}"] + TABLE.header()
    lines += [TABLE.row(r) for r in rec.get("steps", [])]
    return "\n".join(lines)


def _meridians(model: LungModel) -> tuple[np.ndarray, np.ndarray]:
    """Shell node indices of the x–z section (θ = π … pole … θ = 0) and the y–z meridian
    (θ = π/2, base to pole)."""
    P = np.asarray(model.shell_mesh.params)
    pole = model.shell_mesh.node_sets["pole"]

    def line(th, up):
        a = np.nonzero(np.isclose(P[:, 0], th))[0]
        return a[np.argsort(P[a, 1] if up else -P[a, 1])]

    return np.concatenate([line(np.pi, True), pole, line(0.0, False)]), np.concatenate([line(np.pi / 2, True), pole])


def _record(model, state, measures, g, say) -> dict:
    """The step's record: measures, flux pattern, stretch range, mesh quality, self-intersection."""
    from jaxmorph.metrics import shell_self_intersection

    q = np.asarray(state.q)
    fp = classify_flux(model.shell_mesh, q, g)
    rep = shell_self_intersection(state.problem, state.u, mirror_planes=[(1, 0.0)], warn=False)
    rec = {"step": state.step, **{k: float(v) for k, v in measures(model, state.u).items()},
           "flux_pattern": fp.pattern, "flux_dip": fp.dip, "azimuthal_contrast": fp.azimuthal_contrast,
           "split_axis": fp.axis, "q_tip": fp.q_tip, "q_max": fp.q_max, "q_mean": fp.q_mean,
           "max_stretch": float(jnp.max(state.stretch)), "min_stretch": float(jnp.min(state.stretch)),
           "tet_jacobian_ratio": float(state.tet_ratio), "self_intersection": bool(rep.intersects),
           "self_intersection_kinds": rep.n_pairs}
    if rep.intersects:
        say(f"[lung] WARNING step {state.step}: the deformed shell self-intersects ({rep})")
    return rec


def _plot(model, states, rec, path: Path) -> None:
    from jaxmorph.plot.lung import plot_tip_profiles

    xz, yz = _meridians(model)
    basal = [np.asarray(s.problem.surface(s.u, 1.0)) for s in states]
    q = [np.asarray(s.q) for s in states[1:]]
    title = (f"{model.geometry.info.label}, L = {model.geometry.L:g} µm, Φ = {model.geometry.thickness:g} µm, "
             f"β = {model.params.beta:g}, {len(states) - 1} growth steps")
    plot_tip_profiles(basal, q, xz, yz, path, title, [r["flux_pattern"] for r in rec["steps"][1:]],
                      z_min=0.5 * model.geometry.tube_length)


RESUME_KEYS = {"name": str, "inputs": dict, "status": str, "steps": list}


def run_growth(params: LungParams, n_steps: int, out_dir=None, resume: bool = False, plot: bool = True,
               say=print, measures: Callable[[LungModel, Array], dict] = default_measures) -> dict:
    """Run N growth steps of one geometry; returns the record (``steps``: one dict per step, step 0
    the ungrown bud). Writes ``<out>/<name>/result.json`` after every step and at the end,
    ``<out>/<name>/profiles.png`` (tip profiles per step, if matplotlib is there), and
    ``<out>/summary.json``/``summary.csv`` (one row per step), all atomically."""
    from jaxmorph.io import atomic_write_json, atomic_write_text, prepare_output_dir
    from jaxmorph.scenarios.lung.run import check_growth, run_name

    n_steps = _steps(n_steps)
    say = sayer(say)
    out_dir = None if out_dir is None else prepare_output_dir(out_dir)
    name = f"{run_name(params.geometry)}_steps{n_steps}"
    inputs = dict(params.to_dict(), growth_steps=n_steps)

    def write(rec):
        if out_dir is not None:
            atomic_write_json(out_dir / name / "result.json", rec)

    def run_task(task: Task) -> dict:
        g, tic = params.geometry, time.perf_counter()
        rec = {"name": name, "n_steps": n_steps, "inputs": inputs, "status": "running", "steps": []}
        model = LungModel(params)
        rec.update(model.sizes())  # the p used (``inputs`` keeps order=None when the rule chose it)
        th = model.theta()
        check_growth(params, np.asarray(model.flux(th["D"], th["k"])), name)
        states = [initial_state(model)]
        rec["steps"].append({"step": 0, **{k: float(v) for k, v in measures(model, states[0].u).items()},
                             "max_stretch": 1.0, "min_stretch": 1.0, "tet_jacobian_ratio": 1.0,
                             "self_intersection": False, "seconds": 0.0})

        clock = [time.perf_counter()]

        def on_step(state):
            r = _record(model, state, measures, g, say)
            r["seconds"], clock[0] = time.perf_counter() - clock[0], time.perf_counter()
            rec["steps"].append(r)
            states.append(state)
            write(rec)
            say(f"[lung]   step {state.step}/{n_steps}: {r['flux_pattern']} flux, tip "
                f"{_num(r, 'tip_extension_um', '{:+.2f}')} µm, ΔAR {_num(r, 'aspect_ratio_change', '{:+.2f}', 100.0)} %,"
                f" Λ ≤ {r['max_stretch']:.3f}, self-intersection {'YES' if r['self_intersection'] else 'no'} "
                f"({r['seconds']:.1f} s)")

        try:
            grow(model, th, n_steps, on_step=on_step)
            rec["status"] = "ok"
        except (ConvergenceError, MeshError, ParameterError) as exc:  # the step is named in the message
            rec["status"] = f"failed: {exc}"
            say(f"[lung] {rec['status']}")
        rec["seconds"] = time.perf_counter() - tic
        if out_dir is not None and plot and len(states) > 1:
            try:
                _plot(model, states, rec, out_dir / name / "profiles.png")
            except ImportError as exc:
                say(f"[lung] figures skipped: {exc}")
        write(rec)
        return rec

    study = Study("lung", out_dir, resume, RESUME_KEYS, say=say, ok_of=lambda r: r.get("status") == "ok")

    def summary(records):
        if out_dir is None:
            return
        rows = [dict(r, name=t.values["name"]) for t in records for r in t.values["steps"]]
        measured = [k for k in (rows[0] if rows else {}) if k not in _STEP0 | {"name"}]  # the measures' keys
        cols = ["name", "step"] + measured + [c for c in STEP_COLUMNS[1:] if c not in measured]
        atomic_write_json(out_dir / "summary.json", {"records": [t.values for t in records]})
        atomic_write_text(out_dir / "summary.csv", csv_text(rows, cols))

    return study.run([Task(name, inputs, params)], run_task, summary)[0].values
