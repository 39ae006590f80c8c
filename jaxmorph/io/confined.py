"""Confined file reads: the one place that decides whether a path may be read.

Every reader of user files (meshes, targets, model files, resume records and stores) asks here
first, so that a file never makes jaxmorph read outside itself or hang:

* :func:`input_file` — the file is a regular file (not a folder, a named pipe, a socket or a
  device, which would block or stream forever), checked with ``stat`` before it is opened;
* :func:`referenced_file` — a file that another file names (an XDMF ``DataItem``'s binary or HDF5
  file, a model file's mesh) is relative, has no ``..`` component and resolves, symlinks
  followed, inside the referencing file's folder; and is a regular file;
* :func:`require_bytes` — it holds at least the bytes its declared shape needs, checked before
  anything is allocated for it.

Each refusal is the caller's error type (``error=``, e.g. MeshError) naming the file and what is
wrong.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path, PurePath

from jaxmorph.errors import ParameterError

__all__ = ["input_file", "referenced_file", "require_bytes", "file_kind"]


def file_kind(mode: int) -> str:
    """What a ``st_mode`` is, in words."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def _regular(path: Path, lead: str, error: type[Exception], absent: str, other: str) -> Path:
    """``path`` if it is an existing regular file; else ``error(lead + ...)``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error(f"{lead}{absent}does not exist") from None
    except OSError as err:
        raise error(f"{lead}{absent}cannot be read ({err.strerror or err})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{lead}{other}{file_kind(st.st_mode)}, not a regular file")
    return path


def input_file(path, what: str = "input file", error: type[Exception] = ParameterError) -> Path:
    """``path`` as a Path if it is an existing regular file (``stat`` follows symlinks); else
    ``error`` naming it and what it is."""
    p = Path(path)
    return _regular(p, f"{what} {p}: ", error, "", "is ")


def referenced_file(base, ref: str, what: str, error: type[Exception] = ParameterError,
                    prefix: str | None = None) -> Path:
    """The file ``ref`` that the file ``base`` names, confined to ``base``'s folder: relative, no
    ``..``, resolving (symlinks followed) inside that folder, and a regular file. Messages start
    with ``prefix`` (default the base file's path)."""
    base = Path(base)
    head = str(base) if prefix is None else prefix
    ref = (ref or "").strip()
    if not ref:
        raise error(f"{head}: {what} names no file")
    pure = PurePath(ref)
    if pure.is_absolute() or ref.startswith("~"):
        raise error(f"{head}: {what} names {ref!r}, an absolute path; files it refers to must lie in its "
                    f"own folder ({base.parent})")
    if ".." in pure.parts:
        raise error(f"{head}: {what} names {ref!r}, which leaves its folder ('..'); files it refers to must lie "
                    f"in {base.parent}")
    folder = base.parent.resolve()
    target = (base.parent / pure).resolve()
    try:
        target.relative_to(folder)
    except ValueError:
        raise error(f"{head}: {what} names {ref!r}, which resolves to {target}, outside its folder {folder} "
                    f"(a symbolic link out)") from None
    path = base.parent / pure
    return _regular(path, f"{head}: {what} refers to {path}, ", error, "which ", "which is ")


def require_bytes(path, nbytes: int, what: str, error: type[Exception] = ParameterError, offset: int = 0) -> None:
    """``error`` unless ``path`` holds at least ``offset + nbytes`` bytes."""
    size = os.stat(path).st_size
    if nbytes < 0 or offset < 0 or size < offset + nbytes:
        raise error(f"{what}: {path} holds {size} bytes, but its declared shape needs {nbytes}"
                    + (f" from byte {offset}" if offset else ""))
