"""Mesh quality checks: huge coordinates, coincident nodes (a hidden crack) and their merge."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxmorph  # noqa: F401  (float64)
from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.mesh import Mesh, box, cell_quality, check_mesh, merge_coincident_nodes, read_mesh, unit_square, write_mesh


# ------------------------------------------------------------------------------------------
# quality: huge coordinates, coincident nodes
# ------------------------------------------------------------------------------------------
def test_coordinates_1e200(tmp_path):
    m = box(2, 2, 2)
    big = m.with_points(m.points * 1e200)
    with pytest.raises(MeshError, match=r"mesh coordinates reach 1e\+200 .*another length unit"):
        check_mesh(big)
    q = cell_quality(big)  # computed on normalised coordinates: finite and equal to the unit box's
    assert np.all(np.isfinite(q)) and np.allclose(q, cell_quality(m), rtol=1e-12)
    p = tmp_path / "big.vtu"
    write_mesh(p, big)
    assert np.array_equal(read_mesh(p).points, big.points)  # reading is fine; solving is not


def cracked_square():
    """unit_square(4) with the nodes on x = 0.5 duplicated for the cells right of it."""
    m = unit_square(4)
    on = np.nonzero(np.isclose(m.points[:, 0], 0.5))[0]  # 5 nodes
    right = m.points[m.cells].mean(axis=1)[:, 0] > 0.5
    dup = {int(n): m.n_points + k for k, n in enumerate(on)}
    cells = m.cells.copy()
    cells[right] = np.vectorize(lambda n: dup.get(int(n), n))(cells[right])
    facets = {k: np.vectorize(lambda n: dup.get(int(n), n))(f) if k == "right" else f
              for k, f in m.facets.items()}
    return m, Mesh(np.vstack([m.points, m.points[on]]), cells, "tri3", m.regions, facets)


def test_coincident_nodes_warn_and_merge():
    m, cracked = cracked_square()
    with pytest.warns(MeshWarning, match=r"5 node\(s\) coincide with another node .*hidden crack.*"
                      r"merge_coincident_nodes\(mesh"):
        info = check_mesh(cracked)
    assert info["n_points"] == 30  # the summary contract is unchanged
    merged = merge_coincident_nodes(cracked)
    assert merged.n_points == m.n_points and np.array_equal(merged.points, m.points)
    assert np.array_equal(merged.cells, m.cells)  # duplicates renumbered to the first copies
    for k in m.facets:
        assert np.array_equal(merged.facets[k], m.facets[k])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_mesh(merged)
    with pytest.raises(MeshError, match=r"merging nodes closer than 0.3 collapses cell"):
        merge_coincident_nodes(m, tol=0.3)
    assert merge_coincident_nodes(m).n_points == m.n_points  # nothing to merge
