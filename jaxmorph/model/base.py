"""The one forward model every study uses: θ ↦ energy problem ↦ equilibrium ↦ measures.

A :class:`Model` names its parameters (``parameters``: name → default, in order), builds the
energy problem for a parameter mapping ``theta`` (``problem``) and measures an equilibrium
(``measures``). Everything else is derived on the engine's one equilibrium route
(:mod:`jaxmorph.solve.implicit`):

* ``metrics(theta)`` — a pure, differentiable function (a cold solve; ``jax.grad``/``jacfwd``
  go through the equilibrium by implicit derivatives, one linear solve per tangent or adjoint);
* ``solve(theta, start=(theta0, u0))`` — the free DOFs and a status, path-followed from a nearby
  equilibrium (fits, sweeps), cold otherwise; one compiled program for both;
* ``metrics_at(theta, u)`` — measures of a known equilibrium, differentiable in ``theta`` by the
  implicit tangent at ``u`` (no new solve): Jacobians of fits and sensitivities.

``theta`` is a mapping of names to arrays (a pytree): any subset of the model's names, the others
keeping their defaults (:meth:`Model.complete`). Names are ``<group>:<quantity>``
(:mod:`jaxmorph.model.names`); a model may accept more names than it lists as parameters (a
region's own value overriding its group's). A model is an ``eqx.Module``: its defaults are
arrays, and its set-up (mesh, base problem, measure operators) is one static object held by
identity, so that a model compiles each of its programs once.
"""

from __future__ import annotations

import abc
from typing import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import is_traced
from jaxmorph.errors import ParameterError
from jaxmorph.model.names import DOMAINS, MATERIAL, STRETCHES, check_value, domain_text, split_name
from jaxmorph.solve import Continuation, NewtonOptions, Start
from jaxmorph.solve.implicit import at_equilibrium, equilibrium, equilibrium_with_status

__all__ = ["Model", "Setup"]


class Setup:
    """A model's concrete set-up (meshes, base problem, measure operators), compared and hashed by
    identity: it is the static part of the model's pytree. ``memo`` holds what is derived from it
    once (plans, sizes)."""

    def __init__(self, **parts):
        self.__dict__.update(parts)
        self.memo: dict = {}


class Model(eqx.Module):
    """Abstract forward model. Subclasses (final) implement :attr:`names`, :meth:`problem` and
    :meth:`measures`, and may fill the hooks :meth:`field_size`, :attr:`default_group`,
    :attr:`surface_facets`, :attr:`symmetry_planes`.

    Attributes:
        values: the defaults, name → array (``()`` for a scalar, ``(n,)`` for one value per cell
            of the name's group), in the order :attr:`parameters` lists them.
        setup: the concrete set-up (:class:`Setup`).
        opts, policy: Newton options and growth continuation of every solve.
    """

    values: dict
    setup: Setup = eqx.field(static=True)
    opts: NewtonOptions = eqx.field(static=True, default=NewtonOptions())
    policy: Continuation = eqx.field(static=True, default=Continuation())

    # -- what a model provides ------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def names(self) -> tuple[str, ...]:
        """Every name ``theta`` may hold: the parameters first, then the overrides a model accepts
        (e.g. one region's value within its group)."""

    @abc.abstractmethod
    def problem(self, theta: Mapping):
        """The energy problem (:class:`~jaxmorph.solve.problem.EnergyProblem`) at ``theta``."""

    @abc.abstractmethod
    def measures(self, theta: Mapping, u) -> dict:
        """Differentiable scalar measures of the equilibrium free DOFs ``u`` at ``theta``."""

    def field_size(self, name: str) -> int | None:
        """How many values a per-cell array of ``name`` holds (None: scalars only)."""
        return None

    def point_size(self, name: str) -> int | None:
        """Quadrature points per cell where ``name`` may be given per point, as an array
        (:meth:`field_size`, Q) (None: per cell at most)."""
        return None

    @property
    def default_group(self) -> str | None:
        """The group a bare quantity (``lz``) refers to, e.g. ``left`` (None: no short names)."""
        return None

    @property
    def surface_facets(self):
        """``(facets (F, n_facet_nodes), facet type)`` of the outer surface a shape target is
        compared with (None: the model has none)."""
        return None

    @property
    def symmetry_planes(self) -> tuple:
        """``((origin (d,), normal (d,)), ...)``: the planes the model is cut along by symmetry; a
        shape target of the whole organ is compared with the surface mirrored across them."""
        return ()

    @property
    def surface_nodes(self):
        """Node indices of the outer surface (:attr:`surface_facets`; None: none)."""
        sf = self.surface_facets
        return None if sf is None else np.unique(np.asarray(sf[0]))

    def _implied(self, name: str, theta: Mapping):
        """The value an override ``name`` that ``theta`` does not hold takes (None: unknown)."""
        return None

    # -- names and values -----------------------------------------------------------------------
    def value(self, name: str, theta: Mapping | None = None):
        """The value of ``name`` at ``theta``: given, a default, or (an override) what its cells
        take from the names that cover them (a scalar where they agree)."""
        th = self.complete(theta)
        name = self.canonical(name)
        if name in th:
            return np.asarray(th[name])
        v = self._implied(name, th)
        if v is None:
            raise ParameterError(f"parameter {name} has no value at this point; give one")
        return v

    @property
    def parameters(self) -> dict:
        """name → default value (numpy), in order."""
        return {k: np.asarray(v) for k, v in self.values.items()}

    def canonical(self, name: str) -> str:
        """The model's spelling of ``name`` (aliases, short names of the default group); an unknown
        name raises ParameterError listing the model's names."""
        g, q = split_name(name)
        if g is None and q not in self.names:
            # short names: a stretch of the default group, a modulus of the whole body
            if q in STRETCHES and self.default_group is not None:
                g = self.default_group
            elif q in MATERIAL and f"all:{q}" in self.names:
                g = "all"
        full = q if g is None else f"{g}:{q}"
        if full not in self.names:
            known = ", ".join(self.parameters)
            extra = len(self.names) - len(self.values)
            more = f" (and {extra} region overrides such as {self.names[-1]})" if extra > 0 else ""
            raise ParameterError(f"unknown parameter {name!r}; this model's parameters are {known}{more}")
        return full

    def quantity(self, name: str) -> str:
        return split_name(name)[1]

    def domain(self, name: str) -> tuple[float, float]:
        """The open interval of admissible values of ``name``."""
        return DOMAINS.get(self.quantity(name), (-np.inf, np.inf))

    def complete(self, theta: Mapping | None = None) -> dict:
        """``theta`` over every default name: the defaults updated with ``theta``'s values (names
        canonicalised; shapes and, for concrete values, domains checked)."""
        out = dict(self.values)
        seen = {}
        for key, v in (theta or {}).items():
            name = self.canonical(key)
            if name in seen and seen[name] != key:
                raise ParameterError(f"parameter {name} is given twice (as {seen[name]!r} and {key!r})")
            seen[name] = key
            traced = is_traced(v)
            a = jnp.asarray(v, jnp.float64) if traced or isinstance(v, jax.Array) else np.asarray(v, np.float64)
            n = self.field_size(name)
            Q = self.point_size(name) if n else None
            if a.shape not in ((),) + (((n,),) if n else ()) + (((n, Q),) if Q else ()):
                want = "a scalar" + (f" or one value per cell of its group ({n},)" if n else "") + (
                    f" or one per quadrature point ({n}, {Q})" if Q else "")
                raise ParameterError(f"parameter {name}: expected {want}, got shape {a.shape}")
            if not traced:
                check_value(name, self.quantity(name), np.asarray(a))
            else:  # the same check on a traced value (jit, vmap, grad): the same message, at run time
                lo, hi = self.domain(name)
                a = eqx.error_if(a, ~jnp.all(jnp.isfinite(a) & (a > lo) & (a < hi)),
                                 f"parameter {name}: must be {domain_text(self.quantity(name))}")
            out[name] = a
        return out

    def replace(self, theta: Mapping) -> "Model":
        """The same model with other defaults (``--set``, a scenario); compiled programs are shared."""
        th = self.complete(theta)
        extra = sorted(set(th) - set(self.values))
        if extra:
            raise ParameterError(f"only parameters can get new defaults, not region overrides: {extra}")
        return eqx.tree_at(lambda m: m.values, self, {k: np.asarray(th[k]) for k in self.values})

    # -- derived ---------------------------------------------------------------------------------
    @property
    def n_free(self) -> int:
        """Free DOFs of the problem (by abstract evaluation: nothing is compiled)."""
        memo = self.setup.memo
        if "n_free" not in memo:
            memo["n_free"] = int(jax.eval_shape(self.problem, self.values).free.shape[0])
        return memo["n_free"]

    def metrics(self, theta: Mapping | None = None) -> dict:
        """Measures of the equilibrium at ``theta`` from a cold solve, and ``ok`` (converged).
        Pure and differentiable (implicit derivatives through the equilibrium)."""
        th = self.complete(theta)
        u, status = equilibrium_with_status(self.problem(th), None, self.opts, self.policy)
        return dict(self.measures(th, u), ok=status.converged)

    def equilibrium(self, theta: Mapping | None = None):
        """The free DOFs at equilibrium (differentiable; raises where the solve does not converge)."""
        return equilibrium(self.problem(self.complete(theta)), None, self.opts, self.policy)

    def solve(self, theta: Mapping | None = None, start=None, fresh: bool = False):
        """``(u, EquilibriumStatus)`` at ``theta``; path-followed from ``start = (theta0, u0)``, a
        nearby equilibrium, when given (the cold continuation is the fallback), cold otherwise.
        ``fresh``: ``u0`` was this process's last solve of this model (its factors are held)."""
        th = self.complete(theta)
        if start is None:
            sth, su = th, jnp.zeros(self.n_free)
        else:
            sth = self.complete(start[0])
            if set(sth) != set(th):
                raise ParameterError(f"the start's names {sorted(sth)} differ from theta's {sorted(th)}")
            su = jnp.asarray(start[1], jnp.float64)
            if su.shape != (self.n_free,):
                raise ParameterError(f"the start's free DOFs have shape {su.shape}, expected ({self.n_free},)")
        return _solve(self, th, sth, su, jnp.asarray(start is not None), jnp.asarray(bool(fresh and start is not None)))

    def equilibrium_at(self, theta: Mapping, u):
        """The known equilibrium free DOFs ``u`` at ``theta``, differentiable in ``theta`` by the
        implicit tangent (no new solve): what any function of the equilibrium is built on."""
        return at_equilibrium(self.problem(self.complete(theta)), u, self.opts)

    def metrics_at(self, theta: Mapping, u) -> dict:
        """Measures of the known equilibrium ``u`` at ``theta``, differentiable in ``theta`` by the
        implicit tangent at ``u`` (no new solve)."""
        th = self.complete(theta)
        return self.measures(th, at_equilibrium(self.problem(th), u, self.opts))

    def metrics_at_jit(self, theta: Mapping, u) -> dict:
        """:meth:`metrics_at` as one compiled program (per model and name set)."""
        return _metrics_at(self, self.complete(theta), jnp.asarray(u, jnp.float64))

    def full_displacement(self, theta: Mapping, u):
        """Nodal unknowns (N, dofs per node) of the free DOFs ``u``."""
        return self.problem(self.complete(theta)).full_displacement(u)


@eqx.filter_jit
def _solve(model, theta, start_theta, start_u, active, fresh):
    p = model.problem(theta)
    start = Start(model.problem(start_theta), start_u, active, fresh)
    return equilibrium_with_status(p, start, model.opts, model.policy)


@eqx.filter_jit
def _metrics_at(model, theta, u):
    return model.metrics_at(theta, u)


def check_known(model: Model, names) -> list[str]:
    """Canonical, distinct names of ``model`` (ParameterError otherwise)."""
    out = [model.canonical(n) for n in names]
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise ParameterError(f"parameter names repeat: {', '.join(dup)}")
    return out


def positive(model: Model, name: str) -> bool:
    lo, hi = model.domain(name)
    return lo == 0.0 and hi == np.inf
