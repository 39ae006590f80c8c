"""The thick shell: a quadratic-director 3D-shell on P2 triangles (``shared/design/SHELL.md``).

``ShellMesh`` and its generators (:mod:`jaxmorph.shell.mesh`), the element kinematics and
quadrature (:mod:`jaxmorph.shell.element`) and :class:`ShellProblem`, an
:class:`~jaxmorph.solve.problem.EnergyProblem` that :func:`jaxmorph.solve.solve` solves like the
solid (:mod:`jaxmorph.shell.problem`).
"""

from jaxmorph.shell.element import ShellQuadrature, shell_frames, shell_quadrature, thickness_rule
from jaxmorph.shell.mesh import (ShellMesh, angle_weighted_normals, capped_tube, cylinder, hemisphere,
                                 pinched_cylinder_octant, pinched_hemisphere_quarter, plate, scordelis_lo_roof,
                                 strip, surface_from_map)
from jaxmorph.shell.problem import (PointLoad, ShellDirichlet, ShellProblem, SurfaceLoad, blend_isotropic, clamp,
                                    fix, linear_response, point_load, pole_weight, pressure, self_weight,
                                    shell_problem, surface_load, symmetry_plane)

__all__ = ["ShellMesh", "surface_from_map", "plate", "strip", "cylinder", "capped_tube", "hemisphere",
           "scordelis_lo_roof", "pinched_cylinder_octant", "pinched_hemisphere_quarter", "angle_weighted_normals",
           "ShellQuadrature", "shell_quadrature", "thickness_rule", "shell_frames",
           "ShellProblem", "shell_problem", "ShellDirichlet", "clamp", "symmetry_plane", "fix", "PointLoad",
           "SurfaceLoad", "point_load", "surface_load", "self_weight", "pressure", "linear_response",
           "blend_isotropic", "pole_weight"]
