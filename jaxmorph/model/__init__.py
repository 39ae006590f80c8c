"""The model layer: :class:`Model`, the one forward-model type every study stands on (fits,
sensitivities, sweeps, the CLI runners), and :class:`RegionalSolid`, a solid whose growth and
material are set per named group of regions. The thesis's experiments are Models
(:mod:`jaxmorph.models` lists their constructors); names are :mod:`.names`."""

from jaxmorph.model.base import Model, Setup, check_known, positive
from jaxmorph.model.names import (DOMAINS, MATERIAL, STRETCHES, canonical_quantity, parse_assignments,
                                  parse_names, split_name)
from jaxmorph.model.regional import RegionalSolid, regional_setup

__all__ = ["Model", "Setup", "RegionalSolid", "regional_setup", "check_known", "positive", "DOMAINS", "MATERIAL",
           "STRETCHES", "canonical_quantity", "parse_assignments", "parse_names", "split_name"]
