"""Benchmark of the host direct solvers (``jaxmorph.solve.pattern.BACKENDS``).

Matrices: linear elasticity (E = 1, ν = 0.3) on the unit cube, structured box split into 6 tets
per hex (Kuhn split, all sharing the main diagonal), P1 (tet4) or P2 (tet10), symmetry planes
x = 0, y = 0, z = 0 (the normal displacement is removed from the system there). The reduced
matrix is SPD. Assembly is a small vectorised numpy code written for this benchmark only.

For each backend and size: symbolic analysis seconds (once per pattern), numeric factorisation
seconds (median of 3, different values each time so nothing is cached), solve seconds (median
of 3 solves with a new right-hand side each), relative residual ``‖Kx − b‖ / ‖b‖``, and the peak
RSS increase of the whole run for that backend and size (measured in a fresh child process, so
one backend's allocations do not hide another's). Plus the per-call overhead on a ~500-DOF
problem: median of 50 factorise + solve calls with fresh values each.

Usage::

    python benchmarks/bench_linear.py                 # all backends and sizes (~9 min on 2 busy cores)
    python benchmarks/bench_linear.py --quick         # sizes up to ~20k DOFs
    python benchmarks/bench_linear.py --backends pardiso superlu --sizes 45k

Writes ``benchmarks/results/linear.json`` (atomically) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

RESULTS = ROOT / "benchmarks" / "results" / "linear.json"

# name -> (element, hexes per side). P1 on n hexes and P2 on n/2 hexes share the same node grid.
SIZES = {
    "p1-5k": ("tet4", 11),
    "p1-20k": ("tet4", 18),
    "p1-45k": ("tet4", 24),
    "p1-100k": ("tet4", 32),
    # K − σI with σ in a gap of K's spectrum past its 5th eigenvalue: symmetric indefinite (5
    # negative eigenvalues here), the situation of a Newton tangent past a bifurcation
    "p1-20k-indef": ("tet4", 18),
    "p2-5k": ("tet10", 6),
    "p2-20k": ("tet10", 9),
    "p2-45k": ("tet10", 12),
    "p2-100k": ("tet10", 16),
}
QUICK = ["p1-5k", "p1-20k", "p2-5k", "p2-20k"]

# A backend is not run at a size where its factorisation is predicted (from the next smaller
# size of the same element, time ∝ DOFs², about right for 3-D nested-dissection orderings) to
# take longer than this; a factorisation over SINGLE_REPEAT_S is not repeated.
SKIP_PREDICTED_S = 60.0
SINGLE_REPEAT_S = 10.0


# --------------------------------------------------------------------------- assembly


def _kuhn_tets() -> np.ndarray:
    """The 6 tets of the unit hex sharing the diagonal 0–7 (corner k = x + 2y + 4z)."""
    import itertools

    tets = []
    for perm in itertools.permutations(range(3)):
        c = np.zeros(3, dtype=int)
        path = [0]
        for axis in perm:
            c[axis] = 1
            path.append(int(c[0] + 2 * c[1] + 4 * c[2]))
        tets.append(path)
    return np.array(tets)


def box_mesh(n: int, element: str):
    """Nodes (N, 3) and cells (C, 4 or 10) of the unit cube split in n³ hexes × 6 tets."""
    m = n if element == "tet4" else 2 * n  # lattice intervals per side
    g = np.linspace(0.0, 1.0, m + 1)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)

    def nid(i, j, k):
        return (i * (m + 1) + j) * (m + 1) + k

    s = 1 if element == "tet4" else 2
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    base = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) * s  # lattice index of hex corner
    corner = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)]) * s
    tets = _kuhn_tets()
    # lattice indices of the 4 vertices of every tet: (C, 4, 3)
    v = (base[:, None, None, :] + corner[tets][None, :, :, :]).reshape(-1, 4, 3)
    if element == "tet4":
        cells = nid(v[..., 0], v[..., 1], v[..., 2])
    else:
        edges = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]  # tet10 ordering (gmsh/meshio)
        mids = np.stack([(v[:, a] + v[:, b]) // 2 for a, b in edges], axis=1)
        allv = np.concatenate([v, mids], axis=1)
        cells = nid(allv[..., 0], allv[..., 1], allv[..., 2])
    return nodes, cells.astype(np.int64)


def _shape_grads(element: str):
    """Quadrature points (reference), weights and ∂N/∂ξ at each point: (q, nn, 3)."""
    if element == "tet4":
        pts = np.array([[0.25, 0.25, 0.25]])
        w = np.array([1.0 / 6.0])
        dN = np.array([[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
        return pts, w, np.repeat(dN[None], 1, axis=0)
    a, b = 0.5854101966249685, 0.1381966011250105
    pts = np.array([[b, b, b], [a, b, b], [b, a, b], [b, b, a]])
    w = np.full(4, 1.0 / 24.0)
    out = []
    for x, y, z in pts:
        l0 = 1 - x - y - z
        L = [l0, x, y, z]
        dL = np.array([[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
        d = np.zeros((10, 3))
        for c in range(4):
            d[c] = (4 * L[c] - 1) * dL[c]
        edges = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]
        for e, (p, q) in enumerate(edges):
            d[4 + e] = 4 * (L[p] * dL[q] + L[q] * dL[p])
        out.append(d)
    return pts, w, np.array(out)


def elasticity_matrix(n: int, element: str, E: float = 1.0, nu: float = 0.3):
    """Reduced stiffness (CSR, full symmetric, sorted indices) with the symmetry-plane BCs."""
    nodes, cells = box_mesh(n, element)
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[np.arange(3), np.arange(3)] += 2 * mu
    D[np.arange(3, 6), np.arange(3, 6)] = mu

    _, w, dN = _shape_grads(element)
    nn = cells.shape[1]
    X = nodes[cells]  # (C, nn, 3)
    # Jacobian from the vertex (affine) map: J = Σ x_a ⊗ ∂N_a/∂ξ over the 4 vertices
    dN1 = np.array([[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    J = np.einsum("cai,aj->cij", X[:, :4], dN1)
    detJ = np.linalg.det(J)
    Jinv = np.linalg.inv(J)
    Ke = np.zeros((cells.shape[0], 3 * nn, 3 * nn))
    for q in range(dN.shape[0]):
        G = np.einsum("aj,cji->cai", dN[q], Jinv)  # ∂N_a/∂x_i: (C, nn, 3)
        B = np.zeros((cells.shape[0], 6, 3 * nn))
        for i in range(3):
            B[:, i, i::3] = G[:, :, i]
        # Voigt shear rows: yz, xz, xy (engineering strains)
        B[:, 3, 1::3] = G[:, :, 2]
        B[:, 3, 2::3] = G[:, :, 1]
        B[:, 4, 0::3] = G[:, :, 2]
        B[:, 4, 2::3] = G[:, :, 0]
        B[:, 5, 0::3] = G[:, :, 1]
        B[:, 5, 1::3] = G[:, :, 0]
        DB = np.einsum("kl,clj->ckj", D, B, optimize=True) * (w[q] * np.abs(detJ))[:, None, None]
        Ke += np.matmul(B.transpose(0, 2, 1), DB)
    # exactly symmetric element matrices => exactly symmetric assembled matrix (same summation
    # order for (i, j) and (j, i)), and no entry is dropped by a cancellation
    Ke = 0.5 * (Ke + Ke.transpose(0, 2, 1))
    dofs = (3 * cells[:, :, None] + np.arange(3)[None, None, :]).reshape(cells.shape[0], -1)
    dofs = dofs.astype(np.int32)
    rows = np.repeat(dofs, 3 * nn, axis=1).ravel()
    cols = np.tile(dofs, (1, 3 * nn)).ravel()
    ndof = 3 * nodes.shape[0]
    K = sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(ndof, ndof))
    K.sum_duplicates()
    fixed = np.zeros(ndof, dtype=bool)
    for axis in range(3):
        fixed[3 * np.nonzero(np.isclose(nodes[:, axis], 0.0))[0] + axis] = True
    free = np.nonzero(~fixed)[0]
    Kr = K[free][:, free].tocsr()
    Kr.sort_indices()
    return Kr


def cached_matrix(size: str, cache_dir: Path | None = None) -> sp.csr_matrix:
    """The matrix of a benchmark size, assembled once and kept as .npz in ``cache_dir``."""
    element, n = SIZES[size]
    if cache_dir is None:
        return elasticity_matrix(n, element)
    f = Path(cache_dir) / f"{size}.npz"
    if f.exists():
        return sp.load_npz(f).tocsr()
    if size.endswith("-indef"):
        K = indefinite(cached_matrix(size[: -len("-indef")], cache_dir))
    else:
        K = elasticity_matrix(n, element)
    sp.save_npz(f, K, compressed=False)
    return K


def indefinite(K: sp.csr_matrix, negative: int = 5) -> sp.csr_matrix:
    """``K − σI`` (same pattern) with σ halfway across the first clear gap (> 20 %) between K's
    eigenvalues from the ``negative``-th on, so at least that many negative eigenvalues and a
    modest condition number (the cube's symmetry makes many eigenvalues double)."""
    import scipy.sparse.linalg as spla

    from jaxmorph.solve import pattern as linear

    pattern = linear.SparsePattern(K.shape[0], K.indptr, K.indices)
    be = linear.make_backend(None, pattern)
    op = spla.LinearOperator(K.shape, matvec=lambda v: be.solve(K.data, np.ravel(v)), dtype=float)
    ev = np.sort(spla.eigsh(K, k=negative + 8, sigma=0.0, which="LM", OPinv=op,
                            return_eigenvectors=False))
    i = next(j for j in range(negative - 1, ev.size - 1) if ev[j + 1] > 1.2 * ev[j])
    sigma = 0.5 * (ev[i] + ev[i + 1])
    A = K.copy()
    A.data[pattern.diag] -= sigma  # K's pattern stores every diagonal entry
    return A


# --------------------------------------------------------------------------- measurement


def _rss_peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_now_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return float("nan")


def _backend_class(name: str):
    from jaxmorph.solve import backends
    from jaxmorph.solve import pattern as linear

    return linear.BACKENDS.get(name) or backends.EXTRA_BACKENDS[name]


def _measure(backend_name: str, size: str, cache_dir: str, q) -> None:
    """Child process: load the matrix, time analysis / factorisation / solve."""
    try:
        from jaxmorph.solve import pattern as linear

        element, n = SIZES[size]
        K = cached_matrix(size, cache_dir)
        pattern = linear.SparsePattern(K.shape[0], K.indptr, K.indices)
        rng = np.random.default_rng(0)
        rss0 = _rss_now_mb()
        peak0 = _rss_peak_mb()
        cls = _backend_class(backend_name)
        t0 = time.perf_counter()
        be = cls(pattern)
        analyse = getattr(be, "analyze", None)
        if analyse is not None:
            analyse()
        t_analysis = time.perf_counter() - t0
        t_fact, t_cpu, t_solve, res = [], [], [], []
        for rep in range(3):
            data = K.data * (1.0 + 0.01 * rep)  # new values: defeats the value-keyed cache
            c0 = time.process_time()
            t0 = time.perf_counter()
            be.factorize(data)
            t_fact.append(time.perf_counter() - t0)
            t_cpu.append(time.process_time() - c0)
            b = rng.standard_normal(K.shape[0])
            t0 = time.perf_counter()
            x = be.solve(data, b)
            t_solve.append(time.perf_counter() - t0)
            Kd = pattern.csr(data)
            res.append(float(np.linalg.norm(Kd @ x - b) / np.linalg.norm(b)))
            if t_fact[-1] > SINGLE_REPEAT_S:
                break  # one slow repeat is enough to know
        q.put(dict(
            backend=backend_name, size=size, element=element, hexes=n, ndof=int(K.shape[0]),
            nnz=int(K.nnz), analysis_s=t_analysis, factor_s=statistics.median(t_fact),
            factor_min_s=min(t_fact), factor_all_s=t_fact, factor_cpu_s=statistics.median(t_cpu),
            solve_s=statistics.median(t_solve),
            residual=max(res), rss_increase_mb=max(_rss_peak_mb() - peak0, _rss_now_mb() - rss0),
            info=getattr(be, "info", lambda: {})(),
        ))
    except Exception as exc:  # noqa: BLE001 - reported in the table
        q.put(dict(backend=backend_name, size=size, error=f"{type(exc).__name__}: {exc}"))


def _overhead(backend_name: str, q) -> None:
    """Child process: median time of 50 factorise+solve calls on a ~500-DOF P1 problem."""
    try:
        from jaxmorph.solve import pattern as linear

        K = elasticity_matrix(5, "tet4")  # 540 DOFs
        pattern = linear.SparsePattern(K.shape[0], K.indptr, K.indices)
        be = _backend_class(backend_name)(pattern)
        rng = np.random.default_rng(1)
        times, res = [], 0.0
        for it in range(55):
            data = K.data * (1.0 + 1e-3 * it)
            b = rng.standard_normal(K.shape[0])
            t0 = time.perf_counter()
            x = be.solve(data, b)
            dt = time.perf_counter() - t0
            if it >= 5:  # warm-up
                times.append(dt)
            res = max(res, float(np.linalg.norm(pattern.csr(data) @ x - b) / np.linalg.norm(b)))
        q.put(dict(backend=backend_name, size="overhead-500", ndof=int(K.shape[0]),
                   nnz=int(K.nnz), call_s=statistics.median(times), residual=res))
    except Exception as exc:  # noqa: BLE001
        q.put(dict(backend=backend_name, size="overhead-500", error=f"{type(exc).__name__}: {exc}"))


def _leak(backend_name: str, cache_dir: str, q) -> None:
    """Child process: RSS growth over 60 factorisations of one pattern, on 6 backend instances
    created and dropped in turn (a leak per factorisation or per instance shows up here)."""
    try:
        import gc

        from jaxmorph.solve import pattern as linear

        K = cached_matrix("p1-5k", cache_dir)
        pattern = linear.SparsePattern(K.shape[0], K.indptr, K.indices)
        b = np.ones(K.shape[0])
        cls = _backend_class(backend_name)
        be = cls(pattern)
        be.solve(K.data, b)
        del be
        gc.collect()
        rss0 = _rss_now_mb()
        for inst in range(6):
            be = cls(pattern)
            for it in range(10):
                be.solve(K.data * (1.0 + 1e-3 * (10 * inst + it)), b)
            del be
            gc.collect()
        q.put(dict(backend=backend_name, size="leak-5k", ndof=int(K.shape[0]),
                   rss_growth_mb=_rss_now_mb() - rss0, factorizations=60, instances=6))
    except Exception as exc:  # noqa: BLE001
        q.put(dict(backend=backend_name, size="leak-5k", error=f"{type(exc).__name__}: {exc}"))


def _run_child(target, args, timeout: float):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    load = os.getloadavg()[0]
    p.start()
    try:
        out = q.get(timeout=timeout)
        out["loadavg_1min_before"] = load
    except Exception:  # noqa: BLE001
        out = dict(zip(("backend", "size"), args[:2] if len(args) > 1 else (args[0], "overhead-500")),
                   error=f"timed out after {timeout:.0f} s")
    p.join(5)
    if p.is_alive():
        p.kill()
        p.join()
    return out


def _atomic_write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1, sort_keys=True)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _table(rows) -> str:
    lines = ["| size | DOFs | nnz | backend | analysis s | factor s (median) | factor s (min) | "
             "factor CPU s | solve s | rel. residual | RSS +MB | load |",
             "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r.get("size") in ("overhead-500", "leak-5k"):
            continue
        if "error" in r or "skipped" in r:
            lines.append(f"| {r['size']} | | | {r['backend']} | {r.get('error', r.get('skipped'))} "
                         "| | | | | | | |")
            continue
        lines.append(
            f"| {r['size']} | {r['ndof']} | {r['nnz']} | {r['backend']} | {r['analysis_s']:.3f} | "
            f"{r['factor_s']:.3f} | {r['factor_min_s']:.3f} | {r['factor_cpu_s']:.2f} | "
            f"{r['solve_s']:.4f} | {r['residual']:.1e} | {r['rss_increase_mb']:.0f} | "
            f"{r.get('loadavg_1min_before', float('nan')):.1f} |")
    lines += ["", "| backend | ~500-DOF factorise+solve, median of 50 (ms) | rel. residual |", "|---|---:|---:|"]
    for r in rows:
        if r.get("size") != "overhead-500":
            continue
        if "error" in r:
            lines.append(f"| {r['backend']} | {r['error']} | |")
        else:
            lines.append(f"| {r['backend']} | {1e3 * r['call_s']:.2f} | {r['residual']:.1e} |")
    leak = [r for r in rows if r.get("size") == "leak-5k"]
    if leak:
        lines += ["", "| backend | RSS growth over 60 factorisations / 6 instances, p1-5k (MB) |",
                  "|---|---:|"]
        for r in leak:
            lines.append(f"| {r['backend']} | {r.get('error') or format(r['rss_growth_mb'], '.1f')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--backends", nargs="*", help="backends to run (default: all registered)")
    ap.add_argument("--sizes", nargs="*", help=f"sizes to run, from {list(SIZES)} (default: all)")
    ap.add_argument("--extra", action="store_true",
                    help="also the unregistered variants (other SuperLU orderings, Pardiso mtype 2)")
    ap.add_argument("--quick", action="store_true", help=f"only {QUICK}")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds per backend and size")
    ap.add_argument("--leak", action="store_true", help="also the memory-leak check (p1-5k)")
    ap.add_argument("--no-overhead", action="store_true", help="skip the ~500-DOF overhead runs")
    ap.add_argument("--merge", action="store_true",
                    help="keep the rows of --out for the (backend, size) pairs not run now")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)

    from jaxmorph.solve import pattern as linear

    from jaxmorph.solve import backends as _bk

    backends = args.backends or (linear.available_backends()
                                 + (sorted(_bk.EXTRA_BACKENDS) if args.extra else []))
    sizes = QUICK if args.quick else (args.sizes or list(SIZES))
    sizes = [s if s in SIZES else next(k for k in SIZES if k.endswith(s) or k == s) for s in sizes]
    rows = []
    t_start = time.perf_counter()
    for b in [] if args.no_overhead else backends:
        rows.append(_run_child(_overhead, (b,), args.timeout))
        print(f"  {b} overhead: {rows[-1]}", file=sys.stderr, flush=True)
    slow: dict[tuple[str, str], tuple[float, int]] = {}
    tmp = tempfile.TemporaryDirectory(prefix="bench_linear_")
    cache_dir = tmp.name
    for s in sizes:
        element = SIZES[s][0]
        t0 = time.perf_counter()
        K = cached_matrix(s, cache_dir)
        ndof = K.shape[0]
        print(f"{s}: {K.shape[0]} DOFs, nnz {K.nnz}, assembled in {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)
        del K
        for b in backends:
            prev_t, prev_n = slow.get((b, element), (0.0, 1))
            predicted = prev_t * (ndof / prev_n) ** 2
            if predicted > SKIP_PREDICTED_S:
                rows.append(dict(backend=b, size=s, skipped=(
                    "failed at a smaller size" if prev_t == float("inf") else
                    f"skipped (predicted {predicted:.0f} s)")))
                continue
            r = _run_child(_measure, (b, s, cache_dir), args.timeout)
            rows.append(r)
            if "error" in r:
                slow[(b, element)] = (float("inf"), ndof)
            else:
                slow[(b, element)] = (r["factor_s"], ndof)
            print(f"  {s} {b}: {r}", file=sys.stderr, flush=True)
    if args.leak:
        cached_matrix("p1-5k", cache_dir)
        fast = {r["backend"] for r in rows if r.get("size") == "p1-5k" and r.get("factor_s", 9) < 1.0}
        for b in [b for b in backends if b in fast or "p1-5k" not in sizes]:
            rows.append(_run_child(_leak, (b, cache_dir), 4 * args.timeout))
            print(f"  leak {b}: {rows[-1]}", file=sys.stderr, flush=True)
    tmp.cleanup()
    from importlib import metadata

    versions = {}
    for pkg in ("numpy", "scipy", "jax", "pypardiso", "mkl", "python-mumps", "scikit-sparse", "klujax"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    meta = dict(
        versions=versions,
        machine=platform.machine(), cpus=os.cpu_count(), python=platform.python_version(),
        default_backend=linear.default_backend_name(), total_s=time.perf_counter() - t_start,
        env={k: os.environ[k] for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
             if k in os.environ},
    )
    if args.merge and args.out.exists():
        old = json.loads(args.out.read_text())
        done = {(r.get("backend"), r.get("size")) for r in rows}
        kept = [r for r in old.get("results", []) if (r.get("backend"), r.get("size")) not in done]
        order = {k: i for i, k in enumerate(["overhead-500", *SIZES, "leak-5k"])}
        rows = sorted(kept + rows, key=lambda r: (order.get(r.get("size"), 99),
                                                  backends.index(r["backend"])
                                                  if r.get("backend") in backends else 99))
        meta["merged_with_previous_run"] = True
    _atomic_write_json(args.out, dict(meta=meta, results=rows))
    print(_table(rows))
    print(f"\ndefault backend: {meta['default_backend']}; total {meta['total_s']:.0f} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
