"""Mesh connectivity helpers: local facets and edges, boundary facets, unique edges, P1 volumes.

All functions are vectorised numpy on integer connectivity arrays; node ordering is VTK/meshio
(tri6 midpoints on edges 01, 12, 20; tet10 on 01, 12, 20, 03, 13, 23).
"""

from __future__ import annotations

import numpy as np

from jaxmorph.elements.reference import ELEMENTS
from jaxmorph.elements.reference import FROM_MESHIO as _FROM_MESHIO
from jaxmorph.errors import MeshError

#: local vertex edges of each simplex, in the order of the quadratic midpoint nodes
LOCAL_EDGES: dict[str, np.ndarray] = {
    "tri": np.array([[0, 1], [1, 2], [2, 0]]),
    "tet": np.array([[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]]),
}

#: local facets (vertex indices) of a positively oriented simplex, ordered so that the facet's
#: right-hand normal points out of the cell (2D: outward normal of segment (a, b) is (dy, -dx))
LOCAL_FACETS: dict[str, np.ndarray] = {
    "tri": np.array([[0, 1], [1, 2], [2, 0]]),
    "tet": np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]),
}

#: meshio name of each jaxmorph cell / facet type, and back (views of the element objects)
MESHIO_NAMES: dict[str, str] = {n: e.meshio for n, e in ELEMENTS.items()}
FROM_MESHIO: dict[str, str] = dict(_FROM_MESHIO)

#: quadratic type of each linear type and back
QUADRATIC_OF = {n: e.quadratic for n, e in ELEMENTS.items()}
LINEAR_OF = {n: e.linear for n, e in ELEMENTS.items()}


def simplex_kind(cell_type: str) -> str:
    """``"tri"`` or ``"tet"`` for a cell type; line facets are ``"line"``."""
    if cell_type in ("tri3", "tri6"):
        return "tri"
    if cell_type in ("tet4", "tet10"):
        return "tet"
    if cell_type in ("line2", "line3"):
        return "line"
    raise MeshError(f"unknown cell type {cell_type!r}")


def n_vertices(cell_type: str) -> int:
    """Number of corner vertices of a (possibly quadratic) simplex type."""
    return {"tri": 3, "tet": 4, "line": 2}[simplex_kind(cell_type)]


def local_facets_quadratic(cell_type: str) -> np.ndarray:
    """Local node indices of each cell facet, (n_facets, nodes_per_facet), outward oriented.

    For quadratic cells the facet's midpoint nodes follow the facet's own VTK order
    (line3: a, b, m_ab; tri6: a, b, c, m_ab, m_bc, m_ca).
    """
    kind = simplex_kind(cell_type)
    fac = LOCAL_FACETS[kind]
    if cell_type in ("tri3", "tet4"):
        return fac
    nv = n_vertices(cell_type)
    edges = LOCAL_EDGES[kind]
    lookup = {}
    for m, (i, j) in enumerate(edges):
        lookup[(i, j)] = lookup[(j, i)] = nv + m
    out = []
    for f in fac:
        f = list(f)
        ring = [(f[a], f[(a + 1) % len(f)]) for a in range(len(f))] if len(f) == 3 else [(f[0], f[1])]
        out.append(f + [lookup[e] for e in ring])
    return np.array(out)


def cell_facets(cells: np.ndarray, cell_type: str) -> np.ndarray:
    """Every facet of every cell: (E, n_facets, nodes_per_facet) node indices, outward oriented."""
    return np.asarray(cells)[:, local_facets_quadratic(cell_type)]


def _row_keys(rows: np.ndarray) -> np.ndarray:
    """A unique integer id per distinct row of a small-int array (rows are compared exactly)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if rows.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    base = int(rows.max()) + 1
    if base ** rows.shape[1] < 2 ** 62:
        key = np.zeros(rows.shape[0], dtype=np.int64)
        for c in range(rows.shape[1]):
            key = key * base + rows[:, c]
        return key
    _, inv = np.unique(rows, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def boundary_facets(cells: np.ndarray, cell_type: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Facets that belong to exactly one cell.

    Returns:
        facets: (F, nodes_per_facet) node indices, outward oriented for positive cells.
        owner: (F,) owning cell index.
        local: (F,) local facet number inside the owner.
    Raises MeshError if a facet is shared by more than two cells (non-manifold / non-conforming).
    """
    cf = cell_facets(cells, cell_type)
    E, nf, _ = cf.shape
    nv = n_vertices(cell_type) - 1  # vertices per facet
    flat = cf.reshape(E * nf, -1)
    key = _row_keys(np.sort(flat[:, :nv], axis=1))
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    if counts.size and counts.max() > 2:
        bad = int(np.nonzero(counts[inv] > 2)[0][0])
        raise MeshError(f"facet {flat[bad, :nv].tolist()} of cell {bad // nf} is shared by "
                        f"{int(counts[inv[bad]])} cells (non-manifold mesh)")
    once = np.nonzero(counts[inv] == 1)[0]
    return flat[once], once // nf, once % nf


def facet_counts(cells: np.ndarray, cell_type: str) -> np.ndarray:
    """How many cells share each cell facet, shape (E, n_facets)."""
    cf = cell_facets(cells, cell_type)
    E, nf, _ = cf.shape
    nv = n_vertices(cell_type) - 1
    key = _row_keys(np.sort(cf.reshape(E * nf, -1)[:, :nv], axis=1))
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return counts[inv].reshape(E, nf)


def unique_edges(cells: np.ndarray, cell_type: str) -> tuple[np.ndarray, np.ndarray]:
    """Distinct vertex edges of a simplex mesh (the vertices of quadratic cells are used).

    Returns:
        edges: (M, 2) sorted vertex pairs (i < j), ordered by (i, j).
        cell_edge: (E, n_local_edges) index into ``edges`` of each local edge (``LOCAL_EDGES`` order).
    """
    edges, cell_edge, _ = _unique_edges(cells, cell_type)
    return edges, cell_edge


def _unique_edges(cells, cell_type):
    """``unique_edges`` plus the flat (cell * n_local_edges + local) index of each edge's first use."""
    cells = np.asarray(cells, dtype=np.int64)
    le = LOCAL_EDGES[simplex_kind(cell_type)]
    e = np.sort(cells[:, le], axis=2).reshape(-1, 2)
    n = int(cells.max()) + 1 if cells.size else 1
    key = e[:, 0] * n + e[:, 1]
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    return e[first], inv.reshape(cells.shape[0], le.shape[0]), first


def edge_lookup(edges: np.ndarray, pairs: np.ndarray, n: int) -> np.ndarray:
    """Index into sorted ``edges`` (M, 2) of each vertex pair in ``pairs`` (..., 2); -1 if absent."""
    pairs = np.sort(np.asarray(pairs, dtype=np.int64), axis=-1)
    q = pairs[..., 0] * n + pairs[..., 1]
    if edges.shape[0] == 0:
        return -np.ones(q.shape, dtype=np.int64)
    keys = edges[:, 0] * n + edges[:, 1]
    pos = np.clip(np.searchsorted(keys, q), 0, keys.size - 1)
    ok = keys[pos] == q
    return np.where(ok, pos, -1)


def p1_signed_volumes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Signed volume (area in 2D) of the straight simplex on the first dim+1 nodes of each cell, (E,)."""
    points = np.asarray(points, dtype=np.float64)
    dim = points.shape[1]
    X = points[np.asarray(cells)[:, : dim + 1]]  # (E, dim+1, dim)
    D = X[:, 1:, :] - X[:, :1, :]
    if dim == 2:
        return 0.5 * (D[:, 0, 0] * D[:, 1, 1] - D[:, 0, 1] * D[:, 1, 0])
    return np.einsum("ei,ei->e", np.cross(D[:, 0], D[:, 1]), D[:, 2]) / 6.0
