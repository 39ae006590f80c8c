"""Parameterisations of growth stretch ratios for fitting.

Stretch ratios live in log space (always positive, and a symmetric scale for growth and
shrinkage). Optionally:
* ``volume_conserving``: ``λR λh λz = 1`` (cell rearrangement without mitosis) — the last free
  component is eliminated as minus the sum of the other logs;
* bounds ``[lo, hi]`` on every λ, through a smooth map ``log λ = a + (b − a)·sigmoid(w)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError

COMPONENTS = ("lR", "lh", "lz")
_ALIASES = {"lr": "lR", "λr": "lR", "lambdar": "lR", "lh": "lh", "λh": "lh", "lambdah": "lh",
            "lz": "lz", "λz": "lz", "lambdaz": "lz"}


def _component(name: str) -> str:
    key = name.strip().replace("_", "").lower()
    if key not in _ALIASES:
        raise ParameterError(f"unknown stretch component {name!r}; use lR, lh, lz (or λR, λh, λz)")
    return _ALIASES[key]


@dataclass(frozen=True)
class StretchParams:
    """Which stretch ratios of which groups (e.g. sides/layers) are free.

    ``free``: group -> tuple of free components (subset of lR, lh, lz); the others stay at
    ``fixed`` (default 1). ``z`` is the unconstrained vector the optimiser sees.
    """

    free: dict = field(default_factory=lambda: {"left": COMPONENTS})
    fixed: dict = field(default_factory=dict)
    volume_conserving: bool = False
    bounds: tuple[float, float] | None = None

    def __post_init__(self):
        for g, comps in self.free.items():
            if len(set(comps)) != len(comps):
                raise ParameterError(f"group {g!r} lists a component twice: {comps}")
            if self.volume_conserving and len(comps) < 2:
                raise ParameterError(f"volume-conserving group {g!r} needs at least two free components")
        if self.bounds is not None:
            lo, hi = self.bounds
            if not (0 < lo < hi):
                raise ParameterError(f"stretch bounds must satisfy 0 < lo < hi, got {self.bounds}")

    @property
    def names(self) -> list[str]:
        """Names of the entries of z (the eliminated component of a volume-conserving group is
        not one of them)."""
        out = []
        for g, comps in self.free.items():
            kept = comps[:-1] if self.volume_conserving else comps
            out += [f"{g}:{c}" for c in kept]
        return out

    @property
    def size(self) -> int:
        return len(self.names)

    def _log_from_z(self, zi):
        if self.bounds is None:
            return zi
        a, b = np.log(self.bounds[0]), np.log(self.bounds[1])
        return a + (b - a) * jax.nn.sigmoid(zi)

    def _z_from_log(self, li):
        if self.bounds is None:
            return li
        a, b = np.log(self.bounds[0]), np.log(self.bounds[1])
        s = (li - a) / (b - a)
        if np.any((np.asarray(s) <= 0) | (np.asarray(s) >= 1)):
            raise ParameterError(f"initial stretch outside the bounds {self.bounds}")
        return jnp.log(s / (1 - s))

    def stretches(self, z) -> dict[str, jax.Array]:
        """Per-group (λR, λh, λz) from z; differentiable."""
        z = jnp.asarray(z, jnp.float64)
        out, i = {}, 0
        for g, comps in self.free.items():
            base = jnp.log(jnp.asarray(self.fixed.get(g, (1.0, 1.0, 1.0)), jnp.float64))
            n = len(comps) - 1 if self.volume_conserving else len(comps)
            logs = self._log_from_z(z[i:i + n])
            i += n
            lg = base
            for c, v in zip(comps, logs):
                lg = lg.at[COMPONENTS.index(c)].set(v)
            if self.volume_conserving:
                last = COMPONENTS.index(comps[-1])
                others = jnp.sum(lg) - lg[last]
                lg = lg.at[last].set(-others)
            out[g] = jnp.exp(lg)
        return out

    def z_from(self, stretches: dict) -> jax.Array:
        """The z giving ``stretches`` (group -> triple); inverse of :meth:`stretches`."""
        zs = []
        for g, comps in self.free.items():
            lam = np.asarray(stretches.get(g, (1.0, 1.0, 1.0)), dtype=float)
            if np.any(~(lam > 0)):
                raise ParameterError(f"group {g!r}: stretch ratios must be > 0, got {lam.tolist()}")
            kept = comps[:-1] if self.volume_conserving else comps
            zs += [self._z_from_log(np.log(lam[COMPONENTS.index(c)])) for c in kept]
        return jnp.asarray(np.array(zs, dtype=float))


def parse_param_spec(spec: str, volume_conserving: bool = False, bounds=None) -> StretchParams:
    """``"left:lR,lh,lz"`` or ``"left:lz;right:lR"`` → :class:`StretchParams`."""
    free = {}
    for part in filter(None, (p.strip() for p in spec.split(";"))):
        if ":" not in part:
            raise ParameterError(f"parameter spec {part!r} must look like GROUP:COMP[,COMP...]")
        g, comps = part.split(":", 1)
        free[g.strip()] = tuple(_component(c) for c in comps.split(",") if c.strip())
    if not free:
        raise ParameterError("empty parameter spec")
    return StretchParams(free=free, volume_conserving=volume_conserving, bounds=bounds)
