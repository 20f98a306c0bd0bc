"""The pipeline, stage by stage: spec -> model -> lowered task -> emitted C -> built extension.

Each stage is a function of the previous one's result; ``compile_task`` only chains them and
times them. A failure at any stage leaves the output folder as it was.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from itascc.build import build_task
from itascc.codegen import Emitted, emit, write_atomically
from itascc.lower import LoweredTask, lower
from itascc.model import build_model
from itascc.spec.parse import parse_spec

log = logging.getLogger(__name__)


@dataclass
class CompileResult:
    path: Path  # generated/<task>
    lowered: LoweredTask
    emitted: Emitted
    seconds: dict[str, float] = field(default_factory=dict)  # per stage


def analyse(spec_path: str | Path, *, strict: bool = True) -> LoweredTask:
    """Parse, model and lower a spec (no C): what ``itascc check`` reports on."""
    return lower(build_model(parse_spec(spec_path)), strict=strict)


def ensure_compiled(spec_path: str | Path, generated: str | Path | None = None) -> Path:
    """The compiled task of a spec (``generated``, default ``generated/<task>``), compiled and
    built again where it is missing or was compiled from another version of the spec."""
    from itascc.errors import ItasccError
    from itascc.runtime import load

    gen = Path(generated) if generated else Path("generated") / parse_spec(spec_path).name
    try:
        load(gen, spec=spec_path)
    except ItasccError:
        compile_task(spec_path, gen.parent)
    return gen


def compile_task(spec_path: str | Path, out_dir: str | Path = "generated", *,
                 build: bool = True) -> CompileResult:
    """Compile a task spec into ``out_dir/<task>/`` (sources, manifest and, with ``build``,
    the extension in ``build/``)."""
    t: dict[str, float] = {}

    def timed(stage, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        t[stage] = time.perf_counter() - t0
        return out

    spec = timed("parse", parse_spec, spec_path)
    model = timed("model", build_model, spec)
    lowered = timed("lower", lower, model)
    emitted = timed("emit", emit, lowered)
    def _build(stage: Path) -> None:
        build_task(stage, emitted.manifest)

    path = timed("build", write_atomically, emitted, Path(out_dir), _build if build else None)
    log.info("compiled %s into %s (%s)", spec.name, path,
             ", ".join(f"{k} {v:.2f} s" for k, v in t.items()))
    return CompileResult(path, lowered, emitted, t)
