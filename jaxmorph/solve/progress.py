"""Progress reports from inside a compiled continuation to a host-side callback.

A custom call with a side effect (:mod:`jaxmorph.solve.hostcall`, so the program stays in the
persistent cache) carries a traced integer token; the token picks the sink that
:func:`progress_sink` registered for the duration of one :func:`jaxmorph.solve.solve` call.
"""

from __future__ import annotations

import itertools
import threading
from contextlib import contextmanager
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph.solve.hostcall as hostcall

__all__ = ["emit", "progress_sink"]

_SINKS: dict[int, object] = {}
_TOKENS = itertools.count(1)
_SINKS_LOCK = threading.Lock()


def _progress_target(args, rets, attrs) -> None:
    rets[0][...] = 0
    sink = _SINKS.get(int(args[0]))
    if sink is not None:
        sink(*(np.asarray(v).item() for v in args[1:]))


hostcall.register("jaxmorph_progress", _progress_target)


@contextmanager
def progress_sink(sink: Callable) -> Iterator[int]:
    """Register ``sink(*values)`` for the ``with`` block; yields its token (an int)."""
    token = next(_TOKENS)
    with _SINKS_LOCK:
        _SINKS[token] = sink
    try:
        yield token
    finally:
        with _SINKS_LOCK:
            _SINKS.pop(token, None)


def emit(token, *values):
    """Report ``values`` to the sink of ``token`` (a custom call with a side effect, so that the
    program stays cacheable); returns a zero that orders later work after the report."""
    vals = [jnp.asarray(token, jnp.int64)] + [jnp.asarray(v) for v in values]
    return hostcall.call("jaxmorph_progress", jax.ShapeDtypeStruct((), jnp.int64), *vals, has_side_effect=True)
