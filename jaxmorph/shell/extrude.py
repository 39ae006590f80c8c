"""The shell's solid twin: P2 tetrahedra through the thickness on the shell's own X(ξ, ζ)."""

from __future__ import annotations

import numpy as np

from jaxmorph.mesh import Mesh
from jaxmorph.shell.mesh import TRI6_EDGES, ShellMesh

__all__ = ["extrude_tets"]


def extrude_tets(mesh: ShellMesh, n_layers: int = 4):
    """Mesh the thick body of ``mesh`` with tet10 cells, ``n_layers`` through the thickness.

    Each shell triangle × layer is a prism split into 3 tetrahedra (quad-face diagonals from the
    lowest global vertex: conforming). Every tet10 node lies on a fibre of a shell node a at
    some ζ, placed at ``X_a + ζ H_a/2 n_a`` — the shell's reference map X(ξ, ζ) at that point.

    Returns ``(solid, zeta, shell_node)``: a tet10 :class:`jaxmorph.mesh.Mesh` (no facet sets),
    ζ of every solid node (M,), and the shell node whose fibre it lies on (M,).
    """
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
