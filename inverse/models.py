"""Forward models for the inverse tools: ``metrics(theta) -> dict of JAX scalars``.

A forward model (:class:`ForwardModel`) names its parameters (``param_names``), builds the
problem for a parameter vector (``problem(theta)``) and measures an equilibrium
(``measures(theta, u)``). Everything else is derived, on the engine's one equilibrium route:

* ``metrics(theta)`` — a pure function, a cold solve: compose it with ``jax.grad``/``jacfwd``
  (implicit differentiation, one adjoint solve per gradient);
* ``solve(theta, start)`` — the free DOFs and a status, warm-started from a nearby equilibrium
  ``start`` (``model.start(theta_prev, u_prev)``) along the parameter path, with the cold
  continuation as fallback; compiled once for warm and cold;
* ``metrics_at(theta, u)`` — metrics of a known equilibrium, differentiable in ``theta`` by the
  implicit tangent at ``u`` (no new solve): fits and sensitivities take Jacobians this way.

``metrics`` also returns ``ok`` (did the solve converge) so that sweeps record failures instead
of raising.
"""

from __future__ import annotations

import abc
from functools import cached_property

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import stretches_by_region
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import rectangle
from jaxmorph.solid import solid_problem
from jaxmorph.solve import Continuation, NewtonOptions, Start
from jaxmorph.solve.implicit import at_equilibrium, equilibrium_with_status

PARAM_NAMES = ("lR", "lh", "lz")


def _triple(theta, names):
    """(λR, λh, λz) from a vector over ``names`` (absent components are 1)."""
    lam = jnp.ones(3)
    for i, n in enumerate(names):
        lam = lam.at[PARAM_NAMES.index(n)].set(theta[i])
    return lam


def canonical_names(names) -> tuple[str, ...]:
    from jaxmorph.inverse.params import _component

    out = tuple(_component(n) for n in names)
    if len(set(out)) != len(out):
        raise ParameterError(f"parameter names repeat: {names}")
    return out


class ForwardModel(abc.ABC):
    """θ ↦ problem ↦ equilibrium ↦ metrics. Subclasses set ``param_names``, ``opts``, ``policy``
    and implement :meth:`problem` and :meth:`measures`."""

    param_names: tuple[str, ...]
    opts: NewtonOptions = NewtonOptions()
    policy: Continuation = Continuation()

    @abc.abstractmethod
    def problem(self, theta):
        """The energy problem at parameters ``theta`` (P,)."""

    @abc.abstractmethod
    def measures(self, theta, u) -> dict:
        """Scalar metrics of the equilibrium free DOFs ``u`` (differentiable JAX functions)."""

    # -- derived -------------------------------------------------------------------------------
    def metrics(self, theta) -> dict:
        """Metrics of the equilibrium at ``theta``, from a cold solve (pure, differentiable)."""
        u, status = equilibrium_with_status(self.problem(theta), None, self.opts, self.policy)
        return dict(self.measures(theta, u), ok=status.converged)

    def start(self, theta, u) -> Start:
        """A warm start from the equilibrium ``u`` at ``theta`` (``u = None``: a cold start)."""
        p = self.problem(theta)
        return Start.cold(p) if u is None else Start(p, jnp.asarray(u, jnp.float64))

    @cached_property
    def _solve(self):
        def run(theta, start_theta, start_u, active, fresh):
            p = self.problem(theta)
            start = Start(self.problem(start_theta), start_u, active, fresh)
            return equilibrium_with_status(p, start, self.opts, self.policy)

        return eqx.filter_jit(run)

    def solve(self, theta, start_theta=None, start_u=None, fresh: bool = False):
        """``(u, EquilibriumStatus)`` at ``theta``, path-followed from the equilibrium ``start_u`` at
        ``start_theta`` when given (cold otherwise); one compiled program for both. ``fresh``: the
        start is this model's last solve (its factors are still held: a sweep's previous point)."""
        theta = jnp.asarray(theta, jnp.float64)
        active = start_u is not None
        st = theta if start_theta is None else jnp.asarray(start_theta, jnp.float64)
        su = jnp.zeros(self.n_free) if start_u is None else jnp.asarray(start_u, jnp.float64)
        return self._solve(theta, st, su, jnp.asarray(active), jnp.asarray(bool(fresh and active)))

    @cached_property
    def n_free(self) -> int:
        # by abstract evaluation: building a problem eagerly compiles each of its small ops
        # (~60 programs, 1.6 s in a fresh sweep worker)
        shape = jax.eval_shape(self.problem, jax.ShapeDtypeStruct((len(self.param_names),), jnp.float64))
        return int(shape.n_free)

    def metrics_at(self, theta, u) -> dict:
        """Metrics of the known equilibrium ``u`` at ``theta``; derivatives in ``theta`` by the
        implicit tangent at ``u`` (no new solve)."""
        p = self.problem(theta)
        return self.measures(theta, at_equilibrium(p, u, self.opts))

    @cached_property
    def metrics_at_jit(self):
        return jax.jit(self.metrics_at)

    def state(self, theta):
        """(deformed coordinates, converged) from a cold solve."""
        p = self.problem(theta)
        u, status = equilibrium_with_status(p, None, self.opts, self.policy)
        return self.deformed(theta, u), status.converged

    def deformed(self, theta, u):
        """Deformed nodal coordinates of the equilibrium ``u``."""
        return jnp.asarray(self.mesh.points) + self.problem(theta).full_displacement(u)

class Bilayer2D(ForwardModel):
    """A small demonstration model (fast, for tests and examples): a plane-strain strip
    [0, 1] × [0, 0.1] mm whose lower half grows by (λR, λh, λz) = (λ across, λ along, out of plane
    — unused) in the (y, x, z) frame, held by symmetry at x = 0. Metrics: tip deflection, tip axial
    displacement, and the thickness ratio of the two layers at midspan.
    """

    def __init__(self, n: int = 12, names=("lR", "lh"), opts: NewtonOptions = NewtonOptions(),
                 policy: Continuation = Continuation()):
        self.param_names = canonical_names(names)
        self.mesh = mesh = rectangle(n, 2, (1.0, 0.1), "tri6")
        self.lower = np.asarray(mesh.points[mesh.cells[:, :3], 1].mean(axis=1) < 0.05)
        frame = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns e_R=y, e_h=x, e_z
        self.base = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3),
                                  [symmetry("left", 0), fix(np.array([nearest_node(mesh, (0, 0))]), 1)],
                                  frames=frame)
        self.tip = nearest_node(mesh, (1.0, 0.05))
        self.mid = [nearest_node(mesh, (0.5, y)) for y in (0.0, 0.05, 0.1)]
        self.opts, self.policy = opts, policy

    def problem(self, theta):
        lam = _triple(jnp.asarray(theta, jnp.float64), self.param_names)
        s = jnp.where(jnp.asarray(self.lower)[:, None, None], lam, 1.0)
        return self.base.with_stretches(jnp.broadcast_to(s, self.base.growth.stretches.shape))

    @property
    def surface_nodes(self) -> np.ndarray:
        return np.unique(np.concatenate([self.mesh.facet_nodes(s) for s in ("top", "bottom", "right")]))

    def measures(self, theta, u) -> dict:
        x = self.deformed(theta, u)
        a, b, c = self.mid
        return dict(tip_deflection=x[self.tip, 1] - 0.05, tip_extension=x[self.tip, 0] - 1.0,
                    thickness_ratio=jnp.linalg.norm(x[b] - x[a]) / jnp.linalg.norm(x[c] - x[b]))


class Stomach3DForward(ForwardModel):
    """The 3D stomach tube of :mod:`jaxmorph.scenarios.stomach` with the LEFT side's stretch
    ratios as parameters (``names`` ⊂ lR, lh, lz; the others 1). Metrics: bending angle (rad),
    endoderm and mesoderm left/right width ratios, volume ratio."""

    def __init__(self, names=PARAM_NAMES, params=None, opts: NewtonOptions = NewtonOptions(),
                 policy: Continuation = Continuation()):
        from jaxmorph.scenarios.stomach import LEFT_REGIONS, Stomach3DModel, Stomach3DParams

        self.param_names = canonical_names(names)
        self.model = Stomach3DModel(params or Stomach3DParams())
        self.left_regions = LEFT_REGIONS
        self.opts, self.policy = opts, policy

    @property
    def mesh(self):
        return self.model.mesh

    def problem(self, theta):
        lam = _triple(jnp.asarray(theta, jnp.float64), self.param_names)
        s = stretches_by_region(self.model.mesh, self.model.n_quad, {r: lam for r in self.left_regions})
        return self.model.base.with_stretches(s)

    @property
    def surface_nodes(self) -> np.ndarray:
        """Nodes of the outer (serosal) surface: what an imaged outline would show."""
        return self.model.mesh.facet_nodes("outer")

    def measures(self, theta, u) -> dict:
        x = self.deformed(theta, u)
        m = self.model.metrics
        out = dict(bending_angle=m.bending_angle(x), volume_ratio=m.volume_ratio(x))
        out.update({f"{k}_ratio": v for k, v in m.width_ratios(x).items()})
        return out


class LungForward(ForwardModel):
    """The lung-bud chain of :mod:`jaxmorph.scenarios.lung` (transport → flux → growth → thick
    shell), differentiable in θ ⊂ (beta, k, D): the growth-law coefficient, the pleural production
    and the mesenchyme's diffusivity. Metrics: tip extension (µm), relative change of the top-view
    aspect ratio, and the flux at the tip (in units of k)."""

    PARAMS = ("beta", "k", "D")

    def __init__(self, names=("beta",), params=None, opts: NewtonOptions = NewtonOptions()):
        from jaxmorph.scenarios.lung.model import LungModel, LungParams

        names = tuple(names)
        bad = [n for n in names if n not in self.PARAMS]
        if bad or len(set(names)) != len(names):
            raise ParameterError(f"lung parameters must be distinct names among {self.PARAMS}, got {names}")
        self.param_names = names
        self.model = LungModel(params or LungParams())
        self.opts, self.policy = opts, self.model.policy

    @property
    def mesh(self):
        return self.model.roi

    def theta_dict(self, theta):
        th = self.model.theta()
        for i, n in enumerate(self.param_names):
            th[n] = jnp.asarray(theta, jnp.float64)[i]
        return th

    def problem(self, theta):
        return self.model.problem(self.theta_dict(theta))

    def measures(self, theta, u) -> dict:
        th = self.theta_dict(theta)
        q = self.model.flux(th["D"], th["k"])
        return dict(tip_extension=self.model.tip_extension(u), aspect_change=self.model.aspect_change(u),
                    tip_flux=q[self.model.pole] / th["k"])


MODELS = {"bilayer2d": Bilayer2D, "stomach3d": Stomach3DForward, "lung": LungForward}


def make_model(name: str, names=None, **kw):
    if name not in MODELS:
        raise ParameterError(f"unknown forward model {name!r}; known: {sorted(MODELS)}")
    return MODELS[name](names=names, **kw) if names is not None else MODELS[name](**kw)
