"""The run store: one SQLite file per resumable run (sweeps), transactional and keyed exactly.

* Every record is keyed by the exact float64 values of its parameters (their bytes, under a
  UNIQUE constraint): two points that differ in the 16th digit are two records, and a point is
  never written twice.
* The store holds the run's *identity* (model, parameter names, grid, options, code version). A
  resume whose identity differs is refused with what differs (:class:`RunMismatch`).
* One writer at a time: the store is locked (``flock`` on ``<store>.lock``, released by the OS if
  the process dies) for as long as it is open; a second writer is refused, naming the holder
  (:class:`StoreBusy`).
* Records are written in one transaction per task (:meth:`RunStore.put_many`), in WAL mode: a
  run killed at any moment leaves every finished task and no partial one.
* Non-finite numbers are refused at write time (a stored result is never NaN or inf).
* :meth:`RunStore.export_jsonl` / :meth:`RunStore.export_csv` write the records for users
  (atomically, as complete files).
"""

from __future__ import annotations

import csv
import io
import json
import os
import socket
import sqlite3
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.io.atomic import atomic_path
from jaxmorph.io.confined import input_file

__all__ = ["RunStore", "RunMismatch", "StoreBusy", "StoreError", "value_key", "readable_key"]

SCHEMA_VERSION = 1


class StoreError(ParameterError):
    """A run store cannot be used (not a store, unreadable, a record it refuses)."""


class RunMismatch(StoreError):
    """``--resume`` over a store of another run (model, names, grid or options differ)."""


class StoreBusy(StoreError):
    """Another process is writing to the store."""


def value_key(values) -> bytes:
    """The exact key of a parameter point: its float64 values' bytes (little-endian)."""
    return np.ascontiguousarray(np.asarray(values, dtype="<f8")).tobytes()


def readable_key(names: Sequence[str], values) -> str:
    """``name=value;...`` with each value's shortest exact decimal (``repr``): distinct for
    distinct float64 values."""
    return ";".join(f"{n}={float(v)!r}" for n, v in zip(names, values))


def _lock(path: Path):
    import fcntl

    f = open(path, "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise StoreBusy(f"run store {path.with_suffix('')} is being written by {holder}; wait for it to "
                        f"finish, or use another --out") from None
    f.seek(0)
    f.truncate()
    f.write(f"process {os.getpid()} on {socket.gethostname()}")
    f.flush()
    return f


class RunStore:
    """The store at ``path`` for a run of ``identity`` (a JSON-ready dict).

    ``resume=False``: the store must not exist. ``resume=True``: an existing store must have the
    same identity (else :class:`RunMismatch`); a missing one is created. Use as a context manager
    (or call :meth:`close`): the lock is held while it is open.
    """

    def __init__(self, path, identity: dict, resume: bool = False):
        self.path = Path(path)
        self.identity = json.loads(json.dumps(identity, sort_keys=True))  # JSON-normal form
        exists = self.path.exists()
        if exists:
            input_file(self.path, "run store", StoreError)
        if exists and not resume:
            raise StoreError(f"run store {self.path} exists: pass --resume to continue that run, or choose another "
                             f"--out")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lockfile = _lock(self.path.with_name(self.path.name + ".lock"))
        try:
            self.db = sqlite3.connect(str(self.path), timeout=30, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self._open(exists)
        except sqlite3.DatabaseError as err:
            self.close()
            raise StoreError(f"run store {self.path}: not a jaxmorph run store ({err})") from None
        except StoreError:
            self.close()
            raise

    def _open(self, exists: bool) -> None:
        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if exists and tables and not {"meta", "points"} <= tables:
            raise StoreError(f"run store {self.path}: not a jaxmorph run store (tables {sorted(tables)})")
        self.db.execute("BEGIN IMMEDIATE")
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT NOT NULL)")
        self.db.execute("CREATE TABLE IF NOT EXISTS points (seq INTEGER PRIMARY KEY AUTOINCREMENT, "
                        "key BLOB NOT NULL UNIQUE, record TEXT NOT NULL)")
        row = self.db.execute("SELECT v FROM meta WHERE k='identity'").fetchone()
        if row is None:
            self.db.execute("INSERT INTO meta VALUES ('identity', ?), ('schema', ?)",
                            (json.dumps(self.identity, sort_keys=True), str(SCHEMA_VERSION)))
            self.db.execute("COMMIT")
            return
        self.db.execute("COMMIT")
        try:
            old = json.loads(row[0])
        except ValueError:
            raise StoreError(f"run store {self.path}: its identity record is corrupt") from None
        diff = [k for k in sorted(set(old) | set(self.identity)) if old.get(k) != self.identity.get(k)]
        if diff:
            parts = [f"{k}: stored {_short(old.get(k))}, now {_short(self.identity.get(k))}" for k in diff]
            raise RunMismatch(f"run store {self.path} belongs to another run ({'; '.join(parts)}); --resume "
                              f"continues the same run only: use another --out")

    # -- records -----------------------------------------------------------------------------
    def done(self) -> set[bytes]:
        """The keys of every stored record."""
        return {bytes(r[0]) for r in self.db.execute("SELECT key FROM points")}

    def put_many(self, items: Iterable[tuple[object, dict]]) -> int:
        """Store ``(values, record)`` pairs in one transaction; a point already stored is kept as it
        was (not duplicated). Records with non-finite numbers are refused. Returns how many were new."""
        rows = []
        for values, rec in items:
            try:
                text = json.dumps(rec, allow_nan=False, sort_keys=True)
            except ValueError:
                raise StoreError(f"run store {self.path}: the record of {rec.get('key', np.ravel(values).tolist())} "
                                 f"holds a non-finite number; it is not stored") from None
            rows.append((value_key(values), text))
        cur = self.db.cursor()
        cur.execute("BEGIN IMMEDIATE")
        try:
            before = self.db.total_changes
            cur.executemany("INSERT OR IGNORE INTO points (key, record) VALUES (?, ?)", rows)
            new = self.db.total_changes - before
            cur.execute("COMMIT")
        except BaseException:
            cur.execute("ROLLBACK")
            raise
        return new

    def records(self) -> list[dict]:
        """Every record, in the order stored."""
        return [json.loads(r[0]) for r in self.db.execute("SELECT record FROM points ORDER BY seq")]

    # -- exports -----------------------------------------------------------------------------
    def export_jsonl(self, path) -> Path:
        text = "".join(json.dumps(r) + "\n" for r in self.records())
        with atomic_path(path) as tmp:
            Path(tmp).write_text(text)
        return Path(path)

    def export_csv(self, path, names: Sequence[str]) -> Path:
        recs = self.records()
        metrics = sorted({k for r in recs for k in r.get("metrics", {})})
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(list(names) + ["ok"] + metrics + ["reason"])
        for r in recs:
            p, m = r.get("params", {}), r.get("metrics", {})
            w.writerow([repr(p.get(n)) for n in names] + [int(bool(r.get("ok")))] +
                       [repr(m[k]) if k in m else "" for k in metrics] + [r.get("reason") or ""])
        with atomic_path(path) as tmp:
            Path(tmp).write_text(buf.getvalue())
        return Path(path)

    def close(self) -> None:
        db = getattr(self, "db", None)
        if db is not None:
            db.close()
            self.db = None
        lf = getattr(self, "_lockfile", None)
        if lf is not None:
            lf.close()  # releases the flock
            self._lockfile = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _short(v) -> str:
    s = json.dumps(v, sort_keys=True)
    return s if len(s) <= 120 else s[:117] + "..."
