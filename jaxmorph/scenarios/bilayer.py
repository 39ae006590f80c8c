"""A small demonstration model (fast, for tests and examples): a growing bilayer strip.

The plane-strain strip [0, 1] × [0, 0.1] (mm) has two layers, ``lower`` (y < 0.05) and
``upper``, each a region and a group of its own (``all`` is both). Growth acts in the frame
(e_R, e_h, e_z) = (y, x, z): ``lower:lh`` lengthens the lower layer along the strip, which curls it
upwards. Held by symmetry at x = 0 (u_x = 0) and u_y = 0 at the origin.

Parameters (defaults): ``lower:lR``, ``lower:lh`` (1.1), ``lower:lz``, ``upper:lR``, ``upper:lh``,
``upper:lz`` (1), ``lower:E``, ``upper:E`` (1, any unit), ``all:nu`` (0.3).
Measures: ``tip_deflection``, ``tip_extension`` (the tip's mid-thickness node, mm) and
``thickness_ratio`` (lower over upper layer thickness at midspan).
"""

from __future__ import annotations

import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.materials import NeoHookean
from jaxmorph.mesh import Mesh, rectangle
from jaxmorph.model import RegionalSolid, regional_setup
from jaxmorph.solid import solid_problem
from jaxmorph.solve import Continuation, NewtonOptions

__all__ = ["Bilayer2D", "bilayer2d"]


class Bilayer2D(RegionalSolid):
    """The bilayer strip (module docstring); build with :func:`bilayer2d`."""

    @property
    def default_group(self) -> str:
        return "lower"

    @property
    def surface_facets(self):
        """The strip's free edges (top, bottom and right)."""
        m = self.setup.mesh
        return np.concatenate([m.facet_set(s) for s in ("top", "bottom", "right")]), m.facet_type

    @property
    def symmetry_planes(self) -> tuple:
        """The left edge x = 0 (held by symmetry): the strip is one half of a symmetric one."""
        return (((0.0, 0.0), (1.0, 0.0)),)

    def measures(self, theta, u) -> dict:
        import jax.numpy as jnp

        x = self.deformed(theta, u)
        tip = self.setup.tip
        a, b, c = self.setup.mid
        return dict(tip_deflection=x[tip, 1] - 0.05, tip_extension=x[tip, 0] - 1.0,
                    thickness_ratio=jnp.linalg.norm(x[b] - x[a]) / jnp.linalg.norm(x[c] - x[b]))


def bilayer2d(n: int = 12, lower=(1.0, 1.1, 1.0), opts: NewtonOptions = NewtonOptions(),
              policy: Continuation = Continuation()) -> Bilayer2D:
    """The bilayer strip on ``n`` × 2 squares (tri6), the lower layer grown by ``lower`` =
    (λR, λh, λz) by default."""
    m = rectangle(n, 2, (1.0, 0.1), "tri6")
    yc = m.points[m.cells[:, :3], 1].mean(axis=1)
    mesh = Mesh(m.points, m.cells, m.cell_type, regions={"lower": np.flatnonzero(yc < 0.05),
                                                         "upper": np.flatnonzero(yc >= 0.05)}, facets=m.facets)
    frame = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns e_R = y, e_h = x, e_z
    base = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3),
                         [symmetry("left", 0), fix(np.array([nearest_node(mesh, (0, 0))]), 1)], frames=frame)
    setup = regional_setup(mesh, base, NeoHookean.from_E_nu, {"all": ("lower", "upper")},
                           {q: ("lower", "upper") for q in ("lR", "lh", "lz", "E")} | {"nu": ("all",)},
                           tip=nearest_node(mesh, (1.0, 0.05)), mid=[nearest_node(mesh, (0.5, y)) for y in (0.0, 0.05, 0.1)])
    values = {f"lower:{q}": np.float64(v) for q, v in zip(("lR", "lh", "lz"), lower)}
    values |= {f"upper:{q}": np.float64(1.0) for q in ("lR", "lh", "lz")}
    values |= {"lower:E": np.float64(1.0), "upper:E": np.float64(1.0), "all:nu": np.float64(0.3)}
    return Bilayer2D(values=values, setup=setup, opts=opts, policy=policy)
