"""jaxmorph: differentiable morphoelasticity in JAX.

Importing the package switches JAX to double precision (``jax_enable_x64``): growth problems at
finite strain and the relative residuals of 1e-10 that the verification asks for need float64.
That is all an import changes in the process. :func:`configure` turns on what a long run wants
(the ``jaxmorph`` command calls it): JAX's persistent compilation cache in
``~/.cache/jaxmorph/xla`` (:mod:`jaxmorph.compilation_cache`; ``JAXMORPH_CACHE_DIR`` moves it,
``=off`` leaves it off), glibc's mmap threshold fixed at 4 MiB so that large freed blocks go back
to the system (:mod:`jaxmorph.malloc`; ``JAXMORPH_MMAP_THRESHOLD=off`` leaves malloc alone), and
the linear solver that ``Auto()`` picks in this process.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

from jaxmorph.mesh import Mesh  # noqa: E402
from jaxmorph.settings import configure  # noqa: E402

__all__ = ["Mesh", "Model", "configure", "models", "__version__"]

_LAZY = {"Model": ("jaxmorph.model", "Model"), "models": ("jaxmorph.models", None)}


def __getattr__(name):
    # the model layer on first use: ``import jaxmorph`` stays light (no scenario is imported)
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        m = importlib.import_module(mod)
        return m if attr is None else getattr(m, attr)
    raise AttributeError(f"module 'jaxmorph' has no attribute {name!r}")
