"""The 2D stomach section's named modelling choices (Stomach2DParams) and the readings study's
verdict classifier, on hand-checked cases."""

import json

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import ParameterError
from jaxmorph.scenarios.stomach.geometry import section_mesh
from jaxmorph.scenarios.stomach.params import Stomach2DParams, validate_params2d
from jaxmorph.scenarios.stomach.readings import format_map, run_readings, verdicts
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


@pytest.mark.slow  # cold-cache compilation ~20-35 s: the default suite was 12.3 min on a fresh clone
def test_pins_are_load_free_so_the_measures_do_not_depend_on_them():
    case = STUDIES["location"][1][2]  # the left mesoderm grown
    a, _, _ = run_case(case, Stomach2DModel(Stomach2DParams()), progress=None)
    b, _, _ = run_case(case, Stomach2DModel(Stomach2DParams(pins="right-lateral")), progress=None)
    for key in ("turning_angle_deg", "left_wall_curvature_change", "area_ratio"):
        assert abs(a[key] - b[key]) <= 1e-8 * max(1.0, abs(a[key]))


def _m(a, b, c, boundary):
    """Measures (turning angle °, wall convexity change) of the four verdict cases."""
    return {"A_endoderm": dict(turning_angle_deg=a[0], left_wall_curvature_change=a[1]),
            "B_both": dict(turning_angle_deg=b[0], left_wall_curvature_change=b[1]),
            "C_mesoderm": dict(turning_angle_deg=c[0], left_wall_curvature_change=c[1]),
            "B_boundary": dict(turning_angle_deg=boundary[0], left_wall_curvature_change=boundary[1])}


def test_verdicts_of_the_default_reading_numbers():
    """The issue's table (default reading): only 4.4 B holds, by both measures."""
    v = verdicts(_m((31.62, 0.468), (47.40, 0.576), (27.21, 0.279), (8.99, 0.093)))
    assert v == {"4.4 A": dict(section=False, left_wall=False), "4.4 B": dict(section=True, left_wall=True),
                 "4.4 C": dict(section=False, left_wall=False), "4.5 B": dict(section=False, left_wall=False)}


def test_verdicts_all_hold_for_the_captions_and_the_measures_can_disagree():
    # A curves the other way, B the anticipated way, C the most, the boundary layer not at all
    # (0.5° and 1 % are below the "no change" thresholds, BEND_TOL_DEG = 1° and 2 %)
    v = verdicts(_m((-5.0, -0.10), (20.0, 0.20), (30.0, 0.30), (0.5, 0.01)))
    assert all(v[row][m] for row in v for m in ("section", "left_wall"))
    # the section bends the anticipated way while the left wall flattens: 4.4 A holds by the
    # wall only; C is the most curved by the section but not by the wall (B's 0.35 > 0.30);
    # the boundary case bends the anticipated way by the section only
    v = verdicts(_m((10.0, -0.05), (20.0, 0.35), (30.0, 0.30), (3.0, -0.01)))
    assert v["4.4 A"] == dict(section=False, left_wall=True)
    assert v["4.4 C"] == dict(section=True, left_wall=False)
    assert v["4.5 B"] == dict(section=False, left_wall=True)


def test_readings_study_writes_the_map_and_resumes(tmp_path):
    lines = []
    recs = run_readings(readings=[("default", {})], out_dir=tmp_path, plot=False, progress=lines.append)
    assert recs[0]["verdicts"]["4.4 B"] == dict(section=True, left_wall=True)
    assert recs[0]["verdicts"]["4.4 A"] == dict(section=False, left_wall=False)
    summary = json.loads((tmp_path / "readings" / "summary.json").read_text())
    assert summary["rows"][0]["reading"] == "default" and summary["rows"][0]["all section"] is False
    lines.clear()
    again = run_readings(readings=[("default", {})], out_dir=tmp_path, plot=False, resume=True, progress=lines.append)
    assert again[0]["measures"] == recs[0]["measures"]
    assert any("done already" in s for s in lines) and not any(s.endswith("default ...") for s in lines)
    assert "4.4 A" in format_map(again)
