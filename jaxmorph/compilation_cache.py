"""JAX's persistent compilation cache, as the CLI and sweep workers use it.

``enable()`` points JAX at ``$JAXMORPH_CACHE_DIR`` (default ``~/.cache/jaxmorph/xla``) so that a
second run — or a second Dask worker — loads compiled programs instead of compiling them again.
The solver programs are stored too: they reach the host sparse solver through XLA FFI custom
calls (:mod:`jaxmorph.solve.hostcall`), not through ``pure_callback``, whose programs JAX refuses
to store. A process still traces each program (about a second for a stomach solve) to find its
cache key. Call it before the first compilation; in the Python API it is opt-in
(``jaxmorph.compilation_cache.enable()``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def cache_dir() -> Path:
    return Path(os.environ.get("JAXMORPH_CACHE_DIR", Path.home() / ".cache" / "jaxmorph" / "xla"))


def enable(min_compile_seconds: float = 0.0) -> Path | None:
    """Enable the persistent cache (idempotent); returns its folder, or None if it cannot be used
    (a read-only home must not stop a run: a one-line note goes to stderr)."""
    import jax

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
