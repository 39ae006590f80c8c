"""The continuum morphoelastic energy over plane-strain triangles and tetrahedra.

``Π(u; θ) = Σ_e Σ_q w_q det(J0) · det(G) · W(F G⁻¹)``, ``F = I + ∂u/∂X`` (plane strain: F₃₃ = 1).
A :class:`SolidProblem` holds everything the energy needs as a pytree (arrays are leaves, so
``jax.grad``/``vmap`` over material or growth parameters compose); the solver in
:mod:`jaxmorph.solve` only sees ``energy``, ``element_hessians`` and the pattern.
"""

from __future__ import annotations

from typing import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxmorph.constraints import Constraints, Dirichlet, build_constraints
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import Growth, cartesian_frames
from jaxmorph.materials import Material
from jaxmorph.mesh import Mesh, check_mesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.solve.linear import SparsePattern
from jaxmorph.solve.problem import EnergyProblem


def _lift(Hd: Float[Array, "Q d d"]) -> Float[Array, "Q 3 3"]:
    """Embed a 2D displacement gradient in 3D (plane strain) — identity on 3D input."""
    d = Hd.shape[-1]
    if d == 3:
        return Hd
    return jnp.zeros(Hd.shape[:-2] + (3, 3), Hd.dtype).at[..., :d, :d].set(Hd)


def deformation_gradient(ue: Float[Array, "k d"], dNdX: Float[Array, "Q k d"]) -> Float[Array, "Q 3 3"]:
    """F = I + Σ_a u_a ⊗ ∇N_a at each quadrature point, lifted to 3×3."""
    return jnp.eye(3) + _lift(jnp.einsum("ai,qaj->qij", ue, dNdX))


def _broadcast_material(material: Material, n_cells: int) -> Material:
    """Every material parameter as one value per cell; a scalar or an (E,) array is accepted."""
    def one(path, p):
        a = jnp.asarray(p, dtype=jnp.float64)
        if a.ndim > 1 or (a.ndim == 1 and a.shape[0] not in (1, n_cells)):
            name = jax.tree_util.keystr(path).lstrip(".")
            raise ParameterError(f"material parameter {name!r} has shape {a.shape}: give one value or one per "
                                 f"cell ({n_cells},)")
        return jnp.broadcast_to(a, (n_cells,))

    return jax.tree_util.tree_map_with_path(one, material)


def _per_point(name: str, value, E: int, Q: int, tail: tuple) -> jnp.ndarray:
    """``value`` of shape tail, (E,)+tail or (E, Q)+tail broadcast to (E, Q)+tail; else an error."""
    a = jnp.asarray(value, jnp.float64)
    shapes = [tail, (E,) + tail, (E, Q) + tail]
    if a.shape == tail:
        return jnp.broadcast_to(a, (E, Q) + tail)
    if a.shape == (E,) + tail:
        return jnp.broadcast_to(a[:, None], (E, Q) + tail)
    if a.shape == (E, Q) + tail:
        return a
    raise ParameterError(f"{name} has shape {a.shape}; expected one of {shapes} "
                         f"(E = {E} cells, Q = {Q} quadrature points)")


class SolidProblem(EnergyProblem):
    """A growth problem on a solid mesh, ready for the Newton solver.

    Build with :func:`solid_problem`. Replace parameters with ``eqx.tree_at`` or
    :meth:`with_growth` / :meth:`with_material`; the pattern and compiled solver are reused.
    """

    points: Float[Array, "N d"]
    cells: Int[Array, "E k"]
    dNdX: Float[Array, "E Q k d"]
    wdet: Float[Array, "E Q"]
    material: Material
    growth: Growth
    free: Int[Array, " nf"]
    fixed: Int[Array, " nc"]
    fixed_values: Float[Array, " nc"]
    scatter: Int[Array, "E kd2"]
    pattern: SparsePattern = eqx.field(static=True)
    dim: int = eqx.field(static=True)
    n_points: int = eqx.field(static=True)

    # -- fields -----------------------------------------------------------------------------
    @property
    def n_dofs(self) -> int:
        return self.n_points * self.dim

    @property
    def n_free(self) -> int:
        return int(self.free.shape[0])

    def full_displacement(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, "N d"]:
        """Nodal displacements (N, dim) from the free DOFs and the (scaled) prescribed values."""
        u = jnp.zeros(self.n_dofs, dtype=u_free.dtype)
        u = u.at[self.fixed].set(t * self.fixed_values).at[self.free].set(u_free)
        return u.reshape(self.n_points, self.dim)

    def with_growth(self, growth: Growth) -> "SolidProblem":
        return eqx.tree_at(lambda p: p.growth, self, growth)

    def with_stretches(self, stretches) -> "SolidProblem":
        return eqx.tree_at(lambda p: p.growth.stretches, self, jnp.asarray(stretches, jnp.float64))

    def with_material(self, material: Material) -> "SolidProblem":
        return eqx.tree_at(lambda p: p.material, self, _broadcast_material(material, self.cells.shape[0]))

    # -- energy -----------------------------------------------------------------------------
    def _element_energy(self, ue, dNdX, wdet, mat, Ginv, detG):
        F = deformation_gradient(ue, dNdX)
        psi = jax.vmap(mat.reference_energy)(F, Ginv, detG)
        return jnp.sum(wdet * psi)

    def element_energies(self, u_full: Float[Array, "N d"], t=1.0) -> Float[Array, " E"]:
        _, Ginv, detG = self.growth.at(t)
        ue = u_full[self.cells]
        return jax.vmap(self._element_energy)(ue, self.dNdX, self.wdet, self.material, Ginv, detG)

    def energy(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, ""]:
        """Total stored energy (modulus × volume units); +inf if any element is inverted."""
        return jnp.sum(self.element_energies(self.full_displacement(u_free, t), t))

    def element_hessians(self, u_free, t=1.0, batch_size: int = 8192) -> Float[Array, "E kd kd"]:
        """∂²Π_e/∂u_e² per element, (E, k·dim, k·dim), node-major DOFs.

        Π_e depends on u_e only through F at the quadrature points, linearly, so its Hessian is
        Σ_q w_q ∇N_a · (∂²ψ/∂F²)_q · ∇N_b: autodiff of ψ in F (a 9×9 Hessian per point) contracted
        with the shape-function gradients. It equals ``jax.hessian`` of the element energy
        (:meth:`element_hessians_autodiff`, the test reference) at a fraction of the cost.
        """
        xs, one = self._hessian_parts(u_free, t)
        return jax.lax.map(one, xs, batch_size=min(batch_size, self.cells.shape[0]))

    def _hessian_parts(self, u_free, t):
        """(per-element inputs with leading axis E, the element tangent of one element's inputs)."""
        _, Ginv, detG = self.growth.at(t)
        ue = self.full_displacement(u_free, t)[self.cells]
        k, d = ue.shape[1], ue.shape[2]

        def psi(Fd, Gi, dG, mat):  # energy density as a function of the in-plane block of F
            return mat.reference_energy(jnp.eye(3) + _lift(Fd - jnp.eye(d)), Gi, dG)

        def one(args):
            u, dN, w, mat, Gi, dG = args
            Fd = jnp.eye(d) + jnp.einsum("ai,qaj->qij", u, dN)
            C = jax.vmap(jax.hessian(psi), in_axes=(0, 0, 0, None))(Fd, Gi, dG, mat)  # (Q,i,K,j,L)
            Cw = C * w[:, None, None, None, None]
            # Σ_qKL dN_qaK Cw_qiKjL dN_qbL as unrolled sums of broadcast products, which XLA fuses
            # into loops; its einsum (tiny batched dots and transposes) took 2.3x as long (tet10)
            T = sum(dN[:, :, None, None, None, K] * Cw[:, None, :, K] for K in range(d))  # (Q,a,i,j,L)
            Ke = sum(T[q, :, :, None, :, L] * dN[q, None, None, :, None, L]
                     for q in range(dN.shape[0]) for L in range(d))  # (a,i,b,j)
            return Ke.reshape(k * d, k * d)

        return (ue, self.dNdX, self.wdet, self.material, Ginv, detG), one

    def element_hessians_autodiff(self, u_free, t=1.0) -> Float[Array, "E kd kd"]:
        """``jax.hessian`` of each element energy (slow; the reference for tests)."""
        _, Ginv, detG = self.growth.at(t)
        ue = self.full_displacement(u_free, t)[self.cells]
        k, d = ue.shape[1], ue.shape[2]

        def one(u, dN, w, mat, Gi, dG):
            f = lambda x: self._element_energy(x.reshape(k, d), dN, w, mat, Gi, dG)
            return jax.hessian(f)(u.reshape(-1))

        return jax.vmap(one)(ue, self.dNdX, self.wdet, self.material, Ginv, detG)

    def hessian_values(self, u_free, t=1.0, batch_entries: int = 1_000_000) -> Float[Array, " nnz"]:
        """Values of the reduced tangent stiffness in ``pattern``'s CSR order.

        Assembled in batches of about ``batch_entries`` element-matrix entries, each summed into
        the CSR values as it is made: the (E, kd, kd) element tangents never exist at once
        (96 MiB of a 45,000-DOF tet4 cube, 180 MiB on the fine tet10 stomach)."""
        xs, one = self._hessian_parts(u_free, t)
        E, kd2 = self.scatter.shape
        data = jnp.zeros(self.pattern.nnz + 1, jnp.result_type(float))

        def add(data, xb, sb):
            # the barrier keeps XLA from fusing the scatter into the element loop (4x slower on CPU)
            Ke = jax.lax.optimization_barrier(jax.vmap(one)(xb))
            return data.at[sb.ravel()].add(Ke.ravel())

        B = max(256, batch_entries // kd2)
        nb = E // B if E > B else 0
        if nb:
            head = jax.tree_util.tree_map(lambda x: x[:nb * B].reshape(nb, B, *x.shape[1:]), (xs, self.scatter))
            data, _ = jax.lax.scan(lambda c, z: (add(c, *z), None), data, head)
        if nb * B < E:
            tail = jax.tree_util.tree_map(lambda x: x[nb * B:], (xs, self.scatter))
            data = add(data, *tail)
        return data[:-1]

    def self_intersections(self, u_full) -> int:
        from jaxmorph.mesh.overlap import solid_self_intersections

        return int(len(solid_self_intersections(np.asarray(self.points), np.asarray(self.cells), np.asarray(u_full))))

    def energy_scale(self):
        """A typical energy (modulus × volume), for round-off thresholds on energy differences."""
        return jnp.mean(self.material.shear_modulus) * jnp.sum(self.wdet)

    def force_scale(self):
        """A typical nodal force (modulus × length^(dim−1)) for absolute residual floors."""
        mu = jnp.mean(self.material.shear_modulus)
        vol = jnp.sum(self.wdet)
        return mu * vol ** ((self.dim - 1) / self.dim)


def solid_problem(mesh: Mesh, material: Material, bcs: Sequence[Dirichlet] = (),
                  stretches=None, frames=None, quad_degree: int | None = None) -> SolidProblem:
    """Assemble a :class:`SolidProblem`.

    Args:
        mesh: tri3/tri6 (plane strain) or tet4/tet10 mesh.
        material: a :class:`Material`; scalar or per-cell (E,) parameters.
        bcs: Dirichlet conditions (see :mod:`jaxmorph.constraints`).
        stretches: growth stretch ratios, (3,), (E, 3) or (E, Q, 3); default no growth.
        frames: growth frames, (3, 3), (E, 3, 3) or (E, Q, 3, 3); default the global axes.
        quad_degree: quadrature degree (default: the element's).
    """
    check_mesh(mesh)  # NaN points, bad indices, unreferenced points, inverted/degenerate cells
    geo = element_geometry(mesh, quad_degree)
    E, Q = geo.wdet.shape
    cons: Constraints = build_constraints(mesh, bcs)
    if cons.free.size == 0:
        raise ParameterError("every DOF is constrained: nothing to solve")
    pattern, scatter = reduced_pattern(mesh.cells, mesh.dim, cons.free, cons.n_dofs)

    stretches = _per_point("stretches", jnp.ones(3) if stretches is None else stretches, E, Q, (3,))
    frames = cartesian_frames(E, Q) if frames is None else _per_point("frames", frames, E, Q, (3, 3))
    growth = Growth(frames=frames, stretches=stretches)

    return SolidProblem(
        points=jnp.asarray(mesh.points), cells=jnp.asarray(mesh.cells), dNdX=jnp.asarray(geo.dNdX),
        wdet=jnp.asarray(geo.wdet), material=_broadcast_material(material, E), growth=growth,
        free=jnp.asarray(cons.free), fixed=jnp.asarray(cons.fixed),
        fixed_values=jnp.asarray(cons.fixed_values), scatter=jnp.asarray(scatter), pattern=pattern,
        dim=mesh.dim, n_points=mesh.n_points)
