"""The benchmark problems, shared by the jaxmorph benchmarks and the FEniCSx peer driver.

* ``cube``: unit cube, G = diag(2, 0.5, 1), symmetry planes x = 0, y = 0, z = 0 (exact: affine).
* ``beam``: [0, 10] × [0, 1] × [0, 1], lower half (z < 0.5) G = diag(1.2, 1, 1), face x = 0
  clamped — a bilayer that curls (large rotation, needs continuation).
Material: compressible neo-Hookean, E = 1, ν = 0.3.
"""

from __future__ import annotations

import numpy as np

from jaxmorph.constraints import fix, symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import box
from jaxmorph.solid import solid_problem

MATERIAL = dict(E=1.0, nu=0.3)


def cube_mesh(n: int, cell_type: str = "tet4"):
    return box(n, n, n, cell_type=cell_type)


def beam_mesh(k: int, cell_type: str = "tet4"):
    """10k × k × k hexes (k even, so the layer interface z = 0.5 is a mesh plane)."""
    return box(10 * k, k, k, size=(10.0, 1.0, 1.0), cell_type=cell_type)


def cube_problem(mesh):
    bcs = [symmetry("xmin", 0), symmetry("ymin", 1), symmetry("zmin", 2)]
    return solid_problem(mesh, NeoHookean.from_E_nu(**MATERIAL), bcs, stretches=[2.0, 0.5, 1.0])


def beam_problem(mesh):
    centroid_z = mesh.points[mesh.cells[:, :4], 2].mean(axis=1)
    lam = np.ones((mesh.n_cells, 3))
    lam[centroid_z < 0.5, 0] = 1.2
    return solid_problem(mesh, NeoHookean.from_E_nu(**MATERIAL), [fix("xmin", None)], stretches=lam)


PROBLEMS = {"cube": (cube_mesh, cube_problem), "beam": (beam_mesh, beam_problem)}
