"""The FFI custom-call bridge to host functions (jaxmorph.solve.hostcall): values in and out,
dtypes, vmap, errors, and that programs calling it are stored by the persistent cache."""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph  # noqa: F401 - x64
from jaxmorph.solve import hostcall


def _affine(args, rets, attrs):
    a, k = args
    rets[0][...] = float(attrs["scale"]) * a + k
    rets[1][...] = np.int32(a.size)


hostcall.register("jaxmorph_test_affine", _affine)


def _call(a, k, scale="2.5"):
    out = (jax.ShapeDtypeStruct(a.shape, jnp.float64), jax.ShapeDtypeStruct((), jnp.int32))
    return hostcall.call("jaxmorph_test_affine", out, a, k, scale=scale)


def test_values_shapes_dtypes_and_attributes():
    a = jnp.arange(6.0).reshape(2, 3)
    y, n = jax.jit(_call)(a, jnp.int64(7))
    np.testing.assert_array_equal(np.asarray(y), 2.5 * np.arange(6.0).reshape(2, 3) + 7)
    assert n.dtype == jnp.int32 and int(n) == 6
    y, _ = jax.jit(lambda a, k: _call(a, k, scale="-1"))(a, jnp.int64(0))
    np.testing.assert_array_equal(np.asarray(y), -np.arange(6.0).reshape(2, 3))


def test_inside_a_loop_and_under_vmap():
    def f(x):
        return jax.lax.fori_loop(0, 3, lambda i, x: _call(x, jnp.int64(1), "1")[0], x)

    np.testing.assert_array_equal(np.asarray(jax.jit(f)(jnp.zeros(4))), np.full(4, 3.0))
    xs = jnp.arange(8.0).reshape(4, 2)
    np.testing.assert_array_equal(np.asarray(jax.vmap(f)(xs)), np.asarray(xs) + 3.0)


def test_inputs_are_copies():
    kept = []

    def keep(args, rets, attrs):
        kept.append(args[0])
        rets[0][...] = args[0]

    hostcall.register("jaxmorph_test_keep", keep)
    f = jax.jit(lambda x: hostcall.call("jaxmorph_test_keep", jax.ShapeDtypeStruct(x.shape, x.dtype), x))
    f(jnp.ones(3)).block_until_ready()
    f(jnp.full(3, 5.0)).block_until_ready()
    np.testing.assert_array_equal(kept[0], np.ones(3))  # not overwritten by the second call's buffer


def test_an_exception_is_an_error_naming_it():
    def bad(args, rets, attrs):
        raise ValueError(f"the input {attrs['what']} is wrong")

    hostcall.register("jaxmorph_test_bad", bad)
    f = jax.jit(lambda x: hostcall.call("jaxmorph_test_bad", jax.ShapeDtypeStruct((), jnp.float64), x, what="K"))
    with pytest.raises(Exception, match="ValueError: the input K is wrong"):
        f(1.0).block_until_ready()


def test_unregistered_target_is_refused_at_trace():
    with pytest.raises(KeyError, match="not registered"):
        jax.jit(lambda x: hostcall.call("jaxmorph_no_such_target", jax.ShapeDtypeStruct((), jnp.float64), x))(1.0)


def test_a_solve_is_stored_by_the_persistent_cache(tmp_path):
    """The reason for the bridge: a Newton solve (which calls the host sparse solver) is written
    to the persistent cache and loaded by a second process."""
    script = textwrap.dedent(f"""
        import os, jax
        os.environ["JAXMORPH_CACHE_DIR"] = {str(tmp_path)!r}
        import jaxmorph, jaxmorph.compilation_cache as cc
        cc.enable(0.0)
        from jaxmorph.mesh import unit_square
        from jaxmorph.materials import NeoHookean
        from jaxmorph.constraints import symmetry
        from jaxmorph.solid import solid_problem
        from jaxmorph.solve import solve
        mesh = unit_square(3, "tri3")
        p = solid_problem(mesh, NeoHookean.from_E_nu(1.0, 0.3), [symmetry("left", 0), symmetry("bottom", 1)],
                          stretches=[1.5, 0.8, 1.0])
        r = solve(p)
        print(r.iterations)
    """)
    runs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert runs[0].stdout == runs[1].stdout
    solver_entries = [p.name for p in tmp_path.iterdir() if p.name.startswith("jit__solve_jit")]
    assert len(solver_entries) == 1, sorted(p.name for p in tmp_path.iterdir())
