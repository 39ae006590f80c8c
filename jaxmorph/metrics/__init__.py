"""Shape metrics of deformed meshes (differentiable JAX functions where used in fits)."""

from jaxmorph.metrics.geometry import deformed_volume, fit_circle

__all__ = ["deformed_volume", "fit_circle"]
