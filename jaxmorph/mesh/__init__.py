"""Meshes: the :class:`Mesh` pytree (``mesh``), structured generators (``generators`` on
``structured``), topology and quality checks, mesh files (``io``), and mesh geometry of deformed
surfaces: triangle–triangle intersection (``tritri``), shell and solid self-intersection
(``intersection``, ``overlap``)."""

from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.generators import (
    annulus,
    box,
    concentric_disk_map,
    cylinder,
    quarter_cylinder,
    rectangle,
    tube,
    unit_square,
)
from jaxmorph.mesh.structured import to_quadratic
from jaxmorph.mesh.quality import cell_quality, check_mesh, merge_coincident_nodes, merge_points, orient_cells
from jaxmorph.mesh.io import read_mesh, write_mesh
from jaxmorph.mesh.topology import boundary_facets, facet_counts, unique_edges

__all__ = [
    "CELL_TYPES",
    "Mesh",
    "annulus",
    "box",
    "boundary_facets",
    "cell_quality",
    "check_mesh",
    "concentric_disk_map",
    "cylinder",
    "facet_counts",
    "merge_coincident_nodes", "merge_points",
    "orient_cells",
    "quarter_cylinder",
    "read_mesh",
    "rectangle",
    "to_quadratic",
    "tube",
    "unique_edges",
    "unit_square",
    "write_mesh",
]
