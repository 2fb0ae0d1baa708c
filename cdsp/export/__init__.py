"""Deploying a learned primitive without Python: its field as generated C code (docs/export.md).

- :func:`export_c` (:mod:`cdsp.export.exporter`): the field of a primitive and its Jacobian as
  plain C (CasADi code generation), a documented header, a rollout program and build files,
  built with the system C compiler; ``cdsp export MODEL --to c DIR`` on the command line.
- :class:`CompiledLibrary` (:mod:`cdsp.export.library`): the built library loaded through
  ctypes, its functions called on NumPy arrays; :func:`compile_primitive` exports and loads in
  one call (a temporary folder).
- the compiled fields (:mod:`cdsp.export.fields`): views of a library that act as the Python
  fields do (``velocity``, ``angular_velocity``, ``twist``, ``with_goal``), what the robots'
  control tick calls, and :func:`compiled_primitive`, a primitive whose rollouts evaluate the
  compiled field.
"""

from cdsp.export.exporter import export_c
from cdsp.export.fields import (
    CompiledOrientationField,
    CompiledPoseField,
    CompiledPositionField,
    CompiledStateDependentField,
    CompiledWarpedField,
    compiled_field,
    compiled_primitive,
    position_field,
)
from cdsp.export.library import CompiledLibrary, compile_primitive

__all__ = [
    "CompiledLibrary",
    "CompiledOrientationField",
    "CompiledPoseField",
    "CompiledPositionField",
    "CompiledStateDependentField",
    "CompiledWarpedField",
    "compile_primitive",
    "compiled_field",
    "compiled_primitive",
    "export_c",
    "position_field",
]
