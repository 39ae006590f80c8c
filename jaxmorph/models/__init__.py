"""Constructors of every Model: the thesis's experiments and a user's own mesh.

* :func:`stomach3d` — the 3D half tube of chapter 4 (:mod:`jaxmorph.scenarios.stomach.model`);
* :func:`stomach2d` — the 2D section of chapter 4 (:mod:`jaxmorph.scenarios.stomach.section2d`);
* :func:`bilayer2d` — a small growing bilayer strip (:mod:`jaxmorph.scenarios.bilayer`);
* :func:`lung` — the lung-bud chain of chapter 5 (:mod:`jaxmorph.scenarios.lung.forward`);
* :func:`from_mesh`, :func:`load_model_file` — a tagged mesh file, in Python or as a TOML model file.

:func:`build` makes one by name (the CLI's ``--model``: a name above, or a ``.toml`` file).
"""

from __future__ import annotations

from pathlib import Path

from jaxmorph.errors import ParameterError
from jaxmorph.model import Model
from jaxmorph.models.user import UserModel, from_mesh, load_model_file
from jaxmorph.scenarios.bilayer import bilayer2d
from jaxmorph.scenarios.lung.forward import lung
from jaxmorph.scenarios.stomach.model import stomach3d

__all__ = ["Model", "UserModel", "build", "bilayer2d", "from_mesh", "load_model_file", "lung", "stomach2d",
           "stomach3d", "NAMES"]


def stomach2d(resolution: str = "coarse", params=None, **kw) -> Model:
    """The 2D section's Model (``Stomach2DParams(resolution=..., **kw)`` unless ``params``)."""
    from jaxmorph.scenarios.stomach.params import Stomach2DParams, validate_params2d
    from jaxmorph.scenarios.stomach.section2d import Stomach2DModel

    params = Stomach2DParams(resolution=resolution, **kw) if params is None else params
    validate_params2d(params)
    return Stomach2DModel(params).forward


#: the models :func:`build` knows by name, and the options each takes
NAMES = {"stomach3d": ("resolution", "scenario"), "stomach2d": ("resolution",), "bilayer2d": ("n",),
         "lung": ("resolution",)}


def build(name: str, **options) -> Model:
    """The model called ``name`` (one of :data:`NAMES`, or a path to a ``.toml`` model file) with
    ``options`` (those it takes; ``None`` values are left out)."""
    options = {k: v for k, v in options.items() if v is not None}
    if str(name).endswith(".toml"):
        if options:
            raise ParameterError(f"a model file takes no options (got {sorted(options)})")
        return load_model_file(Path(name))
    if name not in NAMES:
        raise ParameterError(f"unknown model {name!r}; known: {', '.join(NAMES)}, or a model file (.toml)")
    bad = sorted(set(options) - set(NAMES[name]))
    if bad:
        raise ParameterError(f"model {name} takes no option {', '.join(bad)} (it takes {', '.join(NAMES[name])})")
    return {"stomach3d": stomach3d, "stomach2d": stomach2d, "bilayer2d": bilayer2d, "lung": lung}[name](**options)
