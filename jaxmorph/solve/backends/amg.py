"""Smoothed-aggregation algebraic multigrid (``pyamg``) preconditioning a Krylov method: the
memory-lean solver for meshes whose direct factorisation does not fit (or is slower).

Why these choices:

* **pyamg**, not a home-made multigrid: a maintained library (C++ kernels, the smoothed
  aggregation of Vaněk, Mandel and Brezina with user near-null-space candidates). PETSc GAMG
  or hypre would need petsc4py, which does not install from the package registries here.
* **Near-null space = rigid-body modes** of the free DOFs (3 translations + 3 rotations in 3D,
  2 + 1 in 2D), built from the coordinates the problem attaches to its pattern
  (:attr:`~jaxmorph.solve.pattern.SparsePattern.dof_coordinates`); constrained DOFs are not in
  the matrix, so their rows are simply absent. Without coordinates (transport, the shell's
  directors) the candidate is the constant vector, pyamg's default.
* **Energy-minimising prolongation smoothing** (``smooth="energy"``): on the growth cube it took
  38 CG iterations to 1e-12 where Jacobi-smoothed prolongation took 56 (45,000 DOFs), at the
  same set-up cost.
* **CG first, GMRES as the fallback.** The tangent is symmetric and, at a stable equilibrium,
  positive definite; the V-cycle (symmetric Gauss–Seidel before and after, a pseudo-inverse on
  the coarsest level) is a symmetric preconditioner, so preconditioned CG is the cheap choice
  (short recurrences, four work vectors). Far from equilibrium the tangent can be indefinite —
  the growth cube's at u = 0 has one negative eigenvalue — and there CG has no minimisation
  property and the preconditioner need not be positive definite, which rules out MINRES
  (it needs an SPD preconditioner) as the sure fix. In practice CG still converges on such a
  matrix with a few negative eigenvalues (it is the Galerkin method of the Lanczos process),
  so CG runs through negative curvature; only if it breaks down (``pᵀAp`` or ``rᵀM⁻¹r``
  zero or non-finite) or has not converged in :attr:`AMGBackend.cg_max_iter` iterations does
  restarted GMRES (any non-singular matrix and preconditioner) continue from CG's iterate.
  A strongly indefinite tangent (the growth cube after its first full step: 11 negative
  eigenvalues at 13,872 DOFs) is where multigrid is weak: CG needs 4–10× its usual iterations,
  or never converges (nor does GMRES); once CG has met negative curvature it stops at
  :attr:`AMGBackend.indefinite_max_iter` unless it is converging (relative residual below
  :attr:`AMGBackend.indefinite_progress`), with no GMRES, and the failed solve
  (LinearSolverError → NaN → Newton's NOT_FINITE) makes the continuation cut its step, as for
  any failed Newton solve; the tangents of the shorter step are definite again.
* **Tolerance**: relative residual :attr:`AMGBackend.rtol` = 1e-12 in the 2-norm, or a
  normwise backward error of 1e-15 where an ill-conditioned K makes the residual stall at
  round-off level first (the accuracy of a direct solve). Newton's
  direction then has the accuracy of a direct solve for its purposes (Newton stops at a
  relative residual of 1e-10, so an inner error of 1e-12 costs it no iteration), and an
  implicit-differentiation tangent or adjoint has a relative error of about κ · 1e-12. The
  backward error that :class:`~jaxmorph.solve.backends.base.HostBackend` checks then sits well
  below its limit, so no refinement step (another Krylov solve) is spent.

The hierarchy is built in :meth:`AMGBackend._factor_values` (once per matrix, like a
factorisation) and reused for every right-hand side with those values (Newton's direction,
then the adjoint solves at the converged state). A Krylov solve that does not converge raises
:class:`~jaxmorph.solve.backends.base.LinearSolverError` with what was reached.
"""

from __future__ import annotations

import importlib.util
import logging
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxmorph.solve.backends.base import HostBackend, LinearSolverError

__all__ = ["AMGBackend", "rigid_body_modes"]

#: set-up and solve timings at INFO (benchmarks turn it on to follow a long solve)
log = logging.getLogger(__name__)


def rigid_body_modes(coords: np.ndarray, components: np.ndarray) -> np.ndarray:
    """The rigid-body motions restricted to some DOFs: (n, 3) in 2D (2 translations, 1 rotation),
    (n, 6) in 3D (3 translations, 3 rotations), for DOFs moving node ``coords[i]`` (n, d) in
    direction ``components[i]``. Coordinates are taken about their centroid (better scaled
    candidates; the span is the same)."""
    X = np.asarray(coords, np.float64)
    c = np.asarray(components)
    n, d = X.shape
    X = X - X.mean(axis=0) if n else X
    e = [(c == k).astype(np.float64) for k in range(d)]
    if d == 2:
        x, y = X.T
        return np.stack([e[0], e[1], -y * e[0] + x * e[1]], axis=1)
    x, y, z = X.T
    rot = [-y * e[0] + x * e[1],  # about z
           -z * e[1] + y * e[2],  # about x
           z * e[0] - x * e[2]]   # about y
    return np.stack(e + rot, axis=1)


class AMGBackend(HostBackend):
    """pyamg smoothed aggregation with rigid-body modes, preconditioning CG (GMRES fallback).

    See the module docstring for the reasons behind each choice.
    """

    name = "amg"
    #: a growth tangent with a few negative eigenvalues (far from equilibrium) is solved; a
    #: strongly indefinite or saddle-point matrix is not what smoothed aggregation is for
    #: (tests/test_linear_backends.py skips those for it)
    supports_indefinite = False
    #: relative residual ‖b − Ax‖ / ‖b‖ each solve reaches
    rtol: float = 1e-12
    #: ... or normwise backward error reached (what a backward-stable direct solve gives, ~1e-16,
    #: within a factor of ten)
    backward_tol: float = 1e-15
    #: CG iterations before GMRES takes over
    cg_max_iter: int = 300
    #: ... once CG has met negative curvature (pᵀAp < 0: a strongly indefinite tangent far from
    #: equilibrium, e.g. just after a full growth step), CG stops at this many iterations and
    #: no GMRES follows: there multigrid converges slowly if at all (490,050 DOFs: 300 CG + 500
    #: GMRES iterations, no convergence, 20 minutes; 114,444 DOFs: 150 GMRES iterations, 62 s,
    #: no convergence), and failing soon lets the continuation cut its step, after which the
    #: tangent is definite again
    indefinite_max_iter: int = 150
    #: ... unless by then the relative residual is below this: a mildly indefinite matrix (the
    #: unstable equilibrium of a strip clamped at both ends, two negative eigenvalues: 5.5e-11
    #: at 150 iterations) converges, only more slowly, and CG carries on to cg_max_iter
    indefinite_progress: float = 1e-6
    #: GMRES restart length and total iterations of the fallback
    gmres_restart: int = 50
    gmres_max_iter: int = 500
    #: the Krylov tolerance already meets the backward-error limit: refinement would be another
    #: full Krylov solve, so allow at most one, and only above the limit itself
    refine_above: float = 1e-10
    max_refine: int = 1
    #: pyamg options (see :func:`pyamg.smoothed_aggregation_solver`)
    smooth: str = "energy"
    #: the coarsest level is solved with a dense pseudo-inverse (robust for a singular or
    #: indefinite coarse operator); keep it small: its SVD is cubic (651 rows: 3 s on 2 cores)
    max_coarse: int = 60

    def __init__(self, pattern):
        super().__init__(pattern)
        self._ml = None
        self._A32 = None
        self._index32 = None
        self._binf = 0.0
        self._negative_curvature = False
        self.krylov_iterations: list[int] = []  # per solve, for tests and benchmarks
        self.gmres_fallbacks = 0
        self.setup_seconds = 0.0

    def _near_null_space(self):
        X = self.pattern.dof_coordinates
        if X is None:
            return None
        return rigid_body_modes(X, self.pattern.dof_components)

    def _factor_values(self, data):
        import pyamg

        p = self.pattern
        if self._index32 is None:
            self._index32 = (p.indices.astype(np.int32), p.indptr.astype(np.int32))
        # int32 indices (what pyamg's kernels take, kept once) sharing the values: no copy
        self._A32 = sp.csr_matrix((data, *self._index32), shape=(p.n, p.n))
        t0 = time.perf_counter()
        self._ml = None
        self._ml = pyamg.smoothed_aggregation_solver(
            self._A32, B=self._near_null_space(), symmetry="hermitian", smooth=self.smooth,
            max_coarse=self.max_coarse, keep=False)
        self.setup_seconds = time.perf_counter() - t0
        log.info("amg: hierarchy of n = %d in %.2f s, levels %s", p.n, self.setup_seconds,
                 [int(lvl.A.shape[0]) for lvl in self._ml.levels])

    # ---------------------------------------------------------------- the preconditioner
    def _vcycle(self, b: np.ndarray) -> np.ndarray:
        """One V-cycle from a zero guess (pyamg's ``solve`` would add two residual norms and a
        mat-vec per application)."""
        levels = self._ml.levels
        bs, xs = [b], []
        for lvl in levels[:-1]:
            x = np.zeros_like(bs[-1])
            lvl.presmoother(lvl.A, x, bs[-1])
            xs.append(x)
            bs.append(lvl.R @ (bs[-1] - lvl.A @ x))
        x = np.asarray(self._ml.coarse_solver(levels[-1].A, bs[-1])).reshape(bs[-1].shape)
        for k in range(len(levels) - 2, -1, -1):
            lvl = levels[k]
            xk = xs[k]
            xk += lvl.P @ x
            lvl.postsmoother(lvl.A, xk, bs[k])
            x = xk
        return x

    # ---------------------------------------------------------------- Krylov
    def _done(self, x, r, bn) -> bool:
        """Relative residual ≤ :attr:`rtol`, or normwise backward error
        ``‖r‖∞ / (‖A‖∞ ‖x‖∞ + ‖b‖∞)`` ≤ :attr:`backward_tol` — where K is ill-conditioned (a
        thin strip in bending) the residual of a Krylov method stalls above rtol at round-off
        level, and x is then as accurate as a backward-stable direct solve makes it."""
        if np.linalg.norm(r) <= self.rtol * bn:
            return True
        return float(np.max(np.abs(r))) <= self.backward_tol * (self._anorm * float(np.max(np.abs(x))) + self._binf)

    def _cg(self, b, bn):
        """Preconditioned CG; (x, converged, iterations)."""
        A, M = self._A32, self._vcycle
        x = np.zeros_like(b)
        r = b.copy()
        z = M(r)
        p = z.copy()
        rz = float(r @ z)
        self._negative_curvature = False
        limit = self.cg_max_iter
        for k in range(1, self.cg_max_iter + 1):
            q = A @ p
            pq = float(p @ q)
            if not (np.isfinite(pq) and pq != 0.0 and np.isfinite(rz) and rz != 0.0):
                return x, False, k
            if pq < 0 and not self._negative_curvature:
                self._negative_curvature = True
                limit = min(limit, self.indefinite_max_iter)
            if k > limit:
                if np.linalg.norm(r) > self.indefinite_progress * bn:
                    return x, False, k - 1
                limit = self.cg_max_iter  # converging: the ordinary budget
                self._negative_curvature = False  # and the GMRES fallback after it
            alpha = rz / pq
            x += alpha * p
            r -= alpha * q
            if self._done(x, r, bn):
                # the recurrence residual drifts from the true one: confirm with the true one
                r = b - A @ x
                if self._done(x, r, bn):
                    return x, True, k
            z = M(r)
            rz_new = float(r @ z)
            p *= rz_new / rz
            p += z
            rz = rz_new
        return x, False, self.cg_max_iter

    def _gmres(self, b, x0, bn):
        n = self.pattern.n
        M = spla.LinearOperator((n, n), matvec=self._vcycle, dtype=np.float64)
        count = [0]
        x, _ = spla.gmres(self._A32, b, x0=x0, rtol=self.rtol, atol=0.0, M=M,
                          restart=self.gmres_restart,
                          maxiter=max(1, self.gmres_max_iter // self.gmres_restart),
                          callback=lambda _: count.__setitem__(0, count[0] + 1),
                          callback_type="pr_norm")
        ok = bool(np.all(np.isfinite(x))) and self._done(x, b - self._A32 @ x, bn)
        return x, ok, count[0]

    def _solve_one(self, b):
        bn = float(np.linalg.norm(b))
        self._binf = float(np.max(np.abs(b))) if b.size else 0.0
        if bn == 0.0:
            self.krylov_iterations.append(0)
            return np.zeros_like(b)
        t0 = time.perf_counter()
        x, ok, its = self._cg(b, bn)
        log.info("amg: CG %s in %d iterations, %.2f s, relative residual %.1e%s",
                 "converged" if ok else "stopped", its, time.perf_counter() - t0,
                 np.linalg.norm(b - self._A32 @ x) / bn, " (negative curvature)" if self._negative_curvature else "")
        if not ok and not self._negative_curvature:
            self.gmres_fallbacks += 1
            x0 = x if np.all(np.isfinite(x)) else np.zeros_like(b)
            x, ok, its2 = self._gmres(b, x0, bn)
            its += its2
        self.krylov_iterations.append(its)
        if not ok:
            rel = float(np.linalg.norm(b - self._A32 @ x) / bn) if np.all(np.isfinite(x)) else float("nan")
            raise LinearSolverError(
                f"{self.name}: the AMG-preconditioned Krylov solve did not converge (relative residual "
                f"{rel:.1e} after {its} iterations of CG then GMRES, target {self.rtol:.0e}; "
                f"n = {self.pattern.n}): the tangent is singular or too badly conditioned for the "
                f"multigrid preconditioner — check the constraints for an unconstrained rigid-body "
                f"motion, or use a direct solver (linear_solver='pardiso' / 'superlu')")
        return x

    def _raw_solve(self, b):
        b = np.asarray(b, np.float64)
        if b.ndim == 1:
            return self._solve_one(b)
        return np.stack([self._solve_one(np.ascontiguousarray(b[:, j])) for j in range(b.shape[1])], axis=1)

    def _free(self):
        self._ml = None
        self._A32 = None
        self._index32 = None

    def _info(self):
        out = dict(krylov_iterations=list(self.krylov_iterations), gmres_fallbacks=self.gmres_fallbacks,
                   setup_seconds=self.setup_seconds)
        if self._ml is not None:
            out.update(levels=[int(lvl.A.shape[0]) for lvl in self._ml.levels],
                       operator_complexity=float(self._ml.operator_complexity()))
        return out


#: registered where pyamg is installed (a core dependency); imported only when a hierarchy is
#: built (importing it costs 0.2 s and 17 MiB that a direct-solver run need not pay)
BACKENDS: tuple = (AMGBackend,) if importlib.util.find_spec("pyamg") is not None else ()
EXTRAS: tuple = ()
