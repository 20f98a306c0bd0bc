"""Shared fixtures: the task specs compiled once per test session into a temporary folder."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "task_specs"
GENERATED = ROOT / "generated"
TASKS = ("contour_following", "laser_tracing")
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def compiled(tmp_path_factory):
    """task name -> CompileResult, compiled (and built) into one temporary folder."""
    import itascc

    out = tmp_path_factory.mktemp("generated")
    return {t: itascc.compile(SPECS / f"{t}.yaml", out) for t in TASKS}


@pytest.fixture(scope="session")
def tasks(compiled):
    import itascc

    return {t: itascc.load(r.path) for t, r in compiled.items()}
