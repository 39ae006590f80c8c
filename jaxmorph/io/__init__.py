"""Outputs: ParaView-readable VTU/XDMF with fields, atomic JSON run records; output folders and
command-line numbers checked before any work."""

from jaxmorph.io.fields import solution_fields
from jaxmorph.io.parse import parse_number, parse_numbers
from jaxmorph.io.paths import prepare_output_dir
from jaxmorph.io.records import atomic_write_json, atomic_write_text, environment, read_json_record, run_record
from jaxmorph.io.vtu import write_meshio, write_solution

__all__ = ["solution_fields", "atomic_write_json", "atomic_write_text", "environment", "run_record",
           "read_json_record", "write_meshio", "write_solution", "prepare_output_dir", "parse_number",
           "parse_numbers"]
