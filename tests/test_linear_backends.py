"""Every registered host direct solver: accuracy, factorisation reuse, several right-hand
sides, indefinite matrices, and a clear error (no NaN) for a singular matrix."""

from __future__ import annotations

import functools
import gc
import threading

import numpy as np
import pytest
import scipy.sparse as sp

from jaxmorph.errors import JaxmorphError
from jaxmorph.solve import pattern as linear
from jaxmorph.solve.pattern import LinearSolverError, SingularMatrixError, available_backends

NAMES = sorted(linear.BACKENDS)


def _pattern(A: sp.csr_matrix):
    A = sp.csr_matrix(A)
    A.sort_indices()
    return linear.SparsePattern(A.shape[0], A.indptr, A.indices), A.data.copy()


def laplacian_2d(m: int, shift: float = 0.0) -> sp.csr_matrix:
    """5-point Laplacian on an m × m grid with Dirichlet boundaries, minus ``shift`` I."""
    T = sp.diags([-np.ones(m - 1), 2 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    I = sp.identity(m)
    return (sp.kron(T, I) + sp.kron(I, T) - shift * sp.identity(m * m)).tocsr()


def elasticity_2d(m: int, E: float = 1.0, nu: float = 0.3, with_dofs: bool = False):
    """P1 plane-strain elasticity on the unit square (m × m squares, 2 triangles each), left
    edge clamped; ``with_dofs``: also the coordinates (n, 2) and component (n,) of each free DOF."""
    g = np.linspace(0, 1, m + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    xy = np.stack([X.ravel(), Y.ravel()], 1)
    idx = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    D = np.array([[lam + 2 * mu, lam, 0], [lam, lam + 2 * mu, 0], [0, 0, mu]])
    P = xy[tri]
    J = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=2)  # columns: edge vectors
    dN = np.array([[-1, -1], [1, 0], [0, 1]], float)
    G = np.einsum("aj,cji->cai", dN, np.linalg.inv(J))
    B = np.zeros((len(tri), 3, 6))
    B[:, 0, 0::2] = G[:, :, 0]
    B[:, 1, 1::2] = G[:, :, 1]
    B[:, 2, 0::2] = G[:, :, 1]
    B[:, 2, 1::2] = G[:, :, 0]
    Ke = np.einsum("cki,kl,clj->cij", B, D, B) * (0.5 * np.abs(np.linalg.det(J)))[:, None, None]
    Ke = 0.5 * (Ke + Ke.transpose(0, 2, 1))
    dofs = (2 * tri[:, :, None] + np.arange(2)).reshape(len(tri), -1)
    n = 2 * len(xy)
    K = sp.csr_matrix((Ke.ravel(), (np.repeat(dofs, 6, 1).ravel(), np.tile(dofs, (1, 6)).ravel())),
                      shape=(n, n))
    free = np.setdiff1d(np.arange(n), np.concatenate([2 * idx[0], 2 * idx[0] + 1]))
    K = K[free][:, free].tocsr()
    return (K, xy[free // 2], free % 2) if with_dofs else K


def saddle_point(m: int) -> sp.csr_matrix:
    """[[L, Bᵀ], [B, 0]] with L a Laplacian and B picking averages of node pairs: symmetric,
    indefinite, zero diagonal block (stored as explicit zeros: patterns keep every diagonal)."""
    L = laplacian_2d(m)
    n = L.shape[0]
    k = n // 4
    rows = np.repeat(np.arange(k), 2)
    cols = np.stack([np.arange(k) * 4, np.arange(k) * 4 + 1], 1).ravel()
    Bm = sp.csr_matrix((np.full(2 * k, 0.5), (rows, cols)), shape=(k, n))
    Z = sp.csr_matrix((np.zeros(k), (np.arange(k), np.arange(k))), shape=(k, k))
    return sp.bmat([[L, Bm.T], [Bm, Z]]).tocsr()


@functools.lru_cache(maxsize=None)
def _shift_41() -> float:
    ev = np.linalg.eigvalsh(laplacian_2d(20).toarray())
    assert ev[41] - ev[40] > 1e-3  # a clean gap: the shifted matrix is well conditioned
    return 0.5 * (ev[40] + ev[41])


def _relres(A, x, b):
    return np.max(np.linalg.norm(A @ x - b, axis=0) / np.linalg.norm(b, axis=0))


def _make(name, A):
    pattern, data = _pattern(A)
    return linear.BACKENDS[name](pattern), data, pattern.csr(data)


def test_registry_and_default():
    assert "superlu" in linear.BACKENDS
    default = linear.default_backend_name()
    assert default in linear.BACKENDS
    assert available_backends()[0] == default
    pattern, _ = _pattern(laplacian_2d(3))
    assert linear.make_backend(None, pattern).name == default
    with pytest.raises(ValueError, match="unknown linear solver"):
        linear.make_backend("no-such-solver", pattern)


def test_process_default_set_by_configure(monkeypatch):
    import jaxmorph
    from jaxmorph.solve import Auto, NewtonOptions, Pardiso, SuperLU
    from jaxmorph.solve.solvers import as_solver, solver_name

    monkeypatch.setitem(linear._PROCESS_DEFAULT, "name", None)
    monkeypatch.setenv("JAXMORPH_LINEAR_SOLVER", "superlu")  # read by the CLI only
    assert linear.default_backend_name() == available_backends()[0]
    jaxmorph.configure(cache=False, malloc=False, linear_solver="superlu")
    assert linear.default_backend_name() == "superlu"
    with pytest.raises(ValueError, match="unknown linear solver 'nope'"):
        jaxmorph.configure(cache=False, malloc=False, linear_solver="nope")
    # solver objects: static, hashable, equal by kind; names are a shorthand
    assert NewtonOptions().linear_solver == Auto() and hash(Pardiso()) == hash(Pardiso())
    assert as_solver("superlu") == SuperLU() and solver_name(Pardiso()) == "pardiso" and solver_name(None) == "auto"


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("matrix", ["laplacian", "elasticity"])
def test_spd(name, matrix):
    A = laplacian_2d(30) if matrix == "laplacian" else elasticity_2d(16)
    be, data, A = _make(name, A)
    b = np.random.default_rng(0).standard_normal(A.shape[0])
    x = be.solve(data, b)
    assert x.shape == b.shape and np.all(np.isfinite(x))
    assert _relres(A, x, b) <= 1e-10


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("matrix", ["shifted", "saddle"])
def test_symmetric_indefinite(name, matrix):
    cls = linear.BACKENDS[name]
    if not getattr(cls, "supports_indefinite", True):
        pytest.skip(f"{name} is for SPD matrices only")
    if matrix == "shifted":
        A = laplacian_2d(20, shift=_shift_41())  # 41 negative eigenvalues
    else:
        A = saddle_point(16)
    be, data, A = _make(name, A)
    b = np.random.default_rng(1).standard_normal(A.shape[0])
    x = be.solve(data, b)
    assert _relres(A, x, b) <= 1e-10
    if matrix == "shifted" and name == "pardiso":
        assert be.info()["negative_eigenvalues"] == 41


@pytest.mark.parametrize("name", NAMES)
def test_factorisation_reused_and_multiple_rhs(name):
    be, data, A = _make(name, elasticity_2d(10))
    calls = []
    inner = be._factorize

    def counting(d):
        calls.append(1)
        return inner(d)

    be._factorize = counting
    rng = np.random.default_rng(2)
    B = rng.standard_normal((A.shape[0], 3))
    X = be.solve(data, B)
    assert X.shape == B.shape and _relres(A, X, B) <= 1e-10
    x0 = be.solve(data.copy(), B[:, 0])  # same values (another buffer): no refactorisation
    np.testing.assert_allclose(x0, X[:, 0], rtol=1e-9, atol=1e-12 * np.abs(X).max())
    assert len(calls) == 1
    data2 = data * 2.0  # new values: refactorised, answer halves
    x2 = be.solve(data2, B[:, 0])
    assert len(calls) == 2
    np.testing.assert_allclose(x2, 0.5 * X[:, 0], rtol=1e-8, atol=1e-12 * np.abs(X).max())
    assert be.solve(data2, np.zeros((A.shape[0], 0))).shape == (A.shape[0], 0)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("kind", ["neumann", "zero_row", "duplicate_rows"])
def test_singular_raises(name, kind):
    if kind == "neumann":
        # pure-Neumann Laplacian (constants in the null space) and a generic right-hand side
        T = sp.diags([-np.ones(19), np.r_[1.0, 2 * np.ones(18), 1.0], -np.ones(19)], [-1, 0, 1])
        I = sp.identity(20)
        A = (sp.kron(T, I) + sp.kron(I, T)).tocsr()
    elif kind == "zero_row":
        A = laplacian_2d(10).tocoo()
        keep = (A.row != 7) & (A.col != 7)
        # row/column 7 emptied, its diagonal slot kept as an explicit zero
        A = sp.csr_matrix((np.r_[A.data[keep], 0.0], (np.r_[A.row[keep], 7], np.r_[A.col[keep], 7])),
                          shape=A.shape)
    else:
        A = laplacian_2d(10).toarray()
        A[5] = A[4]
        A[:, 5] = A[:, 4]
        A = sp.csr_matrix(A)
    pattern, data = _pattern(A)
    b = np.random.default_rng(3).standard_normal(A.shape[0])
    # the backend contract: factorize + _solve raise a clear error, never return garbage; an
    # iterative solver (amg) cannot tell a singular matrix from one it does not converge on, and
    # says both (LinearSolverError naming a singular tangent as the likely cause)
    be = linear.BACKENDS[name](pattern)
    expected = (SingularMatrixError, LinearSolverError) if name == "amg" else SingularMatrixError
    with pytest.raises(expected, match="singular"):
        be.factorize(data)
        be._solve(b)
    assert isinstance(SingularMatrixError("x"), (JaxmorphError, ValueError))
    # through HostBackend.solve: the error, or all-NaN (its convention for a failed
    # factorisation, which Newton reports as NOT_FINITE) — never a finite wrong answer
    be = linear.BACKENDS[name](pattern)
    try:
        x = be.solve(data, b)
    except SingularMatrixError:
        return
    assert np.all(np.isnan(x)), "a singular matrix gave a finite (wrong) solution"


@pytest.mark.parametrize("name", NAMES)
def test_nonfinite_values_rejected(name):
    be, data, _ = _make(name, laplacian_2d(5))
    data[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        be.factorize(data)
    assert np.all(np.isnan(be.solve(data, np.ones(25))))


@pytest.mark.parametrize("name", NAMES)
def test_from_jit_through_pure_callback(name):
    import jax
    import jax.numpy as jnp

    be, data, A = _make(name, laplacian_2d(8))

    def host(d, b):
        x = be.solve(np.asarray(d, dtype=np.float64), np.asarray(b, dtype=np.float64))
        return x.astype(np.asarray(b).dtype)

    @jax.jit
    def f(d, b):
        return jax.pure_callback(host, jax.ShapeDtypeStruct(b.shape, b.dtype), d, b)

    b = np.linspace(1.0, 2.0, A.shape[0])
    x = np.asarray(f(jnp.asarray(data, dtype=jnp.float32), jnp.asarray(b, dtype=jnp.float32)))
    assert np.all(np.isfinite(x))
    assert _relres(A, x.astype(np.float64), b) < 1e-5  # float32 in and out


@pytest.mark.parametrize("name", NAMES)
def test_release_and_threads(name):
    """Backends dropped and recreated on one pattern (Pardiso's phase −1, MUMPS's job −2 on
    garbage collection) and two instances used from two threads at once."""
    A = elasticity_2d(12)
    pattern, data = _pattern(A)
    A = pattern.csr(data)
    b = np.ones(A.shape[0])
    for it in range(4):
        be = linear.BACKENDS[name](pattern)
        assert _relres(A * (1 + it), be.solve(data * (1 + it), b), b) <= 1e-10
        del be
        gc.collect()
    out = {}

    def work(k):
        be = linear.BACKENDS[name](pattern)
        out[k] = [_relres(A, be.solve(data, b * (j + 1)), b * (j + 1)) for j in range(3)]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 2 and max(max(v) for v in out.values()) <= 1e-10


@pytest.mark.skipif("pardiso" not in linear.BACKENDS, reason="MKL Pardiso not installed")
def test_pardiso_mixed_precision_matches_double():
    """Float32 factors refined in float64 give what float64 factors give (to round-off), on an
    elasticity tangent and on an indefinite matrix, and report that they were float32."""
    for A in (elasticity_2d(24), laplacian_2d(20, shift=_shift_41())):
        mixed, data, A = _make("pardiso", A)
        double, _, _ = _make("pardiso-double", A)
        B = np.random.default_rng(5).standard_normal((A.shape[0], 2))
        xm, xd = mixed.solve(data, B), double.solve(data, B)
        assert mixed.info()["precision"] == "single" and double.info()["precision"] == "double"
        assert mixed.info()["double_fallbacks"] == 0 and mixed.info()["mixed_refinement_steps"] >= 1
        # as accurate as the float64 solve: same residual to a small factor, same answer
        assert _relres(A, xm, B) <= 4 * max(_relres(A, xd, B), 1e-15)
        assert np.linalg.norm(xm - xd) <= 1e-11 * np.linalg.norm(xd)


@pytest.mark.skipif("pardiso" not in linear.BACKENDS, reason="MKL Pardiso not installed")
def test_pardiso_mixed_precision_falls_back_to_double():
    """A matrix too ill-conditioned for float32 factors (κ ≈ 4e9: a 1-D Neumann Laplacian plus
    1e-9 I, where float32 rounding of the entries already changes the matrix more than the
    shift) is factorised again in float64, and the answer is still right."""
    m = 200
    T = sp.diags([-np.ones(m - 1), np.r_[1.0, 2 * np.ones(m - 2), 1.0], -np.ones(m - 1)], [-1, 0, 1])
    A = (T + 1e-9 * sp.identity(m)).tocsr()
    be, data, A = _make("pardiso", A)
    b = np.random.default_rng(6).standard_normal(m)
    x = be.solve(data, b)
    info = be.info()
    assert info["double_fallbacks"] == 1 and info["precision"] == "double"
    xd = np.linalg.solve(A.toarray(), b)
    assert np.linalg.norm(x - xd) <= 1e-6 * np.linalg.norm(xd)  # κ·ε64 ≈ 1e-6
    # the next solve with the same values keeps the float64 factors (no second factorisation)
    n_fact = be.factorizations
    be.solve(data, 2 * b)
    assert be.factorizations == n_fact and be.info()["double_fallbacks"] == 1


@pytest.mark.skipif("pardiso" not in linear.BACKENDS, reason="MKL Pardiso not installed")
def test_accuracy_stops_refinement_early():
    """A solve with an ``accuracy`` (a Newton direction) meets it, with fewer refinement steps
    of the float32 factors than the working-precision solve of the same system."""
    A = elasticity_2d(24)
    b = np.random.default_rng(7).standard_normal(A.shape[0])
    steps = {}
    for acc in (None, 1e-8):
        be, data, A = _make("pardiso", A)
        x = be.solve(data, b, accuracy=acc)
        steps[acc] = be.info()["mixed_refinement_steps"]
        assert _relres(A, x, b) <= (1e-8 if acc else 1e-13)
        assert be._accuracy is None  # the setting lasts one solve
    assert steps[1e-8] < steps[None], steps
