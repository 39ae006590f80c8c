"""Material laws: strain energies W(A) per unit grown volume of the elastic deformation A = F G⁻¹.

:mod:`~jaxmorph.materials.base` holds the interface (:class:`Material`, :class:`Hyperelastic`) and
per-cell parameter broadcasting; :mod:`~jaxmorph.materials.laws` the laws (neo-Hookean, Mooney–Rivlin,
Fung, linear elasticity with an eigenstrain).
"""

from jaxmorph.materials.base import Hyperelastic, Material, lame_from_E_nu, per_cell
from jaxmorph.materials.laws import (Fung, LinearElastic, MooneyRivlin, NearlyIncompressibleNeoHookean,
                                     NeoHookean)

__all__ = ["Material", "Hyperelastic", "per_cell", "lame_from_E_nu", "NeoHookean", "NearlyIncompressibleNeoHookean",
           "MooneyRivlin", "Fung", "LinearElastic"]
