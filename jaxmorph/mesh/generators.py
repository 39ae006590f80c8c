"""Structured simplex mesh generators: rectangles, boxes, cylinders, layered annuli and tubes.

Every generator builds a structured grid in *reference* coordinates (a rectangle/box of grid
indices with per-axis node coordinates), splits each grid square into 2 triangles or each hex
into 6 tetrahedra along the Kuhn (Freudenthal) diagonal — conforming on any structured grid —
and maps the nodes to physical space. Quadratic meshes (tri6/tet10) get their edge-midpoint
nodes by mapping the *reference* midpoint through the same map, so curved boundaries (circles,
cylinders) are represented by the quadratic geometry rather than by straight edges.

The grid, its Kuhn split and P1 → P2 promotion are :mod:`jaxmorph.mesh.structured`.

All cells are positively oriented (det(dX/dξ) > 0). Boundary facet sets are node-index arrays of
facet type line2/line3 (2D) or tri3/tri6 (3D), oriented with outward normals, ordered by owning
cell then local facet. Lengths are in the caller's unit (the Mesh's ``units`` defaults to mm).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.structured import StructuredGrid

__all__ = ["rectangle", "unit_square", "box", "cylinder", "quarter_cylinder", "annulus", "tube"]


# ----------------------------------------------------------------------------------------------
# argument checks
# ----------------------------------------------------------------------------------------------
def _count(name: str, n) -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < 1:
        raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return int(n)


def _positive(name: str, x) -> float:
    x = float(x)
    if not np.isfinite(x) or x <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {x!r}")
    return x


def _cell_type(cell_type: str, dim: int) -> str:
    if cell_type not in CELL_TYPES or CELL_TYPES[cell_type][0] != dim:
        ok = [k for k, v in CELL_TYPES.items() if v[0] == dim]
        raise ValueError(f"cell_type {cell_type!r} is not a {dim}D type; use one of {ok}")
    return cell_type


# ----------------------------------------------------------------------------------------------
# rectangles and boxes
# ----------------------------------------------------------------------------------------------
def rectangle(nx: int, ny: int, size: Sequence[float] = (1.0, 1.0), cell_type: str = "tri3",
              origin: Sequence[float] = (0.0, 0.0)) -> Mesh:
    """Rectangle [x0, x0+Lx] × [y0, y0+Ly] of nx × ny squares, each split into 2 triangles.

    Returns a tri3/tri6 Mesh with (nx+1)(ny+1) vertices (+ edge midpoints for tri6) and 2 nx ny
    cells; facet sets ``left`` (x = x0), ``right``, ``bottom`` (y = y0), ``top``.
    """
    nx, ny = _count("nx", nx), _count("ny", ny)
    Lx, Ly = (_positive("size[%d]" % i, s) for i, s in enumerate(size))
    cell_type = _cell_type(cell_type, 2)
    x = origin[0] + np.linspace(0.0, Lx, nx + 1)
    y = origin[1] + np.linspace(0.0, Ly, ny + 1)
    grid = StructuredGrid([x, y])
    return grid.build(cell_type, {"left": [(0, 0)], "right": [(0, nx)],
                                  "bottom": [(1, 0)], "top": [(1, ny)]})


def unit_square(n: int, cell_type: str = "tri3", size: Sequence[float] = (1.0, 1.0)) -> Mesh:
    """Square [0, Lx] × [0, Ly] of n × n cells split into triangles (see ``rectangle``)."""
    return rectangle(n, n, size=size, cell_type=cell_type)


def box(nx: int, ny: int, nz: int, size: Sequence[float] = (1.0, 1.0, 1.0), cell_type: str = "tet4",
        origin: Sequence[float] = (0.0, 0.0, 0.0)) -> Mesh:
    """Box origin + [0, Lx] × [0, Ly] × [0, Lz] of nx ny nz hexes, each split into 6 tets (Kuhn).

    Returns a tet4/tet10 Mesh with (nx+1)(ny+1)(nz+1) vertices (+ one midpoint per edge for
    tet10) and 6 nx ny nz cells; facet sets ``xmin, xmax, ymin, ymax, zmin, zmax``.
    """
    n = [_count("nx", nx), _count("ny", ny), _count("nz", nz)]
    L = [_positive("size[%d]" % i, s) for i, s in enumerate(size)]
    cell_type = _cell_type(cell_type, 3)
    grid = StructuredGrid([origin[a] + np.linspace(0.0, L[a], n[a] + 1) for a in range(3)])
    preds = {}
    for a, ax in enumerate("xyz"):
        preds[f"{ax}min"] = [(a, 0)]
        preds[f"{ax}max"] = [(a, n[a])]
    return grid.build(cell_type, preds)


# ----------------------------------------------------------------------------------------------
# cylinders
# ----------------------------------------------------------------------------------------------
def concentric_disk_map(ab: np.ndarray) -> np.ndarray:
    """Shirley–Chiu concentric map of the square [-1, 1]² onto the unit disk, (M, 2) -> (M, 2).

    Square rings max(|a|, |b|) = r go to circles of radius r; the Jacobian determinant is the
    constant π/4 (no degenerate cells). It is smooth inside each of the 8 triangles cut by the
    axes-aligned diagonals |a| = |b| — which are mesh lines of the cylinder grids here.
    """
    a, b = ab[:, 0], ab[:, 1]
    first = np.abs(a) >= np.abs(b)
    r = np.where(first, a, b)
    num = np.where(first, b, a)
    safe = np.where(r == 0.0, 1.0, r)
    t = np.where(r == 0.0, 0.0, num / safe)
    phi = np.where(first, 0.25 * np.pi * t, 0.5 * np.pi - 0.25 * np.pi * t)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


def _cylinder_map(radius: float):
    def mapping(ref):
        xy = radius * concentric_disk_map(ref[:, :2])
        return np.column_stack([xy, ref[:, 2]])
    return mapping


def cylinder(radius: float = 1.0, height: float = 2.0, n_radial: int = 4, n_axial: int = 8,
             cell_type: str = "tet4") -> Mesh:
    """Solid cylinder x² + y² ≤ R², 0 ≤ z ≤ H.

    A (2 n_radial)² square grid over [-1, 1]² is mapped to the disk by the concentric map
    (``concentric_disk_map``), extruded in n_axial layers, and each hex split into 6 tets with the
    split mirrored per quadrant so that every cell diagonal through the square's corners and the
    map's kink lines are mesh edges. tet10 midpoints are mapped through the same map, so the side
    surface is curved (its nodes lie on r = R).

    Returns a tet4/tet10 Mesh with 24 n_radial² n_axial cells; facet sets ``bottom`` (z = 0),
    ``top`` (z = H), ``side`` (r = R).
    """
    R, H = _positive("radius", radius), _positive("height", height)
    nr, nz = _count("n_radial", n_radial), _count("n_axial", n_axial)
    cell_type = _cell_type(cell_type, 3)
    s = np.linspace(-1.0, 1.0, 2 * nr + 1)
    s[nr] = 0.0
    half = (np.arange(2 * nr) < nr).astype(np.int64)  # mirror the split in the lower halves
    grid = StructuredGrid([s, s, np.linspace(0.0, H, nz + 1)], _cylinder_map(R),
                 flips=[half, half, np.zeros(nz, dtype=np.int64)])
    side = [(0, 0), (0, 2 * nr), (1, 0), (1, 2 * nr)]
    return grid.build(cell_type, {"bottom": [(2, 0)], "top": [(2, nz)], "side": side})


def quarter_cylinder(radius: float = 1.0, height: float = 2.0, n_radial: int = 4, n_axial: int = 8,
                     cell_type: str = "tet4") -> Mesh:
    """The quarter x ≥ 0, y ≥ 0 of ``cylinder`` (same construction on the square [0, 1]²).

    Returns a tet4/tet10 Mesh with 6 n_radial² n_axial cells; facet sets ``x0`` (plane x = 0),
    ``y0`` (plane y = 0), ``bottom`` (z = 0), ``top`` (z = H), ``side`` (r = R).
    """
    R, H = _positive("radius", radius), _positive("height", height)
    nr, nz = _count("n_radial", n_radial), _count("n_axial", n_axial)
    cell_type = _cell_type(cell_type, 3)
    s = np.linspace(0.0, 1.0, nr + 1)
    grid = StructuredGrid([s, s, np.linspace(0.0, H, nz + 1)], _cylinder_map(R))
    return grid.build(cell_type, {"x0": [(0, 0)], "y0": [(1, 0)], "bottom": [(2, 0)],
                                  "top": [(2, nz)], "side": [(0, nr), (1, nr)]})


# ----------------------------------------------------------------------------------------------
# layered annuli and tubes
# ----------------------------------------------------------------------------------------------
def _layers(r_inner, layer_thicknesses, n_per_layer, layer_names):
    """Radial node coordinates, the cumulative cell counts per layer and the layer names."""
    r0 = _positive("r_inner", r_inner)
    th = [_positive(f"layer_thicknesses[{i}]", t) for i, t in enumerate(np.atleast_1d(layer_thicknesses))]
    if not th:
        raise ValueError("layer_thicknesses must name at least one layer")
    if np.ndim(n_per_layer) == 0:
        n_per_layer = [n_per_layer] * len(th)
    if len(n_per_layer) != len(th):
        raise ValueError(f"n_per_layer has {len(n_per_layer)} entries for {len(th)} layers")
    nl = [_count(f"n_per_layer[{i}]", n) for i, n in enumerate(n_per_layer)]
    names = [f"layer{i}" for i in range(len(th))] if layer_names is None else [str(x) for x in layer_names]
    if len(names) != len(th) or len(set(names)) != len(names) or "all" in names:
        raise ValueError(f"layer_names must be {len(th)} distinct names other than 'all', got {names}")
    r, start = [np.array([r0])], r0
    for t, n in zip(th, nl):
        r.append(start + t * np.arange(1, n + 1) / n)
        start += t
    return np.concatenate(r), np.cumsum(nl), names


def _theta(theta_range, n_theta):
    t0, t1 = (float(t) for t in theta_range)
    span = t1 - t0
    if not (np.isfinite(span) and 0 < span <= 2 * np.pi + 1e-12):
        raise ValueError(f"theta_range must satisfy 0 < θ1 - θ0 ≤ 2π, got {theta_range}")
    full = abs(span - 2 * np.pi) <= 1e-12
    n = _count("n_theta", n_theta)
    if full and n < 3:
        raise ValueError("a full ring needs n_theta ≥ 3")
    return np.linspace(t0, t1, n + 1), full


def _polar(ref):
    out = ref.copy()
    out[:, 0] = ref[:, 0] * np.cos(ref[:, 1])
    out[:, 1] = ref[:, 0] * np.sin(ref[:, 1])
    return out


def _layer_regions(grid: StructuredGrid, cum, names):
    """Per-layer cell regions (by the cell's radial grid index)."""
    ir = grid.axis_idx[0].min(axis=1)
    layer = np.searchsorted(cum, ir, side="right")
    return {name: np.nonzero(layer == i)[0] for i, name in enumerate(names)}


def annulus(r_inner: float, layer_thicknesses: Sequence[float], n_theta: int,
            n_per_layer: Sequence[int] | int, theta_range: tuple[float, float] = (0.0, 2 * np.pi),
            cell_type: str = "tri3", layer_names: Sequence[str] | None = None) -> Mesh:
    """2D layered annulus (or arc) r_inner ≤ r ≤ r_inner + Σ thicknesses, θ in theta_range.

    The polar grid has n_theta angular cells and n_per_layer[i] radial cells in layer i; tri6
    midpoints are placed through the polar map (curved edges).

    Returns a tri3/tri6 Mesh with regions ``<layer>`` per layer (default ``layer0``, ``layer1``…)
    and facet sets ``inner``, ``outer`` and, for a partial arc, ``start`` (θ = θ0) and ``end`` (θ = θ1).
    """
    r, cum, names = _layers(r_inner, layer_thicknesses, n_per_layer, layer_names)
    th, full = _theta(theta_range, n_theta)
    cell_type = _cell_type(cell_type, 2)
    grid = StructuredGrid([r, th], _polar, wrap=1 if full else None)
    nr, nt = len(r) - 1, len(th) - 1
    preds = {"inner": [(0, 0)], "outer": [(0, nr)]}
    if not full:
        preds.update(start=[(1, 0)], end=[(1, nt)])
    return grid.build(cell_type, preds, _layer_regions(grid, cum, names))


def tube(r_inner: float, layer_thicknesses: Sequence[float], length: float, n_theta: int,
         n_per_layer: Sequence[int] | int, n_axial: int,
         theta_range: tuple[float, float] = (0.0, 2 * np.pi), cell_type: str = "tet4",
         layer_names: Sequence[str] | None = None) -> Mesh:
    """3D layered tube (or tube sector) about the z axis, 0 ≤ z ≤ length.

    The (r, θ, z) grid is split into tets (6 per grid hex); tet10 midpoints go through the polar
    map. Regions as in ``annulus``; facet sets ``inner``, ``outer``, ``bottom`` (z = 0), ``top``
    (z = length) and, for a partial θ range, ``start`` / ``end``.
    """
    r, cum, names = _layers(r_inner, layer_thicknesses, n_per_layer, layer_names)
    th, full = _theta(theta_range, n_theta)
    L, nz = _positive("length", length), _count("n_axial", n_axial)
    cell_type = _cell_type(cell_type, 3)
    grid = StructuredGrid([r, th, np.linspace(0.0, L, nz + 1)], _polar, wrap=1 if full else None)
    nr, nt = len(r) - 1, len(th) - 1
    preds = {"inner": [(0, 0)], "outer": [(0, nr)], "bottom": [(2, 0)], "top": [(2, nz)]}
    if not full:
        preds.update(start=[(1, 0)], end=[(1, nt)])
    return grid.build(cell_type, preds, _layer_regions(grid, cum, names))

