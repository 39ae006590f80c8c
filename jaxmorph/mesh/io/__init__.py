"""Mesh files: VTU/VTK/XDMF writing and reading, gmsh .msh, FEniCSx XDMF and other tools' files.

A jaxmorph file holds one cell block of the mesh's cell type and one per facet set (facet type);
cell data ``region:<name>`` (0/1 per cell; regions may overlap), ``region_id`` (a cell's last
region, -1 if none, for viewing), ``facet_set`` (the set's tag 1, 2, … on facet cells) and
``facet:<name>`` (0/1); field data ``facet:<name>`` = [tag, dim], ``region:<name>`` = [index,
dim] and ``units:<unit>``. XDMF holds the same in FEniCSx's layout: a grid ``mesh`` (cells,
geometry, ``region*`` attributes), one grid ``facet:<name>`` per set whose geometry is an
``xi:include`` of the mesh's, and ``<Information Name="units">``; data inline (17 digits) or,
with ``write_mesh(..., hdf5=True)``, in ``<stem>.h5`` beside it. meshio (with h5py) decodes each
grid; its own XDMF reader takes one grid per file and its "Mixed" topology cannot hold tri6/tet10
(meshio issue #568), so grids are split and merged here. A write/read round trip reproduces
points, cells, regions, facet sets (rows in order) and units exactly; writing is atomic.

Reading never ends the interpreter and never returns an inconsistent mesh: any failure of a
reader (meshio calls ``sys.exit`` on some bad files) is a MeshError naming the file and the
problem; declared sizes (VTU NumberOfPoints/NumberOfCells, XDMF Dimensions) are checked against
the data, node indices against the points, used coordinates for finiteness.

Tags from other tools: integer cell data give regions (mesh cells) and facet sets (facets), one
per value > 0 or named in field data: ``gmsh:physical`` → the physical name or ``physical<tag>``;
``cell_tags``, ``CellEntityIds``, ``medit:ref`` and other integer arrays → ``<array><value>``;
``gmsh:geometrical`` (entity ids) is not a tag. FEniCSx meshtags grids give ``<name><value>`` for
every listed value. Tags that cannot be mapped give a MeshWarning. Points no cell uses (gmsh
geometry points) are dropped and the indices renumbered.
"""

from jaxmorph.mesh.io.read import read_mesh
from jaxmorph.mesh.io.write import write_mesh

__all__ = ["read_mesh", "write_mesh"]
