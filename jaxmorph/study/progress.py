"""Progress of a study or a sweep: plain lines through a ``say`` callable and a rich bar."""

from __future__ import annotations

import sys
from typing import Callable

__all__ = ["ProgressBar", "sayer", "step_reporter"]


def sayer(say: Callable[[str], None] | None) -> Callable[[str], None]:
    """``say`` itself, or a callable that drops its lines where ``say`` is None (quiet)."""
    return say if say is not None else (lambda line: None)


def step_reporter(label: str, say: Callable[[str], None]):
    """A continuation ``progress`` callback saying each step's outcome: a step record has ``t``
    (the growth fraction reached), ``status`` (0: converged), ``iterations`` and ``seconds``."""

    def step(rec):
        state = "converged" if rec.status == 0 else "failed, cutting the step"
        say(f"[{label}]   t = {rec.t:.4g}: {state} after {rec.iterations} Newton iterations ({rec.seconds:.1f} s)")

    return step


class ProgressBar:
    """A rich progress bar on stderr (count of finished items, elapsed time, ETA).

    ``ProgressBar(label, total, enabled)`` is None when disabled, when there is nothing to do
    and, with ``terminal_only``, when stderr is not a terminal (so that logs and captured output
    hold only the study's own lines)."""

    def __new__(cls, label: str, total: int, enabled: bool = True, terminal_only: bool = False):
        if not enabled or total == 0 or (terminal_only and not sys.stderr.isatty()):
            return None
        return super().__new__(cls)

    def __init__(self, label: str, total: int, enabled: bool = True, terminal_only: bool = False):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

        self._p = Progress(f"[{label}]", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), "eta",
                           TimeRemainingColumn(), console=Console(stderr=True))
        self._p.start()
        self._task = self._p.add_task(label, total=total)

    def update(self, n: int = 1) -> None:
        self._p.advance(self._task, n)

    def close(self) -> None:
        self._p.stop()
