"""The shared code of the element-based models (``Π = Σ_e Π_e``): :class:`ElementProblem`, the
abstract base of the solid and the shell — free/fixed DOFs, the full displacement, the tangent
assembled in batches from per-point ∂²ψ/∂F² (:func:`element_tangent`), and the ``with_*`` updates
of growth and material. Above the solver (:mod:`jaxmorph.solve`), which sees only the
:class:`~jaxmorph.solve.problem.EnergyProblem` interface.
"""

from __future__ import annotations

import abc
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxmorph.growth import Growth
from jaxmorph.materials import Material
from jaxmorph.solve.pattern import SparsePattern
from jaxmorph.solve.problem import EnergyProblem

__all__ = ["ElementProblem", "element_tangent"]


def element_tangent(C: Float[Array, "Q i K j L"], w: Float[Array, " Q"],
                    b: Float[Array, "Q A K"]) -> Float[Array, "Ai Bj"]:
    """``Σ_q w_q b_qAK C_qiKjL b_qBL``: the Hessian of ``Σ_q w_q ψ(F_q)`` in the element unknowns
    U (A, i) when F is linear in them (``F_iK = F0 + Σ_A U_Ai b_AK``), from the per-point
    ∂²ψ/∂F∂F ``C``; (A·i, A·j), node-major. Units: those of w·ψ over U².

    With few points (the solid's elements, Q·K ≤ 36) it is written as unrolled sums of broadcast
    products, which XLA fuses into loops: the einsum (tiny batched dots and transposes) took 2.3x
    as long (tet10). With many (the shell's 18+ points through the thickness) the unrolled graph
    compiles slower and runs no faster, so the einsum is used.
    """
    Q, A, d = b.shape
    if Q * d > 36:
        T = jnp.einsum("pAK,piKjL->pAijL", w[:, None, None] * b, C)
        return jnp.einsum("pAijL,pBL->AiBj", T, b).reshape(A * C.shape[1], A * C.shape[3])
    Cw = C * w[:, None, None, None, None]
    T = sum(b[:, :, None, None, None, K] * Cw[:, None, :, K] for K in range(d))  # (Q,A,i,j,L)
    Ke = sum(T[q, :, :, None, :, L] * b[q, None, None, :, None, L] for q in range(Q) for L in range(d))
    return Ke.reshape(A * C.shape[1], A * C.shape[3])


class ElementProblem(EnergyProblem):
    """Abstract: an energy ``Σ_e Π_e(U_e)`` over cells, U the nodal unknowns, with Dirichlet
    values on the ``fixed`` DOFs (scaled by t) and a tangent scattered from element Hessians.

    The fields below are every element model's (a subclass's own fields follow them); a subclass
    (final) provides the hooks: ``dofs_per_node``,
    ``_nodal_state`` (the unknowns the cells see), ``_element_args`` and ``_element_energy``
    (one cell's energy), ``_point_tangents`` (C, w, b of :func:`element_tangent` for one cell),
    ``_material_field`` / ``_stretch_field`` (parameters in the stored layout).
    """

    cells: Int[Array, "E k"]
    material: Material
    growth: Growth
    free: Int[Array, " nf"]  # free DOFs, increasing
    fixed: Int[Array, " nc"]  # prescribed DOFs, increasing
    fixed_values: Float[Array, " nc"]  # their values at t = 1 (deviations from the reference)
    scatter: Int[Array, "E kd2"]  # CSR slot of each element-matrix entry (nnz: dropped)
    pattern: SparsePattern = eqx.field(static=True)
    n_points: int = eqx.field(static=True)

    # -- hooks ------------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def dofs_per_node(self) -> int:
        """Unknowns per node (dim for the solid, 3(p+1) for the shell)."""

    @abc.abstractmethod
    def _nodal_state(self, u_free, t):
        """The nodal unknowns the element energies take, from the free DOFs."""

    @abc.abstractmethod
    def _element_args(self, state, t) -> tuple:
        """Per-cell inputs (leading axis E) of :meth:`_element_energy`, the unknowns first."""

    @abc.abstractmethod
    def _element_energy(self, Ue, *rest) -> Float[Array, ""]:
        """One cell's stored energy."""

    @abc.abstractmethod
    def _point_tangents(self, args) -> tuple:
        """(C (Q,i,K,j,L), w (Q,), b (Q,A,K)) of one cell's inputs, for :func:`element_tangent`."""

    @abc.abstractmethod
    def _material_field(self, material) -> Material:
        """``material`` broadcast to the stored per-cell (per-point) layout."""

    @abc.abstractmethod
    def _stretch_field(self, stretches) -> Float[Array, "E P 3"]:
        """``stretches`` in the stored layout of ``growth.stretches``."""

    # -- DOFs -------------------------------------------------------------------------------
    @property
    def n_dofs(self) -> int:
        """All unknowns, free and prescribed: n_points · dofs_per_node."""
        return self.n_points * self.dofs_per_node

    @property
    def n_free(self) -> int:
        """The unknowns the solver sees."""
        return int(self.free.shape[0])

    def full_displacement(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, "N m"]:
        """The nodal unknowns (N, dofs_per_node) as deviations from the reference: the free DOFs
        and the (t-scaled) prescribed values."""
        u = jnp.zeros(self.n_dofs, dtype=u_free.dtype)
        u = u.at[self.fixed].set(t * self.fixed_values).at[self.free].set(u_free)
        return u.reshape(self.n_points, self.dofs_per_node)

    # -- parameters -------------------------------------------------------------------------
    def with_growth(self, growth: Growth):
        return eqx.tree_at(lambda p: p.growth, self, growth)

    def with_stretches(self, stretches):
        """Replace the stretch ratios (any shape the builder accepts for them)."""
        return eqx.tree_at(lambda p: p.growth.stretches, self, self._stretch_field(stretches))

    def with_material(self, material: Material):
        return eqx.tree_at(lambda p: p.material, self, self._material_field(material))

    # -- energy and tangent -----------------------------------------------------------------
    def element_energies(self, state, t=1.0) -> Float[Array, " E"]:
        """Stored energy per cell for the nodal unknowns ``state`` (see :meth:`_nodal_state`)."""
        return jax.vmap(self._element_energy)(*self._element_args(state, t))

    def stored_energy(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, ""]:
        return jnp.sum(self.element_energies(self._nodal_state(u_free, t), t))

    def _tangent_parts(self, u_free, t) -> tuple[tuple, Callable]:
        """(per-cell inputs with leading axis E, the element tangent of one cell's inputs)."""
        xs = self._element_args(self._nodal_state(u_free, t), t)
        return xs, lambda x: element_tangent(*self._point_tangents(x))

    def element_hessians(self, u_free, t=1.0, batch_size: int = 8192) -> Float[Array, "E kd kd"]:
        """∂²Π_e/∂U_e² per cell, node-major DOFs, from :func:`element_tangent` (``batch_size``
        cells at a time). It equals :meth:`element_hessians_autodiff` at a fraction of the cost."""
        xs, one = self._tangent_parts(u_free, t)
        return jax.lax.map(one, xs, batch_size=min(batch_size, self.cells.shape[0]))

    def element_hessians_autodiff(self, u_free, t=1.0) -> Float[Array, "E kd kd"]:
        """``jax.hessian`` of each cell energy (slow; the reference for tests)."""
        def one(Ue, *rest):
            f = lambda x: self._element_energy(x.reshape(Ue.shape), *rest)
            return jax.hessian(f)(Ue.reshape(-1))

        return jax.vmap(one)(*self._element_args(self._nodal_state(u_free, t), t))

    def hessian_values(self, u_free, t=1.0, batch_entries: int = 1_000_000) -> Float[Array, " nnz"]:
        """Values of the reduced tangent stiffness in ``pattern``'s CSR order.

        Assembled in batches of about ``batch_entries`` element-matrix entries, each summed into
        the CSR values as it is made: the (E, kd, kd) element tangents never exist at once
        (96 MiB of a 45,000-DOF tet4 cube, 180 MiB on the fine tet10 stomach)."""
        xs, one = self._tangent_parts(u_free, t)
        E, kd2 = self.scatter.shape
        data = jnp.zeros(self.pattern.nnz + 1, jnp.result_type(float))

        def add(data, xb, sb):
            # the barrier keeps XLA from fusing the scatter into the element loop (4x slower on CPU)
            Ke = jax.lax.optimization_barrier(jax.vmap(one)(xb))
            return data.at[sb.ravel()].add(Ke.ravel())

        B = max(256, batch_entries // kd2)
        nb = E // B if E > B else 0
        if nb:
            # dynamic slices of the full arrays, not a reshape into (nb, B, ...): that copy of the
            # scatter index alone was 44 MB of the 45,000-DOF cube's 216 MB of XLA temporaries
            def body(i, data):
                z = jax.tree_util.tree_map(lambda x: jax.lax.dynamic_slice_in_dim(x, i * B, B), (xs, self.scatter))
                return add(data, *z)

            data = jax.lax.fori_loop(0, nb, body, data)
        if nb * B < E:
            tail = jax.tree_util.tree_map(lambda x: x[nb * B:], (xs, self.scatter))
            data = add(data, *tail)
        return data[:-1]
