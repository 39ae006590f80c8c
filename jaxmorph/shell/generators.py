"""Shell midsurfaces from analytic maps: :func:`surface_from_map` and the generators built on it.

Generators map a structured grid in a parameter rectangle ``(s1, s2)`` through an analytic surface
map; edge midpoints are the images of the parameter midpoints (curved edges), normals are the
analytic normals, and coincident nodes (periodic seams, poles) are merged. The parameter
coordinates of every node are kept in ``params`` (used to map solids or transport fields onto the
shell). Node sets name the parameter-rectangle sides (and generator-specific names); edge sets are
the corresponding boundary edges as line3 node triples ``(v0, mid, v1)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from jaxtyping import Float

from jaxmorph.mesh.quality import merge_points
from jaxmorph.shell.mesh import TRI6_EDGES, ShellMesh

__all__ = ["surface_from_map", "surface_from_params", "grid_coords", "lattice_tri6", "plate", "strip", "cylinder",
           "capped_tube", "hemisphere", "cube_sphere"]


def grid_coords(bounds, n, grading=None) -> np.ndarray:
    """``n + 1`` grid coordinates from ``bounds[0]`` to ``bounds[1]``, (n+1,), uniform or through
    ``grading`` (a map of [0, 1] onto itself)."""
    a, b = float(bounds[0]), float(bounds[1])
    s = np.linspace(0.0, 1.0, int(n) + 1)
    if grading is not None:
        s = np.asarray(grading(s), float)
    return a + (b - a) * s


def lattice_tri6(s1: Float[np.ndarray, " n1"], s2: Float[np.ndarray, " n2"], diagonal: str = "alternate",
                 pole: str | None = None) -> Float[np.ndarray, "M 2"]:
    """The parameters of the six nodes of every P2 triangle of a structured grid, (6E, 2) (cells
    in consecutive sixes, VTK order, counter-clockwise in (s1, s2)); see :func:`surface_from_map`
    for ``diagonal`` and ``pole``. Edge midpoints are parameter midpoints."""
    n1, n2 = s1.size - 1, s2.size - 1
    I, J = np.meshgrid(np.arange(n1), np.arange(n2), indexing="ij")
    I, J = I.ravel(), J.ravel()
    c00, c10, c11, c01 = [np.stack([I + a, J + b], -1) for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))]
    if diagonal == "alternate":
        flip = (I + J) % 2 == 1
    elif diagonal == "right":
        flip = np.zeros(I.shape, bool)
    elif diagonal == "left":
        flip = np.ones(I.shape, bool)
    else:
        raise ValueError(f"diagonal must be 'alternate', 'right' or 'left', got {diagonal!r}")
    f = flip[:, None]
    # triangles as lattice (i, j) vertex triples, counter-clockwise in (s1, s2)
    tA = np.stack([c00, c10, np.where(f, c01, c11)], 1)
    tB = np.stack([np.where(f, c10, c00), c11, c01], 1)
    tris = np.concatenate([tA, tB])  # (E, 3, 2) lattice indices
    V = np.stack([s1[tris[..., 0]], s2[tris[..., 1]]], -1)  # (E, 3, 2) parameters

    # midpoints in parameter space (along the s1 line of the non-pole endpoint at a pole)
    mids = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = V[:, i].copy(), V[:, j].copy()
        if pole is not None:
            pv = s2[-1] if pole == "s2max" else s2[0]
            ap, bp = np.isclose(a[:, 1], pv), np.isclose(b[:, 1], pv)
            a[ap, 0] = b[ap, 0]
            b[bp, 0] = a[bp, 0]
        mids.append(0.5 * (a + b))
    return np.concatenate([V, np.stack(mids, 1)], axis=1).reshape(-1, 2)


def _merged_cells(X, S, normal):
    """Tri6 cells from the node positions X (6E, 3) of separate cells (parameters S (6E, 2)):
    coincident nodes merged, degenerate cells (collapsed at a pole) and their nodes dropped.
    ``normal``: (points (M, 3), params (M, 2)) -> (M, 3), normalised here.
    Returns (points, cells, unit normals, params)."""
    scale = float(np.max(np.ptp(X, axis=0)))
    inv, first = merge_points(X, 1e-9 * scale)
    points, params = X[first], S[first]
    cells = inv.reshape(-1, 6)
    keep = (cells[:, 0] != cells[:, 1]) & (cells[:, 1] != cells[:, 2]) & (cells[:, 2] != cells[:, 0])
    cells = cells[keep]
    # drop nodes that only degenerate cells used
    used = np.unique(cells)
    remap = -np.ones(points.shape[0], np.int64)
    remap[used] = np.arange(used.size)
    cells, points, params = remap[cells], points[used], params[used]
    nrm = np.asarray(normal(points, params), float)
    return points, cells, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), params


def _edges_within(cells, on) -> np.ndarray:
    """The cell edges (F, 3) (vertex, midpoint, vertex) whose three nodes are all ``on`` (N,)."""
    E6 = cells[:, TRI6_EDGES].reshape(-1, 3)
    return E6[on[E6].all(axis=1)]


def surface_from_map(s1: Sequence[float], s2: Sequence[float], position: Callable, normal: Callable,
                     thickness=1.0, diagonal: str = "alternate", pole: str | None = None,
                     side_names: Sequence[str] = ("s1min", "s1max", "s2min", "s2max"),
                     units: str = "mm") -> ShellMesh:
    """P2 triangulation of the image of a parameter grid.

    Args:
        s1, s2: increasing vertex coordinates of the grid along each parameter.
        position: (M, 2) parameters -> (M, 3) points. normal: (M, 2) -> (M, 3) (normalised here).
        thickness: a number, or a callable (points (N,3), params (N,2)) -> (N,).
        diagonal: "alternate" (checkerboard of diagonals), "right" or "left".
        pole: "s2max"/"s2min" where the map collapses a whole grid side to one point: the
            midpoint of an edge ending there is taken along the other endpoint's s1 line.
        side_names: node/edge set names of the sides s1 = min, s1 = max, s2 = min, s2 = max
            (None to skip one).
    """
    s1 = np.asarray(s1, float)
    s2 = np.asarray(s2, float)
    # sides of the parameter rectangle: node sets from the node parameters, edges from cells
    tol = 1e-9 * max(np.ptp(s1), np.ptp(s2), 1e-300)
    sides = [(0, s1[0]), (0, s1[-1]), (1, s2[0]), (1, s2[-1])]
    sets = {name: (lambda P, a=axis, v=val: np.abs(P[:, a] - v) <= tol)
            for name, (axis, val) in zip(side_names, sides) if name is not None}
    return surface_from_params(lattice_tri6(s1, s2, diagonal, pole), position, normal, thickness, sets, units)


def surface_from_params(params6: Float[np.ndarray, "M 2"], position: Callable, normal: Callable, thickness=1.0,
                        sets: dict[str, Callable] | None = None, units: str = "mm") -> ShellMesh:
    """P2 triangulation from the parameters of the six nodes of every cell (a lattice made of
    several charts, e.g. a polar lattice with an O-grid patch over its pole).

    Args:
        params6: (6E, 2) node parameters, cells in consecutive sixes (three vertices, then the
            midpoints of edges 01, 12, 20); nodes at one position are merged (the first one's
            parameters are kept), cells collapsed by the merge are dropped.
        position: (M, 2) parameters -> (M, 3) points. normal: (M, 2) -> (M, 3) (normalised here);
            cells are oriented by it.
        thickness: a number, or a callable (points (N,3), params (N,2)) -> (N,).
        sets: name -> (params (N, 2) -> bool (N,)): node sets, and the cell edges whose three
            nodes all belong to the set as edge sets; an empty set is left out.
    """
    S = np.asarray(params6, float)
    points, cells, nrm, params = _merged_cells(np.asarray(position(S), float), S, lambda _, s: normal(s))
    H = thickness(points, params) if callable(thickness) else thickness
    mesh = ShellMesh.oriented(points, cells, nrm, H, units=units)
    cells = mesh.cells
    node_sets, edge_sets = {}, {}
    for name, pred in (sets or {}).items():
        on = np.asarray(pred(params), bool)
        if not np.any(on):
            continue
        node_sets[name], edge_sets[name] = np.nonzero(on)[0], _edges_within(cells, on)
    return ShellMesh(mesh.points, cells, mesh.normals, mesh.thickness, params, node_sets, edge_sets, units)


def _thickness_arg(thickness):
    if callable(thickness):
        return thickness
    return float(thickness)


# ----------------------------------------------------------------------------------------------
# generators
# ----------------------------------------------------------------------------------------------
def plate(lx: float = 1.0, ly: float = 1.0, nx: int = 4, ny: int = 4, thickness=0.1, origin=(0.0, 0.0),
          diagonal: str = "alternate", distort: float = 0.0, distort_mid: float = 0.0, seed: int = 0,
          units: str = "mm") -> ShellMesh:
    """Flat rectangle [x0, x0+lx] × [y0, y0+ly] in the plane z = 0, normal +z.

    ``distort``: random displacement of the interior vertices, as a fraction of the grid spacing
    (midpoints follow: straight edges); ``distort_mid``: additional random in-plane displacement
    of the interior midside nodes (curved edges), same unit. Sets: xmin, xmax, ymin, ymax.
    """
    x0, y0 = origin
    m = surface_from_map(grid_coords((x0, x0 + lx), nx), grid_coords((y0, y0 + ly), ny),
                         lambda s: np.column_stack([s, np.zeros(len(s))]),
                         lambda s: np.tile([0.0, 0.0, 1.0], (len(s), 1)), _thickness_arg(thickness), diagonal,
                         side_names=("xmin", "xmax", "ymin", "ymax"), units=units)
    if distort == 0.0 and distort_mid == 0.0:
        return m
    rng = np.random.default_rng(seed)
    P = m.points.copy()
    h = min(lx / nx, ly / ny)
    bnd = np.zeros(m.n_points, bool)
    for k in ("xmin", "xmax", "ymin", "ymax"):
        bnd[m.node_sets[k]] = True
    verts = np.unique(m.cells[:, :3])
    iv = verts[~bnd[verts]]
    P[iv, :2] += distort * h * rng.uniform(-1, 1, (iv.size, 2))
    for (i, mid, j) in TRI6_EDGES:
        P[m.cells[:, mid]] = 0.5 * (P[m.cells[:, i]] + P[m.cells[:, j]])
    if distort_mid:
        mids = np.unique(m.cells[:, 3:])
        im = mids[~bnd[mids]]
        P[im, :2] += distort_mid * h * rng.uniform(-1, 1, (im.size, 2))
    return ShellMesh.oriented(P, m.cells, m.normals, m.thickness, params=P[:, :2].copy(),
                              node_sets=m.node_sets, edge_sets=m.edge_sets, units=units)


def strip(length: float = 1.0, width: float = 0.2, n_length: int = 16, n_width: int = 2, thickness=0.1,
          **kw) -> ShellMesh:
    """A strip along x: [0, length] × [0, width], z = 0 (a :func:`plate`)."""
    return plate(length, width, n_length, n_width, thickness, **kw)


def _ellipse(a, b):
    pos = lambda th: (a * np.cos(th), b * np.sin(th))
    nrm = lambda th: (b * np.cos(th), a * np.sin(th))
    return pos, nrm


def cylinder(radius: float | Sequence[float] = 1.0, length: float = 2.0, n_theta: int = 16, n_z: int = 8,
             thickness=0.1, theta=(0.0, 2 * np.pi), z0: float = 0.0, diagonal: str = "alternate",
             units: str = "mm") -> ShellMesh:
    """Cylinder about the z axis, z ∈ [z0, z0 + length], circular (radius R) or elliptical
    (radius = (a, b): x = a cos θ, y = b sin θ) cross-section, normal outward.

    θ over [0, 2π] closes the seam; a partial range gives sets theta0/theta1 (at its ends).
    Sets: z0, z1 (the ends), theta0, theta1 (partial ranges only).
    """
    a, b = (radius, radius) if np.ndim(radius) == 0 else radius
    a, b = float(a), float(b)
    pos, nrm = _ellipse(a, b)
    full = np.isclose(theta[1] - theta[0], 2 * np.pi)
    names = (None, None, "z0", "z1") if full else ("theta0", "theta1", "z0", "z1")

    def position(s):
        x, y = pos(s[:, 0])
        return np.column_stack([x, y, s[:, 1]])

    def normal(s):
        x, y = nrm(s[:, 0])
        return np.column_stack([x, y, np.zeros(len(s))])

    return surface_from_map(grid_coords(theta, n_theta), grid_coords((z0, z0 + length), n_z), position, normal,
                            _thickness_arg(thickness), diagonal, side_names=names, units=units)


def capped_tube(radius: float | Sequence[float] = 1.0, length: float = 2.0, cap_length: float | None = None,
                n_theta: int = 16, n_z: int = 8, n_cap: int = 4, thickness=0.1, theta=(0.0, 2 * np.pi),
                diagonal: str = "alternate", units: str = "mm") -> ShellMesh:
    """A tube z ∈ [0, length] closed at z = length by a half-ellipsoid cap (semi-axes a, b and
    ``cap_length`` c, default (a + b)/2: a hemisphere for a circular tube). Normal outward.

    Parameters of the nodes: (θ, s) with s = z on the tube and s = length + c ψ on the cap
    (ψ ∈ [0, π/2] the cap's latitude). Sets: base (z = 0), pole (the tip), theta0/theta1
    (partial θ ranges: symmetry cuts), junction (tube–cap circle).
    """
    a, b = (radius, radius) if np.ndim(radius) == 0 else radius
    a, b = float(a), float(b)
    c = 0.5 * (a + b) if cap_length is None else float(cap_length)
    full = np.isclose(theta[1] - theta[0], 2 * np.pi)
    L = float(length)

    def position(s):
        th, u = s[:, 0], s[:, 1]
        psi = np.clip((u - L) / c, 0.0, np.pi / 2)
        tube = u <= L
        r = np.where(tube, 1.0, np.cos(psi))
        z = np.where(tube, u, L + c * np.sin(psi))
        return np.column_stack([a * r * np.cos(th), b * r * np.sin(th), z])

    def normal(s):
        th, u = s[:, 0], s[:, 1]
        psi = np.clip((u - L) / c, 0.0, np.pi / 2)
        cp, sp = np.cos(psi), np.sin(psi)
        return np.column_stack([cp * np.cos(th) / a, cp * np.sin(th) / b, sp / c])

    zs = np.concatenate([grid_coords((0.0, L), n_z), L + c * grid_coords((0.0, np.pi / 2), n_cap)[1:]])
    names = (None, None, "base", "pole") if full else ("theta0", "theta1", "base", "pole")
    m = surface_from_map(grid_coords(theta, n_theta), zs, position, normal, _thickness_arg(thickness), diagonal,
                         pole="s2max", side_names=names, units=units)
    ns = dict(m.node_sets)
    ns["junction"] = np.nonzero(np.abs(m.params[:, 1] - L) <= 1e-9 * L)[0]
    return ShellMesh(m.points, m.cells, m.normals, m.thickness, m.params, ns, m.edge_sets, units)


def hemisphere(radius: float = 10.0, n_theta: int = 8, n_phi: int = 8, thickness=0.04, hole_deg: float = 18.0,
               theta=(0.0, np.pi / 2), diagonal: str = "alternate", units: str = "mm") -> ShellMesh:
    """Hemisphere z ≥ 0 about the z axis with a polar hole of half-angle ``hole_deg`` (0: closed).

    Parameters (θ, φ): φ the polar angle from +z, φ ∈ [hole, π/2]; normal outward.
    Sets: theta0, theta1 (partial θ: cuts y = 0 and, for θ1 = π/2, x = 0), hole, equator.
    """
    R = float(radius)
    full = np.isclose(theta[1] - theta[0], 2 * np.pi)

    def unit(s):
        th, ph = s[:, 0], s[:, 1]
        return np.column_stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), np.cos(ph)])

    # parameters ordered (θ, φ) with φ decreasing from the equator so that cells face outward
    phis = grid_coords((np.pi / 2, np.deg2rad(hole_deg)), n_phi)
    names = (None, None, "equator", "hole") if full else ("theta0", "theta1", "equator", "hole")
    # surface_from_map wants increasing s2: use s2 = −φ
    m = surface_from_map(grid_coords(theta, n_theta), -phis, lambda s: R * unit(np.column_stack([s[:, 0], -s[:, 1]])),
                         lambda s: unit(np.column_stack([s[:, 0], -s[:, 1]])), _thickness_arg(thickness), diagonal,
                         pole="s2max" if hole_deg == 0 else None, side_names=names, units=units)
    params = np.column_stack([m.params[:, 0], -m.params[:, 1]])
    return ShellMesh(m.points, m.cells, m.normals, m.thickness, params, m.node_sets, m.edge_sets, units)


#: the symmetry planes (coordinate axes) that bound each region of :func:`cube_sphere`
SPHERE_REGIONS = {"sphere": (), "hemisphere": (2,), "octant": (0, 1, 2)}


def cube_sphere(radius: float = 1.0, n: int = 8, thickness=0.1, region: str = "sphere",
                diagonal: str = "alternate", units: str = "mm") -> ShellMesh:
    """A pole-free sphere lattice about the origin: the six faces of a cube, each an ``n`` × ``n``
    equal-angle grid (the angles a, b ∈ [−π/4, π/4] of the direction (tan a, tan b, 1) in the
    face's frame) projected onto the sphere. Every node (edge midpoints included: images of
    the parameter midpoints) lies on the sphere and its normal is the exact radial direction.
    Cells are about equal everywhere (area ratio < √2, angles 30–120°, valence-3 vertices at
    the cube's corners): no slivers, unlike the converging meridians of :func:`hemisphere`.

    Args:
        radius: R (length). n: elements along a cube face's edge (a 90° arc), even unless
            ``region`` is "sphere". thickness: a number or a callable (points (N, 3), params
            (N, 2)) -> (N,).
        region: "sphere"; "hemisphere" (z ≥ 0, cut by the plane z = 0); "octant" (x, y, z ≥ 0,
            cut by the three coordinate planes, for symmetry-plane models).
    Node/edge sets of the cut planes: "x0", "y0", "z0" (the planes x, y, z = 0), and the names
    :func:`hemisphere` uses for the same cuts: "theta0" (y = 0), "theta1" (x = 0), "equator"
    (z = 0). params: (θ, φ) azimuth and polar angle from +z, (N, 2).
    """
    if region not in SPHERE_REGIONS:
        raise ValueError(f"region must be one of {sorted(SPHERE_REGIONS)}, got {region!r}")
    cut = SPHERE_REGIONS[region]
    n = int(n)
    if n < 1 or (cut and n % 2):
        raise ValueError(f"n must be a positive (and, for a cut sphere, even) number, got {n}")
    R = float(radius)
    g = grid_coords((-np.pi / 4, np.pi / 4), n)
    S = lattice_tri6(g, g, diagonal)
    X = []
    for k in range(3):
        for sign in (1.0, -1.0):
            i, j = (k + 1) % 3, (k + 2) % 3
            d = np.empty((S.shape[0], 3))
            d[:, k], d[:, i], d[:, j] = sign, np.tan(S[:, 0]), np.tan(S[:, 1])
            cell = (R * d / np.linalg.norm(d, axis=1, keepdims=True)).reshape(-1, 6, 3)
            # a cut region keeps the cells on the positive side of its planes (a subset of the sphere's)
            keep = np.all(cell[..., list(cut)] >= -1e-12 * R, axis=(1, 2))
            X.append(cell[keep].reshape(-1, 3))
    X = np.concatenate(X)
    polar = np.column_stack([np.arctan2(X[:, 1], X[:, 0]), np.arccos(np.clip(X[:, 2] / R, -1.0, 1.0))])
    points, cells, nrm, params = _merged_cells(X, polar, lambda P, _: P)
    H = thickness(points, params) if callable(thickness) else thickness
    mesh = ShellMesh.oriented(points, cells, nrm, H, units=units)
    node_sets, edge_sets = {}, {}
    aliases = {0: ("x0", "theta1"), 1: ("y0", "theta0"), 2: ("z0", "equator")}
    for c in cut:
        on = np.abs(points[:, c]) <= 1e-12 * R  # tan(0) = 0: the cut nodes are exactly on the plane
        for name in aliases[c]:
            node_sets[name], edge_sets[name] = np.nonzero(on)[0], _edges_within(mesh.cells, on)
    return ShellMesh(mesh.points, mesh.cells, mesh.normals, mesh.thickness, params, node_sets, edge_sets, units)
