"""Process-wide settings that a library import never changes: :func:`configure` (the ``jaxmorph``
command and its sweep workers call it; ``jaxmorph.configure`` re-exports it)."""

from __future__ import annotations

__all__ = ["configure"]


def configure(cache: bool = True, malloc: bool = True, linear_solver: str | None = None,
              min_compile_seconds: float = 0.5) -> dict:
    """Turn on what a long run wants; returns what was set.

    Args:
        cache: JAX's persistent compilation cache (``$JAXMORPH_CACHE_DIR``, default
            ``~/.cache/jaxmorph/xla``) for programs that take at least ``min_compile_seconds`` to
            compile (0: every program), unless ``JAXMORPH_CACHE_DIR`` is ``off`` or the process
            chose a cache folder of its own.
        malloc: glibc's mmap threshold at 4 MiB, so that large freed blocks go back to the system
            (``JAXMORPH_MMAP_THRESHOLD`` sets another value, ``off`` none; a
            ``MALLOC_MMAP_THRESHOLD_`` of the process wins). Call it before large allocations.
        linear_solver: a backend name (``"pardiso"``, ``"superlu"``, ...) that ``Auto()`` resolves
            to in this process (``"auto"``: back to the measured choice); None leaves it.
    """
    import jax

    from jaxmorph import compilation_cache
    from jaxmorph import malloc as _malloc
    from jaxmorph.solve.pattern import set_default_backend

    out = {}
    if malloc:
        out["mmap_threshold"] = _malloc.enable_default()
    if cache:
        own = jax.config.jax_compilation_cache_dir  # a folder the process chose itself is left alone
        if not compilation_cache.disabled() and (not own or own == str(compilation_cache.cache_dir())):
            out["cache"] = compilation_cache.enable(min_compile_seconds)
    if linear_solver is not None:
        set_default_backend(linear_solver)
        out["linear_solver"] = linear_solver
    return out
