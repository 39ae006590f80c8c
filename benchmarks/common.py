"""Shared driver pieces of the benchmark scripts: peak memory and the resumable "parts" loop."""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path
from typing import Callable


def rss_mib() -> float:
    """Peak resident memory of this process so far, MiB (Linux ru_maxrss is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_parts(out: Path, parts: dict[str, Callable[[], dict]], resume: bool = False, always=()) -> dict:
    """Run each part and write the JSON ``out`` atomically after each one, so a killed run keeps
    what is done. With ``resume``, parts already in ``out`` are kept (except those in ``always``,
    which resume internally). Each part's dict gets its ``wall_seconds``."""
    from jaxmorph.io import atomic_write_json
    from jaxmorph.io.records import environment

    out = Path(out)
    data = json.loads(out.read_text()) if (resume and out.exists()) else {}
    data["environment"] = environment()
    for name, fn in parts.items():
        if resume and name in data and name not in always:
            print(f"[bench] {name}: kept from {out}")
            continue
        t0 = time.perf_counter()
        data[name] = fn()
        data[name]["wall_seconds"] = time.perf_counter() - t0
        atomic_write_json(out, data)
        print(f"[bench] {name} done in {data[name]['wall_seconds']:.0f} s -> {out}", flush=True)
    return data
