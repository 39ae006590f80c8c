"""Steady diffusion as a JAX-differentiable solve (gradients with respect to the per-cell
diffusivity, the Neumann fluxes and the Dirichlet values), for inverse problems on transport.

The same equation and element matrices as :func:`jaxmorph.transport.diffusion.solve_diffusion`
(:mod:`jaxmorph.transport.assembly`); the linear solve is the engine's one path,
:func:`jaxmorph.solve.linear_solve.symmetric_solve`.
"""

from __future__ import annotations

from typing import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.constraints import Dirichlet
from jaxmorph.errors import ParameterError
from jaxmorph.mesh import Mesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.solve.pattern import SparsePattern
from jaxmorph.solve.linear_solve import symmetric_solve
from jaxmorph.transport.assembly import element_stiffness, neumann_load

__all__ = ["DiffusionOperator", "diffusion_operator"]


class DiffusionOperator(eqx.Module):
    """Precomputed pieces of a diffusion problem on one mesh, solvable inside JAX.

    ``solve(D, k, g)`` returns the nodal concentration (N,) for per-cell diffusivity ``D`` (E,),
    Neumann fluxes ``k`` (one per Neumann set, in ``neumann_sets`` order) and Dirichlet values
    ``g`` (one per Dirichlet node, ``dirichlet_nodes`` order). It is differentiable in all three
    (forward and reverse mode): the linear solve is a ``jax.lax.custom_linear_solve`` whose
    forward/transpose solve is the engine's host solver (:mod:`jaxmorph.solve.linear_solve`; the
    matrix is symmetric, so the same factorisation serves the adjoint).
    """

    Ke: jnp.ndarray  # (E, k, k) unit-diffusivity element matrices
    cells: jnp.ndarray  # (E, k)
    loads: jnp.ndarray  # (n_sets, N) Neumann load per unit k
    free: jnp.ndarray
    dirichlet_nodes: jnp.ndarray
    scatter: jnp.ndarray  # (E, k·k) positions of element entries in the free-free CSR values
    pattern: SparsePattern = eqx.field(static=True)  # of the free-free block of K
    neumann_sets: tuple = eqx.field(static=True)
    n_points: int = eqx.field(static=True)

    def values(self, D):
        """CSR values of the free-free block of ``K(D)`` on :attr:`pattern`."""
        Ke = jnp.asarray(D)[:, None, None] * self.Ke
        return jnp.zeros(self.pattern.nnz + 1, Ke.dtype).at[self.scatter.ravel()].add(Ke.ravel())[:-1]

    def matvec(self, D, c):
        """``K(D) c`` for a full nodal vector c (N,)."""
        Kc = jnp.einsum("e,eab,eb->ea", jnp.asarray(D), self.Ke, c[self.cells])
        return jnp.zeros(self.n_points, Kc.dtype).at[self.cells.ravel()].add(Kc.ravel())

    def load(self, k=None):
        """The Neumann load ``f`` (N,) for fluxes ``k`` (one per Neumann set; None: all 0)."""
        nN = self.loads.shape[0]
        k = jnp.zeros(nN) if k is None else jnp.broadcast_to(jnp.asarray(k, jnp.float64), (nN,))
        return k @ self.loads if nN else jnp.zeros(self.n_points)

    def solve(self, D, k=None, g=None):
        """Nodal concentration c (N,) for per-cell ``D`` (E,), Neumann fluxes ``k`` (one per
        Neumann set) and Dirichlet values ``g`` (one per Dirichlet node); None: zeros. One
        compiled program (not ~20 op-by-op ones when called outside jit)."""
        as_array = lambda v: None if v is None else device_array(v, np.float64)
        return _diffusion_solve(self, as_array(D), as_array(k), as_array(g))

    def reaction(self, D, c, k=None):
        """``K(D) c − f`` (N,): the consistent boundary flux at the Dirichlet nodes."""
        return self.matvec(jnp.asarray(D, jnp.float64), c) - self.load(k)


@eqx.filter_jit
def _diffusion_solve(op: DiffusionOperator, D, k, g):
    nD = op.dirichlet_nodes.shape[0]
    g = jnp.zeros(nD) if g is None else jnp.broadcast_to(g, (nD,))
    f = op.load(k)
    c_d = jnp.zeros(op.n_points).at[op.dirichlet_nodes].set(g)
    rhs = (f - op.matvec(D, c_d))[op.free]

    # the engine's one linear-solve path: factors held on the operator's pattern, reused by
    # the transposed (adjoint) solve; derivatives in D through dx = −K⁻¹ dK x
    x = symmetric_solve(op.pattern, "auto", op.values(D), rhs)
    x = eqx.error_if(x, ~jnp.all(jnp.isfinite(x)), "diffusion: the stiffness could not be solved; is every "
                                                     "connected part of the mesh touching a Dirichlet boundary?")
    return c_d.at[op.free].set(x)


def diffusion_operator(mesh: Mesh, dirichlet_sets: Sequence, neumann_sets: Sequence[str] = (),
                       degree: int | None = None) -> DiffusionOperator:
    """Build a :class:`DiffusionOperator`: Dirichlet nodes from ``dirichlet_sets`` (facet-set
    names, node arrays or predicates), unit-flux loads for each of ``neumann_sets``."""
    nodes = np.unique(np.concatenate([Dirichlet(w, (0,)).nodes(mesh) for w in dirichlet_sets])) \
        if len(dirichlet_sets) else np.zeros(0, np.int64)
    if nodes.size == 0:
        raise ParameterError("steady diffusion needs a Dirichlet condition somewhere")
    free = np.setdiff1d(np.arange(mesh.n_points), nodes)
    loads = np.stack([neumann_load(mesh, {s: 1.0}) for s in neumann_sets]) if len(neumann_sets) \
        else np.zeros((0, mesh.n_points))
    pattern, scatter = reduced_pattern(np.asarray(mesh.cells), 1, free, mesh.n_points)
    return DiffusionOperator(Ke=device_array(element_stiffness(mesh, degree)), cells=device_array(mesh.cells),
                             loads=device_array(loads), free=device_array(free), dirichlet_nodes=device_array(nodes),
                             scatter=device_array(scatter), pattern=pattern, neumann_sets=tuple(neumann_sets),
                             n_points=mesh.n_points)
