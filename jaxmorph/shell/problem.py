"""The thick-shell growth problem: :class:`ShellProblem` (an :class:`EnergyProblem`) and its builder.

Unknowns: per node the p+1 vectors u⁰ (midsurface position), u¹ (director), u², … of
``x(ξ, ζ) = Σ_a N_a Σ_k ζ^k u_a^k``; DOF ``node·3(p+1) + 3k + i``. The solver works with the
*deviation* from the reference state (u⁰ = X, u¹ = H n/2, u^k = 0 for k ≥ 2), so ``u_free = 0``
is the reference and :meth:`ShellProblem.full_displacement` returns that deviation per node
(N, 3(p+1)); :meth:`ShellProblem.nodal_unknowns` gives the total u^k.

Energy: ``Π(u; t) = Σ_e Π_e(u, growth^t) − t f·u`` with the element energy of
:mod:`jaxmorph.shell.element` and f the dead external loads (point loads, surface tractions,
pressure, self-weight) as a linear work term; prescribed values and loads are scaled by the
continuation parameter t like the growth (λ^t).

Boundary conditions (:func:`clamp`, :func:`symmetry_plane`, :func:`fix`): a clamped edge fixes
every u^k (the whole fibre); a symmetry plane with coordinate normal m sets m·u⁰ = m·X and
m·u^k = 0 (k ≥ 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence, Union

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxmorph.constraints import prescribe, select_nodes
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.growth import Growth
from jaxmorph.materials import Material
from jaxmorph.shell.element import (ShellQuadrature, deformation_gradients, reference_jacobians,
                                    reference_state, shell_frames, shell_quadrature)
from jaxmorph.shell.mesh import ShellMesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.solve.linear import SparsePattern
from jaxmorph.solve.problem import EnergyProblem

__all__ = ["ShellProblem", "shell_problem", "ShellDirichlet", "clamp", "symmetry_plane", "fix", "PointLoad",
           "SurfaceLoad", "point_load", "surface_load", "self_weight", "pressure", "linear_response",
           "blend_isotropic", "pole_weight", "scordelis_lo_problem",
           "pinched_cylinder_problem", "pinched_hemisphere_problem"]

Where = Union[str, np.ndarray, Sequence[int], Callable[[np.ndarray], np.ndarray]]


def _select(mesh: ShellMesh, where: Where) -> np.ndarray:
    return select_nodes(mesh, where, mesh.nodes)


# ----------------------------------------------------------------------------------------------
# boundary conditions
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShellDirichlet:
    """Prescribe components ``components`` of the unknowns u^k, k in ``orders`` (empty: all) at the
    nodes ``where`` (a node/edge-set name, indices or a predicate on the points).

    ``value``: a number, one value per selected node, or a callable of the selected nodes'
    reference positions (n, 3) -> (n, 3) (component columns) or (n,). It is the *deviation*
    from the reference state unless ``absolute`` (then the value of u^k itself). Scaled by t.
    """

    where: Where
    orders: tuple = ()
    components: tuple = ()
    value: object = 0.0
    absolute: bool = False


@dataclass(frozen=True)
class _Symmetry:
    where: Where
    axis: int


def clamp(where: Where) -> ShellDirichlet:
    """Clamped edge: every u^k keeps its reference value (the whole fibre is fixed)."""
    return ShellDirichlet(where)


def symmetry_plane(where: Where, axis: int) -> _Symmetry:
    """Symmetry plane normal to coordinate ``axis``: m·u⁰ = m·X and m·u^k = 0 for k ≥ 1."""
    if int(axis) not in (0, 1, 2):
        raise ParameterError(f"symmetry plane axis must be 0, 1 or 2, got {axis}")
    return _Symmetry(where, int(axis))


def fix(where: Where, orders: Sequence[int] | int | None = None, components: Sequence[int] | int | None = None,
        value=0.0, absolute: bool = False) -> ShellDirichlet:
    """General prescribed values; see :class:`ShellDirichlet`."""
    orders = (orders,) if isinstance(orders, int) else tuple(orders or ())
    components = (components,) if isinstance(components, int) else tuple(components or ())
    return ShellDirichlet(where, orders, components, value, absolute)


def _build_constraints(mesh: ShellMesh, bcs, order: int, U_ref: np.ndarray):
    npn = 3 * (order + 1)
    n_dofs = mesh.n_points * npn
    values = np.full(n_dofs, np.nan)

    def put(nodes, k, comp, v):
        prescribe(values, nodes * npn + 3 * k + comp, v,
                  lambda i: f"node {int(nodes[i])}, order {k}, component {comp}", what="prescribed shell value")

    for bc in bcs:
        nodes = _select(mesh, bc.where)
        if isinstance(bc, _Symmetry):
            for k in range(order + 1):
                put(nodes, k, bc.axis, 0.0 if k == 0 else -U_ref[nodes, k, bc.axis])
            continue
        orders = bc.orders or tuple(range(order + 1))
        comps = bc.components or (0, 1, 2)
        v = bc.value(mesh.points[nodes]) if callable(bc.value) else bc.value
        v = np.asarray(v, float)
        for k in orders:
            if not 0 <= k <= order:
                raise ParameterError(f"order {k} out of range for p = {order}")
            for c in comps:
                if not 0 <= c < 3:
                    raise ParameterError(f"component {c} out of range")
                vc = v[:, c] if (v.ndim == 2 and v.shape[1] == 3) else v
                if bc.absolute:
                    vc = vc - U_ref[nodes, k, c]
                put(nodes, k, c, vc)
    fixed = np.nonzero(np.isfinite(values))[0]
    free = np.nonzero(~np.isfinite(values))[0]
    return free, fixed, values[fixed], n_dofs


# ----------------------------------------------------------------------------------------------
# loads (dead loads: a linear work term −t f·u)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointLoad:
    """Force ``force`` (3,) on each selected node, acting at the fibre point ζ (work f·x(ζ))."""

    where: Where
    force: tuple
    zeta: float = 0.0


@dataclass(frozen=True)
class SurfaceLoad:
    """Traction per unit *reference* area of the surface ζ: (3,), or a callable
    (points (E, Q, 3), unit normals (E, Q, 3)) -> (E, Q, 3) at that surface's quadrature points."""

    traction: object
    zeta: float = 0.0


def point_load(where: Where, force, zeta: float = 0.0) -> PointLoad:
    return PointLoad(where, tuple(np.asarray(force, float).tolist()), float(zeta))


def surface_load(traction, zeta: float = 0.0) -> SurfaceLoad:
    return SurfaceLoad(traction, float(zeta))


def self_weight(q) -> SurfaceLoad:
    """A body/self-weight load ``q`` (3,) per unit midsurface area (e.g. (0, 0, −90))."""
    return SurfaceLoad(tuple(np.asarray(q, float).tolist()), 0.0)


def pressure(p: float, side: str = "apical") -> SurfaceLoad:
    """Dead pressure ``p`` on the apical (ζ = −1, pushes along +n) or basal (ζ = +1, along −n)
    reference surface. Not a follower load: it acts along the reference normal."""
    if side not in ("apical", "basal"):
        raise ParameterError(f"pressure side must be 'apical' or 'basal', got {side!r}")
    s = 1.0 if side == "apical" else -1.0
    return SurfaceLoad(lambda X, n: s * p * n, -1.0 if side == "apical" else 1.0)


def _load_vector(mesh: ShellMesh, loads, quad: ShellQuadrature, order: int) -> np.ndarray:
    f = np.zeros((mesh.n_points, order + 1, 3))
    k = np.arange(order + 1)
    for ld in loads:
        if isinstance(ld, PointLoad):
            nodes = _select(mesh, ld.where)
            f[nodes] += (ld.zeta ** k)[None, :, None] * np.asarray(ld.force, float)[None, None, :]
        elif isinstance(ld, SurfaceLoad):
            z = np.array([ld.zeta])
            J = _jacobians_np(mesh, quad, z)[:, :, 0]  # (E, Q, 3, 3)
            cr = np.cross(J[..., 0], J[..., 1])
            dA = np.linalg.norm(cr, axis=-1)
            n = cr / dA[..., None]
            Xs = np.einsum("qa,eai->eqi", quad.N, mesh.surface_points(ld.zeta)[mesh.cells])
            tr = ld.traction(Xs, n) if callable(ld.traction) else np.broadcast_to(np.asarray(ld.traction, float), Xs.shape)
            fa = np.einsum("q,qa,eq,eqi->eai", quad.w_plane, quad.N, dA, tr)  # (E, 6, 3)
            np.add.at(f, (mesh.cells[:, :, None], k[None, None, :]),
                      (ld.zeta ** k)[None, None, :, None] * fa[:, :, None, :])
        else:
            raise ParameterError(f"unknown shell load {ld!r}")
    return f.reshape(-1)


# ----------------------------------------------------------------------------------------------
# growth helpers
# ----------------------------------------------------------------------------------------------
def blend_isotropic(stretches, weight):
    """Blend in-plane growth (λ1, λ2) towards isotropic √(λ1 λ2) (same area growth) with
    ``weight`` ∈ [0, 1] (1: unchanged, 0: isotropic); λ3 unchanged. Log-linear blend."""
    lam = jnp.asarray(stretches)
    w = jnp.asarray(weight)[..., None]
    iso = jnp.sqrt(lam[..., 0] * lam[..., 1])[..., None]
    inplane = iso ** (1 - w) * lam[..., :2] ** w
    return jnp.concatenate([inplane, lam[..., 2:]], axis=-1)


def pole_weight(points, pole, thickness) -> np.ndarray:
    """0 at ``pole``, rising smoothly (C¹) to 1 at one ``thickness`` away — the weight for
    :func:`blend_isotropic` at an umbilic point where the in-plane frame is undefined."""
    d = np.linalg.norm(np.asarray(points) - np.asarray(pole, float), axis=-1) / thickness
    s = np.clip(d, 0.0, 1.0)
    return s * s * (3 - 2 * s)


# ----------------------------------------------------------------------------------------------
# the problem
# ----------------------------------------------------------------------------------------------
def _broadcast_material(material, n_cells: int, n_points: int, layer_of_point: np.ndarray):
    """Material leaves -> (E, P). ``material``: one Material or one per layer (same class)."""
    mats = list(material) if isinstance(material, (list, tuple)) else [material]
    n_layers = int(layer_of_point.max()) + 1
    if len(mats) == 1:
        mats = mats * n_layers
    if len(mats) != n_layers:
        raise ParameterError(f"{len(mats)} materials for {n_layers} layers")
    if len({type(m) for m in mats}) != 1:
        raise ParameterError("layer materials must be of one class (e.g. all NeoHookean)")

    def stack(*leaves):
        per = [jnp.broadcast_to(jnp.asarray(l, jnp.float64), (n_cells,)) for l in leaves]
        a = jnp.stack(per, axis=-1)  # (E, L)
        return a[:, layer_of_point]  # (E, P)

    return jax.tree.map(stack, *mats)


class ShellProblem(EnergyProblem):
    """A thick-shell growth problem, ready for :func:`jaxmorph.solve.solve`.

    Build with :func:`shell_problem`. Arrays are pytree leaves (differentiable): the reference
    geometry (points, normals, thickness), material parameters (E, P), growth (E, P, ·) with
    P = Q·T points per cell, ``q * T + g`` ordering, and the load vector.
    """

    points: Float[Array, "N 3"]
    normals: Float[Array, "N 3"]
    thickness: Float[Array, " N"]
    cells: Int[Array, "E 6"]
    N: Float[Array, "Q 6"]
    dN: Float[Array, "Q 6 2"]
    zeta: Float[Array, " T"]
    D: Float[Array, "P A 3"]
    weights: Float[Array, " P"]
    material: Material
    growth: Growth
    load: Float[Array, " n"]
    free: Int[Array, " nf"]
    fixed: Int[Array, " nc"]
    fixed_values: Float[Array, " nc"]
    scatter: Int[Array, "E kk"]
    volume: Float[Array, ""]
    area: Float[Array, ""]
    layer: np.ndarray = eqx.field(static=True, converter=lambda x: tuple(int(i) for i in np.asarray(x)))
    pattern: SparsePattern = eqx.field(static=True)
    order: int = eqx.field(static=True)
    n_points: int = eqx.field(static=True)

    # -- sizes ------------------------------------------------------------------------------
    @property
    def dofs_per_node(self) -> int:
        return 3 * (self.order + 1)

    @property
    def n_dofs(self) -> int:
        return self.n_points * self.dofs_per_node

    @property
    def n_free(self) -> int:
        return int(self.free.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    @property
    def n_plane(self) -> int:
        return int(self.N.shape[0])

    @property
    def n_thick(self) -> int:
        return int(self.zeta.shape[0])

    # -- fields -----------------------------------------------------------------------------
    def full_displacement(self, u_free, t=1.0) -> Float[Array, "N d"]:
        """Deviation of the nodal unknowns from the reference state, (N, 3(p+1)) ordered
        (u⁰ − X, u¹ − H n/2, u², …), with the (t-scaled) prescribed values inserted."""
        u = jnp.zeros(self.n_dofs, dtype=u_free.dtype)
        u = u.at[self.fixed].set(t * self.fixed_values).at[self.free].set(u_free)
        return u.reshape(self.n_points, self.dofs_per_node)

    def reference_unknowns(self) -> Float[Array, "N p1 3"]:
        return reference_state(self.points, self.normals, self.thickness, self.order)

    def nodal_unknowns(self, u_free, t=1.0) -> Float[Array, "N p1 3"]:
        """The total u^k per node, (N, p+1, 3)."""
        dev = self.full_displacement(u_free, t).reshape(self.n_points, self.order + 1, 3)
        return self.reference_unknowns() + dev

    def surface(self, u_free, zeta: float = 0.0, t=1.0) -> Float[Array, "N 3"]:
        """Current nodal positions of the surface ζ (0: midsurface, −1 apical, +1 basal)."""
        U = self.nodal_unknowns(u_free, t)
        return jnp.einsum("k,nki->ni", zeta ** jnp.arange(self.order + 1), U)

    def reference_surface(self, zeta: float = 0.0) -> Float[Array, "N 3"]:
        return self.points + zeta * 0.5 * self.thickness[:, None] * self.normals

    def quadrature_points(self) -> Float[Array, "E Q T 3"]:
        """Reference positions X(ξ_q, ζ_g) of every point."""
        Xe, ne, He = self.points[self.cells], self.normals[self.cells], self.thickness[self.cells]
        mid = jnp.einsum("qa,eai->eqi", self.N, Xe)
        d = jnp.einsum("qa,eai->eqi", self.N, 0.5 * He[..., None] * ne)
        return mid[:, :, None, :] + self.zeta[None, None, :, None] * d[:, :, None, :]

    def with_stretches(self, stretches) -> "ShellProblem":
        """Replace the stretch ratios: (E, Q, T, 3), (E, P, 3) or anything broadcastable to it."""
        s = _stretch_array(stretches, self.n_cells, self.n_plane, self.n_thick)
        return eqx.tree_at(lambda p: p.growth.stretches, self, s)

    def with_growth(self, growth: Growth) -> "ShellProblem":
        return eqx.tree_at(lambda p: p.growth, self, growth)

    def with_material(self, material) -> "ShellProblem":
        lay = np.tile(np.asarray(self.layer), self.n_plane)
        return eqx.tree_at(lambda p: p.material, self,
                           _broadcast_material(material, self.n_cells, lay.size, lay))

    def with_load(self, load) -> "ShellProblem":
        return eqx.tree_at(lambda p: p.load, self, jnp.asarray(load, jnp.float64).reshape(-1))

    # -- energy -----------------------------------------------------------------------------
    def _geometry(self, Xe, ne, He):
        J0 = reference_jacobians(Xe, ne, He, self.N, self.dN, self.zeta)
        return jnp.linalg.inv(J0), jnp.linalg.det(J0)

    def _cell_energy(self, Ue, Xe, ne, He, mat, Ginv, detG):
        J0inv, detJ = self._geometry(Xe, ne, He)
        F = deformation_gradients(Ue.reshape(-1, 3), self.D, J0inv)
        psi = jax.vmap(lambda m, *a: m.reference_energy(*a))(mat, F, Ginv, detG)
        return jnp.sum(self.weights * detJ * psi)

    def _cell_args(self, U, t):
        _, Ginv, detG = self.growth.at(t)
        c = self.cells
        return (U[c], self.points[c], self.normals[c], self.thickness[c], self.material, Ginv, detG)

    def element_energies(self, U, t=1.0) -> Float[Array, " E"]:
        """Stored energy per cell for total nodal unknowns U (N, p+1, 3)."""
        return jax.vmap(self._cell_energy)(*self._cell_args(U, t))

    def stored_energy(self, u_free, t=1.0):
        return jnp.sum(self.element_energies(self.nodal_unknowns(u_free, t), t))

    def external_work(self, u_free, t=1.0):
        """t f·(u − u_ref) (the dead loads' work)."""
        return t * jnp.dot(self.load, self.full_displacement(u_free, t).reshape(-1))

    def energy(self, u_free, t=1.0) -> Float[Array, ""]:
        """Stored energy − external work; +inf if any point is inverted (det F ≤ 0)."""
        return self.stored_energy(u_free, t) - self.external_work(u_free, t)

    def element_hessians(self, u_free, t=1.0, batch_size: int = 4096) -> Float[Array, "E k k"]:
        """∂²Π_e/∂u_e² per cell, (E, 18(p+1), 18(p+1)), node-major DOFs (node, power, component).

        F is linear in the unknowns (F = Σ_A U_A ⊗ b_A), so the Hessian is the contraction
        Σ_p w_p det J0 b_AK (∂²ψ/∂F²)_{iKjL} b_BL of a 9×9 autodiff Hessian per point; it equals
        ``jax.hessian`` of the cell energy (:meth:`element_hessians_autodiff`).
        """
        args = self._cell_args(self.nodal_unknowns(u_free, t), t)
        A = 6 * (self.order + 1)

        def one(a):
            Ue, Xe, ne, He, mat, Gi, dG = a
            J0inv, detJ = self._geometry(Xe, ne, He)
            b = jnp.einsum("pAm,pmK->pAK", self.D, J0inv)
            F = jnp.einsum("Ai,pAK->piK", Ue.reshape(-1, 3), b)
            C = jax.vmap(lambda m, *a: jax.hessian(m.reference_energy)(*a))(mat, F, Gi, dG)  # (P, i, K, j, L)
            wb = (self.weights * detJ)[:, None, None] * b
            T = jnp.einsum("pAK,piKjL->pAijL", wb, C)
            Ke = jnp.einsum("pAijL,pBL->AiBj", T, b)
            return Ke.reshape(3 * A, 3 * A)

        return jax.lax.map(one, args, batch_size=min(batch_size, self.n_cells))

    def element_hessians_autodiff(self, u_free, t=1.0) -> Float[Array, "E k k"]:
        """``jax.hessian`` of each cell energy (slow; the reference for tests)."""
        args = self._cell_args(self.nodal_unknowns(u_free, t), t)

        def one(Ue, *rest):
            f = lambda x: self._cell_energy(x.reshape(Ue.shape), *rest)
            return jax.hessian(f)(Ue.reshape(-1))

        return jax.vmap(one)(*args)

    def hessian_values(self, u_free, t=1.0) -> Float[Array, " nnz"]:
        Ke = self.element_hessians(u_free, t)
        data = jnp.zeros(self.pattern.nnz + 1, Ke.dtype).at[self.scatter.ravel()].add(Ke.ravel())
        return data[:-1]

    def energy_scale(self):
        """μ̄ × reference volume."""
        return jnp.mean(self.material.shear_modulus) * self.volume

    def force_scale(self):
        """μ̄ × H̄ × √area: a membrane force of the shell."""
        return jnp.mean(self.material.shear_modulus) * self.volume / jnp.sqrt(self.area)


def _stretch_array(stretches, E: int, Q: int, T: int):
    s = jnp.asarray(stretches, jnp.float64)
    if s.ndim == 1:
        s = jnp.broadcast_to(s, (E, Q, T, 3))
    elif s.ndim == 2:  # (E, 3) per cell
        s = jnp.broadcast_to(s[:, None, None, :], (E, Q, T, 3))
    elif s.ndim == 3:
        if s.shape[1] == Q * T and T > 1:  # (E, P, 3)
            s = s.reshape(E, Q, T, 3)
        else:  # (E, Q, 3): constant through the thickness
            s = jnp.broadcast_to(s[:, :, None, :], (E, Q, T, 3))
    s = jnp.broadcast_to(s, (E, Q, T, 3))
    return s.reshape(E, Q * T, 3)


def _frame_array(frames, E, Q, T):
    f = np.asarray(frames, float)
    if f.ndim == 2:
        f = np.broadcast_to(f, (E, Q, T, 3, 3))
    elif f.ndim == 3:
        f = np.broadcast_to(f[:, None, None], (E, Q, T, 3, 3))
    elif f.ndim == 4:
        f = np.broadcast_to(f[:, :, None], (E, Q, T, 3, 3))
    return np.broadcast_to(f, (E, Q, T, 3, 3)).reshape(E, Q * T, 3, 3)


def _jacobians_np(mesh: ShellMesh, quad: ShellQuadrature, zeta) -> np.ndarray:
    """J0 = [X,ξ1  X,ξ2  X,ζ] at the in-plane points × ``zeta`` of every cell, (E, Q, Z, 3, 3)."""
    c = np.asarray(mesh.cells)
    X, d = mesh.points[c], 0.5 * mesh.thickness[c][..., None] * mesh.normals[c]
    zeta = np.asarray(zeta, float)
    t = np.einsum("qam,eai->eqim", quad.dN, X)[:, :, None] + \
        zeta[None, None, :, None, None] * np.einsum("qam,eai->eqim", quad.dN, d)[:, :, None]
    xz = np.einsum("qa,eai->eqi", quad.N, d)
    xz = np.broadcast_to(xz[:, :, None, :, None], t.shape[:-1] + (1,))
    return np.concatenate([t, xz], axis=-1)


def shell_problem(mesh: ShellMesh, material, bcs=(), loads=(), order: int = 2, layers=None,
                  plane: str | int = "full", n_gauss: int | None = None, stretches=None, frames=None,
                  axis=None) -> ShellProblem:
    """Assemble a :class:`ShellProblem`.

    Args:
        mesh: the shell midsurface (:class:`ShellMesh`).
        material: a :class:`Material` (scalar or per-cell (E,) parameters), or one per layer
            (same class), apical layer first.
        bcs: :func:`clamp`, :func:`symmetry_plane`, :func:`fix` conditions.
        loads: :func:`point_load`, :func:`surface_load`, :func:`self_weight`, :func:`pressure`.
        order: p, the polynomial order in ζ of the current position (p ≥ 2 recommended).
        layers: interior layer interfaces in ζ (e.g. [0.0]: two equal layers); the thickness rule
            is split there and ``material`` may differ per layer.
        plane: in-plane rule, "full" (6 points, degree 4) or "reduced" (3 points).
        n_gauss: Gauss points per layer through the thickness (default p + 1).
        stretches: growth stretch ratios in the frame (e_h, e_z, n): (3,), (E, 3), (E, Q, 3),
            (E, Q, T, 3), or a callable (X (E, Q, T, 3), ζ (T,), layer (T,)) -> (E, Q, T, 3).
        frames: (3, 3), (E, 3, 3), (E, Q, 3, 3) or (E, Q, T, 3, 3) orthonormal columns; default
            :func:`~jaxmorph.shell.element.shell_frames` with ``axis``.
        axis: the in-plane reference direction e_z (projected): (3,), (E, Q, T, 3) or a callable
            of the reference points X (E, Q, T, 3) -> (E, Q, T, 3); default the global x axis.
    """
    quad = shell_quadrature(order, plane, layers, n_gauss)
    E, Q, T = mesh.n_cells, quad.n_plane, quad.n_thick
    P = Q * T
    pts, nrm, H = (jnp.asarray(mesh.points), jnp.asarray(mesh.normals), jnp.asarray(mesh.thickness))

    # reference geometry at every point (numpy, once)
    cells = np.asarray(mesh.cells)
    J0 = _jacobians_np(mesh, quad, quad.zeta).reshape(E, P, 3, 3)
    detJ = np.linalg.det(J0)
    # the reference body must be valid on its faces too, not only at the Gauss points
    zc = np.concatenate([[-1.0], quad.zeta, [1.0]])
    dc = np.linalg.det(_jacobians_np(mesh, quad, zc)).reshape(E, -1)
    if not np.all(dc > 0):
        e, p = np.unravel_index(int(np.argmin(dc)), dc.shape)
        raise MeshError(f"shell cell {e} has det(J0) = {dc[e, p]:.3e} <= 0 at ζ = {zc[p % zc.size]:+.3f}: "
                        f"half the thickness exceeds the radius of curvature there, or the cell is "
                        f"degenerate")
    volume = float(np.sum(quad.weights * detJ))
    J0m = _jacobians_np(mesh, quad, np.zeros(1))[:, :, 0]
    area = float(np.sum(quad.w_plane * np.linalg.norm(np.cross(J0m[..., 0], J0m[..., 1]), axis=-1)))

    Xe, de = mesh.points[cells], 0.5 * mesh.thickness[cells][..., None] * mesh.normals[cells]
    Xq = np.einsum("qa,eai->eqi", quad.N, Xe)[:, :, None, :] + \
        quad.zeta[None, None, :, None] * np.einsum("qa,eai->eqi", quad.N, de)[:, :, None, :]
    if frames is None:
        ax = axis(Xq) if callable(axis) else axis
        if ax is not None and np.ndim(ax) > 1:
            ax = np.broadcast_to(np.asarray(ax, float), (E, Q, T, 3)).reshape(E, P, 3)
        frames = shell_frames(J0, ax)  # (E, P, 3, 3)
    else:
        frames = _frame_array(frames, E, Q, T)
    if stretches is None:
        stretches = jnp.ones(3)
    elif callable(stretches):
        stretches = stretches(Xq, quad.zeta, quad.layer)
    growth = Growth(frames=jnp.asarray(frames), stretches=_stretch_array(stretches, E, Q, T))

    layer_of_point = np.tile(quad.layer, Q)
    mat = _broadcast_material(material, E, P, layer_of_point)

    U_ref = np.zeros((mesh.n_points, order + 1, 3))
    U_ref[:, 0], U_ref[:, 1] = mesh.points, 0.5 * mesh.thickness[:, None] * mesh.normals
    free, fixed, fixed_values, n_dofs = _build_constraints(mesh, bcs, order, U_ref)
    if free.size == 0:
        raise ParameterError("every DOF is constrained: nothing to solve")
    pattern, scatter = reduced_pattern(mesh.cells, 3 * (order + 1), free, n_dofs)
    load = _load_vector(mesh, loads, quad, order)

    return ShellProblem(points=pts, normals=nrm, thickness=H, cells=jnp.asarray(mesh.cells),
                        N=jnp.asarray(quad.N), dN=jnp.asarray(quad.dN), zeta=jnp.asarray(quad.zeta),
                        D=jnp.asarray(quad.D), weights=jnp.asarray(quad.weights), material=mat, growth=growth,
                        load=jnp.asarray(load), free=jnp.asarray(free), fixed=jnp.asarray(fixed),
                        fixed_values=jnp.asarray(fixed_values), scatter=jnp.asarray(scatter),
                        volume=jnp.asarray(volume), area=jnp.asarray(area), layer=quad.layer, pattern=pattern,
                        order=int(order), n_points=mesh.n_points)


@eqx.filter_jit
def _rhs_and_tangent(problem, t, at_reference: bool):
    u0 = jnp.zeros(problem.n_free)
    return problem.residual(u0, t), problem.hessian_values(u0, jnp.zeros_like(t) if at_reference else t)


def _spd_solver() -> str:
    from jaxmorph.solve.linear import BACKENDS

    return next((n for n in ("cholmod", "pardiso-spd") if n in BACKENDS), "auto")


def linear_response(problem: EnergyProblem, t=1.0, linear_solver: str | None = None, tangent_at: str = "reference"):
    """The small-load / small-strain (linearised) solution ``u = −K⁻¹ r(0; t)``.

    ``tangent_at="reference"`` (default): K is the tangent of the *stress-free* reference
    (growth and loads off, t = 0), i.e. linear elasticity with the growth as an eigenstrain —
    what the small-strain references (Timoshenko's bilayer, the shell obstacle course) solve.
    ``tangent_at="t"``: K at (u = 0, t), i.e. one Newton step from the reference, which includes
    the geometric stiffness of the growth-induced pre-stress (not a linear theory).
    ``linear_solver``: a backend name; default a Cholesky backend where installed (the
    stress-free tangent is SPD once rigid modes are removed), else "auto".
    """
    from jaxmorph.solve.linsolve import linear_solve

    if tangent_at not in ("reference", "t"):
        raise ParameterError(f"tangent_at must be 'reference' or 't', got {tangent_at!r}")
    t = jnp.asarray(t, jnp.float64)
    g, data = _rhs_and_tangent(problem, t, tangent_at == "reference")
    name = (_spd_solver() if tangent_at == "reference" else "auto") if linear_solver is None else linear_solver
    return linear_solve(problem.pattern, name, data, -g)


# ----------------------------------------------------------------------------------------------
# the shell obstacle course (small loads, linear response; references from SHELL.md)
# ----------------------------------------------------------------------------------------------
def _elastic(E, nu, material):
    from jaxmorph.materials import NeoHookean

    return NeoHookean.from_E_nu(E, nu) if material is None else material


def scordelis_lo_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Scordelis–Lo roof, quarter model (R = 25, L = 50, t = 0.25, 40°, E = 4.32e8, ν = 0,
    self-weight 90 per unit area). Rigid diaphragm at x = 0 (the whole fibre: u_y = u_z = 0),
    symmetry at midspan x = L/2 and at the crown y = 0, free straight edge.

    Returns (mesh, problem, measure) with ``measure(u_free)`` the downward displacement of the
    free edge's midspan point (reference 0.3024)."""
    from jaxmorph.shell.mesh import scordelis_lo_roof

    mesh = scordelis_lo_roof(n, **kw)
    bcs = [fix("diaphragm", None, (1, 2)), symmetry_plane("midspan", 0), symmetry_plane("crown", 1)]
    p = shell_problem(mesh, _elastic(4.32e8, 0.0, material), bcs, [self_weight((0.0, 0.0, -90.0))], order=order,
                      plane=plane)
    node = mesh.nearest_node((25.0, 25.0 * np.sin(np.deg2rad(40.0)), 25.0 * np.cos(np.deg2rad(40.0))))
    return mesh, p, lambda u: -float(p.full_displacement(u)[node, 2])


def pinched_cylinder_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Pinched cylinder with rigid end diaphragms, octant model (R = 300, L = 600, t = 3,
    E = 3e6, ν = 0.3, P = 1: P/4 on the octant). Returns (mesh, problem, measure) with the
    radial displacement under the load (reference 1.8248e-5)."""
    from jaxmorph.shell.mesh import pinched_cylinder_octant

    mesh = pinched_cylinder_octant(n, **kw)
    bcs = [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), symmetry_plane("mid", 2),
           fix("diaphragm", None, (0, 1))]
    p = shell_problem(mesh, _elastic(3e6, 0.3, material), bcs, [point_load("load", (-0.25, 0.0, 0.0))],
                      order=order, plane=plane)
    node = int(mesh.nodes("load")[0])
    return mesh, p, lambda u: -float(p.full_displacement(u)[node, 0])


def pinched_hemisphere_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Pinched hemisphere with an 18° hole, quarter model (R = 10, t = 0.04, E = 6.825e7,
    ν = 0.3, F = ±2: ±1 on the quarter, outward along x at (R, 0, 0), inward along y at
    (0, R, 0)); u⁰_z pinned at the x load point. Returns (mesh, problem, measure) with the x
    displacement at the x load point (reference 0.0924)."""
    from jaxmorph.shell.mesh import pinched_hemisphere_quarter

    mesh = pinched_hemisphere_quarter(n, **kw)
    bcs = [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), fix("loadx", 0, 2)]
    loads = [point_load("loadx", (1.0, 0.0, 0.0)), point_load("loady", (0.0, -1.0, 0.0))]
    p = shell_problem(mesh, _elastic(6.825e7, 0.3, material), bcs, loads, order=order, plane=plane)
    node = int(mesh.nodes("loadx")[0])
    return mesh, p, lambda u: float(p.full_displacement(u)[node, 0])
