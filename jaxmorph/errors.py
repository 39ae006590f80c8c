"""Exceptions that name what is wrong with the input or the solve."""


class JaxmorphError(Exception):
    """Base class of every error raised by jaxmorph."""


class MeshError(JaxmorphError, ValueError):
    """A mesh is unusable: inverted, degenerate or unreferenced cells, NaN coordinates, bad tags."""


class ParameterError(JaxmorphError, ValueError):
    """A material or growth parameter is outside its admissible range (ν ≥ 0.5, λ ≤ 0, NaN...)."""


class RegionError(JaxmorphError, KeyError):
    """An unknown cell region or facet set name."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class ConvergenceError(JaxmorphError, RuntimeError):
    """A Newton solve did not converge. ``.result`` holds the diagnostics of the failed attempt."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class MeshWarning(UserWarning):
    """A mesh is usable but likely not what was meant: coincident unconnected nodes (a hidden
    crack), or integer tags in a mesh file that could not be mapped to regions or facet sets."""


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: the ``jaxmorph`` command stops as on Ctrl-C, with exit 143."""
