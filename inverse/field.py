"""Growth fields: one growth component (``lR``, ``lh``, ``lz``) of a region group as a field of a few
or many coefficients, and the smoothness that regularises it.

* ``bands``: piecewise constant in N bands along an axis (default the group's long axis): band
  k = ⌊s·N⌋ of each quadrature point's reference coordinate s ∈ [0, 1) along the axis over the
  group's extent, so band edges need not follow cell faces;
* ``cells``: one value per cell of the group;
* ``nodal``: one value per vertex of the group's cells, interpolated (P1) to the quadrature points.

A field maps its coefficients c (positive stretches) to the group's values at every quadrature
point, shape (n_cells, Q): what :meth:`jaxmorph.model.Model.problem` takes for the name. The
regulariser is ½‖D log c‖², D the differences between neighbours: adjacent bands, cells that share
a face, vertices that share an edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.model import STRETCHES, split_name

__all__ = ["Field", "growth_field", "FIELD_KINDS"]

FIELD_KINDS = ("bands", "cells", "nodal")


@dataclass(frozen=True, eq=False)
class Field:
    """A growth field of ``name`` (``group:component``) with ``n`` coefficients (module docstring).

    Attributes:
        index, weight: (n_cells, Q, m): the values at the group's quadrature points are
            Σ_m weight·c[index] (m = 1 for bands and cells, the vertices per cell for nodal).
        D: (n_edges, n) differences between neighbouring coefficients (the regulariser).
        axis, s_edges: for bands, the unit axis and the band edges (reference coordinate along
            the axis, length units); centroids: (n_cells, d) reference cell centroids.
    """

    name: str
    kind: str
    n: int
    cells: np.ndarray
    index: np.ndarray
    weight: np.ndarray
    D: np.ndarray
    centroids: np.ndarray
    axis: np.ndarray | None = None
    s_edges: np.ndarray | None = None
    labels: tuple = field(default=())

    def values(self, c):
        """The group's values (n_cells, Q) of coefficients ``c`` (n,) (traceable)."""
        c = jnp.asarray(c)
        return jnp.sum(jnp.asarray(self.weight) * c[jnp.asarray(self.index)], axis=-1)

    def cell_means(self, c) -> np.ndarray:
        """The mean value over each cell's quadrature points (n_cells,)."""
        return np.asarray(self.values(c)).mean(axis=1)

    def cell_matrix(self) -> np.ndarray:
        """(n_cells, n): the linear map from coefficients to cell means (for the std of a cell)."""
        n_c, Q, m = self.index.shape
        A = np.zeros((n_c, self.n))
        rows = np.repeat(np.arange(n_c), Q * m)
        np.add.at(A, (rows, self.index.ravel()), self.weight.ravel() / Q)
        return A


def _long_axis(x: np.ndarray) -> np.ndarray:
    """The direction of the largest extent of points ``x`` (principal axis), snapped to a
    coordinate axis when within 1°, pointing to +."""
    c = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    a = vt[0]
    k = int(np.argmax(np.abs(a)))
    if abs(a[k]) > np.cos(np.radians(1.0)):
        a = np.eye(len(a))[k]
    return a if a[k] > 0 else -a


def _neighbour_pairs(cells: np.ndarray, cell_type: str) -> np.ndarray:
    """Pairs (i, j), i < j, of the given cells that share a facet."""
    from jaxmorph.mesh.topology import cell_facets, n_vertices

    cf = cell_facets(cells, cell_type)
    E, nf, _ = cf.shape
    nv = n_vertices(cell_type) - 1
    keys = np.sort(cf[:, :, :nv].reshape(E * nf, nv), axis=1)
    owner = np.repeat(np.arange(E), nf)
    order = np.lexsort(keys.T[::-1])
    ks, ow = keys[order], owner[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    pairs = np.stack([ow[:-1][same], ow[1:][same]], axis=1)
    return np.sort(pairs, axis=1)


def _differences(pairs: np.ndarray, n: int) -> np.ndarray:
    D = np.zeros((len(pairs), n))
    D[np.arange(len(pairs)), pairs[:, 0]] = -1.0
    D[np.arange(len(pairs)), pairs[:, 1]] = 1.0
    return D


def growth_field(model, name: str, kind: str = "bands", n: int = 8, axis=None) -> Field:
    """The :class:`Field` of a growth component ``name`` (e.g. ``left:lz``) of ``model`` (a
    :class:`~jaxmorph.model.RegionalSolid`): ``kind`` bands (``n`` of them along ``axis``,
    default the group's long axis), cells or nodal."""
    from jaxmorph.elements import element_geometry
    from jaxmorph.mesh.topology import n_vertices

    name = model.canonical(name)
    g, q = split_name(name)
    if q not in STRETCHES:
        raise ParameterError(f"--field {name}: only a growth component ({', '.join(STRETCHES)}) can be a field")
    if kind not in FIELD_KINDS:
        raise ParameterError(f"unknown field kind {kind!r}; use bands, cells or nodal")
    cells = np.asarray(model.setup.cells[g])
    mesh = model.setup.mesh
    geo = element_geometry(mesh, check=False)
    Q = int(model.setup.base.wdet.shape[1])
    if geo.xq.shape[1] != Q:
        raise ParameterError(f"--field {name}: the model's quadrature ({Q} points) is not the element's default")
    xq = geo.xq[cells]  # (n_c, Q, d)
    cent = mesh.points[mesh.cells[cells]].mean(axis=1)
    if kind == "bands":
        if not (isinstance(n, (int, np.integer)) and 1 <= n <= 10_000):
            raise ParameterError(f"--bands must be an integer in 1..10000, got {n!r}")
        a = _long_axis(xq.reshape(-1, xq.shape[-1])) if axis is None else np.asarray(axis, float)
        if a.shape != (xq.shape[-1],) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
            raise ParameterError(f"field axis must be {xq.shape[-1]} finite numbers, not all 0; got {axis!r}")
        a = a / np.linalg.norm(a)
        s = xq @ a
        xn = mesh.points[np.unique(mesh.cells[cells])] @ a  # the group's extent: its nodes'
        lo, hi = float(xn.min()), float(xn.max())
        k = np.clip(np.floor((s - lo) / (hi - lo) * n).astype(np.int64), 0, n - 1)
        D = _differences(np.stack([np.arange(n - 1), np.arange(1, n)], axis=1), n)
        return Field(name, kind, int(n), cells, k[..., None], np.ones(k.shape + (1,)), D, cent, a,
                     lo + (hi - lo) * np.arange(n + 1) / n, tuple(f"{name}[band {i}]" for i in range(n)))
    if kind == "cells":
        nc = len(cells)
        idx = np.broadcast_to(np.arange(nc)[:, None, None], (nc, Q, 1)).copy()
        D = _differences(_neighbour_pairs(mesh.cells[cells], mesh.cell_type), nc)
        return Field(name, kind, nc, cells, idx, np.ones((nc, Q, 1)), D, cent,
                     labels=tuple(f"{name}[cell {int(c)}]" for c in cells))
    # nodal: P1 at the cells' vertices, through the barycentric coordinates of each quadrature point
    nv = n_vertices(mesh.cell_type)
    verts = mesh.cells[cells][:, :nv]
    nodes, local = np.unique(verts, return_inverse=True)
    local = local.reshape(verts.shape)
    X = mesh.points[verts]  # (n_c, nv, d)
    T = np.transpose(X[:, 1:] - X[:, :1], (0, 2, 1))  # (n_c, d, d)
    lam = np.linalg.solve(T[:, None], (xq - X[:, :1])[..., None])[..., 0]  # (n_c, Q, d)
    W = np.concatenate([1 - lam.sum(axis=-1, keepdims=True), lam], axis=-1)
    idx = np.broadcast_to(local[:, None, :], W.shape).copy()
    from jaxmorph.mesh.topology import unique_edges

    edges = unique_edges(verts, {3: "tri3", 4: "tet4"}[nv])[0]
    pairs = np.stack([np.searchsorted(nodes, edges[:, 0]), np.searchsorted(nodes, edges[:, 1])], axis=1)
    return Field(name, kind, len(nodes), cells, idx, W, _differences(np.sort(pairs, axis=1), len(nodes)), cent,
                 labels=tuple(f"{name}[node {int(v)}]" for v in nodes))
