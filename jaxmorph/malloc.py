"""Give large freed blocks back to the operating system (glibc), so that the peak memory of a
solve is what it uses, not what set-up once used.

glibc serves a request above its *mmap threshold* with its own ``mmap`` and returns it to the
system on ``free``; smaller ones come from the heap, which rarely shrinks. The threshold starts at
128 KiB but rises to the size of every mmapped block freed (up to 32 MiB), so after numpy has
freed a few 10–50 MB temporaries (building a pattern, a scatter index, the CSR copies of the
host solver) every later block below that size stays in the heap after it is freed. On the
46,875-DOF growth cube that left ~130 MiB of dead heap in the solve's peak (benchmarks/README.md,
"Memory at FEniCSx's on the cube"). :func:`enable_default`, run by ``import jaxmorph``, fixes the threshold at 4 MiB
(``mallopt(M_MMAP_THRESHOLD)``, which also stops it rising): a block that large costs one
``mmap``, negligible against filling it.

Compilation leaves its freed memory (LLVM's: ~200 MiB for the cube's solver) in small heap
blocks that no threshold returns; :func:`trim` (``malloc_trim``), called by a host solver when it
first analyses a pattern — right after the solver program was compiled — gives it back before the
factorisation needs memory (cube, empty compilation cache: peak 975 -> 786 MiB).

``JAXMORPH_MMAP_THRESHOLD`` sets another size in bytes, ``off`` (or ``0``) leaves malloc alone
(no threshold, no trim); so does a ``MALLOC_MMAP_THRESHOLD_`` the process was started with
(glibc's own setting wins), and any C library other than glibc.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["DEFAULT_THRESHOLD", "enable_default", "set_mmap_threshold", "trim"]

#: bytes; blocks at least this large are mmapped and returned to the system when freed
DEFAULT_THRESHOLD = 4 * 2**20
_M_MMAP_THRESHOLD = -3  # glibc <malloc.h>
_OFF = {"0", "off", "none", "false", "no"}
_enabled = False  # enable_default set the threshold: trim() may run


def _glibc():
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # glibc only: its mallopt codes are the ones used here
    except (OSError, AttributeError):
        return None
    return libc


def set_mmap_threshold(nbytes: int) -> bool:
    """``mallopt(M_MMAP_THRESHOLD, nbytes)``; False where the C library has no such call."""
    libc = _glibc()
    if libc is None:
        return False
    mallopt = libc.mallopt
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, int(nbytes)))


def enable_default() -> int | None:
    """What ``import jaxmorph`` does; returns the threshold set (None: malloc left alone)."""
    global _enabled
    _enabled = False
    if "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return None
    raw = os.environ.get("JAXMORPH_MMAP_THRESHOLD", "").strip().lower()
    if raw in _OFF:
        return None
    try:
        nbytes = int(raw) if raw else DEFAULT_THRESHOLD
    except ValueError:
        nbytes = DEFAULT_THRESHOLD  # a malformed value must not break the import
    if not 0 < nbytes <= 2**30:
        return None
    _enabled = set_mmap_threshold(nbytes)
    return nbytes if _enabled else None


def trim() -> bool:
    """``malloc_trim(0)``: free heap pages back to the system (a few ms); only where
    :func:`enable_default` set the threshold."""
    libc = _glibc() if _enabled else None
    if libc is None:
        return False
    libc.malloc_trim.argtypes, libc.malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int
    libc.malloc_trim(0)
    return True
