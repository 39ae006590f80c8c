"""The lung ROI's meshes from its geometry (:mod:`jaxmorph.scenarios.lung.geometry`): the shell
lattice (:func:`cap_lattice`: the (θ, s) grid plus the O-grid patch of
:mod:`jaxmorph.scenarios.lung.cap`), the epithelial shell (:func:`epithelium_mesh`), the
mesenchyme extruded from it (:func:`roi_mesh`, tet10) and the node match between them
(:func:`match_nodes`). ``LungResolution(cap="polar")`` builds the former polar lattice."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.mesh import Mesh, boundary_facets, check_mesh, merge_points, to_quadratic
from jaxmorph.mesh.structured import StructuredGrid
from jaxmorph.mesh.topology import p1_signed_volumes
from jaxmorph.scenarios.lung.cap import CapPatch, split_quads
from jaxmorph.scenarios.lung.geometry import RESOLUTIONS, LungGeometry, LungResolution
from jaxmorph.shell.generators import surface_from_map, surface_from_params
from jaxmorph.shell.mesh import ShellMesh

__all__ = ["CapLattice", "cap_lattice", "roi_mesh", "epithelium_mesh", "match_nodes"]


@dataclass(frozen=True)
class CapLattice:
    """The vertex triangulation shared by the shell and the mesenchyme (O-grid cap).

    Attributes:
        params: (V, 2) (θ, s) of every vertex (θ rad, s µm); the pole has θ = 0.
        uv: (V, 2) flattened coordinates (u, v) (rad) of the patch's vertices (NaN off it).
        tris: (T, 3) vertex indices of the triangles; ring triangles first.
        chart: (T,) 0 for the (θ, s) ring, 1 for the patch.
        patch: the :class:`CapPatch`.
    """

    params: np.ndarray
    uv: np.ndarray
    tris: np.ndarray
    chart: np.ndarray
    patch: CapPatch

    def vertex_ref(self) -> np.ndarray:
        """(V, 4) (θ, s, u, v) of every vertex, the ends' data of :meth:`CapPatch.midpoints`."""
        return np.concatenate([self.params, self.uv], 1)

    def tri6_params(self) -> np.ndarray:
        """(6T, 2) (θ, s) of the six P2 nodes of every triangle (VTK order), each edge midpoint
        from its triangle's chart."""
        R = self.vertex_ref()[self.tris]  # (T, 3, 4)
        mids = [self.patch.midpoints(self.chart, R[:, i], R[:, j]) for i, j in ((0, 1), (1, 2), (2, 0))]
        return np.concatenate([R[..., :2], np.stack(mids, 1)], axis=1).reshape(-1, 2)


def cap_lattice(geom: LungGeometry, res: LungResolution | str = "coarse") -> CapLattice:
    """The O-grid lattice: the (θ, s) lattice (checkerboard diagonals) up to ψ1, then the
    :class:`CapPatch` (each quad split along the diagonal that gives the larger smallest angle
    on the midsurface; the half x < 0 mirrors the half x > 0, so that the lattice is symmetric
    under x → −x)."""
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    patch = geom.cap_patch(res)
    if patch is None:
        raise ParameterError("cap_lattice: the resolution asks for the polar cap (cap='polar')")
    th, s, _, _ = geom.grid(res)
    n, j1, k, N = res.n_theta, patch.j1, patch.k, patch.n_long
    # ring: vertices (i, j), i over θ, j over s up to ψ1
    I, J = np.meshgrid(np.arange(n + 1), np.arange(j1 + 1), indexing="ij")
    ring_id = lambda i, j: j * (n + 1) + i  # noqa: E731
    nv_ring = (n + 1) * (j1 + 1)
    ci, cj = np.meshgrid(np.arange(n), np.arange(j1), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    flip = (ci + cj) % 2 == 1
    c00, c10, c11, c01 = (ring_id(ci + a, cj + b) for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)))
    ring_tris = np.concatenate([np.stack([c00, c10, np.where(flip, c01, c11)], 1),
                                np.stack([np.where(flip, c10, c00), c11, c01], 1)])
    # the patch: the inner curve's n + 1 vertices, then the inner block's own
    inner_id = nv_ring + np.arange(n + 1)
    G = -np.ones((N + 1, k + 1), np.int64)
    G[:, k] = inner_id[n - k - np.arange(N + 1)]
    G[N, :] = inner_id[np.arange(k + 1)]
    G[0, :] = inner_id[n - np.arange(k + 1)]
    own = G < 0
    G[own] = nv_ring + n + 1 + np.arange(int(own.sum()))
    guv = patch.grid_uv()
    iuv = patch.inner_uv(np.arange(n + 1))
    params = np.concatenate([np.stack([th[I.ravel(order="F")], s[J.ravel(order="F")]], -1),
                             patch.params(iuv), patch.params(guv[own])])
    uv = np.full(params.shape, np.nan)
    uv[ring_id(np.arange(n + 1), j1)] = patch.ring_uv(np.arange(n + 1))
    uv[inner_id] = iuv
    uv[G[own]] = guv[own]
    X = geom.surface(params, 0.0)
    # the transition layer: quads (ring_i, ring_i+1, inner_i+1, inner_i), a grid mirror-symmetric in i
    Gt = np.stack([ring_id(np.arange(n + 1), j1), inner_id], 1)[::-1]  # p = n − i: u increasing, like G
    ptris = np.concatenate([split_quads(Gt, X), split_quads(G, X)])
    tris = np.concatenate([ring_tris, ptris])
    chart = np.concatenate([np.zeros(len(ring_tris), np.int64), np.ones(len(ptris), np.int64)])
    return CapLattice(params, uv, tris, chart, patch)


#: prism (v0 < v1 < v2 at the bottom, primes on top) -> 3 tets, for the diagonals v0–v1', v0–v2',
#: v1–v2' that the lower-index rule puts on the side faces (positions: 0–2 bottom, 3–5 top)
_PRISM_TETS = np.array([[0, 1, 2, 5], [0, 1, 5, 4], [0, 3, 4, 5]])


def roi_mesh(geom: LungGeometry, res: LungResolution | str = "coarse", quadratic: bool = True) -> Mesh:
    """The mesenchyme of the half-domain ROI as a tet10 (or tet4) mesh, in µm.

    O-grid cap (default): the shell's vertex triangulation (:func:`cap_lattice`) extruded along
    the lines of :meth:`LungGeometry.mesenchyme_map` over the ρ layers; each prism is cut into 3
    tets by the diagonals that run from the lower-index bottom vertex of each side face (one
    rule for both cells of a face, so the tets are conforming). Midpoints are the images of the
    parameter midpoints in each cell's chart ((θ, s, ρ) on the ring; over the patch (u, v, ρ),
    with the ring's arcs along ψ1: :meth:`CapPatch.midpoints`), so both sides of the ψ1 surface
    agree. ``res.cap == "polar"``: the structured (θ, s, ρ) grid.

    Facet sets: ``epithelium`` (the basal surface, c = 0), ``pleura`` (the top, n·D∇c = k),
    ``sides`` (the ROI wall), ``bottom`` (z = 0), ``symmetry`` (y = 0); region ``mesenchyme``.
    ``mesh.params`` is not stored; :func:`match_nodes` pairs shell and transport nodes by position.
    """
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    if res.cap == "polar":
        return _roi_mesh_polar(geom, res, quadratic)
    lat = cap_lattice(geom, res)
    _, _, rho, _ = geom.grid(res)
    nl, V = len(rho) - 1, lat.params.shape[0]
    bot = np.sort(lat.tris, axis=1)  # (T, 3) v0 < v1 < v2
    T, layer = len(bot), np.arange(nl)
    # prism nodes (T, L, 6): bottom then top, global index layer * V + vertex
    pn = np.concatenate([bot[:, None, :] + (layer * V)[None, :, None],
                         bot[:, None, :] + ((layer + 1) * V)[None, :, None]], axis=2)
    cells = pn[:, :, _PRISM_TETS].reshape(-1, 4)
    # per-cell reference (chart, θ, s, u, v, ρ) of the 4 vertices, for the midpoints' charts
    vref = lat.vertex_ref()[bot]  # (T, 3, 4)
    pref = np.concatenate([np.broadcast_to(lat.chart[:, None, None, None], (T, nl, 6, 1)).astype(float),
                           np.broadcast_to(np.concatenate([vref, vref], 1)[:, None], (T, nl, 6, 4)),
                           np.concatenate([np.broadcast_to(rho[:-1][None, :, None], (T, nl, 3)),
                                           np.broadcast_to(rho[1:][None, :, None], (T, nl, 3))], 2)[..., None]], -1)
    cell_ref = pref[:, :, _PRISM_TETS].reshape(-1, 4, 6)
    vparams = np.tile(lat.params, (nl + 1, 1))
    vrho = np.repeat(rho, V)
    X = geom.mesenchyme_map(np.column_stack([vparams, vrho]))
    neg = p1_signed_volumes(X, cells) < 0
    cells[neg] = cells[neg][:, [0, 2, 1, 3]]
    cell_ref[neg] = cell_ref[neg][:, [0, 2, 1, 3]]
    # boundary facets (outward), sorted into the sets by their vertices' layer and parameters
    fac, _, _ = boundary_facets(cells, "tet4")
    lay, vv = fac // V, fac % V
    P = lat.params[vv]  # (F, 3, 2)
    tol = 1e-9 * geom.s_max
    _, s, _, i_corner = geom.grid(res)
    ep = np.all(lay == 0, 1)
    out = np.all(lay == nl, 1)
    top = out & np.all(P[..., 1] >= s[i_corner] - tol, 1)
    bottom = ~ep & ~out & np.all(np.abs(P[..., 1]) <= tol, 1)
    on_y0 = (np.abs(P[..., 0]) <= 1e-12) | (np.abs(P[..., 0] - np.pi) <= 1e-12)
    sym = ~ep & ~out & ~bottom & np.all(on_y0, 1)
    if not np.all(ep | out | bottom | sym):
        bad = int(np.nonzero(~(ep | out | bottom | sym))[0][0])
        raise MeshError(f"roi_mesh: boundary facet {fac[bad].tolist()} belongs to no boundary part")
    facets = {"epithelium": fac[ep], "bottom": fac[bottom], "symmetry": fac[sym], "pleura": fac[top],
              "sides": fac[out & ~top]}
    mesh = Mesh(X, cells, "tet4", {"mesenchyme": np.arange(cells.shape[0])}, facets, units=geom.units)
    if quadratic:
        def midpoint(ra, rb):  # -> (θ, s, ρ) of the edge midpoints
            return np.column_stack([lat.patch.midpoints(ra[:, 0], ra[:, 1:5], rb[:, 1:5]), 0.5 * (ra[:, 5] + rb[:, 5])])

        mesh = to_quadratic(mesh, geom.mesenchyme_map, cell_reference=cell_ref, midpoint_rule=midpoint)
    check_mesh(mesh)
    return mesh


def _pole_rule(s_max: float):
    """Midpoint of an edge ending at the pole (polar cap): along the other vertex's meridian (θ of
    that vertex), so that one geometric edge gets one midpoint whichever cell it comes from."""

    def rule(ra, rb):
        ra, rb = ra.copy(), rb.copy()
        pa = np.isclose(ra[:, 1], s_max, rtol=0, atol=1e-12 * max(s_max, 1.0))
        pb = np.isclose(rb[:, 1], s_max, rtol=0, atol=1e-12 * max(s_max, 1.0))
        ra[pa, 0] = rb[pa, 0]
        rb[pb, 0] = ra[pb, 0]
        return 0.5 * (ra + rb)

    return rule


def _roi_mesh_polar(geom: LungGeometry, res: LungResolution, quadratic: bool = True) -> Mesh:
    """:func:`roi_mesh` on the structured (θ, s, ρ) grid up to the pole (the polar cap)."""
    th, s, rho, i_corner = geom.grid(res)
    grid = StructuredGrid([th, s, rho])
    nt, nr = len(th) - 1, len(rho) - 1
    preds = {"epithelium": [(2, 0)], "outer": [(2, nr)], "bottom": [(1, 0)], "symmetry": [(0, 0), (0, nt)]}
    lin = grid.build("tet4", preds)
    ref = np.asarray(lin.points)  # reference (θ, s, ρ) of every vertex
    X = geom.mesenchyme_map(ref)
    scale = float(np.max(np.ptp(X, axis=0)))
    inv, first = merge_points(X, 1e-9 * scale)  # the pole line collapses over θ
    cells = inv[np.asarray(lin.cells)]
    ok = np.array([len(set(c)) == 4 for c in cells.tolist()])
    cells = cells[ok]
    facets = {}
    for name, f in lin.facets.items():
        f = inv[np.asarray(f)]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
        facets[name] = f
    ref_u = ref[first]
    # split the outer boundary into the side wall and the pleural top at the corner s-line
    s_corner = s[i_corner]
    outer = facets.pop("outer")
    top = np.all(ref_u[outer][:, :, 1] >= s_corner - 1e-9 * geom.s_max, axis=1)
    facets["pleura"], facets["sides"] = outer[top], outer[~top]
    mesh = Mesh(X[first], cells, "tet4", {"mesenchyme": np.arange(cells.shape[0])}, facets, units=geom.units)
    if quadratic:
        mesh = to_quadratic(mesh, geom.mesenchyme_map, ref_u, midpoint_rule=_pole_rule(geom.s_max))
    check_mesh(mesh)
    return mesh


def epithelium_mesh(geom: LungGeometry, res: LungResolution | str = "coarse") -> ShellMesh:
    """The epithelial midsurface (P2 triangles on the lattice of :func:`roi_mesh`: the (θ, s)
    lattice and, by default, the O-grid patch over the pole, :func:`cap_lattice`), thickness Φ,
    normals apical → basal (lumen → mesenchyme). ``params`` (N, 2) are (θ, s) for every node
    (the pole has θ = 0).

    Node sets: ``symmetry0`` (θ = 0: y = 0, x ≥ 0, the pole included), ``symmetry1`` (θ = π),
    ``base`` (z = 0), ``pole`` (the tip).
    """
    res = RESOLUTIONS[res] if isinstance(res, str) else res
    if res.cap == "polar":
        return _epithelium_mesh_polar(geom, res)
    lat = cap_lattice(geom, res)
    tol = 1e-9 * max(np.pi, geom.s_max)
    sets = {"symmetry0": lambda P: np.abs(P[:, 0]) <= tol, "symmetry1": lambda P: np.abs(P[:, 0] - np.pi) <= tol,
            "base": lambda P: np.abs(P[:, 1]) <= tol, "pole": lambda P: np.abs(P[:, 1] - geom.s_max) <= tol}
    return surface_from_params(lat.tri6_params(), lambda p: geom.surface(p, 0.0), geom.normal, geom.thickness,
                               sets, units=geom.units)


def _epithelium_mesh_polar(geom: LungGeometry, res: LungResolution) -> ShellMesh:
    """:func:`epithelium_mesh` on the (θ, s) lattice up to the pole (the polar cap)."""
    th, s, _, _ = geom.grid(res)
    return surface_from_map(th, s, lambda p: geom.surface(p, 0.0), geom.normal, geom.thickness,
                            diagonal="alternate", pole="s2max",
                            side_names=("symmetry0", "symmetry1", "base", "pole"), units=geom.units)


def match_nodes(shell: ShellMesh, roi: Mesh, geom: LungGeometry) -> np.ndarray:
    """For every shell node, the index of the transport node on the ``epithelium`` facets at the
    same basal point (shell node + Φ/2 n). Raises MeshError if any node has no partner."""
    from scipy.spatial import cKDTree

    ep = np.unique(np.asarray(roi.facets["epithelium"]))
    basal = np.asarray(shell.points) + 0.5 * np.asarray(shell.thickness)[:, None] * np.asarray(shell.normals)
    d, j = cKDTree(np.asarray(roi.points)[ep]).query(basal)
    tol = 1e-7 * geom.height
    if np.any(d > tol):
        k = int(np.argmax(d))
        raise MeshError(f"shell node {k} has no transport node on the epithelial boundary (distance {d[k]:.3e})")
    if ep.size != shell.n_points:
        raise MeshError(f"the epithelial boundary has {ep.size} nodes, the shell {shell.n_points}: the meshes "
                        f"do not share a lattice")
    return ep[j]
