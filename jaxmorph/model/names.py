"""Parameter names ``<group>:<quantity>`` and what each quantity may take.

A *group* is a named set of cell regions (``left``, ``endoderm``, or a region by its own name such
as ``endoderm_left``); a *quantity* is a growth stretch ratio in the local frame (``lR``, ``lh``,
``lz``), a material parameter (``E``, ``nu``) or a model's own number (the lung's ``beta``, ``k``,
``D``, which have no group). Spellings users type are accepted as aliases (``λR``, ``lr``,
``lambda_z``, ``Nu``); :func:`canonical_quantity` maps them to the one name.
"""

from __future__ import annotations

import math
import re
from typing import Iterable, Sequence

import numpy as np

from jaxmorph.errors import ParameterError

__all__ = ["STRETCHES", "MATERIAL", "DOMAINS", "canonical_quantity", "split_name", "parse_names",
           "parse_assignments", "domain_text", "in_domain", "check_value"]

#: the growth stretch ratios along the local frame (e_R, e_h, e_z): radial, hoop, axial
STRETCHES = ("lR", "lh", "lz")
MATERIAL = ("E", "nu")

#: quantity -> open interval (lo, hi) of admissible values
DOMAINS: dict[str, tuple[float, float]] = {
    "lR": (0.0, math.inf), "lh": (0.0, math.inf), "lz": (0.0, math.inf),
    "E": (0.0, math.inf), "nu": (-1.0, 0.5),
    "beta": (-math.inf, math.inf), "k": (0.0, math.inf), "D": (0.0, math.inf),
}

_ALIASES = {}
for _c, _keys in {"lR": ("lr", "λr", "lambdar", "lambda_r"), "lh": ("lh", "λh", "lambdah", "lambda_h"),
                  "lz": ("lz", "λz", "lambdaz", "lambda_z"), "E": ("e", "young"), "nu": ("nu", "ν", "poisson"),
                  "beta": ("beta", "β"), "k": ("k",), "D": ("d",)}.items():
    for _k in _keys:
        _ALIASES[_k] = _c


def canonical_quantity(text: str) -> str:
    """The canonical spelling of a quantity (``λz`` → ``lz``); an unknown one is returned as given."""
    t = text.strip()
    return _ALIASES.get(t.replace("_", "").lower(), _ALIASES.get(t.lower(), t))


def split_name(name: str) -> tuple[str | None, str]:
    """``"left:lz"`` → ``("left", "lz")``; ``"beta"`` → ``(None, "beta")`` (quantity canonical)."""
    if not isinstance(name, str) or not name.strip():
        raise ParameterError(f"a parameter name must be a non-empty string, got {name!r}")
    if name.count(":") > 1:
        raise ParameterError(f"parameter name {name!r}: expected GROUP:QUANTITY or QUANTITY")
    if ":" in name:
        g, q = (s.strip() for s in name.split(":"))
        if not g or not q:
            raise ParameterError(f"parameter name {name!r}: expected GROUP:QUANTITY with both parts")
        return g, canonical_quantity(q)
    return None, canonical_quantity(name)


def parse_names(spec: str | Sequence[str]) -> list[str]:
    """A list of parameter names from ``"left:lR,lh,lz"`` (a bare stretch after a grouped name
    takes its group; a bare ``E`` or ``nu`` is the model's short name), ``"left:lz;right:lz"`` or a sequence of names. Names are returned as
    written (group and quantity stripped, the quantity canonical); the model checks them."""
    parts = list(spec) if not isinstance(spec, str) else [p for chunk in spec.split(";") for p in chunk.split(",")]
    out, group = [], None
    for raw in parts:
        raw = raw.strip()
        if not raw:
            continue
        g, q = split_name(raw)
        if g is not None:
            group = g
            out.append(f"{g}:{q}")
        elif group is not None and q in STRETCHES:
            out.append(f"{group}:{q}")
        else:
            out.append(q)
    if not out:
        raise ParameterError(f"no parameter names in {spec!r}")
    return out


_NAME = re.compile(r"\s*([^=,;\s][^=,;]*?)\s*=\s*")


def parse_assignments(spec: str | Iterable[str]) -> dict[str, float]:
    """``"right:lz=1.05,left:lz=1/1.2"`` (or several such strings) → {name: value}. Values go
    through the strict number parser (decimals, ``a/b``, ``sqrt(x)``; never evaluated)."""
    from jaxmorph.io.parse import parse_number

    texts = [spec] if isinstance(spec, str) else list(spec)
    out: dict[str, float] = {}
    for text in texts:
        for part in filter(None, (p.strip() for p in re.split(r"[;,](?![^()]*\))", text))):
            m = _NAME.match(part)
            if m is None:
                raise ParameterError(f"{part!r}: expected NAME=VALUE (e.g. right:lz=1.05)")
            g, q = split_name(m.group(1))
            name = q if g is None else f"{g}:{q}"
            if name in out:
                raise ParameterError(f"{name} is given twice in {text!r}")
            out[name] = parse_number(part[m.end():], what=name)
    return out


def domain_text(quantity: str) -> str:
    lo, hi = DOMAINS.get(quantity, (-math.inf, math.inf))
    if lo == 0 and hi == math.inf:
        return "finite and > 0"
    if math.isinf(lo) and math.isinf(hi):
        return "finite"
    return f"in ({lo:g}, {hi:g})"


def in_domain(quantity: str, value) -> bool:
    """Every entry of ``value`` finite and inside the quantity's open interval."""
    lo, hi = DOMAINS.get(quantity, (-math.inf, math.inf))
    v = np.asarray(value, dtype=float)
    return bool(np.all(np.isfinite(v)) and np.all(v > lo) and np.all(v < hi))


def check_value(name: str, quantity: str, value) -> None:
    """ParameterError naming ``name`` and its domain if an entry of a concrete ``value`` lies outside."""
    lo, hi = DOMAINS.get(quantity, (-math.inf, math.inf))
    v = np.asarray(value, dtype=float).ravel()
    bad = v[~(np.isfinite(v) & (v > lo) & (v < hi))]
    if bad.size:
        many = f" ({bad.size} of {v.size} entries)" if v.size > 1 else ""
        raise ParameterError(f"parameter {name}: must be {domain_text(quantity)}, got {bad[0]:g}{many}")
