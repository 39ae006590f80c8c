"""Figures in the thesis's style: the deformed shape over the undeformed outline, coloured by the
first principal Cauchy stress with tension blue and compression red (diverging ``RdBu`` map
centred at zero, symmetric limits).

matplotlib is an optional dependency (``pip install 'jaxmorph[plot]'``); it is imported lazily and
only the object-oriented Agg canvas is used (no pyplot state, no display needed). PNGs are
written atomically (temporary file + rename).
"""

from __future__ import annotations

from pathlib import Path

from jaxmorph.io.atomic import atomic_path
from typing import Sequence

import numpy as np

from jaxmorph.mesh.topology import boundary_facets, cell_facets

__all__ = ["plot_section", "plot_sections", "plot_tube", "rigid_align", "sensitivity_heatmap", "shape_fit_figure",
           "stress_norm"]

#: tri6 (and tri6 facet) split into 4 straight triangles, for drawing curved quadratic cells
_TRI6_SPLIT = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])


def _mpl():
    try:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.colors import TwoSlopeNorm
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("figures need matplotlib, an optional extra: pip install 'jaxmorph[plot]' "
                          "(or pass --no-plot)") from exc
    return dict(matplotlib=matplotlib, Figure=Figure, Canvas=FigureCanvasAgg, LineCollection=LineCollection,
                PolyCollection=PolyCollection, TwoSlopeNorm=TwoSlopeNorm)


def stress_norm(values, percentile: float = 99.0):
    """A TwoSlopeNorm centred at 0 with symmetric limits ±(``percentile`` of |σ|)."""
    m = _mpl()
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    lim = float(np.percentile(np.abs(v), percentile)) if v.size else 1.0
    lim = lim if lim > 0 else 1.0
    return m["TwoSlopeNorm"](vmin=-lim, vcenter=0.0, vmax=lim)


def _save(fig, path) -> Path:
    m = _mpl()
    path = Path(path)
    m["Canvas"](fig)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=150, bbox_inches="tight", format="png")
    return path


def _triangles(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Straight triangles (T, 3) for drawing tri3 or tri6 node lists, and the parent of each."""
    tris = np.asarray(tris)
    if tris.shape[1] == 3:
        return tris, np.arange(tris.shape[0])
    sub = tris[:, _TRI6_SPLIT].reshape(-1, 3)
    return sub, np.repeat(np.arange(tris.shape[0]), 4)


def _outline(tris: np.ndarray) -> list[np.ndarray]:
    """Boundary polylines (node lists a, [m], b) of a set of tri3/tri6 triangles."""
    tris = np.asarray(tris)
    quad = tris.shape[1] == 6
    edges = [(0, 1, 3), (1, 2, 4), (2, 0, 5)] if quad else [(0, 1, None), (1, 2, None), (2, 0, None)]
    segs = {}
    for a, b, mid in edges:
        for t in tris:
            key = (min(t[a], t[b]), max(t[a], t[b]))
            segs.setdefault(key, []).append([t[a]] + ([t[mid]] if mid is not None else []) + [t[b]])
    return [np.array(v[0]) for v in segs.values() if len(v) == 1]


def _draw(ax, P, P0, tris, values, norm, cmap, outline_ref=True, edge_lw=0.0):
    m = _mpl()
    sub, parent = _triangles(tris)
    polys = P[sub]
    pc = m["PolyCollection"](polys, array=np.asarray(values)[parent], cmap=cmap, norm=norm, edgecolors="face",
                             linewidths=edge_lw)
    ax.add_collection(pc)
    outl = _outline(tris)
    if outline_ref:
        ax.add_collection(m["LineCollection"]([P0[s] for s in outl], colors="0.45", linewidths=0.8,
                                              linestyles="--", zorder=3))
    ax.add_collection(m["LineCollection"]([P[s] for s in outl], colors="k", linewidths=0.6, zorder=4))
    allp = np.vstack([P[np.unique(sub)], P0[np.unique(sub)]])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.04 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    return pc


def rigid_align(X0: np.ndarray, x: np.ndarray, nodes=None) -> np.ndarray:
    """``x`` moved by the rigid motion that best fits ``x[nodes]`` onto ``X0[nodes]`` (Kabsch;
    a display aid: shapes are only defined up to rigid motion)."""
    nodes = np.arange(X0.shape[0]) if nodes is None else np.asarray(nodes)
    A, B = x[nodes], X0[nodes]
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.eye(A.shape[1])
    D[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    return (x - ca) @ R + cb


def plot_sections(panels: Sequence[dict], path, title: str | None = None, units: str = "µm",
                  flip_x: bool = True, stress_unit: str = "Pa") -> Path:
    """Several 2D sections side by side with one shared stress colour scale.

    Each panel: dict(mesh, u, values (E,) cell first principal stress, title, optional align =
    node indices whose deformed positions are rigidly fitted onto the reference for display).
    With ``flip_x`` the x axis is mirrored so that the stomach's left (x < 0 in the model) is
    drawn on the right of the image, as in the thesis and Davis et al. 2017 (anterior view).
    """
    m = _mpl()
    n = len(panels)
    fig = m["Figure"](figsize=(3.2 * n + 1.2, 5.0))
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    norm = stress_norm(np.concatenate([np.asarray(p["values"]) for p in panels]))
    pc = None
    for ax, p in zip(axes, panels):
        mesh = p["mesh"]
        P0 = np.asarray(mesh.points)
        P = P0 + np.asarray(p["u"]).reshape(P0.shape)
        if p.get("align") is not None:
            P = rigid_align(P0, P, p["align"])
        pc = _draw(ax, P, P0, np.asarray(mesh.cells), p["values"], norm, "RdBu")
        if flip_x:
            ax.invert_xaxis()
        ax.set_title(p.get("title", ""), fontsize=9)
        ax.set_xlabel(f"x ({units})" + ("  [stomach left →]" if flip_x else ""), fontsize=8)
        ax.set_ylabel(f"y ({units})", fontsize=8)
        ax.tick_params(labelsize=7)
    cb = fig.colorbar(pc, ax=axes, shrink=0.8)
    cb.set_label(f"first principal stress ({stress_unit}); tension blue, compression red", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_section(mesh, u, values, path, title: str = "", align=None, **kw) -> Path:
    """One 2D section (see :func:`plot_sections`)."""
    return plot_sections([dict(mesh=mesh, u=u, values=values, title=title, align=align)], path, **kw)


def _plane_faces(mesh, axis: int, value: float, tol: float, boundary_only: bool):
    """Cell facets (tri3/tri6 node lists) lying in the plane ``X[axis] = value`` and an owner."""
    X = np.asarray(mesh.points)
    if boundary_only:
        fac, owner, _ = boundary_facets(np.asarray(mesh.cells), mesh.cell_type)
    else:
        cf = cell_facets(np.asarray(mesh.cells), mesh.cell_type)
        E, nf, k = cf.shape
        fac = cf.reshape(E * nf, k)
        owner = np.repeat(np.arange(E), nf)
    on = np.all(np.abs(X[fac[:, :3], axis] - value) <= tol, axis=1)
    fac, owner = fac[on], owner[on]
    if not boundary_only:  # interior faces appear twice: keep one
        key = np.sort(fac[:, :3], axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
        fac, owner = fac[first], owner[first]
    return fac, owner


def plot_tube(mesh, u, values, path, title: str = "", station: float | None = None, lateral: int = 0,
              axial: int = 2, cut_axis: int = 1, units: str = "µm", stress_unit: str = "Pa",
              flip_x: bool = True) -> Path:
    """A 3D half tube in two views: (A) the symmetry-plane cut (``cut_axis`` = 0 face, showing
    the bending in the (lateral, axial) plane) and (B) the transverse section at ``station``
    (default mid-length), both deformed over the undeformed outline and coloured by the owning
    cell's first principal stress (tension blue, compression red). ``flip_x`` draws the stomach's
    left (x < 0) on the right, as in the thesis.
    """
    m = _mpl()
    X = np.asarray(mesh.points)
    x = X + np.asarray(u).reshape(X.shape)
    tol = 1e-6 * np.ptp(X, axis=0).max()
    vals = np.asarray(values)
    fig = m["Figure"](figsize=(10.0, 5.6))
    axA = fig.add_subplot(1, 2, 1)
    axB = fig.add_subplot(1, 2, 2)
    norm = stress_norm(vals)
    # (A) the cut plane
    fac, owner = _plane_faces(mesh, cut_axis, float(X[:, cut_axis].min()), tol, True)
    pc = _draw(axA, x[:, [lateral, axial]], X[:, [lateral, axial]], fac, vals[owner], norm, "RdBu")
    axA.set_title("(A) symmetry-plane cut", fontsize=9)
    axA.set_xlabel(f"x ({units})" + ("  [stomach left →]" if flip_x else ""), fontsize=8)
    axA.set_ylabel(f"z ({units})", fontsize=8)
    # (B) transverse section
    zs = X[:, axial]
    levels = np.unique(np.round(zs / tol) * tol)
    target = 0.5 * (zs.min() + zs.max()) if station is None else station
    zlev = levels[int(np.argmin(np.abs(levels - target)))]
    fac, owner = _plane_faces(mesh, axial, float(zlev), 2 * tol, False)
    other = [a for a in range(3) if a not in (axial,)]
    # project onto the deformed section's own plane: undo its tilt in the (lateral, axial) plane
    nodes = np.unique(fac)
    c = x[nodes].mean(axis=0)
    d = x[nodes] - c
    phi = np.arctan(-np.sum(d[:, lateral] * d[:, axial]) / np.sum(d[:, lateral] ** 2))
    e = np.zeros(3)
    e[lateral], e[axial] = np.cos(phi), -np.sin(phi)
    xs = x.copy()
    xs[:, lateral] = c[lateral] + (x - c) @ e
    _draw(axB, xs[:, other], X[:, other], fac, vals[owner], norm, "RdBu")
    axB.set_title(f"(B) transverse section at z = {zlev:.0f} {units}", fontsize=9)
    axB.set_xlabel(f"x ({units})" + ("  [stomach left →]" if flip_x else ""), fontsize=8)
    axB.set_ylabel(f"y ({units})", fontsize=8)
    for ax in (axA, axB):
        if flip_x:
            ax.invert_xaxis()
        ax.tick_params(labelsize=7)
    cb = fig.colorbar(pc, ax=[axA, axB], shrink=0.8)
    cb.set_label(f"first principal stress ({stress_unit}); tension blue, compression red", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def sensitivity_heatmap(sens: dict, path) -> Path:
    """Heat map of a normalised sensitivity matrix (``jaxmorph.inverse.sensitivity.sensitivity_matrix``):
    rows metrics, columns parameters, ∂ log m / ∂ log θ annotated in each cell."""
    m = _mpl()
    S = np.asarray(sens["normalised"], dtype=float)
    fig = m["Figure"](figsize=(1.6 + 1.3 * S.shape[1], 0.9 + 0.45 * S.shape[0]))
    ax = fig.add_subplot(1, 1, 1)
    lim = float(np.nanmax(np.abs(S))) if np.any(np.isfinite(S)) else 1.0
    im = ax.imshow(np.ma.masked_invalid(S), cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
    ax.set_xticks(range(S.shape[1]), sens["params"])
    ax.set_yticks(range(S.shape[0]), sens["metrics"])
    for i in range(S.shape[0]):
        for j in range(S.shape[1]):
            ax.text(j, i, "n/a" if not np.isfinite(S[i, j]) else f"{S[i, j]:.2f}", ha="center", va="center", fontsize=8)
    ax.set_title(f"∂ log metric / ∂ log λ  ({sens.get('scenario', '')})", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    return _save(fig, path)


def shape_fit_figure(surface_points, target_points, model_distance, target_distance, path, units: str = "",
                     title: str = "") -> Path:
    """Target and fitted surface coloured by distance, in two projections (x–z and x–y; 2D: x–y).

    ``surface_points`` (V, d) with ``model_distance`` (V,) (to the target), ``target_points``
    (M, d) with ``target_distance`` (M,) (to the model), both in the model's frame."""
    m = _mpl()
    S, T = np.asarray(surface_points, float), np.asarray(target_points, float)
    ds, dt = np.asarray(model_distance, float), np.asarray(target_distance, float)
    d = S.shape[1]
    views = [(0, 2), (0, 1)] if d == 3 else [(0, 1)]
    vmax = float(np.percentile(np.concatenate([ds, dt]), 99)) or 1.0
    fig = m["Figure"](figsize=(5.2 * len(views), 4.6 * 2 / len(views) + 0.6))
    k = 0
    for row, (P, v, what) in enumerate(((T, dt, "target → model"), (S, ds, "fitted surface → target"))):
        for a, b in views:
            k += 1
            ax = fig.add_subplot(2, len(views), k)
            sc = ax.scatter(P[:, a], P[:, b], c=v, s=2, cmap="viridis", vmin=0.0, vmax=vmax, linewidths=0)
            ax.set_aspect("equal")
            ax.set_xlabel("xyz"[a] + (f" ({units})" if units else ""))
            ax.set_ylabel("xyz"[b] + (f" ({units})" if units else ""))
            ax.set_title(f"{what}: distance", fontsize=9)
    fig.colorbar(sc, ax=fig.axes, shrink=0.8, label=f"distance ({units})" if units else "distance")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)
