"""The Python API of the equilibrium solve: :func:`solve` runs the compiled continuation
(:func:`jaxmorph.solve.continuation.continuation`, Newton as corrector) and returns a
:class:`SolveResult` with per-step Newton histories (:class:`StepRecord`) and timings in seconds.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.errors import ConvergenceError
from jaxmorph.solve.continuation import OUTCOME_TEXT, REACHED, Continuation, Start, path_to_equilibrium
from jaxmorph.solve.newton import CONVERGED, STATUS_TEXT, NewtonOptions
from jaxmorph.solve.progress import progress_sink

__all__ = ["SolveResult", "StepRecord", "policy_from", "solve"]


@eqx.filter_jit
def _solve_jit(problem, start, opts, policy, token):
    out = path_to_equilibrium(problem, start, opts, policy, token)
    return out, problem.full_displacement(out.u, jnp.where(out.converged, 1.0, out.s))


@dataclass
class StepRecord:
    """One Newton solve of a continuation: target ``t`` (path parameter), phase, outcome."""

    t: float
    status: int
    iterations: int
    residuals: list
    seconds: float
    phase: str = "cold"


@dataclass
class SolveResult:
    """Outcome of :func:`solve`: the free DOFs, per-step Newton histories and timings."""

    u_free: np.ndarray
    u: np.ndarray  # (N, dim) nodal displacements
    converged: bool
    energy: float
    steps: list = field(default_factory=list)  # accepted and rejected StepRecords
    compile_seconds: float = 0.0
    solve_seconds: float = 0.0
    warm: bool = False
    self_intersections: int = 0  # pairs of intersecting boundary facets of the deformed body

    @property
    def iterations(self) -> int:
        """Newton iterations over all attempts (rejected continuation steps included)."""
        return int(sum(s.iterations for s in self.steps))

    @property
    def accepted(self) -> list:
        return [s for s in self.steps if s.status == CONVERGED]

    def residual_history(self) -> list:
        """Residual norms of the last (t = 1) Newton solve."""
        return self.accepted[-1].residuals if self.accepted else []

    def summary(self) -> dict:
        return dict(converged=self.converged, energy=self.energy, iterations=self.iterations,
                    continuation_steps=len(self.accepted), rejected_steps=len(self.steps) - len(self.accepted),
                    compile_seconds=self.compile_seconds, solve_seconds=self.solve_seconds, warm=self.warm,
                    self_intersections=self.self_intersections,
                    steps=[vars(s) for s in self.steps])


def policy_from(policy: Continuation | None = None, **overrides) -> Continuation:
    """``policy`` (default :class:`Continuation`) with the non-None ``overrides`` applied."""
    policy = policy or Continuation()
    kw = {k: v for k, v in overrides.items() if v is not None}
    return replace(policy, **kw) if kw else policy


def solve(problem, start: Start | None = None, opts: NewtonOptions = NewtonOptions(),
          policy: Continuation | None = None, *, steps: int | None = None, predictor: bool | None = None,
          min_dt: float | None = None, max_attempts: int | None = None, progress=None) -> SolveResult:
    """Equilibrium of ``problem`` at full growth (see :func:`continuation`).

    ``start``: a nearby equilibrium (:class:`Start`) to path-follow from; the cold continuation
    is the fallback. ``steps``, ``predictor``, ``min_dt``, ``max_attempts`` override fields of
    ``policy``. ``progress(StepRecord)`` is called after each Newton solve as it happens.
    Raises ConvergenceError (with the diagnostics in ``.result``) if t = 1 cannot be reached.
    """
    policy = policy_from(policy, steps=steps, predictor=predictor, min_step=min_dt, max_attempts=max_attempts)
    marks: list[float] = []
    tic = time.perf_counter()

    def sink(*values):
        marks.append(time.perf_counter())
        phase, t, status, iterations = values
        if progress is not None and phase >= 0:
            progress(StepRecord(t=float(t), status=int(status), iterations=int(iterations), residuals=[],
                                seconds=marks[-1] - marks[-2], phase="warm" if phase == 0 else "cold"))

    with progress_sink(sink) as token:
        out, u_full = _solve_jit(problem, start, opts, policy, device_array(token))
        out = jax.device_get(out)
        u_full = np.asarray(u_full)
    toc = time.perf_counter()
    n = int(out.attempts)
    # marks: the start of execution (after tracing and compilation), then the end of each attempt
    stamps = marks if len(marks) == n + 1 else [tic] * (n + 1)
    steps = []
    for k in range(n):
        it = int(out.record_iterations[k])
        sec = stamps[k + 1] - stamps[k] if k + 1 < len(stamps) else float("nan")
        steps.append(StepRecord(t=float(out.record_s[k]), status=int(out.record_status[k]), iterations=it,
                                residuals=[float(x) for x in out.record_residuals[k][: it + 1]], seconds=sec,
                                phase="warm" if int(out.record_phase[k]) == 0 else "cold"))
    result = SolveResult(u_free=np.asarray(out.u), u=u_full, converged=bool(out.status == REACHED),
                         energy=float(out.energy), steps=steps, warm=bool(out.warm),
                         compile_seconds=stamps[0] - tic, solve_seconds=toc - tic)
    if result.converged:
        result.self_intersections = problem.self_intersections(u_full)
        if result.self_intersections:
            from jaxmorph.mesh.intersection import SelfIntersectionWarning

            warnings.warn(SelfIntersectionWarning(
                f"the equilibrium passes through itself: {result.self_intersections} pairs of boundary facets of "
                f"the deformed body intersect (the model has no contact): treat this state as unphysical"),
                stacklevel=2)
    if not result.converged:
        last = steps[-1]
        pattern = getattr(problem, "pattern", None)
        errors = pattern.solver_errors() if pattern is not None else {}
        why = "".join(f"; linear solver {k}: {v}" for k, v in errors.items())
        raise ConvergenceError(
            f"Newton solve did not converge: {OUTCOME_TEXT.get(int(out.status), out.status)}, reached t = "
            f"{float(out.s):.4g} of 1 after {n} attempts; last attempt at t = {last.t:.4g}: "
            f"{STATUS_TEXT.get(last.status, last.status)} after {last.iterations} iterations, residual history "
            f"{[f'{r:.2e}' for r in last.residuals[-6:]]}{why}", result)
    return result
