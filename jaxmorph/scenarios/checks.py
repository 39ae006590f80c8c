"""Parameter checks shared by the scenario runners (before any mesh is built)."""

from __future__ import annotations

import math
from typing import Iterable

from jaxmorph.errors import ParameterError

MATERIALS = ("neo-hookean", "nearly-incompressible")


def check_positive_fields(prefix: str, params, names: Iterable[str]) -> None:
    """Each named field of ``params`` a finite number > 0 (ParameterError naming the field)."""
    for name in names:
        v = getattr(params, name)
        try:
            ok = math.isfinite(float(v)) and float(v) > 0 and not isinstance(v, bool)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError(f"{prefix}: {name} must be a finite number > 0, got {v!r}")


def check_material(prefix: str, nu, material: str) -> None:
    """-1 < ν < 0.5 and a known material law."""
    from jaxmorph.materials.base import check_poisson

    try:
        check_poisson(float(nu))
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{prefix}: nu = {nu!r}: {exc}") from None
    if material not in MATERIALS:
        raise ParameterError(f"{prefix}: unknown material {material!r}; use 'neo-hookean' or 'nearly-incompressible'")
