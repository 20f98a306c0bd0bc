"""itascc: a symbolic task compiler for constraint-based robot control (iTASC).

    import itascc
    result = itascc.compile("task_specs/contour_following.yaml")   # -> generated/<task>/
    task = itascc.load(result.path)
    A, B = task.jacobians(task.q_nominal, task.chi_u0)
"""

from itascc._version import __version__
from itascc.errors import (
    BuildError,
    CodegenError,
    InputError,
    ItasccError,
    KinematicsError,
    LoadError,
    Location,
    LoopClosureError,
    ModelError,
    SpecError,
)
from itascc.runtime import Task, load

# The compiler's names are imported on first use: loading and running a compiled task needs
# neither casadi nor jinja2 (PEP 562).
_LAZY = {"compile": ("itascc.compiler", "compile_task"),
         "compile_task": ("itascc.compiler", "compile_task"),
         "analyse": ("itascc.compiler", "analyse"),
         "CompileResult": ("itascc.compiler", "CompileResult"),
         "parse_spec": ("itascc.spec.parse", "parse_spec")}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'itascc' has no attribute {name!r}")

__all__ = [
    "__version__", "compile", "compile_task", "analyse", "load", "parse_spec", "Task",
    "CompileResult", "ItasccError", "SpecError", "KinematicsError", "ModelError", "CodegenError",
    "BuildError", "LoadError", "InputError", "LoopClosureError", "Location",
]
