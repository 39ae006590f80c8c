"""The error boundary of the ``jaxmorph`` command: which exceptions are input or environment
errors (one line, no traceback) and which are bugs (:func:`error_message`), and the one table of
exit codes by exception type (:func:`exit_code`, the README's "Errors and exit codes")."""

from __future__ import annotations

import json
import re

from jaxmorph.errors import JaxmorphError, Terminated

USAGE, FAILED, INTERRUPTED, TERMINATED = 2, 1, 130, 143

__all__ = ["USAGE", "FAILED", "INTERRUPTED", "TERMINATED", "error_message", "exit_code", "runtime_error_message"]


def _one_line(text: str) -> str:
    return " ".join(ln.strip() for ln in str(text).splitlines() if ln.strip())


#: exceptions raised inside a host callback that are programming errors, not input errors
_PROGRAMMING = {"TypeError", "AttributeError", "NameError", "IndexError", "KeyError", "AssertionError",
                "UnboundLocalError", "ImportError", "ModuleNotFoundError", "NotImplementedError",
                "RecursionError", "ZeroDivisionError", "SyntaxError"}
_RUNTIME_ERRORS = {"JaxRuntimeError", "XlaRuntimeError", "EquinoxRuntimeError"}


def runtime_error_message(exc: BaseException) -> str | None:
    """The meaningful line of a runtime error raised inside compiled JAX code — the
    ``eqx.error_if`` message, or the Python exception inside a ``pure_callback`` ("CpuCallback
    error") — or None where that exception is a programming error (TypeError, KeyError, ...)."""
    text = str(exc)
    lines = text.splitlines()
    for k, ln in enumerate(lines):
        m = re.match(r"^\s*(?:[\w.]*\.)?_?EquinoxRuntimeError: (.*)$", ln)
        if m:
            msg = [m.group(1).strip()]
            for more in lines[k + 1:]:
                if not more.strip() or more.startswith("---"):
                    break
                msg.append(more.strip())
            return " ".join(msg)
    if "Traceback (most recent call last):" in text:
        tail = text.rsplit("Traceback (most recent call last):", 1)[1].splitlines()
        raised = [ln for ln in tail if ln and not ln[0].isspace() and re.match(r"^[A-Za-z_][\w.]*(: |$)", ln)]
        if raised:
            name, _, msg = raised[-1].partition(": ")
            if name.rsplit(".", 1)[-1] in _PROGRAMMING:
                return None
            return msg.strip() or name
    first = next((ln.strip() for ln in lines if ln.strip()), type(exc).__name__)
    return re.sub(r"^(INTERNAL|UNKNOWN|FAILED_PRECONDITION|INVALID_ARGUMENT): ", "", first)


def _exit_table():
    """Exception type → (exit code before the run starts, after): the one table of the README's
    "Errors and exit codes", first match wins."""
    from jaxmorph.errors import ConvergenceError
    from jaxmorph.io.store import RunMismatch, StoreBusy

    return ((Terminated, TERMINATED, TERMINATED), (KeyboardInterrupt, INTERRUPTED, INTERRUPTED),
            (RunMismatch, USAGE, USAGE), (StoreBusy, USAGE, USAGE), (ConvergenceError, FAILED, FAILED),
            (JaxmorphError, USAGE, FAILED), (OSError, USAGE, FAILED), (UnicodeDecodeError, USAGE, FAILED),
            (json.JSONDecodeError, USAGE, FAILED), (Exception, FAILED, FAILED))


def exit_code(exc: BaseException, started: bool) -> int:
    """The exit code of a command that ended in ``exc`` (:func:`_exit_table`)."""
    for cls, before, after in _exit_table():
        if isinstance(exc, cls):
            return after if started else before
    return FAILED


def error_message(exc: BaseException) -> str | None:
    """The one-line message of an error caused by the input or the environment, or None for a
    programming error (which keeps its traceback)."""
    if isinstance(exc, JaxmorphError):
        return _one_line(str(exc)) or type(exc).__name__
    if isinstance(exc, OSError):
        if exc.filename is not None:
            where = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
            return _one_line(f"{where}: {exc.strerror or exc}")
        return _one_line(str(exc)) or type(exc).__name__
    if isinstance(exc, UnicodeDecodeError):
        return f"cannot read text as {exc.encoding} (byte {exc.start}: {exc.reason})"
    if isinstance(exc, json.JSONDecodeError):
        return f"invalid JSON: {exc}"
    if {c.__name__ for c in type(exc).__mro__} & _RUNTIME_ERRORS:
        msg = runtime_error_message(exc)
        return None if msg is None else _one_line(msg)
    return None


