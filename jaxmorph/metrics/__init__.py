"""Generic measures of deformed meshes: volumes and circle fits (:mod:`.geometry`), and the
self-intersection tests of shells and solids (re-exported from :mod:`jaxmorph.mesh.intersection`,
where the geometry lives, below the solver that calls it).

Study-specific measures live with their study (the stomach's bending and wall widths in
:mod:`jaxmorph.scenarios.stomach.metrics`); stresses per cell in :mod:`jaxmorph.fields`.
"""

from jaxmorph.metrics.geometry import deformed_volume, fit_circle
from jaxmorph.mesh.intersection import (
    IntersectionReport,
    SelfIntersectionWarning,
    p2_to_linear,
    shell_self_intersection,
    surfaces_self_intersection,
)
from jaxmorph.mesh.tritri import triangle_intersections

__all__ = ["deformed_volume", "fit_circle", "IntersectionReport", "SelfIntersectionWarning", "p2_to_linear",
           "shell_self_intersection", "surfaces_self_intersection", "triangle_intersections"]
