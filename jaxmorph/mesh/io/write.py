"""Writing mesh files (.vtu, .vtk through meshio; .xdmf in FEniCSx's layout, inline or with
an .h5 beside it), atomically; the layout is described in :mod:`jaxmorph.mesh.io`."""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from io import StringIO
from pathlib import Path

import numpy as np

from jaxmorph.errors import MeshError
from jaxmorph.mesh.io.formats import (
    FACET_DIM,
    MESH_GEOMETRY,
    NODES,
    XDMF_TYPE,
    XI,
    file_format,
    points3,
)
from jaxmorph.mesh.mesh import Mesh
from jaxmorph.mesh.topology import MESHIO_NAMES

__all__ = ["write_mesh"]


def _layout(mesh: Mesh):
    """Blocks [(jaxmorph type, cells)], per-block cell data and field data of a jaxmorph file."""
    E = mesh.n_cells
    cells = np.asarray(mesh.cells, dtype=np.int64)
    blocks = [(mesh.cell_type, cells)]
    ftype = mesh.facet_type
    kf = NODES[ftype]
    fdim = FACET_DIM[ftype]
    field = {}
    tags = [np.zeros(E, dtype=np.int64)]
    for t, (name, fac) in enumerate(mesh.facets.items(), start=1):
        fac = np.asarray(fac, dtype=np.int64).reshape(-1, kf)
        field[f"facet:{name}"] = np.array([t, fdim])
        if fac.shape[0]:
            blocks.append((ftype, fac))
            tags.append(np.full(fac.shape[0], t, dtype=np.int64))
    sizes = [b[1].shape[0] for b in blocks]
    zeros = [np.zeros(n, dtype=np.int64) for n in sizes]
    data = {"region_id": [mesh.region_ids()] + [-np.ones(n, dtype=np.int64) for n in sizes[1:]],
            "facet_set": tags}
    for i, name in enumerate(mesh.regions):
        member = np.zeros(E, dtype=np.int64)
        member[np.asarray(mesh.regions[name], dtype=np.int64)] = 1
        data[f"region:{name}"] = [member] + zeros[1:]
        field[f"region:{name}"] = np.array([i, mesh.dim])
    # set names also as 0/1 arrays: meshio's VTU writer drops field data
    for t, name in enumerate(mesh.facets, start=1):
        data[f"facet:{name}"] = [(tg == t).astype(np.int64) for tg in tags]
    data[f"units:{mesh.units}"] = zeros
    field[f"units:{mesh.units}"] = np.array([0, 0])
    for name in list(mesh.regions) + list(mesh.facets):
        if not name or any(c in name for c in "<>&\"'\n"):
            raise MeshError(f"region/facet-set name {name!r} cannot be stored in a mesh file")
    return blocks, data, field


def write_mesh(path, mesh: Mesh, *, hdf5: bool = False) -> Path:
    """Write ``mesh`` to ``path`` (.vtu, .vtk or .xdmf) atomically; returns the path.

    Regions, facet sets and units are stored as described in :mod:`jaxmorph.mesh.io`. ``hdf5``
    (.xdmf only): keep the data in ``<stem>.h5`` beside the .xdmf, as FEniCSx does.
    """
    path = Path(path)
    fmt = file_format(path)
    if fmt == "gmsh":
        raise MeshError("writing .msh is not supported (overlapping regions have no gmsh form); "
                        "write .vtu or .xdmf")
    if hdf5 and fmt != "xdmf":
        raise MeshError(f"hdf5=True needs an .xdmf path, got {path}")
    # at call time: jaxmorph.io imports the mesh package
    from jaxmorph.io.atomic import atomic_path

    blocks, data, field = _layout(mesh)
    if hdf5:
        import h5py

        # The .xdmf names its .h5 by file name, so both are written under their final names in
        # a temporary folder beside the target and moved over the targets, the .h5 first. Only
        # a reader (or crash) between the two moves pairs the old .xdmf with the new .h5: a
        # changed size is then a MeshError naming the DataItem, equal sizes read the new data.
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.") as tmp:
            tx, th = Path(tmp) / path.name, Path(tmp) / path.with_suffix(".h5").name
            with h5py.File(th, "w") as h5:
                _write_xdmf(tx, mesh, blocks, data, h5)
            os.replace(th, path.with_suffix(".h5"))
            os.replace(tx, path)
        return path
    with atomic_path(path, f".tmp{path.suffix}") as tmp:
        if fmt == "xdmf":
            _write_xdmf(tmp, mesh, blocks, data, None)
        else:
            import meshio

            m = meshio.Mesh(points3(mesh.points), [(MESHIO_NAMES[t], c) for t, c in blocks],
                            cell_data=data, field_data=field)
            meshio.write(tmp, m, file_format=fmt)
    return path


def _write_xdmf(filename, mesh: Mesh, blocks, data, h5):
    """FEniCSx's layout (:mod:`jaxmorph.mesh.io`); data inline, or in the open h5py file ``h5``."""
    root = ET.Element("Xdmf", {"Version": "3.0", "xmlns:xi": XI})
    domain = ET.SubElement(root, "Domain")

    def item(parent, a):
        a = np.ascontiguousarray(a)
        flt = a.dtype.kind == "f"
        el = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(d) for d in a.shape),
                           DataType="Float" if flt else "Int", Precision="8",
                           Format="XML" if h5 is None else "HDF")
        if h5 is not None:
            key = f"data{len(h5)}"
            h5.create_dataset(key, data=a)
            el.text = f"{Path(h5.filename).name}:/{key}"
        elif a.size:
            s = StringIO()
            np.savetxt(s, a.reshape(a.shape[0], -1), fmt="%.17g" if flt else "%d")  # 17: exact
            el.text = "\n" + s.getvalue()

    def grid(name, ctype, cells):
        g = ET.SubElement(domain, "Grid", Name=name, GridType="Uniform")
        if name != "mesh":
            ET.SubElement(g, "xi:include", xpointer=MESH_GEOMETRY)
        topo = ET.SubElement(g, "Topology", TopologyType=XDMF_TYPE[ctype],
                             NumberOfElements=str(cells.shape[0]), NodesPerElement=str(cells.shape[1]))
        item(topo, cells)
        return g

    g = grid("mesh", mesh.cell_type, blocks[0][1])
    item(ET.SubElement(g, "Geometry", GeometryType="XYZ"), points3(mesh.points))
    for name, arrays in data.items():
        if name.startswith("region"):  # region:<name> memberships and region_id
            item(ET.SubElement(g, "Attribute", Name=name, AttributeType="Scalar", Center="Cell"), arrays[0])
    kf = NODES[mesh.facet_type]
    for name, fac in mesh.facets.items():
        grid(f"facet:{name}", mesh.facet_type, np.asarray(fac, dtype=np.int64).reshape(-1, kf))
    ET.SubElement(domain, "Information", Name="units", Value=mesh.units)
    ET.indent(root)
    ET.ElementTree(root).write(filename, xml_declaration=True, encoding="utf-8")
