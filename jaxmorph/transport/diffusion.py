"""Steady scalar diffusion ``−∇·(D ∇c) = 0`` on tri3/tri6/tet4/tet10 meshes.

Boundary conditions
    * Dirichlet ``c = g`` on facet sets (or node selections),
    * Neumann ``n·D∇c = k`` on facet sets (``n`` the outward normal; ``k > 0`` puts material *in*,
      since the diffusive flux is ``J = −D∇c`` and ``J·n = −k``),
    * no flux (``n·D∇c = 0``) on every other boundary — the natural condition.

Weak form: ``∫ D ∇c·∇v dV = ∫_Γ k v dΓ``; the stiffness is assembled in numpy/scipy from the
engine's element geometry (the same shape functions and quadrature as the solid;
:mod:`jaxmorph.transport.assembly`) and solved with the engine's sparse direct solver. The *consistent boundary flux* is the residual ``r = K c − f`` at the
Dirichlet nodes: ``r_a = ∫_Γ (n·D∇c) N_a dΓ``, which balances the Neumann input exactly
(``Σ_a r_a = −∫_ΓN k dΓ``, because constants are in the null space of K).

:class:`~jaxmorph.transport.operator.DiffusionOperator` is a JAX-differentiable version of the same solve (gradients with
respect to the per-cell diffusivity, the Neumann fluxes and the Dirichlet values through
``jax.lax.custom_linear_solve``), for inverse problems on transport (lung budding, issue 5).

Units: lengths in the mesh's unit, ``D`` in length²/time, ``k`` in concentration·length/time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp

from jaxmorph.constraints import Dirichlet, prescribe
from jaxmorph.elements import element_geometry
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.mesh import Mesh
from jaxmorph.solve.pattern import SparsePattern
from jaxmorph.transport.assembly import (
    Value,
    assemble_stiffness,
    diffusivity_per_cell,
    flux_projection,
    neumann_load,
)

__all__ = ["spd_solver", "DiffusionSolution", "solve_diffusion"]


def spd_solver(K: sp.spmatrix) -> Callable[[np.ndarray], np.ndarray]:
    """Factorise a symmetric positive definite sparse matrix once with the engine's default host
    solver (MKL Pardiso where installed, else SuperLU; see :mod:`jaxmorph.solve.pattern`) and
    return ``b -> K⁻¹ b``. Pardiso's Cholesky is 10-40x faster than SuperLU on 3D P2 stiffnesses."""
    K = sp.csr_matrix(K)
    K.sum_duplicates()
    K.sort_indices()
    # the pattern owns the backend, as for every solve of the engine; the closure keeps both alive
    backend = SparsePattern(K.shape[0], K.indptr, K.indices).solver("auto")
    data = K.data.astype(np.float64)
    backend.factorize(data)

    def solve(b):
        x = backend.solve(data, np.asarray(b, np.float64))
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"diffusion: the stiffness could not be solved ({backend.last_error}); is every "
                                 f"connected part of the mesh touching a Dirichlet boundary?")
        return np.asarray(x, np.float64)

    return solve


def _dirichlet_values(mesh: Mesh, dirichlet) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, values) from ``{set name: value}`` or a sequence of ``(where, value)`` pairs.

    ``where`` as in :class:`jaxmorph.constraints.Dirichlet` (facet-set name, node indices or a
    predicate on the points); ``value`` a number, one value per selected node, or a callable of
    the selected nodes' coordinates. Conflicting values on one node raise ParameterError.
    """
    items = dirichlet.items() if isinstance(dirichlet, Mapping) else dirichlet
    vals = np.full(mesh.n_points, np.nan)
    for where, value in items:
        nodes = Dirichlet(where, (0,)).nodes(mesh)
        v = value(mesh.points[nodes]) if callable(value) else value
        prescribe(vals, nodes, v, lambda i: f"node {int(nodes[i])} (the sets touch; give the shared nodes one value)",
                  what=f"Dirichlet value on {where!r}")
    nodes = np.nonzero(np.isfinite(vals))[0]
    return nodes, vals[nodes]


@dataclass
class DiffusionSolution:
    """A solved diffusion problem.

    Attributes:
        mesh: the mesh.
        c: nodal concentrations (N,).
        K: the global stiffness (N × N CSR), f: the Neumann load (N,).
        dirichlet_nodes: the prescribed nodes; reaction: ``K c − f`` (N,), the consistent boundary
            flux ``∫_Γ (n·D∇c) N_a dΓ`` at the Dirichlet nodes and exactly 0 elsewhere.
        D: per-cell diffusivity (E,).
    """

    mesh: Mesh
    c: np.ndarray
    K: sp.csr_matrix
    f: np.ndarray
    dirichlet_nodes: np.ndarray
    reaction: np.ndarray
    D: np.ndarray
    degree: int | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    def normal_flux(self, name: str) -> float:
        """``∫_Γ n·D∇c dΓ`` over the Dirichlet facet set ``name`` (same sign convention as the
        Neumann data ``k``: negative where material leaves the domain). Nodes shared with another
        Dirichlet set count for both sets."""
        nodes = self.mesh.facet_nodes(name)
        return float(self.reaction[nodes].sum())

    def outflow(self, name: str) -> float:
        """The diffusive flux leaving through Dirichlet set ``name``: ``∫_Γ J·n`` with ``J = −D∇c``."""
        return -self.normal_flux(name)

    def flux_density(self, name: str, space: str = "P2") -> np.ndarray:
        """Nodal ``n·D∇c`` on Dirichlet set ``name``: the L2 projection of the consistent flux onto
        a trace space of the set (``M_Γ φ = r``). Returns (N,) with NaN off the set.

        ``space="P2"``: the full trace space of the mesh (for tri6/tet10 the projection of a
        boundary-layer flux can oscillate between corner and midside nodes on coarse meshes).
        ``space="P1"``: the piecewise-linear trace on the facet corners (the residual tested with
        the P1 hat functions ``N_a + ½ Σ N_mid``); midside values interpolate their edge. Smoother,
        and as consistent: ``∫_Γ φ v = ⟨r, v⟩`` for every P1 v, so ``∫_Γ φ`` is still exact.

        (A lumped division by nodal areas fails for P2 facets, whose corner shape functions
        integrate to zero on triangles; the projections do not.)
        """
        key = (name, space)
        if key not in self._cache:
            self._cache[key] = flux_projection(self.mesh, name, space)
        return self._cache[key](self.reaction)

    def gradient(self, degree: int | None = None) -> np.ndarray:
        """``∇c`` at the quadrature points, (E, Q, dim)."""
        geo = element_geometry(self.mesh, self.degree if degree is None else degree)
        return np.einsum("ea,eqad->eqd", self.c[np.asarray(self.mesh.cells)], geo.dNdX)

    def residual_norm(self) -> float:
        """Relative residual of the free equations ``‖(K c − f)_free‖ / (‖f‖ + ‖K c‖)``."""
        full = self.K @ self.c - self.f
        full[self.dirichlet_nodes] = 0.0
        scale = np.linalg.norm(self.f) + np.linalg.norm(self.K @ self.c)
        return float(np.linalg.norm(full) / scale) if scale > 0 else 0.0


def solve_diffusion(mesh: Mesh, D=1.0, dirichlet=None, neumann: Mapping[str, Value] | None = None,
                    degree: int | None = None) -> DiffusionSolution:
    """Solve ``−∇·(D∇c) = 0`` with Dirichlet values and Neumann fluxes (no flux elsewhere).

    Args:
        mesh: tri3/tri6/tet4/tet10 mesh.
        D: diffusivity, scalar, (E,) or ``{region: value}``.
        dirichlet: ``{facet set: value}`` or ``[(where, value), ...]``; value a number, per-node
            array or a callable of the nodes' coordinates (n, dim) -> (n,).
        neumann: ``{facet set: k}`` with ``n·D∇c = k``; k a number or a callable of the facet
            quadrature points (F, Qf, dim) -> (F, Qf).
        degree: volume quadrature degree (default the element's).
    Raises ParameterError if there is no Dirichlet condition (the pure Neumann problem is
    singular) or the data are inconsistent.
    """
    dirichlet = {} if dirichlet is None else dirichlet
    neumann = {} if neumann is None else neumann
    Dc = diffusivity_per_cell(mesh, D)
    K = assemble_stiffness(mesh, Dc, degree)
    f = neumann_load(mesh, neumann)
    nodes, g = _dirichlet_values(mesh, dirichlet)
    if nodes.size == 0:
        raise ParameterError("steady diffusion needs a Dirichlet condition somewhere (the pure-Neumann "
                             "problem is singular)")
    used = np.zeros(mesh.n_points, bool)
    used[np.asarray(mesh.cells).ravel()] = True
    if not used.all():
        raise MeshError(f"{int((~used).sum())} mesh nodes belong to no cell (their equations are empty)")
    free = np.setdiff1d(np.arange(mesh.n_points), nodes)
    c = np.zeros(mesh.n_points)
    c[nodes] = g
    if free.size:
        rhs = f[free] - K[free][:, nodes] @ g
        c[free] = spd_solver(K[free][:, free])(rhs)
    reaction = K @ c - f
    reaction[free] = 0.0
    return DiffusionSolution(mesh=mesh, c=c, K=K, f=f, dirichlet_nodes=nodes, reaction=reaction, D=Dc,
                             degree=degree)
