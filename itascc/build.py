"""Generated C -> a built CPython extension, with gcc, cached by a key over the sources, the
flags, the compiler and the Python ABI.

A task's build is two products: ``build/lib<task>.a``, the C API of ``<task>.h`` (the static
runtime of ``itascc/csrc``, the task's tables and its CasADi functions, partially linked into
one object whose internal symbols are local), and the CPython extension, a thin wrapper
linked against that library. The optimisation level of the CasADi functions comes from the
manifest (chosen by code size at emit time: gcc's time grows faster than the code).
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import re
import shutil
import subprocess
import sysconfig
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from itascc.errors import BuildError

log = logging.getLogger(__name__)

BUILD_DIR = "build"
# the static runtime, compiled into every task's library
CSRC = Path(__file__).resolve().parent / "csrc"
# the runtime and the task's tables: strict C99, no warning allowed
LIB_FLAGS = ("-std=c99", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
             "-pedantic")
# CasADi's generated functions: C99, its own style
MODEL_FLAGS = ("-std=c99", "-fPIC", "-fvisibility=hidden")
EXTRA_FLAGS = ("-std=c11", "-fPIC", "-shared", "-fno-strict-aliasing", "-fvisibility=hidden",
               "-Wall", "-Wno-unused-variable", "-Wno-unused-function",
               "-Wno-unused-but-set-variable")
RUNTIME_OPT = "-O2"
# The runtime's units of the pinv step and of the estimator's cycle at -O3 (their fixed-size
# loops unrolled and vectorised further, more inlining): the paper task's whole cycle 0.88 to
# 0.91 times the time at -O2, its pinv step 0.93 to 0.97, two_arm_carry's and the 48-DOF
# N-arm's pinv 0.93 to 0.97 (builds at both levels loaded side by side, in turn; three such
# runs). Subsets measured less, none robustly: controller.c alone 0.97 to 0.99, the estimator,
# the model and the setpoints 0.91 to 0.99 in two runs. gcc: 0.2 to 0.5 s more on the paper
# task's compile, within this host's noise in five compiles in turn (2.49 to 3.34 s against
# 2.57 to 2.86 s at -O2). The QP's units stay at -O2 (the paper task's qp step was 1.04 to
# 1.06 times the time at -O3), and so does levels.c, the levels at run-time sizes (no gain
# measured; 7 s of gcc instead of 4.4, once a machine: it is cached).
RUNTIME_O3 = ("controller.c", "estimator.c", "model.c", "setpoints.c", "levels_exact_nominal.c",
              "levels_fixed.c")
# The extension's wrapper (argument parsing and the dicts of the diagnostics around the C
# calls) at -O1: 0.35 s of gcc instead of 0.51, and the step's time the same (0.99 to 1.00 of
# -O2's on the paper task and the 6-DOF arm, where the call's overhead weighs most)
WRAPPER_OPT = "-O1"


def runtime_opt(src: Path) -> str:
    """The optimisation level of the runtime unit ``src``."""
    return "-O3" if src.name in RUNTIME_O3 else RUNTIME_OPT


SANITIZERS = ("address", "undefined", "address,undefined")

# ITASCC_MARCH=native (or a gcc -march name) compiles every unit for that processor's
# instruction set: about 5 % faster here (AVX2, BMI: fewer instructions for the same code;
# the floating-point operations and their order are unchanged, -ffp-contract being off in
# ISO C). Off by default: the library build/lib<task>.a is then portable to any machine of
# the compiler's default target, the one to deploy on another robot computer.
MARCH_ENV = "ITASCC_MARCH"
MARCH_EXAMPLES = ("native", "x86-64-v2", "x86-64-v3", "x86-64-v4", "znver3", "armv8-a")
_MARCH_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


def march_flags() -> tuple[str, ...]:
    """``-march=<ITASCC_MARCH>``, or nothing where it is unset or empty; a value that is not a
    processor name raises BuildError (gcc itself rejects a name it does not know, listing
    the ones it does)."""
    v = os.environ.get(MARCH_ENV, "").strip()
    if not v:
        return ()
    if not _MARCH_NAME.fullmatch(v):
        raise BuildError(f"{MARCH_ENV}={v!r}: expected a processor name for gcc's -march, "
                         f"e.g. {', '.join(MARCH_EXAMPLES)}", value=v, choices=MARCH_EXAMPLES)
    return (f"-march={v}",)


def _flags(compile_only: bool = False) -> tuple[str, ...]:
    """The extension's compiler flags (``compile_only``: the sanitizer's and -march alone,
    for the library's objects); ``ITASCC_SANITIZE=address`` (or undefined, address,undefined)
    adds a sanitizer, and ``ITASCC_MARCH`` a target processor; being part of the build key,
    each is a separate build (``make asan``)."""
    san = os.environ.get("ITASCC_SANITIZE", "")
    base = (*(() if compile_only else EXTRA_FLAGS), *march_flags())
    if not san:
        return base
    if san not in SANITIZERS:
        raise BuildError(f"ITASCC_SANITIZE={san!r}: expected one of {', '.join(SANITIZERS)}",
                         value=san, choices=SANITIZERS)
    return (*base, f"-fsanitize={san}", "-fno-omit-frame-pointer", "-g")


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


def runtime_sources() -> list[Path]:
    return sorted(CSRC.glob("*.c"))


def _runtime_files() -> list[Path]:
    return sorted(p for p in CSRC.iterdir() if p.suffix in (".c", ".h"))


def build_key(src_dir: Path, module: str, opt: str, extra: tuple[str, ...] = ()) -> str:
    """Hash of everything the binary depends on: sources, flags, compiler, ABI."""
    cc = _compiler()
    h = hashlib.sha256()
    for name in sorted(os.listdir(src_dir)):
        if name.endswith((".c", ".h")):
            h.update(name.encode() + b"\0" + (src_dir / name).read_bytes())
    for path in _runtime_files():
        h.update(b"csrc/" + path.name.encode() + b"\0" + path.read_bytes())
    for part in (module, opt, *extra, *_flags(), *LIB_FLAGS, *MODEL_FLAGS, RUNTIME_OPT,
                 *RUNTIME_O3, WRAPPER_OPT, _compiler_id(cc), ext_suffix(), np.__version__):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:16]


def built_path(src_dir: Path, module: str, key: str) -> Path:
    return Path(src_dir) / BUILD_DIR / f"{module}-{key}{ext_suffix()}"


def library_path(src_dir: Path, task: str) -> Path:
    """The task's static library (the C API of ``<task>.h``, no Python in it)."""
    return Path(src_dir) / BUILD_DIR / f"lib{task}.a"


def build_task(src_dir: Path, manifest: dict) -> Path:
    """Build (or reuse) the static library and the extension of a generated task folder."""
    return build_extension(src_dir, manifest["module"], manifest["build"]["opt"],
                           task=manifest["task"])


def task_built_path(src_dir: Path, manifest: dict) -> Path:
    key = build_key(src_dir, manifest["module"], manifest["build"]["opt"])
    return built_path(src_dir, manifest["module"], key)


def build_extension(src_dir: Path, module: str, opt: str, *, task: str,
                    out_dir: Path | None = None) -> Path:
    """Compile the task's library and its extension module; reuse a build with the same
    key. The extension's file name carries the key, so a rebuilt module is never shadowed
    by an older copy that the process has already loaded."""
    src_dir = Path(src_dir)
    key = build_key(src_dir, module, opt)
    target_dir = Path(out_dir) if out_dir else src_dir / BUILD_DIR
    target = target_dir / f"{module}-{key}{ext_suffix()}"
    lib = target_dir / f"lib{task}.a"
    if target.exists() and lib.exists():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    with open(target_dir / f".{module}.lock", "w") as lock:  # one build at a time per folder
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.exists() and lib.exists():  # built by another process while this one waited
            return target
        return _build(src_dir, task, module, opt, target)


def _run(cmd: list[str], what: str) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as e:
        raise BuildError(f"could not run {cmd[0]}: {e}") from e
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-30:])
        raise BuildError(f"{what} failed ({cmd[0]} exit {proc.returncode}):\n{tail}",
                         value=proc.returncode)


# runtime sources that do not read the task's configuration: compiled once per machine into
# the object cache (their object depends only on their text, the flags and the compiler)
TASK_INDEPENDENT = ("qp_dense.c", "levels.c")


def cache_dir() -> Path | None:
    """The machine's itascc cache ($ITASCC_CACHE, else ~/.cache/itascc): the runtime's
    task-independent objects and codegen's compiled templates; None if not writable."""
    root = os.environ.get("ITASCC_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "itascc")
    try:
        Path(root).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return Path(root) if os.access(root, os.W_OK) else None


def _cached_object(cmd: list[str], src: Path, out: Path) -> bool:
    """Copy a cached object of (cmd, src) to out; False if none (then cmd must run and
    _store_object keep it)."""
    cache = cache_dir()
    if cache is None:
        return False
    hit = cache / f"{src.stem}-{_object_key(cmd, src)}.o"
    if hit.is_file():
        shutil.copyfile(hit, out)
        return True
    return False


def _store_object(cmd: list[str], src: Path, obj: Path) -> None:
    cache = cache_dir()
    if cache is None:
        return
    fd, tmp = tempfile.mkstemp(dir=cache, suffix=".tmp")
    os.close(fd)
    shutil.copyfile(obj, tmp)
    os.replace(tmp, cache / f"{src.stem}-{_object_key(cmd, src)}.o")  # atomic for readers


def _object_key(cmd: list[str], src: Path) -> str:
    h = hashlib.sha256(src.read_bytes())
    for header in _runtime_files():  # whatever header it includes
        if header.suffix == ".h":
            h.update(header.name.encode() + b"\0" + header.read_bytes())
    flags, skip = [], False
    for part in cmd[1:]:  # the flags, not the paths: -I, the source after -c, the object after -o
        if skip:
            skip = False
        elif part in ("-c", "-o"):
            skip = True
        elif not part.startswith("-I"):
            flags.append(part)
    for part in (*flags, _compiler_id(cmd[0])):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:16]


def _independent_cmd(cc: str, src: Path, obj: Path) -> list[str]:
    return [cc, runtime_opt(src), *LIB_FLAGS, *_flags(compile_only=True), f"-I{CSRC}", "-c",
            str(src), "-o", str(obj)]


def warm_cache() -> float:
    """Compile the task-independent runtime objects into the machine's cache where they are
    not there yet (with the flags a task's build would use; ``make setup`` does it once, and
    ``make bench`` before it times the compiles), and the templates' code. Returns the
    seconds it took."""
    if cache_dir() is None:
        return 0.0
    cc = _compiler()
    t0 = time.perf_counter()
    from itascc.codegen import compile_templates  # codegen imports this module

    compile_templates()
    with tempfile.TemporaryDirectory(prefix="itascc-warm-") as tmp:
        for p in runtime_sources():
            if p.name not in TASK_INDEPENDENT:
                continue
            o = Path(tmp) / f"rt_{p.stem}.o"
            cmd = _independent_cmd(cc, p, o)
            if not _cached_object(cmd, p, o):
                _run(cmd, f"compiling {p.name}")
                _store_object(cmd, p, o)
    return time.perf_counter() - t0


# The units' gcc seconds on this project's 2-core host, for the order of the parallel
# compile alone (the longest first: the last to start is then a short one). The runtime's
# units by name (their text is the same for every task, their cost too within a factor; the
# nominal levels' kernel is small text that gcc unrolls), the task's generated units by size.
# The sizes alone put the nominal kernel (0.8 to 1.1 s) and the wrapper (0.5 s) last, the
# kernel running alone at the end: on the paper task the gcc phase took 3.2 to 3.7 s against
# 2.7 to 3.5 s in this order (three compiles each, in turn, on a slow afternoon).
RUNTIME_UNIT_SECONDS = {"controller.c": 0.98, "levels_exact_nominal.c": 0.92, "model.c": 0.78,
                        "qp_levels.c": 0.37, "estimator.c": 0.66, "setpoints.c": 0.31,
                        "levels_fixed.c": 0.54, "levels.c": 4.4, "qp_dense.c": 0.4}
MODEL_SECONDS_PER_BYTE = 1.1e-5  # CasADi's straight-line code at -O2: 0.6 to 1.3e-5
WRAPPER_SECONDS_PER_BYTE = 1.0e-5  # at -O1


def _unit_seconds(src: Path) -> float:
    return RUNTIME_UNIT_SECONDS.get(src.name, 1e-5 * src.stat().st_size)


def _objects(src_dir: Path, task: str, module: str, opt: str, work: Path) -> list[Path]:
    """Compile the runtime, the task's tables, its CasADi functions (one unit each) and the
    extension's wrapper, in parallel, the largest first. Returns the library's objects (the
    wrapper's is work/module.o)."""
    cc = _compiler()
    config = f"-DITASCC_CONFIG=\"{task}_config.h\""
    inc = [f"-I{src_dir}", f"-I{CSRC}"]
    lib, cached = [], []
    for p in [*runtime_sources(), src_dir / f"{task}_task.c"]:
        o = work / f"rt_{p.stem}.o"
        if p.name in TASK_INDEPENDENT:
            cmd = _independent_cmd(cc, p, o)
            if not _cached_object(cmd, p, o):
                cached.append((cmd, p, o))
                lib.append((cmd, o, _unit_seconds(p)))
            else:
                lib.append((None, o, 0))
            continue
        lib.append(([cc, runtime_opt(p), *LIB_FLAGS, *_flags(compile_only=True), config, *inc,
                     "-c", str(p), "-o", str(o)], o, _unit_seconds(p)))
    for p in sorted(src_dir.glob(f"{task}_model_*.c")):
        o = work / f"{p.stem}.o"
        lib.append(([cc, opt, *MODEL_FLAGS, *_flags(compile_only=True), *inc, "-c", str(p),
                     "-o", str(o)], o, MODEL_SECONDS_PER_BYTE * p.stat().st_size))
    includes = [sysconfig.get_paths()["include"], np.get_include(), str(src_dir)]
    mod = src_dir / f"{task}_module.c"
    wrapper = ([cc, WRAPPER_OPT, *[f for f in _flags() if f != "-shared"],
                *(f"-I{i}" for i in includes), "-c", str(mod), "-o",
                str(work / "module.o")], work / "module.o",
               WRAPPER_SECONDS_PER_BYTE * mod.stat().st_size)
    jobs = sorted([j for j in (*lib, wrapper) if j[0] is not None], key=lambda j: -j[2])
    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool:
        for f in [pool.submit(_run, cmd, f"compiling {module}") for cmd, _, _ in jobs]:
            f.result()
    for cmd, p, o in cached:
        _store_object(cmd, p, o)
    return [o for _, o, _ in lib]


def _build(src_dir: Path, task: str, module: str, opt: str, target: Path) -> Path:
    target_dir = target.parent
    cc = _compiler()
    log.info("building %s and lib%s.a (%s)", target.name, task, opt)
    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix=f".{module}-", dir=target_dir))
    try:
        objs = _objects(src_dir, task, module, opt, work)
        # one relocatable object whose hidden symbols (the runtime's internals, the CasADi
        # functions) are local: two tasks' libraries link into one program without clashes
        whole = work / f"{task}.o"
        _run(["ld", "-r", "-o", str(whole), *map(str, objs)], f"linking lib{task}.a")
        _run(["objcopy", "--localize-hidden", str(whole)], f"linking lib{task}.a")
        lib_tmp = work / f"lib{task}.a"
        _run(["ar", "rcs", str(lib_tmp), str(whole)], f"archiving lib{task}.a")
        so_tmp = work / f"{module}{ext_suffix()}"
        _run([cc, "-O2", *_flags(), str(work / "module.o"), str(lib_tmp), "-o", str(so_tmp),
              "-lm"], f"linking {module}")
        os.chmod(so_tmp, 0o755)
        for old in target_dir.glob(f"{module}-*{ext_suffix()}"):
            old.unlink()  # one build per folder; a process that loaded it keeps its mapping
        os.replace(lib_tmp, target_dir / f"lib{task}.a")
        _write_link_files(target_dir, task)
        os.replace(so_tmp, target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    log.info("built %s in %.1f s", target.name, time.perf_counter() - t0)
    return target


def _write_link_files(build_dir: Path, task: str) -> None:
    """How a C or C++ build links the library: a compile line and a CMake snippet."""
    # relative to the task's folder: the build runs in a staging folder that is renamed after
    (build_dir / "link.txt").write_text(
        f"# compile and link a C (or C++) program against the controller of task {task};\n"
        f"# paths relative to the task's folder (generated/{task}), where this line runs\n"
        f"cc -std=c99 -O2 -I. your_loop.c {build_dir.name}/lib{task}.a -lm\n")
    (build_dir / f"{task}.cmake").write_text(f"""\
# Generated by itascc: the controller of task {task} as an imported static library.
#   include(path/to/{task}.cmake)
#   target_link_libraries(your_target PRIVATE itascc::{task})
if(NOT TARGET itascc::{task})
  add_library(itascc::{task} STATIC IMPORTED)
  set_target_properties(itascc::{task} PROPERTIES
    IMPORTED_LOCATION "${{CMAKE_CURRENT_LIST_DIR}}/lib{task}.a"
    INTERFACE_INCLUDE_DIRECTORIES "${{CMAKE_CURRENT_LIST_DIR}}/.."
    INTERFACE_LINK_LIBRARIES m)
endif()
""")
