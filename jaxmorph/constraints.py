"""Dirichlet conditions, symmetry planes and pinned points as a reduced set of free DOFs.

DOF numbering: global dof = node * dim + component. A constraint fixes components of nodes to
values (displacements, in the mesh's length unit); the solver works on the remaining free DOFs.
Prescribed values are scaled with the continuation parameter t like the growth.
"""

from __future__ import annotations

from typing import Callable, Sequence, Union

from dataclasses import dataclass

import equinox as eqx
import numpy as np

from jaxmorph.errors import MeshError, ParameterError

Where = Union[str, np.ndarray, Sequence[int], Callable[[np.ndarray], np.ndarray]]


@dataclass(frozen=True)
class Dirichlet:
    """Fix ``components`` of the nodes selected by ``where`` to ``value``.

    ``where``: a facet-set name, node indices, or a predicate on the points (N, dim) -> bool (N,).
    ``value``: a number, an array with one value per selected node, or a callable of the selected
    nodes' coordinates (n, dim) -> (n,) per component.
    """

    where: Where
    components: tuple[int, ...]
    value: object = 0.0

    def nodes(self, mesh) -> np.ndarray:
        return select_nodes(mesh, self.where, mesh.facet_nodes)


def select_nodes(mesh, where: Where, named: Callable[[str], np.ndarray]) -> np.ndarray:
    """Sorted node indices chosen by a set name (looked up with ``named``), a predicate on
    ``mesh.points`` or explicit indices; an empty predicate or an index out of range raises."""
    if isinstance(where, str):
        return named(where)
    if callable(where):
        sel = np.nonzero(np.asarray(where(mesh.points), dtype=bool))[0]
        if sel.size == 0:
            raise MeshError("a boundary-condition predicate selected no node")
        return sel
    sel = np.unique(np.asarray(where, dtype=np.int64))
    if sel.size and (sel.min() < 0 or sel.max() >= mesh.n_points):
        raise MeshError(f"node index out of range [0, {mesh.n_points})")
    return sel


def fix(where: Where, components: Sequence[int] | int | None = None, value=0.0) -> Dirichlet:
    """A Dirichlet condition; ``components=None`` means all components (clamped)."""
    if isinstance(components, int):
        components = (components,)
    return Dirichlet(where, tuple(components) if components is not None else (), value)


def symmetry(where: Where, axis: int) -> Dirichlet:
    """Symmetry plane normal to a coordinate axis: zero normal displacement on ``where``."""
    return Dirichlet(where, (int(axis),), 0.0)


def nearest_node(mesh, point) -> int:
    """Index of the node closest to ``point``."""
    p = np.asarray(point, dtype=np.float64)
    return int(np.argmin(np.sum((mesh.points - p) ** 2, axis=1)))


def pin(mesh, point, components: Sequence[int] | None = None) -> Dirichlet:
    """Pin the node nearest to ``point`` (all components unless given)."""
    return fix(np.array([nearest_node(mesh, point)]), components)


def rigid_body_pins(mesh) -> list[Dirichlet]:
    """Pins that remove exactly the rigid motions (3 in 2D, 6 in 3D) of an otherwise free body.

    Node a: all components; node b (farthest from a): the components normal to a→b except one;
    in 3D node c (farthest from the line ab): the component normal to the plane abc.
    """
    X = mesh.points
    d = mesh.dim
    a = int(np.argmin(X.sum(axis=1)))
    b = int(np.argmax(np.sum((X - X[a]) ** 2, axis=1)))
    ab = X[b] - X[a]
    k = int(np.argmax(np.abs(ab)))  # b keeps its motion along the dominant axis of a→b
    pins = [fix(np.array([a]), None), fix(np.array([b]), tuple(i for i in range(d) if i != k))]
    if d == 3:
        t = ab / np.linalg.norm(ab)
        r = (X - X[a]) - np.outer((X - X[a]) @ t, t)
        c = int(np.argmax(np.sum(r**2, axis=1)))
        n = np.cross(ab, X[c] - X[a])
        j = [i for i in range(3) if i != k][int(np.argmax(np.abs(n[[i for i in range(3) if i != k]])))]
        pins.append(fix(np.array([c]), (j,)))
    return pins


class Constraints(eqx.Module):
    """The reduced DOF set. ``free`` and ``fixed`` partition ``range(n_points * dim)``."""

    free: np.ndarray
    fixed: np.ndarray
    fixed_values: np.ndarray
    n_dofs: int = eqx.field(static=True)


def prescribe(values: np.ndarray, dofs: np.ndarray, v, where: Callable[[int], str],
              what: str = "prescribed value", rtol: float = 1e-12) -> None:
    """Write ``v`` into ``values[dofs]`` (NaN = not yet prescribed), in place. NaN/inf values, or a
    value that differs from one already prescribed there, raise ParameterError naming
    ``where(i)`` (the i-th entry's node/component)."""
    v = np.broadcast_to(np.asarray(v, dtype=np.float64), dofs.shape)
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"a {what} is NaN/inf")
    old = values[dofs]
    clash = np.isfinite(old) & (np.abs(old - v) > rtol * (1 + np.abs(v)))
    if np.any(clash):
        i = int(np.nonzero(clash)[0][0])
        raise ParameterError(f"conflicting {what}s {old[i]} and {v[i]} on {where(i)}")
    values[dofs] = v


def build_constraints(mesh, bcs: Sequence[Dirichlet]) -> Constraints:
    """Collect conditions; conflicting values on one DOF raise ParameterError."""
    d = mesh.dim
    n_dofs = mesh.n_points * d
    values = np.full(n_dofs, np.nan)
    for bc in bcs:
        nodes = bc.nodes(mesh)
        comps = bc.components or tuple(range(d))
        for comp in comps:
            if not 0 <= comp < d:
                raise ParameterError(f"component {comp} out of range for a {d}D mesh")
            v = bc.value
            if callable(v):
                v = np.asarray(v(mesh.points[nodes]), dtype=np.float64)
                v = v[:, comp] if v.ndim == 2 else v
            prescribe(values, nodes * d + comp, v, lambda i: f"node {int(nodes[i])} component {comp}",
                      what="prescribed displacement", rtol=1e-14)
    fixed = np.nonzero(np.isfinite(values))[0]
    free = np.nonzero(~np.isfinite(values))[0]
    return Constraints(free=free, fixed=fixed, fixed_values=values[fixed], n_dofs=n_dofs)
