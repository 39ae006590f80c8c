"""Bad problem inputs through the Python API: each a ParameterError naming the input."""

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import symmetry
from jaxmorph.errors import ParameterError
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import unit_square
from jaxmorph.solid import solid_problem

MESH = unit_square(4, "tri6")
BCS = [symmetry("left", 0), symmetry("bottom", 1)]
MAT = NeoHookean.from_E_nu(1.0, 0.3)


@pytest.mark.parametrize("frames, where", [
    (2 * np.eye(3), "cell 0"),                                   # 2·I: would grow the body by 4λ
    (np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "cell 0"),  # sheared columns
])
def test_non_orthonormal_frames_are_refused(frames, where):
    with pytest.raises(ParameterError, match="orthonormal") as exc:
        solid_problem(MESH, MAT, BCS, frames=frames, stretches=[1.1, 1.0, 1.0])
    assert where in str(exc.value)


def test_one_bad_frame_is_located():
    frames = np.broadcast_to(np.eye(3), (MESH.n_cells, 3, 3)).copy()
    frames[7, :, 0] *= 1.5
    with pytest.raises(ParameterError, match="cell 7"):
        solid_problem(MESH, MAT, BCS, frames=frames)


def test_rotated_orthonormal_frames_are_accepted():
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = solid_problem(MESH, MAT, BCS, frames=R, stretches=[1.2, 1.0, 1.0])
    assert p.growth.frames.shape == (MESH.n_cells, p.wdet.shape[1], 3, 3)


@pytest.mark.parametrize("stretches", [[1.1, 1.0], np.ones((5, 3)), np.ones((MESH.n_cells, 2, 2))])
def test_stretches_of_the_wrong_shape_name_the_expected_shapes(stretches):
    with pytest.raises(ParameterError, match=r"stretches has shape .* expected one of"):
        solid_problem(MESH, MAT, BCS, stretches=stretches)


def test_frames_of_the_wrong_shape():
    with pytest.raises(ParameterError, match=r"frames has shape \(2, 2\)"):
        solid_problem(MESH, MAT, BCS, frames=np.eye(2))


def test_per_cell_modulus_of_the_wrong_length():
    with pytest.raises(ParameterError, match=rf"material parameter 'mu' has shape \(5,\).*\({MESH.n_cells},\)"):
        solid_problem(MESH, NeoHookean.from_E_nu(np.ones(5), 0.3), BCS)


def test_per_cell_modulus_of_the_right_length_is_used():
    E = np.linspace(1.0, 2.0, MESH.n_cells)
    p = solid_problem(MESH, NeoHookean.from_E_nu(E, 0.3), BCS)
    assert np.allclose(np.asarray(p.material.mu), E / (2 * 1.3))


def test_unknown_linear_solver_is_refused_before_solving(monkeypatch):
    from jaxmorph.solve import NewtonOptions, solve

    p = solid_problem(MESH, MAT, BCS, stretches=[1.1, 1.0, 1.0])
    with pytest.raises(ParameterError, match="unknown linear solver 'bogus' .linear_solver"):
        solve(p, opts=NewtonOptions(linear_solver="bogus"))
    from jaxmorph.solve import pattern as linear

    monkeypatch.setitem(linear._PROCESS_DEFAULT, "name", "bogus")  # a default no backend has
    with pytest.raises(ParameterError, match="unknown linear solver 'bogus' .the process default"):
        solve(p)
