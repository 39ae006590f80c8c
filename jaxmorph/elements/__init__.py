"""Reference simplex elements (tri3, tri6, tet4, tet10), quadrature and per-mesh geometry."""

from jaxmorph.elements.reference import ELEMENTS, Element, get_element
from jaxmorph.elements.quadrature import quadrature
from jaxmorph.elements.geometry import ElementGeometry, element_geometry

__all__ = ["ELEMENTS", "Element", "get_element", "quadrature", "ElementGeometry", "element_geometry"]
