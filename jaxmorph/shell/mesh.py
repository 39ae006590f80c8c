"""Shell surfaces: P2 triangles in 3D with nodal normals and thickness.

A :class:`ShellMesh` is the *midsurface* of a thick shell: 6-node triangles (VTK order: vertices,
then the midpoints of edges 01, 12, 20) with 3D points, a unit normal and a thickness at every
node. The reference body is ``X(ξ, ζ) = Σ_a N_a(ξ) [X_a + ζ H_a/2 n_a]``, ζ ∈ [−1, 1] (−1 apical
/ lumen side, +1 basal); the normal points from ζ = −1 to ζ = +1. Every cell is oriented so that
``(∂X/∂ξ1 × ∂X/∂ξ2) · n > 0``. Generators are in :mod:`jaxmorph.shell.generators`.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Float, Int

from jaxmorph.elements.reference import tri6_gradient
from jaxmorph.errors import MeshError, RegionError
from jaxmorph.mesh import Mesh

__all__ = ["ShellMesh", "angle_weighted_normals", "TRI6_EDGES"]

#: local (vertex, midpoint, vertex) triples of the three edges of a tri6
TRI6_EDGES = np.array([[0, 3, 1], [1, 4, 2], [2, 5, 0]])


def _orientation(points, cells, normals) -> np.ndarray:
    """(∂X/∂ξ1 × ∂X/∂ξ2) · n̄ at the centroid of each cell (n̄ the mean nodal normal)."""
    dN = tri6_gradient(np.array([[1 / 3, 1 / 3]]))[0]  # (6, 2)
    Xe = points[cells]  # (E, 6, 3)
    t = np.einsum("ead,am->emd", Xe, dN)
    c = np.cross(t[:, 0], t[:, 1])
    return np.einsum("ed,ed->e", c, normals[cells].mean(axis=1))


def _flip(cells: np.ndarray) -> np.ndarray:
    """Reverse the orientation of tri6 cells (swap vertices 1, 2 and midpoints 01 ↔ 20)."""
    return cells[:, [0, 2, 1, 5, 4, 3]]


def angle_weighted_normals(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Unit nodal normals from the vertices' angle-weighted facet normals (for meshes without an
    analytic normal). Midside nodes get the normalised mean of their edge's vertex normals."""
    points = np.asarray(points, float)
    v = cells[:, :3]
    n = np.zeros_like(points)
    P = points[v]
    fn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    for i in range(3):
        a, b = P[:, (i + 1) % 3] - P[:, i], P[:, (i + 2) % 3] - P[:, i]
        ang = np.arccos(np.clip(np.einsum("ed,ed->e", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)),
                                -1, 1))
        np.add.at(n, v[:, i], ang[:, None] * fn)
    for (i, m, j) in TRI6_EDGES:
        n[cells[:, m]] = n[cells[:, i]] + n[cells[:, j]]
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(nn < 1e-300):
        raise MeshError("a node has no well-defined normal (unreferenced node or folded surface)")
    return n / nn

class ShellMesh(eqx.Module):
    """The midsurface of a thick shell.

    Attributes:
        points: nodal midsurface positions X_a, (N, 3).
        cells: P2 triangles, (E, 6), VTK order, oriented along the normals.
        normals: unit nodal normals n_a (apical → basal), (N, 3).
        thickness: nodal thickness H_a > 0, (N,).
        params: parameter coordinates of the nodes in the generator's map, (N, 2) (NaN if unknown).
        node_sets: name -> sorted node indices.
        edge_sets: name -> boundary edges (F, 3) as (vertex, midpoint, vertex).
        units: length unit (metadata).
    """

    points: Float[np.ndarray, "N 3"]
    cells: Int[np.ndarray, "E 6"]
    normals: Float[np.ndarray, "N 3"]
    thickness: Float[np.ndarray, " N"]
    params: Float[np.ndarray, "N 2"] | None = None
    node_sets: dict = eqx.field(default_factory=dict)
    edge_sets: dict = eqx.field(default_factory=dict)
    units: str = eqx.field(static=True, default="mm")

    def __check_init__(self):
        P, C, n, H = self.points, self.cells, self.normals, self.thickness
        if P.ndim != 2 or P.shape[1] != 3:
            raise MeshError(f"shell points must have shape (N, 3), got {P.shape}")
        if C.ndim != 2 or C.shape[1] != 6:
            raise MeshError(f"shell cells must be P2 triangles (E, 6), got {C.shape}")
        if C.size and (C.min() < 0 or C.max() >= P.shape[0]):
            raise MeshError("shell cell node index out of range")
        if n.shape != P.shape:
            raise MeshError(f"normals must have shape {P.shape}, got {n.shape}")
        if H.shape != (P.shape[0],):
            raise MeshError(f"thickness must have shape ({P.shape[0]},), got {H.shape}")
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(n)) and np.all(np.isfinite(H))):
            raise MeshError("shell mesh has NaN/inf points, normals or thickness")
        if not np.all(H > 0):
            raise MeshError(f"shell thickness must be > 0, got min {H.min():g}")
        if not np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-10):
            raise MeshError("shell normals must be unit vectors")
        if C.size:
            o = _orientation(P, C, n)
            if not np.all(o > 0):
                e = int(np.argmin(o))
                raise MeshError(f"shell cell {e} is not oriented along the normals (or degenerate): "
                                f"(X,ξ1 × X,ξ2)·n = {o[e]:.3e}; use ShellMesh.oriented(...)")

    @classmethod
    def oriented(cls, points, cells, normals=None, thickness=1.0, **kw) -> "ShellMesh":
        """Build a mesh, flipping cells whose orientation disagrees with the normals; without
        ``normals`` the angle-weighted normals of the (consistently ordered) cells are used."""
        points = np.asarray(points, np.float64)
        cells = np.asarray(cells, np.int64)
        normals = angle_weighted_normals(points, cells) if normals is None else np.asarray(normals, np.float64)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        o = _orientation(points, cells, normals)
        cells = np.where((o < 0)[:, None], _flip(cells), cells)
        H = np.broadcast_to(np.asarray(thickness, np.float64), (points.shape[0],)).copy()
        return cls(points, cells, normals, H, **kw)

    # -- sizes and sets ------------------------------------------------------------------------
    # the solid mesh's sizes (same fields, same meaning)
    n_points = Mesh.n_points
    n_cells = Mesh.n_cells

    def nodes(self, name: str) -> np.ndarray:
        if name == "all":
            return np.arange(self.n_points)
        if name in self.node_sets:
            return np.asarray(self.node_sets[name])
        if name in self.edge_sets:
            return np.unique(self.edge_sets[name])
        raise RegionError(f"unknown node set {name!r}; this shell mesh has {sorted(self.node_sets)}")

    def edges(self, name: str) -> np.ndarray:
        if name not in self.edge_sets:
            raise RegionError(f"unknown edge set {name!r}; this shell mesh has {sorted(self.edge_sets)}")
        return np.asarray(self.edge_sets[name])

    def nearest_node(self, point) -> int:
        return int(np.argmin(np.sum((self.points - np.asarray(point, float)) ** 2, axis=1)))

    def with_thickness(self, thickness) -> "ShellMesh":
        H = np.broadcast_to(np.asarray(thickness, np.float64), (self.n_points,)).copy()
        return ShellMesh(self.points, self.cells, self.normals, H, self.params, self.node_sets,
                         self.edge_sets, self.units)

    def surface_points(self, zeta: float) -> np.ndarray:
        """Reference nodal positions on the surface ζ (−1 apical, +1 basal), (N, 3)."""
        return self.points + zeta * 0.5 * self.thickness[:, None] * self.normals

    def curvature(self) -> Float[np.ndarray, " N"]:
        """An estimate of the largest normal curvature at every node (1/length), (N,): the largest
        |n_i − n_j| / |X_i − X_j| over the pairs of nodes of the cells at the node (15 pairs per
        cell), i.e. the curvature of the circle through the pair with those normals. Exact (1/R)
        on a sphere whatever the mesh size (chord and normal chord scale alike), and on a
        cylinder wherever a cell has two nodes on one hoop circle (structured meshes); 0 on a
        plane."""
        a, b = np.triu_indices(6, 1)
        pa, pb = self.cells[:, a].ravel(), self.cells[:, b].ravel()
        k = np.linalg.norm(self.normals[pa] - self.normals[pb], axis=1) / \
            np.linalg.norm(self.points[pa] - self.points[pb], axis=1)
        out = np.zeros(self.n_points)
        np.maximum.at(out, pa, k)
        np.maximum.at(out, pb, k)
        return out

    def boundary_edges(self) -> np.ndarray:
        """All edges used by one cell only, (F, 3) (vertex, midpoint, vertex)."""
        e = self.cells[:, TRI6_EDGES].reshape(-1, 3)
        key = np.sort(e[:, [0, 2]], axis=1)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return e[cnt[inv.ravel()] == 1]
