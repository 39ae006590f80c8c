"""Argument types and the run-start marker shared by the command modules (:mod:`jaxmorph.cli`,
:mod:`jaxmorph.inverse.cli`): strict values for argparse that never ``eval`` and refuse NaN, inf and
garbage with the flag named, and :func:`start_run`, which ends a command's validation."""

from __future__ import annotations

import argparse
import re

from jaxmorph.errors import ParameterError
from jaxmorph.io.parse import parse_number


# ----------------------------------------------------------------------------------------------
# strict values for argparse (never eval; NaN, inf and garbage refused with the flag named)
# ----------------------------------------------------------------------------------------------
def _number(check=None, name: str = "number"):
    def conv(text):
        try:
            v = parse_number(text)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        if check is not None:
            why = check(v)
            if why:
                raise argparse.ArgumentTypeError(f"{text!r}: {why}")
        return v

    conv.__name__ = name
    return conv


def _poisson_check(v):
    from jaxmorph.materials.base import check_poisson

    try:
        check_poisson(v)
    except ParameterError as exc:
        return str(exc)
    return None


def number_in(lo: float | None, hi: float | None, lo_open: bool = True):
    """An argparse type: a finite number in (lo, hi] (``lo_open``) or [lo, hi]; None: unbounded.
    Upper bounds keep finite inputs from overflowing downstream (a 1e308 µm length)."""
    def check(v):
        if lo is not None and (v <= lo if lo_open else v < lo):
            return f"must be {'>' if lo_open else '≥'} {lo:g}"
        if hi is not None and v > hi:
            return f"must be ≤ {hi:g}"
        return None

    return _number(check, "number")


#: a finite number
finite = _number(name="finite number")
#: a finite number > 0
positive = _number(lambda v: None if v > 0 else "must be > 0", "positive number")
#: a Poisson ratio of a compressible law, -1 < ν < 0.5
poisson = _number(_poisson_check, "Poisson ratio")


def integer(minimum: int | None = None, maximum: int | None = None):
    """An argparse type: a plain integer (digits with an optional sign) in [minimum, maximum]."""

    def conv(text):
        s = str(text).strip()
        if not re.fullmatch(r"[+-]?\d{1,18}", s):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        v = int(s)
        if minimum is not None and v < minimum:
            raise argparse.ArgumentTypeError(f"{text!r}: must be ≥ {minimum}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"{text!r}: must be ≤ {maximum}")
        return v

    conv.__name__ = "integer"
    return conv



def start_run(args) -> None:
    """Mark the end of a command's validation: an error from here on is a failed run (exit 1),
    not a refused command line (exit 2). Under :func:`main`, also enables the persistent
    compilation cache (so that refused commands never touch it)."""
    args._started = True
    hook = getattr(args, "_on_start", None)
    if hook is not None:
        args._on_start = None
        hook()
