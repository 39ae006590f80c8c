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

The model is a :class:`~jaxmorph.model.RegionalSolid` (:func:`stomach3d`): its parameters are
``left:lR``, ``left:lh``, ``left:lz``, ``right:lR``, ``right:lh``, ``right:lz`` (defaults: a
scenario's left triple, the right side ungrown), ``endoderm:E``, ``mesoderm:E`` and ``nu``; every
region (``endoderm_left``, ...) and layer (``endoderm``, ``mesoderm``) may override them.

Growth: ``G = Q diag(λR, λh, λz) Qᵀ`` in the cylindrical frame (e_R, e_h, e_z) about the tube
axis (``frames="analytic"``; ``"laplace"`` derives the frame with the thesis's Laplace method
of section 3.1.2 from the two cut faces) on the LEFT endoderm and mesoderm in the thesis's scenarios; the
right side has G = I unless ``right:*`` is set. Material: compressible neo-Hookean (``W = μ/2 (I1 − 3) − μ ln J + Λ/2 (ln J)²``) with
E = 100 Pa and ν = 0.45 by default (``material="nearly-incompressible"`` switches to the
isochoric/volumetric split with the bulk modulus of that E, ν).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import cylindrical_frames
from jaxmorph.materials import NearlyIncompressibleNeoHookean, NeoHookean
from jaxmorph.model import RegionalSolid, regional_setup
from jaxmorph.scenarios.stomach.geometry import LAYERS, tube_mesh
from jaxmorph.scenarios.stomach.hypotheses import Scenario, as_scenario
from jaxmorph.scenarios.stomach.metrics import tube_metrics
from jaxmorph.scenarios.stomach.params import Stomach3DParams, validate_params3d
from jaxmorph.solid import solid_problem
from jaxmorph.solve import Continuation, NewtonOptions

__all__ = ["material_law", "Stomach3D", "stomach3d", "stretch_theta", "SIDE_GROUPS"]

#: the groups of the half tube's regions besides each region itself
SIDE_GROUPS = {"left": ("endoderm_left", "mesoderm_left"), "right": ("endoderm_right", "mesoderm_right"),
               "endoderm": ("endoderm_left", "endoderm_right"), "mesoderm": ("mesoderm_left", "mesoderm_right"),
               "all": ("endoderm_left", "endoderm_right", "mesoderm_left", "mesoderm_right")}


def material_law(E: np.ndarray, nu, material: str):
    """The material of per-cell Young's moduli ``E`` (E,) (Pa) and Poisson ratios ``nu`` (scalar or
    (E,)): ``"neo-hookean"`` or ``"nearly-incompressible"``."""
    if material == "neo-hookean":
        return NeoHookean.from_E_nu(E, nu)
    if material == "nearly-incompressible":
        return NearlyIncompressibleNeoHookean.from_E_nu(E, nu)
    raise ParameterError(f"unknown material {material!r}; use 'neo-hookean' or 'nearly-incompressible'")


def stretch_theta(lambdas: Sequence[float], group: str = "left") -> dict:
    """``{group:lR, group:lh, group:lz}`` of a triple (λR, λh, λz)."""
    return {f"{group}:{q}": float(v) for q, v in zip(("lR", "lh", "lz"), lambdas)}


class Stomach3D(RegionalSolid):
    """The half tube of thesis section 4.3 (module docstring); build with :func:`stomach3d`.

    Measures: ``bending_angle`` (rad, > 0 the anticipated direction), ``volume_ratio``, and the
    left/right width ratios ``endoderm_ratio``, ``mesoderm_ratio``, ``wall_ratio`` at the
    measuring station."""

    @property
    def params(self) -> Stomach3DParams:
        return self.setup.params

    @property
    def metrics_operator(self):
        """The tube's measure operators (:func:`~.metrics.tube_metrics`)."""
        return self.setup.metrics

    @property
    def default_group(self) -> str:
        return "left"

    @property
    def surface_facets(self):
        """The outer (serosal) surface's facets: what an imaged outline would show."""
        return self.setup.mesh.facet_set("outer"), self.setup.mesh.facet_type

    @property
    def symmetry_planes(self) -> tuple:
        """The cut faces' plane y = 0 (the half tube's symmetry plane)."""
        return (((0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),)

    def measures(self, theta, u) -> dict:
        x = self.deformed(theta, u)
        m = self.setup.metrics
        out = dict(bending_angle=m.bending_angle(x), volume_ratio=m.volume_ratio(x))
        out.update({f"{k}_ratio": v for k, v in m.width_ratios(x).items()})
        return out


def stomach3d(resolution: str = "coarse", scenario: str | Scenario | Sequence[float] = "fig4.22",
              params: Stomach3DParams | None = None, opts: NewtonOptions = NewtonOptions(),
              policy: Continuation = Continuation()) -> Stomach3D:
    """The 3D stomach model: ``params`` (geometry, material, frames; default
    ``Stomach3DParams(resolution=resolution)``) with the left side grown by ``scenario``'s
    (λR, λh, λz) (a thesis figure name, or a triple) as the defaults."""
    params = Stomach3DParams(resolution=resolution) if params is None else params
    validate_params3d(params)
    sc = as_scenario(scenario)
    mesh = tube_mesh(params)
    geo = element_geometry(mesh)
    if params.frames == "analytic":
        frames = cylindrical_frames(geo.xq, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    else:
        from jaxmorph.transport.laplace_frames import laplace_tube_frames

        frames = laplace_tube_frames(mesh, "start", "end")
    pin = nearest_node(mesh, (0.0, params.radii[2], 0.0))
    bcs = [symmetry("start", 1), symmetry("end", 1), fix("bottom", 2), fix(np.array([pin]), 0)]
    E0 = np.full(mesh.n_cells, float(params.E_endoderm))
    law = params.material
    base = solid_problem(mesh, material_law(E0, params.nu, law), bcs, frames=frames)
    metrics = tube_metrics(mesh, params.radii, LAYERS, station=params.station * params.length, axis=2, lateral=0)
    setup = regional_setup(mesh, base, lambda E, nu: material_law(E, nu, law), SIDE_GROUPS,
                           {"lR": ("left", "right"), "lh": ("left", "right"), "lz": ("left", "right"),
                            "E": ("endoderm", "mesoderm"), "nu": ("all",)},
                           params=params, metrics=metrics, pin_node=pin, scenario=sc)
    values = {**{k: np.float64(v) for k, v in stretch_theta(sc.lambdas, "left").items()},
              **{k: np.float64(1.0) for k in stretch_theta((1, 1, 1), "right")},
              "endoderm:E": np.float64(params.E_endoderm), "mesoderm:E": np.float64(params.E_mesoderm),
              "all:nu": np.float64(params.nu)}
    return Stomach3D(values=values, setup=setup, opts=opts, policy=policy)
