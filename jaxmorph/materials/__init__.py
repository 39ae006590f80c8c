"""Strain energies W(A) per unit grown volume; see :mod:`jaxmorph.materials.laws`."""

from jaxmorph.materials.base import Material, lame_from_E_nu
from jaxmorph.materials.laws import (Fung, LinearElastic, MooneyRivlin, NearlyIncompressibleNeoHookean,
                                     NeoHookean)

__all__ = ["Material", "lame_from_E_nu", "NeoHookean", "NearlyIncompressibleNeoHookean",
           "MooneyRivlin", "Fung", "LinearElastic"]
