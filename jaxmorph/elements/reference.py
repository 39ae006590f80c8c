"""Lagrange shape functions on reference simplices, in VTK/meshio node order.

The one table of them: :data:`ELEMENTS` (JAX-traceable ``shape_fn``; ``Element.N``/``dN``
evaluate the same basis in closed form with numpy, through a cache) and :func:`tri6_shape` / :func:`tri6_gradient`, the P2 triangle in closed form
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


_TRI_EDGES = [(0, 1), (1, 2), (2, 0)]
_TET_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]


def _tet10(xi):
    L = _bary(xi)
    return jnp.concatenate([L * (2 * L - 1), jnp.stack([4 * L[i] * L[j] for i, j in _TET_EDGES])])


class Element(eqx.Module):
    """A reference element: shape functions ``N(ξ)`` and a default quadrature degree.

    ``shape_fn`` maps ξ (dim,) to N (n_nodes,) (traceable); :meth:`N` and :meth:`dN` give the
    values and reference gradients at quadrature points in closed form (numpy).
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


_TRI_NODES = np.array([[0, 0], [1, 0], [0, 1]], float)
_TET_NODES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)


def _with_midpoints(v, edges):
    return np.vstack([v] + [0.5 * (v[i] + v[j]) for i, j in edges])


ELEMENTS: dict[str, Element] = {
    # P1 elements have a constant gradient: one point integrates a per-cell growth exactly.
    "tri3": Element("tri3", 2, 3, 1, "triangle", 1, _p1, _TRI_NODES),
    "tri6": Element("tri6", 2, 6, 2, "triangle", 2, functools.partial(tri6_shape, xp=jnp),
                    _with_midpoints(_TRI_NODES, [(0, 1), (1, 2), (2, 0)])),
    "tet4": Element("tet4", 3, 4, 1, "tetrahedron", 1, _p1, _TET_NODES),
    "tet10": Element("tet10", 3, 10, 2, "tetrahedron", 2, _tet10,
                     _with_midpoints(_TET_NODES, [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)])),
}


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
    edges = _TRI_EDGES if d == 2 else _TET_EDGES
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
