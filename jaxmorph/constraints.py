"""The boundary-condition vocabulary of every model: Dirichlet values and symmetry planes on
selected nodes, reduced to a set of free DOFs by one builder (:func:`constrain`).

DOF numbering: global dof = node · (n_orders · n_components) + order · n_components + component
(the solid: node · dim + component, one order; the shell: node · 3(p+1) + 3k + i for u^k).
Values are deviations from the reference state (displacements, in the mesh's length unit) and are
scaled with the continuation parameter t like the growth; the solver works on the free DOFs.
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
    """Prescribe ``components`` (empty: all) of the unknowns of ``orders`` (empty: all; the solid
    has one order, the shell u⁰ … u^p) at the nodes selected by ``where``.

    ``where``: a set name (facet set of a solid mesh, node/edge set of a shell mesh), node indices,
    or a predicate on the points (N, dim) -> bool (N,).
    ``value``: a number, an array with one value per selected node, or a callable of the selected
    nodes' reference coordinates (n, dim) -> (n,) or (n, n_components) (component columns). It is
    the deviation from the reference state unless ``absolute`` (then the unknown's own value).
    """

    where: Where
    components: tuple[int, ...] = ()
    value: object = 0.0
    orders: tuple[int, ...] = ()
    absolute: bool = False

    def nodes(self, mesh) -> np.ndarray:
        """The selected nodes of a solid mesh (set names are facet sets)."""
        return select_nodes(mesh, self.where, mesh.facet_nodes)


@dataclass(frozen=True)
class SymmetryPlane:
    """Symmetry plane normal to coordinate ``axis`` on the nodes ``where``: the normal component
    of the position keeps its reference value (zero normal displacement) and, for a shell, the
    normal components of the higher unknowns u^k (k ≥ 1) vanish."""

    where: Where
    axis: int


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
    return Dirichlet(where, as_indices(components), value)


def as_indices(x) -> tuple[int, ...]:
    """An int, a sequence of ints or None (empty: all) as a tuple."""
    return (x,) if isinstance(x, int) else tuple(x or ())


def symmetry(where: Where, axis: int) -> SymmetryPlane:
    """Symmetry plane normal to a coordinate axis: zero normal displacement on ``where``."""
    if int(axis) not in (0, 1, 2):
        raise ParameterError(f"symmetry plane axis must be 0, 1 or 2, got {axis}")
    return SymmetryPlane(where, int(axis))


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
    """The reduced DOF set. ``free`` and ``fixed`` partition ``range(n_dofs)``."""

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


def constrain(mesh, bcs: Sequence[Dirichlet | SymmetryPlane], named: Callable[[str], np.ndarray],
              n_components: int, n_orders: int = 1, reference: Callable | None = None,
              what: str = "prescribed displacement", rtol: float = 1e-14) -> Constraints:
    """The free and fixed DOFs of ``mesh`` (``n_orders × n_components`` unknowns per node) under
    ``bcs``; conflicting values on one DOF raise ParameterError.

    ``named``: looks up a set name's nodes. ``reference(nodes, k, c)``: the reference value of
    component c of unknown k at ``nodes`` (n,) (default 0), used by ``absolute`` values and by
    symmetry planes at k ≥ 1. ``what`` and ``rtol``: the conflict message and tolerance.
    """
    npn = n_components * n_orders
    n_dofs = mesh.n_points * npn
    values = np.full(n_dofs, np.nan)
    ref = (lambda nodes, k, c: np.zeros(nodes.shape)) if reference is None else reference

    def put(nodes, k, c, v):
        if not 0 <= c < n_components:
            raise ParameterError(f"component {c} out of range [0, {n_components})")
        at = (lambda i: f"node {int(nodes[i])} component {c}") if n_orders == 1 else \
            (lambda i: f"node {int(nodes[i])}, order {k}, component {c}")
        prescribe(values, nodes * npn + k * n_components + c, v, at, what=what, rtol=rtol)

    for bc in bcs:
        nodes = select_nodes(mesh, bc.where, named)
        if isinstance(bc, SymmetryPlane):
            for k in range(n_orders):
                put(nodes, k, bc.axis, 0.0 if k == 0 else -ref(nodes, k, bc.axis))
            continue
        v = np.asarray(bc.value(mesh.points[nodes]) if callable(bc.value) else bc.value, dtype=np.float64)
        for k in bc.orders or tuple(range(n_orders)):
            if not 0 <= k < n_orders:
                raise ParameterError(f"order {k} out of range for p = {n_orders - 1}")
            for c in bc.components or tuple(range(n_components)):
                vc = v[:, c] if v.ndim == 2 else v
                put(nodes, k, c, vc - ref(nodes, k, c) if bc.absolute else vc)
    fixed = np.nonzero(np.isfinite(values))[0]
    free = np.nonzero(~np.isfinite(values))[0]
    return Constraints(free=free, fixed=fixed, fixed_values=values[fixed], n_dofs=n_dofs)


def build_constraints(mesh, bcs: Sequence[Dirichlet | SymmetryPlane]) -> Constraints:
    """The constraints of a solid mesh: displacements, set names are facet sets."""
    return constrain(mesh, bcs, mesh.facet_nodes, mesh.dim)
