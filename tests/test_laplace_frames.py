"""The thesis's Laplace frames (section 3.1.2) against the analytic hoop direction, and curve frames."""

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import cylindrical_frames
from jaxmorph.transport.laplace_frames import (curve_frames, frames_from_first_direction, laplace_frames,
                                               laplace_potential, laplace_tube_frames)
from jaxmorph.mesh import annulus, tube


def _hoop_error(ct, n):
    """Half annulus 1 ≤ r ≤ 2, θ ∈ [0, π]; inlet θ = 0, outlet θ = π. Exact q = 1 − θ/π, so
    −∇q/|∇q| is the hoop direction e_θ everywhere."""
    m = annulus(1.0, [1.0], 4 * n, n, theta_range=(0.0, np.pi), cell_type=ct)
    F, sol = laplace_frames(m, "start", "end", return_potential=True)
    F = np.asarray(F)
    C = np.asarray(cylindrical_frames(element_geometry(m).xq))
    cos = np.sum(F[..., 0] * C[..., 1], axis=-1)  # e1 · e_θ
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    theta = np.arctan2(m.points[:, 1], m.points[:, 0])
    qerr = np.abs(sol.c - (1 - theta / np.pi)).max()
    return ang.max(), qerr, F


@pytest.mark.parametrize("ct", ["tri3", "tri6"])
def test_gradient_aligns_with_hoop_and_error_falls(ct):
    errs = []
    for n in (2, 4, 8):
        ang, qerr, F = _hoop_error(ct, n)
        errs.append(ang)
        # the frame is orthonormal and right-handed, e2 = z, e3 in the plane (radial)
        np.testing.assert_allclose(np.einsum("...ki,...kj->...ij", F, F), np.broadcast_to(np.eye(3), F.shape),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
        np.testing.assert_allclose(F[..., :, 1], np.broadcast_to([0.0, 0.0, 1.0], F[..., :, 1].shape), atol=1e-12)
    errs = np.array(errs)
    assert np.all(errs[1:] < 0.6 * errs[:-1]), errs  # falls under refinement
    assert errs[-1] < (0.05 if ct == "tri3" else 1e-3), errs


def test_potential_is_exact_on_half_annulus_up_to_discretisation():
    _, qerr4, _ = _hoop_error("tri6", 4)
    _, qerr8, _ = _hoop_error("tri6", 8)
    assert qerr8 < qerr4 / 4 and qerr8 < 1e-4


def test_tube_frames_match_cylindrical_frames():
    m = tube(1.0, [0.5, 0.5], 3.0, 8, [1, 1], 3, theta_range=(0.0, np.pi), cell_type="tet10")
    F = np.asarray(laplace_tube_frames(m, "start", "end"))
    C = np.asarray(cylindrical_frames(element_geometry(m).xq))
    # the same directions up to sign: |e_i · c_i| = 1 column by column
    dots = np.abs(np.sum(F * C, axis=-2))
    assert np.abs(dots - 1).max() < 1e-4
    # so the growth tensors agree
    lam = np.array([0.8, 1.1, 1.3])
    G1 = np.einsum("...ik,k,...jk->...ij", F, lam, F)
    G2 = np.einsum("...ik,k,...jk->...ij", C, lam, C)
    assert np.abs(G1 - G2).max() < 2e-3


def test_curve_frames_straight_and_bent():
    xq = np.random.default_rng(0).normal(size=(20, 4, 3)) + [3.0, 0.0, 0.5]
    C = np.asarray(cylindrical_frames(xq))
    np.testing.assert_allclose(np.asarray(curve_frames(xq, [[0, 0, -5], [0, 0, 5]])), C, atol=1e-12)
    # a polyline quarter circle in the x-z plane: e_z follows the tangent
    s = np.linspace(0, np.pi / 2, 200)
    curve = np.stack([10 * (1 - np.cos(s)), np.zeros_like(s), 10 * np.sin(s)], axis=1)
    p = curve[100] + np.array([0.0, 1.0, 0.0])
    F = np.asarray(curve_frames(p[None], curve))[0]
    t = curve[101] - curve[100]
    assert abs(abs(F[:, 2] @ (t / np.linalg.norm(t))) - 1) < 1e-4  # one polyline segment off at most
    np.testing.assert_allclose(F[:, 0], [0.0, 1.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-12)


def test_degenerate_input_raises():
    with pytest.raises(ParameterError, match="vanishes"):
        frames_from_first_direction(np.zeros((2, 3)), min_norm=1e-12)
    m = annulus(1.0, [1.0], 8, 2, theta_range=(0.0, np.pi))
    with pytest.raises(ParameterError):
        laplace_potential(m, "start", "start")  # q = 1 and q = 0 on the same nodes
