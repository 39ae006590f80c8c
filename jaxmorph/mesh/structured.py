"""Structured simplex grids and P1 → P2 promotion, the machinery under the generators of
:mod:`jaxmorph.mesh.generators` (and of scenario geometries).

A structured grid (per-axis node coordinates in *reference* space, an optional periodic axis, a
map to physical space) is split into 2 triangles per square or 6 tetrahedra per hex along the
Kuhn (Freudenthal) diagonal, conforming on any structured grid. :func:`to_quadratic` adds one
node per distinct edge, placing it by mapping the *reference* midpoint, so curved boundaries are
represented by the quadratic geometry.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np

from jaxmorph.elements.reference import CELL_ELEMENTS, ELEMENTS
from jaxmorph.errors import MeshError
from jaxmorph.mesh.mesh import Mesh
from jaxmorph.mesh.topology import (
    LOCAL_EDGES,
    LOCAL_FACETS,
    _unique_edges,
    edge_lookup,
    simplex_kind,
)

__all__ = ["StructuredGrid", "to_quadratic"]

#: the P1 simplex of each dimension (from the element objects)
_LINEAR = {ELEMENTS[n].dim: n for n in CELL_ELEMENTS if ELEMENTS[n].order == 1}


# ----------------------------------------------------------------------------------------------
# structured Kuhn split
# ----------------------------------------------------------------------------------------------
def _kuhn_templates(dim: int) -> np.ndarray:
    """Corner bit-vectors of the dim! Kuhn simplices of the unit cube, (dim!, dim+1, dim)."""
    out = []
    for perm in itertools.permutations(range(dim)):
        v = np.zeros(dim, dtype=np.int64)
        path = [v.copy()]
        for ax in perm:
            v[ax] = 1
            path.append(v.copy())
        out.append(path)
    return np.array(out)


def _kuhn_split(counts: Sequence[int], flips: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Grid-index coordinates of the vertices of a conforming Kuhn split of a structured grid.

    Args:
        counts: cells per axis (dim,).
        flips: per axis, a 0/1 array over the cells of that axis; 1 mirrors the split direction
            in that axis (the main diagonal then runs from the cell's high to low corner). A flip
            that depends only on its own axis keeps the split conforming.
    Returns:
        (E, dim+1, dim) integer grid indices of each simplex's vertices, positively oriented in
        index space, cells ordered by grid cell (axis 0 fastest) then template.
    """
    dim = len(counts)
    tmpl = _kuhn_templates(dim)  # (T, k, dim)
    if flips is None:
        flips = [np.zeros(c, dtype=np.int64) for c in counts]
    # offsets of every flip class (bit a set = axis a mirrored), oriented once per class
    classes = np.array(list(itertools.product([0, 1], repeat=dim)))[:, ::-1]  # class c has bits of c
    offsets = tmpl[None] ^ classes[:, None, None, :]  # (2^dim, T, k, dim)
    D = (offsets[:, :, 1:, :] - offsets[:, :, :1, :]).astype(np.float64)
    neg = np.linalg.det(D) < 0
    sw = offsets[neg]
    sw[:, [1, 2]] = sw[:, [2, 1]]
    offsets[neg] = sw
    # cell base indices and flip class, axis 0 fastest
    base = np.stack([g.ravel(order="F") for g in np.meshgrid(*[np.arange(c) for c in counts],
                                                              indexing="ij")], axis=1)
    cls = np.zeros(base.shape[0], dtype=np.int64)
    for a in range(dim):
        cls |= np.asarray(flips[a], dtype=np.int64)[base[:, a]] << a
    idx = base[:, None, None, :] + offsets[cls]  # (C, T, k, dim)
    return idx.reshape(-1, dim + 1, dim)


class StructuredGrid:
    """A structured grid: per-axis node coordinates, an optional periodic axis, a map to space."""

    def __init__(self, coords: Sequence[np.ndarray], mapping: Callable | None = None,
                 wrap: int | None = None, flips=None):
        self.coords = [np.asarray(c, dtype=np.float64) for c in coords]
        self.counts = [len(c) - 1 for c in self.coords]
        self.dim = len(self.coords)
        self.mapping = mapping
        self.wrap = wrap
        self.idx = _kuhn_split(self.counts, flips)  # (E, k, dim) unwrapped grid indices
        self.axis_idx = [np.ascontiguousarray(self.idx[:, :, a]) for a in range(self.dim)]
        self.node_shape = [n if a == wrap else n + 1 for a, n in enumerate(self.counts)]

    def node_ids(self) -> np.ndarray:
        """Global node id of every cell vertex, (E, k): axis 0 fastest, periodic axis wrapped."""
        ids = np.zeros(self.idx.shape[:2], dtype=np.int64)
        for a in reversed(range(self.dim)):
            ia = self.axis_idx[a]
            if a == self.wrap:
                ia = ia % self.counts[a]
            ids *= self.node_shape[a]
            ids += ia
        return ids

    def ref_of(self, idx: np.ndarray) -> np.ndarray:
        """Reference coordinates of (unwrapped) grid indices (..., dim) -> (..., dim)."""
        return np.stack([self.coords[a][idx[..., a]] for a in range(self.dim)], axis=-1)

    def ref_points(self) -> np.ndarray:
        """Reference coordinates of every node, (N, dim), in node-id order."""
        axes = [self.coords[a][: self.node_shape[a]] for a in range(self.dim)]
        g = np.meshgrid(*axes, indexing="ij")
        return np.stack([x.ravel(order="F") for x in g], axis=1)

    def map(self, ref: np.ndarray) -> np.ndarray:
        return ref if self.mapping is None else self.mapping(ref)

    def facet_mask(self, pred: Sequence[tuple[int, int]]) -> np.ndarray:
        """(E, n_facets) mask of local facets whose vertices all lie on one of the grid planes
        ``pred`` = [(axis, grid index), ...]."""
        fac = LOCAL_FACETS["tri" if self.dim == 2 else "tet"]
        mask = np.zeros((self.idx.shape[0], fac.shape[0]), dtype=bool)
        for axis, value in pred:
            on = self.axis_idx[axis] == value  # (E, k)
            cand = np.nonzero(on.sum(axis=1) >= self.dim)[0]  # a facet has dim vertices
            mask[cand] |= np.all(on[cand][:, fac], axis=2)
        return mask

    def build(self, cell_type: str, facet_preds: dict[str, list[tuple[int, int]]],
              regions: dict[str, np.ndarray] | None = None) -> Mesh:
        """The linear or quadratic Mesh of this grid with the given facet sets."""
        lin = _LINEAR[self.dim]
        kind = simplex_kind(lin)
        cells = self.node_ids()
        points = self.map(self.ref_points())
        facets = {}
        for name, pred in facet_preds.items():
            e, f = np.nonzero(self.facet_mask(pred))
            facets[name] = cells[e[:, None], LOCAL_FACETS[kind][f]]
        mesh = Mesh(points, cells, lin, dict(regions or {}), facets)
        if cell_type == lin:
            return mesh
        return _to_quadratic(mesh, self.mapping, self.ref_of(self.idx))


# ----------------------------------------------------------------------------------------------
# P1 -> P2
# ----------------------------------------------------------------------------------------------
def _to_quadratic(mesh: Mesh, mapping: Callable | None, cell_ref: np.ndarray | None,
                  midpoint_rule: Callable | None = None) -> Mesh:
    """Add edge midpoints; ``cell_ref`` (E, k, d) are per-cell reference vertex coordinates
    (per cell so that periodic seams average correctly), mapped to space by ``mapping``;
    ``midpoint_rule(ref_a, ref_b)`` (M, d) -> (M, d) replaces the plain average."""
    if mesh.cell_type not in _LINEAR.values():
        raise MeshError(f"to_quadratic needs a tri3 or tet4 mesh, got {mesh.cell_type}")
    kind = simplex_kind(mesh.cell_type)
    cells = np.asarray(mesh.cells, dtype=np.int64)
    points = np.asarray(mesh.points, dtype=np.float64)
    N = points.shape[0]
    edges, cell_edge, first = _unique_edges(cells, mesh.cell_type)
    le = LOCAL_EDGES[kind]
    if mapping is None:
        mid = 0.5 * (points[edges[:, 0]] + points[edges[:, 1]])
    else:
        ne = le.shape[0]
        c, l = first // ne, first % ne
        ra, rb = cell_ref[c, le[l, 0]], cell_ref[c, le[l, 1]]
        ref = 0.5 * (ra + rb) if midpoint_rule is None else np.asarray(midpoint_rule(ra, rb), dtype=np.float64)
        mid = np.asarray(mapping(ref), dtype=np.float64)
        if mid.shape != (edges.shape[0], points.shape[1]):
            want = (edges.shape[0], points.shape[1])
            raise MeshError(f"mapping returned shape {mid.shape}, expected {want}")
    new_cells = np.hstack([cells, N + cell_edge])
    facets = {}
    for name, fac in mesh.facets.items():
        fac = np.asarray(fac, dtype=np.int64)
        nvf = fac.shape[1]
        ring = [(0, 1)] if nvf == 2 else [(0, 1), (1, 2), (2, 0)]
        pairs = np.stack([fac[:, [a, b]] for a, b in ring], axis=1)  # (F, n_edges, 2)
        eid = edge_lookup(edges, pairs, N)
        if np.any(eid < 0):
            bad = int(np.nonzero(np.any(eid < 0, axis=1))[0][0])
            raise MeshError(f"facet {bad} {fac[bad].tolist()} of set {name!r} is not made of mesh edges")
        facets[name] = np.hstack([fac, N + eid])
    return Mesh(np.vstack([points, mid]), new_cells, ELEMENTS[mesh.cell_type].quadratic,
                dict(mesh.regions), facets, mesh.units)


def to_quadratic(mesh: Mesh, mapping: Callable | None = None,
                 reference_points: np.ndarray | None = None, midpoint_rule: Callable | None = None,
                 cell_reference: np.ndarray | None = None) -> Mesh:
    """Promote a tri3/tet4 mesh to tri6/tet10 by adding one node per distinct edge.

    Shared edges get one node (deduplicated). Facet sets become line3/tri6 facets with their
    midpoints in VTK order; regions are kept.

    Args:
        mesh: a linear mesh.
        mapping: optional callable (M, d_ref) -> (M, dim) that places each midpoint from the
            reference midpoint 0.5 (ref_a + ref_b) of its edge (e.g. a projection onto a curved
            surface). Without it, midpoints are the straight edge midpoints.
        reference_points: (N, d_ref) reference coordinates of the vertices passed to ``mapping``;
            defaults to ``mesh.points``. Vertices keep their physical coordinates.
        midpoint_rule: optional ``(ref_a, ref_b) -> ref_mid`` (arrays (M, d_ref)) replacing the
            average of the two vertices' reference coordinates, e.g. at a pole of a polar map,
            where the pole's angle is arbitrary and the edge's midpoint should follow the other
            vertex's meridian.
        cell_reference: (E, k, d_ref) reference coordinates of each cell's k vertices, instead of
            ``reference_points``: for a mesh made of several charts, where a vertex has different
            coordinates in the cells of different charts. Each edge's midpoint comes from the
            first cell that has the edge, so neighbouring charts must agree on shared edges.
    Returns:
        The quadratic mesh; vertex numbering unchanged, midpoint nodes appended after them.
    """
    cell_ref = None
    if mapping is not None and cell_reference is not None:
        cell_ref = np.asarray(cell_reference, dtype=np.float64)
        if cell_ref.shape[:2] != np.asarray(mesh.cells).shape:
            raise MeshError(f"cell_reference has shape {cell_ref.shape}, the cells {np.asarray(mesh.cells).shape}")
    elif mapping is not None:
        ref = mesh.points if reference_points is None else np.asarray(reference_points, dtype=np.float64)
        if ref.shape[0] != mesh.n_points:
            raise MeshError(f"reference_points has {ref.shape[0]} rows, the mesh {mesh.n_points} points")
        cell_ref = ref[np.asarray(mesh.cells)]
    return _to_quadratic(mesh, mapping, cell_ref, midpoint_rule)
