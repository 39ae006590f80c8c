"""A user's own geometry as a Model: a tagged mesh file, its regions' material and growth, frames
and boundary conditions (:func:`from_mesh`), or all of it in a TOML model file
(:func:`load_model_file`, for ``jaxmorph solve model.toml`` and ``--model model.toml``).

Model file (paths relative to the file; every key is checked, an error names the key)::

    [mesh]
    file = "tube.msh"                 # any meshio format with cell regions and facet sets
    [material]                        # defaults of every cell: all:E, all:nu
    law = "neo-hookean"               # or "nearly-incompressible"
    E = 100.0
    nu = 0.45
    [groups]                          # named sets of regions, besides each region and "all"
    left = ["endoderm_left", "mesoderm_left"]
    [regions.endoderm_left]           # a region's own defaults (override "all")
    growth = [0.8333, 1.0, 1.2]       # lR, lh, lz in the local frame
    E = 100.0
    [frames]                          # the local frame (e_R, e_h, e_z)
    kind = "cylindrical"              # "cartesian" (global axes), "cylindrical" (axis, origin)
    axis = [0.0, 0.0, 1.0]
    origin = [0.0, 0.0, 0.0]
    [[bc]]                            # Dirichlet conditions on tagged facets or nodes
    facets = "bottom"                 # or point = [x, y, z] (the nearest node)
    components = [2]                  # fixed displacement components (default all)
    value = 0.0
    [[symmetry]]                      # planes the mesh is cut along by symmetry (shape targets of
    origin = [0.0, 0.0, 0.0]          # the whole organ are compared with the mirrored surface)
    normal = [0.0, 1.0, 0.0]

Measures: ``volume_ratio`` (deformed over reference volume) and ``volume_ratio_<region>``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from jaxmorph.arrays import device_array
from jaxmorph.constraints import fix, nearest_node
from jaxmorph.elements import element_geometry
from jaxmorph.elements.linalg3 import det3
from jaxmorph.errors import ParameterError
from jaxmorph.io.confined import input_file, referenced_file
from jaxmorph.growth import cylindrical_frames
from jaxmorph.mesh import Mesh, read_mesh
from jaxmorph.model import RegionalSolid, regional_setup
from jaxmorph.scenarios.stomach.model import material_law
from jaxmorph.solid import solid_problem
from jaxmorph.solve import Continuation, NewtonOptions

__all__ = ["UserModel", "from_mesh", "load_model_file"]


class UserModel(RegionalSolid):
    """A Model of a user's tagged mesh (module docstring); build with :func:`from_mesh`."""

    @property
    def default_group(self) -> str:
        return "all"

    @property
    def surface_facets(self):
        """The ``outer`` facet set if the mesh has one, else every boundary facet."""
        m = self.setup.mesh
        if "outer" in m.facets:
            return m.facet_set("outer"), m.facet_type
        from jaxmorph.mesh import boundary_facets

        return boundary_facets(m.cells, m.cell_type)[0], m.facet_type

    @property
    def symmetry_planes(self) -> tuple:
        return self.setup.symmetry_planes

    def measures(self, theta, u) -> dict:
        s = self.setup
        x = self.deformed(theta, u)
        F = jnp.einsum("eaj,eqak->eqjk", x[s.cells_dev], s.dNdX) if s.dim == 3 else None
        J = det3(F) if F is not None else _det2(jnp.einsum("eaj,eqak->eqjk", x[s.cells_dev], s.dNdX))
        vol = jnp.sum(s.wdet * J, axis=1)  # (E,)
        out = dict(volume_ratio=jnp.sum(vol) / s.ref_volume.sum())
        for r, cells in s.region_cells.items():
            out[f"volume_ratio_{r}"] = jnp.sum(vol[cells]) / s.ref_volume[cells].sum()
        return out


def _det2(F):
    return F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]


def _frames(mesh, frames: Mapping | None, xq):
    spec = dict(frames or {})
    kind = spec.pop("kind", "cartesian")
    if kind == "cartesian":
        if spec:
            raise ParameterError(f"frames: unknown keys {sorted(spec)} for kind 'cartesian'")
        return None
    if kind == "cylindrical":
        axis = spec.pop("axis", (0.0, 0.0, 1.0))
        origin = spec.pop("origin", (0.0, 0.0, 0.0))
        if spec:
            raise ParameterError(f"frames: unknown keys {sorted(spec)} for kind 'cylindrical' (axis, origin)")
        a = np.asarray(axis, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
            raise ParameterError(f"frames.axis must be three finite numbers, not all 0; got {axis!r}")
        o = np.asarray(origin, float)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ParameterError(f"frames.origin must be three finite numbers, got {origin!r}")
        return cylindrical_frames(xq, tuple(o), tuple(a / np.linalg.norm(a)))
    raise ParameterError(f"frames.kind must be 'cartesian' or 'cylindrical', got {kind!r}")


def _plane(dim: int, i: int, spec: Mapping):
    spec = dict(spec)
    bad = sorted(set(spec) - {"origin", "normal"})
    if bad or "normal" not in spec:
        raise ParameterError(f"symmetry[{i}]: give normal = [...] and optionally origin = [...] (unknown keys {bad})")
    o = np.asarray(spec.get("origin", [0.0] * dim), dtype=float)
    n = np.asarray(spec["normal"], dtype=float)
    if o.shape != (dim,) or n.shape != (dim,) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(n))) \
            or np.linalg.norm(n) == 0:
        raise ParameterError(f"symmetry[{i}]: origin and normal must be {dim} finite numbers (normal not 0), "
                             f"got {spec!r}")
    return tuple(o.tolist()), tuple((n / np.linalg.norm(n)).tolist())


def _bc(mesh, i: int, spec: Mapping):
    spec = dict(spec)
    where = [k for k in ("facets", "point") if k in spec]
    if len(where) != 1:
        raise ParameterError(f"bc[{i}]: give exactly one of 'facets' (a facet set) or 'point' ([x, y, z])")
    comps = spec.pop("components", None)
    value = spec.pop("value", 0.0)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ParameterError(f"bc[{i}].value must be a finite number, got {value!r}")
    if comps is not None:
        if not (isinstance(comps, list) and comps and all(isinstance(c, int) and not isinstance(c, bool)
                                                          and 0 <= c < mesh.dim for c in comps)):
            raise ParameterError(f"bc[{i}].components must be a list of integers in 0..{mesh.dim - 1}, got {comps!r}")
    if "facets" in spec:
        name = spec.pop("facets")
        if not isinstance(name, str) or name not in mesh.facets:
            raise ParameterError(f"bc[{i}].facets: unknown facet set {name!r}; the mesh has {sorted(mesh.facets)}")
        target = name
    else:
        p = np.asarray(spec.pop("point"), float)
        if p.shape != (mesh.dim,) or not np.all(np.isfinite(p)):
            raise ParameterError(f"bc[{i}].point must be {mesh.dim} finite numbers")
        target = np.array([nearest_node(mesh, p)])
    if spec:
        raise ParameterError(f"bc[{i}]: unknown keys {sorted(spec)} (facets | point, components, value)")
    return fix(target, comps, float(value))


_REGION_KEYS = ("growth", "E", "nu")


def from_mesh(mesh: Mesh | str | Path, material: Mapping | None = None, regions: Mapping | None = None,
              groups: Mapping[str, Sequence[str]] | None = None, frames: Mapping | None = None,
              bcs: Sequence[Mapping] = (), opts: NewtonOptions = NewtonOptions(),
              policy: Continuation = Continuation(), symmetry: Sequence[Mapping] = ()) -> UserModel:
    """A Model of a tagged mesh (a :class:`~jaxmorph.mesh.Mesh` or a mesh file).

    Args:
        material: ``{law, E, nu}``: every cell's defaults (``all:E``, ``all:nu``; E = 1, ν = 0.3).
        regions: region → ``{growth: [lR, lh, lz], E, nu}``, its own defaults.
        groups: group → region names (each region and ``all`` are groups already).
        frames: ``{kind: cartesian | cylindrical, axis, origin}``.
        bcs: ``{facets | point, components, value}`` Dirichlet conditions.
        symmetry: ``{origin, normal}`` planes the mesh is cut along by symmetry (a shape target
            of the whole organ is compared with the surface mirrored across them).
    """
    mesh = read_mesh(mesh) if isinstance(mesh, (str, Path)) else mesh
    mat = dict(material or {})
    law = mat.pop("law", "neo-hookean")
    E, nu = mat.pop("E", 1.0), mat.pop("nu", 0.3)
    if mat:
        raise ParameterError(f"material: unknown keys {sorted(mat)} (law, E, nu)")
    material_law(np.ones(1), 0.3, law)  # an unknown law fails here, naming it
    if not mesh.regions:
        mesh = Mesh(mesh.points, mesh.cells, mesh.cell_type, {"body": np.arange(mesh.n_cells)}, mesh.facets, mesh.units)
    geo = element_geometry(mesh)
    fr = _frames(mesh, frames, geo.xq)
    conds = [_bc(mesh, i, b) for i, b in enumerate(bcs)]
    base = solid_problem(mesh, material_law(np.full(mesh.n_cells, 1.0), 0.3, law), conds, frames=fr)
    vgeo = element_geometry(mesh, 4)
    ref = np.sum(vgeo.wdet, axis=1)
    values = {"all:lR": 1.0, "all:lh": 1.0, "all:lz": 1.0, "all:E": E, "all:nu": nu}
    for r, spec in (regions or {}).items():
        if r not in mesh.regions:
            raise ParameterError(f"regions.{r}: unknown region; the mesh has {sorted(mesh.regions)}")
        spec = dict(spec)
        bad = sorted(set(spec) - set(_REGION_KEYS))
        if bad:
            raise ParameterError(f"regions.{r}: unknown keys {bad} (growth, E, nu)")
        if "growth" in spec:
            g = spec.pop("growth")
            if not (isinstance(g, (list, tuple)) and len(g) == 3):
                raise ParameterError(f"regions.{r}.growth must be three stretch ratios [lR, lh, lz], got {g!r}")
            values |= {f"{r}:{q}": v for q, v in zip(("lR", "lh", "lz"), g)}
        values |= {f"{r}:{q}": v for q, v in spec.items()}
    region_cells = {r: device_array(np.asarray(mesh.region(r))) for r in mesh.regions}
    planes = tuple(_plane(mesh.dim, i, p) for i, p in enumerate(symmetry))
    setup = regional_setup(mesh, base, lambda E_, nu_: material_law(E_, nu_, law),
                           {"all": tuple(mesh.regions), **{g: tuple(rs) for g, rs in (groups or {}).items()}},
                           {q: ("all",) for q in ("lR", "lh", "lz", "E", "nu")},
                           dim=mesh.dim, dNdX=device_array(vgeo.dNdX), wdet=device_array(vgeo.wdet),
                           cells_dev=device_array(mesh.cells), ref_volume=ref, region_cells=region_cells,
                           symmetry_planes=planes)
    model = UserModel(values={k: np.float64(0.0) for k in ("all:lR",)}, setup=setup, opts=opts, policy=policy)
    # values through complete(): each name and value checked against the model's domains
    full = model.complete({k: v for k, v in values.items()})
    return UserModel(values={k: np.asarray(v) for k, v in full.items()}, setup=setup, opts=opts, policy=policy)


def load_model_file(path) -> UserModel:
    """A :class:`UserModel` from a TOML model file (module docstring)."""
    from jaxmorph.errors import JaxmorphError

    p = input_file(path, "model file")
    try:
        spec = tomllib.loads(p.read_text())
    except UnicodeDecodeError:
        raise ParameterError(f"model file {p}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"model file {p}: {exc}") from None
    known = ("mesh", "material", "groups", "regions", "frames", "bc", "symmetry")
    bad = sorted(set(spec) - set(known))
    if bad:
        raise ParameterError(f"model file {p}: unknown tables {bad}; known: {', '.join(known)}")
    mesh = dict(spec.get("mesh", {}))
    f = mesh.pop("file", None)
    if not isinstance(f, str) or mesh:
        raise ParameterError(f"model file {p}: [mesh] needs file = \"...\" (relative to the model file) and "
                             f"nothing else")
    mfile = referenced_file(p, f, "mesh.file", prefix=f"model file {p}")  # inside the model file's folder, a regular file
    try:
        return from_mesh(mfile, spec.get("material"), spec.get("regions"), spec.get("groups"), spec.get("frames"),
                         spec.get("bc", []), symmetry=spec.get("symmetry", []))
    except JaxmorphError as exc:
        raise type(exc)(f"model file {p}: {exc}") from None
