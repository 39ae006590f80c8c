"""The embryonic stomach of thesis chapter 4: why does the stomach bend to the left?

* :mod:`.params`: resolutions and the assumed geometry/material of the 3D tube and 2D section;
* :mod:`.geometry`: their meshes and the left/right halves (the grown side is x < 0);
* :mod:`.hypotheses`: the thirteen 3D growth hypotheses (Figs. 4.11-4.23) and the verdicts;
* :mod:`.metrics`: bending angle, centreline curvature, wall widths, volumes (differentiable);
* :mod:`.model`: the 3D half tube as a Model: supports, frames, parameters, measures (section 4.3);
* :mod:`.section2d`: the plane-strain section, its cases and studies (section 4.2);
* :mod:`.run3d`, :mod:`.run2d`: the ``stomach3d`` / ``stomach2d`` studies and their files.
"""

from jaxmorph.scenarios.stomach.geometry import LAYERS, LEFT_REGIONS, section_mesh, split_left_right, tube_mesh
from jaxmorph.scenarios.stomach.hypotheses import (BEND_TOL_DEG, DEFAULT_SCENARIO, SCENARIOS, WALL_TOL, Scenario,
                                                   parse_lambdas, resolve_scenario, user_scenario)
from jaxmorph.scenarios.stomach.model import SIDE_GROUPS, Stomach3D, stomach3d, stretch_theta
from jaxmorph.scenarios.stomach.params import (RESOLUTIONS, RESOLUTIONS_2D, Resolution, Resolution2D,
                                               Stomach2DParams, Stomach3DParams, validate_params2d,
                                               validate_params3d)
from jaxmorph.scenarios.stomach.section2d import STUDIES, Case2D, Stomach2DModel, resolve_study

__all__ = ["LAYERS", "LEFT_REGIONS", "section_mesh", "split_left_right", "tube_mesh", "BEND_TOL_DEG", "DEFAULT_SCENARIO", "SCENARIOS", "WALL_TOL", "Scenario", "parse_lambdas",
           "resolve_scenario", "user_scenario", "SIDE_GROUPS", "Stomach3D", "stomach3d", "stretch_theta", "RESOLUTIONS", "RESOLUTIONS_2D", "Resolution",
           "Resolution2D", "Stomach2DParams", "Stomach3DParams", "validate_params2d", "validate_params3d",
           "STUDIES", "Case2D", "Stomach2DModel", "resolve_study"]
