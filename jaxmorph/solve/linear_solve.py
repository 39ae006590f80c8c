"""The one path from JAX to the sparse linear solvers.

Every linear solve of the engine — Newton directions, the continuation predictor, implicit
tangents and adjoints, transport — goes through :func:`linear_solve` (or its transposable form
:func:`symmetric_solve`). The host backend that holds a pattern's analysis and factors is owned
by that :class:`~jaxmorph.solve.pattern.SparsePattern` (``pattern.solver(name)``): it lives as
long as the problem (and the compiled code) that holds the pattern, and ``release(problem)``
frees its memory at once. There is no module-level cache of factorisations.

Factor reuse: a solve with ``reuse=True`` (predictor, tangents, adjoints) first tries the factors
the backend already holds — Newton's last iterate, whose tangent differs from the converged one
by a tiny step — as the preconditioner of iterative refinement, and factorises only if that
stalls. A solve with the same matrix values as the held factors is a plain back-substitution.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.solve.conjugate_gradients import cg_solve, csr_matvec
import jaxmorph.solve.hostcall as hostcall
from jaxmorph.solve.pattern import SparsePattern, pattern_by_digest
from jaxmorph.solve.solvers import solver_name

__all__ = ["linear_solve", "symmetric_solve", "release"]


def _host_solve(pattern: SparsePattern, name: str, reuse: bool, data: np.ndarray, b: np.ndarray,
                rtol=None, accuracy: float | None = None) -> np.ndarray:
    """Host side of the callback. ``data`` (*bd, nnz), ``b`` (*bb, n) with broadcastable leading
    (vmap) dimensions; one matrix shared by a batch of right-hand sides is one multi-RHS solve."""
    solver = pattern.solver(name)
    data = np.asarray(data, np.float64)
    b = np.asarray(b, np.float64)
    if rtol is not None:  # an inexact solve (lagged factors) is enough
        rtol = float(np.max(rtol))
        if data.ndim == 1 and b.ndim == 1:
            return solver.solve(data, b, reuse=True, rtol=rtol)
    if data.ndim == 1 and b.ndim == 1:
        return solver.solve(data, b, reuse=reuse, accuracy=accuracy)
    batch = np.broadcast_shapes(data.shape[:-1], b.shape[:-1])
    D = data.reshape(-1, pattern.nnz)
    B = np.broadcast_to(b, batch + b.shape[-1:]).reshape(-1, pattern.n)
    if D.shape[0] == 1:
        x = solver.solve(D[0], np.ascontiguousarray(B.T), reuse=reuse, accuracy=accuracy).T
    else:
        D = np.broadcast_to(data, batch + data.shape[-1:]).reshape(-1, pattern.nnz)
        x = np.stack([solver.solve(d, bi, reuse=reuse, accuracy=accuracy) for d, bi in zip(D, B)])
    return np.ascontiguousarray(x).reshape(batch + (pattern.n,))


def check_solver_name(name, pattern: SparsePattern | None = None) -> str:
    """The backend name of ``name`` (a solver object or name); an unknown backend is refused when
    the solve is traced, not as an error buried in a failed host callback."""
    from jaxmorph.errors import ParameterError
    from jaxmorph.solve.pattern import BACKENDS, default_backend_name

    name = solver_name(name)
    resolved = default_backend_name(pattern) if name == "auto" else name
    if resolved not in BACKENDS:
        src = "the process default (jaxmorph.configure)" if name == "auto" else "linear_solver"
        raise ParameterError(f"unknown linear solver {resolved!r} ({src}); available here: "
                             f"{sorted(BACKENDS)} (or CG(), the JAX-native solver)")
    return name


def _solve_target(args, rets, attrs) -> None:
    pattern = pattern_by_digest(attrs["pattern"])
    rtol = args[2] if len(args) > 2 else None
    accuracy = float(attrs["accuracy"]) if attrs.get("accuracy") else None
    rets[0][...] = _host_solve(pattern, attrs["solver"], attrs["reuse"] == "1", args[0], args[1], rtol, accuracy)


def _held_target(args, rets, attrs) -> None:
    rets[0][...] = pattern_by_digest(attrs["pattern"]).solver(attrs["solver"]).apply_held(args[0])


hostcall.register("jaxmorph_linear_solve", _solve_target)
hostcall.register("jaxmorph_held_solve", _held_target)


def linear_solve(pattern: SparsePattern, name, data: Float[Array, " nnz"], b: Float[Array, " n"],
                 reuse: bool = False, rtol=None, accuracy: float | None = None) -> Float[Array, " n"]:
    """``K(data)⁻¹ b`` for the symmetric matrix with values ``data`` on ``pattern``.

    ``name``: a :class:`~jaxmorph.solve.solvers.LinearSolver` or its name — :class:`CG` for the
    JAX-native conjugate gradients, else a host backend called as one XLA custom call (:mod:`~jaxmorph.solve.hostcall`: cacheable, unlike
    ``pure_callback``). Vmappable: a batch of right-hand sides with one matrix is one multi-RHS
    back-substitution. A failed factorisation returns NaN (the backend keeps the reason in
    ``last_error``), which Newton reports as a singular tangent.
    ``rtol`` (a traced scalar): an inexact solve suffices — refinement with the factors held
    from an earlier matrix until the relative residual is below it, refactorising only if that
    does not happen within a few steps (lagged-factor Newton).
    ``accuracy`` (static): the relative residual that suffices from fresh factors (a Newton
    direction; refinement of mixed-precision factors stops there), None: working precision.
    """
    if solver_name(name) == "cg":
        return cg_solve(pattern, data, b)
    name = check_solver_name(name, pattern)
    out = jax.ShapeDtypeStruct(b.shape, jnp.float64)
    args = (data, b) if rtol is None else (data, b, jnp.asarray(rtol, jnp.float64))
    return hostcall.call("jaxmorph_linear_solve", out, *args, vmap_method="expand_dims",
                         pattern=pattern.digest, solver=str(name), reuse="1" if (reuse or rtol is not None) else "0",
                         **({} if accuracy is None else {"accuracy": repr(float(accuracy))}))


def held_solve(pattern: SparsePattern, name: str, b: Float[Array, " n"]) -> Float[Array, " n"]:
    """The factors the solver holds on ``pattern`` applied to ``b`` — an approximate solve with
    whatever matrix was factorised last, no assembly, no refinement; NaN if none is held."""
    name = check_solver_name(name, pattern)
    return hostcall.call("jaxmorph_held_solve", jax.ShapeDtypeStruct(b.shape, jnp.float64), b,
                         pattern=pattern.digest, solver=str(name))


def symmetric_solve(pattern: SparsePattern, name: str, data: Float[Array, " nnz"],
                    b: Float[Array, " n"]) -> Float[Array, " n"]:
    """:func:`linear_solve` with reuse of held factors, as a ``custom_linear_solve`` that JAX can
    differentiate (in ``b`` and in ``data``: ``dx = −K⁻¹ dK x``) and transpose (K symmetric)."""
    held = jax.lax.stop_gradient(data)
    return jax.lax.custom_linear_solve(lambda x: csr_matvec(pattern, data, x), b,
                                       solve=lambda _mv, rhs: linear_solve(pattern, name, held, rhs, reuse=True),
                                       symmetric=True)


def release(obj) -> None:
    """Free the factorisations held for ``obj`` (a problem with a ``pattern``, or a pattern)."""
    pattern = obj if isinstance(obj, SparsePattern) else obj.pattern
    pattern.release()
