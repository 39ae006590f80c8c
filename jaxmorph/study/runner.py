"""The study driver: tasks run one after the other, resumable by input hash, summary after each."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from jaxmorph.io.records import read_json_record, to_json
from jaxmorph.study.progress import ProgressBar, sayer

__all__ = ["Study", "Task", "TaskRecord", "inputs_hash"]


def inputs_hash(inputs: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of ``inputs`` (sorted keys; numpy arrays and scalars
    as lists and numbers), so that inputs read back from a result file hash as they were written."""
    canonical = json.dumps(json.loads(to_json(inputs)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Task:
    """One run of a study: ``name`` (its output sub-folder ``<out>/<name>/``), the JSON-able
    ``inputs`` that decide whether a previous result can be reused, and the study's ``item``."""

    name: str
    inputs: Any
    item: Any = field(default=None, compare=False)  # the study's own description (a scenario, a case)


@dataclass
class TaskRecord:
    """The outcome of one task: ``ok`` (converged / status ok / passed), ``values`` (the study's
    record, as its files hold it), ``seconds`` (wall time of this run, 0 when ``reused``)."""

    name: str
    ok: bool
    values: dict
    seconds: float = 0.0
    reused: bool = False


@dataclass
class Study:
    """How one study resumes, reports and records its tasks.

    ``label`` prefixes the progress lines (``[stomach3d] ...``); ``out_dir`` holds
    ``<name>/result.json`` per task (None: no files, no resume); ``required`` is what a
    reusable result.json must hold (see :func:`jaxmorph.io.read_json_record`); ``inputs_of(old)``
    the inputs a previous result was run with (their :func:`inputs_hash` must equal the task's);
    ``ok_of(values)`` whether a result counts as done; ``check(old, path)`` an optional further test
    of a previous result (a reason it is unusable, or None); ``load(old)`` the record kept from it.
    """

    label: str
    out_dir: Path | None = None
    resume: bool = False
    required: Mapping[str, Any] = field(default_factory=dict)
    inputs_of: Callable[[dict], Any] = lambda old: old.get("inputs")
    ok_of: Callable[[dict], bool] = lambda values: bool(values.get("converged"))
    check: Callable[[dict, Path], str | None] | None = None
    load: Callable[[dict], dict] = dict
    say: Callable[[str], None] | None = print

    def __post_init__(self):
        self.say = sayer(self.say)

    def result_path(self, task: Task) -> Path | None:
        return None if self.out_dir is None else Path(self.out_dir) / task.name / "result.json"

    def previous(self, task: Task, where: str) -> dict | None:
        """The reusable previous result of ``task`` (resume), or None (with a line saying why
        where a result exists but cannot be used)."""
        path = self.result_path(task)
        if not self.resume or path is None or not path.exists():
            return None
        old, why = read_json_record(path, dict(self.required))
        if old is not None and self.check is not None:
            why = self.check(old, path)
            old = None if why else old
        if old is None:
            self.say(f"[{self.label}] {where}: previous result unusable ({why}); running it again")
            return None
        try:
            same = inputs_hash(self.inputs_of(old)) == inputs_hash(task.inputs) and self.ok_of(old)
        except Exception:  # a foreign or hand-edited file: not the same run
            same = False
        if not same:
            return None
        self.say(f"[{self.label}] {where}: done already ({path}), skipped (--resume)")
        return old

    def run(self, tasks: Sequence[Task], run_task: Callable[[Task], dict],
            after: Callable[[list[TaskRecord]], None] | None = None) -> list[TaskRecord]:
        """Run (or, resuming, reload) each task in order; ``after(records)`` follows every task
        that ran (the study rewrites its summary there). Returns the records in task order."""
        records: list[TaskRecord] = []
        bar = ProgressBar(self.label, len(tasks), enabled=True, terminal_only=True)
        try:
            for k, task in enumerate(tasks):
                where = f"{k + 1}/{len(tasks)} {task.name}"
                old = self.previous(task, where)
                if old is not None:
                    rec = TaskRecord(task.name, True, self.load(old), reused=True)
                else:
                    self.say(f"[{self.label}] {where} ...")
                    t0 = time.perf_counter()
                    values = run_task(task)
                    rec = TaskRecord(task.name, bool(self.ok_of(values)), values, time.perf_counter() - t0)
                records.append(rec)
                if after is not None and not rec.reused:  # a reused task changes no file
                    after(records)
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return records
