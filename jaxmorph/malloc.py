"""Give large freed blocks back to the operating system (glibc), so that the peak memory of a
solve is what it uses, not what set-up once used.

glibc serves a request above its *mmap threshold* with its own ``mmap`` and returns it to the
system on ``free``; smaller ones come from the heap, which rarely shrinks. The threshold starts at
128 KiB but rises to the size of every mmapped block freed (up to 32 MiB), so after numpy has
freed a few 10–50 MB temporaries (building a pattern, a scatter index, the CSR copies of the
host solver) every later block below that size stays in the heap after it is freed. On the
46,875-DOF growth cube that left ~130 MiB of dead heap in the solve's peak (benchmarks/README.md,
"Memory"). :func:`enable_default`, run by ``import jaxmorph``, fixes the threshold at 4 MiB
(``mallopt(M_MMAP_THRESHOLD)``, which also stops it rising): a block that large costs one
``mmap``, negligible against filling it.

``JAXMORPH_MMAP_THRESHOLD`` sets another size in bytes, ``off`` (or ``0``) leaves malloc alone;
so does a ``MALLOC_MMAP_THRESHOLD_`` the process was started with (glibc's own setting wins), and
any C library other than glibc.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["DEFAULT_THRESHOLD", "enable_default", "set_mmap_threshold"]

#: bytes; blocks at least this large are mmapped and returned to the system when freed
DEFAULT_THRESHOLD = 4 * 2**20
_M_MMAP_THRESHOLD = -3  # glibc <malloc.h>
_OFF = {"0", "off", "none", "false", "no"}


def set_mmap_threshold(nbytes: int) -> bool:
    """``mallopt(M_MMAP_THRESHOLD, nbytes)``; False where the C library has no such call."""
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # glibc only: its mallopt codes are the ones used here
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, int(nbytes)))


def enable_default() -> int | None:
    """What ``import jaxmorph`` does; returns the threshold set (None: malloc left alone)."""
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
    return nbytes if set_mmap_threshold(nbytes) else None
