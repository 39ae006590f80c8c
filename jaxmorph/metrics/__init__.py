"""Shape metrics of deformed meshes (differentiable JAX functions where used in fits)."""

from jaxmorph.metrics.geometry import deformed_volume, fit_circle

__all__ = ["deformed_volume", "fit_circle"]
from jaxmorph.metrics.stomach import (  # noqa: E402
    BendingMetrics,
    cell_principal_stresses,
    centreline_fit,
    face_tilt,
    max_principal_stress,
    section_metrics,
    tube_metrics,
)

__all__ += ["BendingMetrics", "cell_principal_stresses", "centreline_fit", "face_tilt", "max_principal_stress",
            "section_metrics", "tube_metrics"]
from jaxmorph.mesh.intersection import (  # noqa: E402
    IntersectionReport,
    SelfIntersectionWarning,
    p2_to_linear,
    shell_self_intersection,
    surfaces_self_intersection,
)
from jaxmorph.mesh.tritri import triangle_intersections  # noqa: E402

__all__ += ["IntersectionReport", "SelfIntersectionWarning", "p2_to_linear", "shell_self_intersection",
            "surfaces_self_intersection", "triangle_intersections"]
