"""Parameter sweeps: path-following through the grid, chains of Dask tasks, resumable JSONL.

* A grid ``'lz=0.8:1.3:11,lr=0.8:1.2:5'`` is the Cartesian product of ``linspace`` axes (every
  stretch ratio must be > 0).
* The points are ordered along a boustrophedon path (:func:`path_order`: neighbours on the path
  are neighbours in the grid) and cut into chunks of consecutive points (on Dask, one per
  worker). A chunk's first point is solved cold, each next one path-followed from its
  neighbour's equilibrium (:meth:`jaxmorph.model.Model.solve` with a start); a point whose
  warm solve fails is retried cold, and if that fails too it is recorded with its reason.
* Chunks run in-process (``workers=0``) or on Dask as a chain of tasks of ~8 points, each handed
  its predecessor's last equilibrium: on an in-process ``LocalCluster`` of ``workers``
  processes, threads per worker set so that MKL and XLA do not oversubscribe the cores, or on an
  existing cluster (``scheduler=ADDRESS``; e.g. SLURM/PBS through dask-jobqueue). Each worker
  builds the model once from its :class:`ModelSpec` and keeps it, with its compiled solver (loaded
  from the persistent compilation cache when another process compiled it), for its lifetime.
* The client is the one writer, into the run store (:class:`~jaxmorph.io.store.RunStore`,
  SQLite beside ``sweep.jsonl``): each finished chunk's or task's points in one transaction, keyed
  by their exact float64 values, so a run killed at any moment keeps every finished task and none
  twice; ``resume=True`` skips the stored points and refuses a store of another run (model,
  names, grid). ``sweep.jsonl`` is rewritten from the store after each task, complete at every
  moment. A killed worker loses nothing: the scheduler reruns its tasks, whose records the client
  writes once, when each completes. Local clusters are :mod:`jaxmorph.inverse.cluster`.
"""

from __future__ import annotations

import itertools
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.io.confined import input_file
from jaxmorph.io.parse import parse_number
from jaxmorph.io.store import RunStore, readable_key, value_key
from jaxmorph.study import ProgressBar


#: the largest grid one sweep takes (points in all), and points on one axis: beyond them a
#: sweep would run for months or exhaust memory before its first point
MAX_GRID_POINTS = 1_000_000
MAX_AXIS_POINTS = 100_000


def parse_grid(spec: str) -> tuple[list[str], np.ndarray]:
    """``'lz=0.8:1.3:11,lr=0.8:1.2:5'`` → (names, points (M, P)); ``name=v`` is a single value."""
    names, axes = grid_axes(spec)
    return names, np.array(list(itertools.product(*axes)), dtype=np.float64)


def grid_axes(spec: str) -> tuple[list[str], list[np.ndarray]]:
    """(names, axis values) of a grid spec; every value must be finite (the model checks each
    parameter's own domain)."""
    names, axes = [], []
    for part in filter(None, (p.strip() for p in spec.split(","))):
        if "=" not in part:
            raise ParameterError(f"grid axis {part!r} must look like NAME=START:STOP:N or NAME=VALUE")
        name, rng = (s.strip() for s in part.split("=", 1))
        bits = rng.split(":")
        if len(bits) not in (1, 3) or not name:
            raise ParameterError(f"grid axis {part!r}: expected NAME=START:STOP:N with N an integer ≥ 1, or NAME=VALUE")
        if len(bits) == 1:
            vals = np.array([parse_number(bits[0], what=f"grid axis {name}")])
        else:
            if not re.fullmatch(r"\s*\d{1,7}\s*", bits[2]) or not 1 <= int(bits[2]) <= MAX_AXIS_POINTS:
                raise ParameterError(f"grid axis {part!r}: expected START:STOP:N with N an integer in 1..{MAX_AXIS_POINTS}")
            a, b = (parse_number(x, what=f"grid axis {name}") for x in bits[:2])
            vals = np.linspace(a, b, int(bits[2]))
        if name in names:
            raise ParameterError(f"grid axis {name!r} given twice")
        if not np.all(np.isfinite(vals)):
            raise ParameterError(f"grid axis {name!r} has non-finite values")
        names.append(name)
        axes.append(vals)
    if not names:
        raise ParameterError("empty grid")
    total = int(np.prod([a.size for a in axes], dtype=np.float64))
    if total > MAX_GRID_POINTS:
        raise ParameterError(f"grid of {total} points: at most {MAX_GRID_POINTS} points in one sweep (split it)")
    return names, axes


def path_order(shape: Sequence[int]) -> np.ndarray:
    """Indices (row-major, as ``itertools.product``) of a grid of ``shape`` along a boustrophedon
    path: consecutive entries differ in one axis by one step."""
    shape = tuple(int(n) for n in shape)
    if len(shape) == 1:
        return np.arange(shape[0])
    inner = path_order(shape[1:])
    m = int(np.prod(shape[1:]))
    return np.concatenate([i * m + (inner if i % 2 == 0 else inner[::-1]) for i in range(shape[0])])


# ---------------------------------------------------------------------------------------------
# what a worker runs
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModelSpec:
    """How to build a model (picklable, hashable): :func:`jaxmorph.models.build` of ``name`` with
    ``options``, then the defaults ``values`` (``--set``) replaced."""

    name: str
    options: tuple = field(default_factory=tuple)  # sorted (key, value) pairs
    values: tuple = field(default_factory=tuple)  # sorted (name, value) pairs
    #: the backend ``Auto()`` resolves to in the worker (the client's :func:`jaxmorph.configure`)
    solver: str | None = None

    @classmethod
    def of(cls, name: str, values: dict | None = None, solver: str | None = None, **options) -> "ModelSpec":
        return cls(str(name), tuple(sorted((k, v) for k, v in options.items() if v is not None)),
                   tuple(sorted((values or {}).items())), solver)

    def build(self):
        from jaxmorph.models import build

        model = build(self.name, **dict(self.options))
        return model.replace(dict(self.values)) if self.values else model


_BUILT: dict = {}  # models built in this process, by spec (a worker builds each once)


def _model_for(spec: ModelSpec):
    if spec not in _BUILT:
        _BUILT[spec] = spec.build()
    return _BUILT[spec]


def _failure_text(status) -> str:
    return (f"Newton/continuation did not converge (growth reached t = {float(status.t_reached):.3g} "
            f"after {int(status.attempts)} attempts)")


#: the point whose solve was the last one of this process (its factors are the held ones)
_LAST_SOLVED: dict = {"key": None}


def _theta_key(theta) -> bytes:
    return np.asarray(theta, np.float64).tobytes()


def solve_point(model, theta, prev=None, names: Sequence[str] | None = None) -> tuple[dict, tuple | None]:
    """One sweep point: ``model`` path-followed from ``prev = (theta, u)`` (None: a cold solve);
    a failed warm solve is retried cold. Returns (record, the start for the next point: this
    equilibrium, or ``prev`` where this point failed). When ``prev`` was this process's last
    solve, its factors are still held and the predictor uses them (``fresh``). ``names``: the
    Model parameters the entries of ``theta`` are."""
    import jax

    from jaxmorph.model import Model

    theta = np.asarray(theta, np.float64)
    t0 = time.perf_counter()
    rec = dict(iterations=0, warm=False)
    state = prev
    try:
        if not isinstance(model, Model):
            m = {k: float(np.asarray(v)) for k, v in jax.device_get(model(theta)).items()}
            ok = bool(m.pop("ok", True))
            reason = None if ok else "Newton/continuation did not converge"
        else:
            fresh = prev is not None and _LAST_SOLVED["key"] == _theta_key(prev[0])
            _LAST_SOLVED["key"] = None
            th = dict(zip(names, theta))
            start = None if prev is None else (dict(zip(names, prev[0])), prev[1])
            u, st = model.solve(th, start, fresh=fresh)
            if prev is not None and not bool(st.converged):
                u, st = model.solve(th)  # retried cold
            ok = bool(st.converged)
            rec.update(iterations=int(st.iterations), warm=bool(st.warm))
            m = {k: float(v) for k, v in jax.device_get(model.metrics_at_jit(th, u)).items()} if ok else {}
            reason = None if ok else _failure_text(st)
            if ok:
                state = (theta, np.asarray(u))
                _LAST_SOLVED["key"] = _theta_key(theta)
    except ParameterError as exc:  # a point outside a parameter's domain: recorded, not run
        ok, m, reason = False, {}, str(exc)
    except (RuntimeError, FloatingPointError, ArithmeticError) as exc:
        from jaxmorph.solve.hostcall import stop_requested

        if stop_requested() is not None:  # a signal stopped the solve: the run ends, the point is not recorded
            raise
        # a run-time failure of this point (e.g. a host solver error); programming errors propagate
        ok, m, reason = False, {}, f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}"
    if ok and not all(np.isfinite(v) for v in m.values()):
        ok, reason = False, "non-finite metric"
    rec.update(ok=ok, reason=reason, metrics=m, seconds=time.perf_counter() - t0)
    return rec, state


def run_chunk(model, points: np.ndarray, names: Sequence[str] | None = None) -> list[dict]:
    """Path-follow ``model`` through ``points`` (C, P) in this process: one record per point with
    ``ok``, ``reason``, ``metrics``, ``seconds``, ``iterations`` and ``warm`` (path-followed, no
    cold fallback). ``model`` is a Model, a :class:`ModelSpec` (built once per process)
    or a plain function ``theta -> dict`` of scalars with an optional ``ok`` (no path-following);
    ``names``: the Model parameters of the columns of ``points``."""
    return run_link(model, points, None, names)[0]


def run_link(spec: "ModelSpec", points: np.ndarray, prev_result=None,
             names: Sequence[str] | None = None) -> tuple[list[dict], tuple | None]:
    """A Dask task: a few consecutive points of a chain, path-followed from the previous task's
    result ``(records, state)`` (None: the chain's cold start). Returns ``(records, state)``.

    A task holds several points because the worker's communication with the client while it
    solves slows its solves (its event loop and the solver's host calls share one core and the
    GIL): per-point tasks took 0.45 s a point against 0.33 s on the coarse stomach."""
    from jaxmorph.settings import configure

    # a worker is part of a CLI run: every program cached, malloc tuned, the client's solver
    configure(cache=True, malloc=True, min_compile_seconds=0.0, linear_solver=spec.solver if isinstance(spec, ModelSpec) else None)
    model = _model_for(spec) if isinstance(spec, ModelSpec) else spec
    state = None if prev_result is None else prev_result[1]
    out = []
    for theta in np.asarray(points, np.float64):
        rec, state = solve_point(model, theta, state, names)
        out.append(rec)
    return out, state


# ---------------------------------------------------------------------------------------------
# results file
# ---------------------------------------------------------------------------------------------
def read_results(path) -> list[dict]:
    """All complete records of a sweep's JSONL export (a truncated or foreign line is ignored)."""
    path = Path(path)
    if not path.exists():
        return []
    input_file(path, "sweep file")  # a pipe or device in its place is not read
    out = []
    with open(path, "rb") as f:
        for raw in f:
            try:
                rec = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, ValueError, RecursionError):
                continue
            if isinstance(rec, dict) and isinstance(rec.get("key"), str):
                out.append(rec)
    return out


def store_path(out) -> Path:
    """The run store of the sweep whose JSONL export is ``out``."""
    return Path(out).with_suffix(".sqlite")


def sweep_identity(model, names: Sequence[str], points: np.ndarray) -> dict:
    """What makes a sweep the same run: the model (constructor, options and set values), the
    parameter names, the grid (its exact values) and the code version."""
    import hashlib
    import importlib.metadata

    try:
        version = importlib.metadata.version("jaxmorph")
    except importlib.metadata.PackageNotFoundError:  # a source tree on PYTHONPATH
        version = "unknown"

    if isinstance(model, ModelSpec):
        m = dict(name=model.name, options=[list(o) for o in model.options], values=[list(v) for v in model.values])
    else:
        m = dict(name=f"{type(model).__module__}.{getattr(model, '__qualname__', type(model).__qualname__)}")
    pts = np.ascontiguousarray(np.asarray(points, dtype="<f8"))
    return dict(model=m, names=list(names), grid=dict(points=int(pts.shape[0]),
                                                       sha1=hashlib.sha1(pts.tobytes()).hexdigest()),
                version=version)


def _adopt_jsonl(store: RunStore, out: Path, names: Sequence[str], points: np.ndarray) -> None:
    """An export of an earlier run without a store (an older jaxmorph): its complete records of
    this grid's points go into the new store, so that a resume keeps them."""
    wanted = {value_key(p) for p in points}
    items = []
    for r in read_results(out):
        p = r.get("params")
        if not isinstance(p, dict) or sorted(p) != sorted(names):
            continue
        try:
            v = [float(p[n]) for n in names]
        except (TypeError, ValueError):
            continue
        if value_key(v) in wanted and np.all(np.isfinite(list(r.get("metrics", {}).values()) or [0.0])):
            items.append((v, dict(r, key=readable_key(names, v))))
    if items:
        store.put_many(items)


# ---------------------------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------------------------
def default_chunk_size(n_points: int, workers: int, distributed: bool = True) -> int:
    """On Dask, one path-followed chain per worker (each chain starts cold, ~3 warm points'
    time), at most 256 points long; in process, chunks of 32 points (what a killed run may redo)."""
    if not distributed:
        return int(min(32, max(1, n_points)))
    return int(min(256, max(1, -(-n_points // max(workers, 1)))))


def _links(idx: list, per_link: int = 8) -> list[list]:
    """A chain cut into tasks of about ``per_link`` points (progress and what a killed worker loses)."""
    n = max(1, -(-len(idx) // per_link))
    size = -(-len(idx) // n)
    return [idx[i:i + size] for i in range(0, len(idx), size)]


def run_sweep(model, names: Sequence[str], points: np.ndarray, out, resume: bool = False, progress: bool = True,
              workers: int = 0, threads: int = 1, scheduler: str | None = None, client=None,
              chunk_size: int | None = None, on_chunk: Callable | None = None, store: RunStore | None = None) -> list[dict]:
    """Evaluate ``model`` at every row of ``points`` along a path, into the run store.

    ``model``: a :class:`ModelSpec` (required for Dask workers), a Model or a plain point
    function (in-process only); ``names``: its parameters, one per column of ``points``.
    ``workers = 0`` runs in this process; ``workers ≥ 1`` starts a local Dask cluster; ``scheduler``
    (an address) or ``client`` uses an existing one. Records go to the run store
    ``out.with_suffix(".sqlite")`` (:class:`~jaxmorph.io.store.RunStore`: exact keys, one
    transaction per task, a resume of another run refused), opened here unless ``store`` is given;
    ``out`` (``sweep.jsonl``) is rewritten from it after each task, a complete file at any moment.
    ``on_chunk(records)`` is called after each write (a chunk in process, a task on Dask).
    Returns this run's records, in grid order.
    """
    out = Path(out)
    if workers < 0 or threads < 1:
        raise ParameterError(f"workers must be ≥ 0 and threads ≥ 1, got {workers} and {threads}")
    points = np.asarray(points, np.float64)
    if store is None:
        if (out.exists() or store_path(out).exists()) and not resume:
            raise FileExistsError(f"{out} exists: pass resume=True (--resume) to continue it, or another output")
        with RunStore(store_path(out), sweep_identity(model, names, points), resume) as st:
            return run_sweep(model, names, points, out, resume, progress, workers, threads, scheduler, client,
                             chunk_size, on_chunk, st)
    if resume and out.exists() and not store.records():
        _adopt_jsonl(store, out, names, points)
    keys = [readable_key(names, p) for p in points]
    done = store.done()
    order = _path(points)
    todo = [i for i in order if value_key(points[i]) not in done]
    distributed = scheduler is not None or client is not None or workers >= 1
    if distributed and not isinstance(model, ModelSpec):
        raise ParameterError("a Dask sweep needs a ModelSpec (workers build the model themselves)")

    def cut(workers_total):
        cs = chunk_size or default_chunk_size(len(todo), workers_total, distributed)
        return [todo[i:i + cs] for i in range(0, len(todo), cs)]

    records: list[dict] = []
    bar = ProgressBar("sweep", len(todo), progress)

    def write(idx, recs):
        batch = [(points[i], dict(key=keys[i], params=dict(zip(names, map(float, points[i]))), **r))
                 for i, r in zip(idx, recs)]
        store.put_many(batch)  # one transaction: a kill keeps the whole task or none of it
        store.export_jsonl(out)
        records.extend(rec for _, rec in batch)
        if bar is not None:
            bar.update(len(idx))
        if on_chunk is not None:
            on_chunk(recs)

    store.export_jsonl(out)
    if not distributed:
        for idx in cut(1):
            write(idx, run_chunk(model, points[idx], names))
    else:
        from distributed import Client, as_completed

        from jaxmorph.inverse.cluster import local_cluster

        own_cluster = None
        if client is None:
            pin = None
            if scheduler is None:
                own_cluster, pin = local_cluster(workers, threads)
            client = Client(scheduler or own_cluster, set_as_default=False)
            if pin is not None:
                client.register_plugin(pin)
        try:
            # each chunk is a chain of tasks of a few points, each started from its predecessor's
            # last equilibrium; Dask runs a chain's next task where its input lies (the worker
            # that holds the factors), the client writes each task's points as it completes, and
            # a killed worker's tasks are rerun from the last state Dask still holds (earlier
            # chains first: a worker finishes its chain before it starts another)
            futures = {}
            for c, idx in enumerate(cut(max(1, sum(client.nthreads().values())))):
                prev = None
                for links in _links(idx):
                    prev = client.submit(run_link, model, points[links], prev, tuple(names), pure=False, priority=-c)
                    futures[prev] = links
            for fut in as_completed(list(futures), loop=client.loop):
                write(futures.pop(fut), fut.result()[0])
        finally:
            if own_cluster is not None:
                client.close()
                own_cluster.close()
    if bar is not None:
        bar.close()
    rank = {k: i for i, k in enumerate(keys)}
    return sorted(records, key=lambda r: rank[r["key"]])


def _path(points: np.ndarray) -> list[int]:
    """Row indices of ``points`` along a boustrophedon path when they form a full grid (in
    ``itertools.product`` order), else in their given order."""
    axes = [np.unique(points[:, j]) for j in range(points.shape[1])]
    shape = [a.size for a in axes]
    if int(np.prod(shape)) != len(points):
        return list(range(len(points)))
    grid = np.array(list(itertools.product(*axes)))
    if not np.array_equal(grid, points):
        return list(range(len(points)))
    return path_order(shape).tolist()
