"""Batched, sharded and resumable parameter sweeps.

* A grid ``'lz=0.8:1.3:11,lr=0.8:1.2:5'`` is the Cartesian product of ``linspace`` axes.
* Points are evaluated in fixed-size batches by one compiled ``vmap`` of the forward model (the
  last batch is padded, so nothing recompiles). With several devices the batch axis is split by
  ``jax.shard_map`` over a device mesh (each device solves its share with its own host callbacks);
  with several processes (``jax.distributed.initialize``) each process takes every
  ``process_count``-th point and writes its own ``.rankN`` file.
* Each finished point is one JSON line, flushed and fsynced after its batch. A killed run leaves
  at most one truncated last line; ``resume=True`` drops it and skips every finished point, so
  nothing is lost or duplicated. Failed points are written with their reason, never dropped.
"""

from __future__ import annotations

import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.io.records import atomic_write_text


def parse_grid(spec: str) -> tuple[list[str], np.ndarray]:
    """``'lz=0.8:1.3:11,lr=0.8:1.2:5'`` → (names, points (M, P)); ``name=v`` is a single value."""
    names, axes = [], []
    for part in filter(None, (p.strip() for p in spec.split(","))):
        if "=" not in part:
            raise ParameterError(f"grid axis {part!r} must look like NAME=START:STOP:N or NAME=VALUE")
        name, rng = (s.strip() for s in part.split("=", 1))
        bits = rng.split(":")
        try:
            if len(bits) == 1:
                vals = np.array([float(bits[0])])
            elif len(bits) == 3:
                vals = np.linspace(float(bits[0]), float(bits[1]), int(bits[2]))
            else:
                raise ValueError
        except ValueError:
            raise ParameterError(f"grid axis {part!r}: expected START:STOP:N with N an integer") from None
        if name in names:
            raise ParameterError(f"grid axis {name!r} given twice")
        if vals.size == 0 or not np.all(np.isfinite(vals)):
            raise ParameterError(f"grid axis {name!r} has no (finite) values")
        names.append(name)
        axes.append(vals)
    if not names:
        raise ParameterError("empty grid")
    pts = np.array(list(itertools.product(*axes)), dtype=np.float64)
    return names, pts


def point_key(names: Sequence[str], values) -> str:
    return ";".join(f"{n}={float(v):.12g}" for n, v in zip(names, values))


def read_results(path) -> list[dict]:
    """All complete records of a sweep file (a truncated last line from a kill is ignored);
    with several ranks, pass the base path and the ``.rankN`` files are read too."""
    path = Path(path)
    files = [path] if path.exists() else []
    files += sorted(path.parent.glob(path.stem + ".rank*" + path.suffix))
    out = []
    for f in files:
        for line in f.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _repair(path: Path) -> None:
    """Rewrite ``path`` without a truncated last line (atomically)."""
    if not path.exists():
        return
    text = path.read_text()
    lines = text.splitlines()
    good = []
    for line in lines:
        try:
            json.loads(line)
            good.append(line)
        except json.JSONDecodeError:
            pass
    if len(good) != len(lines) or (text and not text.endswith("\n")):
        atomic_write_text(path, "".join(g + "\n" for g in good))


def batched_evaluator(point_fn: Callable, n_params: int, batch_size: int, devices=None) -> Callable:
    """Compile ``point_fn(theta (P,)) -> dict of scalars`` once for batches of ``batch_size``.

    With several ``devices`` the batch is split across them with ``jax.shard_map``; the batch
    size is rounded up to a multiple of the device count.
    """
    devices = list(devices) if devices is not None else jax.local_devices()
    batched = jax.vmap(point_fn)
    if len(devices) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

        mesh = Mesh(np.array(devices), ("batch",))
        # check_vma=False: the solver's loop carries start replicated and become per-device
        fn = jax.jit(jax.shard_map(batched, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"),
                                   check_vma=False))
        sharding = NamedSharding(mesh, P("batch"))
        batch_size = -(-batch_size // len(devices)) * len(devices)

        def run(thetas):
            return fn(jax.device_put(jnp.asarray(thetas), sharding))
    else:
        fn = jax.jit(batched)

        def run(thetas):
            return fn(jnp.asarray(thetas))

    run.batch_size = batch_size
    run.n_devices = len(devices)
    return run


def _progress(done, total, t0, stream=sys.stderr):
    frac = done / max(total, 1)
    bar = "#" * int(30 * frac)
    el = time.perf_counter() - t0
    eta = el / frac - el if frac > 0 else float("nan")
    stream.write(f"\r[sweep] [{bar:<30}] {done}/{total}  {el:6.1f} s  eta {eta:6.1f} s")
    stream.flush()
    if done >= total:
        stream.write("\n")


def run_sweep(point_fn: Callable, names: Sequence[str], points: np.ndarray, out, batch_size: int = 8,
              resume: bool = False, progress: bool = True, devices=None, evaluator=None) -> list[dict]:
    """Evaluate ``point_fn`` at every row of ``points``; append one JSON line per point to ``out``.

    ``point_fn(theta)`` returns a dict of scalar arrays; the key ``ok`` (bool) marks success and
    an optional ``t_reached`` the continuation parameter reached. Returns this run's records.
    """
    out = Path(out)
    pi, pc = jax.process_index(), jax.process_count()
    if pc > 1:
        out_rank = out.with_name(f"{out.stem}.rank{pi}{out.suffix}")
    else:
        out_rank = out
    if out_rank.exists() and not resume:
        raise FileExistsError(f"{out_rank} exists: pass resume=True (--resume) to continue it, or another output")
    out_rank.parent.mkdir(parents=True, exist_ok=True)
    _repair(out_rank)
    done = {r["key"] for r in read_results(out)} if resume else set()
    keys = [point_key(names, p) for p in points]
    todo = [i for i, k in enumerate(keys) if k not in done][pi::pc]
    run = evaluator or batched_evaluator(point_fn, points.shape[1], batch_size, devices)
    bs = run.batch_size
    records = []
    t0 = time.perf_counter()
    progress = progress and len(todo) > 0
    if progress:
        _progress(0, len(todo), t0)
    with open(out_rank, "a") as f:
        for start in range(0, len(todo), bs):
            idx = todo[start:start + bs]
            batch = points[idx]
            pad = bs - len(idx)
            if pad:
                batch = np.vstack([batch, np.repeat(batch[-1:], pad, axis=0)])
            tb = time.perf_counter()
            try:
                res = jax.device_get(run(batch))
                err = None
            except (RuntimeError, FloatingPointError) as exc:
                # a run-time failure of the whole batch (e.g. a host solver error): record every
                # point with it; programming errors (TypeError...) propagate
                res, err = None, f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}"
            sec = (time.perf_counter() - tb) / len(idx)
            for j, i in enumerate(idx):
                rec = dict(key=keys[i], params=dict(zip(names, map(float, points[i]))), seconds=sec)
                if res is None:
                    rec.update(ok=False, reason=err, metrics={})
                else:
                    metrics = {k: float(np.asarray(v)[j]) for k, v in res.items() if k != "ok"}
                    ok = bool(np.asarray(res.get("ok", True))[j])
                    finite = all(np.isfinite(v) for k, v in metrics.items() if k != "t_reached")
                    reason = None
                    if not ok:
                        reason = (f"Newton/continuation did not converge (t reached "
                                  f"{metrics.get('t_reached', float('nan')):.3g})")
                    elif not finite:
                        reason = "non-finite metric"
                    rec.update(ok=ok and finite, reason=reason, metrics=metrics)
                f.write(json.dumps(rec) + "\n")
                records.append(rec)
            f.flush()
            os.fsync(f.fileno())
            if progress:
                _progress(min(start + bs, len(todo)), len(todo), t0)
    return records
