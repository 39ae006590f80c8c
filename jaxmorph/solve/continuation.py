"""The one route to an equilibrium: continuation along a path of problems, traceable.

A path is a :class:`Homotopy` ``s ∈ [0, 1] ↦ problem(s)``:

* **cold** (from the undeformed body): ``problem(s)`` is the problem at growth time ``t = s``
  (stretches ``λ^s``, prescribed displacements × s), starting from ``u = 0``;
* **warm** (from a nearby equilibrium ``u₀`` of another problem ``P₀`` on the same mesh, e.g. the
  previous iterate of a fit or the neighbouring point of a sweep): ``problem(s)`` interpolates
  every float parameter linearly from ``P₀`` to the target ``P₁`` at full growth. Its first
  predictor step is exactly the first-order change ``u₀ + (∂u/∂θ) Δθ`` of the implicit tangent.

:func:`continuation` walks a path with one policy (:class:`Continuation`): an Euler tangent
predictor, Newton (:func:`jaxmorph.solve.newton.newton`) as corrector, the increment cut in half
when Newton fails and doubled after an easy step. A warm path that cannot be followed falls back
to the cold one, inside the same compiled loop. It is a ``lax.while_loop``: usable under
``jit``/``vmap``, by :func:`jaxmorph.solve.driver.solve` (the Python API and the CLI), by
:func:`jaxmorph.solve.implicit.equilibrium` and by every forward model.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxmorph.solve.linear_solve import held_solve, linear_solve
from jaxmorph.solve.newton import CONVERGED, NewtonOptions, newton
from jaxmorph.solve.problem import EnergyProblem
from jaxmorph.solve.progress import emit
from jaxmorph.solve.solvers import solver_name

#: outcomes of a continuation
RUNNING, REACHED, STEP_TOO_SMALL, TOO_MANY_ATTEMPTS, TOO_MANY_FAILURES = -1, 0, 1, 2, 3
OUTCOME_TEXT = {REACHED: "reached full growth", STEP_TOO_SMALL: "continuation step fell below the minimum",
                TOO_MANY_ATTEMPTS: "continuation used all its attempts",
                TOO_MANY_FAILURES: "too many failed continuation steps"}


def _lerp(a, b, s):
    """Float leaves of ``a`` and ``b`` interpolated (exactly ``a``'s where they are equal). A
    leaf that is the same array (or tracer) in both — every leaf of the cold path's
    ``Homotopy(P, P)`` — is passed through, not recomputed as ``x + s (x − x)`` in every energy."""
    pa, static = eqx.partition(b, eqx.is_inexact_array)
    p0, _ = eqx.partition(a, eqx.is_inexact_array)
    return eqx.combine(jax.tree.map(lambda x, y: x if x is y else x + s * (y - x), p0, pa), static)


class Homotopy(EnergyProblem):
    """``problem(s) = lerp(start, end, s)`` at growth time ``t0 + (1 − t0) s``.

    ``Homotopy(P, P, 0)`` is growth continuation of P; ``Homotopy(P₀, P₁, 1)`` moves the
    parameters of P₀ to those of P₁ at full growth. Both problems share mesh and constraints.
    """

    start: EnergyProblem
    end: EnergyProblem
    t0: Float[Array, ""]

    def at(self, s) -> EnergyProblem:
        return _lerp(self.start, self.end, s)

    def time(self, s):
        return self.t0 + (1.0 - self.t0) * s

    @property
    def pattern(self):
        return self.end.pattern

    @property
    def n_free(self) -> int:
        return self.end.n_free

    def energy(self, u_free, t=1.0):
        return self.at(t).energy(u_free, self.time(t))

    def hessian_values(self, u_free, t=1.0):
        return self.at(t).hessian_values(u_free, self.time(t))

    def self_intersections(self, u_full) -> int:
        return self.end.self_intersections(u_full)  # one body: the end problem's

    def full_displacement(self, u_free, t=1.0):
        return self.at(t).full_displacement(u_free, self.time(t))

    def energy_scale(self):
        return self.end.energy_scale()

    def force_scale(self):
        return self.end.force_scale()


class Continuation(eqx.Module):
    """The continuation policy. The defaults are the fast, robust choice (benchmarks/README.md):
    the tangent predictor on, a first increment of ``1/steps`` in growth time.

    Attributes:
        steps: the first cold increment is ``1/steps`` (then adapted).
        predictor: start each Newton solve from the Euler predictor ``u + ds · du/ds``.
        min_step: give up when the increment would fall below this.
        max_attempts: Newton solves over the whole path, failed ones included.
        easy_iterations: a step that converges within this many iterations doubles the increment.
        warm_attempts: attempts a warm path may use before the cold path takes over.
        max_failures: give up after this many failed Newton solves on one path (a continuation
            that keeps failing is not going to reach full growth; fail fast). 5 with the Newton
            stall tests 6/8: stomach3d λR = 0.01 ends in 118 Newton iterations instead of 194,
            λR = 50 in 54 instead of 118; the beam keeps its 43 (benchmarks/README.md).
    """

    steps: int = eqx.field(static=True, default=2)
    predictor: bool = eqx.field(static=True, default=True)
    min_step: float = eqx.field(static=True, default=1e-3)
    max_attempts: int = eqx.field(static=True, default=64)
    easy_iterations: int = eqx.field(static=True, default=5)
    warm_attempts: int = eqx.field(static=True, default=6)
    max_failures: int = eqx.field(static=True, default=5)


class Start(eqx.Module):
    """A nearby equilibrium to start from: the problem it solves and its free DOFs.

    ``active`` (a traced bool) lets one compiled program serve warm and cold solves:
    ``Start.cold(problem)`` skips the warm path. ``fresh`` (traced bool): ``u`` came from the
    last solve on this pattern (a sweep's previous point), so the factors the solver holds are
    those of its last Newton iterate and the first predictor needs no assembly.
    """

    problem: EnergyProblem
    u: Float[Array, " nf"]
    active: Array = eqx.field(default_factory=lambda: jnp.asarray(True))
    fresh: Array = eqx.field(default_factory=lambda: jnp.asarray(False))

    @classmethod
    def cold(cls, problem: EnergyProblem) -> "Start":
        return cls(problem, jnp.zeros(problem.n_free), jnp.asarray(False), jnp.asarray(False))


#: the half-width of the central difference of ∂r/∂s in the predictor (path parameter units)
PREDICTOR_DS = 1e-4


def predictor(path: EnergyProblem, u, s, ds, opts: NewtonOptions, held=False):
    """Euler predictor ``u + ds · du/ds`` with ``K du/ds = −∂r/∂s`` at the converged (u, s),
    shortened until no element inverts (``u`` itself if the tangent is singular).

    ``held`` (traced bool, true only when the last solve on this pattern was a Newton solve that
    ended at u): K is replaced by the matrix factorised last — Newton's last iterate, a tiny step
    from u — with no assembly (a predictor needs only first-order accuracy); else, or where no
    factors are held, K(u) is assembled."""
    # ∂r/∂s by a central difference of the gradient, both sides in one batched copy of the
    # gradient program: the forward-over-reverse jvp it replaces was ~8 % of the solver's
    # HLO, and a predictor needs first-order accuracy only (relative error ~h² + 1e-16/h ≈ 1e-8)
    h = PREDICTOR_DS
    g_pm = jax.vmap(lambda s_: jax.grad(path.energy)(u, s_))(jnp.stack([s + h, s - h]))
    g_s = (g_pm[0] - g_pm[1]) / (2.0 * h)

    def assembled(_):
        return linear_solve(path.pattern, opts.linear_solver, path.hessian_values(u, s), -g_s, reuse=True)

    if held is False or solver_name(opts.linear_solver) == "cg":
        d = assembled(None)
    else:
        d_held = held_solve(path.pattern, opts.linear_solver, -g_s)
        d = jax.lax.cond(held & jnp.all(jnp.isfinite(d_held)), lambda _: d_held, assembled, None)
    d = jnp.where(jnp.all(jnp.isfinite(d)), d, 0.0)

    def inverted(a):
        return (~jnp.isfinite(path.energy(u + a * ds * d, s + ds))) & (a > 1e-3)

    a = jax.lax.while_loop(inverted, lambda a: 0.5 * a, jnp.asarray(1.0))
    a = jnp.where(jnp.isfinite(path.energy(u + a * ds * d, s + ds)), a, 0.0)
    return u + a * ds * d


class Outcome(eqx.Module):
    """What a continuation did. Per-attempt records are padded to ``max_attempts`` (NaN/−1)."""

    u: Float[Array, " nf"]
    status: Array          # REACHED, STEP_TOO_SMALL or TOO_MANY_ATTEMPTS
    s: Array               # path parameter reached in the last phase
    warm: Array            # True if a warm path reached s = 1 (no cold fallback)
    attempts: Array
    iterations: Array      # Newton iterations over all attempts
    energy: Array
    record_s: Array        # (A,) target s of each attempt
    record_phase: Array    # (A,) 0 warm, 1 cold
    record_status: Array   # (A,) Newton status
    record_iterations: Array
    record_residuals: Array  # (A, max_iter + 1)

    @property
    def converged(self):
        return self.status == REACHED


def continuation(paths, u0s, opts: NewtonOptions = NewtonOptions(), policy: Continuation = Continuation(),
                 token=None, first_phase=0, fresh=False) -> Outcome:
    """Walk ``paths`` (a tuple of :class:`Homotopy`, tried in order: warm first, then cold) from
    the matching initial states ``u0s`` until one reaches ``s = 1``, starting with path
    ``first_phase`` (traced: 1 skips the warm path). Traceable.

    With ``token`` (an int registered by :func:`jaxmorph.solve.progress.progress_sink`), each attempt is reported to the host.
    """
    A, n_it = policy.max_attempts, opts.max_iter
    n_phase = len(paths)
    u_init = jnp.asarray(u0s[0], jnp.float64)

    def run_phase(c, path, u0, first_ds, budget):
        # the accuracy every Newton solve of the path aims at: rtol × the residual of the
        # undeformed body at full growth (the same for warm and cold paths)
        r_ref = jnp.linalg.norm(jax.grad(path.end.energy)(jnp.zeros_like(u_init), 1.0))

        def cond(c):
            return (c["status"] == RUNNING) & (c["attempts"] < budget)

        def body(c):
            s, ds = c["s"], c["ds"]
            s_try = jnp.minimum(1.0, s + ds)
            # the held factors are those of a Newton solve that ended at u only right after a
            # successful step of this path (not at its start, not after a failed attempt)
            held = jnp.where(s > 0, c["last_ok"], (c["phase"] == 0) & fresh)
            x0 = predictor(path, c["u"], s, s_try - s, opts, held) if policy.predictor else c["u"]
            u_try, info = newton(path, x0, s_try, opts, r_ref)
            ok = info["status"] == CONVERGED
            easy = info["iterations"] <= policy.easy_iterations
            k = c["attempts"]
            s_new = jnp.where(ok, s_try, s)
            ds_new = jnp.where(ok, jnp.where(easy, jnp.minimum(2 * ds, 1.0), ds), 0.5 * ds)
            failures = c["failures"] + jnp.where(ok, 0, 1)
            status = jnp.where(ok & (s_new >= 1.0), REACHED,
                               jnp.where(~ok & (ds_new < policy.min_step), STEP_TOO_SMALL,
                                         jnp.where(failures >= policy.max_failures, TOO_MANY_FAILURES,
                                                   jnp.where(k + 1 >= A, TOO_MANY_ATTEMPTS, RUNNING))))
            if token is not None:
                emit(token, c["phase"], s_try, info["status"], info["iterations"])
            return dict(c, u=jnp.where(ok, u_try, c["u"]), s=s_new, ds=ds_new, status=status, attempts=k + 1,
                        failures=failures, last_ok=ok,
                        iterations=c["iterations"] + info["iterations"],
                        energy=jnp.where(ok, info["energy"], c["energy"]),
                        rs=c["rs"].at[k].set(s_try), rp=c["rp"].at[k].set(c["phase"]),
                        rst=c["rst"].at[k].set(info["status"]), rit=c["rit"].at[k].set(info["iterations"]),
                        rres=c["rres"].at[k].set(info["residuals"]))

        c = dict(c, u=jnp.asarray(u0, jnp.float64), s=jnp.zeros(()), ds=jnp.asarray(first_ds, jnp.float64),
                 status=jnp.full((), RUNNING), failures=jnp.zeros((), int), last_ok=jnp.zeros((), bool))
        return jax.lax.while_loop(cond, body, c)

    started = jnp.zeros((), int)
    if token is not None:  # execution starts: the host notes the time (compilation is over)
        started = emit(token, -1, 0.0, -1, 0)
    c = dict(u=u_init, s=jnp.zeros(()), ds=jnp.ones(()), status=jnp.full((), RUNNING),
             attempts=started, iterations=jnp.zeros((), int), energy=jnp.full((), jnp.nan),
             failures=jnp.zeros((), int), last_ok=jnp.zeros((), bool),
             phase=jnp.zeros((), int), warm=jnp.zeros((), bool),
             rs=jnp.full(A, jnp.nan), rp=jnp.full(A, -1), rst=jnp.full(A, -1), rit=jnp.zeros(A, int),
             rres=jnp.full((A, n_it + 1), jnp.nan))
    if n_phase == 1:
        c = dict(c, phase=jnp.ones((), int))
        c = run_phase(c, paths[0], u0s[0], 1.0 / policy.steps, A)
    else:
        # warm then cold, one compiled copy of the loop: the phase selects the path's leaves
        def pick(i, trees):
            return jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), *trees)

        def outer_cond(c):
            return (c["phase"] < n_phase) & (c["status"] != REACHED) & (c["attempts"] < A)

        def outer_body(c):
            i = c["phase"]
            path = pick(i, paths)
            u0 = pick(i, u0s)
            first_ds = jnp.where(i == 0, 1.0, 1.0 / policy.steps)
            budget = jnp.where(i == 0, jnp.minimum(policy.warm_attempts, A), A)
            c = run_phase(c, path, u0, first_ds, budget)
            return dict(c, warm=(i == 0) & (c["status"] == REACHED), phase=jnp.where(c["status"] == REACHED, i, i + 1))

        c = jax.lax.while_loop(outer_cond, outer_body, dict(c, phase=jnp.asarray(first_phase, int)))
        # a warm phase that ran out of its budget leaves status RUNNING only if the cold one never ran
        c = dict(c, status=jnp.where(c["status"] == RUNNING, TOO_MANY_ATTEMPTS, c["status"]))
    return Outcome(u=c["u"], status=c["status"], s=c["s"], warm=c["warm"], attempts=c["attempts"],
                   iterations=c["iterations"], energy=c["energy"], record_s=c["rs"], record_phase=c["rp"],
                   record_status=c["rst"], record_iterations=c["rit"], record_residuals=c["rres"])


def paths_for(problem: EnergyProblem, start: Start | None = None):
    """(paths, initial states): cold growth continuation, preceded by the warm path from ``start``."""
    cold = Homotopy(problem, problem, jnp.asarray(0.0))
    zero = jnp.zeros(problem.n_free)
    if start is None:
        return (cold,), (zero,)
    warm = Homotopy(start.problem, problem, jnp.asarray(1.0))
    return (warm, cold), (jnp.asarray(start.u, jnp.float64), zero)


def path_to_equilibrium(problem: EnergyProblem, start: Start | None, opts: NewtonOptions, policy: Continuation,
         token=None) -> Outcome:
    """:func:`continuation` to full growth of ``problem``: the warm path from ``start`` (when it is
    active), then the cold path (:func:`paths_for`); ``token`` as in :func:`continuation`."""
    paths, u0s = paths_for(problem, start)
    first_phase = 0 if start is None else jnp.where(start.active, 0, 1)
    fresh = False if start is None else start.fresh
    return continuation(paths, u0s, opts, policy, token, first_phase, fresh)
