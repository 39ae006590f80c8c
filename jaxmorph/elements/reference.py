"""Lagrange elements on reference simplices, in VTK/meshio node order, and every fact of a cell type.

The one table of them: :data:`ELEMENTS`, one :class:`Element` per type (line2, line3, tri3, tri6,
tet4, tet10): its shape functions (JAX-traceable ``shape_fn``; ``Element.N``/``dN`` evaluate the
same basis in closed form with numpy, through a cache), quadrature, facet type, linear and
quadratic counterparts, the node permutation that flips its orientation, and its names in meshio,
VTK and XDMF. The mesh, its quality checks, file readers and writers ask it, not tables of their
own and :func:`tri6_shape` / :func:`tri6_gradient`, the P2 triangle in closed form
for numpy or jax.numpy arrays (the shell and the P2 surface tools).
"""

from __future__ import annotations

import functools
from typing import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxmorph.elements.quadrature import quadrature


def _bary(xi):
    return jnp.concatenate([jnp.array([1.0 - jnp.sum(xi)]), xi])


def _p1(xi):
    return _bary(xi)


def tri6_shape(xi, xp=np):
    """tri6 shape functions at points ``xi`` (..., 2) -> (..., 6), VTK order (vertices, then the
    midpoints of edges 01, 12, 20); ``xp`` is numpy or jax.numpy."""
    x, y = xi[..., 0], xi[..., 1]
    L = (1 - (x + y), x, y)  # L0 as _bary forms it: the solid's tri6 values are unchanged
    return xp.stack([L[0] * (2 * L[0] - 1), L[1] * (2 * L[1] - 1), L[2] * (2 * L[2] - 1),
                     4 * L[0] * L[1], 4 * L[1] * L[2], 4 * L[2] * L[0]], axis=-1)


def tri6_gradient(xi, xp=np):
    """∂N_a/∂ξ of the tri6 at points ``xi`` (..., 2) -> (..., 6, 2), the derivative of
    :func:`tri6_shape`."""
    x, y = xi[..., 0], xi[..., 1]
    L0 = 1 - (x + y)
    z = xp.zeros_like(x)
    dx = xp.stack([-(4 * L0 - 1), 4 * x - 1, z, 4 * (L0 - x), 4 * y, -4 * y], axis=-1)
    dy = xp.stack([-(4 * L0 - 1), z, 4 * y - 1, -4 * x, 4 * x, 4 * (L0 - y)], axis=-1)
    return xp.stack([dx, dy], axis=-1)


_LINE_EDGES = [(0, 1)]
_TRI_EDGES = [(0, 1), (1, 2), (2, 0)]
_TET_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]


def _line3(xi):
    L = _bary(xi)
    return jnp.concatenate([L * (2 * L - 1), jnp.stack([4 * L[0] * L[1]])])


def _tet10(xi):
    L = _bary(xi)
    return jnp.concatenate([L * (2 * L - 1), jnp.stack([4 * L[i] * L[j] for i, j in _TET_EDGES])])


class Element(eqx.Module):
    """A reference element and the facts of its cell type.

    ``shape_fn`` maps ξ (dim,) to N (n_nodes,) (traceable); :meth:`N` and :meth:`dN` give the
    values and reference gradients at quadrature points in closed form (numpy). ``facet``: the
    type of its boundary facets (None for lines); ``linear`` / ``quadratic``: the P1 / P2 type of
    the same shape; ``flip``: the local node order with vertices 1 and 2 (and their midpoints)
    swapped, which reverses the orientation; ``meshio``, ``xdmf``: its names there.
    """

    name: str = eqx.field(static=True)
    dim: int = eqx.field(static=True)
    n_nodes: int = eqx.field(static=True)
    order: int = eqx.field(static=True)
    shape: str = eqx.field(static=True)
    default_degree: int = eqx.field(static=True)
    shape_fn: Callable = eqx.field(static=True)
    #: reference coordinates of the nodes, shape (n_nodes, dim)
    nodes: np.ndarray
    facet: str | None = eqx.field(static=True, default=None)
    linear: str = eqx.field(static=True, default="")
    quadratic: str = eqx.field(static=True, default="")
    flip: tuple = eqx.field(static=True, default=())
    meshio: str = eqx.field(static=True, default="")
    xdmf: str = eqx.field(static=True, default="")

    def N(self, xi) -> np.ndarray:
        """Shape functions at points ``xi`` (Q, dim) -> (Q, n_nodes)."""
        xi = np.ascontiguousarray(xi, dtype=np.float64)
        return _evaluate(self.name, False, xi.tobytes(), xi.shape).copy()

    def dN(self, xi) -> np.ndarray:
        """Reference gradients at points ``xi`` (Q, dim) -> (Q, n_nodes, dim)."""
        xi = np.ascontiguousarray(xi, dtype=np.float64)
        return _evaluate(self.name, True, xi.tobytes(), xi.shape).copy()

    def rule(self, degree: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        return quadrature(self.shape, self.default_degree if degree is None else degree)


_LINE_NODES = np.array([[0.0], [1.0]])
_TRI_NODES = np.array([[0, 0], [1, 0], [0, 1]], float)
_TET_NODES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)


def _with_midpoints(v, edges):
    return np.vstack([v] + [0.5 * (v[i] + v[j]) for i, j in edges])


ELEMENTS: dict[str, Element] = {
    "line2": Element("line2", 1, 2, 1, "line", 1, _p1, _LINE_NODES, None, "line2", "line3", (1, 0), "line",
                     "Polyline"),
    "line3": Element("line3", 1, 3, 2, "line", 2, _line3, _with_midpoints(_LINE_NODES, _LINE_EDGES), None,
                     "line2", "line3", (1, 0, 2), "line3", "Edge_3"),
    # P1 elements have a constant gradient: one point integrates a per-cell growth exactly.
    "tri3": Element("tri3", 2, 3, 1, "triangle", 1, _p1, _TRI_NODES, "line2", "tri3", "tri6", (0, 2, 1),
                    "triangle", "Triangle"),
    "tri6": Element("tri6", 2, 6, 2, "triangle", 2, functools.partial(tri6_shape, xp=jnp),
                    _with_midpoints(_TRI_NODES, _TRI_EDGES), "line3", "tri3", "tri6", (0, 2, 1, 5, 4, 3),
                    "triangle6", "Triangle_6"),
    "tet4": Element("tet4", 3, 4, 1, "tetrahedron", 1, _p1, _TET_NODES, "tri3", "tet4", "tet10", (0, 2, 1, 3),
                    "tetra", "Tetrahedron"),
    "tet10": Element("tet10", 3, 10, 2, "tetrahedron", 2, _tet10, _with_midpoints(_TET_NODES, _TET_EDGES), "tri6",
                     "tet4", "tet10", (0, 2, 1, 3, 6, 5, 4, 7, 9, 8), "tetra10", "Tetrahedron_10"),
}

#: the cell types a mesh may be made of (lines are facets only), highest dimension and order first
CELL_ELEMENTS = tuple(sorted((n for n, e in ELEMENTS.items() if e.dim >= 2),
                             key=lambda n: (-ELEMENTS[n].dim, -ELEMENTS[n].order)))
#: jaxmorph type of each meshio cell type
FROM_MESHIO: dict[str, str] = {e.meshio: n for n, e in ELEMENTS.items()}


def _simplex_lagrange(order: int, xi: np.ndarray, gradient: bool) -> np.ndarray:
    """P1/P2 Lagrange basis on the reference simplex in closed form (numpy), VTK node order:
    values (Q, n) or gradients (Q, n, dim). The same functions as the jnp ``shape_fn`` of
    :data:`ELEMENTS` (tests compare them with ``jax.jacfwd``); numpy because evaluating those
    eagerly compiled two XLA programs per new rule (jaxmorph/arrays.py)."""
    Q, d = xi.shape
    L = np.concatenate([1.0 - xi.sum(axis=1, keepdims=True), xi], axis=1)  # (Q, d+1) barycentric
    dL = np.vstack([-np.ones((1, d)), np.eye(d)])  # (d+1, d): ∂L_a/∂ξ
    if order == 1:
        return np.broadcast_to(dL, (Q, d + 1, d)).copy() if gradient else L
    edges = {1: _LINE_EDGES, 2: _TRI_EDGES, 3: _TET_EDGES}[d]
    if not gradient:
        return np.concatenate([L * (2 * L - 1)] + [4 * L[:, [i]] * L[:, [j]] for i, j in edges], axis=1)
    vert = (4 * L - 1)[:, :, None] * dL[None]  # (Q, d+1, d)
    mid = [4 * (L[:, j, None] * dL[i] + L[:, i, None] * dL[j]) for i, j in edges]
    return np.concatenate([vert, np.stack(mid, axis=1)], axis=1)


@functools.lru_cache(maxsize=256)
def _evaluate(name: str, gradient: bool, xi_bytes: bytes, shape: tuple) -> np.ndarray:
    xi = np.frombuffer(xi_bytes, dtype=np.float64).reshape(shape)
    return _simplex_lagrange(ELEMENTS[name].order, xi, gradient)


def get_element(cell_type: str) -> Element:
    try:
        return ELEMENTS[cell_type]
    except KeyError:
        raise ValueError(f"unknown element {cell_type!r}; known: {sorted(ELEMENTS)}") from None
