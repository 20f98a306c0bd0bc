"""The exceptions of itascc: one root, one subclass per pipeline stage.

Every exception carries its facts as fields (file, line, column, the bad value, the valid
choices) so that callers and tests need not parse messages; ``str()`` renders them in the
``file:line:column: message`` form that editors understand.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """A place in a source file; line and column are 1-based, as editors count."""

    file: str
    line: int
    column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


class ItasccError(Exception):
    """Root of every error itascc raises on purpose."""

    def __init__(
        self,
        message: str,
        *,
        location: Location | None = None,
        value: object = None,
        choices: Iterable[str] | None = None,
    ) -> None:
        self.message = message
        self.location = location
        self.value = value
        self.choices = tuple(choices) if choices is not None else None
        super().__init__(self._render())

    def _render(self) -> str:
        text = self.message
        if self.choices is not None:
            shown = ", ".join(self.choices[:40]) if self.choices else "(none)"
            if len(self.choices) > 40:
                shown += f", ... ({len(self.choices)} in all)"
            text += f" (valid: {shown})"
        return f"{self.location}: {text}" if self.location else text


class SpecError(ItasccError):
    """The task file is malformed or inconsistent (bad YAML, unknown names, wrong types)."""


class KinematicsError(ItasccError):
    """A robot model could not be read or does not have what the spec asks of it."""


class ModelError(ItasccError):
    """The task is well formed but not a valid iTASC model (non-minimal feature coordinates,
    a loop that does not close, a degenerate J_f)."""


class CodegenError(ItasccError):
    """Emitting the C sources failed."""


class BuildError(ItasccError):
    """Compiling the generated C into an extension failed."""


class LoadError(ItasccError):
    """A generated module cannot be loaded (missing, stale manifest, version mismatch)."""


class InputError(ItasccError, ValueError):
    """A runtime call got an array of the wrong shape or type, or a non-finite value."""


class LoopClosureError(ItasccError, RuntimeError):
    """Gauss-Newton did not close the position loops for the given q and chi_u."""
