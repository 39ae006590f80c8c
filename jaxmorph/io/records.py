"""Atomic file writes and the JSON record of a run (inputs, sizes, iterations, timings, versions)."""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import sys
import time
from pathlib import Path

from jaxmorph.errors import ParameterError
from jaxmorph.io.confined import input_file
from jaxmorph.io.atomic import atomic_path

import numpy as np


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and ``os.replace``:
    a killed run leaves either the old file or the new one, never half of one."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


#: the JSON types a :func:`read_json_record` requirement may name
NUMBER = (int, float)


def read_json_record(path, required: dict | None = None) -> tuple[dict | None, str | None]:
    """The JSON object a previous run wrote to ``path``, or ``(None, why)`` when it cannot be
    used: missing, unreadable, not UTF-8, truncated or otherwise not JSON, not an object, or
    lacking a key of ``required`` (``{"key": type or tuple of types}``; a dotted key such as
    ``"width_ratios.endoderm"`` looks inside a nested object; ``NUMBER`` means int or float, a
    bool is none). Never raises for the file's content: resuming treats such a run as not done."""
    path = Path(path)
    try:
        input_file(path, "record")  # a pipe or device in its place is not read (it would block)
        raw = path.read_bytes()
    except ParameterError as exc:
        return None, str(exc)
    except FileNotFoundError:
        return None, f"{path} does not exist"
    except OSError as exc:
        return None, f"{path} cannot be read ({exc.strerror or exc})"
    try:
        obj = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return None, f"{path} is not UTF-8 text (byte {exc.start})"
    except ValueError as exc:  # json.JSONDecodeError, or a number too large
        return None, f"{path} is not valid JSON ({exc})"
    except RecursionError:
        return None, f"{path} is nested too deeply"
    if not isinstance(obj, dict):
        return None, f"{path} holds a JSON {type(obj).__name__}, not an object"
    for key, types in (required or {}).items():
        v = obj
        for part in key.split("."):
            if not isinstance(v, dict) or part not in v:
                return None, f"{path} lacks {key!r}"
            v = v[part]
        ts = types if isinstance(types, tuple) else (types,)
        if types is not None and (not isinstance(v, ts) or (isinstance(v, bool) and bool not in ts)):
            return None, f"{path}: {key!r} is {_type_names(type(v))}, not {_type_names(ts)}"
    return obj, None


def _type_names(types) -> str:
    ts = types if isinstance(types, tuple) else (types,)
    return " or ".join({"NoneType": "null"}.get(t.__name__, t.__name__) for t in ts)


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if hasattr(o, "__array__"):
        return np.asarray(o).tolist()
    return str(o)


def to_json(obj) -> str:
    return json.dumps(obj, indent=2, default=_default, allow_nan=True)


def atomic_write_json(path, obj) -> Path:
    return atomic_write_text(path, to_json(obj) + "\n")


def _version(package: str) -> str:
    # the installed distribution's version, not the package (io must import nothing above it)
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - run from a bare checkout
        return "unknown"


def environment() -> dict:
    """Versions of the interpreter and the numerical stack, and the machine."""
    import jax
    import scipy

    out = dict(jaxmorph=_version("jaxmorph"), python=sys.version.split()[0], jax=jax.__version__,
               numpy=np.__version__, scipy=scipy.__version__, platform=platform.platform(),
               machine=platform.machine(), cpu_count=os.cpu_count(),
               devices=[str(d) for d in jax.devices()])
    for mod in ("equinox", "meshio", "optax"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover - optional
            pass
    return out


def run_record(kind: str, inputs: dict, mesh=None, result=None, extra: dict | None = None) -> dict:
    """A JSON-ready record of one run."""
    rec = dict(kind=kind, created=time.strftime("%Y-%m-%dT%H:%M:%S%z"), inputs=inputs, environment=environment())
    if mesh is not None:
        rec["mesh"] = dict(cell_type=mesh.cell_type, n_points=mesh.n_points, n_cells=mesh.n_cells,
                           dofs=mesh.n_points * mesh.dim, regions=sorted(mesh.regions), units=mesh.units)
    if result is not None:
        rec["solve"] = result.summary()
    if extra:
        rec.update(extra)
    return rec
