"""Outputs: ParaView-readable VTU/XDMF with fields, atomic JSON run records."""

from jaxmorph.io.fields import solution_fields
from jaxmorph.io.records import atomic_write_json, atomic_write_text, environment, run_record
from jaxmorph.io.vtu import write_meshio, write_solution

__all__ = ["solution_fields", "atomic_write_json", "atomic_write_text", "environment", "run_record",
           "write_meshio", "write_solution"]
