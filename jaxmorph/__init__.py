"""jaxmorph: differentiable morphoelasticity in JAX.

Importing the package switches JAX to double precision (``jax_enable_x64``): growth problems at
finite strain and the relative residuals of 1e-10 that the verification asks for need float64.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

from jaxmorph.mesh import Mesh  # noqa: E402

__all__ = ["Mesh", "__version__"]
