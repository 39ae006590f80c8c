"""What the mesh-file modules share: node counts and names of cell types, XDMF topology names, the
file format of a path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxmorph.elements.reference import CELL_ELEMENTS, ELEMENTS
from jaxmorph.errors import MeshError

# views of the element objects (jaxmorph.elements.reference), the one table of cell-type facts
FACET_DIM = {n: e.dim for n, e in ELEMENTS.items() if e.dim <= 2}
NODES = {n: e.n_nodes for n, e in ELEMENTS.items()}
XDMF_TYPE = {n: e.xdmf for n, e in ELEMENTS.items()}
#: preference when a file holds several cell dimensions: the mesh is the highest one
MAIN_ORDER = list(CELL_ELEMENTS)
KIND = {"vtu": "VTU", "vtk": "VTK", "xdmf": "XDMF", "gmsh": "gmsh .msh"}
XI = "http://www.w3.org/2001/XInclude"
MESH_GEOMETRY = "xpointer(/Xdmf/Domain/Grid[@Name='mesh']/Geometry)"


def file_format(path: Path) -> str:
    """"xdmf", "vtu", "vtk" or "gmsh" from the extension of ``path``; MeshError otherwise."""
    ext = path.suffix.lower()
    fmt = {".xdmf": "xdmf", ".xmf": "xdmf", ".vtu": "vtu", ".vtk": "vtk", ".msh": "gmsh"}.get(ext)
    if fmt is None:
        raise MeshError(f"unsupported mesh file extension {ext!r} for {path}; use .vtu, .vtk, "
                        f".xdmf (write/read) or .msh (read)")
    return fmt


def points3(points: np.ndarray) -> np.ndarray:
    """(N, 3) coordinates: 2-D points get z = 0 (the file formats store 3-D points)."""
    p = np.asarray(points, dtype=np.float64)
    return np.column_stack([p, np.zeros(p.shape[0])]) if p.shape[1] == 2 else p
