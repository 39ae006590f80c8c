"""The lung-bud chain as a Model (transport → flux → growth → thick shell), differentiable in
every parameter: the growth law's ``beta``, the pleural production ``k`` (concentration·µm/s),
the mesenchyme's diffusivity ``D`` (µm²/s), and the epithelium's ``epithelium:E`` (Pa) and
``epithelium:nu``. Defaults are those of the :class:`~.model.LungParams` given.

Measures: ``tip_extension`` (µm), ``aspect_change`` (relative change of the top-view aspect
ratio) and ``tip_flux`` (the flux at the tip, in units of k)."""

from __future__ import annotations

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.materials import NeoHookean
from jaxmorph.model import Model, Setup
from jaxmorph.scenarios.lung.model import LungModel, LungParams
from jaxmorph.solve import NewtonOptions

__all__ = ["Lung", "lung"]

_NAMES = ("beta", "k", "D", "epithelium:E", "epithelium:nu")


class Lung(Model):
    """The lung-bud Model (module docstring); build with :func:`lung`. ``setup.lung`` is the
    :class:`~.model.LungModel` (meshes, transport operator, shell problem)."""

    @property
    def names(self) -> tuple[str, ...]:
        return _NAMES

    @property
    def lung(self) -> LungModel:
        return self.setup.lung

    def problem(self, theta=None):
        th = self.complete(theta)
        lm = self.setup.lung
        lam = lm.stretches(lm.flux(th["D"], th["k"]), th["beta"])
        mat = NeoHookean.from_E_nu(th["epithelium:E"], th["epithelium:nu"])
        return lm.base_problem.with_material(mat).with_stretches(lam)

    def measures(self, theta, u) -> dict:
        lm = self.setup.lung
        q = lm.flux(theta["D"], theta["k"])
        return dict(tip_extension=lm.tip_extension(u), aspect_change=lm.aspect_change(u),
                    tip_flux=q[lm.pole] / theta["k"])


def lung(params: LungParams | None = None, opts: NewtonOptions = NewtonOptions(), **kw) -> Lung:
    """The lung Model of ``params`` (default ``LungParams(**kw)``: case, L, Φ via ``geometry``,
    ``resolution``, ``beta``, ...)."""
    if params is None:
        params = LungParams(**kw)
    elif kw:
        raise ParameterError("lung: give either params or keyword arguments, not both")
    lm = LungModel(params)
    values = {"beta": np.float64(params.beta), "k": np.float64(params.k), "D": np.float64(params.D),
              "epithelium:E": np.float64(params.E), "epithelium:nu": np.float64(params.nu)}
    return Lung(values=values, setup=Setup(lung=lm), opts=opts, policy=lm.policy)
