"""Growth tensors G = Q diag(λ) Qᵀ from stretch ratios in local orthonormal frames
(:mod:`.tensor`), and the frames that need no solve: Cartesian and cylindrical (:mod:`.frames`).
Frames from a Laplace solve sit above transport, in :mod:`jaxmorph.transport.laplace_frames`."""

from jaxmorph.growth.tensor import Growth, growth_tensor, stretches_by_region
from jaxmorph.growth.frames import cartesian_frames, cylindrical_frames

__all__ = ["Growth", "growth_tensor", "stretches_by_region", "cartesian_frames", "cylindrical_frames"]
