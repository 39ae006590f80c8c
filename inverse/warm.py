"""Residuals an optimiser evaluates along its iterates: each forward solve warm-started from the
last accepted equilibrium, derivatives by implicit tangents at a known equilibrium (no new solve),
the compiled programs kept with the model's set-up."""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.params import ParameterVector

__all__ = ["SolveCounter", "WarmResidual", "metric_residual"]


class SolveCounter:
    """Counts forward equilibrium solves."""

    def __init__(self):
        self.n = 0

    def tick(self, *_):
        self.n += 1


def metric_residual(model, targets) -> Callable:
    """``(theta, u) -> weighted metric residuals`` for scalar targets, at the equilibrium ``u``
    (differentiable in theta through the implicit tangent at u)."""
    from jaxmorph.inverse.targets import weighted_residuals

    def f(theta, u):
        return weighted_residuals(model.metrics_at(theta, u), targets)

    return f


class WarmResidual:
    """``z ↦ r(z)`` for an optimiser, each forward solve path-followed from the last accepted
    equilibrium (the cold continuation is only the fallback inside the solve).

    :meth:`evaluate` solves at z and returns (residuals, u) — residuals NaN where the solve
    fails, so the optimiser backtracks; :meth:`accept` makes (z, u) the next start;
    :meth:`jacobian` and :meth:`value_and_grad` differentiate at a known equilibrium (implicit
    tangents, no new solve).
    """

    def __init__(self, model, params: ParameterVector, residual_fn: Callable, counter: SolveCounter | None = None):
        self.model, self.params = model, params
        self.counter = counter or SolveCounter()
        self.anchor = None  # (theta, u) of the last accepted equilibrium
        self._anchor_is_last = False
        self._size = None  # the number of residuals (known after the first evaluation)
        # a residual with extra coordinates (a shape target's pose) takes them after the model's:
        # z = (the model's parameters, the extras)
        self.n = n = params.size
        extra = int(getattr(residual_fn, "n_extra", 0))

        def r(z, u):
            return residual_fn(params.theta(z[:n]), u, z[n:]) if extra else residual_fn(params.theta(z), u)

        # compiled once per (model set-up, residual, parameterisation): a second fit with the same
        # residual function reuses them
        cache = model.setup.memo.setdefault("fit_compiled", {})
        key = (residual_fn, params)
        if key not in cache:
            if hasattr(residual_fn, "features"):
                cache[key] = _split_programs(model, params, residual_fn)
            else:
                cache[key] = (eqx.filter_jit(r), eqx.filter_jit(jax.jacfwd(r)),
                              eqx.filter_jit(jax.value_and_grad(lambda z, u: 0.5 * jnp.sum(r(z, u) ** 2))),
                              eqx.filter_jit(jax.jacfwd(lambda e, z, u: r(jnp.concatenate([z[:n], e]), u))))
        self._r, self._jac, self._vg, self._jac_extra = cache[key]

    def theta(self, z):
        return self.params.theta(jnp.asarray(z)[: self.n])

    def evaluate(self, z):
        theta = self.theta(z)
        # after an accepted evaluation the anchor is the last solve: its factors are held
        try:
            u, status = self.model.solve(theta, self.anchor, fresh=self._anchor_is_last)
        except ParameterError:
            if self._size is None:  # the start itself is outside the domain: the caller's error
                raise
            # an optimiser's step out of the parameters' domain (exp under- or overflow): a failed
            # evaluation, so that it backtracks
            return jnp.full(self._size, jnp.nan), None
        self._anchor_is_last = False
        self.counter.tick()
        r = self._r(z, u)
        self._size = int(np.size(r))
        if not bool(status.converged):
            return jnp.full_like(r, jnp.nan), u
        return r, u

    def residual_at(self, z, u):
        """The residuals at z with the equilibrium ``u`` given (no solve: for coordinates the
        equilibrium does not depend on, such as a target's pose)."""
        return self._r(jnp.asarray(z), u)

    def accept(self, z, u):
        # accept() follows the evaluation of z, so the anchor is the last solve only if no other
        # evaluation came in between (callers accept right after evaluating)
        self.anchor = (self.theta(z), u)
        self._anchor_is_last = True

    def jacobian(self, z, u):
        return self._jac(z, u)

    def jacobian_extra(self, z, u):
        """∂r/∂(the extra coordinates) at z, the equilibrium u held (no implicit derivative)."""
        z = jnp.asarray(z)
        return self._jac_extra(z[self.n:], z, u)

    def value_and_grad(self, z, u):
        return self._vg(z, u)


def _split_programs(model, params: ParameterVector, residual_fn):
    """The residual, Jacobian, value-and-gradient and extra-Jacobian programs of a residual in two
    parts, ``features(theta, u)`` (through the equilibrium) and ``from_features(x, extras)``.

    The features' programs (and their Jacobian through the implicit tangent, the expensive
    compilation) depend on the model, the parameters and ``residual_fn.feature_key`` only: every
    target with the same key reuses them, in this process and from the persistent cache (the
    target's data are not in them). The target's part is a small program of its own; the Jacobian
    is the chain of the two (one forward tangent of the target's part per parameter)."""
    n = params.size
    memo = model.setup.memo.setdefault("fit_features", {})
    fkey = (residual_fn.feature_key, params)
    if fkey not in memo:
        def feat(mdl, zm, u):  # the model an argument: its values are traced, not constants
            return residual_fn.features(params.theta(zm), u, mdl)

        memo[fkey] = (eqx.filter_jit(feat), eqx.filter_jit(jax.jacfwd(feat, argnums=1)))
    F, FJ = memo[fkey]
    G = eqx.filter_jit(lambda x, e: residual_fn.from_features(x, e))

    @eqx.filter_jit
    def GJ(x, e, dX):
        # forward tangents of the target's part, 32 columns at a time (memory bounded for many
        # parameters: a field of one value per cell)
        P = dX.shape[-1]
        nb = -(-P // 32)
        D = jnp.pad(dX, [(0, 0)] * (dX.ndim - 1) + [(0, nb * 32 - P)])
        D = jnp.moveaxis(D.reshape(D.shape[:-1] + (nb, 32)), -2, 0)

        def block(d):
            return jax.vmap(lambda c: jax.jvp(lambda xx: residual_fn.from_features(xx, e), (x,), (c,))[1],
                            in_axes=-1, out_axes=-1)(d)

        cols = jnp.moveaxis(jax.lax.map(block, D), 0, -2)
        cols = cols.reshape(cols.shape[:-2] + (nb * 32,))[..., :P]
        if e.shape[0] == 0:
            return cols
        return jnp.concatenate([cols, jax.jacfwd(lambda ee: residual_fn.from_features(x, ee))(e)], axis=1)

    GE = eqx.filter_jit(lambda x, e: jax.jacfwd(lambda ee: residual_fn.from_features(x, ee))(e))

    def r(z, u):
        z = jnp.asarray(z)
        return G(F(model, z[:n], u), z[n:])

    def jac(z, u):
        z = jnp.asarray(z)
        return GJ(F(model, z[:n], u), z[n:], FJ(model, z[:n], u))

    # the gradient by one adjoint: reverse mode through both parts (its cost does not grow with the
    # number of parameters); one program per target
    VG = eqx.filter_jit(jax.value_and_grad(lambda z, u: 0.5 * jnp.sum(
        residual_fn.from_features(F(model, z[:n], u), z[n:]) ** 2)))

    def vg(z, u):
        return VG(jnp.asarray(z), u)

    def jac_extra(e, z, u):
        z = jnp.asarray(z)
        return GE(F(model, z[:n], u), e)

    return r, jac, vg, jac_extra
