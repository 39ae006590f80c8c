"""JAX's persistent compilation cache, on by default.

``enable()`` points JAX at ``$JAXMORPH_CACHE_DIR`` (default ``~/.cache/jaxmorph/xla``) so that a
second run — or a second Dask worker, or the next Python session — loads compiled programs
instead of compiling them again. ``import jaxmorph`` enables it for programs that take ≥ 0.5 s
to compile (:func:`enable_default`; the CLI stores every program), unless the process has a
cache folder of its own set already, or ``JAXMORPH_CACHE_DIR`` is ``off`` (or ``0``, ``none``,
empty): benchmarks of compilation time run with it off.
The solver programs are stored too: they reach the host sparse solver through XLA FFI custom
calls (:mod:`jaxmorph.solve.hostcall`), not through ``pure_callback``, whose programs JAX refuses
to store. A process still traces each program (about a second for a stomach solve) to find its
cache key.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


_OFF = {"", "0", "off", "none", "false", "no"}


def disabled() -> bool:
    """``JAXMORPH_CACHE_DIR`` says off."""
    v = os.environ.get("JAXMORPH_CACHE_DIR")
    return v is not None and v.strip().lower() in _OFF


def cache_dir() -> Path:
    return Path(os.environ.get("JAXMORPH_CACHE_DIR", Path.home() / ".cache" / "jaxmorph" / "xla"))


def enable_default() -> Path | None:
    """What ``import jaxmorph`` does: :func:`enable` with a 0.5 s threshold, unless switched off
    or the process already uses a cache folder of its own."""
    import jax

    if disabled() or jax.config.jax_compilation_cache_dir:
        return None
    return enable(0.5)


def enable(min_compile_seconds: float = 0.0) -> Path | None:
    """Enable the persistent cache (idempotent); returns its folder, or None if it cannot be used
    (a read-only home must not stop a run: a one-line note goes to stderr)."""
    import jax

    if disabled():
        return None
    cache = cache_dir()
    if (jax.config.jax_compilation_cache_dir == str(cache)
            and jax.config.jax_persistent_cache_min_compile_time_secs == min_compile_seconds):
        return cache  # already on: a config update would cost the next call of every jitted function
    try:
        cache.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_seconds)
    except Exception as exc:  # noqa: BLE001
        print(f"[jaxmorph] compilation cache disabled: {exc}", file=sys.stderr)
        return None
    return cache
