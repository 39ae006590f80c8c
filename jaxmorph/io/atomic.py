"""Atomic file replacement: a killed run leaves either the old file or the new one, never half.

The temporary file lives next to the target (same folder, so ``os.replace`` is atomic) under a
name that cannot be taken for a result: hidden, ending in ``.tmp`` whatever the target's
extension, and carrying the writer's host and process id::

    .<target name>.<host tag>-<pid>-<random>.tmp

A writer killed by SIGKILL cannot remove its temporary; the next write into the same folder
removes every such leftover whose writer is gone (same host, process no longer alive) — never
one a live writer (another thread, another process) is still filling. Temporaries of other hosts
(a shared file system) are removed only once they are a day old.

The final file gets the permissions the umask gives any new file (``0666 & ~umask``: 0644 under
022), like files written with ``open()``: the temporary is created with ``os.open(..., 0o666)``.
"""

from __future__ import annotations

import hashlib
import os
import re
import secrets
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "temporary_name", "remove_stale_temporaries", "is_temporary"]

#: a temporary of another host (shared file system) older than this is removed
FOREIGN_MAX_AGE = 24 * 3600.0
#: leftovers of the earlier mkstemp naming (``.<name>.<8 chars><suffix>``) older than this are removed
LEGACY_MAX_AGE = 3600.0

_TEMP = re.compile(r"^\.(?P<target>.+)\.(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-(?P<rand>[0-9a-f]{8})\.tmp$")
_cleaned: set[str] = set()
_cleaned_lock = threading.Lock()


def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


_HOST = _host_tag()


def temporary_name(target_name: str) -> str:
    """A fresh temporary file name for a file called ``target_name`` (see the module docstring)."""
    return f".{target_name}.{_HOST}-{os.getpid()}-{secrets.token_hex(4)}.tmp"


def is_temporary(name: str) -> bool:
    """Whether ``name`` is one of this module's temporary file names."""
    return _TEMP.match(name) is not None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    except OSError:
        return True
    return True


def remove_stale_temporaries(folder, legacy_name: str | None = None) -> list[Path]:
    """Remove the temporaries in ``folder`` left by writers that were killed; returns them.

    ``legacy_name``: also remove leftovers of the earlier naming for that target
    (``.<legacy_name>.XXXXXXXX<suffix>``) older than an hour."""
    folder = Path(folder)
    removed = []
    now = time.time()
    legacy = re.compile(rf"^\.{re.escape(legacy_name)}\.[a-z0-9_]{{8}}(\.tmp|\.vtu|\.png|\.tmp\.\w+)$") \
        if legacy_name else None
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TEMP.match(e.name)
        try:
            if m is not None:
                if m["host"] == _HOST:
                    stale = not _alive(int(m["pid"]))
                else:
                    stale = now - e.stat(follow_symlinks=False).st_mtime > FOREIGN_MAX_AGE
            elif legacy is not None and legacy.match(e.name):
                stale = now - e.stat(follow_symlinks=False).st_mtime > LEGACY_MAX_AGE
            else:
                continue
            if stale and e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:  # gone meanwhile, or not ours to remove
            continue
    return removed


def _clean_once(folder: Path, target_name: str) -> None:
    key = f"{os.getpid()}:{folder.resolve()}:{target_name}"
    with _cleaned_lock:
        if key in _cleaned:
            return
        _cleaned.add(key)
    remove_stale_temporaries(folder, legacy_name=target_name)


@contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path next to ``path``; on a clean exit it replaces ``path``, on an
    exception it is removed.

    The temporary's name always ends in ``.tmp`` (so a glob for results never matches it):
    writers must name their format explicitly (``file_format="vtu"``, ``format="png"``).
    ``suffix`` is accepted for compatibility and ignored. The first write into a folder (per
    process and target name) removes the temporaries that killed writers left there."""
    del suffix
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _clean_once(path.parent, path.name)
    tmp = None
    try:
        # created inside the try, its name known before it exists: a signal (KeyboardInterrupt,
        # Terminated) arriving at any point after the file is created removes it
        while True:
            tmp = str(path.parent / temporary_name(path.name))
            try:
                fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)  # the umask applies
            except FileExistsError:  # pragma: no cover - 32 random bits
                continue
            os.close(fd)
            break
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise
