"""Does a deformed solid pass through itself? Boundary facets tested against each other.

A converged equilibrium need not be physical: a body grown far enough can fold through itself
(the energy knows nothing of contact). :func:`solid_self_intersections` tests the deformed
boundary: tet4/tet10 facets as (linearised) triangles, tri3/tri6 boundary edges extruded into thin
quads so that the same exact triangle–triangle test finds crossing segments. Facets that share a
node (mesh neighbours) are not tested against each other.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.mesh.intersection import p2_to_linear
from jaxmorph.mesh.mesh import CELL_TYPES
from jaxmorph.mesh.topology import boundary_facets
from jaxmorph.mesh.tritri import triangle_intersections

_CELL_TYPE = {(d, k): n for n, (d, k, _) in CELL_TYPES.items()}


def _segments(facets: np.ndarray) -> np.ndarray:
    """Boundary edges (line2 or line3 as two halves) as (S, 2) node pairs."""
    if facets.shape[1] == 2:
        return facets
    a, b, m = facets[:, 0], facets[:, 1], facets[:, 2]  # line3: ends, then midside
    return np.concatenate([np.stack([a, m], 1), np.stack([m, b], 1)])


def solid_self_intersections(points: np.ndarray, cells: np.ndarray, u: np.ndarray | None = None,
                             tol: float = 1e-9) -> np.ndarray:
    """Pairs of boundary facets of the body ``points + u`` that intersect, (K, 2) indices into the
    boundary triangles (3D) or segments (2D); empty for a body that does not pass through itself."""
    points = np.asarray(points, np.float64)
    cells = np.asarray(cells, np.int64)
    dim = points.shape[1]
    x = points if u is None else points + np.asarray(u, np.float64).reshape(points.shape)
    facets, _, _ = boundary_facets(cells, _CELL_TYPE[(dim, cells.shape[1])])
    if dim == 3:
        pts, tris = (x, facets) if facets.shape[1] == 3 else p2_to_linear(x, facets, subdivide=2)
        return triangle_intersections(pts, tris, tol=tol)
    seg = _segments(facets)
    n = x.shape[0]
    h = float(np.max(np.ptp(x, axis=0))) or 1.0
    pts = np.concatenate([np.c_[x, np.zeros(n)], np.c_[x, np.full(n, h)]])
    a, b = seg[:, 0], seg[:, 1]
    tris = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    pairs = triangle_intersections(pts, tris, tol=tol)
    s = pairs % seg.shape[0]  # both triangles of a quad belong to its segment
    s = np.unique(np.sort(s, axis=1), axis=0)
    return s[s[:, 0] != s[:, 1]]
