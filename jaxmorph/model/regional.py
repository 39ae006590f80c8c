"""A solid over named regions whose growth and material are set per group of regions.

:class:`RegionalSolid` is the shape of every solid scenario (the 3D stomach tube, the 2D section,
the bilayer strip) and of a user's own tagged mesh (:func:`jaxmorph.models.from_mesh`). Its
parameters are ``<group>:<quantity>``: the stretch ratios ``lR``, ``lh``, ``lz`` of the growth
``G = Q diag(λR, λh, λz) Qᵀ`` in each cell's local frame Q, and the moduli ``E`` (Pa), ``nu``.

*Primary* groups (e.g. ``left``/``right`` for growth, ``endoderm``/``mesoderm`` for E) partition
the regions they cover, one default each. Any other group a model knows — another grouping, or a
single region — may be given in ``theta`` too, and then overrides the primary value on its cells;
of two overrides on one cell the more specific (fewer cells) wins, and two overrides of equal
size that share cells are refused. A value is a scalar or one value per cell of its group (cells
in increasing index order): a growth or stiffness *field*.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import array_module, device_array, is_traced
from jaxmorph.errors import ParameterError
from jaxmorph.model.base import Model, Setup
from jaxmorph.model.names import MATERIAL, STRETCHES, split_name

__all__ = ["RegionalSolid", "regional_setup"]

#: the value of a quantity on cells that no group of it covers (no growth)
_UNCOVERED = {"lR": 1.0, "lh": 1.0, "lz": 1.0}


def regional_setup(mesh, base, law, groups: Mapping[str, Sequence[str]], primary: Mapping[str, Sequence[str]],
                   **parts) -> Setup:
    """The set-up of a :class:`RegionalSolid`.

    Args:
        mesh: the reference mesh (its regions name the cells).
        base: the solid problem at no growth (frames, constraints; its material is replaced).
        law: ``(E (E,), nu (E,), xp) -> Material``.
        groups: group name → region names; every region is also a group of its own.
        primary: quantity → the groups whose values are the model's parameters for it (disjoint).
        parts: anything else the measures need (metric operators, node sets).
    """
    regions = [r for r in mesh.regions]
    groups = {**{r: (r,) for r in regions}, **{g: tuple(rs) for g, rs in groups.items()}}
    cells = {}
    for g, rs in groups.items():
        bad = [r for r in rs if r not in mesh.regions]
        if bad:
            raise ParameterError(f"group {g!r} names unknown regions {bad}; the mesh has {regions}")
        cells[g] = np.unique(np.concatenate([np.asarray(mesh.region(r)) for r in rs])) if rs else np.zeros(0, int)
    for q, gs in primary.items():
        owner = -np.ones(mesh.n_cells, int)
        for i, g in enumerate(gs):
            if g not in groups:
                raise ParameterError(f"primary group {g!r} of {q} is not a group of the model")
            if np.any(owner[cells[g]] >= 0):
                raise ParameterError(f"primary groups of {q} overlap: {g!r} and {gs[owner[cells[g]].max()]!r}")
            owner[cells[g]] = i
        if q in MATERIAL and np.any(owner < 0):
            raise ParameterError(f"every cell needs a value of {q}: {int(np.sum(owner < 0))} cells are in no "
                                 f"group of {list(gs)}")
    return Setup(mesh=mesh, base=base, law=law, groups=groups, cells=cells, primary={q: tuple(g) for q, g in
                                                                                      primary.items()}, **parts)


class RegionalSolid(Model):
    """Abstract: a solid whose parameters are growth stretches and moduli per group of regions
    (module docstring). Subclasses (final) implement :meth:`measures`."""

    @property
    def names(self) -> tuple[str, ...]:
        memo = self.setup.memo
        key = ("names", tuple(self.values))  # models that share a set-up may differ in their defaults
        if key not in memo:
            extra = [f"{g}:{q}" for q in STRETCHES + MATERIAL for g in self.setup.groups
                     if f"{g}:{q}" not in self.values]
            memo[key] = tuple(self.values) + tuple(extra)
        return memo[key]

    def field_size(self, name: str) -> int | None:
        g, _ = split_name(name)
        return int(self.setup.cells[g].size) if g in self.setup.cells else None

    def _implied(self, name: str, theta: Mapping):
        g, q = split_name(name)
        v = np.asarray(self.cell_values(theta)[q])[self.setup.cells[g]]
        return np.float64(v.flat[0]) if np.all(v == v.flat[0]) else v

    @property
    def mesh(self):
        return self.setup.mesh

    def _plan(self, keys) -> dict:
        """quantity → [(name, cells)] in the order they are written (later wins)."""
        memo = self.setup.memo
        key = ("plan", frozenset(keys))
        if key in memo:
            return memo[key]
        prim = {f"{g}:{q}" for q, gs in self.setup.primary.items() for g in gs}
        plan = {}
        for q in STRETCHES + MATERIAL:
            entries = [(k, self.setup.cells[split_name(k)[0]]) for k in keys if split_name(k)[1] == q
                       and split_name(k)[0] is not None]
            entries.sort(key=lambda e: (e[0] not in prim, -e[1].size))
            over = [e for e in entries if e[0] not in prim]
            for i, (a, ca) in enumerate(over):
                for b, cb in over[i + 1:]:
                    if ca.size == cb.size and np.intersect1d(ca, cb).size:
                        raise ParameterError(f"{a} and {b} both set {q} on {np.intersect1d(ca, cb).size} cells; "
                                             f"give one of them, or a region of its own")
            plan[q] = entries
        memo[key] = plan
        return plan

    def point_size(self, name: str) -> int | None:
        """Growth stretches may be given per quadrature point: (cells of the group, Q)."""
        return int(self.setup.base.wdet.shape[1]) if split_name(name)[1] in STRETCHES else None

    def cell_values(self, theta: Mapping) -> dict:
        """quantity → per-cell values (E,) of a complete ``theta`` (numpy where concrete); a
        stretch given per quadrature point anywhere makes its quantity's values (E, Q)."""
        E = self.setup.mesh.n_cells
        xp = array_module(*theta.values())
        out = {}
        for q, entries in self._plan(tuple(theta)).items():
            per_point = any(np.ndim(theta[name]) == 2 for name, _ in entries)
            shape = (E, int(self.setup.base.wdet.shape[1])) if per_point else (E,)
            v = xp.full(shape, _UNCOVERED.get(q, np.nan))
            for name, cells in entries:
                val = theta[name]
                if per_point and np.ndim(val) == 1:
                    val = val[:, None]  # one value per cell, on each of its points
                if xp is jnp:
                    v = v.at[cells].set(val)
                else:
                    v[cells] = val
            out[q] = v
        return out

    def problem(self, theta: Mapping | None = None):
        th = self.complete(theta)
        v = self.cell_values(th)
        base = self.setup.base
        xp = jnp if is_traced(*th.values()) else np
        E, Q = base.wdet.shape
        lam = xp.stack([xp.broadcast_to(v[q][:, None] if v[q].ndim == 1 else v[q], (E, Q)) for q in STRETCHES],
                       axis=-1)
        mat = self.setup.law(v["E"], v["nu"])
        return base.with_material(mat).with_stretches(lam if xp is jnp else device_array(np.ascontiguousarray(lam)))

    def deformed(self, theta: Mapping, u):
        """Deformed nodal coordinates (N, dim) of the equilibrium free DOFs ``u``."""
        return jnp.asarray(self.setup.base.points) + self.setup.base.full_displacement(u)
