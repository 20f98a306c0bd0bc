"""Shared fixtures: the task specs compiled once per test session into a temporary folder."""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CSRC = ROOT / "itascc" / "csrc"
SPECS = ROOT / "task_specs"
GENERATED = ROOT / "generated"
TASKS = ("contour_following", "laser_tracing")
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")


def hierarchy(A, b, lev, w, wq):
    """The strict hierarchy level by level in numpy (the levels' solvers' reference): each
    level's weighted least squares (the least-norm solution) in the null space of the levels
    above, in the joint metric W_q; and per level the singular values of its scaled rows
    there (empty where the level has no rows or no freedom is left)."""
    sw, sq = np.sqrt(w), 1.0 / np.sqrt(wq)
    As, bs = sw[:, None] * A * sq[None, :], sw * b
    x, N, svs = np.zeros(A.shape[1]), np.eye(A.shape[1]), []
    for level in range(lev.max() + 1):
        G = As[lev == level] @ N
        if N.shape[1] == 0 or G.shape[0] == 0:
            svs.append(np.zeros(0))
            continue
        x = x + N @ np.linalg.lstsq(G, bs[lev == level] - As[lev == level] @ x, rcond=1e-10)[0]
        _, sv, Vt = np.linalg.svd(G)
        svs.append(sv)
        N = N @ Vt[int(np.sum(sv > 1e-10 * max(sv[0], 1.0))):].T
    return sq * x, svs


def _strict_cc() -> list[str]:
    cmd = [os.environ.get("CC", "gcc"), "-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra",
           "-Werror", "-pedantic", f"-I{CSRC}"]
    if os.environ.get("ITASCC_SANITIZE"):
        cmd += [f"-fsanitize={os.environ['ITASCC_SANITIZE']}", "-fno-sanitize-recover=all",
                "-fno-omit-frame-pointer", "-g"]
    return cmd


def runtime_object(out: Path, source: Path, *flags: str) -> Path:
    """One runtime source compiled alone to the object out, as runtime_library compiles (for
    a source that needs flags of its own: a configuration, a symbol renamed)."""
    subprocess.run([*_strict_cc(), *flags, "-c", str(source), "-o", str(out)], check=True)
    return out


def runtime_library(out: Path, *sources: Path) -> ctypes.CDLL:
    """A runtime source that reads no task configuration (itascc/csrc/qp_dense.c, levels.c),
    built alone into the shared library out as strict C99 with every warning an error (and
    ITASCC_SANITIZE's sanitizer, as `make asan` builds the extensions), and loaded."""
    subprocess.run([*_strict_cc(), "-shared", *map(str, sources), "-o", str(out), "-lm"],
                   check=True)
    return ctypes.CDLL(str(out))


def _compile_in_a_child(spec, out="generated"):
    """``make asan`` preloads AddressSanitizer, under which CasADi's code generator cannot be
    loaded (it is dlopen-ed with RTLD_DEEPBIND): compile in a child process without the
    preload (ITASCC_SANITIZE still applies), load and run here."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    code = "import sys, itascc; print(itascc.compile(sys.argv[1], sys.argv[2]).path)"
    proc = subprocess.run([sys.executable, "-c", code, str(spec), str(out)], env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {spec} failed:\n{proc.stderr[-3000:]}")
    return SimpleNamespace(path=Path(proc.stdout.strip().splitlines()[-1]))



def wrist_free(ctrl):
    """Robot 2's wrist 3 starts at its lower limit in the paper's task (-2 pi, so that the
    plate's lap, which turns it one way, ends near 0). For tests that turn the probe the
    other way, or start it perturbed, and are about something else than the limits
    (tests/test_limits_priority.py): its range a turn wider."""
    lo = ctrl.q_lower.copy()
    lo[11] -= 2 * np.pi
    ctrl.set_joint_limits(lower=lo)
    return ctrl


if os.environ.get("ITASCC_SANITIZE") and "asan" in os.environ.get("LD_PRELOAD", ""):
    import itascc

    itascc.compile = _compile_in_a_child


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
