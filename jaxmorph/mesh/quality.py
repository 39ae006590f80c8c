"""Mesh validation: catch the input errors that would otherwise surface as a singular or NaN solve;
repair helpers (orientation, coincident nodes)."""

from __future__ import annotations

import warnings

import numpy as np

from jaxmorph.elements.geometry import element_geometry, jacobians
from jaxmorph.elements.reference import get_element
from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.mesh.mesh import Mesh
from jaxmorph.mesh.topology import LOCAL_EDGES, facet_counts, n_vertices, p1_signed_volumes, simplex_kind

__all__ = ["check_mesh", "cell_quality", "merge_coincident_nodes", "merge_points", "orient_cells"]

_SHOW = 8  # how many offending indices a message lists
#: |coordinates| and extents within [1/_RANGE, _RANGE]: volumes (~ extent^3) and their squares
#: stay normal float64 numbers
_RANGE = 1e50
#: nodes closer than this × the mesh extent are taken as one position (coincident)
_COINCIDENT = 1e-10


def _list(ix) -> str:
    ix = [int(i) for i in np.asarray(ix).ravel()]
    s = ", ".join(str(i) for i in ix[:_SHOW])
    return s + (f", … ({len(ix)} in all)" if len(ix) > _SHOW else "")


def _normalised(pts: np.ndarray) -> np.ndarray:
    """Points shifted to the origin and divided by the extent (unchanged if that is 0 or inf)."""
    if pts.size == 0 or not np.all(np.isfinite(pts)):
        return pts
    L = float(np.max(np.ptp(pts, axis=0)))
    return (pts - pts.min(axis=0)) / L if 0.0 < L < np.inf else pts


def cell_quality(mesh: Mesh) -> np.ndarray:
    """Mean-ratio shape quality of the straight simplex on each cell's vertices, (E,) in [0, 1].

    1 for an equilateral triangle / regular tetrahedron, → 0 for a flat cell:
    tri: 4√3 A / Σ l²; tet: 12 (3 V)^(2/3) / Σ l² (l: the 3 or 6 edge lengths).
    """
    pts = _normalised(np.asarray(mesh.points, dtype=np.float64))  # scale-free; no overflow at 1e200
    X = pts[np.asarray(mesh.cells)[:, : mesh.dim + 1]]
    vol = np.abs(p1_signed_volumes(pts, mesh.cells))
    k = X.shape[1]
    i, j = np.triu_indices(k, 1)
    l2 = np.sum((X[:, i] - X[:, j]) ** 2, axis=(1, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        if mesh.dim == 2:
            q = 4.0 * np.sqrt(3.0) * vol / l2
        else:
            q = 12.0 * np.cbrt(3.0 * vol) ** 2 / l2
    return np.where(l2 > 0, q, 0.0)




def orient_cells(mesh: Mesh) -> Mesh:
    """The same mesh with every negatively oriented cell's vertices 1 and 2 swapped.

    Orientation is judged by the straight simplex through the vertices (the usual problem with
    meshes from other tools, e.g. a gmsh surface drawn clockwise). Facet sets are unchanged.
    """
    cells = np.asarray(mesh.cells).copy()
    neg = p1_signed_volumes(mesh.points, cells) < 0
    cells[neg] = cells[neg][:, list(mesh.element.flip)]  # vertices 1, 2 (and their midpoints) swapped
    return Mesh(mesh.points, cells, mesh.cell_type, mesh.regions, mesh.facets, mesh.units)


def _check_topology(cells: np.ndarray, cell_type: str) -> None:
    """MeshError for a topology defect that volumes and Jacobians do not show: two cells on the
    same vertices, a facet shared by more than two cells (overlapping or non-manifold cells), and
    for quadratic cells an edge whose midpoint node differs between the cells that share it (a
    non-conforming seam: the mesh is cut along it)."""
    nv = n_vertices(cell_type)
    vs = np.sort(cells[:, :nv], axis=1)
    _, first, counts = np.unique(vs, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        row = vs[first[np.argmax(counts > 1)]]
        same = np.nonzero(np.all(vs == row, axis=1))[0]
        raise MeshError(f"cells {_list(same)} have the same vertices {row.tolist()}: a duplicated cell")
    fc = facet_counts(cells, cell_type)
    over = np.argwhere(fc > 2)
    if over.size:
        e, f = (int(x) for x in over[0])
        raise MeshError(f"facet {f} of cell {e} is shared by {int(fc[e, f])} cells (at most 2 can share a facet): "
                        f"overlapping or non-manifold cells; bad cells: {_list(np.unique(over[:, 0]))}")
    if cells.shape[1] > nv:  # quadratic: one midpoint node per vertex edge
        le = LOCAL_EDGES[simplex_kind(cell_type)]
        pairs = np.sort(cells[:, le], axis=2).reshape(-1, 2)  # (E * n_edges, 2)
        mids = cells[:, nv:].reshape(-1)
        order = np.lexsort((mids, pairs[:, 1], pairs[:, 0]))
        p, m = pairs[order], mids[order]
        same_edge = np.all(p[1:] == p[:-1], axis=1)
        bad = np.nonzero(same_edge & (m[1:] != m[:-1]))[0]
        if bad.size:
            k = int(bad[0])
            raise MeshError(f"edge {p[k].tolist()} has midpoint node {int(m[k])} in one cell and {int(m[k + 1])} in "
                            f"another: the cells do not conform there (merge the midpoint nodes)")


def check_mesh(mesh: Mesh) -> dict:
    """Validate ``mesh``; raise MeshError naming the first offending point, cell or set.

    Checks, in order: finite coordinates; cell node indices in range; no cell repeating a node;
    every point referenced by a cell; region cell indices and facet-set node indices in range;
    coordinates and extent within [1e-50, 1e50] (else volumes overflow float64); positive
    Jacobian at the quadrature points (``element_geometry``), no duplicated cell, no facet of
    more than two cells and one midpoint node per edge (:func:`_check_topology`) and, for all
    cells, at the vertices
    (the straight simplex through the vertices must have positive volume, and for
    tri6/tet10 the quadratic Jacobian at each vertex must be positive too). Warns (MeshWarning)
    about nodes at one position that share no cell — a hidden crack; see merge_coincident_nodes.

    Returns:
        summary dict: ``n_points``, ``n_cells``, ``cell_type``, ``volume`` (total, area in 2D),
        ``min_cell_volume``, ``max_cell_volume``, ``min_quality`` (mean ratio, see
        ``cell_quality``), ``regions`` (name -> cell count), ``facets`` (name -> facet count).
    """
    pts = np.asarray(mesh.points)
    cells = np.asarray(mesh.cells)
    N, E = pts.shape[0], cells.shape[0]
    if E == 0:
        raise MeshError("mesh has no cells")

    bad = np.nonzero(~np.all(np.isfinite(pts), axis=1))[0]
    if bad.size:
        raise MeshError(f"point {int(bad[0])} has a non-finite coordinate {pts[bad[0]].tolist()} "
                        f"(non-finite points: {_list(bad)})")

    if not np.issubdtype(cells.dtype, np.integer):
        raise MeshError(f"cells must be integer node indices, got dtype {cells.dtype}")
    oob = np.nonzero(np.any((cells < 0) | (cells >= N), axis=1))[0]
    if oob.size:
        e = int(oob[0])
        raise MeshError(f"cell {e} has node indices {cells[e].tolist()} outside [0, {N}) "
                        f"(bad cells: {_list(oob)})")

    s = np.sort(cells, axis=1)
    rep = np.nonzero(np.any(s[:, 1:] == s[:, :-1], axis=1))[0]
    if rep.size:
        e = int(rep[0])
        raise MeshError(f"cell {e} repeats a node: {cells[e].tolist()} (bad cells: {_list(rep)})")

    used = np.zeros(N, dtype=bool)
    used[cells.ravel()] = True
    unref = np.nonzero(~used)[0]
    if unref.size:
        raise MeshError(f"unreferenced point(s) {_list(unref)} — they would make the stiffness "
                        f"singular; remove them or use them in a cell")

    for name, ix in mesh.regions.items():
        ix = np.asarray(ix)
        if ix.size and (not np.issubdtype(ix.dtype, np.integer) or ix.min() < 0 or ix.max() >= E):
            raise MeshError(f"region {name!r} has cell indices outside [0, {E})")
    kf = {"line2": 2, "line3": 3, "tri3": 3, "tri6": 6}[mesh.facet_type]
    for name, fac in mesh.facets.items():
        fac = np.asarray(fac)
        if fac.ndim != 2 or (fac.size and fac.shape[1] != kf):
            raise MeshError(f"facet set {name!r} must have shape (F, {kf}) for {mesh.facet_type} "
                            f"facets, got {fac.shape}")
        if fac.size:
            badf = np.nonzero(np.any((fac < 0) | (fac >= N), axis=1))[0]
            if badf.size:
                f = int(badf[0])
                raise MeshError(f"facet {f} of set {name!r} has node indices {fac[f].tolist()} "
                                f"outside [0, {N})")

    L = float(np.max(np.ptp(pts, axis=0)))
    big = float(np.max(np.abs(pts)))
    if big > _RANGE or 0.0 < L < 1.0 / _RANGE:
        raise MeshError(f"mesh coordinates reach {big:.3g} over an extent of {L:.3g}: volumes and "
                        f"stiffnesses (~ extent^{mesh.dim} and its square) over- or underflow float64 "
                        f"outside [{1 / _RANGE:g}, {_RANGE:g}]; express the mesh in another length unit "
                        f"(units now {mesh.units!r})")

    # straight-simplex volume at the vertices (catches inverted / flat cells for every type),
    # judged on normalised coordinates
    scale = L ** mesh.dim
    vol = p1_signed_volumes(_normalised(pts), cells)
    badv = np.nonzero(~(vol > 1e-14))[0]
    vol = vol * scale
    if badv.size:
        e = int(badv[0])
        kind = "inverted" if vol[e] < 0 else "degenerate (zero volume)"
        raise MeshError(f"cell {e} is {kind}: signed vertex volume {vol[e]:.3e} "
                        f"(nodes {cells[e].tolist()}); bad cells: {_list(badv)}")

    _check_topology(cells, mesh.cell_type)
    geo = element_geometry(mesh)  # raises on non-positive det at quadrature points

    if mesh.cell_type in ("tri6", "tet10"):
        el = get_element(mesh.cell_type)
        xi = el.nodes[: n_vertices(mesh.cell_type)]
        det = np.linalg.det(jacobians(mesh, xi))  # (E, n_vertices)
        bad = np.nonzero(~(det > 1e-12 * scale))
        if bad[0].size:
            e, v = int(bad[0][0]), int(bad[1][0])
            raise MeshError(f"cell {e} is inverted at its vertex {v}: det(dX/dxi) = {det[e, v]:.3e} "
                            f"(midpoint nodes too far off the straight edges; nodes "
                            f"{cells[e].tolist()}); bad cells: {_list(np.unique(bad[0]))}")

    rep = _first_copies(pts, _COINCIDENT * L)
    dup = np.nonzero(rep != np.arange(N))[0]
    if dup.size:  # cells are not degenerate here, so no two copies share a cell
        warnings.warn(MeshWarning(
            f"{dup.size} node(s) coincide with another node (within {_COINCIDENT * L:.3g}) but share no "
            f"cell: a hidden crack, along which the parts of the mesh separate (nodes {_list(dup)} are "
            f"copies of {_list(rep[dup])}); merge them with "
            f"jaxmorph.mesh.merge_coincident_nodes(mesh, tol={_COINCIDENT * L:.3g})"), stacklevel=2)

    cv = geo.wdet.sum(axis=1)
    q = cell_quality(mesh)
    return {
        "n_points": N,
        "n_cells": E,
        "cell_type": mesh.cell_type,
        "volume": float(cv.sum()),
        "min_cell_volume": float(cv.min()),
        "max_cell_volume": float(cv.max()),
        "min_quality": float(q.min()),
        "regions": {k: int(np.asarray(v).size) for k, v in mesh.regions.items()},
        "facets": {k: int(np.asarray(v).shape[0]) for k, v in mesh.facets.items()},
    }


def _first_copies(pts: np.ndarray, tol: float) -> np.ndarray:
    """For each point the lowest index of the points within ``tol`` of it (transitively)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    N = pts.shape[0]
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray") if N else np.zeros((0, 2), int)
    if not len(pairs):
        return np.arange(N)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(N, N))
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, N)
    np.minimum.at(first, label, np.arange(N))
    return first[label]


def merge_points(points: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Points within ``tol`` of each other (transitively) merged: ``(inverse, first)``, where
    ``first`` (M,) indexes the kept representatives (the lowest index of each group, in order)
    and ``inverse`` (N,) gives each point's position among them."""
    first, inverse = np.unique(_first_copies(np.asarray(points, np.float64), tol), return_inverse=True)
    return inverse.ravel(), first


def merge_coincident_nodes(mesh: Mesh, tol: float | None = None) -> Mesh:
    """A copy of ``mesh`` with nodes closer than ``tol`` merged into the lowest-numbered one.

    ``tol`` is a length in the mesh's units (default 1e-10 × the mesh extent; chains of close
    nodes merge as one). Cells and facet sets are renumbered and the kept points keep their
    order; regions (cell indices) are unchanged. Raises MeshError if a merge collapses a cell
    (``tol`` too large) or the points are not finite.
    """
    pts = np.asarray(mesh.points, dtype=np.float64)
    if not np.all(np.isfinite(pts)):
        raise MeshError("merge_coincident_nodes needs finite coordinates")
    tol = _COINCIDENT * float(np.max(np.ptp(pts, axis=0))) if tol is None else float(tol)
    if not tol >= 0:
        raise MeshError(f"merge tolerance must be >= 0, got {tol}")
    rep = _first_copies(pts, tol)
    keep = rep == np.arange(pts.shape[0])
    new = (np.cumsum(keep) - 1)[rep]
    cells = new[np.asarray(mesh.cells)]
    s = np.sort(cells, axis=1)
    bad = np.nonzero(np.any(s[:, 1:] == s[:, :-1], axis=1))[0]
    if bad.size:
        raise MeshError(f"merging nodes closer than {tol:g} collapses cell {int(bad[0])} (nodes "
                        f"{np.asarray(mesh.cells)[bad[0]].tolist()}; {bad.size} such cells); use a smaller tol")
    facets = {k: new[np.asarray(f)] for k, f in mesh.facets.items()}
    return Mesh(pts[keep], cells, mesh.cell_type, mesh.regions, facets, mesh.units)
