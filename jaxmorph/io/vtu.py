"""VTU / XDMF output through meshio, written atomically."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from jaxmorph.io.atomic import atomic_path



def write_solution(path, mesh, u, cell_data: dict | None = None, point_data: dict | None = None) -> Path:
    """Write the reference mesh with ``displacement`` (3 components, ParaView's warp-by-vector),
    region ids, facet sets as 0/1 node flags ``facet:<name>`` and the given cell and point data
    (plain arrays: (E, ...) and (N, ...); the stresses of a solution come from
    :func:`jaxmorph.fields.solution_fields`, see :func:`jaxmorph.fields.vtu_cell_data`).

    ``path`` ends in .vtu or .xdmf. Units (``mesh.units``, stress in the moduli's unit) are stored
    as field data names ``units:length``.
    """
    path = Path(path)
    u = np.asarray(u, dtype=np.float64).reshape(mesh.n_points, mesh.dim)
    disp = np.zeros((mesh.n_points, 3))
    disp[:, : mesh.dim] = u
    pts = np.zeros((mesh.n_points, 3))
    pts[:, : mesh.dim] = mesh.points
    pdata = {"displacement": disp}
    for name, fac in mesh.facets.items():  # facet sets as node flags: a shape target reads "outer"
        flag = np.zeros(mesh.n_points, dtype=np.int64)
        flag[np.unique(np.asarray(fac))] = 1
        pdata[f"facet:{name}"] = flag
    pdata.update(point_data or {})
    cdata = {"region_id": mesh.region_ids()}
    for name, cells in mesh.regions.items():
        flag = np.zeros(mesh.n_cells, dtype=np.int64)
        flag[np.asarray(cells)] = 1
        cdata[f"region:{name}"] = flag
    cdata.update(cell_data or {})
    m = meshio.Mesh(pts, [(mesh.meshio_type, mesh.cells)], point_data=pdata,
                    cell_data={k: [np.asarray(v)] for k, v in cdata.items()},
                    field_data={f"units:length:{mesh.units}": np.array([0, 0])})
    return write_meshio(path, m)


def write_meshio(path, m: meshio.Mesh) -> Path:
    """Write a meshio mesh to ``path`` (.vtu via a temporary file and ``os.replace``, so a killed
    run never leaves half a file; .xdmf under its final name, since its .h5 sibling is named
    after it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".xdmf":
        # XDMF keeps heavy data in a sibling .h5 named after the file: write under the final name
        m.write(path)
        return path
    with atomic_path(path) as tmp:
        m.write(tmp, file_format="vtu")
    return path
