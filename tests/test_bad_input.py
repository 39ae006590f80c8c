"""Bad input gets an error that names the problem — never a silent NaN."""

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.constraints import fix, symmetry
from jaxmorph.errors import MeshError, ParameterError, RegionError
from jaxmorph.growth import stretches_by_region
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import Mesh, annulus, unit_square
from jaxmorph.solid import solid_problem

MAT = NeoHookean.from_E_nu(1.0, 0.3)
BCS = [symmetry("left", 0), symmetry("bottom", 1)]


def test_inverted_cell_is_named():
    m = unit_square(2)
    cells = m.cells.copy()
    cells[3, [1, 2]] = cells[3, [2, 1]]
    with pytest.raises(MeshError, match="cell 3 is inverted"):
        solid_problem(Mesh(m.points, cells, "tri3", facets=m.facets), MAT, BCS)


def test_zero_volume_cell_is_named():
    m = unit_square(2)
    pts = m.points.copy()
    c = m.cells[5]
    pts[c[2]] = 0.5 * (pts[c[0]] + pts[c[1]])  # collapse cell 5 onto a line
    with pytest.raises(MeshError, match="degenerate|inverted"):
        solid_problem(Mesh(pts, m.cells, "tri3", facets=m.facets), MAT, BCS)


def test_nan_coordinates():
    m = unit_square(2)
    pts = m.points.copy()
    pts[4, 0] = np.nan
    with pytest.raises(MeshError, match="point 4 has a non-finite coordinate"):
        solid_problem(Mesh(pts, m.cells, "tri3", facets=m.facets), MAT, BCS)


def test_unknown_region_and_facet_set():
    m = annulus(1.0, [0.2, 0.3], 16, 2, layer_names=["endoderm", "mesoderm"])
    with pytest.raises(RegionError, match="unknown cell region 'liver'"):
        stretches_by_region(m, 1, {"liver": (1.2, 1.0, 1.0)})
    with pytest.raises(RegionError, match="unknown facet set 'lumen'"):
        solid_problem(m, MAT, [fix("lumen", None)])


@pytest.mark.parametrize("lam", [0.0, -1.2, np.nan, np.inf])
def test_bad_stretch_ratios(lam):
    m = unit_square(2)
    with pytest.raises(ParameterError, match="stretch ratio"):
        solid_problem(m, MAT, BCS, stretches=[lam, 1.0, 1.0])
    mm = annulus(1.0, [0.2], 8, 1, layer_names=["wall"])
    with pytest.raises(ParameterError, match="stretch ratios"):
        stretches_by_region(mm, 1, {"wall": (1.0, lam, 1.0)})


@pytest.mark.parametrize("nu", [0.5, 0.7])
def test_incompressible_poisson_ratio_for_compressible_law(nu):
    with pytest.raises(ParameterError, match="ν"):
        NeoHookean.from_E_nu(1.0, nu)


def test_conflicting_dirichlet_values():
    m = unit_square(2)
    with pytest.raises(ParameterError, match="conflicting"):
        solid_problem(m, MAT, [fix("left", 0, 0.0), fix("bottom", 0, 1.0)])


def test_everything_fixed():
    m = unit_square(1)
    with pytest.raises(ParameterError, match="every DOF"):
        solid_problem(m, MAT, [fix(np.arange(m.n_points), None)])


def test_unreferenced_point():
    m = unit_square(2)
    pts = np.vstack([m.points, [[5.0, 5.0]]])
    with pytest.raises(MeshError, match="unreferenced point"):
        solid_problem(Mesh(pts, m.cells, "tri3", facets=m.facets), MAT, BCS)
