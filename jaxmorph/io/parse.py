"""Strict parsing of numbers written as text: command-line values and lists such as ``--lambdas``.

Nothing is ever evaluated as code. The grammar is::

    value  := factor ('/' factor)*
    factor := ['+' | '-'] (NUMBER | 'sqrt(' value ')')

with NUMBER a decimal literal (``12``, ``1.2``, ``.5``, ``1e-3``); so ``1/1.2`` and
``1/sqrt(1.2)`` are read, and ``inf``, ``nan``, ``0x10``, ``1_000``, ``2*3``, ``9**9`` and
names are refused. Every value must be finite (``1e999`` and ``1/0`` are refused too). Errors
are :class:`~jaxmorph.errors.ParameterError` naming the input and the offending text.
"""

from __future__ import annotations

import math
import re

from jaxmorph.errors import ParameterError

__all__ = ["parse_number", "parse_numbers", "split_values", "ALLOWED"]

#: what the messages say is accepted
ALLOWED = "a decimal number, a fraction a/b or sqrt(x)"
#: longest text read as one value (a guard against pathological input, not a real limit)
MAX_LENGTH = 200

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_]\w*)|(?P<op>[-+/()]))")


def _tokens(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise ValueError(f"unexpected {text[pos:].lstrip()[:20]!r}")
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
        pos = m.end()
    return out


class _Reader:
    def __init__(self, tokens):
        self.t = tokens
        self.i = 0

    def peek(self):
        return self.t[self.i] if self.i < len(self.t) else (None, None)

    def take(self):
        tok = self.peek()
        self.i += 1
        return tok

    def value(self, depth=0) -> float:
        if depth > 20:
            raise ValueError("too deeply nested")
        v = self.factor(depth)
        while self.peek() == ("op", "/"):
            self.take()
            d = self.factor(depth)
            if d == 0:
                raise ValueError("division by zero")
            v = _finite(v / d)
        return v

    def factor(self, depth) -> float:
        sign = 1.0
        if self.peek() in (("op", "-"), ("op", "+")):
            sign = -1.0 if self.take()[1] == "-" else 1.0
        kind, tok = self.take()
        if kind == "num":
            return sign * _finite(float(tok))
        if kind == "name" and tok == "sqrt":
            if self.take() != ("op", "("):
                raise ValueError("sqrt needs parentheses: sqrt(x)")
            x = self.value(depth + 1)
            if self.take() != ("op", ")"):
                raise ValueError("missing ')'")
            if x < 0:
                raise ValueError(f"sqrt of a negative number ({x:g})")
            return sign * math.sqrt(x)
        if kind is None:
            raise ValueError("incomplete")
        raise ValueError(f"unexpected {tok!r}")


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("not a finite number")
    return v


def parse_number(text, what: str | None = None) -> float:
    """The finite number that ``text`` spells (see the module docstring for the grammar).

    ``what`` names the input in the error message (e.g. ``"--nu"``)."""
    s = str(text).strip()
    where = f"{what}: " if what else ""
    if not s:
        raise ParameterError(f"{where}empty value; expected {ALLOWED}")
    if len(s) > MAX_LENGTH:
        raise ParameterError(f"{where}cannot read {s[:40]!r}... as a number: longer than {MAX_LENGTH} characters")
    if s.lower().lstrip("+-") in ("nan", "inf", "infinity"):
        raise ParameterError(f"{where}{s!r} is not a finite number")
    try:
        r = _Reader(_tokens(s))
        v = r.value()
        if r.i != len(r.t):
            raise ValueError(f"unexpected {r.t[r.i][1]!r}")
    except ValueError as exc:
        raise ParameterError(f"{where}cannot read {s!r} as a number ({exc}); expected {ALLOWED}") from None
    return float(v)


def split_values(text) -> list[str]:
    """The comma- (or semicolon-) separated items of ``text``, stripped; empty items are kept
    (as '') so that ``parse_numbers`` can refuse them."""
    s = str(text).strip()
    if not s:
        return []
    return [p.strip() for p in s.replace(";", ",").split(",")]


def parse_numbers(text, what: str | None = None, count: int | None = None) -> list[float]:
    """A comma-separated list of numbers (each as :func:`parse_number` reads it); with ``count``
    exactly that many."""
    where = f"{what}: " if what else ""
    parts = split_values(text)
    if count is not None and len(parts) != count:
        raise ParameterError(f"{where}needs {count} comma-separated values, got {len(parts)} in {str(text)!r}")
    vals = []
    for k, p in enumerate(parts):
        if not p:
            raise ParameterError(f"{where}value {k + 1} of {str(text)!r} is empty")
        vals.append(parse_number(p, what))
    return vals
