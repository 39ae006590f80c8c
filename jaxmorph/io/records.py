"""Atomic file writes and the JSON record of a run (inputs, sizes, iterations, timings, versions)."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

from jaxmorph.io.atomic import atomic_path

import numpy as np


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and ``os.replace``:
    a killed run leaves either the old file or the new one, never half of one."""
    path = Path(path)
    with atomic_path(path, ".tmp") as tmp:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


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


def environment() -> dict:
    """Versions of the interpreter and the numerical stack, and the machine."""
    import jax
    import scipy

    import jaxmorph

    out = dict(jaxmorph=jaxmorph.__version__, python=sys.version.split()[0], jax=jax.__version__,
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
