"""Files of a growth-field fit: ``field.csv`` (one row per cell of the field's group: reference
centroid, region, value, std), ``field.vtu`` (the mesh with the field and its std as cell data, NaN
outside the group; for ParaView) and ``field.png`` (λ along the axis with its ±2σ band)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxmorph.inverse.field import Field

__all__ = ["write_field_outputs"]


def _regions_of(model, cells) -> list[str]:
    names = np.full(model.setup.mesh.n_cells, "", dtype=object)
    for r, idx in model.setup.mesh.regions.items():
        names[np.asarray(idx)] = r
    return [str(n) for n in names[cells]]


def write_field_outputs(out: Path, model, fields: list[Field], rep: dict) -> list[Path]:
    """Write the field files of ``rep`` (:func:`~jaxmorph.inverse.field_fit.fit_field`) into ``out``."""
    import meshio

    from jaxmorph.io import atomic_write_text
    from jaxmorph.io.vtu import write_meshio

    mesh = model.setup.mesh
    written = []
    lines = ["field,x,y,z,cell,region,value,std"]
    cdata = {}
    for f in fields:
        r = rep["fields"][f.name]
        vals, sds = np.asarray(r["cell_values"]), np.asarray(r["cell_std"])
        c = np.pad(f.centroids, ((0, 0), (0, 3 - f.centroids.shape[1])))
        for (x, y, z), cell, reg, v, s in zip(c, f.cells, _regions_of(model, f.cells), vals, sds):
            lines.append(f"{f.name},{x!r},{y!r},{z!r},{int(cell)},{reg},{v!r},{s!r}")
        full, fsd = np.full(mesh.n_cells, np.nan), np.full(mesh.n_cells, np.nan)
        full[f.cells], fsd[f.cells] = vals, sds
        cdata[f.name.replace(":", "_")], cdata[f.name.replace(":", "_") + "_std"] = full, fsd
    written.append(atomic_write_text(out / "field.csv", "\n".join(lines) + "\n"))
    pts = mesh.points if mesh.dim == 3 else np.pad(mesh.points, ((0, 0), (0, 1)))
    write_meshio(out / "field.vtu", meshio.Mesh(pts, [(mesh.meshio_type, mesh.cells)],
                                                cell_data={k: [v] for k, v in cdata.items()}))
    written.append(out / "field.vtu")
    try:
        written.append(_figure(out / "field.png", fields, rep, mesh.units))
    except ImportError:  # matplotlib is an optional extra
        pass
    return written


def _figure(path, fields, rep, units):
    from jaxmorph.plot.figures import _mpl, _save

    m = _mpl()
    fig = m["Figure"](figsize=(6.4, 3.2 * len(fields)))
    for i, f in enumerate(fields):
        ax = fig.add_subplot(len(fields), 1, i + 1)
        r = rep["fields"][f.name]
        if f.kind == "bands":
            e = np.asarray(f.s_edges)
            v, s = np.asarray(r["values"]), np.asarray(r["std"])
            ax.stairs(v, e, color="C0", label="fitted")
            ax.stairs(v + 2 * s, e, baseline=v - 2 * s, fill=True, alpha=0.3, color="C0", label="±2σ")
            ax.set_xlabel(f"reference coordinate along the axis {np.round(f.axis, 3).tolist()} ({units})")
        else:
            a = f.axis if f.axis is not None else np.eye(f.centroids.shape[1])[-1]
            s_ax = f.centroids @ a
            ax.errorbar(s_ax, r["cell_values"], yerr=2 * np.asarray(r["cell_std"]), fmt=".", ms=2, lw=0.5,
                        label="cells, ±2σ")
            ax.set_xlabel(f"reference coordinate along {np.round(a, 3).tolist()} ({units})")
        ax.set_ylabel(f.name)
        ax.legend(fontsize=8)
        ax.set_title(f"{f.name}: {f.kind} ({f.n}), weight {rep['alpha']:.3g} ({rep['alpha_chosen_by']})", fontsize=9)
    return _save(fig, path)
