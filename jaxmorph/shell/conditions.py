"""The shell's boundary conditions and dead loads.

Conditions are the vocabulary of :mod:`jaxmorph.constraints` (:class:`~jaxmorph.constraints.Dirichlet`
with orders, :class:`~jaxmorph.constraints.SymmetryPlane`) under the shell's names: a clamped edge
fixes every u^k (the whole fibre); a symmetry plane with coordinate normal m sets m·u⁰ = m·X and
m·u^k = 0 (k ≥ 1). Loads are dead (a linear work term −t f·u): point loads, surface tractions,
pressure and self-weight, gathered into the nodal load vector by :func:`load_vector`; except
:func:`follower_pressure`, a pressure on the deformed surface with the potential −t p V(u)
(tables from :func:`follower_table`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from jaxmorph.constraints import (Constraints, Dirichlet, SymmetryPlane, Where, as_indices, constrain, select_nodes,
                                  symmetry)
from jaxmorph.errors import ParameterError
from jaxmorph.shell.element import ShellQuadrature, cell_jacobians
from jaxmorph.shell.mesh import ShellMesh

__all__ = ["clamp", "symmetry_plane", "fix", "shell_constraints", "PointLoad", "SurfaceLoad", "point_load",
           "surface_load", "self_weight", "pressure", "FollowerPressure", "follower_pressure", "follower_table",
           "load_vector"]


# ----------------------------------------------------------------------------------------------
# boundary conditions
# ----------------------------------------------------------------------------------------------
def clamp(where: Where) -> Dirichlet:
    """Clamped edge: every u^k keeps its reference value (the whole fibre is fixed)."""
    return Dirichlet(where)


def symmetry_plane(where: Where, axis: int) -> SymmetryPlane:
    """Symmetry plane normal to coordinate ``axis``: m·u⁰ = m·X and m·u^k = 0 for k ≥ 1."""
    return symmetry(where, axis)


def fix(where: Where, orders: Sequence[int] | int | None = None, components: Sequence[int] | int | None = None,
        value=0.0, absolute: bool = False) -> Dirichlet:
    """Prescribe ``components`` (default all) of the unknowns u^k, k in ``orders`` (default all),
    at the nodes ``where`` (a node/edge-set name, indices or a predicate on the points).

    ``value``: a number, one value per selected node, or a callable of the selected nodes'
    reference positions (n, 3) -> (n, 3) (component columns) or (n,). It is the *deviation*
    from the reference state unless ``absolute`` (then the value of u^k itself). Scaled by t.
    """
    return Dirichlet(where, as_indices(components), value, as_indices(orders), absolute)


def shell_constraints(mesh: ShellMesh, bcs, order: int, U_ref: np.ndarray) -> Constraints:
    """The free and fixed DOFs (node·3(p+1) + 3k + i) of ``bcs`` on ``mesh``; ``U_ref``
    (N, p+1, 3) is the reference state that ``absolute`` values and symmetry planes refer to."""
    return constrain(mesh, bcs, mesh.nodes, 3, order + 1, lambda nodes, k, c: U_ref[nodes, k, c],
                     what="prescribed shell value", rtol=1e-12)


# ----------------------------------------------------------------------------------------------
# loads (dead loads: a linear work term −t f·u)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointLoad:
    """Force ``force`` (3,) on each selected node, acting at the fibre point ζ (work f·x(ζ))."""

    where: Where
    force: tuple
    zeta: float = 0.0


@dataclass(frozen=True)
class SurfaceLoad:
    """Traction per unit *reference* area of the surface ζ: (3,), or a callable
    (points (E, Q, 3), unit normals (E, Q, 3)) -> (E, Q, 3) at that surface's quadrature points."""

    traction: object
    zeta: float = 0.0


def point_load(where: Where, force, zeta: float = 0.0) -> PointLoad:
    return PointLoad(where, tuple(np.asarray(force, float).tolist()), float(zeta))


def surface_load(traction, zeta: float = 0.0) -> SurfaceLoad:
    return SurfaceLoad(traction, float(zeta))


def self_weight(q) -> SurfaceLoad:
    """A body/self-weight load ``q`` (3,) per unit midsurface area (e.g. (0, 0, −90))."""
    return SurfaceLoad(tuple(np.asarray(q, float).tolist()), 0.0)


def pressure(p: float, side: str = "apical") -> SurfaceLoad:
    """Dead pressure ``p`` on the apical (ζ = −1, pushes along +n) or basal (ζ = +1, along −n)
    reference surface. Not a follower load: it acts along the reference normal."""
    if side not in ("apical", "basal"):
        raise ParameterError(f"pressure side must be 'apical' or 'basal', got {side!r}")
    s = 1.0 if side == "apical" else -1.0
    return SurfaceLoad(lambda X, n: s * p * n, -1.0 if side == "apical" else 1.0)


@dataclass(frozen=True)
class FollowerPressure:
    """Pressure on the *current* surface ζ (a follower load), conservative: the potential
    −``signed`` · V, V the volume enclosed by the deformed surface ζ (on its −n side)."""

    signed: float
    zeta: float


def follower_pressure(p: float, side: str = "apical") -> FollowerPressure:
    """Pressure ``p`` on the *deformed* apical (ζ = −1, pushes along the current +n: a pressure in
    the lumen) or basal (ζ = +1, along −n: an outside pressure) surface, with the potential
    ``∓p V(u)``: V = (1/3) ∫ x·n da over the deformed surface, the volume it encloses. Exact
    (conservative, symmetric tangent) where that surface is closed, or closed by symmetry planes
    *through the origin* (x·n = 0 on them, so the missing faces add nothing). For a small load
    it is :func:`pressure` to first order; its tangent adds the load stiffness."""
    if side not in ("apical", "basal"):
        raise ParameterError(f"pressure side must be 'apical' or 'basal', got {side!r}")
    return FollowerPressure(float(p) if side == "apical" else -float(p), -1.0 if side == "apical" else 1.0)


def follower_table(loads, quad: ShellQuadrature, order: int) -> tuple[np.ndarray, np.ndarray]:
    """The follower pressures of ``loads``: signed pressures (F,) and tables S (F, Q, 6(p+1), 3) with
    ``[x,ξ1  x,ξ2  x](ξ_q) = Σ_A U_A ⊗ S_fqA`` on the surface ζ_f (A = a(p+1) + k, as in D), so
    that the enclosed volume is V = (1/3) Σ_q w_q det[x,ξ1  x,ξ2  x] (exact: the integrand is of
    degree 4 in ξ, the full in-plane rule's degree; the reduced rule integrates it approximately)."""
    fl = [ld for ld in loads if isinstance(ld, FollowerPressure)]
    Q = quad.n_plane
    S = np.zeros((len(fl), Q, 6, order + 1, 3))
    for f, ld in enumerate(fl):
        zk = ld.zeta ** np.arange(order + 1)
        S[f] = np.concatenate([quad.dN, quad.N[..., None]], -1)[:, :, None, :] * zk[None, None, :, None]
    return np.array([ld.signed for ld in fl], float), S.reshape(len(fl), Q, 6 * (order + 1), 3)


def load_vector(mesh: ShellMesh, loads, quad: ShellQuadrature, order: int) -> np.ndarray:
    """The nodal load vector f (N·3(p+1),) conjugate to the unknowns u^k (force units)."""
    f = np.zeros((mesh.n_points, order + 1, 3))
    k = np.arange(order + 1)
    for ld in loads:
        if isinstance(ld, PointLoad):
            nodes = select_nodes(mesh, ld.where, mesh.nodes)
            f[nodes] += (ld.zeta ** k)[None, :, None] * np.asarray(ld.force, float)[None, None, :]
        elif isinstance(ld, SurfaceLoad):
            z = np.array([ld.zeta])
            J = cell_jacobians(mesh, quad, z)[:, :, 0]  # (E, Q, 3, 3)
            cr = np.cross(J[..., 0], J[..., 1])
            dA = np.linalg.norm(cr, axis=-1)
            n = cr / dA[..., None]
            Xs = np.einsum("qa,eai->eqi", quad.N, mesh.surface_points(ld.zeta)[mesh.cells])
            tr = ld.traction(Xs, n) if callable(ld.traction) else np.broadcast_to(np.asarray(ld.traction, float), Xs.shape)
            fa = np.einsum("q,qa,eq,eqi->eai", quad.w_plane, quad.N, dA, tr)  # (E, 6, 3)
            np.add.at(f, (mesh.cells[:, :, None], k[None, None, :]),
                      (ld.zeta ** k)[None, None, :, None] * fa[:, :, None, :])
        elif not isinstance(ld, FollowerPressure):  # follower pressures are energy terms (follower_table)
            raise ParameterError(f"unknown shell load {ld!r}")
    return f.reshape(-1)
