"""Steady scalar diffusion ``−∇·(D ∇c) = 0`` on tri3/tri6/tet4/tet10 meshes.

Boundary conditions
    * Dirichlet ``c = g`` on facet sets (or node selections),
    * Neumann ``n·D∇c = k`` on facet sets (``n`` the outward normal; ``k > 0`` puts material *in*,
      since the diffusive flux is ``J = −D∇c`` and ``J·n = −k``),
    * no flux (``n·D∇c = 0``) on every other boundary — the natural condition.

Weak form: ``∫ D ∇c·∇v dV = ∫_Γ k v dΓ``; the stiffness is assembled in numpy/scipy from the
engine's element geometry (the same shape functions and quadrature as the solid) and solved with a
sparse direct factorisation. The *consistent boundary flux* is the residual ``r = K c − f`` at the
Dirichlet nodes: ``r_a = ∫_Γ (n·D∇c) N_a dΓ``, which balances the Neumann input exactly
(``Σ_a r_a = −∫_ΓN k dΓ``, because constants are in the null space of K).

:class:`DiffusionOperator` is a JAX-differentiable version of the same solve (gradients with
respect to the per-cell diffusivity, the Neumann fluxes and the Dirichlet values through
``jax.lax.custom_linear_solve``), for inverse problems on transport (lung budding, issue 5).

Units: lengths in the mesh's unit, ``D`` in length²/time, ``k`` in concentration·length/time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence, Union

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxmorph.constraints import Dirichlet, prescribe
from jaxmorph.elements import element_geometry, get_element
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.mesh import Mesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.solve.linear import SparsePattern
from jaxmorph.solve.linsolve import symmetric_solve

__all__ = [
    "FacetQuadrature",
    "facet_quadrature",
    "diffusivity_per_cell",
    "element_stiffness",
    "assemble_stiffness",
    "neumann_load",
    "boundary_mass",
    "flux_projection",
    "spd_solver",
    "DiffusionSolution",
    "solve_diffusion",
    "DiffusionOperator",
    "diffusion_operator",
]

Value = Union[float, np.ndarray, Callable[[np.ndarray], np.ndarray]]


# ----------------------------------------------------------------------------------------------
# facet quadrature
# ----------------------------------------------------------------------------------------------
def _line_shape(s: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Line2/line3 shape functions and derivatives at s ∈ [0, 1] (VTK order a, b, mid)."""
    s = np.asarray(s, dtype=np.float64)
    if n_nodes == 2:
        N = np.stack([1 - s, s], axis=1)
        dN = np.stack([-np.ones_like(s), np.ones_like(s)], axis=1)
    elif n_nodes == 3:
        N = np.stack([(1 - s) * (1 - 2 * s), s * (2 * s - 1), 4 * s * (1 - s)], axis=1)
        dN = np.stack([4 * s - 3, 4 * s - 1, 4 - 8 * s], axis=1)
    else:
        raise MeshError(f"no line element with {n_nodes} nodes")
    return N, dN[:, :, None]


@dataclass(frozen=True)
class FacetQuadrature:
    """Quadrature on the facets of one boundary set.

    Attributes:
        facets: (F, kf) node indices of the facets.
        N: (Qf, kf) facet shape functions at the quadrature points.
        wdet: (F, Qf) weight × facet measure Jacobian (length in 2D, area in 3D).
        xq: (F, Qf, dim) coordinates of the quadrature points.
        normals: (F, Qf, dim) unit normals (outward for the generators' outward-oriented sets).
    """

    facets: np.ndarray
    N: np.ndarray
    wdet: np.ndarray
    xq: np.ndarray
    normals: np.ndarray

    @property
    def measure(self) -> float:
        return float(self.wdet.sum())


def facet_quadrature(mesh: Mesh, facets: str | np.ndarray, degree: int = 4,
                     points: np.ndarray | None = None) -> FacetQuadrature:
    """Facet shape functions, weights and normals on a facet set (name or (F, kf) node array).

    ``degree`` is the polynomial degree integrated exactly in the facet's reference coordinate
    (default 4: exact for a P2 flux times a P2 test function on straight facets). ``points``
    overrides the mesh coordinates (e.g. the deformed configuration).
    """
    fac = mesh.facet_set(facets) if isinstance(facets, str) else np.asarray(facets, dtype=np.int64)
    X = np.asarray(mesh.points if points is None else points, dtype=np.float64)
    dim = mesh.dim
    if fac.ndim != 2 or fac.shape[0] == 0:
        raise MeshError(f"facet set {facets if isinstance(facets, str) else ''!s} is empty or malformed")
    kf = fac.shape[1]
    if dim == 2:
        n = int(np.ceil((degree + 1) / 2))
        s, w = np.polynomial.legendre.leggauss(max(n, 1))
        s, w = 0.5 * (s + 1), 0.5 * w
        N, dN = _line_shape(s, kf)
    else:
        el = get_element({3: "tri3", 6: "tri6"}.get(kf, ""))
        s, w = el.rule(min(degree, 4))
        N, dN = el.N(s), el.dN(s)
    Xf = X[fac]  # (F, kf, dim)
    T = np.einsum("fad,qak->fqdk", Xf, dN)  # (F, Qf, dim, dim-1)
    if dim == 2:
        t = T[..., 0]
        meas = np.linalg.norm(t, axis=-1)
        nrm = np.stack([t[..., 1], -t[..., 0]], axis=-1)
    else:
        nrm = np.cross(T[..., 0], T[..., 1])
        meas = np.linalg.norm(nrm, axis=-1)
    if np.any(~(meas > 0)):
        raise MeshError("a boundary facet has zero measure (degenerate facet)")
    nrm = nrm / meas[..., None]
    xq = np.einsum("qa,fad->fqd", N, Xf)
    return FacetQuadrature(facets=fac, N=N, wdet=meas * w[None, :], xq=xq, normals=nrm)


# ----------------------------------------------------------------------------------------------
# assembly
# ----------------------------------------------------------------------------------------------
def diffusivity_per_cell(mesh: Mesh, D) -> np.ndarray:
    """(E,) diffusivities from a scalar, an (E,) array or a ``{region: D}`` mapping (cells in no
    listed region raise). Every value must be finite and > 0."""
    if isinstance(D, Mapping):
        out = np.full(mesh.n_cells, np.nan)
        for name, val in D.items():
            out[mesh.region(name)] = float(val)
        if np.any(np.isnan(out)):
            raise ParameterError(f"diffusivity: {int(np.isnan(out).sum())} cells are in none of the regions "
                                 f"{sorted(D)}")
    else:
        out = np.broadcast_to(np.asarray(D, dtype=np.float64), (mesh.n_cells,)).copy()
    if not np.all(np.isfinite(out)) or not np.all(out > 0):
        raise ParameterError(f"diffusivity must be finite and > 0, got min {np.nanmin(out):g}")
    return out


def element_stiffness(mesh: Mesh, degree: int | None = None) -> np.ndarray:
    """Unit-diffusivity element matrices ``∫ ∇N_a·∇N_b dV``, (E, k, k)."""
    geo = element_geometry(mesh, degree)
    return np.einsum("eq,eqad,eqbd->eab", geo.wdet, geo.dNdX, geo.dNdX)


def spd_solver(K: sp.spmatrix) -> Callable[[np.ndarray], np.ndarray]:
    """Factorise a symmetric positive definite sparse matrix once with the engine's default host
    solver (MKL Pardiso where installed, else SuperLU; see :mod:`jaxmorph.solve.linear`) and
    return ``b -> K⁻¹ b``. Pardiso's Cholesky is 10-40x faster than SuperLU on 3D P2 stiffnesses."""
    from jaxmorph.solve.linear import SparsePattern, make_backend

    K = sp.csr_matrix(K)
    K.sum_duplicates()
    K.sort_indices()
    backend = make_backend(None, SparsePattern(K.shape[0], K.indptr, K.indices))
    data = K.data.astype(np.float64)
    backend.factorize(data)

    def solve(b):
        x = backend.solve(data, np.asarray(b, np.float64))
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"diffusion: the stiffness could not be solved ({backend.last_error}); is every "
                                 f"connected part of the mesh touching a Dirichlet boundary?")
        return np.asarray(x, np.float64)

    return solve


def _coo(cells: np.ndarray, Ke: np.ndarray, n: int) -> sp.csr_matrix:
    k = cells.shape[1]
    rows = np.repeat(cells, k, axis=1).ravel()
    cols = np.tile(cells, (1, k)).ravel()
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))


def assemble_stiffness(mesh: Mesh, D=1.0, degree: int | None = None) -> sp.csr_matrix:
    """Global ``K_ab = ∫ D ∇N_a·∇N_b dV`` (N × N CSR), D per cell (see :func:`diffusivity_per_cell`)."""
    Dc = diffusivity_per_cell(mesh, D)
    return _coo(np.asarray(mesh.cells), Dc[:, None, None] * element_stiffness(mesh, degree), mesh.n_points)


def _facet_value(val, fq: FacetQuadrature) -> np.ndarray:
    """A Neumann value (scalar or callable of (F, Qf, dim) points) at the facet quadrature points."""
    if callable(val):
        v = np.asarray(val(fq.xq), dtype=np.float64)
    else:
        v = np.asarray(val, dtype=np.float64)
    v = np.broadcast_to(v, fq.wdet.shape)
    if not np.all(np.isfinite(v)):
        raise ParameterError("a Neumann flux value is NaN/inf")
    return v


def neumann_load(mesh: Mesh, neumann: Mapping[str, Value], degree: int = 4) -> np.ndarray:
    """``f_a = Σ_sets ∫_Γ k N_a dΓ`` (N,), ``k`` a number or a callable of the points (F, Qf, dim)."""
    f = np.zeros(mesh.n_points)
    for name, val in neumann.items():
        fq = facet_quadrature(mesh, name, degree)
        kq = _facet_value(val, fq)
        fe = np.einsum("fq,fq,qa->fa", kq, fq.wdet, fq.N)
        np.add.at(f, fq.facets, fe)
    return f


def boundary_mass(mesh: Mesh, facets: str | np.ndarray, degree: int = 4) -> sp.csr_matrix:
    """Boundary mass ``M_ab = ∫_Γ N_a N_b dΓ`` over a facet set (N × N CSR)."""
    fq = facet_quadrature(mesh, facets, degree)
    Me = np.einsum("fq,qa,qb->fab", fq.wdet, fq.N, fq.N)
    return _coo(fq.facets, Me, mesh.n_points)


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


def _edge_midpoints(fac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique (midside node, its two corner nodes) of quadratic facets (F, 3) lines / (F, 6) tri6."""
    if fac.shape[1] == 3:  # line3: a, b, mid
        rows = fac[:, [2, 0, 1]]
    else:
        rows = np.concatenate([fac[:, [3, 0, 1]], fac[:, [4, 1, 2]], fac[:, [5, 2, 0]]])
    _, first = np.unique(rows[:, 0], return_index=True)
    rows = rows[first]
    return rows[:, 0], rows[:, 1:]


def flux_projection(mesh: Mesh, name: str | np.ndarray, space: str = "P2", degree: int = 4) -> Callable:
    """A linear map ``r (N,) -> φ (N,)`` from a boundary residual (the consistent flux, tested
    with the mesh's shape functions) to its L2 projection onto the P2 or P1 trace space of facet
    set ``name`` (NaN off the set). The factorisation is done once; see
    :meth:`DiffusionSolution.flux_density`."""
    fq = facet_quadrature(mesh, name)
    fac = fq.facets
    n = mesh.n_points
    linear_mesh = fac.shape[1] in (2, 3) and mesh.cell_type in ("tri3", "tet4")
    if space not in ("P1", "P2"):
        raise ParameterError(f"flux space must be 'P1' or 'P2', got {space!r}")
    if space == "P2" or linear_mesh:
        nodes = np.unique(fac)
        M = _coo(fac, np.einsum("fq,qa,qb->fab", fq.wdet, fq.N, fq.N), n)[nodes][:, nodes].tocsc()
        lu = spla.splu(M)

        def project(r):
            out = np.full(n, np.nan)
            out[nodes] = lu.solve(np.asarray(r, np.float64)[nodes])
            return out

        return project
    kc = 2 if mesh.dim == 2 else 3
    corners = fac[:, :kc]
    if mesh.dim == 2:
        s, _ = np.polynomial.legendre.leggauss(3)
        s = 0.5 * (s + 1)
        N1 = np.stack([1 - s, s], axis=1)
    else:
        s, _ = get_element("tri6").rule(4)
        N1 = get_element("tri3").N(s)
    nodes = np.unique(corners)
    M = _coo(corners, np.einsum("fq,qa,qb->fab", fq.wdet, N1, N1), n)[nodes][:, nodes].tocsc()
    lu = spla.splu(M)
    mids, ends = _edge_midpoints(fac)

    def project(r):
        r = np.asarray(r, np.float64)
        R1 = r.copy()
        np.add.at(R1, ends[:, 0], 0.5 * r[mids])
        np.add.at(R1, ends[:, 1], 0.5 * r[mids])
        out = np.full(n, np.nan)
        out[nodes] = lu.solve(R1[nodes])
        out[mids] = 0.5 * (out[ends[:, 0]] + out[ends[:, 1]])
        return out

    return project


# ----------------------------------------------------------------------------------------------
# the solve
# ----------------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------------
# a JAX-differentiable solve
# ----------------------------------------------------------------------------------------------
class DiffusionOperator(eqx.Module):
    """Precomputed pieces of a diffusion problem on one mesh, solvable inside JAX.

    ``solve(D, k, g)`` returns the nodal concentration (N,) for per-cell diffusivity ``D`` (E,),
    Neumann fluxes ``k`` (one per Neumann set, in ``neumann_sets`` order) and Dirichlet values
    ``g`` (one per Dirichlet node, ``dirichlet_nodes`` order). It is differentiable in all three
    (forward and reverse mode): the linear solve is a ``jax.lax.custom_linear_solve`` whose
    forward/transpose solve is the engine's host solver (:mod:`jaxmorph.solve.linsolve`; the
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

    def stiffness_entries(self, D):
        """(rows, cols, values) of the global matrix for per-cell ``D`` (COO, duplicates summed)."""
        k = self.cells.shape[1]
        rows = jnp.repeat(self.cells, k, axis=1).ravel()
        cols = jnp.tile(self.cells, (1, k)).ravel()
        return rows, cols, (jnp.asarray(D)[:, None, None] * self.Ke).ravel()

    def matvec(self, D, c):
        """``K(D) c`` for a full nodal vector c (N,)."""
        Kc = jnp.einsum("e,eab,eb->ea", jnp.asarray(D), self.Ke, c[self.cells])
        return jnp.zeros(self.n_points, Kc.dtype).at[self.cells.ravel()].add(Kc.ravel())

    def solve(self, D, k=None, g=None):
        D = jnp.asarray(D, jnp.float64)
        nD = self.dirichlet_nodes.shape[0]
        g = jnp.zeros(nD) if g is None else jnp.broadcast_to(jnp.asarray(g, jnp.float64), (nD,))
        nN = self.loads.shape[0]
        k = jnp.zeros(nN) if k is None else jnp.broadcast_to(jnp.asarray(k, jnp.float64), (nN,))
        f = k @ self.loads if nN else jnp.zeros(self.n_points)
        c_d = jnp.zeros(self.n_points).at[self.dirichlet_nodes].set(g)
        rhs = (f - self.matvec(D, c_d))[self.free]

        # the engine's one linear-solve path: factors held on the operator's pattern, reused by
        # the transposed (adjoint) solve; derivatives in D through dx = −K⁻¹ dK x
        x = symmetric_solve(self.pattern, "auto", self.values(D), rhs)
        x = eqx.error_if(x, ~jnp.all(jnp.isfinite(x)), "diffusion: the stiffness could not be solved; is every "
                                                         "connected part of the mesh touching a Dirichlet boundary?")
        return c_d.at[self.free].set(x)

    def reaction(self, D, c, k=None):
        """``K(D) c − f`` (N,): the consistent boundary flux at the Dirichlet nodes."""
        nN = self.loads.shape[0]
        k = jnp.zeros(nN) if k is None else jnp.broadcast_to(jnp.asarray(k, jnp.float64), (nN,))
        f = k @ self.loads if nN else jnp.zeros(self.n_points)
        return self.matvec(jnp.asarray(D, jnp.float64), c) - f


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
    return DiffusionOperator(Ke=jnp.asarray(element_stiffness(mesh, degree)), cells=jnp.asarray(mesh.cells),
                             loads=jnp.asarray(loads), free=jnp.asarray(free), dirichlet_nodes=jnp.asarray(nodes),
                             scatter=jnp.asarray(scatter), pattern=pattern, neumann_sets=tuple(neumann_sets),
                             n_points=mesh.n_points)
