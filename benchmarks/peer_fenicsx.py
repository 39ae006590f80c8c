#!/usr/bin/env python3
"""FEniCSx (dolfinx 0.5.x) peer benchmark: the same growth problems on the same meshes as jaxmorph.

Run with Debian's interpreter (``/usr/bin/python3``), which sees Debian's ``python3-dolfinx``::

    apt-get update && apt-get install -y python3-dolfinx libopenblas0-pthread
    /usr/bin/python3 benchmarks/peer_fenicsx.py --make-box 24 24 24 1 1 1 --mesh-out /tmp/cube.npz
    /usr/bin/python3 benchmarks/peer_fenicsx.py --mesh /tmp/cube.npz --problem cube --out cube.json

Mesh input (``--mesh FILE.npz``): ``points`` (N, 3) float64 and ``cells`` (E, 4) tet4 or (E, 10)
tet10, both in VTK node order (tet10: vertices, then edge midpoints 01, 12, 20, 03, 13, 23).
tet10 cells are permuted to dolfinx's order with ``dolfinx.cpp.io.perm_vtk`` and solved with a
P2 coordinate element and a vector P2 Lagrange space; tet4 with P1.

Energy (identical to jaxmorph's ``NeoHookean`` with a multiplicative growth split)::

    F = I + grad u,  A = F G^-1,  J_A = det A
    W(A) = mu/2 (tr(A^T A) - 3) - mu ln J_A + Lambda/2 (ln J_A)^2
    Pi(u) = integral over the reference body of det(G) W(F G^-1)
    mu = E / (2 (1 + nu)),  Lambda = E nu / ((1 + nu)(1 - 2 nu)),  E = 1, nu = 0.3

Residual = ufl.derivative(Pi, u, v); Jacobian = ufl.derivative(residual, u, du). Quadrature degree
defaults to jaxmorph's element default (1 for P1 - exact, the integrand is constant per cell -
and 2 for P2); UFL's automatic estimate for the log terms would be much higher.

Problems:
  cube  unit cube, G = diag(2, 0.5, 1); u_x = 0 on x = 0, u_y = 0 on y = 0, u_z = 0 on z = 0.
        Exact solution x = (2X, 0.5Y, Z); the max nodal error is reported.
  beam  [0,10]x[0,1]x[0,1]; cells with midpoint z < 0.5 grow G(t) = diag(1.2^t, 1, 1) (DG0
        indicator; --growth-path linear: 1 + 0.2 t), the others G = I; x = 0 clamped. Growth
        continuation in t from 0 to 1 starting with dt = 1/steps, each Newton solve starting from
        the previous converged solution; --continuation adaptive (default) is jaxmorph's policy
        (halve dt on failure, double after <= 5 iterations), fixed is t = k/steps.

Newton: dolfinx.nls.petsc.NewtonSolver (full Newton), max_it 50, linear solver preonly + LU
(MUMPS). Converged when ||F|| <= max(rtol ||F_0||, atol), F_0 the residual at the start of each
solve, as in jaxmorph (dolfinx 0.5's own "residual" criterion divides by the first Newton update's
norm instead, so F_0 is assembled here and handed to the solver as its atol).

Without dolfinx the script writes ``{"skipped": "..."}`` to ``--out`` and exits 0 (after first
trying to re-run itself under /usr/bin/python3, where Debian's dolfinx lives).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time

import numpy as np

E_YOUNG = 1.0
NU = 0.3
MU = E_YOUNG / (2.0 * (1.0 + NU))
LMBDA = E_YOUNG * NU / ((1.0 + NU) * (1.0 - 2.0 * NU))

_REEXEC_GUARD = "JAXMORPH_PEER_FENICSX_REEXEC"
_DEBIAN_PYTHON = "/usr/bin/python3"


# --------------------------------------------------------------------------------------------
# helpers usable without dolfinx
# --------------------------------------------------------------------------------------------
def write_json_atomic(path: str, data: dict) -> None:
    path = os.path.abspath(path)
    d = os.path.dirname(path) or "."
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".peer_fenicsx.", suffix=".json.tmp", dir=d)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2, sort_keys=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def rss_now_mib() -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def peak_rss_mib() -> float:
    # Linux: ru_maxrss is in KiB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def make_box(nx: int, ny: int, nz: int, Lx: float, Ly: float, Lz: float, order: int = 1):
    """Structured box, each hex split into 6 tets (Kuhn/Freudenthal split along the 0-6 diagonal).

    The split is translation invariant, hence conforming. Every tet is positively oriented.
    ``order=2`` adds shared edge midpoints and returns tet10 cells in VTK order.
    """
    xs = np.linspace(0.0, Lx, nx + 1)
    ys = np.linspace(0.0, Ly, ny + 1)
    zs = np.linspace(0.0, Lz, nz + 1)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    points = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1).astype(np.float64)

    def vid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    I, J, K = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    I, J, K = I.ravel(), J.ravel(), K.ravel()
    unit = np.eye(3, dtype=np.int64)
    perms = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    tets = []
    for p in perms:
        path = [np.zeros(3, np.int64)]
        for axis in p:
            path.append(path[-1] + unit[axis])
        verts = [vid(I + o[0], J + o[1], K + o[2]) for o in path]
        tets.append(np.stack(verts, axis=1))
    cells = np.concatenate(tets, axis=0).astype(np.int64)
    # orient positively
    v = points[cells]
    vol6 = np.einsum("ij,ij->i", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), v[:, 3] - v[:, 0])
    neg = vol6 < 0
    cells[neg] = cells[neg][:, [0, 2, 1, 3]]
    v = points[cells]
    vol6 = np.einsum("ij,ij->i", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), v[:, 3] - v[:, 0])
    assert np.all(vol6 > 0)
    if order == 1:
        return points, cells
    if order != 2:
        raise ValueError("order must be 1 or 2")
    edges_local = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]  # VTK tet10 order
    e = np.concatenate([np.sort(cells[:, [a, b]], axis=1) for a, b in edges_local], axis=0)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    mids = 0.5 * (points[uniq[:, 0]] + points[uniq[:, 1]])
    n0 = points.shape[0]
    E = cells.shape[0]
    mid_ids = (n0 + inv).reshape(len(edges_local), E).T
    return np.vstack([points, mids]), np.hstack([cells, mid_ids]).astype(np.int64)


def _versions_without_dolfinx() -> dict:
    return {"python": sys.version.split()[0], "executable": sys.executable}


def _try_reexec_debian_python(err: Exception) -> None:
    """If dolfinx is missing here but Debian's python has it, re-run this script there."""
    if os.environ.get(_REEXEC_GUARD):
        return
    if not os.path.exists(_DEBIAN_PYTHON):
        return
    try:
        if os.path.realpath(sys.executable) == os.path.realpath(_DEBIAN_PYTHON) and sys.prefix == sys.base_prefix:
            return
    except OSError:
        return
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env[_REEXEC_GUARD] = "1"
    try:
        probe = subprocess.run([_DEBIAN_PYTHON, "-c", "import dolfinx"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)
    except Exception:
        return
    if probe.returncode != 0:
        return
    print(f"peer_fenicsx: dolfinx not importable from {sys.executable} ({err}); re-running under "
          f"{_DEBIAN_PYTHON}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(_DEBIAN_PYTHON, [_DEBIAN_PYTHON, os.path.abspath(__file__)] + sys.argv[1:], env)


# --------------------------------------------------------------------------------------------
# the dolfinx solve
# --------------------------------------------------------------------------------------------
def run(args) -> dict:
    t_import0 = time.perf_counter()
    import dolfinx
    import dolfinx.cpp
    import dolfinx.fem
    import dolfinx.fem.petsc
    import dolfinx.mesh
    import dolfinx.nls.petsc
    import ufl
    from mpi4py import MPI
    from petsc4py import PETSc
    import ffcx
    import basix

    import_s = getattr(args, "import_s", 0.0) + time.perf_counter() - t_import0
    comm = MPI.COMM_WORLD
    if comm.size != 1:
        raise SystemExit("peer_fenicsx: run on one MPI rank only")

    versions = {
        "dolfinx": dolfinx.__version__,
        "dolfinx_git": getattr(dolfinx, "git_commit_hash", None),
        "petsc": ".".join(str(v) for v in PETSc.Sys.getVersion()),
        "ufl": ufl.__version__,
        "ffcx": ffcx.__version__,
        "basix": basix.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
        "executable": sys.executable,
    }

    # ---- mesh ------------------------------------------------------------------------------
    t0 = time.perf_counter()
    data = np.load(args.mesh)
    points = np.ascontiguousarray(np.asarray(data["points"], dtype=np.float64))
    cells_vtk = np.asarray(data["cells"], dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise SystemExit(f"points must be (N, 3), got {points.shape}")
    npc = cells_vtk.shape[1]
    if npc == 4:
        degree = 1
    elif npc == 10:
        degree = 2
    else:
        raise SystemExit(f"cells must be (E, 4) tet4 or (E, 10) tet10, got {cells_vtk.shape}")
    vv = points[cells_vtk[:, :4]]
    vol6 = np.einsum("ij,ij->i", np.cross(vv[:, 1] - vv[:, 0], vv[:, 2] - vv[:, 0]), vv[:, 3] - vv[:, 0])
    straight_vol = float(np.sum(np.abs(vol6)) / 6.0)
    n_inverted = int(np.sum(vol6 <= 0))
    perm = np.asarray(dolfinx.cpp.io.perm_vtk(dolfinx.mesh.CellType.tetrahedron, npc), dtype=np.int64)
    cells = np.ascontiguousarray(cells_vtk[:, perm])
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", ufl.tetrahedron, degree))
    msh = dolfinx.mesh.create_mesh(comm, cells, points, domain)
    tdim = msh.topology.dim
    n_cells = msh.topology.index_map(tdim).size_global
    mesh_s = time.perf_counter() - t0

    jit_params = {}
    cache_dir = None
    if args.cold_cache:
        cache_dir = tempfile.mkdtemp(prefix="peer_fenicsx_jit_")
        jit_params["cache_dir"] = cache_dir
    t0 = time.perf_counter()
    V = dolfinx.fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", ufl.tetrahedron, degree),
                                  jit_params=jit_params)  # = VectorFunctionSpace(msh, ("CG", degree))
    ndofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
    function_space_s = time.perf_counter() - t0

    # ---- problem ----------------------------------------------------------------------------
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    tol = 1e-8 * max(1.0, float(np.max(hi - lo)))
    bcs = []
    n_constrained = 0
    if args.problem == "cube":
        g = np.array([2.0, 0.5, 1.0])
        gdiag = [dolfinx.fem.Constant(msh, PETSc.ScalarType(gi)) for gi in g]
        growth_desc = "G = diag(2, 0.5, 1) everywhere"
        steps = 1
        for comp in range(3):
            Vc, _ = V.sub(comp).collapse()
            dofs = dolfinx.fem.locate_dofs_geometrical(
                (V.sub(comp), Vc), lambda X, c=comp: np.isclose(X[c], lo[c], atol=tol))
            zero = dolfinx.fem.Function(Vc)
            zero.x.array[:] = 0.0
            bcs.append(dolfinx.fem.dirichletbc(zero, dofs, V.sub(comp)))
            n_constrained += len(dofs[0])
        bc_desc = "u_x=0 on x=min, u_y=0 on y=min, u_z=0 on z=min"
    else:
        steps = int(args.steps)
        zmid = 0.5 * (lo[2] + hi[2])
        Q = dolfinx.fem.FunctionSpace(msh, ("DG", 0), jit_params=jit_params)
        ind = dolfinx.fem.Function(Q)
        # DG0 dofs follow the (dolfinx-local) cell index; compute cell midpoints from geometry
        xg = msh.geometry.x
        gdm = msh.geometry.dofmap
        ncl = msh.topology.index_map(tdim).size_local
        vert_geom = np.array([gdm.links(c)[:4] for c in range(ncl)], dtype=np.int64)
        cz = xg[vert_geom, 2].mean(axis=1)
        qdofs = np.array([Q.dofmap.cell_dofs(c)[0] for c in range(ncl)], dtype=np.int64)
        ind.x.array[qdofs] = (cz < zmid).astype(np.float64)
        ind.x.scatter_forward()
        n_grow_cells = int(np.sum(cz < zmid))
        s = dolfinx.fem.Constant(msh, PETSc.ScalarType(0.0))  # current growth stretch - 1
        lam_final = float(args.beam_stretch)
        if args.growth_path == "power":
            growth_stretch = lambda t: lam_final ** t  # noqa: E731  (jaxmorph: lambda^t)
            path_desc = f"G(t) = diag({lam_final:g}^t, 1, 1)"
        else:
            growth_stretch = lambda t: 1.0 + (lam_final - 1.0) * t  # noqa: E731
            path_desc = f"G(t) = diag(1 + {lam_final - 1.0:g} t, 1, 1)"
        gdiag = [1.0 + s * ind, 1.0, 1.0]
        growth_desc = (f"cells with midpoint z < {zmid:g} (DG0 indicator, {n_grow_cells} of {n_cells} "
                       f"cells): {path_desc}; others G = I; continuation in t from 0 to 1")
        fdim = tdim - 1
        facets = dolfinx.mesh.locate_entities_boundary(msh, fdim, lambda X: np.isclose(X[0], lo[0], atol=tol))
        dofs = dolfinx.fem.locate_dofs_topological(V, fdim, facets)
        u0 = dolfinx.fem.Function(V)
        u0.x.array[:] = 0.0
        bcs.append(dolfinx.fem.dirichletbc(u0, dofs))
        n_constrained = 3 * len(dofs)  # blocked (node) indices, all 3 components
        bc_desc = "u = 0 on x = min (clamped); all else traction free"

    u = dolfinx.fem.Function(V)
    u.x.array[:] = 0.0
    v = ufl.TestFunction(V)
    du = ufl.TrialFunction(V)
    I3 = ufl.Identity(3)
    F = I3 + ufl.grad(u)
    Ginv = ufl.as_matrix([[1.0 / gdiag[0], 0, 0], [0, 1.0 / gdiag[1], 0], [0, 0, 1.0 / gdiag[2]]])
    detG = gdiag[0] * gdiag[1] * gdiag[2]
    A = F * Ginv
    JA = ufl.det(A)
    lnJ = ufl.ln(JA)
    W = 0.5 * MU * (ufl.tr(A.T * A) - 3.0) - MU * lnJ + 0.5 * LMBDA * lnJ ** 2
    qdeg = args.quad_degree if args.quad_degree is not None else degree
    dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": qdeg})
    Pi = detG * W * dx
    R = ufl.derivative(Pi, u, v)
    Jform = ufl.derivative(R, u, du)

    timers = {"assemble_F_s": 0.0, "assemble_J_s": 0.0, "n_F": 0, "n_J": 0}

    class TimedProblem(dolfinx.fem.petsc.NonlinearProblem):
        def F(self, xv, b):
            t = time.perf_counter()
            super().F(xv, b)
            timers["assemble_F_s"] += time.perf_counter() - t
            timers["n_F"] += 1
            if not np.isfinite(b.norm()):
                raise _NonFinite()  # stop dolfinx iterating on NaNs up to max_it

        def J(self, xv, Amat):
            t = time.perf_counter()
            super().J(xv, Amat)
            timers["assemble_J_s"] += time.perf_counter() - t
            timers["n_J"] += 1

    t0 = time.perf_counter()
    problem = TimedProblem(R, u, bcs, J=Jform, jit_params=jit_params)
    compile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    solver = dolfinx.nls.petsc.NewtonSolver(comm, problem)
    solver.convergence_criterion = "residual"
    solver.rtol = float(args.rtol)
    if str(args.atol).lower() == "jaxmorph":
        # jaxmorph's default absolute floor: atol_scale (1e-13) * mu * volume^((dim-1)/dim)
        atol = 1e-13 * MU * straight_vol ** (2.0 / 3.0)
    else:
        atol = float(args.atol)
    solver.atol = atol
    solver.max_it = int(args.max_it)
    solver.report = bool(args.verbose)
    if args.verbose:
        import dolfinx.log
        dolfinx.log.set_log_level(dolfinx.log.LogLevel.INFO)
    solver.error_on_nonconvergence = False
    ksp = solver.krylov_solver
    opts = PETSc.Options()
    prefix = ksp.getOptionsPrefix()
    opts[f"{prefix}ksp_type"] = "preonly"
    opts[f"{prefix}pc_type"] = "lu"
    opts[f"{prefix}pc_factor_mat_solver_type"] = "mumps"
    for kv in args.petsc_opt or []:
        key, _, val = kv.partition("=")
        opts[f"{prefix}{key.lstrip('-')}"] = val
    ksp.setFromOptions()
    setup_s = time.perf_counter() - t0

    rss_before_solve = rss_now_mib()
    peak_before_solve = peak_rss_mib()

    # Convergence as jaxmorph: ||F|| <= max(rtol ||F_0||, atol), F_0 at the start of each solve.
    # dolfinx 0.5's "residual" criterion divides by ||du_1|| (the first Newton update), not by
    # ||F_0||, so we assemble F_0 ourselves, hand the solver atol_eff and set its rtol to 0.
    b0 = dolfinx.fem.petsc.create_vector(problem.L)

    def attempt(label_t):
        b0_t = time.perf_counter()
        dolfinx.fem.petsc.NonlinearProblem.F(problem, u.vector, b0)
        timers["assemble_F_s"] += time.perf_counter() - b0_t
        timers["n_F"] += 1
        r0 = float(b0.norm())
        tol_eff = max(float(args.rtol) * r0, atol)
        solver.rtol = 0.0
        solver.atol = tol_eff
        nj0 = timers["n_J"]
        status = "converged"
        try:
            n, conv = solver.solve(u)
            if not conv:
                status = "max_it"
        except _NonFinite:
            status = "non-finite residual"
        except RuntimeError as e:  # PETSc/MUMPS failure on a bad tangent
            status = f"runtime error: {e}"
        its = timers["n_J"] - nj0  # one Jacobian assembly per Newton iteration
        r_end = float(solver.b.norm()) if status == "converged" else None
        return {"t": label_t, "status": status, "newton_iterations": int(its), "r0": r0,
                "tol": tol_eff, "r_final": r_end}

    coords = V.tabulate_dof_coordinates()  # (n_nodes, 3) for the blocked space
    tip_target = np.array([hi[0], 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])])
    tip_node = int(np.argmin(np.linalg.norm(coords - tip_target, axis=1)))

    per_step = []
    t_cur = 1.0 if args.problem == "cube" else 0.0
    load_before = os.getloadavg()
    cpu0 = _cpu_s()
    t_solve0 = time.perf_counter()
    if args.problem == "cube":
        per_step.append(attempt(1.0))
        all_converged = per_step[-1]["status"] == "converged"
        t_cur = 1.0 if all_converged else 0.0
    else:
        # growth continuation, as jaxmorph.solve.newton.solve: start with dt = 1/steps; "adaptive"
        # halves dt after a failed solve (restoring the last converged u; down to min_dt) and
        # doubles it after an easy one (<= 5 iterations); "fixed" takes t = k/steps and stops at
        # the first failure.
        t_cur, dt = 0.0, 1.0 / steps
        u_prev = u.x.array.copy()
        all_converged = False
        for _ in range(int(args.max_attempts)):
            t_try = min(1.0, t_cur + dt)
            if 1.0 - t_try < 1e-12:
                t_try = 1.0
            lam = growth_stretch(t_try)
            s.value = lam - 1.0
            rec = attempt(t_try)
            rec["growth_xx"] = lam
            if rec["status"] == "converged":
                rec["tip_u"] = u.x.array[3 * tip_node: 3 * tip_node + 3].tolist()
            per_step.append(rec)
            if rec["status"] == "converged":
                t_cur = t_try
                u_prev[:] = u.x.array
                if t_cur >= 1.0 - 1e-14:
                    all_converged = True
                    break
                if args.continuation == "adaptive" and rec["newton_iterations"] <= 5:
                    dt = min(2.0 * dt, 1.0)
            else:
                u.x.array[:] = u_prev
                u.x.scatter_forward()
                if args.continuation == "fixed":
                    break
                dt *= 0.5
                if dt < float(args.min_dt):
                    break
        s.value = growth_stretch(t_cur) - 1.0
    total_it = int(sum(r["newton_iterations"] for r in per_step))
    solve_s = time.perf_counter() - t_solve0
    solve_cpu_s = _cpu_s() - cpu0
    peak_after = peak_rss_mib()
    load_after = os.getloadavg()
    if args.ksp_view:
        ksp.view()

    # final residual norm (independent check; outside the timed region)
    b = dolfinx.fem.petsc.create_vector(problem.L)
    dolfinx.fem.petsc.NonlinearProblem.F(problem, u.vector, b)  # untimed; BC rows -> 0
    final_res = float(b.norm())

    volume = float(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        dolfinx.fem.Constant(msh, PETSc.ScalarType(1.0)) * ufl.dx(domain=msh))))
    if abs(volume - straight_vol) > 1e-8 * straight_vol:
        print(f"peer_fenicsx: WARNING: dolfinx mesh volume {volume:.12g} != straight-tet volume "
              f"{straight_vol:.12g} (curved cells, or a tet10 node-ordering problem)", file=sys.stderr)
    U = u.x.array.reshape(-1, 3)[: coords.shape[0]]
    result = {
        "problem": args.problem,
        "mesh_file": os.path.abspath(args.mesh),
        "cell_type": "tet4" if degree == 1 else "tet10",
        "element": f"vector P{degree} Lagrange",
        "quadrature_degree": qdeg,
        "n_points": int(points.shape[0]),
        "n_cells": int(n_cells),
        "dofs": int(ndofs),
        "dofs_constrained": int(n_constrained),
        "mesh_volume": volume,
        "straight_tet_volume": straight_vol,
        "n_negatively_oriented_input_cells": n_inverted,
        "bbox": [lo.tolist(), hi.tolist()],
        "material": {"law": "compressible neo-Hookean, W = mu/2 (tr(A^T A) - 3) - mu ln J + Lambda/2 (ln J)^2",
                     "E": E_YOUNG, "nu": NU, "mu": MU, "lambda": LMBDA,
                     "energy_density": "det(G) W(F G^-1) per reference volume"},
        "growth": growth_desc,
        "bcs": bc_desc,
        "load_steps": steps,
        "continuation": None if args.problem == "cube" else {
            "policy": args.continuation,
            "description": ("t = k/steps, k = 1..steps; stop at the first failed solve" if args.continuation == "fixed"
                            else "as jaxmorph.solve.newton.solve: dt starts at 1/steps, halves after a failed "
                                 "solve (u restored; min_dt), doubles after a solve of <= 5 iterations"),
            "growth_path": args.growth_path, "final_stretch": float(args.beam_stretch),
            "min_dt": float(args.min_dt), "max_attempts": int(args.max_attempts),
            "accepted_steps": sum(1 for r in per_step if r["status"] == "converged"),
            "rejected_steps": sum(1 for r in per_step if r["status"] != "converged"),
            "newton_iterations_rejected": sum(r["newton_iterations"] for r in per_step if r["status"] != "converged"),
        },
        "newton": {"solver": "dolfinx.nls.petsc.NewtonSolver (full Newton, no line search)",
                   "convergence": "||F|| <= max(rtol*||F_0||, atol), F_0 = residual at the start of each solve "
                                  "(as jaxmorph; passed to dolfinx as atol with its rtol = 0)",
                   "rtol": float(args.rtol), "atol": atol, "atol_arg": str(args.atol), "max_it": solver.max_it,
                   "linear_solver": "ksp preonly, pc lu, mumps",
                   "mumps_ordering_icntl7": _mumps_icntl(ksp, 7)},
        "newton_iterations": total_it,
        "t_reached": t_cur,
        "per_step": per_step,
        "converged": all_converged,
        "final_residual_norm": final_res,
        "timing": {
            "import_s": import_s,
            "mesh_s": mesh_s,
            "function_space_s": function_space_s,
            "function_space_note": "builds the dofmap; includes the element JIT on a cold cache",
            "compile_s": compile_s,
            "compile_cache": "cold (fresh cache dir)" if args.cold_cache else "default ffcx cache (may be warm)",
            "setup_s": setup_s,
            "solve_s": solve_s,
            "s_per_newton_iteration": solve_s / total_it if total_it else None,
            "solve_cpu_s": solve_cpu_s,
            "solve_cpu_note": "user+sys CPU seconds of this process (all its threads) during the solve; "
                              "less sensitive than wall time to other load on the machine",
            "assemble_F_s": timers["assemble_F_s"], "n_F": timers["n_F"],
            "assemble_J_s": timers["assemble_J_s"], "n_J": timers["n_J"],
            "linear_solve_and_rest_s": solve_s - timers["assemble_F_s"] - timers["assemble_J_s"],
        },
        "memory": {
            "rss_before_solve_mib": rss_before_solve,
            "peak_rss_before_solve_mib": peak_before_solve,
            "peak_rss_mib": peak_after,
            "note": "ru_maxrss of the whole process (includes Python, PETSc, MUMPS)",
        },
        "versions": versions,
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
        "cpu_count": os.cpu_count(),
        "loadavg_before_solve": list(load_before),
        "loadavg_after_solve": list(load_after),
        "extra_petsc_options": list(args.petsc_opt or []),
        "mpi_ranks": comm.size,
    }
    if args.problem == "cube":
        exact = (coords - lo[None, :]) * (g - 1.0)[None, :]
        err = np.abs(U - exact)
        result["exact_solution"] = "x = (2X, 0.5Y, Z), i.e. u = (X, -0.5Y, 0) (X measured from the min corner)"
        result["max_nodal_error"] = float(err.max())
    else:
        i = tip_node
        face = np.isclose(coords[:, 0], hi[0], atol=tol)
        result["tip"] = {
            "node_nearest": coords[i].tolist(),
            "u_at_node": U[i].tolist(),
            "u_face_nodal_mean": U[face].mean(axis=0).tolist(),
            "n_face_nodes": int(face.sum()),
            "note": "u at the dof node nearest (xmax, ymid, zmid); plain mean over all dof nodes on x = xmax",
        }
    if cache_dir:
        import shutil
        shutil.rmtree(cache_dir, ignore_errors=True)
    return result


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class _NonFinite(Exception):
    pass


def _mumps_icntl(ksp, i):
    try:
        return int(ksp.getPC().getFactorMatrix().getMumpsIcntl(i))
    except Exception:
        return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mesh", help="npz with points (N,3) and cells (E,4|10), VTK order")
    p.add_argument("--problem", choices=["cube", "beam"])
    p.add_argument("--rtol", type=float, default=1e-10)
    p.add_argument("--atol", default="1e-12",
                   help="absolute residual floor, a number or 'jaxmorph' (1e-13 * mu * volume^(2/3))")
    p.add_argument("--max-it", type=int, default=50)
    p.add_argument("--steps", type=int, default=10, help="load steps (beam): initial dt = 1/steps")
    p.add_argument("--continuation", choices=["adaptive", "fixed"], default="adaptive",
                   help="beam: adaptive = jaxmorph's policy (halve on failure, double after <= 5 its); "
                        "fixed = t = k/steps, fail on the first failed step")
    p.add_argument("--growth-path", choices=["power", "linear"], default="power",
                   help="beam: G_xx(t) = stretch^t (jaxmorph) or 1 + (stretch - 1) t")
    p.add_argument("--beam-stretch", type=float, default=1.2, help="beam: final growth stretch of the lower half")
    p.add_argument("--min-dt", type=float, default=1e-3)
    p.add_argument("--max-attempts", type=int, default=200)
    p.add_argument("--quad-degree", type=int, default=None,
                   help="quadrature degree (default: 1 for P1, 2 for P2, as jaxmorph)")
    p.add_argument("--cold-cache", action="store_true", help="JIT into a fresh cache dir (cold compile_s)")
    p.add_argument("--petsc-opt", action="append", metavar="KEY=VAL",
                   help="extra PETSc option for the Newton KSP (e.g. mat_mumps_icntl_7=5); repeatable")
    p.add_argument("--verbose", action="store_true", help="dolfinx INFO log: Newton residual norms")
    p.add_argument("--ksp-view", action="store_true", help="print the KSP/MUMPS configuration after the solve")
    p.add_argument("--out", help="result JSON (written atomically)")
    p.add_argument("--make-box", nargs=6, metavar=("NX", "NY", "NZ", "LX", "LY", "LZ"),
                   help="write a Kuhn 6-tet box mesh to --mesh-out and exit")
    p.add_argument("--order", type=int, default=1, choices=[1, 2], help="--make-box: 1 = tet4, 2 = tet10")
    p.add_argument("--mesh-out", help="--make-box output npz")
    args = p.parse_args(argv)

    if args.make_box:
        nx, ny, nz = (int(v) for v in args.make_box[:3])
        Lx, Ly, Lz = (float(v) for v in args.make_box[3:])
        out = args.mesh_out or args.mesh
        if not out:
            p.error("--make-box needs --mesh-out FILE.npz")
        pts, cells = make_box(nx, ny, nz, Lx, Ly, Lz, order=args.order)
        os.makedirs(os.path.dirname(os.path.abspath(out)) or ".", exist_ok=True)
        tmp = out + ".tmp.npz"
        np.savez(tmp, points=pts, cells=cells)
        os.replace(tmp, out)
        print(f"wrote {out}: {pts.shape[0]} points, {cells.shape[0]} cells ({cells.shape[1]} nodes), "
              f"{3 * pts.shape[0]} DOFs")
        return 0

    if not args.mesh or not args.problem:
        p.error("--mesh and --problem are required (or use --make-box)")

    t_imp = time.perf_counter()
    try:
        import dolfinx  # noqa: F401
        import dolfinx.nls.petsc  # noqa: F401
    except Exception as e:  # ImportError, or a broken MPI/PETSc stack
        _try_reexec_debian_python(e)
        msg = (f"dolfinx not importable from {sys.executable}: {type(e).__name__}: {e}. "
               f"Install Debian's FEniCSx (apt-get install -y python3-dolfinx libopenblas0-pthread) "
               f"and run with {_DEBIAN_PYTHON}.")
        print(f"peer_fenicsx: skipped: {msg}", file=sys.stderr)
        if args.out:
            write_json_atomic(args.out, {"skipped": msg, "problem": args.problem, **_versions_without_dolfinx()})
        return 0

    args.import_s = time.perf_counter() - t_imp
    res = run(args)
    if args.out:
        write_json_atomic(args.out, res)
    summary = {k: res[k] for k in ("problem", "cell_type", "dofs", "newton_iterations", "converged", "t_reached")}
    summary.update({k: res["timing"][k] for k in ("compile_s", "solve_s", "s_per_newton_iteration")})
    summary["peak_rss_mib"] = res["memory"]["peak_rss_mib"]
    if "max_nodal_error" in res:
        summary["max_nodal_error"] = res["max_nodal_error"]
    if "tip" in res:
        summary["tip_u"] = res["tip"]["u_at_node"]
    print(json.dumps(summary))
    return 0 if res["converged"] else 1


if __name__ == "__main__":
    sys.exit(main())
