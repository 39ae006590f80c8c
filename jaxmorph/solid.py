"""The continuum morphoelastic energy over triangles (plane strain or plane stress) and tetrahedra.

``Π(u; θ) = Σ_e Σ_q w_q det(J0) · det(G) · W(F G⁻¹)``, ``F = I + ∂u/∂X``. In 2D, plane strain
sets F₃₃ = 1; plane stress takes at each point the F₃₃ = λ₃ that minimises the energy density
(σ₃₃ = 0, :mod:`jaxmorph.materials.plane`), Π then being per unit reference *thickness*.
A :class:`SolidProblem` holds everything the energy needs as a pytree (arrays are leaves, so
``jax.grad``/``vmap`` over material or growth parameters compose); the solver in
:mod:`jaxmorph.solve` only sees ``energy``, ``hessian_values`` and the pattern.
"""

from __future__ import annotations

from typing import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxmorph.arrays import broadcast_device, device_array, is_traced
from jaxmorph.constraints import Constraints, Dirichlet, build_constraints
from jaxmorph.elements import element_geometry
from jaxmorph.errors import ParameterError
from jaxmorph.growth import Growth, cartesian_frames
from jaxmorph.materials import Material, per_cell
from jaxmorph.materials.plane import plane_stress_energy, plane_stress_log_stretch
from jaxmorph.mesh import Mesh, check_mesh
from jaxmorph.solve.assembly import reduced_pattern
from jaxmorph.element_problem import ElementProblem


def _lift(Hd: Float[Array, "Q d d"]) -> Float[Array, "Q 3 3"]:
    """Embed a 2D displacement gradient in 3D (plane strain) — identity on 3D input."""
    d = Hd.shape[-1]
    if d == 3:
        return Hd
    return jnp.zeros(Hd.shape[:-2] + (3, 3), Hd.dtype).at[..., :d, :d].set(Hd)


def deformation_gradient(ue: Float[Array, "k d"], dNdX: Float[Array, "Q k d"]) -> Float[Array, "Q 3 3"]:
    """F = I + Σ_a u_a ⊗ ∇N_a at each quadrature point, lifted to 3×3."""
    return jnp.eye(3) + _lift(jnp.einsum("ai,qaj->qij", ue, dNdX))


#: the 2D readings of the out-of-plane direction
PLANES = ("strain", "stress")


def point_deformation_gradients(ue: Float[Array, "k d"], dNdX: Float[Array, "Q k d"], mat: Material,
                                Ginv: Float[Array, "Q 3 3"], detG: Float[Array, " Q"],
                                plane: str = "strain") -> Float[Array, "Q 3 3"]:
    """The full 3×3 F at the quadrature points of one cell: :func:`deformation_gradient`, with
    F₃₃ the plane-stress stretch λ₃ (σ₃₃ = 0) when ``plane == "stress"`` in 2D."""
    F = deformation_gradient(ue, dNdX)
    if plane == "strain" or ue.shape[-1] == 3:
        return F
    lam3 = jnp.exp(jax.vmap(plane_stress_log_stretch, in_axes=(0, 0, 0, None))(F[:, :2, :2], Ginv, detG, mat))
    return F.at[:, 2, 2].set(lam3)


def _density(plane: str, d: int):
    """ψ(F_d, G⁻¹, det G, material) per unit reference volume as a function of the in-plane block
    F_d (d×d) of F: plane strain/3D embed it with F₃₃ = 1 (2D), plane stress minimises over F₃₃."""
    if plane == "stress" and d == 2:
        return plane_stress_energy
    return lambda Fd, Gi, dG, mat: mat.reference_energy(jnp.eye(3) + _lift(Fd - jnp.eye(d)), Gi, dG)


def _per_point(name: str, value, E: int, Q: int, tail: tuple) -> jnp.ndarray:
    """``value`` of shape tail, (E,)+tail or (E, Q)+tail broadcast to (E, Q)+tail; else an error."""
    shape = np.shape(value)
    shapes = [tail, (E,) + tail, (E, Q) + tail]
    if shape == tail:
        return broadcast_device(value, (E, Q) + tail)
    if shape == (E,) + tail:
        a = value if is_traced(value) else np.asarray(value, np.float64)
        return broadcast_device(a[:, None], (E, Q) + tail)
    if shape == (E, Q) + tail:
        return device_array(value, np.float64)
    raise ParameterError(f"{name} has shape {shape}; expected one of {shapes} "
                         f"(E = {E} cells, Q = {Q} quadrature points)")


class SolidProblem(ElementProblem):
    """A growth problem on a solid mesh, ready for the Newton solver (final).

    Build with :func:`solid_problem`. Replace parameters with ``eqx.tree_at`` or
    :meth:`with_growth` / :meth:`with_material`; the pattern and compiled solver are reused.
    The nodal unknowns are the displacements (N, dim); the shared DOF handling, assembly and
    ``with_*`` methods are :class:`~jaxmorph.element_problem.ElementProblem`'s.
    """

    points: Float[Array, "N d"]
    dNdX: Float[Array, "E Q k d"]  # physical shape-function gradients at the quadrature points
    wdet: Float[Array, "E Q"]  # quadrature weight × det J0: reference volume per point
    dim: int = eqx.field(static=True)
    plane: str = eqx.field(static=True, default="strain")  # 2D: "strain" (F₃₃ = 1) or "stress" (σ₃₃ = 0)

    @property
    def dofs_per_node(self) -> int:
        return self.dim

    def _nodal_state(self, u_free, t):
        return self.full_displacement(u_free, t)

    def _material_field(self, material):
        return per_cell(material, self.cells.shape[0])

    def _stretch_field(self, stretches):
        return device_array(stretches, np.float64)

    # -- energy -----------------------------------------------------------------------------
    def _element_args(self, u_full, t):
        _, Ginv, detG = self.growth.at(t)
        return (u_full[self.cells], self.dNdX, self.wdet, self.material, Ginv, detG)

    def _element_energy(self, ue, dNdX, wdet, mat, Ginv, detG):
        if self.plane == "stress" and self.dim == 2:
            Fd = jnp.eye(2) + jnp.einsum("ai,qaj->qij", ue, dNdX)
            psi = jax.vmap(plane_stress_energy, in_axes=(0, 0, 0, None))(Fd, Ginv, detG, mat)
            return jnp.sum(wdet * psi)
        F = deformation_gradient(ue, dNdX)  # plane strain and 3D: unchanged code path
        psi = jax.vmap(mat.reference_energy)(F, Ginv, detG)
        return jnp.sum(wdet * psi)

    def energy(self, u_free: Float[Array, " nf"], t=1.0) -> Float[Array, ""]:
        """Total stored energy (modulus × volume units); +inf if any element is inverted."""
        return self.stored_energy(u_free, t)

    def _point_tangents(self, args):
        """Π_e depends on u_e only through F at the quadrature points, linearly, so its Hessian is
        Σ_q w_q ∇N_a · (∂²ψ/∂F²)_q · ∇N_b: autodiff of ψ in the in-plane block of F (a d²×d²
        Hessian per point) contracted with the shape-function gradients."""
        u, dN, w, mat, Gi, dG = args
        d = u.shape[-1]
        Fd = jnp.eye(d) + jnp.einsum("ai,qaj->qij", u, dN)
        # plane stress: exact, ψ_ps's λ₃ being differentiated by the implicit function theorem
        C = jax.vmap(jax.hessian(_density(self.plane, d)), in_axes=(0, 0, 0, None))(Fd, Gi, dG, mat)  # (Q,i,K,j,L)
        return C, w, dN

    def self_intersections(self, u_full) -> int:
        from jaxmorph.mesh.overlap import solid_self_intersections

        return int(len(solid_self_intersections(np.asarray(self.points), np.asarray(self.cells), np.asarray(u_full))))

    def energy_scale(self):
        """A typical energy (modulus × volume), for round-off thresholds on energy differences."""
        return jnp.mean(self.material.shear_modulus) * jnp.sum(self.wdet)

    def force_scale(self):
        """A typical nodal force (modulus × length^(dim−1)) for absolute residual floors."""
        mu = jnp.mean(self.material.shear_modulus)
        vol = jnp.sum(self.wdet)
        return mu * vol ** ((self.dim - 1) / self.dim)


def solid_problem(mesh: Mesh, material: Material, bcs: Sequence[Dirichlet] = (),
                  stretches=None, frames=None, quad_degree: int | None = None,
                  plane: str = "strain") -> SolidProblem:
    """Assemble a :class:`SolidProblem`.

    Args:
        mesh: tri3/tri6 (plane strain) or tet4/tet10 mesh.
        material: a :class:`Material`; scalar or per-cell (E,) parameters.
        bcs: Dirichlet conditions (see :mod:`jaxmorph.constraints`).
        stretches: growth stretch ratios, (3,), (E, 3) or (E, Q, 3); default no growth.
        frames: growth frames, (3, 3), (E, 3, 3) or (E, Q, 3, 3); default the global axes.
        quad_degree: quadrature degree (default: the element's).
        plane: 2D only: ``"strain"`` (F₃₃ = 1, the default) or ``"stress"`` (F₃₃ = λ₃ with
            σ₃₃ = 0 at every point: a thin free sheet; the growth's 33 stretch still applies).
    """
    if plane not in PLANES:
        raise ParameterError(f"plane must be one of {PLANES}, got {plane!r}")
    check_mesh(mesh)  # NaN points, bad indices, unreferenced points, inverted/degenerate cells
    geo = element_geometry(mesh, quad_degree)
    E, Q = geo.wdet.shape
    cons: Constraints = build_constraints(mesh, bcs)
    if cons.free.size == 0:
        raise ParameterError("every DOF is constrained: nothing to solve")
    pattern, scatter = reduced_pattern(mesh.cells, mesh.dim, cons.free, cons.n_dofs, points=mesh.points)

    stretches = _per_point("stretches", np.ones(3) if stretches is None else stretches, E, Q, (3,))
    frames = cartesian_frames(E, Q) if frames is None else _per_point("frames", frames, E, Q, (3, 3))
    growth = Growth(frames=frames, stretches=stretches)

    return SolidProblem(
        points=device_array(mesh.points), cells=device_array(mesh.cells), dNdX=device_array(geo.dNdX),
        wdet=device_array(geo.wdet), material=per_cell(material, E), growth=growth,
        free=device_array(cons.free), fixed=device_array(cons.fixed),
        fixed_values=device_array(cons.fixed_values), scatter=device_array(scatter), pattern=pattern,
        dim=mesh.dim, n_points=mesh.n_points, plane=plane)
