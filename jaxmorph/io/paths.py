"""Output folders checked before any expensive work: a folder (or creatable as one) and writable."""

from __future__ import annotations

import os
from pathlib import Path

from jaxmorph.errors import ParameterError
from jaxmorph.io.atomic import temporary_name

__all__ = ["prepare_output_dir"]


def prepare_output_dir(path, what: str = "output folder") -> Path:
    """Create the folder ``path`` (and its parents) if needed and check that files can be
    written in it (a probe file is created and removed). Raises
    :class:`~jaxmorph.errors.ParameterError` naming ``what`` and the path otherwise: a file
    where the folder (or one of its parents) should be, no permission, a read-only file system.
    Cheap: meant to run before meshes are built and solves start, so that a bad output folder
    does not fail a run after its work is done."""
    if path is None or str(path).strip() == "":
        raise ParameterError(f"{what}: empty path")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ParameterError(f"{what} {p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        for parent in p.parents:  # the nearest existing ancestor: is it a file?
            if parent.exists() or parent.is_symlink():
                if not parent.is_dir():
                    raise ParameterError(f"{what} {p}: cannot create it, {parent} is a file, not a folder") from None
                break
        raise ParameterError(f"{what} {p}: cannot create the folder ({exc.strerror or exc})") from None
    if not p.is_dir():  # pragma: no cover - raced away
        raise ParameterError(f"{what} {p}: is not a folder")
    probe = p / temporary_name("jaxmorph-write-probe")
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        try:
            os.write(fd, b"probe\n")
        finally:
            os.close(fd)
    except OSError as exc:
        raise ParameterError(f"{what} {p}: cannot write files in it ({exc.strerror or exc})") from None
    finally:
        try:
            os.unlink(probe)
        except OSError:
            pass
    return p
