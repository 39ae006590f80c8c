"""The vector an optimiser sees over any named parameters of a Model.

Each parameter (a scalar or an array: one value per cell of its group) is mapped to unbounded
coordinates by its domain (:meth:`jaxmorph.model.Model.domain`): ``log`` for positive quantities
(stretch ratios, moduli, diffusivities: a symmetric scale for growth and shrinkage), a logistic
map for bounded ones (``nu`` in (-1, 0.5)), none for unbounded ones (the lung's ``beta``).
Optionally:

* ``volume_conserving``: ``λR λh λz = 1`` in each group whose stretches are fitted (cell
  rearrangement without mitosis) — the last fitted component of the group is eliminated, the
  group's other components keep the model's values;
* ``bounds = (lo, hi)`` on every positive parameter: ``log v = a + (b − a)·sigmoid(w)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.model import STRETCHES, check_known, parse_names, split_name

__all__ = ["ParameterVector", "parameter_vector"]


@dataclass(frozen=True)
class ParameterVector:
    """z ↔ θ for the named parameters of one model (build with :func:`parameter_vector`).

    ``names``: canonical names; ``sizes``: entries per name (1 for a scalar); ``kinds``: ``log``,
    ``logit`` or ``identity`` per name; ``domains``: (lo, hi) per name; ``eliminated``: names set
    by ``λR λh λz = 1`` (not in z); ``others``: group → fixed log-stretches of that group's
    components that are not fitted.
    """

    names: tuple[str, ...]
    sizes: tuple[int, ...]
    scalar: tuple[bool, ...]
    kinds: tuple[str, ...]
    domains: tuple[tuple[float, float], ...]
    bounds: tuple[float, float] | None = None
    eliminated: tuple[str, ...] = ()
    others: tuple = ()  # ((group, log-sum of the group's unfitted stretches), ...)

    @property
    def free(self) -> tuple[str, ...]:
        """The names whose entries are in z, in order."""
        return tuple(n for n in self.names if n not in self.eliminated)

    @property
    def size(self) -> int:
        return int(sum(s for n, s in zip(self.names, self.sizes) if n not in self.eliminated))

    @property
    def labels(self) -> list[str]:
        """One label per entry of z: the name, with ``[i]`` for array entries."""
        out = []
        for n, s, sc in zip(self.names, self.sizes, self.scalar):
            if n not in self.eliminated:
                out += [n] if sc else [f"{n}[{i}]" for i in range(s)]
        return out

    def _to_value(self, i: int, w):
        kind, (lo, hi) = self.kinds[i], self.domains[i]
        if kind == "log":
            if self.bounds is None:
                return jnp.exp(w)
            a, b = np.log(self.bounds[0]), np.log(self.bounds[1])
            return jnp.exp(a + (b - a) * jax.nn.sigmoid(w))
        if kind == "logit":
            return lo + (hi - lo) * jax.nn.sigmoid(w)
        return w

    def _from_value(self, i: int, v: np.ndarray, name: str) -> np.ndarray:
        kind, (lo, hi) = self.kinds[i], self.domains[i]
        v = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(v)) or np.any(v <= lo) or np.any(v >= hi):
            raise ParameterError(f"the start of {name} must lie in ({lo:g}, {hi:g}), got {v.ravel()[:3].tolist()}")
        if kind == "log":
            if self.bounds is None:
                return np.log(v)
            a, b = np.log(self.bounds[0]), np.log(self.bounds[1])
            s = (np.log(v) - a) / (b - a)
            if np.any((s <= 0) | (s >= 1)):
                raise ParameterError(f"the start of {name} ({v.ravel()[:3].tolist()}) lies outside the bounds "
                                     f"{self.bounds}")
            return np.log(s / (1 - s))
        if kind == "logit":
            s = (v - lo) / (hi - lo)
            return np.log(s / (1 - s))
        return v

    def theta(self, z) -> dict:
        """θ (name → value, () or (n,)) of the vector z; differentiable."""
        z = jnp.asarray(z, jnp.float64)
        out, k = {}, 0
        for i, (n, s, sc) in enumerate(zip(self.names, self.sizes, self.scalar)):
            if n in self.eliminated:
                continue
            w = z[k] if sc else z[k:k + s]
            k += s
            out[n] = self._to_value(i, w)
        fixed = dict(self.others)
        for n in self.eliminated:
            g, _ = split_name(n)
            logs = [jnp.log(out[m]) for m in self.free if split_name(m)[0] == g and split_name(m)[1] in STRETCHES]
            out[n] = jnp.exp(-(sum(logs) + fixed.get(g, 0.0)))
        return out

    def z_from(self, values: Mapping) -> jax.Array:
        """The z giving ``values`` (name → value; every free name needed)."""
        zs = []
        for i, (n, s) in enumerate(zip(self.names, self.sizes)):
            if n in self.eliminated:
                continue
            if n not in values:
                raise ParameterError(f"no start value for {n}")
            v = np.broadcast_to(np.asarray(values[n], dtype=float), () if self.scalar[i] else (s,))
            zs.append(np.atleast_1d(self._from_value(i, v, n)))
        return jnp.asarray(np.concatenate(zs) if zs else np.zeros(0))

    def flat(self, theta: Mapping) -> jax.Array:
        """Every name's value in one vector (the eliminated ones included), in ``names`` order."""
        return jnp.concatenate([jnp.atleast_1d(jnp.asarray(theta[n])) for n in self.names])

    def flat_labels(self) -> list[str]:
        out = []
        for n, s, sc in zip(self.names, self.sizes, self.scalar):
            out += [n] if sc else [f"{n}[{i}]" for i in range(s)]
        return out


def parameter_vector(model, names: str | Sequence[str], volume_conserving: bool = False,
                     bounds: tuple[float, float] | None = None, arrays: Mapping[str, int] | None = None,
                     values: Mapping | None = None) -> ParameterVector:
    """The :class:`ParameterVector` of ``names`` (a spec such as ``"left:lR,lh,lz"`` or a list)
    of ``model``. ``arrays``: name → number of values for a name fitted as a per-cell field
    (default: the shape of its default). ``values``: the model's values of unfitted stretches for
    ``volume_conserving`` (default the model's defaults)."""
    canon = check_known(model, parse_names(names))
    arrays = {model.canonical(k): int(v) for k, v in (arrays or {}).items()}
    if bounds is not None and not (0 < bounds[0] < bounds[1] < np.inf):
        raise ParameterError(f"bounds must satisfy 0 < lo < hi, got {bounds}")
    sizes, scalar, kinds, doms = [], [], [], []
    defaults = model.parameters
    for n in canon:
        shape = np.shape(defaults.get(n, 0.0))
        size = arrays.get(n, int(np.prod(shape)) if shape else 1)
        sizes.append(size)
        scalar.append(n not in arrays and shape == ())
        lo, hi = model.domain(n)
        doms.append((lo, hi))
        kinds.append("log" if lo == 0 and hi == np.inf else "logit" if np.isfinite(lo) and np.isfinite(hi)
                     else "identity" if not (np.isfinite(lo) or np.isfinite(hi)) else "log")
    elim, others = [], []
    if volume_conserving:
        groups = {}
        for n in canon:
            g, q = split_name(n)
            if q in STRETCHES:
                groups.setdefault(g, []).append(n)
        if not groups:
            raise ParameterError("volume_conserving needs fitted stretch ratios (lR, lh, lz)")
        for g, ns in groups.items():
            if len(ns) < 2:
                raise ParameterError(f"volume-conserving group {g!r} needs at least two fitted components")
            if any(not scalar[canon.index(n)] for n in ns):
                raise ParameterError(f"volume-conserving group {g!r}: per-cell stretch fields are not supported")
            elim.append(ns[-1])
            rest = [f"{g}:{q}" for q in STRETCHES if f"{g}:{q}" not in ns]
            others.append((g, float(sum(np.log(float(model.value(r, values or {}))) for r in rest))))
    return ParameterVector(tuple(canon), tuple(sizes), tuple(scalar), tuple(kinds), tuple(doms),
                           tuple(bounds) if bounds is not None else None, tuple(elim), tuple(others))
