"""jaxmorph: differentiable morphoelasticity in JAX.

Importing the package switches JAX to double precision (``jax_enable_x64``): growth problems at
finite strain and the relative residuals of 1e-10 that the verification asks for need float64.
It also turns on JAX's persistent compilation cache in ``~/.cache/jaxmorph/xla`` (see
:mod:`jaxmorph.compilation_cache`; ``JAXMORPH_CACHE_DIR`` moves it, ``=off`` leaves it off), and
on glibc fixes malloc's mmap threshold at 4 MiB so that large freed blocks go back to the system
(:mod:`jaxmorph.malloc`; ``JAXMORPH_MMAP_THRESHOLD=off`` leaves malloc alone).
"""

from jaxmorph import malloc as _malloc

_malloc.enable_default()  # before the large allocations of set-up and solve

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from jaxmorph import compilation_cache as _cc  # noqa: E402

_cc.enable_default()  # the persistent compilation cache (JAXMORPH_CACHE_DIR=off: not used)

__version__ = "0.1.0"

from jaxmorph.mesh import Mesh  # noqa: E402

__all__ = ["Mesh", "Model", "models", "__version__"]

_LAZY = {"Model": ("jaxmorph.model", "Model"), "models": ("jaxmorph.models", None)}


def __getattr__(name):
    # the model layer on first use: ``import jaxmorph`` stays light (no scenario is imported)
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        m = importlib.import_module(mod)
        return m if attr is None else getattr(m, attr)
    raise AttributeError(f"module 'jaxmorph' has no attribute {name!r}")
