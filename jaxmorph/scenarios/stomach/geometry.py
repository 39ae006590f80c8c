"""Stomach meshes: the 3D half tube, the 2D elliptical section, and their left/right halves.

The LEFT side of the stomach (x < 0) is the one that grows in every hypothesis; the halves are
regions ``<layer>_left`` / ``<layer>_right`` by the x of each cell's vertex centroid
(:func:`split_left_right`), split from the generic layered meshes of :mod:`jaxmorph.mesh`.
All lengths in µm.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.mesh import Mesh, annulus, tube
from jaxmorph.mesh.topology import boundary_facets
from jaxmorph.scenarios.stomach.params import Stomach2DParams, Stomach3DParams

__all__ = ["LAYERS", "LEFT_REGIONS", "split_left_right", "tube_mesh", "section_mesh"]

LAYERS = ("endoderm", "mesoderm")
LEFT_REGIONS = ("endoderm_left", "mesoderm_left")
#: vertices per cell of each element type (the centroid is that of the vertices, not midpoints)
_VERTICES = {"tri3": 3, "tri6": 3, "tet4": 4, "tet10": 4}


def split_left_right(mesh: Mesh, layers: Sequence[str] | None = None) -> Mesh:
    """``mesh`` with, for each region of ``layers`` (default: every region), the regions
    ``<layer>_left`` (cells whose vertex centroid has x < 0) and ``<layer>_right`` (x ≥ 0),
    added after the existing regions."""
    cx = mesh.points[mesh.cells[:, :_VERTICES[mesh.cell_type]], 0].mean(axis=1)
    regions = dict(mesh.regions)
    for name in list(mesh.regions) if layers is None else layers:
        cells = mesh.region(name)
        regions[f"{name}_left"] = cells[cx[cells] < 0]
        regions[f"{name}_right"] = cells[cx[cells] >= 0]
    return Mesh(mesh.points, mesh.cells, mesh.cell_type, regions, mesh.facets, mesh.units)


def tube_mesh(params: Stomach3DParams) -> Mesh:
    """The half tube (θ ∈ [0, π], y ≥ 0) with regions endoderm/mesoderm(_left/_right) in µm."""
    res = params.mesh_resolution()
    if res.n_theta % 2:
        raise ParameterError("n_theta must be even (the pinned mid-dorsal node and the left/right split "
                             "lie on the θ = π/2 grid line)")
    m = tube(params.r_lumen, [params.t_endoderm, params.t_mesoderm], params.length, res.n_theta,
             [res.n_endoderm, res.n_mesoderm], res.n_axial, theta_range=(0.0, math.pi),
             cell_type=res.cell_type, layer_names=LAYERS)
    m = split_left_right(m, LAYERS)
    return Mesh(m.points, m.cells, m.cell_type, m.regions, m.facets, "um")


def _keep_cells(m: Mesh, keep: np.ndarray):
    """Cells ``keep`` (mask) of ``m``, renumbered with only their nodes: (points, cells, new cell
    id per old cell (-1: dropped), the kept nodes' old indices)."""
    new_id = -np.ones(m.n_cells, np.int64)
    new_id[keep] = np.arange(keep.sum())
    cells = np.asarray(m.cells)[keep]
    used = np.unique(cells)
    node_id = -np.ones(m.n_points, np.int64)
    node_id[used] = np.arange(used.size)
    return np.asarray(m.points)[used], node_id[cells], new_id


def section_mesh(params: Stomach2DParams) -> tuple[Mesh, dict]:
    """The section mesh (tri6 by default, µm) and its landmarks (node indices for the metrics):
    a polar grid r ∈ [r_lumen, r_out] mapped to concentric ellipses, the liver kept over its
    angular range only (see :mod:`jaxmorph.scenarios.stomach.section2d`)."""
    res = params.mesh_resolution()
    if res.n_theta % 4:
        raise ParameterError("n_theta must be a multiple of 4 (nodes at the lateral and dorsal/ventral extremes)")
    a, b = 0.5 * params.width, 0.5 * params.height
    t_e, t_m, t_b, t_l = params.t_endoderm, params.t_mesoderm, params.t_boundary, params.t_liver
    wall = t_e + t_m
    if not 0 < t_b < t_m or wall >= min(a, b):
        raise ParameterError(f"layer thicknesses must satisfy 0 < t_boundary < t_mesoderm and t_endoderm + "
                             f"t_mesoderm < half the width ({min(a, b)} µm)")
    r0 = min(a, b) - wall  # polar grid radius of the lumen (only the grid; the map fixes the shape)
    R_s = r0 + wall
    n_sub = max(res.n_mesoderm, 1)
    layers = ["endoderm", "mesoderm_core", "mesoderm_skin", "liver"]
    m = annulus(r0, [t_e, t_m - t_b, t_b, t_l], res.n_theta, [res.n_endoderm, n_sub, 1, res.n_liver],
                cell_type=res.cell_type, layer_names=layers)
    m = split_left_right(m, layers)
    # keep the liver layer only over its angular range
    P0, c0 = np.asarray(m.points), np.asarray(m.cells)
    th_c = np.arctan2(P0[c0[:, :3], 1].mean(axis=1), P0[c0[:, :3], 0].mean(axis=1))
    lo, hi = np.radians(params.liver_theta_deg)
    keep = np.ones(m.n_cells, bool)
    liver = np.asarray(m.regions["liver"])
    keep[liver] = (th_c[liver] >= lo) & (th_c[liver] <= hi) & (params.liver != "absent")
    P, cells, new_id = _keep_cells(m, keep)
    # map the polar grid to the concentric ellipses
    r = np.hypot(P[:, 0], P[:, 1])
    th = np.arctan2(P[:, 1], P[:, 0])
    d = R_s - r
    X = np.stack([(a - d) * np.cos(th), (b - d) * np.sin(th)], axis=1)

    def region(*names):
        idx = np.concatenate([np.asarray(m.regions[n]) for n in names])
        idx = new_id[idx]
        return np.unique(idx[idx >= 0])

    regions = {
        "endoderm_left": region("endoderm_left"), "endoderm_right": region("endoderm_right"),
        "mesoderm_left": region("mesoderm_core_left", "mesoderm_skin_left"),
        "mesoderm_right": region("mesoderm_core_right", "mesoderm_skin_right"),
        "boundary_left": region("mesoderm_skin_left"), "boundary_right": region("mesoderm_skin_right"),
        "liver": region("liver"),
        "endoderm": region("endoderm"), "mesoderm": region("mesoderm_core", "mesoderm_skin"),
    }
    fac, _, _ = boundary_facets(cells, m.cell_type)
    on_lumen = np.all(np.abs(r[fac] - r0) < 1e-9 * R_s, axis=1)
    on_liver = np.all(np.abs(r[fac] - (R_s + t_l)) < 1e-9 * R_s, axis=1)
    facets = {"lumen": fac[on_lumen], "outer": fac[~on_lumen], "liver_outer": fac[on_liver]}
    mesh = Mesh(X, cells, m.cell_type, regions, facets, "um")
    marks = _section_landmarks(params, r, th, R_s, wall)
    marks["wall_frames"] = _wall_frames(P[cells[:, :3]].mean(axis=1), R_s, a, b)
    return mesh, marks


def _wall_frames(centroids: np.ndarray, R_s: float, a: float, b: float) -> np.ndarray:
    """Per cell (E, 3, 3), columns: the wall's tangent, its outward normal and the out-of-plane
    axis, at the cell's vertex centroid (polar-grid coordinates (E, 2), before the elliptical
    map). The cell lies on the ellipse of semi-axes (a − d, b − d), d = R_s − r its depth; the
    normal of x²/A² + y²/B² = 1 at (A cos θ, B sin θ) is ∝ (cos θ / A, sin θ / B)."""
    th = np.arctan2(centroids[:, 1], centroids[:, 0])
    d = R_s - np.hypot(centroids[:, 0], centroids[:, 1])
    n = np.stack([np.cos(th) / (a - d), np.sin(th) / (b - d)], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    Q = np.zeros((len(th), 3, 3))
    Q[:, :2, 0] = np.stack([n[:, 1], -n[:, 0]], axis=1)  # (tangent, normal, z) right-handed
    Q[:, :2, 1] = n
    Q[:, 2, 2] = 1.0
    return Q


def _section_landmarks(params: Stomach2DParams, r, th, R_s: float, wall: float) -> dict:
    """Node indices at given (depth below the outer surface, θ) of the polar grid: the material
    lines across each wall, the mirror-image midline pairs, the lateral wall arcs, the pins."""
    t_m = params.t_mesoderm
    n = params.mesh_resolution().n_theta

    def node(depth, theta):
        i = int(np.argmin((r - (R_s - depth)) ** 2 + (R_s * np.angle(np.exp(1j * (th - theta)))) ** 2))
        if abs(r[i] - (R_s - depth)) > 1e-6 * R_s or abs(np.angle(np.exp(1j * (th[i] - theta)))) > 1e-9:
            raise ParameterError(f"no node at depth {depth}, θ = {np.degrees(theta):.1f}°")
        return i

    walls = {}
    for side, theta in (("left", math.pi), ("right", 0.0)):
        walls[f"endoderm_{side}"] = (node(wall, theta), node(t_m, theta))
        walls[f"mesoderm_{side}"] = (node(t_m, theta), node(0.0, theta))
    ks = np.arange(-n // 4, n // 4 + 1)  # θ_k from −π/2 (ventral) to +π/2 (dorsal)
    pairs = np.array([[node(0.0, math.pi - 2 * math.pi * k / n), node(0.0, 2 * math.pi * k / n)] for k in ks])
    # the lateral wall arcs (outer stomach surface within ±wall_arc_deg of y = 0), ventral to dorsal
    ka = int(round(params.wall_arc_deg / 360.0 * n))
    arc = np.arange(-ka, ka + 1)
    arcs = {"left": (np.array([node(0.0, math.pi - 2 * math.pi * k / n) for k in arc]), 1.0),
            "right": (np.array([node(0.0, 2 * math.pi * k / n) for k in arc]), -1.0)}
    return dict(walls=walls, midline_pairs=pairs, arcs=arcs, pin_dorsal=node(0.0, math.pi / 2),
                pin_ventral=node(wall, -math.pi / 2), pin_right_outer=node(0.0, 0.0),
                pin_right_lumen=node(wall, 0.0))
