"""Generated C -> a built CPython extension, with gcc, cached by a key over the sources, the
flags, the compiler and the Python ABI.

The optimisation level comes from the manifest (chosen by code size at emit time: gcc's time
grows faster than the code). OSQP and other C added by later stages go through the same call.
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import sysconfig
import tempfile
import time
from pathlib import Path

import numpy as np

from itascc.errors import BuildError

log = logging.getLogger(__name__)

BUILD_DIR = "build"
EXTRA_FLAGS = ("-std=c11", "-fPIC", "-shared", "-fno-strict-aliasing", "-fvisibility=hidden",
               "-Wall", "-Wno-unused-variable", "-Wno-unused-function",
               "-Wno-unused-but-set-variable")


SANITIZERS = ("address", "undefined", "address,undefined")


def _flags() -> tuple[str, ...]:
    """The compiler flags; ``ITASCC_SANITIZE=address`` (or undefined, address,undefined) adds
    a sanitizer, and being part of the build key, a separate build (``make asan``)."""
    san = os.environ.get("ITASCC_SANITIZE", "")
    if not san:
        return EXTRA_FLAGS
    if san not in SANITIZERS:
        raise BuildError(f"ITASCC_SANITIZE={san!r}: expected one of {', '.join(SANITIZERS)}",
                         value=san, choices=SANITIZERS)
    return (*EXTRA_FLAGS, f"-fsanitize={san}", "-fno-omit-frame-pointer", "-g")


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise BuildError("no C compiler found: install gcc (Debian: apt-get install gcc) or "
                         "set CC")
    return cc


def _compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True,
                              timeout=30).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return cc


def ext_suffix() -> str:
    return sysconfig.get_config_var("EXT_SUFFIX") or ".so"


def build_key(src_dir: Path, module: str, opt: str, extra: tuple[str, ...] = ()) -> str:
    """Hash of everything the binary depends on: sources, flags, compiler, ABI."""
    cc = _compiler()
    h = hashlib.sha256()
    for name in sorted(os.listdir(src_dir)):
        if name.endswith((".c", ".h")):
            h.update(name.encode() + b"\0" + (src_dir / name).read_bytes())
    for part in (module, opt, *extra, *_flags(), _compiler_id(cc), ext_suffix(),
                 np.__version__):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:16]


def built_path(src_dir: Path, module: str, key: str) -> Path:
    return Path(src_dir) / BUILD_DIR / f"{module}-{key}{ext_suffix()}"


def task_inputs(manifest: dict) -> tuple[tuple[str, ...], list[Path]]:
    """Extra flags (include folders, key parts) and sources a generated task needs: OSQP's
    library sources for the QP levels, from the installed osqp package."""
    if not manifest.get("qp", {}).get("levels"):
        return (), []
    from itascc.qpgen import osqp_source_dir

    root = osqp_source_dir()
    flags = (f"-I{root / 'inc' / 'public'}", f"-I{root / 'inc' / 'private'}",
             f"-DOSQP_VERSION_KEY={manifest['qp']['osqp_version']}")
    return flags, sorted((root / "src").glob("*.c"))


def build_task(src_dir: Path, manifest: dict) -> Path:
    """Build (or reuse) the extension of a generated task folder."""
    flags, sources = task_inputs(manifest)
    return build_extension(src_dir, manifest["module"], manifest["build"]["opt"],
                           extra_flags=flags, extra_sources=sources)


def task_built_path(src_dir: Path, manifest: dict) -> Path:
    flags, _ = task_inputs(manifest)
    key = build_key(src_dir, manifest["module"], manifest["build"]["opt"], flags)
    return built_path(src_dir, manifest["module"], key)


def build_extension(src_dir: Path, module: str, opt: str, *,
                    extra_flags: tuple[str, ...] = (), extra_sources: list[Path] = (),
                    out_dir: Path | None = None) -> Path:
    """Compile every ``.c`` in ``src_dir`` into one extension module; reuse a build with the
    same key. The file name carries the key, so a rebuilt module is never shadowed by an
    older copy that the process has already loaded."""
    src_dir = Path(src_dir)
    key = build_key(src_dir, module, opt, extra_flags)
    target_dir = Path(out_dir) if out_dir else src_dir / BUILD_DIR
    target = target_dir / f"{module}-{key}{ext_suffix()}"
    if target.exists():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    with open(target_dir / f".{module}.lock", "w") as lock:  # one build at a time per folder
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.exists():  # built by another process while this one waited
            return target
        return _build(src_dir, module, opt, extra_flags, extra_sources, target)


def _build(src_dir: Path, module: str, opt: str, extra_flags: tuple[str, ...],
           extra_sources: list[Path], target: Path) -> Path:
    target_dir = target.parent
    cc = _compiler()
    sources = sorted(str(p) for p in src_dir.glob("*.c")) + [str(p) for p in extra_sources]
    includes = [sysconfig.get_paths()["include"], np.get_include(), str(src_dir)]
    fd, tmp = tempfile.mkstemp(prefix=f".{module}-", suffix=ext_suffix(), dir=target_dir)
    os.close(fd)
    cmd = [cc, opt, *_flags(), *extra_flags, *(f"-I{i}" for i in includes), *sources,
           "-o", tmp, "-lm"]
    log.info("building %s (%s)", target.name, opt)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as e:
        os.unlink(tmp)
        raise BuildError(f"could not run the C compiler {cc}: {e}") from e
    if proc.returncode != 0:
        os.unlink(tmp)
        tail = "\n".join(proc.stderr.strip().splitlines()[-30:])
        raise BuildError(f"compiling {module} failed ({cc} exit {proc.returncode}):\n{tail}",
                         value=proc.returncode)
    os.chmod(tmp, 0o755)
    for old in target_dir.glob(f"{module}-*{ext_suffix()}"):
        old.unlink()  # one build per folder; a process that loaded it keeps its mapping
    os.replace(tmp, target)
    log.info("built %s in %.1f s", target.name, time.perf_counter() - t0)
    return target
