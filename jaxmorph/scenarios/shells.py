"""The shell obstacle course (MacNeal & Harder 1985; Belytschko et al. 1985): the meshes and the
small-load problems of the Scordelis–Lo roof, the pinched cylinder and the pinched hemisphere.

Each ``*_problem(n)`` returns ``(mesh, problem, measure)`` with ``measure(u_free)`` the
displacement compared with the reference value (from ``shared/design/SHELL.md``) under
:func:`jaxmorph.solve.linear_response`.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.materials import NeoHookean
from jaxmorph.shell import (ShellMesh, cylinder, fix, hemisphere, point_load, self_weight, shell_problem,
                            surface_from_map, symmetry_plane)
from jaxmorph.shell.generators import grid_coords

__all__ = ["scordelis_lo_roof", "pinched_cylinder_octant", "pinched_hemisphere_quarter", "scordelis_lo_problem",
           "pinched_cylinder_problem", "pinched_hemisphere_problem"]


# ----------------------------------------------------------------------------------------------
# meshes
# ----------------------------------------------------------------------------------------------
def scordelis_lo_roof(n: int = 16, radius: float = 25.0, length: float = 50.0, thickness: float = 0.25,
                      angle_deg: float = 40.0, diagonal: str = "alternate") -> ShellMesh:
    """A quarter of the Scordelis–Lo roof: axis along x, x ∈ [0, L/2], angle θ ∈ [0, 40°] from the
    vertical (points (x, R sin θ, R cos θ)), n × n grid. Sets: diaphragm (x = 0), midspan
    (x = L/2), crown (θ = 0, the plane y = 0), free_edge (θ = 40°)."""
    R = float(radius)
    th = np.deg2rad(angle_deg)
    m = surface_from_map(grid_coords((0.0, length / 2), n), grid_coords((0.0, th), n),
                         lambda s: np.column_stack([s[:, 0], R * np.sin(s[:, 1]), R * np.cos(s[:, 1])]),
                         lambda s: np.column_stack([np.zeros(len(s)), np.sin(s[:, 1]), np.cos(s[:, 1])]),
                         float(thickness), diagonal, side_names=("diaphragm", "midspan", "crown", "free_edge"))
    return m


def pinched_cylinder_octant(n: int = 16, radius: float = 300.0, length: float = 600.0, thickness: float = 3.0,
                            diagonal: str = "alternate") -> ShellMesh:
    """One eighth of the pinched cylinder: θ ∈ [0, π/2], z ∈ [0, L/2] (z = 0 the mid-section where
    the loads act, z = L/2 the rigid diaphragm). Sets: theta0 (plane y = 0), theta1 (plane x = 0),
    mid (z = 0), diaphragm (z = L/2). The load point (R, 0, 0) is node set ``load``."""
    m = cylinder(radius, length / 2, n, n, thickness, theta=(0.0, np.pi / 2), diagonal=diagonal)
    ns = dict(m.node_sets)
    es = dict(m.edge_sets)
    ns["mid"], ns["diaphragm"] = ns.pop("z0"), ns.pop("z1")
    es["mid"], es["diaphragm"] = es.pop("z0"), es.pop("z1")
    ns["load"] = np.array([m.nearest_node((radius, 0.0, 0.0))])
    return ShellMesh(m.points, m.cells, m.normals, m.thickness, m.params, ns, es, m.units)


def pinched_hemisphere_quarter(n: int = 16, radius: float = 10.0, thickness: float = 0.04,
                               hole_deg: float = 18.0, diagonal: str = "alternate") -> ShellMesh:
    """A quarter of the pinched hemisphere with an 18° hole: θ ∈ [0, π/2]. Sets: theta0 (plane
    y = 0), theta1 (plane x = 0), equator, hole; load points loadx (R, 0, 0), loady (0, R, 0)."""
    m = hemisphere(radius, n, n, thickness, hole_deg, diagonal=diagonal)
    ns = dict(m.node_sets)
    ns["loadx"] = np.array([m.nearest_node((radius, 0.0, 0.0))])
    ns["loady"] = np.array([m.nearest_node((0.0, radius, 0.0))])
    return ShellMesh(m.points, m.cells, m.normals, m.thickness, m.params, ns, m.edge_sets, m.units)


# ----------------------------------------------------------------------------------------------
# problems (small loads, linear response)
# ----------------------------------------------------------------------------------------------
def _elastic(E, nu, material):
    return NeoHookean.from_E_nu(E, nu) if material is None else material


def scordelis_lo_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Scordelis–Lo roof, quarter model (R = 25, L = 50, t = 0.25, 40°, E = 4.32e8, ν = 0,
    self-weight 90 per unit area). Rigid diaphragm at x = 0 (the whole fibre: u_y = u_z = 0),
    symmetry at midspan x = L/2 and at the crown y = 0, free straight edge.

    Returns (mesh, problem, measure) with ``measure(u_free)`` the downward displacement of the
    free edge's midspan point (reference 0.3024)."""
    mesh = scordelis_lo_roof(n, **kw)
    bcs = [fix("diaphragm", None, (1, 2)), symmetry_plane("midspan", 0), symmetry_plane("crown", 1)]
    p = shell_problem(mesh, _elastic(4.32e8, 0.0, material), bcs, [self_weight((0.0, 0.0, -90.0))], order=order,
                      plane=plane)
    node = mesh.nearest_node((25.0, 25.0 * np.sin(np.deg2rad(40.0)), 25.0 * np.cos(np.deg2rad(40.0))))
    return mesh, p, lambda u: -float(p.full_displacement(u)[node, 2])


def pinched_cylinder_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Pinched cylinder with rigid end diaphragms, octant model (R = 300, L = 600, t = 3,
    E = 3e6, ν = 0.3, P = 1: P/4 on the octant). Returns (mesh, problem, measure) with the
    radial displacement under the load (reference 1.8248e-5)."""
    mesh = pinched_cylinder_octant(n, **kw)
    bcs = [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), symmetry_plane("mid", 2),
           fix("diaphragm", None, (0, 1))]
    p = shell_problem(mesh, _elastic(3e6, 0.3, material), bcs, [point_load("load", (-0.25, 0.0, 0.0))],
                      order=order, plane=plane)
    node = int(mesh.nodes("load")[0])
    return mesh, p, lambda u: -float(p.full_displacement(u)[node, 0])


def pinched_hemisphere_problem(n: int = 16, order: int = 2, plane: str | int = "full", material=None, **kw):
    """Pinched hemisphere with an 18° hole, quarter model (R = 10, t = 0.04, E = 6.825e7,
    ν = 0.3, F = ±2: ±1 on the quarter, outward along x at (R, 0, 0), inward along y at
    (0, R, 0)); u⁰_z pinned at the x load point. Returns (mesh, problem, measure) with the x
    displacement at the x load point (reference 0.0924)."""
    mesh = pinched_hemisphere_quarter(n, **kw)
    bcs = [symmetry_plane("theta0", 1), symmetry_plane("theta1", 0), fix("loadx", 0, 2)]
    loads = [point_load("loadx", (1.0, 0.0, 0.0)), point_load("loady", (0.0, -1.0, 0.0))]
    p = shell_problem(mesh, _elastic(6.825e7, 0.3, material), bcs, loads, order=order, plane=plane)
    node = int(mesh.nodes("loadx")[0])
    return mesh, p, lambda u: float(p.full_displacement(u)[node, 0])
