"""itascc: a symbolic task compiler for constraint-based robot control (iTASC).

    import itascc
    result = itascc.compile("task_specs/contour_following.yaml")   # -> generated/<task>/
    task = itascc.load(result.path)
    A, B = task.jacobians(task.q_nominal, task.chi_u0)
"""

from itascc._version import __version__
from itascc.compiler import CompileResult, analyse, compile_task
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
from itascc.spec.parse import parse_spec

compile = compile_task  # noqa: A001  (the public verb; shadows the builtin only as itascc.compile)

__all__ = [
    "__version__", "compile", "compile_task", "analyse", "load", "parse_spec", "Task",
    "CompileResult", "ItasccError", "SpecError", "KinematicsError", "ModelError", "CodegenError",
    "BuildError", "LoadError", "InputError", "LoopClosureError", "Location",
]
