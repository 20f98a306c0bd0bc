"""Loading a generated task: manifest checks, then the compiled extension.

``load(path)`` reads ``manifest.json``, checks its format and itascc version (and, if given,
the spec's hash), builds the extension from the committed sources if no build matches, imports
it, and checks that the binary was built from this manifest. The returned ``Task`` exposes the
compiled methods directly (no Python layer in the call path):

    task.outputs(q, chi_u) -> y                      (n_y,)
    task.jacobians(q, chi_u) -> (A, B)               (n_y, n_q), (n_y, n_u)
                                                     y_dot = A qdot - B chi_u_dot
    task.measurements(q, chi_u) -> z                 (n_z,)
    task.measurement_jacobian(q, chi_u) -> H_u       (n_z, n_u)
    task.solve_features(q, chi_u) -> chi_f           (n_f,)  Gauss-Newton, warm-started

Each call first closes the loops for (q, chi_u) from the last solution (``task.chi_f``).
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import os
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from itascc._version import __version__
from itascc.build import BUILD_DIR, build_task, task_built_path
from itascc.control import Controller
from itascc.errors import LoadError
from itascc.manifest import Manifest, source_hash_of, spec_hash

_METHODS = ("outputs", "jacobians", "measurements", "measurement_jacobian", "feature_jacobian",
            "solve_features", "reset")


def read_manifest(path: Path) -> dict[str, Any]:
    """The manifest of a generated task folder, checked field by field (``Manifest.parse``):
    a missing, corrupt or tampered manifest (or one from another itascc) is a LoadError
    naming the field."""
    mf = Path(path) / "manifest.json"
    try:
        manifest = json.loads(mf.read_text())
    except FileNotFoundError:
        raise LoadError(f"{path} is not a generated task: no manifest.json (run "
                        "`itascc compile SPEC -o DIR` first)", value=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LoadError(f"{mf}: unreadable manifest: {e}", value=str(mf)) from e
    Manifest.parse(manifest, str(mf), __version__)
    return manifest


def _check_sources(path: Path, manifest: dict[str, Any]) -> None:
    """The C sources in the folder are the ones the manifest was written with."""
    files = {n: (path / n).read_bytes() for n in os.listdir(path) if n.endswith((".c", ".h"))}
    if source_hash_of(files) != manifest["source_hash"]:
        raise LoadError(f"{path / 'manifest.json'}: field source_hash: the C sources in {path} "
                        "are not the ones this manifest was generated with (edited, or mixed "
                        "from two compiles): re-compile the task", value="source_hash")


def _import(so: Path, module: str) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(module, str(so))
    spec = importlib.util.spec_from_file_location(module, str(so), loader=loader)
    if spec is None:
        raise LoadError(f"cannot import {so}")
    mod = importlib.util.module_from_spec(spec)
    try:
        loader.exec_module(mod)
    except ImportError as e:
        raise LoadError(f"cannot import {so}: {e}", value=str(so)) from e
    return mod


class Task:
    """A compiled iTASC task. See the module docstring for the evaluation methods."""

    def __init__(self, path: Path, manifest: dict[str, Any], module: ModuleType) -> None:
        self.path = Path(path)
        self.manifest = manifest  # the JSON, as written by emit
        self.info = Manifest.parse(manifest, str(self.path / "manifest.json"), __version__)
        self.module = module
        self.name: str = manifest["task"]
        self.dims: dict[str, int] = dict(manifest["dims"])
        self.names: dict[str, list[str]] = {k: list(v) for k, v in manifest["names"].items()}
        self.q_nominal = np.array(manifest["q_nominal"], dtype=float)
        self.chi_u0 = np.array(manifest["chi_u0"], dtype=float)
        self.p0 = np.array(manifest["p0"], dtype=float)
        self._impl = module.Task()
        for name in _METHODS:  # bound C methods: a call goes straight into the extension
            setattr(self, name, getattr(self._impl, name))

    @property
    def chi_f(self) -> np.ndarray:
        return self._impl.chi_f

    @chi_f.setter
    def chi_f(self, value: Any) -> None:
        self._impl.chi_f = value

    @property
    def p(self) -> np.ndarray:
        return self._impl.p

    @p.setter
    def p(self, value: Any) -> None:
        self._impl.p = value

    @property
    def gn_iterations(self) -> int:
        return self._impl.gn_iterations

    @property
    def gn_residual(self) -> float:
        return self._impl.gn_residual

    def controller(self, solver: str = "pinv") -> Controller:
        """A new controller over this task: ``solver`` "pinv" (prioritised damped least
        squares, inequalities switched with hysteresis) or "qp" (one exact QP a level, by a
        dense active-set solver)."""
        ctrl = Controller(self, solver)
        ctrl.reset(self.q_nominal)
        return ctrl

    def index(self, kind: str, name: str) -> int:
        """Position of a named coordinate, output or measurement (kind: q, chi_f, chi_u, p,
        y, z)."""
        try:
            return self.names[kind].index(name)
        except (KeyError, ValueError):
            raise KeyError(f"no {kind} named {name!r}; valid: {self.names.get(kind)}") from None

    def __repr__(self) -> str:
        d = self.dims
        return (f"<itascc.Task {self.name}: n_q={d['n_q']} n_f={d['n_f']} n_u={d['n_u']} "
                f"n_y={d['n_y']} n_z={d['n_z']} from {self.path}>")


def load(path: str | Path, *, spec: str | Path | None = None) -> Task:
    """Load a generated task folder (``generated/<task>``), building it if needed.

    With ``spec``, also refuse a folder generated from a different version of that spec."""
    path = Path(path)
    manifest = read_manifest(path)
    if spec is not None:
        _check_spec(manifest, Path(spec))
    _check_sources(path, manifest)
    module = manifest["module"]
    so = task_built_path(path, manifest)
    if not so.exists():
        so = build_task(path, manifest)
    mod = _import(so, module)
    if mod.SPEC_HASH != manifest["spec_hash"] or mod.ITASCC_VERSION != __version__:
        raise LoadError(f"{so}: built from spec {mod.SPEC_HASH[:12]} by itascc "
                        f"{mod.ITASCC_VERSION}, but the manifest says "
                        f"{manifest['spec_hash'][:12]} and itascc {__version__}: re-compile",
                        value=mod.SPEC_HASH)
    return Task(path, manifest, mod)


def _check_spec(manifest: dict[str, Any], spec: Path) -> None:
    from itascc.spec.parse import parse_spec

    got = spec_hash(parse_spec(spec))
    if got != manifest["spec_hash"]:
        raise LoadError(f"field spec_hash: the generated task was compiled from a different "
                        f"version of {spec} (or of its robot files): manifest "
                        f"{manifest['spec_hash'][:12]}, spec {got[:12]}: re-compile it",
                        value=str(spec))


__all__ = ["Task", "load", "read_manifest", "BUILD_DIR"]
