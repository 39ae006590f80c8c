"""Flux-driven growth of the lung-bud epithelium (thesis §5.2.3–5.2.6), differentiable end to end.

Chain (every step a JAX function of the parameters θ = (D, k, β), so ``jax.grad`` goes through the
transport solve, the flux projection and the shell equilibrium):

1. transport: ``D ∇²c = 0`` in the mesenchyme, ``n·D∇c = k`` on the pleura, ``c = 0`` on the
   epithelium, no flux on the ROI sides, bottom and symmetry plane (tet10,
   :class:`~jaxmorph.transport.DiffusionOperator`);
2. the morphogen flux *into* the epithelium ``q = −n·D∇c`` (n the mesenchyme's outward normal),
   from the consistent residual at the epithelial nodes, L2-projected onto the P1 trace
   (:func:`~jaxmorph.transport.flux_projection`); shell node a takes the value of the transport
   node at its basal point (the meshes share one lattice, so the map is exact);
3. growth law (assumed; the thesis gives none): in-plane isotropic stretch

       λ(ξ, ζ) = 1 + β · w(ζ) · q(ξ) / q_ref,        G = diag(λ, λ, 1) in the shell frame,

   with q interpolated by the shell's P2 shape functions at the in-plane quadrature points and
   w(ζ) = 1 (``uniform``), (1 + ζ)/2 (``basal``: growth where the morphogen arrives) or
   (1 − ζ)/2 (``apical``). With the default q_ref = k the law reads "β times the flux in units of
   the pleural production"; since the flux pattern of this linear problem does not depend on a
   uniform D, neither does the shape;
4. mechanics: the thick shell (P2 quadratic-director, compressible neo-Hookean, E = 1 kPa,
   ν = 0.45 assumed; through-thickness order p from the thickness by the shell's
   :func:`~jaxmorph.shell.default_order` unless ``order`` is given) with the half-domain conditions of Fig. 5.9: the cut edges (y = 0) are
   symmetry planes (no normal displacement, no rotation), the tubule's base (z = 0) cannot move
   along z, everything else is traction free; the tip (on the symmetry plane) is held in it, and
   its x displacement is fixed (zero by symmetry) to remove the remaining rigid translation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from jaxtyping import Array, Float

from jaxmorph.arrays import broadcast_device, device_array
from jaxmorph.errors import ParameterError
from jaxmorph.materials import NeoHookean
from jaxmorph.scenarios.lung.geometry import RESOLUTIONS, LungGeometry, LungResolution
from jaxmorph.scenarios.lung.meshes import epithelium_mesh, match_nodes, roi_mesh
from jaxmorph.shell import default_order, fix, shell_problem, symmetry_plane
from jaxmorph.solve import Continuation, NewtonOptions, solve
from jaxmorph.solve.implicit import equilibrium
from jaxmorph.transport import DiffusionOperator, diffusion_operator, facet_quadrature, solve_diffusion
from jaxmorph.transport import edge_midpoints
from jaxmorph.elements import get_element

__all__ = ["LungParams", "LungModel", "PROFILES", "FluxProjection", "epithelial_flux"]

PROFILES = ("uniform", "basal", "apical")


@dataclass(frozen=True)
class LungParams:
    """Everything that defines one lung run besides the geometry (units: µm, s, Pa).

    Attributes:
        geometry: :class:`LungGeometry` (case, L, Φ, ...).
        resolution: ``coarse|medium|fine`` or a :class:`LungResolution`.
        D: diffusivity (µm²/s); k: production flux on the pleura (concentration·µm/s).
        beta: growth per unit q/q_ref; q_ref: reference flux (default k, see the module doc).
        profile: through-thickness weight w(ζ), one of :data:`PROFILES`.
        E, nu: shell material (compressible neo-Hookean).
        order: p, the polynomial order through the thickness (≥ 2); None (default): the shell's
            :func:`~jaxmorph.shell.default_order` from the largest thickness × curvature of the
            epithelium mesh (p = 3–6 on the thesis geometries, where Φ/R reaches 0.3–1.2).
        steps: growth continuation steps.
    """

    geometry: LungGeometry = field(default_factory=LungGeometry)
    resolution: str | LungResolution = "coarse"
    D: float = 1.0
    k: float = 1.0
    beta: float = 0.1
    q_ref: float | None = None
    profile: str = "uniform"
    E: float = 1000.0
    nu: float = 0.45
    order: int | None = None
    steps: int = 2

    def __post_init__(self):
        for name in ("D", "k", "E"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"lung: {name} must be a finite number > 0, got {v!r}")
        if not math.isfinite(self.beta):
            raise ParameterError(f"lung: beta must be finite, got {self.beta!r}")
        if self.q_ref is not None and not (math.isfinite(self.q_ref) and self.q_ref > 0):
            raise ParameterError(f"lung: q_ref must be > 0, got {self.q_ref!r}")
        if not (-1.0 < self.nu < 0.5):
            raise ParameterError(f"lung: Poisson ratio must lie in (-1, 0.5), got {self.nu!r}")
        if self.profile not in PROFILES:
            raise ParameterError(f"lung: unknown growth profile {self.profile!r}; known: {', '.join(PROFILES)}")
        if self.order is not None and not (isinstance(self.order, int) and self.order >= 2):
            raise ParameterError(f"lung: order (p through the thickness) must be an integer >= 2 (p = 1 locks), "
                                 f"got {self.order!r}")
        if isinstance(self.resolution, str) and self.resolution not in RESOLUTIONS:
            raise ParameterError(f"lung: unknown resolution {self.resolution!r}; known: {', '.join(RESOLUTIONS)}")

    @property
    def reference_flux(self) -> float:
        return float(self.k if self.q_ref is None else self.q_ref)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["geometry"] = self.geometry.to_dict()
        d["q_ref"] = self.reference_flux
        return d


class FluxProjection(eqx.Module):
    """The P1 trace projection of a boundary residual as a JAX map r (N,) -> φ (n_out,).

    φ_corners = M1⁻¹ (r_c + ½ Σ_mid r_m) with M1 the P1 boundary mass matrix (dense inverse: the
    boundary has few corner nodes); midside values average their edge; ``out`` picks the nodes
    returned (the shell's partners)."""

    corners: jnp.ndarray  # (nc,) transport node ids of the facet corners
    Minv: jnp.ndarray  # (nc, nc)
    mid_nodes: jnp.ndarray  # (nm,)
    mid_ends: jnp.ndarray  # (nm, 2) positions of the edge's corners in ``corners``
    out_kind: jnp.ndarray  # (n_out,) 0: corner, 1: midside
    out_pos: jnp.ndarray  # (n_out,) position in corners / mid_nodes

    def __call__(self, r: Float[Array, " N"]) -> Float[Array, " n_out"]:
        R1 = r[self.corners]
        rm = r[self.mid_nodes]
        R1 = R1.at[self.mid_ends[:, 0]].add(0.5 * rm).at[self.mid_ends[:, 1]].add(0.5 * rm)
        phi_c = self.Minv @ R1
        phi_m = 0.5 * (phi_c[self.mid_ends[:, 0]] + phi_c[self.mid_ends[:, 1]])
        return jnp.where(self.out_kind == 0, phi_c[self.out_pos], phi_m[jnp.minimum(self.out_pos,
                                                                                     phi_m.shape[0] - 1)])


def epithelial_flux(operator: DiffusionOperator, projection: FluxProjection, D, k) -> Float[Array, " n_out"]:
    """q = −n·D∇c into the epithelium at the projection's output nodes, for a uniform (or per-cell)
    diffusivity D and the pleural production k (a pure function of its pytree arguments; one
    compiled program, numbers passed as arrays so that a new value does not recompile)."""
    return _epithelial_flux(operator, projection, device_array(D, np.float64), device_array(k, np.float64))


@eqx.filter_jit
def _epithelial_flux(operator, projection, D, k):
    Dc = jnp.broadcast_to(D, (operator.cells.shape[0],))
    kk = jnp.reshape(k, (1,))
    c = operator.solve(Dc, kk)
    return -projection(operator.reaction(Dc, c, kk))


@eqx.filter_jit
def _in_plane_stretch(N, cells, weight, q, beta, reference_flux):
    qq = jnp.einsum("qa,ea->eq", N, q[cells])  # (E, Q)
    return 1.0 + beta * qq[:, :, None] * weight[None, None, :] / reference_flux


@eqx.filter_jit
def _isotropic_in_plane(lam):
    return jnp.stack([lam, lam, jnp.ones_like(lam)], axis=-1)


def _flux_projection(mesh, name: str, out_nodes: np.ndarray) -> FluxProjection:
    fq = facet_quadrature(mesh, name)
    fac = fq.facets
    corners = np.unique(fac[:, :3])
    pos = -np.ones(mesh.n_points, np.int64)
    pos[corners] = np.arange(corners.size)
    s, _ = get_element("tri6").rule(4)
    N1 = get_element("tri3").N(s)
    Me = np.einsum("fq,qa,qb->fab", fq.wdet, N1, N1)
    c = pos[fac[:, :3]]
    M = sp.csr_matrix((Me.ravel(), (np.repeat(c, 3, axis=1).ravel(), np.tile(c, (1, 3)).ravel())),
                      shape=(corners.size, corners.size)).toarray()
    mids, ends = edge_midpoints(fac)
    mpos = -np.ones(mesh.n_points, np.int64)
    mpos[mids] = np.arange(mids.size)
    kind = np.where(pos[out_nodes] >= 0, 0, 1)
    opos = np.where(kind == 0, pos[out_nodes], mpos[out_nodes])
    if np.any(opos < 0):
        raise ParameterError("flux projection: some output nodes are not on the facet set")
    return FluxProjection(corners=device_array(corners), Minv=device_array(np.linalg.inv(M)),
                          mid_nodes=device_array(mids), mid_ends=device_array(pos[ends]),
                          out_kind=device_array(kind), out_pos=device_array(opos))


class LungModel:
    """Meshes, operators and the shell problem of one lung geometry; see the module docstring.

    ``flux(D, k)`` -> q at the shell nodes; ``stretches(q, beta)``; ``problem(theta)``; ``solve()``
    (Newton with continuation, for the CLI) and ``equilibrium(theta)`` (implicitly differentiable).
    """

    def __init__(self, params: LungParams = LungParams()):
        self.params = params
        g = params.geometry
        self.geometry = g
        res = RESOLUTIONS[params.resolution] if isinstance(params.resolution, str) else params.resolution
        self.resolution = res
        self.roi = roi_mesh(g, res)
        self.shell_mesh = epithelium_mesh(g, res)
        self.partner = match_nodes(self.shell_mesh, self.roi, g)  # transport node of each shell node
        self.operator = diffusion_operator(self.roi, ["epithelium"], ["pleura"])
        self.projection = _flux_projection(self.roi, "epithelium", self.partner)
        self.pole = int(self.shell_mesh.node_sets["pole"][0])
        mat = NeoHookean.from_E_nu(params.E, params.nu)
        # the pole lies on the symmetry plane (whatever θ its parameters carry): constrain it too
        bcs = [symmetry_plane("symmetry0", 1), symmetry_plane("symmetry1", 1), symmetry_plane("pole", 1),
               symmetry_plane("base", 2), fix("pole", orders=0, components=0)]
        self.order = default_order(self.shell_mesh) if params.order is None else int(params.order)
        self.base_problem = shell_problem(self.shell_mesh, mat, bcs, order=self.order)
        zeta = np.asarray(self.base_problem.zeta)
        w = {"uniform": np.ones_like(zeta), "basal": 0.5 * (1 + zeta), "apical": 0.5 * (1 - zeta)}[params.profile]
        self.weight = device_array(w)

    # -- sizes ---------------------------------------------------------------------------------
    def sizes(self) -> dict:
        return {"transport_nodes": self.roi.n_points, "transport_cells": self.roi.n_cells,
                "transport_cell_type": self.roi.cell_type, "shell_nodes": self.shell_mesh.n_points,
                "shell_cells": self.shell_mesh.n_cells, "shell_dofs": self.base_problem.n_free, "order": self.order}

    def theta(self, **kw) -> dict:
        """Default differentiable parameters {D, k, beta} (overridden by ``kw``)."""
        p = self.params
        th = {"D": device_array(p.D, np.float64), "k": device_array(p.k, np.float64),
              "beta": device_array(p.beta, np.float64)}
        th.update({k: device_array(v, np.float64) for k, v in kw.items()})
        return th

    # -- transport -----------------------------------------------------------------------------
    def concentration(self, D, k) -> Float[Array, " N"]:
        Dc = broadcast_device(D, (self.roi.n_cells,))
        return self.operator.solve(Dc, jnp.reshape(device_array(k, np.float64), (1,)))

    def flux(self, D, k, operator: DiffusionOperator | None = None,
             projection: FluxProjection | None = None) -> Float[Array, " n_shell"]:
        """q = −n·D∇c into the epithelium at the shell nodes (P1 projection of the residual).

        ``operator``/``projection``: the transport operator and flux projection of the ROI mesh
        with moved nodes (same cells and boundary sets; see
        :mod:`jaxmorph.scenarios.lung.growth_steps`); default those of the reference mesh."""
        return epithelial_flux(self.operator if operator is None else operator,
                               self.projection if projection is None else projection, D, k)

    def transport_solution(self):
        """The numpy :class:`~jaxmorph.transport.DiffusionSolution` (for output and checks)."""
        p = self.params
        return solve_diffusion(self.roi, p.D, {"epithelium": 0.0}, {"pleura": p.k})

    # -- growth --------------------------------------------------------------------------------
    def in_plane_stretch(self, q, beta) -> Float[Array, "E Q T"]:
        """λ = 1 + β w(ζ) q / q_ref at every shell point, for the flux q (n_shell,) at the nodes."""
        prob = self.base_problem
        return _in_plane_stretch(prob.N, prob.cells, self.weight, device_array(q, np.float64),
                                 device_array(beta, np.float64), float(self.params.reference_flux))

    def stretches(self, q, beta) -> Float[Array, "E Q T 3"]:
        return _isotropic_in_plane(self.in_plane_stretch(q, beta))

    def grown_problem(self, lam: Float[Array, "E Q T"]):
        """The shell problem with the in-plane growth stretch field ``lam``: G = diag(λ, λ, 1) in
        the reference shell frame (e.g. an accumulated stretch of several growth steps)."""
        return self.base_problem.with_stretches(_isotropic_in_plane(device_array(lam, np.float64)))

    def problem(self, theta: dict | None = None):
        th = self.theta() if theta is None else theta
        q = self.flux(th["D"], th["k"])
        return self.base_problem.with_stretches(self.stretches(q, th["beta"]))

    # -- solves --------------------------------------------------------------------------------
    def solve(self, theta: dict | None = None, opts: NewtonOptions = NewtonOptions(), progress=None):
        """Newton with continuation on the growth (raises ConvergenceError with diagnostics)."""
        prob = self.problem(theta)
        lam = np.asarray(prob.growth.stretches)
        if not np.all(lam > 0):
            raise ParameterError(f"lung: the growth law gives a stretch <= 0 (min {lam.min():.3g}); lower |beta|")
        return prob, solve(prob, opts=opts, policy=self.policy, progress=progress)

    @property
    def policy(self) -> Continuation:
        return Continuation(steps=self.params.steps)

    def equilibrium(self, theta: dict, start=None, opts: NewtonOptions = NewtonOptions()):
        """The shell's free DOFs at equilibrium, differentiable with respect to ``theta``."""
        return equilibrium(self.problem(theta), start, opts, self.policy)

    # -- differentiable measures ---------------------------------------------------------------
    def tip_extension(self, u) -> Float[Array, ""]:
        """z displacement of the basal tip (µm; > 0 towards the pleura)."""
        prob = self.base_problem
        return prob.surface(u, 1.0)[self.pole, 2] - prob.reference_surface(1.0)[self.pole, 2]

    def outline_aspect(self, x) -> Float[Array, ""]:
        """Top-view aspect ratio (x extent / y extent) of points x (N, 3) of the half domain
        (y ≥ 0, mirrored: the y extent is 2 max y)."""
        return (jnp.max(x[:, 0]) - jnp.min(x[:, 0])) / (2.0 * jnp.max(x[:, 1]))

    def aspect_change(self, u) -> Float[Array, ""]:
        """Relative change of the basal outline's top-view aspect ratio, AR/AR₀ − 1."""
        prob = self.base_problem
        return self.outline_aspect(prob.surface(u, 1.0)) / self.outline_aspect(prob.reference_surface(1.0)) - 1.0
