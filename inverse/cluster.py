"""Local Dask clusters for sweeps: worker processes forked from a forkserver that has imported
jaxmorph, each limited to its own cores and threads (so that N workers × threads do not
oversubscribe the machine)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["worker_env", "PinCores", "WORKER_PRELOAD", "local_cluster"]


def worker_env(threads: int) -> dict:
    """Environment for a worker process with ``threads`` threads: MKL, OpenMP and XLA's CPU
    client limited to it, so that N workers × threads do not oversubscribe the cores."""
    t = str(int(threads))
    env = {"OMP_NUM_THREADS": t, "MKL_NUM_THREADS": t, "OPENBLAS_NUM_THREADS": t, "JAX_PLATFORMS": "cpu",
           "JAXMORPH_CACHE_DIR": str(Path(os.environ.get("JAXMORPH_CACHE_DIR",
                                                           Path.home() / ".cache" / "jaxmorph" / "xla")))}
    if threads == 1:
        env["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    return env


class PinCores(WorkerPlugin):
    """Dask worker plugin: worker k of a local cluster runs on cores [k·t, (k+1)·t) (mod the
    cores this process may use). XLA's CPU client sizes its thread pool from the process's CPU
    affinity, MKL and OpenMP from the environment; without pinning, N one-thread workers still
    start N XLA thread pools of every core each and oversubscribe them."""

    name = "jaxmorph-pin-cores"

    def __init__(self, threads: int, cores: Sequence[int]):
        self.threads, self.cores = int(threads), list(cores)

    def setup(self, worker):
        try:
            k = int(worker.name)
        except (TypeError, ValueError):  # not a LocalCluster worker: leave it alone
            return
        n = len(self.cores)
        os.sched_setaffinity(0, {self.cores[(k * self.threads + i) % n] for i in range(self.threads)})


#: what a worker needs before it builds a model; imported once, in the forkserver
WORKER_PRELOAD = ("numpy", "scipy.sparse", "distributed", "jax", "jax.numpy", "equinox", "jaxmorph",
                  "jaxmorph.models", "jaxmorph.inverse.sweep")


def _start_forkserver(env: dict) -> bool:
    """Start multiprocessing's forkserver with :data:`WORKER_PRELOAD` imported and ``env`` set,
    so that each worker process is a fork of an interpreter that has jax, jaxmorph and distributed
    imported already (~2.6 s of a worker's ~6.5 s start-up) instead of a fresh ``spawn``. Safe to
    fork: importing these starts no thread (JAX's CPU client, MKL and XLA's pools start on first
    use, in the worker, after the Nanny applied ``env``). The forkserver lives as long as this
    process; a later cluster with other ``env`` reuses it (only numpy's BLAS pool keeps the size
    of the first). False where there is no forkserver."""
    import multiprocessing
    from multiprocessing import forkserver

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    from distributed.utils import get_mp_context
    import dask

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        ctx = get_mp_context()  # distributed's own preload, set once; ours replaces it below
    ctx.set_forkserver_preload(list(WORKER_PRELOAD))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the forkserver's environment: BLAS pools sized at its numpy import
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return True


def local_cluster(workers: int, threads: int = 1):
    """An in-process Dask ``LocalCluster`` of ``workers`` processes × ``threads`` threads; returns
    (cluster, plugin to register: pins each worker to its own cores when they suffice). Workers
    are forked from a forkserver that has imported jaxmorph (:func:`_start_forkserver`)."""
    import dask
    from distributed import LocalCluster

    env = worker_env(threads)
    method = "forkserver" if _start_forkserver(env) else dask.config.get("distributed.worker.multiprocessing-method")
    # the Nanny reads the method when it starts a worker; one restarted after a kill (later,
    # outside this block) is spawned the default way: slower to start, otherwise the same
    with dask.config.set({"distributed.worker.multiprocessing-method": method}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, env=env,
                               dashboard_address=None, silence_logs=40)
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pin = PinCores(threads, cores) if cores and workers * threads <= len(cores) else None
    return cluster, pin
