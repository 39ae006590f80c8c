"""Outputs, and nothing physical (rank 0: imports only :mod:`jaxmorph.errors`).

* :mod:`~jaxmorph.io.vtu`: ParaView-readable VTU/XDMF of a mesh with plain point/cell arrays;
* :mod:`~jaxmorph.io.records`: atomic text/JSON writes, reading a previous run's JSON record,
  the versions of the numerical stack;
* :mod:`~jaxmorph.io.atomic`: the atomic-replace machinery under both;
* :mod:`~jaxmorph.io.paths`: output folders checked before any work;
* :mod:`~jaxmorph.io.parse`: strict parsing of command-line numbers.

Derived fields of a solution (stresses per cell) live in :mod:`jaxmorph.fields`.
"""

from jaxmorph.io.parse import parse_number, parse_numbers
from jaxmorph.io.paths import prepare_output_dir
from jaxmorph.io.records import atomic_write_json, atomic_write_text, environment, read_json_record, run_record
from jaxmorph.io.vtu import write_meshio, write_solution

__all__ = ["atomic_write_json", "atomic_write_text", "environment", "run_record", "read_json_record",
           "write_meshio", "write_solution", "prepare_output_dir", "parse_number", "parse_numbers"]
