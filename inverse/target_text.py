"""Reading a target's text: the file's text with its problems named, and the expectations of each
kind of target file (shared by the metric, width and shape readers)."""

from __future__ import annotations

from jaxmorph.errors import ParameterError
from jaxmorph.io.confined import input_file


_EXPECTED = {
    "metric target": "expected a header metric,value[,sigma] and one row per target",
    "width target": "expected a header stage,tissue,left_width,right_width[,left_sd,right_sd] and data rows",
    "point cloud": "expected rows of x,y[,z] coordinates (optionally under an x,y,z header)",
    "target": "expected a metric CSV (metric,value[,sigma]), a width CSV "
              "(stage,tissue,left_width,right_width[,left_sd,right_sd]) or a point cloud / mesh",
}


def _read_text(path, what: str) -> str:
    """The text of a target file; a missing, unreadable or empty file is a ParameterError."""
    p = input_file(path, f"{what} file")  # a folder, pipe or device is refused before it is opened
    try:
        text = p.read_text()
    except UnicodeDecodeError as err:
        raise ParameterError(f"{what} file {p}: not a text file ({err})") from None
    except OSError as err:
        raise ParameterError(f"{what} file {p}: cannot be read ({err})") from None
    if not text.strip():
        raise ParameterError(f"{what} file {p}: is empty ({p.stat().st_size} bytes); "
                             f"{_EXPECTED.get(what, 'expected a header and data rows')}")
    return text


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
