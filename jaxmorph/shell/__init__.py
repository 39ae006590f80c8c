"""The thick shell: a quadratic-director 3D-shell on P2 triangles (``shared/design/SHELL.md``).

:class:`ShellMesh` (:mod:`~jaxmorph.shell.mesh`) and its generators (:mod:`~jaxmorph.shell.generators`),
the element kinematics and quadrature (:mod:`~jaxmorph.shell.element`), conditions and dead loads
(:mod:`~jaxmorph.shell.conditions`), growth inputs (:mod:`~jaxmorph.shell.growth`) and
:class:`ShellProblem` (:mod:`~jaxmorph.shell.problem`), which :func:`jaxmorph.solve.solve` solves
like the solid. The obstacle-course cases are in :mod:`jaxmorph.scenarios.shells`.
"""

from jaxmorph.shell.conditions import (FollowerPressure, PointLoad, SurfaceLoad, clamp, fix, follower_pressure,
                                       point_load, pressure, self_weight, surface_load, symmetry_plane)
from jaxmorph.shell.element import ShellQuadrature, shell_frames, shell_quadrature, thickness_rule
from jaxmorph.shell.extrude import extrude_tets
from jaxmorph.shell.generators import capped_tube, cube_sphere, cylinder, hemisphere, plate, strip, surface_from_map
from jaxmorph.shell.growth import blend_isotropic, pole_weight
from jaxmorph.shell.mesh import ShellMesh, angle_weighted_normals
from jaxmorph.shell.problem import ORDER_RULE, ShellProblem, default_order, shell_problem

__all__ = ["ShellMesh", "surface_from_map", "plate", "strip", "cylinder", "capped_tube", "hemisphere", "cube_sphere",
           "angle_weighted_normals", "extrude_tets", "ShellQuadrature", "shell_quadrature", "thickness_rule",
           "shell_frames", "ShellProblem", "shell_problem", "default_order", "ORDER_RULE", "clamp",
           "symmetry_plane", "fix", "PointLoad", "SurfaceLoad", "point_load", "surface_load", "self_weight", "pressure",
           "FollowerPressure", "follower_pressure", "blend_isotropic", "pole_weight"]
