"""Shell surfaces: P2 triangles in 3D with nodal normals and thickness, and their generators.

A :class:`ShellMesh` is the *midsurface* of a thick shell: 6-node triangles (VTK order: vertices,
then the midpoints of edges 01, 12, 20) with 3D points, a unit normal and a thickness at every
node. The reference body is ``X(ξ, ζ) = Σ_a N_a(ξ) [X_a + ζ H_a/2 n_a]``, ζ ∈ [−1, 1] (−1 apical
/ lumen side, +1 basal); the normal points from ζ = −1 to ζ = +1. Every cell is oriented so that
``(∂X/∂ξ1 × ∂X/∂ξ2) · n > 0``.

Generators map a structured grid in a parameter rectangle ``(s1, s2)`` through an analytic surface
map; edge midpoints are the images of the parameter midpoints (curved edges), normals are the
analytic normals, and coincident nodes (periodic seams, poles) are merged. The parameter
coordinates of every node are kept in ``params`` (used to map solids or transport fields onto the
shell). Node sets name the parameter-rectangle sides (and generator-specific names); edge sets are
the corresponding boundary edges as line3 node triples ``(v0, mid, v1)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import numpy as np
from jaxtyping import Float, Int

from jaxmorph.errors import MeshError, RegionError

__all__ = ["ShellMesh", "surface_from_map", "plate", "strip", "cylinder", "capped_tube", "hemisphere",
           "scordelis_lo_roof", "pinched_cylinder_octant", "pinched_hemisphere_quarter",
           "angle_weighted_normals", "TRI6_EDGES"]

#: local (vertex, midpoint, vertex) triples of the three edges of a tri6
TRI6_EDGES = np.array([[0, 3, 1], [1, 4, 2], [2, 5, 0]])


def _tri6_dN(xi: np.ndarray) -> np.ndarray:
    """∂N_a/∂ξ of the tri6 at reference points (Q, 2) -> (Q, 6, 2)."""
    x, y = xi[:, 0], xi[:, 1]
    L0 = 1 - x - y
    z = np.zeros_like(x)
    dx = np.stack([-(4 * L0 - 1), 4 * x - 1, z, 4 * (L0 - x), 4 * y, -4 * y], axis=1)
    dy = np.stack([-(4 * L0 - 1), z, 4 * y - 1, -4 * x, 4 * x, 4 * (L0 - y)], axis=1)
    return np.stack([dx, dy], axis=-1)


def _orientation(points, cells, normals) -> np.ndarray:
    """(∂X/∂ξ1 × ∂X/∂ξ2) · n̄ at the centroid of each cell (n̄ the mean nodal normal)."""
    dN = _tri6_dN(np.array([[1 / 3, 1 / 3]]))[0]  # (6, 2)
    Xe = points[cells]  # (E, 6, 3)
    t = np.einsum("ead,am->emd", Xe, dN)
    c = np.cross(t[:, 0], t[:, 1])
    return np.einsum("ed,ed->e", c, normals[cells].mean(axis=1))


def _flip(cells: np.ndarray) -> np.ndarray:
    """Reverse the orientation of tri6 cells (swap vertices 1, 2 and midpoints 01 ↔ 20)."""
    return cells[:, [0, 2, 1, 5, 4, 3]]


def angle_weighted_normals(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Unit nodal normals from the vertices' angle-weighted facet normals (for meshes without an
    analytic normal). Midside nodes get the normalised mean of their edge's vertex normals."""
    points = np.asarray(points, float)
    v = cells[:, :3]
    n = np.zeros_like(points)
    P = points[v]
    fn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    for i in range(3):
        a, b = P[:, (i + 1) % 3] - P[:, i], P[:, (i + 2) % 3] - P[:, i]
        ang = np.arccos(np.clip(np.einsum("ed,ed->e", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)),
                                -1, 1))
        np.add.at(n, v[:, i], ang[:, None] * fn)
    for (i, m, j) in TRI6_EDGES:
        n[cells[:, m]] = n[cells[:, i]] + n[cells[:, j]]
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(nn < 1e-300):
        raise MeshError("a node has no well-defined normal (unreferenced node or folded surface)")
    return n / nn


class ShellMesh(eqx.Module):
    """The midsurface of a thick shell.

    Attributes:
        points: nodal midsurface positions X_a, (N, 3).
        cells: P2 triangles, (E, 6), VTK order, oriented along the normals.
        normals: unit nodal normals n_a (apical → basal), (N, 3).
        thickness: nodal thickness H_a > 0, (N,).
        params: parameter coordinates of the nodes in the generator's map, (N, 2) (NaN if unknown).
        node_sets: name -> sorted node indices.
        edge_sets: name -> boundary edges (F, 3) as (vertex, midpoint, vertex).
        units: length unit (metadata).
    """

    points: Float[np.ndarray, "N 3"]
    cells: Int[np.ndarray, "E 6"]
    normals: Float[np.ndarray, "N 3"]
    thickness: Float[np.ndarray, " N"]
    params: Float[np.ndarray, "N 2"] | None = None
    node_sets: dict = eqx.field(default_factory=dict)
    edge_sets: dict = eqx.field(default_factory=dict)
    units: str = eqx.field(static=True, default="mm")

    def __check_init__(self):
        P, C, n, H = self.points, self.cells, self.normals, self.thickness
        if P.ndim != 2 or P.shape[1] != 3:
            raise MeshError(f"shell points must have shape (N, 3), got {P.shape}")
        if C.ndim != 2 or C.shape[1] != 6:
            raise MeshError(f"shell cells must be P2 triangles (E, 6), got {C.shape}")
        if C.size and (C.min() < 0 or C.max() >= P.shape[0]):
            raise MeshError("shell cell node index out of range")
        if n.shape != P.shape:
            raise MeshError(f"normals must have shape {P.shape}, got {n.shape}")
        if H.shape != (P.shape[0],):
            raise MeshError(f"thickness must have shape ({P.shape[0]},), got {H.shape}")
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(n)) and np.all(np.isfinite(H))):
            raise MeshError("shell mesh has NaN/inf points, normals or thickness")
        if not np.all(H > 0):
            raise MeshError(f"shell thickness must be > 0, got min {H.min():g}")
        if not np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-10):
            raise MeshError("shell normals must be unit vectors")
        if C.size:
            o = _orientation(P, C, n)
            if not np.all(o > 0):
                e = int(np.argmin(o))
                raise MeshError(f"shell cell {e} is not oriented along the normals (or degenerate): "
                                f"(X,ξ1 × X,ξ2)·n = {o[e]:.3e}; use ShellMesh.oriented(...)")

    @classmethod
    def oriented(cls, points, cells, normals=None, thickness=1.0, **kw) -> "ShellMesh":
        """Build a mesh, flipping cells whose orientation disagrees with the normals; without
        ``normals`` the angle-weighted normals of the (consistently ordered) cells are used."""
        points = np.asarray(points, np.float64)
        cells = np.asarray(cells, np.int64)
        normals = angle_weighted_normals(points, cells) if normals is None else np.asarray(normals, np.float64)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        o = _orientation(points, cells, normals)
        cells = np.where((o < 0)[:, None], _flip(cells), cells)
        H = np.broadcast_to(np.asarray(thickness, np.float64), (points.shape[0],)).copy()
        return cls(points, cells, normals, H, **kw)

    # -- sizes and sets ------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    def nodes(self, name: str) -> np.ndarray:
        if name == "all":
            return np.arange(self.n_points)
        if name in self.node_sets:
            return np.asarray(self.node_sets[name])
        if name in self.edge_sets:
            return np.unique(self.edge_sets[name])
        raise RegionError(f"unknown node set {name!r}; this shell mesh has {sorted(self.node_sets)}")

    def edges(self, name: str) -> np.ndarray:
        if name not in self.edge_sets:
            raise RegionError(f"unknown edge set {name!r}; this shell mesh has {sorted(self.edge_sets)}")
        return np.asarray(self.edge_sets[name])

    def nearest_node(self, point) -> int:
        return int(np.argmin(np.sum((self.points - np.asarray(point, float)) ** 2, axis=1)))

    def with_thickness(self, thickness) -> "ShellMesh":
        H = np.broadcast_to(np.asarray(thickness, np.float64), (self.n_points,)).copy()
        return ShellMesh(self.points, self.cells, self.normals, H, self.params, self.node_sets,
                         self.edge_sets, self.units)

    def surface_points(self, zeta: float) -> np.ndarray:
        """Reference nodal positions on the surface ζ (−1 apical, +1 basal), (N, 3)."""
        return self.points + zeta * 0.5 * self.thickness[:, None] * self.normals

    def boundary_edges(self) -> np.ndarray:
        """All edges used by one cell only, (F, 3) (vertex, midpoint, vertex)."""
        e = self.cells[:, TRI6_EDGES].reshape(-1, 3)
        key = np.sort(e[:, [0, 2]], axis=1)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return e[cnt[inv.ravel()] == 1]


# ----------------------------------------------------------------------------------------------
# structured surfaces from an analytic map
# ----------------------------------------------------------------------------------------------
def _merge(points: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Representative index of each point (coincident points within ``tol`` merged), and the
    unique representatives in order of first appearance."""
    from scipy.spatial import cKDTree

    n = points.shape[0]
    parent = np.arange(n)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in pairs:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    root = np.array([find(i) for i in range(n)])
    uniq, first, inv = np.unique(root, return_index=True, return_inverse=True)
    return inv.ravel(), first


def _coords(bounds, n, grading=None):
    a, b = float(bounds[0]), float(bounds[1])
    s = np.linspace(0.0, 1.0, int(n) + 1)
    if grading is not None:
        s = np.asarray(grading(s), float)
    return a + (b - a) * s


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
    S = np.concatenate([V, np.stack(mids, 1)], axis=1).reshape(-1, 2)  # (6E, 2)
    X = np.asarray(position(S), float)
    scale = float(np.max(np.ptp(X, axis=0)))
    inv, first = _merge(X, 1e-9 * scale)
    points, params = X[first], S[first]
    nrm = np.asarray(normal(params), float)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    cells = inv.reshape(-1, 6)
    keep = (cells[:, 0] != cells[:, 1]) & (cells[:, 1] != cells[:, 2]) & (cells[:, 2] != cells[:, 0])
    cells = cells[keep]
    # drop nodes that only degenerate cells used
    used = np.unique(cells)
    remap = -np.ones(points.shape[0], np.int64)
    remap[used] = np.arange(used.size)
    cells, points, params, nrm = remap[cells], points[used], params[used], nrm[used]

    H = thickness(points, params) if callable(thickness) else thickness
    mesh = ShellMesh.oriented(points, cells, nrm, H, units=units)
    cells = mesh.cells

    # sides of the parameter rectangle: node sets from the node parameters, edges from cells
    node_sets, edge_sets = {}, {}
    tol = 1e-9 * max(np.ptp(s1), np.ptp(s2), 1e-300)
    sides = [(0, s1[0]), (0, s1[-1]), (1, s2[0]), (1, s2[-1])]
    E6 = cells[:, TRI6_EDGES].reshape(-1, 3)
    for name, (axis, val) in zip(side_names, sides):
        if name is None:
            continue
        on = np.abs(params[:, axis] - val) <= tol
        if not np.any(on):
            continue
        node_sets[name] = np.nonzero(on)[0]
        sel = on[E6].all(axis=1)
        edge_sets[name] = E6[sel]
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
    m = surface_from_map(_coords((x0, x0 + lx), nx), _coords((y0, y0 + ly), ny),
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

    return surface_from_map(_coords(theta, n_theta), _coords((z0, z0 + length), n_z), position, normal,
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

    zs = np.concatenate([_coords((0.0, L), n_z), L + c * _coords((0.0, np.pi / 2), n_cap)[1:]])
    names = (None, None, "base", "pole") if full else ("theta0", "theta1", "base", "pole")
    m = surface_from_map(_coords(theta, n_theta), zs, position, normal, _thickness_arg(thickness), diagonal,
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
    phis = _coords((np.pi / 2, np.deg2rad(hole_deg)), n_phi)
    names = (None, None, "equator", "hole") if full else ("theta0", "theta1", "equator", "hole")
    # surface_from_map wants increasing s2: use s2 = −φ
    m = surface_from_map(_coords(theta, n_theta), -phis, lambda s: R * unit(np.column_stack([s[:, 0], -s[:, 1]])),
                         lambda s: unit(np.column_stack([s[:, 0], -s[:, 1]])), _thickness_arg(thickness), diagonal,
                         pole="s2max" if hole_deg == 0 else None, side_names=names, units=units)
    params = np.column_stack([m.params[:, 0], -m.params[:, 1]])
    return ShellMesh(m.points, m.cells, m.normals, m.thickness, params, m.node_sets, m.edge_sets, units)


# ----------------------------------------------------------------------------------------------
# the shell obstacle course (MacNeal & Harder 1985; Belytschko et al. 1985)
# ----------------------------------------------------------------------------------------------
def scordelis_lo_roof(n: int = 16, radius: float = 25.0, length: float = 50.0, thickness: float = 0.25,
                      angle_deg: float = 40.0, diagonal: str = "alternate") -> ShellMesh:
    """A quarter of the Scordelis–Lo roof: axis along x, x ∈ [0, L/2], angle θ ∈ [0, 40°] from the
    vertical (points (x, R sin θ, R cos θ)), n × n grid. Sets: diaphragm (x = 0), midspan
    (x = L/2), crown (θ = 0, the plane y = 0), free_edge (θ = 40°)."""
    R = float(radius)
    th = np.deg2rad(angle_deg)
    m = surface_from_map(_coords((0.0, length / 2), n), _coords((0.0, th), n),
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
# the solid twin: P2 tetrahedra through the thickness, on the shell's own X(ξ, ζ)
# ----------------------------------------------------------------------------------------------
def extrude_tets(mesh: ShellMesh, n_layers: int = 4):
    """Mesh the thick body of ``mesh`` with tet10 cells, ``n_layers`` through the thickness.

    Each shell triangle × layer is a prism split into 3 tetrahedra (quad-face diagonals from the
    lowest global vertex: conforming). Every tet10 node lies on a fibre of a shell node a at
    some ζ, placed at ``X_a + ζ H_a/2 n_a`` — the shell's reference map X(ξ, ζ) at that point.

    Returns ``(solid, zeta, shell_node)``: a tet10 :class:`jaxmorph.mesh.Mesh` (no facet sets),
    ζ of every solid node (M,), and the shell node whose fibre it lies on (M,).
    """
    from jaxmorph.mesh import Mesh

    nl = int(n_layers)
    if nl < 1:
        raise ValueError(f"n_layers must be >= 1, got {n_layers}")
    nh = 2 * nl + 1  # half-layer levels
    zl = np.linspace(-1.0, 1.0, nh)
    C = mesh.cells
    # shell midside node of each vertex pair
    mid = {}
    for (i, m, j) in TRI6_EDGES:
        for a, b, c in zip(C[:, i], C[:, j], C[:, m]):
            mid[(min(a, b), max(a, b))] = c
    key = lambda a, h: a * nh + h  # solid node key (shell node, half level)
    tets = []
    for tri in C[:, :3]:
        v0, v1, v2 = np.sort(tri)
        for j in range(nl):
            lo, hi = 2 * j, 2 * j + 2
            for t in ((v0, lo), (v1, lo), (v2, lo), (v2, hi)), ((v0, lo), (v1, lo), (v1, hi), (v2, hi)), \
                     ((v0, lo), (v0, hi), (v1, hi), (v2, hi)):
                tets.append(t)
    tets = np.array(tets)  # (E, 4, 2): (shell vertex, level)
    X = lambda a, h: mesh.points[a] + zl[h][..., None] * 0.5 * mesh.thickness[a][..., None] * mesh.normals[a]
    P = X(tets[..., 0], tets[..., 1])  # (E, 4, 3)
    vol = np.einsum("ei,ei->e", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), P[:, 3] - P[:, 0])
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    edges = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
    nodes = np.empty((tets.shape[0], 10, 2), np.int64)
    nodes[:, :4] = tets
    for k, (i, j) in enumerate(edges):
        a, b = tets[:, i, 0], tets[:, j, 0]
        h = (tets[:, i, 1] + tets[:, j, 1]) // 2
        m = np.array([aa if aa == bb else mid[(min(aa, bb), max(aa, bb))] for aa, bb in zip(a, b)])
        nodes[:, 4 + k, 0], nodes[:, 4 + k, 1] = m, h
    keys = key(nodes[..., 0], nodes[..., 1])
    uniq, inv = np.unique(keys.ravel(), return_inverse=True)
    a, h = uniq // nh, uniq % nh
    solid = Mesh(X(a, h), inv.reshape(-1, 10), "tet10")
    return solid, zl[h], a
