"""Meshes made of several charts: ``to_quadratic(cell_reference=)`` and ``surface_from_params``
(used by the lung's O-grid cap; tested here on their own)."""

import numpy as np
import pytest

from jaxmorph.errors import MeshError
from jaxmorph.mesh import Mesh, unit_square
from jaxmorph.mesh.structured import to_quadratic
from jaxmorph.shell.generators import surface_from_params


def _bulge(ref):
    """A curved map of the reference square (so a midpoint is not the edge's midpoint)."""
    x, y = ref[:, 0], ref[:, 1]
    return np.column_stack([x, y + 0.1 * np.sin(np.pi * x)])


def test_cell_reference_places_midpoints_per_cell():
    unit = unit_square(2, "tri3")
    cells = np.asarray(unit.cells)
    # physical points 10x the reference square; two charts: odd cells give their vertices x + 2.
    # A map of period 2 in x sees the same points in both charts, so each midpoint must be
    # 10 * bulge(0.5 (a + b)) of its own cell's reference coordinates.
    mesh = Mesh(10.0 * np.asarray(unit.points), cells, unit.cell_type, dict(unit.regions), dict(unit.facets))
    period = lambda r: 10.0 * _bulge(np.column_stack([np.mod(r[:, 0], 2.0), r[:, 1]]))
    ref = np.asarray(unit.points)[cells].copy()
    ref[1::2, :, 0] += 2.0
    q = to_quadratic(mesh, period, cell_reference=ref)
    one_chart = to_quadratic(mesh, lambda r: 10.0 * _bulge(r), reference_points=np.asarray(unit.points))
    np.testing.assert_allclose(q.points, one_chart.points, atol=1e-13)
    P = np.asarray(q.points)
    qc = np.asarray(q.cells)
    a, b, m = P[qc[:, 0]], P[qc[:, 1]], P[qc[:, 3]]
    np.testing.assert_allclose(m, 10.0 * _bulge(0.05 * (a + b)), atol=1e-13)
    assert np.abs(m - 0.5 * (a + b)).max() > 1e-2  # curved: not the straight midpoints
    # the vertices keep their physical coordinates
    np.testing.assert_allclose(P[:mesh.n_points], mesh.points)


def test_cell_reference_shape_checked():
    mesh = unit_square(2, "tri3")
    with pytest.raises(MeshError, match="cell_reference"):
        to_quadratic(mesh, _bulge, cell_reference=np.zeros((3, 3, 2)))


def _tri6(v):
    """Six node parameters (three vertices, then midpoints 01, 12, 20) of a straight triangle."""
    v = np.asarray(v, float)
    return np.vstack([v, 0.5 * (v[0] + v[1]), 0.5 * (v[1] + v[2]), 0.5 * (v[2] + v[0])])


def test_surface_from_params_merges_orients_and_drops_collapsed_cells():
    flat = lambda s: np.column_stack([s, np.zeros(len(s))])
    up = lambda s: np.tile([0.0, 0.0, 1.0], (len(s), 1))
    cells = [_tri6([(0, 0), (1, 0), (1, 1)]),                # counter-clockwise seen from +z
             _tri6([(0, 0), (0, 1), (1, 1)]),                # clockwise: must be flipped
             _tri6([(1, 0), (1, 0), (1, 1)])]                # collapsed (two equal vertices)
    m = surface_from_params(np.vstack(cells), flat, up, thickness=0.2,
                            sets={"bottom": lambda s: np.isclose(s[:, 1], 0.0)})
    assert m.cells.shape == (2, 6)
    assert m.points.shape[0] == 4 + 5  # 4 vertices and 5 distinct edges, shared nodes merged
    P = np.asarray(m.points)
    c = np.asarray(m.cells)
    n = np.cross(P[c[:, 1]] - P[c[:, 0]], P[c[:, 2]] - P[c[:, 0]])
    assert np.all(n[:, 2] > 0)
    np.testing.assert_allclose(m.thickness, 0.2)
    np.testing.assert_allclose(P[:, :2], m.params)  # positions are the parameters here
    assert sorted(map(tuple, P[m.nodes("bottom"), :2].round(12))) == [(0, 0), (0.5, 0), (1, 0)]
    (edge,) = m.edge_sets["bottom"]
    assert sorted(P[edge, 0].round(12)) == [0.0, 0.5, 1.0] and np.all(P[edge, 1] == 0)
