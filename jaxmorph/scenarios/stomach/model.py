"""The 3D stomach model of thesis section 4.3: the half tube, its frames, supports and metrics.

Boundary conditions (thesis Fig. 4.9):
    * the two cut faces (y = 0: facet sets ``start`` at θ = 0 on the right, ``end`` at θ = π on
      the left): symmetry, u_y = 0;
    * the two posterior faces (z = 0, left and right halves, facet set ``bottom``): no normal
      displacement, u_z = 0 (attachment to the surrounding tissue), free in-plane;
    * one pinned point: the posterior mid-dorsal node (0, r_outer, 0) has u_x = 0. Its other
      components are already fixed by the posterior condition (u_z) or left free (u_y) — pinning
      u_y there too would be a redundant support that carries a spurious point load; together
      with the conditions above it removes exactly the remaining rigid motions (the thesis's
      "no displacement and no rotation" of the point);
    * everything else traction free.

Growth: ``G = Q diag(λR, λh, λz) Qᵀ`` in the cylindrical frame (e_R, e_h, e_z) about the tube
axis (``frames="analytic"``; ``"laplace"`` derives the frame with the thesis's Laplace method
of section 3.1.2 from the two cut faces) on the LEFT endoderm and mesoderm; the right side has
G = I. Material: compressible neo-Hookean (``W = μ/2 (I1 − 3) − μ ln J + Λ/2 (ln J)²``) with
E = 100 Pa and ν = 0.45 by default (``material="nearly-incompressible"`` switches to the
isochoric/volumetric split with the bulk modulus of that E, ν).
"""

from __future__ import annotations

import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import cylindrical_frames, stretches_by_region
from jaxmorph.materials import NearlyIncompressibleNeoHookean, NeoHookean
from jaxmorph.scenarios.stomach.geometry import LAYERS, LEFT_REGIONS, tube_mesh
from jaxmorph.scenarios.stomach.metrics import tube_metrics
from jaxmorph.scenarios.stomach.params import Stomach3DParams
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, solve

__all__ = ["material_law", "Stomach3DModel"]


def material_law(E: np.ndarray, nu: float, material: str):
    """The material of per-cell Young's moduli ``E`` (E,) (Pa) and Poisson ratio ``nu``:
    ``"neo-hookean"`` or ``"nearly-incompressible"``."""
    if material == "neo-hookean":
        return NeoHookean.from_E_nu(E, nu)
    if material == "nearly-incompressible":
        return NearlyIncompressibleNeoHookean.from_E_nu(E, nu)
    raise ParameterError(f"unknown material {material!r}; use 'neo-hookean' or 'nearly-incompressible'")


class Stomach3DModel:
    """Mesh, frames, boundary conditions and metrics of the 3D tube, built once; ``problem(λ)``
    swaps only the growth so every scenario reuses the compiled Newton solver."""

    def __init__(self, params: Stomach3DParams = Stomach3DParams()):
        self.params = params
        self.mesh = mesh = tube_mesh(params)
        geo = element_geometry(mesh)
        self.n_quad = geo.wdet.shape[1]
        if params.frames == "analytic":
            self.frames = cylindrical_frames(geo.xq, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        elif params.frames == "laplace":
            from jaxmorph.transport.laplace_frames import laplace_tube_frames

            self.frames = laplace_tube_frames(mesh, "start", "end")
        else:
            raise ParameterError(f"unknown frames {params.frames!r}; use 'analytic' or 'laplace'")
        r_out = params.radii[2]
        self.pin_node = nearest_node(mesh, (0.0, r_out, 0.0))
        self.bcs = [symmetry("start", 1), symmetry("end", 1), fix("bottom", 2),
                    fix(np.array([self.pin_node]), 0)]
        E = np.full(mesh.n_cells, float(params.E_endoderm))
        E[mesh.region("mesoderm")] = float(params.E_mesoderm)
        self.material = material_law(E, params.nu, params.material)
        self.base = solid_problem(mesh, self.material, self.bcs, frames=self.frames)
        self.metrics = tube_metrics(mesh, params.radii, LAYERS, station=params.station * params.length,
                                    axis=2, lateral=0)

    def stretches(self, lambdas):
        """Growth stretches (λR, λh, λz) on the left endoderm and mesoderm, G = I elsewhere."""
        lam = tuple(float(v) for v in lambdas)
        return stretches_by_region(self.mesh, self.n_quad, {r: lam for r in LEFT_REGIONS})

    def problem(self, lambdas):
        return self.base.with_stretches(self.stretches(lambdas))

    def solve(self, lambdas, opts: NewtonOptions = NewtonOptions(), progress=None, steps: int = 2):
        p = self.problem(lambdas)
        # the grown-but-undeformed tube (one half grown) is prestressed and its tangent
        # indefinite: the continuation's tangent predictor (on by default) takes fig4.11 from
        # 112 Newton iterations to 10
        return p, solve(p, opts=opts, steps=steps, progress=progress)
