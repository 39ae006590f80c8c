"""The thick-shell growth problem: :class:`ShellProblem` (an :class:`ElementProblem`) and its builder.

Unknowns: per node the p+1 vectors u⁰ (midsurface position), u¹ (director), u², … of
``x(ξ, ζ) = Σ_a N_a Σ_k ζ^k u_a^k``; DOF ``node·3(p+1) + 3k + i``. The solver works with the
*deviation* from the reference state (u⁰ = X, u¹ = H n/2, u^k = 0 for k ≥ 2), so ``u_free = 0``
is the reference and :meth:`ShellProblem.full_displacement` returns that deviation per node
(N, 3(p+1)); :meth:`ShellProblem.nodal_unknowns` gives the total u^k.

Energy: ``Π(u; t) = Σ_e Π_e(u, growth^t) − t f·u`` with the element energy of
:mod:`jaxmorph.shell.element` and f the dead external loads of :mod:`jaxmorph.shell.conditions`
as a linear work term; follower pressures add ``−t p (V(u) − V(0))`` per cell to Π_e (V the
volume under the deformed surface, a cubic in u: see
:func:`~jaxmorph.shell.conditions.follower_pressure`); prescribed values and loads are scaled by
the continuation parameter t like the growth (λ^t). Boundary conditions: :mod:`jaxmorph.shell.conditions`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import device_array, is_traced
from jaxmorph.elements.linalg3 import det3, inv3
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.growth import Growth
from jaxmorph.materials import Material, per_cell
from jaxmorph.shell.conditions import follower_table, load_vector, shell_constraints
from jaxmorph.shell.element import (
    ShellQuadrature,
    cell_jacobians,
    deformation_gradients,
    reference_jacobians,
    reference_state,
    shell_frames,
    shell_quadrature,
)
from jaxmorph.shell.growth import frame_array, stretch_array
from jaxmorph.shell.mesh import ShellMesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.element_problem import ElementProblem

__all__ = ["ShellProblem", "shell_problem", "default_order", "ORDER_RULE"]

#: (largest H/R, p): the through-thickness order :func:`default_order` picks. Measured against
#: Lamé's thick sphere under internal pressure (tests/test_shell.py; octant cube-sphere, n = 8):
#: the worst relative error of u_r on the inner, mid and outer surfaces for ν = 0.3 / 0.45 is
#: p = 2 at H/R = 0.2: 0.03 % / 0.11 %; p = 3 at 0.4: 0.13 % / 0.20 %; p = 4 at 0.75: 0.15 % / 0.30 %;
#: p = 5 at 0.9: – / 0.27 % (p = 2 at H/R = 0.75: 6 % / 18 %).
ORDER_RULE = ((0.2, 2), (0.4, 3), (0.8, 4), (1.0, 5))


def _layer_materials(material, n_cells: int, layer_of_point: np.ndarray) -> Material:
    """Material leaves -> (E, P). ``material``: one Material or one per layer (same class)."""
    mats = list(material) if isinstance(material, (list, tuple)) else [material]
    n_layers = int(layer_of_point.max()) + 1
    if len(mats) == 1:
        mats = mats * n_layers
    if len(mats) != n_layers:
        raise ParameterError(f"{len(mats)} materials for {n_layers} layers")
    if len({type(m) for m in mats}) != 1:
        raise ParameterError("layer materials must be of one class (e.g. all NeoHookean)")
    def stack(*leaves):  # (E, L) -> (E, P); numpy unless traced (no XLA program: jaxmorph/arrays.py)
        if is_traced(leaves):
            return jnp.stack(leaves, axis=-1)[:, layer_of_point]
        return device_array(np.stack([np.asarray(v) for v in leaves], axis=-1)[:, layer_of_point])

    return jax.tree.map(stack, *(per_cell(m, n_cells) for m in mats))


class ShellProblem(ElementProblem):
    """A thick-shell growth problem, ready for :func:`jaxmorph.solve.solve` (final).

    Build with :func:`shell_problem`. Arrays are pytree leaves (differentiable): the reference
    geometry (points, normals, thickness), material parameters (E, P), growth (E, P, ·) with
    P = Q·T points per cell, ``q * T + g`` ordering, and the load vector. The shared DOF
    handling, assembly and ``with_*`` methods are :class:`~jaxmorph.element_problem.ElementProblem`'s.
    """

    # the reference midsurface: nodal points, unit normals, thickness
    points: Float[Array, "N 3"]
    normals: Float[Array, "N 3"]
    thickness: Float[Array, " N"]
    # the quadrature of a cell (see ShellQuadrature)
    N: Float[Array, "Q 6"]
    dN: Float[Array, "Q 6 2"]
    zeta: Float[Array, " T"]
    D: Float[Array, "P A 3"]
    weights: Float[Array, " P"]
    layer: np.ndarray = eqx.field(static=True, converter=lambda x: tuple(int(i) for i in np.asarray(x)))
    # dead loads (N·3(p+1),); follower pressures: signed p (F,), in-plane weights, tables S of
    # [x,ξ1 x,ξ2 x] on their surfaces (see conditions.follower_table); reference volume, area
    load: Float[Array, " n"]
    follower: Float[Array, " F"] | None  # None without follower loads (no zero-sized leaves)
    w_plane: Float[Array, " Q"]
    follower_S: Float[Array, "F Q A 3"] | None
    volume: Float[Array, ""]
    area: Float[Array, ""]
    order: int = eqx.field(static=True)

    # -- sizes ------------------------------------------------------------------------------
    @property
    def dofs_per_node(self) -> int:
        return 3 * (self.order + 1)

    # the mesh's and the quadrature's sizes (same fields, same meaning)
    n_cells = ShellMesh.n_cells
    n_plane = ShellQuadrature.n_plane
    n_thick = ShellQuadrature.n_thick

    # -- fields -----------------------------------------------------------------------------
    def reference_unknowns(self) -> Float[Array, "N p1 3"]:
        return reference_state(self.points, self.normals, self.thickness, self.order)

    def nodal_unknowns(self, u_free, t=1.0) -> Float[Array, "N p1 3"]:
        """The total u^k per node, (N, p+1, 3)."""
        dev = self.full_displacement(u_free, t).reshape(self.n_points, self.order + 1, 3)
        return self.reference_unknowns() + dev

    def _nodal_state(self, u_free, t):
        return self.nodal_unknowns(u_free, t)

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

    def _stretch_field(self, stretches):
        """(E, Q, T, 3), (E, P, 3) or anything broadcastable to it -> (E, P, 3)."""
        return stretch_array(stretches, self.n_cells, self.n_plane, self.n_thick)

    def _material_field(self, material):
        return _layer_materials(material, self.n_cells, np.tile(np.asarray(self.layer), self.n_plane))

    # -- energy -----------------------------------------------------------------------------
    def _geometry(self, Xe, ne, He):
        J0 = reference_jacobians(Xe, ne, He, self.N, self.dN, self.zeta)
        return inv3(J0), det3(J0)

    def _enclosed_volumes(self, Ue) -> Float[Array, " F"]:
        """(1/3) ∫ x·n da over the cell's part of each follower surface, for unknowns Ue (6, p+1, 3)."""
        M = jnp.einsum("Ai,fqAm->fqim", Ue.reshape(-1, 3), self.follower_S)
        return jnp.einsum("q,fq->f", self.w_plane, det3(M)) / 3.0

    def _element_energy(self, Ue, Xe, ne, He, mat, Ginv, detG, fp):
        J0inv, detJ = self._geometry(Xe, ne, He)
        F = deformation_gradients(Ue.reshape(-1, 3), self.D, J0inv)
        psi = jax.vmap(lambda m, *a: m.reference_energy(*a))(mat, F, Ginv, detG)
        stored = jnp.sum(self.weights * detJ * psi)
        if self.follower is None:  # no volume terms (and no zero-sized arrays) without follower loads
            return stored
        # the follower pressures' potential −p (V − V_ref), zero in the reference state
        dV = self._enclosed_volumes(Ue) - self._enclosed_volumes(reference_state(Xe, ne, He, self.order))
        return stored - jnp.sum(fp * dV)

    def _element_args(self, U, t):
        """Per-cell inputs for total nodal unknowns U (N, p+1, 3); fp (E, F) the t-scaled
        follower pressures."""
        _, Ginv, detG = self.growth.at(t)
        c = self.cells
        fp = None if self.follower is None else jnp.broadcast_to(t * self.follower, (c.shape[0],) + self.follower.shape)
        return (U[c], self.points[c], self.normals[c], self.thickness[c], self.material, Ginv, detG, fp)

    def external_work(self, u_free, t=1.0):
        """t f·(u − u_ref) (the dead loads' work)."""
        return t * jnp.dot(self.load, self.full_displacement(u_free, t).reshape(-1))

    def energy(self, u_free, t=1.0) -> Float[Array, ""]:
        """Stored energy − external work; +inf if any point is inverted (det F ≤ 0)."""
        return self.stored_energy(u_free, t) - self.external_work(u_free, t)

    def _point_tangents(self, args):
        """F is linear in the unknowns (F = Σ_A U_A ⊗ b_A, b = D · J0⁻¹, A = (node, power)), so
        the cell Hessian is :func:`~jaxmorph.element_problem.element_tangent` of a 9×9 autodiff
        Hessian per point with weights w_p det J0. A follower pressure's volume (1/3) det M with
        M = Σ_A U_A ⊗ S_A is of the same form: its in-plane points are appended (b = S,
        C = ∂²det/∂M², weights −p w_q / 3)."""
        Ue, Xe, ne, He, mat, Gi, dG, fp = args
        J0inv, detJ = self._geometry(Xe, ne, He)
        b = jnp.einsum("pAm,pmK->pAK", self.D, J0inv)
        F = jnp.einsum("Ai,pAK->piK", Ue.reshape(-1, 3), b)
        C = jax.vmap(lambda m, *a: jax.hessian(m.reference_energy)(*a))(mat, F, Gi, dG)  # (P, i, K, j, L)
        if self.follower is None:
            return C, self.weights * detJ, b
        S = self.follower_S.reshape(-1, *self.follower_S.shape[2:])  # (F·Q, A, 3)
        M = jnp.einsum("Ai,pAm->pim", Ue.reshape(-1, 3), S)
        Cv = jax.vmap(jax.hessian(det3))(M)
        wv = (-fp[:, None] * self.w_plane[None, :] / 3.0).reshape(-1)
        return (jnp.concatenate([C, Cv]), jnp.concatenate([self.weights * detJ, wv]), jnp.concatenate([b, S]))

    def self_intersections(self, u_full) -> int:
        """Intersecting triangle pairs of the deformed apical and basal surfaces (apical–apical,
        basal–basal, apical–basal; :func:`~jaxmorph.mesh.intersection.surfaces_self_intersection`,
        each P2 cell split in 4), for the nodal deviations ``u_full`` that
        :func:`~jaxmorph.solve.solve` passes (N, (p+1)·3). :func:`~jaxmorph.solve.solve` warns
        when it is not 0. Symmetry planes are not known here: a half model that passes through its
        mirror image is caught by :func:`~jaxmorph.mesh.intersection.shell_self_intersection` with
        ``mirror_planes`` (the lung study runs that)."""
        from jaxmorph.mesh.intersection import surfaces_self_intersection

        X, n, H = (np.asarray(a, np.float64) for a in (self.points, self.normals, self.thickness))
        # the reference unknowns, as reference_state builds them: u^0 = X, u^1 = H/2 n, u^k = 0
        U = np.zeros((self.n_points, self.order + 1, 3))
        U[:, 0], U[:, 1] = X, 0.5 * H[:, None] * n
        U += np.asarray(u_full, np.float64).reshape(U.shape)
        surf = lambda z: np.einsum("k,nki->ni", z ** np.arange(self.order + 1.0), U)
        ref = (X - 0.5 * H[:, None] * n, X + 0.5 * H[:, None] * n)
        rep = surfaces_self_intersection(surf(-1.0), surf(1.0), np.asarray(self.cells), reference=ref, warn=False)
        return int(sum(rep.n_pairs.values()))

    def energy_scale(self):
        """μ̄ × reference volume."""
        return jnp.mean(self.material.shear_modulus) * self.volume

    def force_scale(self):
        """μ̄ × H̄ × √area: a membrane force of the shell."""
        return jnp.mean(self.material.shear_modulus) * self.volume / jnp.sqrt(self.area)


def default_order(mesh: ShellMesh) -> int:
    """The through-thickness order p for ``mesh``: from its largest thickness-to-radius-of-
    curvature ratio r = max_a H_a κ_a (κ from :meth:`ShellMesh.curvature`) by :data:`ORDER_RULE`:
    p = 2 for r ≤ 0.2, 3 for r ≤ 0.4, 4 for r ≤ 0.8, 5 for r ≤ 1, else 6."""
    r = float(np.max(np.asarray(mesh.thickness) * mesh.curvature())) if mesh.n_cells else 0.0
    return next((p for limit, p in ORDER_RULE if r <= limit), ORDER_RULE[-1][1] + 1)


def shell_problem(mesh: ShellMesh, material, bcs=(), loads=(), order: int | None = None, layers=None,
                  plane: str | int = "full", n_gauss: int | None = None, stretches=None, frames=None,
                  axis=None) -> ShellProblem:
    """Assemble a :class:`ShellProblem`.

    Args:
        mesh: the shell midsurface (:class:`ShellMesh`).
        material: a :class:`Material` (scalar or per-cell (E,) parameters), or one per layer
            (same class), apical layer first.
        bcs: :func:`~jaxmorph.shell.conditions.clamp`, ``symmetry_plane``, ``fix`` conditions.
        loads: :func:`~jaxmorph.shell.conditions.point_load`, ``surface_load``, ``self_weight``,
            ``pressure`` (dead loads), ``follower_pressure`` (on the deformed surface).
        order: p, the polynomial order in ζ of the current position (p ≥ 2 recommended);
            default :func:`default_order` (from the thickness-to-curvature-radius ratio: p = 2
            on thin shells, up to 4 at H/R ≈ 0.75, where p = 2 is 6–18 % off Lamé).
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
    order = default_order(mesh) if order is None else int(order)
    quad = shell_quadrature(order, plane, layers, n_gauss)
    E, Q, T = mesh.n_cells, quad.n_plane, quad.n_thick
    P = Q * T
    pts, nrm, H = (device_array(mesh.points), device_array(mesh.normals), device_array(mesh.thickness))

    # reference geometry at every point (numpy, once)
    cells = np.asarray(mesh.cells)
    J0 = cell_jacobians(mesh, quad, quad.zeta).reshape(E, P, 3, 3)
    detJ = np.linalg.det(J0)
    # the reference body must be valid on its faces too, not only at the Gauss points
    zc = np.concatenate([[-1.0], quad.zeta, [1.0]])
    dc = np.linalg.det(cell_jacobians(mesh, quad, zc)).reshape(E, -1)
    if not np.all(dc > 0):
        e, p = np.unravel_index(int(np.argmin(dc)), dc.shape)
        raise MeshError(f"shell cell {e} has det(J0) = {dc[e, p]:.3e} <= 0 at ζ = {zc[p % zc.size]:+.3f}: "
                        f"half the thickness exceeds the radius of curvature there, or the cell is "
                        f"degenerate")
    volume = float(np.sum(quad.weights * detJ))
    J0m = cell_jacobians(mesh, quad, np.zeros(1))[:, :, 0]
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
        frames = frame_array(frames, E, Q, T)
    if stretches is None:
        stretches = np.ones(3)
    elif callable(stretches):
        stretches = stretches(Xq, quad.zeta, quad.layer)
    growth = Growth(frames=device_array(frames), stretches=stretch_array(stretches, E, Q, T))

    layer_of_point = np.tile(quad.layer, Q)
    mat = _layer_materials(material, E, layer_of_point)

    U_ref = np.zeros((mesh.n_points, order + 1, 3))
    U_ref[:, 0], U_ref[:, 1] = mesh.points, 0.5 * mesh.thickness[:, None] * mesh.normals
    cons = shell_constraints(mesh, bcs, order, U_ref)
    if cons.free.size == 0:
        raise ParameterError("every DOF is constrained: nothing to solve")
    pattern, scatter = reduced_pattern(mesh.cells, 3 * (order + 1), cons.free, cons.n_dofs)
    load = load_vector(mesh, loads, quad, order)
    follower, follower_S = follower_table(loads, quad, order)

    return ShellProblem(points=pts, normals=nrm, thickness=H, cells=device_array(mesh.cells),
                        N=device_array(quad.N), dN=device_array(quad.dN), zeta=device_array(quad.zeta),
                        D=device_array(quad.D), weights=device_array(quad.weights), material=mat, growth=growth,
                        load=device_array(load), follower=device_array(follower) if follower.size else None,
                        w_plane=device_array(quad.w_plane),
                        follower_S=device_array(follower_S) if follower.size else None, free=device_array(cons.free), fixed=device_array(cons.fixed),
                        fixed_values=device_array(cons.fixed_values), scatter=device_array(scatter),
                        volume=device_array(volume), area=device_array(area), layer=quad.layer, pattern=pattern,
                        order=int(order), n_points=mesh.n_points)
