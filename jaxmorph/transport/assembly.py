"""Element-level pieces of steady diffusion on tri3/tri6/tet4/tet10 meshes (numpy), shared by
the numpy solve (:mod:`jaxmorph.transport.diffusion`) and the JAX operator
(:mod:`jaxmorph.transport.operator`): facet quadrature, per-cell diffusivity, element and global
stiffness, Neumann loads, boundary mass and the L2 projection of a boundary flux.

Units: lengths in the mesh's unit, ``D`` in length²/time, ``k`` in concentration·length/time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Union

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxmorph.elements import element_geometry, get_element
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.mesh import Mesh

__all__ = [
    "FacetQuadrature",
    "facet_quadrature",
    "diffusivity_per_cell",
    "element_stiffness",
    "assemble_stiffness",
    "neumann_load",
    "boundary_mass",
    "edge_midpoints",
    "flux_projection",
]

#: a boundary value: a number, an array, or a callable of the points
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


# ----------------------------------------------------------------------------------------------
# boundary flux
# ----------------------------------------------------------------------------------------------
def edge_midpoints(fac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The midside nodes of quadratic facets and the two corner nodes of each.

    Args:
        fac: (F, 3) line3 facets (a, b, mid) or (F, 6) tri6 facets (VTK order: midsides 3 on
            0–1, 4 on 1–2, 5 on 2–0).
    Returns:
        mids (M,): each midside node once; ends (M, 2): its edge's corner nodes.
    """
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
    mids, ends = edge_midpoints(fac)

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
