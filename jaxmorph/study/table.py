"""Fixed-width text tables and CSV text of study records (plain dicts)."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

__all__ = ["Column", "Table", "csv_text", "yes_no"]


def yes_no(v) -> str:
    """A verdict cell: True -> "yes", False -> "NO", None -> "-"."""
    return {True: "yes", False: "NO", None: "-"}[v]


@dataclass(frozen=True)
class Column:
    """One table column: its title, width (characters; 0 = as wide as its text), alignment,
    the text of a record's cell, and the separator before it (one space by default)."""

    title: str
    width: int
    cell: Callable[[Mapping], str]
    left: bool = False
    sep: str = " "

    def pad(self, text: str) -> str:
        return text.ljust(self.width) if self.left else text.rjust(self.width)


@dataclass(frozen=True)
class Table:
    """A fixed-width table: a header line, a rule as long as it, one line per record."""

    columns: Sequence[Column]

    def _join(self, texts: Iterable[str]) -> str:
        parts = [c.pad(t) if k == 0 else c.sep + c.pad(t) for k, (c, t) in enumerate(zip(self.columns, texts))]
        return "".join(parts)

    def header(self) -> list[str]:
        head = self._join(c.title for c in self.columns)
        return [head, "-" * len(head)]

    def row(self, record: Mapping) -> str:
        return self._join(c.cell(record) for c in self.columns)

    def format(self, records: Iterable[Mapping]) -> str:
        return "\n".join(self.header() + [self.row(r) for r in records])


def _csv_cell(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def csv_text(rows: Iterable[Mapping], columns: Sequence[str], cell: Callable = _csv_cell) -> str:
    """CSV text of ``rows`` with a header of ``columns`` (other keys ignored; floats as %.6g by
    default, ``cell`` formats otherwise)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for row in rows:
        w.writerow({k: cell(row.get(k)) for k in columns})
    return buf.getvalue()
