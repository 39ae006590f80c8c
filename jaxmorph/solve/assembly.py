"""Sparsity pattern of the reduced stiffness and the scatter of element matrices into it.

The pattern is computed once per (mesh, constraints) in numpy. Inside JAX the element Hessians
(E, kd, kd) are summed into the CSR value array by one segment sum with a precomputed index;
entries that touch a constrained DOF go to a dump slot that is dropped.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.solve.pattern import SparsePattern


def element_dofs(cells: np.ndarray, dim: int) -> np.ndarray:
    """Global DOFs of each cell, node-major: (E, k*dim) with dof = node*dim + component."""
    return (cells[:, :, None] * dim + np.arange(dim)).reshape(cells.shape[0], -1)


def reduced_pattern(cells: np.ndarray, dim: int, free: np.ndarray, n_dofs: int, chunk: int = 16384,
                    points: np.ndarray | None = None):
    """(SparsePattern over the free DOFs, scatter index (E, kd*kd) into CSR data; nnz = dump).

    ``points`` (N, dim): the unknowns are nodal displacements (``dim`` per node) and the
    pattern carries each free DOF's node position and component (what the AMG backend makes its
    rigid-body modes of).

    Built from the node graph — E·k² node pairs, not E·(k·dim)² DOF pairs — then expanded to
    DOF blocks: at 45,000 DOFs (tet4) 0.3 s and ~100 MiB of temporaries instead of 2.6 s and
    740 MiB. The scatter index is int32 when it fits and is written in chunks of ``chunk`` cells.
    Rows and columns are the free DOFs in increasing DOF order, columns sorted in each row.
    """
    cells = np.asarray(cells, dtype=np.int64)
    E, k = cells.shape
    n_nodes = n_dofs // dim
    red = np.full(n_dofs, -1, dtype=np.int64)
    red[np.asarray(free)] = np.arange(len(free))
    nf = int(len(free))
    fmask = red.reshape(n_nodes, dim) >= 0                 # free components of each node
    nfree = fmask.sum(axis=1)
    rank = np.cumsum(fmask, axis=1) - fmask                # rank of component j among its node's free ones
    comp = np.argsort(~fmask, axis=1, kind="stable")      # free components first, in order

    # node graph in CSR (rows a, sorted columns b); inv: node entry of each (cell, a, b)
    a = np.repeat(cells, k, axis=1).ravel()
    b = np.tile(cells, (1, k)).ravel()
    uniq, inv = np.unique(a * n_nodes + b, return_inverse=True)
    na, nb = uniq // n_nodes, uniq % n_nodes
    nptr = np.searchsorted(na, np.arange(n_nodes + 1))
    w = nfree[nb]                                           # columns each node entry contributes
    excl = np.concatenate([[0], np.cumsum(w)])
    off = excl[:-1] - excl[nptr[na]]                        # its first column's offset in the row
    row_len = excl[nptr[1:]] - excl[nptr[:-1]]              # columns of a DOF row of node a

    free_node = np.asarray(free) // dim
    lengths = row_len[free_node]
    indptr = np.concatenate([[0], np.cumsum(lengths)])
    nnz = int(indptr[-1])
    # the columns of node row a, laid out once per node entry, then copied to each free DOF row
    ent = np.repeat(np.arange(uniq.size), w)
    j = comp[nb[ent], np.arange(excl[-1]) - excl[ent]]
    cols_all = red[nb[ent] * dim + j]
    pos = np.repeat(excl[nptr[free_node]] - indptr[:-1], lengths) + np.arange(nnz)
    indices = cols_all[pos]
    del ent, j, pos

    itype = np.int32 if nnz < np.iinfo(np.int32).max else np.int64
    scatter = np.empty((E, (k * dim) ** 2), dtype=itype)
    inv = inv.reshape(E, k, k)
    for e0 in range(0, E, chunk):
        c = cells[e0:e0 + chunk]                           # (C, k)
        rdof = red[(c[:, :, None] * dim + np.arange(dim))]  # (C, k, dim) reduced row DOFs
        base = indptr[:-1][np.maximum(rdof, 0)]            # row starts
        col = off[inv[e0:e0 + chunk]]                      # (C, k, k) offset of node block (a, b)
        rk = rank[c]                                        # (C, k, dim) rank of column component
        idx = (base[:, :, :, None, None] + col[:, :, None, :, None] + rk[:, None, None, :, :])
        ok = (rdof[:, :, :, None, None] >= 0) & fmask[c][:, None, None, :, :]
        scatter[e0:e0 + chunk] = np.where(ok, idx, nnz).reshape(len(c), -1)
    coords = comps = None
    if points is not None:
        points = np.asarray(points, dtype=np.float64)
        if points.shape != (n_nodes, dim):
            raise ValueError(f"points has shape {points.shape}, expected {(n_nodes, dim)}")
        coords, comps = points[free_node], np.asarray(free) % dim
    return SparsePattern(nf, indptr, indices, coords, comps), scatter
