"""Figures of the lung-bud experiments: the flux map on the epithelium and the deformed shell.

Views of the half-domain model are mirrored across the symmetry plane y = 0 so that the whole
tip is shown. Darker colours mean higher flux, as in the thesis's Fig. 5.11–5.17.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxmorph.plot.figures import _TRI6_SPLIT, _mpl, _save

__all__ = ["plot_flux_map", "plot_shell", "plot_tip_profiles"]


def _mirror(points: np.ndarray, cells: np.ndarray, values: np.ndarray | None = None):
    P = np.vstack([points, points * np.array([1.0, -1.0, 1.0])])
    C = np.vstack([cells, cells + points.shape[0]])
    V = None if values is None else np.concatenate([values, values])
    return P, C, V


def _sorted_polys(P2d: np.ndarray, depth: np.ndarray, tris: np.ndarray, values: np.ndarray):
    sub = tris[:, _TRI6_SPLIT].reshape(-1, 3)
    val = values[sub].mean(axis=1)
    order = np.argsort(depth[sub].mean(axis=1))
    return P2d[sub[order]], val[order]


def plot_flux_map(shell, q: np.ndarray, path, title: str = "", geometry=None, pattern=None,
                  cap_angle: float = 60.0):
    """Top view of the flux q (n_shell,) into the epithelium's cap within ``cap_angle`` degrees of
    the tip (mirrored; colour limits over that region, so that a few-percent ring or split shows),
    and q along the x and y meridians against the angle from the tip."""
    m = _mpl()
    fig = m["Figure"](figsize=(11.5, 4.4))
    fig.subplots_adjust(wspace=0.5)
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    basal = np.asarray(shell.points) + 0.5 * np.asarray(shell.thickness)[:, None] * np.asarray(shell.normals)
    cells = np.asarray(shell.cells)
    if geometry is not None:
        prm = np.asarray(shell.params)
        ang = np.degrees(np.pi / 2 - np.clip((prm[:, 1] - geometry.tube_length) / geometry.cap, 0, np.pi / 2))
        near = (ang <= cap_angle) & (prm[:, 1] >= geometry.tube_length)
        cells = cells[near[cells].all(axis=1)]
    shown = np.unique(cells)
    P, C, V = _mirror(basal, cells, np.asarray(q))
    polys, val = _sorted_polys(P[:, :2], P[:, 2], C, V)
    pc = m["PolyCollection"](polys, array=val, cmap="magma_r", edgecolors="face", linewidths=0.2)
    pc.set_clim(np.nanmin(np.asarray(q)[shown]), np.nanmax(np.asarray(q)[shown]))
    ax.add_collection(pc)
    Ps = P[np.unique(C)]
    ax.set_xlim(Ps[:, 0].min() * 1.05, Ps[:, 0].max() * 1.05)
    ax.set_ylim(Ps[:, 1].min() * 1.05, Ps[:, 1].max() * 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_title(f"flux into the epithelium\ntop view, ≤ {cap_angle:g}° from the tip", fontsize=10)
    fig.colorbar(pc, ax=ax, label="q / k")
    if geometry is not None:
        prm = np.asarray(shell.params)
        psi = np.clip((prm[:, 1] - geometry.tube_length) / geometry.cap, 0, np.pi / 2)
        ang = np.degrees(np.pi / 2 - psi)
        for th, lab, ls in ((0.0, "x meridian (θ = 0)", "-"), (np.pi, "x meridian (θ = π)", ":"),
                            (np.pi / 2, "y meridian", "--")):
            sel = np.isclose(prm[:, 0], th) & (prm[:, 1] >= geometry.tube_length)
            o = np.argsort(ang[sel])
            ax2.plot(ang[sel][o], np.asarray(q)[sel][o], ls, label=lab)
        ax2.set_xlabel("angle from the tip along the cap (deg)")
        ax2.set_ylabel("q / k")
        ax2.legend(fontsize=8)
        if pattern is not None:
            ax2.set_title(f"{pattern.pattern}: dip {100 * pattern.dip:.1f} %, "
                          f"azimuthal contrast {100 * pattern.azimuthal_contrast:.1f} %", fontsize=9)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_shell(ref_mid: np.ndarray, def_mid: np.ndarray, cells: np.ndarray, values: np.ndarray, path,
               title: str = "", label: str = "in-plane growth stretch λ", ref_curves=()):
    """Side (x–z) and top (x–y) views of the deformed midsurface (mirrored), coloured by
    ``values`` at the nodes, with reference polylines ``ref_curves`` ((n, 3) each, e.g. the
    meridians and the cap's base ring) dashed on top."""
    m = _mpl()
    fig = m["Figure"](figsize=(10.5, 4.6))
    cells = np.asarray(cells)
    R, C, V = _mirror(np.asarray(ref_mid), cells, np.asarray(values))
    D, _, _ = _mirror(np.asarray(def_mid), cells)
    vmin, vmax = float(np.min(values)), float(np.max(values))
    for k, (axes, depth_axis, sign, name) in enumerate((((0, 2), 1, 1.0, "side view (x–z)"),
                                                       ((0, 1), 2, 1.0, "top view (x–y)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        polys_r, _ = _sorted_polys(R[:, axes], sign * R[:, depth_axis], C, V)
        ax.add_collection(m["PolyCollection"](polys_r, facecolors="none", edgecolors="0.7", linewidths=0.3))
        polys, val = _sorted_polys(D[:, axes], sign * D[:, depth_axis] if depth_axis == 2 else -D[:, depth_axis],
                                   C, V)
        pc = m["PolyCollection"](polys, array=val, cmap="viridis", edgecolors="k", linewidths=0.1)
        pc.set_clim(vmin, vmax if vmax > vmin else vmin + 1e-12)
        ax.add_collection(pc)
        allp = np.vstack([R[:, axes], D[:, axes]])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = 0.05 * (hi - lo).max()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x (µm)")
        ax.set_ylabel("z (µm)" if axes[1] == 2 else "y (µm)")
        for c in ref_curves:
            c = np.asarray(c)
            ax.plot(c[:, axes[0]], c[:, axes[1]], "--", color="w", lw=1.6, zorder=5)
            ax.plot(c[:, axes[0]], c[:, axes[1]], "--", color="k", lw=0.9, zorder=6)
        ax.set_title(name + "; dashed: reference")
        if k == 1:
            fig.colorbar(pc, ax=ax, label=label)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_tip_profiles(basal: Sequence[np.ndarray], flux: Sequence[np.ndarray], xz: np.ndarray, yz: np.ndarray,
                      path, title: str = "", patterns: Sequence[str] = (), z_min: float | None = None):
    """Iterated growth: the basal profile of the tip in the x–z and y–z sections after every step
    (``basal``: (n, 3) per state, step 0 the reference, dashed), and the flux that drove each step
    along the x–z section against x (``flux``: (n,) per step, ``patterns`` its classification).
    ``xz``/``yz``: node indices along the sections (the y–z meridian is mirrored); ``z_min``: lower
    limit of the profile views (µm)."""
    m = _mpl()
    fig = m["Figure"](figsize=(14.0, 4.6))
    fig.subplots_adjust(wspace=0.35)
    cmap = m["matplotlib"].colormaps["viridis"]
    n = len(basal) - 1
    colour = [cmap(k / max(n, 1)) for k in range(n + 1)]
    axes = [fig.add_subplot(1, 3, k + 1) for k in range(3)]
    for k, b in enumerate(basal):
        style = dict(color="k", ls="--", lw=1.0) if k == 0 else dict(color=colour[k], lw=1.2)
        axes[0].plot(b[xz, 0], b[xz, 2], **style, label="reference" if k == 0 else None)
        y = np.concatenate([-b[yz, 1], b[yz[::-1], 1]])
        axes[1].plot(y, np.concatenate([b[yz, 2], b[yz[::-1], 2]]), **style)
    for k, q in enumerate(flux, start=1):
        lab = f"step {k}" + (f": {patterns[k - 1]}" if len(patterns) >= k else "")
        axes[2].plot(basal[k - 1][xz, 0], q[xz], color=colour[k], lw=1.2, label=lab)
    for ax, (xl, yl, name) in zip(axes, (("x (µm)", "z (µm)", "x–z section (basal)"),
                                         ("y (µm)", "z (µm)", "y–z section (basal, mirrored)"),
                                         ("x (µm)", "q / k", "flux driving each step, x–z section"))):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(name)
        if ax is not axes[2]:
            ax.set_aspect("equal")
            if z_min is not None:
                ax.set_ylim(bottom=z_min)
    axes[2].legend(fontsize=7, loc="lower center", ncol=2)
    if title:
        fig.suptitle(title)
    return _save(fig, path)
