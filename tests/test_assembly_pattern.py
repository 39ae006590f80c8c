"""The reduced sparsity pattern and scatter index (solve/assembly.py) against an independent
COO assembly by scipy, for solids, scalar fields and many-DOF shell-like nodes, with constraints."""

import numpy as np
import pytest
import scipy.sparse as sp

from jaxmorph.solve.assembly import element_dofs, reduced_pattern


def _reference(cells, dim, free, n_dofs, Ke):
    edofs = element_dofs(cells, dim)
    kd = edofs.shape[1]
    rows = np.repeat(edofs, kd, axis=1).ravel()
    cols = np.tile(edofs, (1, kd)).ravel()
    A = sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(n_dofs, n_dofs)).tocsr()
    return A[free][:, free].tocsr()


@pytest.mark.parametrize("dim, k, n_nodes, fixed_frac", [(3, 4, 40, 0.2), (2, 6, 30, 0.0), (1, 3, 25, 0.3),
                                                         (9, 6, 20, 0.25), (3, 10, 50, 0.5)])
def test_pattern_and_scatter_equal_a_coo_assembly(dim, k, n_nodes, fixed_frac):
    rng = np.random.default_rng(dim * 100 + k)
    E = 37
    cells = np.array([rng.choice(n_nodes, k, replace=False) for _ in range(E)])
    n_dofs = n_nodes * dim
    free = np.sort(rng.choice(n_dofs, int(round(n_dofs * (1 - fixed_frac))), replace=False))
    Ke = rng.standard_normal((E, k * dim, k * dim))
    Ke = Ke + Ke.transpose(0, 2, 1)
    pattern, scatter = reduced_pattern(cells, dim, free, n_dofs, chunk=7)  # several chunks
    assert scatter.shape == (E, (k * dim) ** 2) and scatter.dtype == np.int32
    data = np.bincount(scatter.ravel(), weights=Ke.ravel(), minlength=pattern.nnz + 1)[:-1]
    ref = _reference(cells, dim, free, n_dofs, Ke)
    ref.sort_indices()
    got = pattern.csr(data)
    assert pattern.n == free.size
    assert np.all(np.diff(pattern.indptr) >= 1)
    for r in range(pattern.n):  # columns sorted within each row
        row = pattern.indices[pattern.indptr[r]:pattern.indptr[r + 1]]
        assert np.all(np.diff(row) > 0)
    assert abs(got - ref).max() <= 1e-12 * abs(ref).max()
    # the pattern holds exactly the structurally coupled pairs (no extra entries)
    struct = _reference(cells, dim, free, n_dofs, np.ones_like(Ke))
    struct.sort_indices()
    np.testing.assert_array_equal(pattern.indptr, struct.indptr)
    np.testing.assert_array_equal(pattern.indices, struct.indices)
