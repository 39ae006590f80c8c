"""Sparsity pattern of the reduced stiffness and the scatter of element matrices into it.

The pattern is computed once per (mesh, constraints) in numpy. Inside JAX the element Hessians
(E, kd, kd) are summed into the CSR value array by one segment sum with a precomputed index;
entries that touch a constrained DOF go to a dump slot that is dropped.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.solve.linear import SparsePattern


def element_dofs(cells: np.ndarray, dim: int) -> np.ndarray:
    """Global DOFs of each cell, node-major: (E, k*dim) with dof = node*dim + component."""
    return (cells[:, :, None] * dim + np.arange(dim)).reshape(cells.shape[0], -1)


def reduced_pattern(cells: np.ndarray, dim: int, free: np.ndarray, n_dofs: int):
    """(SparsePattern over the free DOFs, scatter index (E, kd*kd) into CSR data; nnz = dump)."""
    edofs = element_dofs(cells, dim)
    E, kd = edofs.shape
    red = np.full(n_dofs, -1, dtype=np.int64)
    red[free] = np.arange(free.size)
    r = red[edofs]
    nf = int(free.size)
    rr = np.broadcast_to(r[:, :, None], (E, kd, kd)).ravel()
    cc = np.broadcast_to(r[:, None, :], (E, kd, kd)).ravel()
    mask = (rr >= 0) & (cc >= 0)
    keys = rr[mask] * nf + cc[mask]
    uniq, inverse = np.unique(keys, return_inverse=True)
    rows = uniq // nf
    indices = uniq % nf
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nf))])
    scatter = np.full(E * kd * kd, uniq.size, dtype=np.int64)
    scatter[mask] = inverse
    return SparsePattern(nf, indptr, indices), scatter.reshape(E, kd * kd)
