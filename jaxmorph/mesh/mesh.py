"""The mesh pytree: points, cells, named cell regions and named boundary facet sets."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Float, Int

from jaxmorph.elements.reference import CELL_ELEMENTS, ELEMENTS, Element
from jaxmorph.errors import MeshError, RegionError

#: cell type -> (spatial dimension, nodes per cell, facet cell type), from the element objects
CELL_TYPES: dict[str, tuple[int, int, str]] = {n: (ELEMENTS[n].dim, ELEMENTS[n].n_nodes, ELEMENTS[n].facet)
                                               for n in CELL_ELEMENTS}


class Mesh(eqx.Module):
    """A conforming simplex mesh.

    Node ordering inside a cell follows VTK/meshio: vertices first, then edge midpoints
    (tri6: 01, 12, 20; tet10: 01, 12, 20, 03, 13, 23).

    Attributes:
        points: node coordinates, shape (N, dim), in the model's length unit (the thesis: mm/µm).
        cells: node indices per cell, shape (E, nodes_per_cell).
        cell_type: one of ``CELL_TYPES``.
        regions: cell-region name -> indices of its cells (1D int arrays). ``"all"`` is implied.
        facets: boundary facet-set name -> node indices of its facets, shape (F, nodes_per_facet).
        units: the length unit of ``points`` (metadata carried to outputs).
    """

    points: Float[np.ndarray, "N dim"]
    cells: Int[np.ndarray, "E k"]
    cell_type: str = eqx.field(static=True)
    regions: dict[str, Int[np.ndarray, " n"]] = eqx.field(default_factory=dict)
    facets: dict[str, Int[np.ndarray, "F kf"]] = eqx.field(default_factory=dict)
    units: str = eqx.field(static=True, default="mm")

    def __check_init__(self):
        if self.cell_type not in CELL_TYPES:
            raise MeshError(f"unknown cell type {self.cell_type!r}; known: {sorted(CELL_TYPES)}")
        dim, k, _ = CELL_TYPES[self.cell_type]
        if self.points.ndim != 2 or self.points.shape[1] != dim:
            raise MeshError(f"{self.cell_type} mesh needs points of shape (N, {dim}), got {self.points.shape}")
        if self.cells.ndim != 2 or self.cells.shape[1] != k:
            raise MeshError(f"{self.cell_type} mesh needs cells of shape (E, {k}), got {self.cells.shape}")

    # -- sizes -------------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return CELL_TYPES[self.cell_type][0]

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    @property
    def element(self) -> Element:
        """The element object of the cell type (shape functions, facets, file names)."""
        return ELEMENTS[self.cell_type]

    @property
    def meshio_type(self) -> str:
        return ELEMENTS[self.cell_type].meshio

    @property
    def facet_type(self) -> str:
        return CELL_TYPES[self.cell_type][2]

    # -- named sets --------------------------------------------------------------------------
    def region(self, name: str) -> np.ndarray:
        """Cell indices of region ``name`` (``"all"`` is every cell). Unknown names raise."""
        if name == "all":
            return np.arange(self.n_cells)
        if name not in self.regions:
            raise RegionError(f"unknown cell region {name!r}; this mesh has {sorted(self.regions) + ['all']}")
        return np.asarray(self.regions[name])

    def facet_set(self, name: str) -> np.ndarray:
        """Facets (node indices) of boundary set ``name``. Unknown names raise."""
        if name not in self.facets:
            raise RegionError(f"unknown facet set {name!r}; this mesh has {sorted(self.facets)}")
        return np.asarray(self.facets[name])

    def facet_nodes(self, name: str) -> np.ndarray:
        """Sorted unique node indices on boundary set ``name``."""
        return np.unique(self.facet_set(name))

    def region_ids(self) -> np.ndarray:
        """Integer region id per cell (order of ``regions``; -1 where a cell is in no region)."""
        ids = -np.ones(self.n_cells, dtype=np.int64)
        for i, name in enumerate(self.regions):
            ids[np.asarray(self.regions[name])] = i
        return ids

    def with_points(self, points) -> "Mesh":
        """The same topology on other coordinates (e.g. the deformed configuration)."""
        return Mesh(np.asarray(points, dtype=np.float64), self.cells, self.cell_type, self.regions,
                    self.facets, self.units)
