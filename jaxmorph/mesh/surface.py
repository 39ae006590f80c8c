"""A boundary surface as flat simplices: curved (quadratic) facets subdivided into small flat
triangles (3D) or segments (2D), so that distances to the surface see its curvature.

The chord of a flat triangle spanning a quadratic facet is off the true surface by ~ h²κ/8 (on the
default stomach mesh ~0.15 µm): a shape distance measured to flat facets is biased by that much.
Subdividing each facet into k² sub-triangles (k segments in 2D) whose vertices lie on the
quadratic map cuts the chord error by k².
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxmorph.elements.reference import ELEMENTS
from jaxmorph.errors import MeshError

__all__ = ["SurfaceMap", "subdivision", "surface_map", "simplex_measures", "triangle_lattice"]

#: sub-divisions per facet edge of a quadratic facet (16 sub-triangles); linear facets are flat
DEFAULT_SUBDIVISION = 4


def triangle_lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Lattice points (i, j), i + j ≤ n, of the reference triangle ((n+1)(n+2)/2, 2) and its n²
    sub-triangles in local lattice indices (n², 3), oriented like the cell."""
    ij = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {p: k for k, p in enumerate(ij)}
    tris = []
    for j in range(n):
        for i in range(n - j):
            tris.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if i + j < n - 1:
                tris.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    return np.array(ij, dtype=np.int64), np.array(tris, dtype=np.int64)


@functools.lru_cache(maxsize=None)
def subdivision(facet_type: str, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(W, local)`` of a facet type (``line2``, ``line3``, ``tri3``, ``tri6``) cut ``k`` times per
    edge: ``W`` (V, n_nodes) maps the facet's nodes to the V sub-vertices (the facet's shape
    functions there), ``local`` (S, d + 1) are the sub-simplices (S = k in 2D, k² in 3D), ordered
    like the facet (same orientation)."""
    if facet_type not in ELEMENTS or ELEMENTS[facet_type].dim not in (1, 2):
        raise MeshError(f"no surface subdivision for facet type {facet_type!r}; use line2, line3, tri3 or tri6")
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise MeshError(f"subdivision: k must be an integer ≥ 1, got {k!r}")
    el = ELEMENTS[facet_type]
    if el.dim == 1:
        xi = np.linspace(0.0, 1.0, k + 1)[:, None]
        local = np.stack([np.arange(k), np.arange(1, k + 1)], axis=1)
    else:
        ij, local = triangle_lattice(k)
        xi = ij / k
    W = el.N(xi)
    W[np.abs(W) < 1e-15] = 0.0
    W.flags.writeable = False
    local.flags.writeable = False
    return W, local


class SurfaceMap(eqx.Module):
    """Nodal coordinates → the flat simplices of a subdivided boundary surface.

    Attributes:
        facets: node indices of the facets, shape (F, n_facet_nodes).
        weights: sub-vertex weights (V, n_facet_nodes) (:func:`subdivision`).
        local: sub-simplices of one facet (S, d + 1), indices into its V sub-vertices.
        facet_type: ``tri6`` etc.; ``k``: cuts per facet edge.
    """

    facets: Int[np.ndarray, "F kf"]
    weights: Float[np.ndarray, "V kf"]
    local: Int[np.ndarray, "S d1"]
    facet_type: str = eqx.field(static=True)
    k: int = eqx.field(static=True)

    @property
    def n_simplices(self) -> int:
        return int(self.facets.shape[0] * self.local.shape[0])

    @property
    def nodes(self) -> np.ndarray:
        """The mesh nodes the surface uses (sorted)."""
        return np.unique(self.facets)

    def vertices(self, x: Float[Array, "N dim"]) -> Float[Array, "F V dim"]:
        """Sub-vertices of every facet at nodal coordinates ``x`` (on the quadratic map)."""
        return jnp.einsum("vk,fkd->fvd", self.weights, jnp.asarray(x)[self.facets])

    def simplices(self, x: Float[Array, "N dim"]) -> Float[Array, "T d1 dim"]:
        """The flat simplices (T = F·S, d + 1 vertices each) at nodal coordinates ``x``."""
        v = self.vertices(x)
        F = v.shape[0]
        return v[:, self.local].reshape(F * self.local.shape[0], self.local.shape[1], v.shape[-1])

    def mesh_arrays(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(points (F·V, dim), cells (T, d + 1))`` of the subdivided surface, for a file."""
        v = np.asarray(self.vertices(x))
        F, V, dim = v.shape
        cells = (np.arange(F)[:, None, None] * V + np.asarray(self.local)[None]).reshape(-1, self.local.shape[1])
        return v.reshape(F * V, dim), cells


def surface_map(facets, facet_type: str, k: int | None = None) -> SurfaceMap:
    """The :class:`SurfaceMap` of boundary ``facets`` (F, n_facet_nodes) of type ``facet_type``;
    quadratic facets are cut ``k`` times per edge (default :data:`DEFAULT_SUBDIVISION`), linear
    ones are kept (k = 1: they are flat already)."""
    facets = np.asarray(facets, dtype=np.int64)
    el = ELEMENTS.get(facet_type)
    if el is None or el.dim not in (1, 2):
        raise MeshError(f"no surface subdivision for facet type {facet_type!r}; use line2, line3, tri3 or tri6")
    if facets.ndim != 2 or facets.shape[1] != el.n_nodes or facets.shape[0] == 0:
        raise MeshError(f"surface facets of type {facet_type} must have shape (F ≥ 1, {el.n_nodes}), "
                        f"got {facets.shape}")
    k = (DEFAULT_SUBDIVISION if k is None else int(k)) if el.order > 1 else 1
    W, local = subdivision(facet_type, k)
    return SurfaceMap(facets, W, local, facet_type, k)


def simplex_measures(simplices) -> tuple[np.ndarray, np.ndarray]:
    """``(measure, normal)`` of flat simplices (T, d + 1, d): area (3D) or length (2D), and the unit
    normal (T, d) (right-hand rule / the segment turned clockwise). numpy or jax arrays."""
    xp = jnp if not isinstance(simplices, np.ndarray) else np
    s = simplices
    if s.shape[-1] == 3:
        n = xp.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0])
        a = xp.sqrt(xp.sum(n * n, axis=-1))
        return 0.5 * a, n / xp.where(a > 0, a, 1.0)[:, None]
    t = s[:, 1] - s[:, 0]
    L = xp.sqrt(xp.sum(t * t, axis=-1))
    n = xp.stack([t[:, 1], -t[:, 0]], axis=-1)
    return L, n / xp.where(L > 0, L, 1.0)[:, None]
