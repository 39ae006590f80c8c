"""Reference simplex elements and their per-mesh geometry.

:mod:`~jaxmorph.elements.reference`: one Element per cell type, line2 to tet10 — shape functions,
facets, orientation, linear/quadratic counterparts, meshio and XDMF names (the one table,
:func:`tri6_shape` / :func:`tri6_gradient` in closed form); :mod:`~jaxmorph.elements.quadrature`:
simplex rules; :mod:`~jaxmorph.elements.geometry`: physical gradients and weights of a mesh.
"""

from jaxmorph.elements.reference import (CELL_ELEMENTS, ELEMENTS, FROM_MESHIO, Element, get_element, tri6_gradient,
                                         tri6_shape)
from jaxmorph.elements.quadrature import quadrature
from jaxmorph.elements.geometry import ElementGeometry, element_geometry

__all__ = ["CELL_ELEMENTS", "ELEMENTS", "FROM_MESHIO", "Element", "get_element", "tri6_shape", "tri6_gradient", "quadrature", "ElementGeometry",
           "element_geometry"]
