"""Chapter 3 of the thesis: verification against exact answers.

Each case returns a list of records ``{case, quantity, value, expected, rel_error, tol, passed}``.
Exact cases (homogeneous growth gives an affine deformation the elements represent exactly, and
the strip-to-arc case's stress-free arc) are checked at relative error ≤ 1e-10; mesh-dependent
quantities are checked for convergence under refinement.
"""

from __future__ import annotations

import math

import numpy as np

from jaxmorph.constraints import fix, nearest_node, symmetry
from jaxmorph.elements import element_geometry
from jaxmorph.materials import LinearElastic, NeoHookean
from jaxmorph.mesh import cylinder, rectangle, unit_square
from jaxmorph.metrics.geometry import deformed_volume, fit_circle
from jaxmorph.solid import solid_problem
from jaxmorph.solve import NewtonOptions, solve

#: the exact cases check nodes to 1e-10 relative: the solver must be converged well below that
#: (its default stops at a residual of 1e-10 × the full-growth load, which leaves ~1e-10 in u)
EXACT = NewtonOptions(rtol=1e-12)

EXACT_TOL = 1e-10


def record(case: str, quantity: str, value, expected, tol=EXACT_TOL, absolute=False) -> dict:
    """One verification row; ``tol=None`` marks a reported (not asserted) quantity."""
    value, expected = float(value), float(expected)
    err = abs(value - expected) if (absolute or expected == 0) else abs(value - expected) / abs(expected)
    passed = True if tol is None else bool(err <= tol)
    return dict(case=case, quantity=quantity, value=value, expected=expected, rel_error=err, tol=tol,
                passed=passed)


def _extent(x):
    return np.ptp(x, axis=0)


# -- Tables 3.1 / 3.2: the unit square -------------------------------------------------------
def square_growth(levels=(2, 4, 8), cell_types=("tri3", "tri6"), nus=(0.0, 0.3, 0.45, 0.49),
                  growths=((2.0, 0.5), (2.0, 1.0)), opts=EXACT) -> list[dict]:
    """Unit square with symmetry on x=0 and y=0 under homogeneous growth diag(gx, gy).

    The exact answer is the affine map x = G X: width gx, height gy, area gx·gy, for every ν and
    every mesh (the thesis's diag(2, 0.5): a 2 × 0.5 rectangle of conserved area).
    """
    out = []
    for gx, gy in growths:
        for ct in cell_types:
            for n in levels:
                mesh = unit_square(n, ct)
                for nu in nus:
                    mat = NeoHookean.from_E_nu(1.0, nu)
                    p = solid_problem(mesh, mat, [symmetry("left", 0), symmetry("bottom", 1)],
                                      stretches=[gx, gy, 1.0])
                    r = solve(p, opts=opts)
                    x = mesh.points + r.u
                    case = f"square G=diag({gx:g},{gy:g}) {ct} n={n} nu={nu:g}"
                    w, h = _extent(x)
                    out += [record(case, "width", w, gx), record(case, "height", h, gy),
                            record(case, "area", deformed_volume(mesh, r.u), gx * gy),
                            record(case, "max nodal error", np.abs(x - mesh.points * [gx, gy]).max(), 0.0)]
    return out


# -- Table 3.3: linear versus hyperelastic ---------------------------------------------------
def linear_vs_hyperelastic(strains=(0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0), n=4, angle_deg=30.0,
                           opts=EXACT) -> list[dict]:
    """Orthotropic growth (1 + ε along a direction at ``angle_deg``, 1 across) of the unit square,
    pinned at the origin and held against rotation (u_y = 0 at (1, 0)).

    Exact: x = R G X, the rotation R keeping the bottom edge horizontal. The hyperelastic model
    reproduces it to round-off at every strain; the small-strain model cannot rotate and its
    error grows with ε (reported; asserted only to be increasing). The thesis's linear model
    stopped converging above 30 % strain; a quadratic energy always converges in one step here.
    """
    mesh = unit_square(n, "tri3")
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    Q = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    bcs = [fix(np.array([nearest_node(mesh, (0.0, 0.0))])),
           fix(np.array([nearest_node(mesh, (1.0, 0.0))]), 1)]
    out, lin_err = [], []
    for eps in strains:
        G = Q @ np.diag([1 + eps, 1.0, 1.0]) @ Q.T
        g1 = G[:2, 0]
        phi = -math.atan2(g1[1], g1[0])
        R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        exact = mesh.points @ (R @ G[:2, :2]).T
        for name, mat in (("hyperelastic", NeoHookean.from_E_nu(1.0, 0.3)), ("linear", LinearElastic.from_E_nu(1.0, 0.3))):
            p = solid_problem(mesh, mat, bcs, stretches=[1 + eps, 1.0, 1.0], frames=Q)
            r = solve(p, opts=opts)
            x = mesh.points + r.u
            err = np.abs(x - exact).max()
            case = f"linear vs hyperelastic strain={eps:g} {name}"
            tol = EXACT_TOL if name == "hyperelastic" else None
            out += [record(case, "max nodal error", err, 0.0, tol),
                    record(case, "area", deformed_volume(mesh, r.u), 1 + eps, tol),
                    record(case, "bottom edge length", np.linalg.norm(x[nearest_node(mesh, (1.0, 0.0))] - x[nearest_node(mesh, (0.0, 0.0))]),
                           np.linalg.norm(g1), tol)]
            if name == "linear":
                lin_err.append(err)
    inc = bool(np.all(np.diff(lin_err) > 0))
    out.append(dict(case="linear vs hyperelastic", quantity="linear error increases with strain",
                    value=float(lin_err[-1]), expected=0.0, rel_error=float(lin_err[-1]), tol=None, passed=inc))
    return out


# -- Figure 2.2: the solid cylinder ----------------------------------------------------------
def cylinder_growth(cell_types=("tet4", "tet10"), n_radial=4, n_axial=4, nu=0.3, opts=EXACT) -> list[dict]:
    """Cylinder R = 1, H = 2, diag(G) = (1, 1, 2), u_z = 0 on the bottom, rigid motion removed by
    pinning the bottom centre (u_x = u_y = 0) and u_y at (R, 0, 0). Exact: x = (X, Y, 2Z), the
    volume doubles (to round-off: the discrete volume is compared with its own reference)."""
    out = []
    for ct in cell_types:
        mesh = cylinder(radius=1.0, height=2.0, n_radial=n_radial, n_axial=n_axial, cell_type=ct)
        bcs = [fix("bottom", 2), fix(np.array([nearest_node(mesh, (0, 0, 0))]), (0, 1)),
               fix(np.array([nearest_node(mesh, (1, 0, 0))]), 1)]
        p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, nu), bcs, stretches=[1.0, 1.0, 2.0])
        r = solve(p, opts=opts)
        V0 = deformed_volume(mesh, np.zeros_like(r.u))
        case = f"cylinder diag(G)=(1,1,2) {ct} dofs={mesh.n_points * 3}"
        x = mesh.points + r.u
        out += [record(case, "volume ratio", float(deformed_volume(mesh, r.u)) / float(V0), 2.0),
                record(case, "height", np.ptp(x[:, 2]), 4.0),
                record(case, "max nodal error", np.abs(x - mesh.points * [1, 1, 2]).max(), 0.0)]
    return out


# -- non-homogeneous growth: a strip curls into an exact arc ---------------------------------
def strip_arc_problem(n_along: int, n_thick: int, cell_type="tri6", L=1.0, H=0.1, lam0=1.0,
                      kappa=math.pi, nu=0.3):
    """Strip [0, L] × [0, H] with axial growth λx = λ0 + a ζ, ζ = 2y/H − 1 ∈ [−1, 1].

    With a = κ λ0 H / 2 the grown metric is flat and the stress-free shape is an arc of curvature
    κ, midline length λ0 L and unchanged thickness, for any W (SHELL.md). Symmetry on x = 0 and the
    midpoint of that edge pinned vertically.
    """
    mesh = rectangle(n_along, n_thick, (L, H), cell_type)
    a = kappa * lam0 * H / 2
    geo = element_geometry(mesh)
    zeta = 2 * geo.xq[..., 1] / H - 1
    lam = np.stack([lam0 + a * zeta, np.ones_like(zeta), np.ones_like(zeta)], axis=-1)
    bcs = [symmetry("left", 0), fix(np.array([nearest_node(mesh, (0.0, H / 2))]), 1)]
    p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, nu), bcs, stretches=lam)

    R0 = 1 / kappa
    X, Y = mesh.points[:, 0], mesh.points[:, 1]
    theta = lam0 * X / R0
    r = R0 + (Y - H / 2)
    centre = np.array([0.0, H / 2 - R0])
    exact = centre + np.stack([r * np.sin(theta), r * np.cos(theta)], axis=1)
    return mesh, p, exact


def strip_arc(levels=((8, 1), (16, 2), (32, 4)), cell_types=("tri6",), L=1.0, H=0.1, opts=EXACT) -> list[dict]:
    """Curvature and nodal error of the strip-to-arc case under refinement; the finest tri6
    level's curvature error must be < 1e-3 and the error must fall at each refinement."""
    out = []
    for ct in cell_types:
        errs = []
        for level, (na, nt) in enumerate(levels):
            mesh, p, exact = strip_arc_problem(na, nt, ct, L=L, H=H)
            r = solve(p, opts=opts, steps=4)
            x = mesh.points + r.u
            mid = np.isclose(mesh.points[:, 1], H / 2)
            _, radius = fit_circle(x[mid])
            err = np.abs(x - exact).max() / L
            errs.append(err)
            case = f"strip arc kappa=pi {ct} {na}x{nt}"
            finest = level == len(levels) - 1  # only the finest level's curvature is asserted
            out += [record(case, "midline curvature", 1 / radius, math.pi, tol=1e-3 if finest else None),
                    record(case, "max nodal error / L", err, 0.0, tol=None),
                    record(case, "Newton iterations", r.iterations, 0, tol=None, absolute=True)]
        rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        out.append(dict(case=f"strip arc kappa=pi {ct}", quantity="error falls under refinement (observed orders)",
                        value=float(rates.min()), expected=0.0, rel_error=float(errs[-1]), tol=None,
                        passed=bool(np.all(rates > 0.5)), orders=rates.tolist()))
    return out


ALL_CASES = {
    "square": square_growth,
    "linear_vs_hyperelastic": linear_vs_hyperelastic,
    "cylinder": cylinder_growth,
    "strip_arc": strip_arc,
}
