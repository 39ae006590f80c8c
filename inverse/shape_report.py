"""Files of a shape fit: the fitted surface and the target, each with its distance to the other
as a point field (VTU, for ParaView), and a figure of both coloured by distance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_shape_outputs"]


def write_shape_outputs(out: Path, fields: dict, rep: dict, units: str | None = None) -> None:
    """``fitted_surface.vtu`` (the model's outer surface at the fit, point field
    ``distance_to_target``), ``target.vtu`` (the target in the model's frame, ``distance_to_model``)
    and ``shape_fit.png`` (both coloured by distance; skipped without matplotlib)."""
    import meshio

    from jaxmorph.io.vtu import write_meshio

    pts = np.asarray(fields["surface_points"], float)
    d = pts.shape[1]
    ctype = "triangle" if d == 3 else "line"
    P = pts if d == 3 else np.pad(pts, ((0, 0), (0, 1)))
    write_meshio(out / "fitted_surface.vtu",
                 meshio.Mesh(P, [(ctype, np.asarray(fields["surface_cells"]))],
                             point_data={"distance_to_target": np.asarray(fields["model_to_target"])}))
    T = np.asarray(fields["target_in_model_frame"], float)
    TP = T if d == 3 else np.pad(T, ((0, 0), (0, 1)))
    write_meshio(out / "target.vtu", meshio.Mesh(TP, [("vertex", np.arange(len(T))[:, None])],
                                                 point_data={"distance_to_model": np.asarray(fields["target_to_model"])}))
    try:
        from jaxmorph.plot.figures import shape_fit_figure

        sh = rep["shape"]
        shape_fit_figure(pts, T, fields["model_to_target"], fields["target_to_model"], out / "shape_fit.png",
                         units=units or "", title=f"shape fit ({sh['distance']}, pose {sh['align']}): RMS target → "
                                                  f"model {sh['target_to_model']['rms']:.3g}")
        print(f"[fit] figure {out / 'shape_fit.png'}")
    except ImportError as exc:  # matplotlib is an optional extra
        print(f"[fit] no figure ({exc})")
