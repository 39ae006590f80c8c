"""The 2D stomach section's named modelling choices (Stomach2DParams)."""

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import ParameterError
from jaxmorph.scenarios.stomach.geometry import section_mesh
from jaxmorph.scenarios.stomach.params import Stomach2DParams, validate_params2d
from jaxmorph.scenarios.stomach.run2d import run_case
from jaxmorph.scenarios.stomach.section2d import STUDIES, Stomach2DModel, growth_stretches


@pytest.mark.parametrize("field, value", [("plane", "membrane"), ("liver", "sliding"), ("pins", "left"),
                                          ("growth_mode", "radial"), ("liver_support", "glued")])
def test_unknown_choice_is_a_parameter_error_naming_it(field, value):
    with pytest.raises(ParameterError, match=field):
        validate_params2d(Stomach2DParams(**{field: value}))


def test_clamped_liver_needs_a_liver():
    with pytest.raises(ParameterError, match="clamped"):
        validate_params2d(Stomach2DParams(liver="absent", liver_support="clamped"))


def test_growth_stretches_by_mode():
    assert growth_stretches(Stomach2DParams(), 1.25) == (1.25, 1.25, 1.0)
    assert growth_stretches(Stomach2DParams(out_of_plane_growth=True), 1.25) == (1.25, 1.25, 1.25)
    assert growth_stretches(Stomach2DParams(growth_mode="circumferential"), 1.5) == (1.5, 1.0, 1.0)
    assert growth_stretches(Stomach2DParams(growth_mode="thickness", out_of_plane_growth=True), 1.5) == (1.0, 1.5, 1.5)


def test_wall_frames_are_tangent_outward_normal_z():
    mesh, marks = section_mesh(Stomach2DParams())
    Q = marks["wall_frames"]
    assert np.abs(np.einsum("eki,ekj->eij", Q, Q) - np.eye(3)).max() < 1e-14
    assert np.abs(np.linalg.det(Q) - 1).max() < 1e-14
    # independently: the ellipse x²/(a−d)² + y²/(b−d)² = 1 through each cell's (mapped) vertex
    # centroid, d by bisection, and its normal ∝ (x/(a−d)², y/(b−d)²); they agree to the
    # curvature of the map across a cell (< 1°)
    p = Stomach2DParams()
    a, b = p.width / 2, p.height / 2
    x, y = mesh.points[mesh.cells[:, :3]].mean(axis=1).T
    lo, hi = np.full(x.shape, -p.t_liver - 1.0), np.full(x.shape, min(a, b) - 1e-9)
    for _ in range(100):
        d = 0.5 * (lo + hi)
        inside = (x / (a - d)) ** 2 + (y / (b - d)) ** 2 < 1  # d too small
        lo, hi = np.where(inside, d, lo), np.where(inside, hi, d)
    n = np.stack([x / (a - d) ** 2, y / (b - d) ** 2], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.min(np.sum(n * Q[:, :2, 1], axis=1)) > np.cos(np.radians(1.0))
    assert section_mesh(Stomach2DParams(liver="absent"))[0].region("liver").size == 0


def test_pins_are_load_free_so_the_measures_do_not_depend_on_them():
    case = STUDIES["location"][1][2]  # the left mesoderm grown
    a, _, _ = run_case(case, Stomach2DModel(Stomach2DParams()), progress=None)
    b, _, _ = run_case(case, Stomach2DModel(Stomach2DParams(pins="right-lateral")), progress=None)
    for key in ("turning_angle_deg", "left_wall_curvature_change", "area_ratio"):
        assert abs(a[key] - b[key]) <= 1e-8 * max(1.0, abs(a[key]))

