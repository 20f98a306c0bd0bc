"""Lowered task -> C sources and manifest, in memory (``emit``); ``write_atomically`` puts
them on disk so that a reader never sees a half-written folder.

Each CasADi function of the task is one translation unit (``<task>_model_<fn>.c``, symbols
prefixed by the task name, all declared by ``<task>_model.h``); Jinja templates render the task as
data for the static runtime (``<task>_task.c``), its C API header and configuration, and the
thin CPython extension (``<task>_module.c``). The same spec gives byte-identical sources.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import jinja2

from itascc import contract
from itascc._version import __version__
from itascc.build import BUILD_DIR, cache_dir
from itascc.errors import CodegenError
from itascc.lower import GN_ACCEPT, GN_FLOOR, GN_MAX_ITER, GN_TOL, LoweredTask
from itascc.manifest import MANIFEST_FORMAT, Manifest, source_hash_of, spec_hash
from itascc.qpgen import levels
from itascc.spec.schema import Constraint, Profile, TaskSpec
from itascc.spec.yamlsrc import MAX_NUMBER
from itascc.structure import blocks, nominal_first_square, nominal_stack

_C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_C_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*\Z")
# gcc's time grows faster than the code: a function above this many CasADi instructions makes
# the model -O1
O2_MAX_INSTRUCTIONS = 30_000


def _c_ident(value: str) -> str:
    """Jinja filter: the only way a spec-derived name may enter C, re-checked here."""
    if not isinstance(value, str) or not _C_IDENT.match(value):
        raise CodegenError(f"refusing to emit {value!r} into C: not an identifier", value=value)
    return value


def _c_comment(value: str) -> str:
    """Jinja filter: text for inside a C comment (a file name may hold a newline, '*' or
    bytes that are not UTF-8)."""
    return re.sub(r"[^A-Za-z0-9._+-]", "?", str(value))


class _TemplateCache(jinja2.FileSystemBytecodeCache):
    """jinja2's cache of compiled templates, but one that cannot be read or written (a
    directory of another user's, a full disk) only compiles them again: jinja2 lets the
    OSError through and the render fails."""

    def load_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        with contextlib.suppress(OSError):
            super().load_bytecode(bucket)

    def dump_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        with contextlib.suppress(OSError):
            super().dump_bytecode(bucket)


def _env() -> jinja2.Environment:
    """The templates' environment. Their compiled code is kept in the machine's cache (jinja2
    checks each against its template's text): compiling the four took 0.17 s of every
    ``itascc compile``, about 5 % of the paper task's."""
    cache = cache_dir()
    bytecode = None
    if cache is not None:
        with contextlib.suppress(OSError):
            (cache / "templates").mkdir(exist_ok=True)
            bytecode = _TemplateCache(str(cache / "templates"))
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("itascc", "templates"), bytecode_cache=bytecode,
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
        keep_trailing_newline=True, autoescape=False)
    env.filters["c_ident"] = _c_ident
    env.filters["c_comment"] = _c_comment
    env.filters["c_name"] = _c_name
    return env


def compile_templates() -> None:
    """Every template compiled (into the cache, where there is one)."""
    env = _env()
    for name in env.list_templates():
        env.get_template(name)


def _r(x: float) -> float:
    """Round computed numbers to 12 significant digits: stable across BLAS builds."""
    return float(f"{float(x):.12g}")


@dataclass(frozen=True)
class Emitted:
    task: str
    files: dict[str, bytes]  # file name -> content
    manifest: dict

    @property
    def source_hash(self) -> str:
        return source_hash_of(self.files)


def level_index(spec: TaskSpec) -> dict[int, int]:
    """Spec levels (1, 2, 5, ...) -> contiguous 0-based indices, in priority order."""
    return {lv: i for i, lv in enumerate(sorted({c.level for c in spec.constraints}))}


def _profile(c: Constraint, y0: float) -> dict | None:
    if c.kind == "inequality":
        return None
    t = c.target
    if t == "nominal":
        t = Profile("constant", (y0, 0.0, 0.0, 0.0))
    elif isinstance(t, (int, float)):
        t = Profile("constant", (float(t), 0.0, 0.0, 0.0))
    assert isinstance(t, Profile)
    return {"kind": t.kind, "params": [_r(v) for v in t.params],
            "table": [[_r(a), _r(b)] for a, b in t.table]}


def table_capacity(spec: TaskSpec) -> int:
    """Points of piecewise-linear tables the controller holds (the spec's, and room for more
    set at run time)."""
    return max(64, 2 * sum(len(c.target.table) for c in spec.constraints
                           if isinstance(c.target, Profile)))


def manifest_of(lowered: LoweredTask, shash: str, opt: str) -> dict:
    m = lowered.model
    spec = m.spec
    lidx = level_index(spec)
    ctl = spec.control
    return {
        "format": MANIFEST_FORMAT,
        "task": spec.name,
        "spec": spec.file.name,
        "spec_hash": shash,
        "itascc_version": __version__,
        "casadi_version": ca.__version__,
        "module": f"_itascc_{spec.name}",
        "dims": m.dims,
        "links": list(m.link_names),  # the links the task's frames sit on (kin's L, J_b order)
        # outputs and measurements that are angles: errors and innovations wrap to [-pi, pi]
        "angles": {"y": [bool(v) for v in m.y_angle], "z": [bool(v) for v in m.z_angle]},
        "names": {"q": m.q_names, "chi_f": m.f_names, "chi_u": m.u_names, "p": m.p_names,
                  "y": m.y_names, "z": m.z_names},
        "q_nominal": [_r(v) for v in m.q_nominal],
        "chi_f_nominal": [_r(v) for v in lowered.chi_f_nominal],
        "chi_u0": [_r(v) for v in m.chi_u0],
        "p0": [_r(v) for v in m.p0],
        "joint_limits": [{"lower": _r(j.lower), "upper": _r(j.upper), "velocity": _r(j.velocity),
                          "effort": _r(e)} for j, e in zip(m.limits, _efforts(m))],
        "loops": [{"name": c.name, "features": list(c.features), "uncertainty": list(c.uncertainty),
                   "rank": c.rank, "sigma_min": _r(min(c.singular_values))}
                  for c in lowered.checks],
        "contours": [{"loop": c.loop, "params": list(c.params), "along": c.along,
                      "along_index": m.f_names.index(c.along),
                      "absorb": [[k, n, m.u_names.index(n)] for k, n in c.absorb],
                      "feedforward": c.feedforward}
                     for c in m.contours],
        "uncertainty": [{"name": g.name, "coords": list(g.coords), "model": g.model,
                         "mean0": list(g.mean0), "sigma0": list(g.sigma0),
                         "process_noise": list(g.process_noise), "external": g.external,
                         "reset_after": g.reset_after}
                        for g in spec.uncertainty],
        "constraints": [{"output": c.output, "row": m.y_names.index(c.output), "kind": c.kind,
                         "level": c.level, "level_index": lidx[c.level], "gain": c.gain,
                         "weight": c.weight, "lower": c.lower, "upper": c.upper,
                         "band": c.band, "max_rate": c.max_rate,
                         "kp": _bandwidth(ctl, c) ** 2 if c.kp is None else c.kp,
                         "kd": 2.0 * _bandwidth(ctl, c) if c.kd is None else c.kd,
                         "profile": _profile(c, lowered.y_nominal[m.y_names.index(c.output)])}
                        for c in spec.constraints],
        "levels": len(lidx),
        "estimation": {"regain_after": spec.estimation_regain},
        "control": {"joint_weights": list(ctl.joint_weights) if ctl.joint_weights else None,
                    "damping": ctl.damping, "sigma_threshold": ctl.sigma_threshold,
                    "limit_gain": ctl.limit_gain, "velocity_scale": ctl.velocity_scale,
                    "qp_regularization": ctl.qp_regularization, "qp_eps": ctl.qp_eps,
                    "qp_max_iter": ctl.qp_max_iter, "safe_command": ctl.safe_command,
                    "scheme": ctl.scheme, "acceleration_limit": ctl.acceleration_limit,
                    "torque_scale": ctl.torque_scale, "bandwidth": ctl.bandwidth,
                    "rotor_inertia": ctl.rotor_inertia,
                    "table_capacity": table_capacity(spec)},
        "measurements": [{"name": z.name, "sigma": z.sigma, "gate": z.gate,
                          "regain_after": z.regain_after} for z in spec.measurements],
        "functions": {k: {"c_name": f.name(), "n_instructions": f.n_instructions()}
                      for k, f in lowered.c_functions.items()},
        "gauss_newton": {"tol": GN_TOL, "floor": GN_FLOOR, "accept": GN_ACCEPT,
                         "max_iter": GN_MAX_ITER},
        "build": {"opt": opt},
    }


def _bandwidth(ctl, c) -> float:
    """A row's default natural frequency in the acceleration scheme (rad/s)."""
    return ctl.bandwidth if ctl.bandwidth is not None else c.gain


def _efforts(m) -> list[float]:
    """The joints' torque (force) limits from the URDFs (inf where a URDF gives none)."""
    from itascc.dynamics import torque_limits

    return [float(v) if v > 0 else math.inf for v in torque_limits(m)]


def _estimator_layout(m) -> dict:
    """State layout of the EKF: (chi_u, rates of the constant-velocity coordinates)."""
    vel, group_of = [], []
    n_v = 0
    for gi, g in enumerate(m.spec.uncertainty):
        for _ in g.coords:
            group_of.append(gi)
            if g.model == "constant_velocity":
                vel.append(m.dims["n_u"] + n_v)
                n_v += 1
            else:
                vel.append(-1)
    kinds = {"tx": 0, "ty": 1, "rz": 2}
    contours = [{"p": c.params[0], "along": m.f_names.index(c.along),
                 "absorb": c.absorb, "kinds": [kinds[k] for k, _ in c.absorb],
                 "us": [m.u_names.index(n) for _, n in c.absorb],
                 # the rotation coordinate that the curvature feed-forward turns (-1: none)
                 "ff_u": next((m.u_names.index(n) for k, n in c.absorb if k == "rz"), -1)
                 if c.feedforward == "curvature" else -1} for c in m.contours]
    for c in contours:
        if len(c["absorb"]) > 3:
            raise CodegenError("a contour motion absorbs at most 3 motions")
    if m.dims["n_u"] + n_v > 64 or m.dims["n_z"] > 64:
        raise CodegenError("the estimator holds at most 64 states and 64 measurements "
                           f"(this task: {m.dims['n_u'] + n_v} and {m.dims['n_z']})")
    return {"n_x": m.dims["n_u"] + n_v, "n_groups": max(len(m.spec.uncertainty), 1),
            "vel_index": vel, "group_of": group_of, "contours": contours}


def _c_name(value: str) -> str:
    """Jinja filter: a spec name (an identifier, or identifiers joined by dots, such as
    ``q.robot1.shoulder_pan_joint``) for inside a C string literal, re-checked here."""
    if not isinstance(value, str) or not _C_NAME.match(value):
        raise CodegenError(f"refusing to emit {value!r} into C: not a (dotted) identifier",
                           value=value)
    return value


def _c_double(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x)


def _offsets(sizes: list[int]) -> list[int]:
    out = [0]
    for n in sizes:
        out.append(out[-1] + n)
    return out


def _dvec(values) -> str:
    return ", ".join(_c_double(v) for v in values) or "0"


def _ivec(values) -> str:
    return ", ".join(str(int(v)) for v in values) or "0"


def _rows_at_nominal(lowered: LoweredTask) -> tuple[list[int], list[bool]]:
    """Per output row its level index and whether the pinv has it in its problem at the
    nominal configuration: an equality or rate row of positive weight, an inequality row
    violated there (the pinv switches one on when violated); an output without a constraint
    is in no level."""
    m = lowered.model
    lidx = level_index(m.spec)
    levels, play = [0] * m.dims["n_y"], [False] * m.dims["n_y"]
    for c in m.spec.constraints:
        i = m.y_names.index(c.output)
        y = float(lowered.y_nominal[i])
        if c.kind == "inequality":
            on = (c.lower is not None and y < c.lower) or (c.upper is not None and y > c.upper)
        else:
            on = c.kind in ("equal", "rate")
        levels[i], play[i] = lidx[c.level], bool(on) and c.weight > 0.0
    return levels, play


def emit(lowered: LoweredTask) -> Emitted:
    """Render all sources of a task in memory. Raises ``CodegenError``.

    Per task: the CasADi functions (``<task>_model_<fn>.c/.h``), the C API header (``<task>.h``),
    the runtime's configuration (``<task>_config.h``), the task as data (``<task>_task.c``),
    the CPython wrapper (``<task>_module.c``) and the manifest. The loop itself is the static
    runtime in ``itascc/csrc``, compiled next to them."""
    task = _c_ident(lowered.name)
    m = lowered.model
    shash = spec_hash(m.spec)
    kin = lowered.c_functions["kin"]
    if kin.nnz_out(0) != m.L.numel() or kin.nnz_in(0) != m.q.numel():  # NKL dense link poses
        raise CodegenError("kin must give every link pose entry (12 per link) densely")
    largest = max(f.n_instructions() for f in lowered.c_functions.values())
    opt = "-O2" if largest <= O2_MAX_INSTRUCTIONS else "-O1"
    with tempfile.TemporaryDirectory(prefix="itascc-cg-") as tmp:
        # one translation unit a function: gcc's time grows faster than a function's size,
        # and the units compile in parallel
        for short, f in lowered.c_functions.items():
            cg = ca.CodeGenerator(f"{task}_model_{_c_ident(short)}", {"with_header": True})
            cg.add(f)
            cg.generate(tmp + os.sep)
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir())}
    files[f"{task}_model.h"] = (
        f"/* Generated by itascc {__version__}: the CasADi functions of task {task}, one\n"
        " * translation unit each. Do not edit. */\n"
        + "".join(f'#include "{task}_model_{short}.h"\n' for short in lowered.c_functions)
    ).encode()
    fs = list(lowered.c_functions.values())
    work = {"arg": max(f.sz_arg() for f in fs), "res": max(f.sz_res() for f in fs),
            "iw": max(f.sz_iw() for f in fs), "w": max(f.sz_w() for f in fs)}
    loop_rows = [min(lp.features) if lp.features else 0 for lp in m.loops]
    loop_nf = [len(lp.features) for lp in m.loops]
    lidx = level_index(m.spec)
    rows = [(c.kind, lidx[c.level]) for c in m.spec.constraints]
    qp = levels(rows, len(lidx))
    st = blocks(lowered.a_pattern, m.dims["n_y"], m.dims["n_q"])
    nominal_rows = _rows_at_nominal(lowered)
    exact_lm, exact_posture = nominal_stack(st, lowered.a_pattern, *nominal_rows)
    manifest = manifest_of(lowered, shash, opt)
    manifest["structure"] = {"blocks": [{"joints": list(b.joints), "rows": list(b.rows)}
                                        for b in st.blocks],
                             "free_rows": list(st.free_rows), "a_nonzeros": len(lowered.a_pattern)}
    manifest["qp"] = {"solver": "dense dual active set (itascc/csrc/qp_dense.c)",
                      "levels": [{"n_eq": lv.n_eq, "n_ineq": lv.n_ineq} for lv in qp]}
    manifest["c_api"] = {"abi": contract.ABI_VERSION, "header": f"{task}.h",
                         "library": f"{BUILD_DIR}/lib{task}.a"}
    est = _estimator_layout(m)
    defaults = contract.defaults(manifest)
    ctx = dict(
        version=__version__, spec_name=m.spec.file.name, task=task, P=task.upper(),
        dims=m.dims, work=work, gn_tol=repr(GN_TOL), gn_floor=repr(GN_FLOOR),
        gn_accept=repr(GN_ACCEPT), gn_max_iter=GN_MAX_ITER, spec_hash=shash,
        max_input=repr(MAX_NUMBER), n_levels=max(len(lidx), 1), tab_max=table_capacity(m.spec),
        n_x=est["n_x"], n_groups=est["n_groups"], n_groups_named=len(m.spec.uncertainty),
        n_cont=len(est["contours"]), qp_max_m=max(st.max_rows, 1),
        n_kin_l=int(m.L.numel()), n_kin_j=int(lowered.c_functions["kin"].nnz_out(1)),
        blk_n=len(st.blocks), blk_maxq=st.max_joints, blk_maxy=st.max_rows,
        exact_lm=list(exact_lm), exact_posture=exact_posture,
        blk_whole=st.is_whole(m.dims["n_y"], m.dims["n_q"]),
        first_square=nominal_first_square(st, *nominal_rows),
        blk_q0=_offsets([len(b.joints) for b in st.blocks]),
        blk_q=[j for b in st.blocks for j in b.joints],
        blk_y0=_offsets([len(b.rows) for b in st.blocks]),
        blk_y=[i for b in st.blocks for i in b.rows], free_y=list(st.free_rows),
        abi=contract.ABI_VERSION, n_scalars=len(contract.SCALARS),
        n_settings=len(contract.SETTINGS), enums=contract.c_tables(),
        settings=[{"name": s.name, "id": i, "integer": s.integer, "length": s.length,
                   "bound": s.bound} for i, s in enumerate(contract.SETTINGS)],
        # the task as data
        loop_names=[lp.name for lp in m.loops], loop_rows=loop_rows,
        loop_nf=loop_nf, jf_max=max(loop_nf, default=0), n_jfb=sum(k * k for k in loop_nf),
        chi_f_nominal=manifest["chi_f_nominal"], p0=manifest["p0"],
        q_nominal=manifest["q_nominal"],
        names={**manifest["names"], "group": [g.name for g in m.spec.uncertainty]},
        rows={k: defaults[k] for k in ("kind", "level", "prof", "tab_off", "tab_len", "gain",
                                       "weight", "lower", "upper", "band", "max_rate",
                                       "prof_par", "kp", "kd")},
        tab=defaults["tab"],
        joints={k: defaults[k] for k in ("wq", "q_lo", "q_hi", "v_max", "a_max", "tau_max")},
        acceleration=m.spec.control.scheme == "acceleration",
        y_angle=[int(v) for v in m.y_angle], z_angle=[int(v) for v in m.z_angle],
        est={"mean0": defaults["u_mean0"], "sigma0": defaults["u_sigma0"],
             "qn": defaults["u_qn"], "reset_after": defaults["reset_after"],
             "z_sigma": defaults["z_sigma"], "z_gate": defaults["z_gate"],
             # per measurement (-1: the scalar regain_after, settable at run time)
             "z_regain": [-1 if z.get("regain_after") is None else int(z["regain_after"])
                          for z in manifest["measurements"]]},
        scalars=defaults["scalars"], vel_index=est["vel_index"], group_of=est["group_of"],
        contours=est["contours"], qp_neq=[lv.n_eq for lv in qp] or [0],
        qp_nineq=[lv.n_ineq for lv in qp] or [0], qp_max_iter=m.spec.control.qp_max_iter,
        dvec=_dvec, ivec=_ivec)
    env = _env()
    try:
        for template, name in (("api.h.j2", f"{task}.h"), ("config.h.j2", f"{task}_config.h"),
                               ("task.c.j2", f"{task}_task.c"),
                               ("module.c.j2", f"{task}_module.c")):
            files[name] = env.get_template(template).render(**ctx).encode()
    except jinja2.TemplateError as e:
        raise CodegenError(f"template rendering failed: {e}") from e
    emitted = Emitted(task, files, manifest)
    manifest["source_hash"] = emitted.source_hash
    Manifest.parse(manifest, "the emitted manifest", __version__)  # the loader's own checks
    files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=False) + "\n").encode()
    return emitted


@contextlib.contextmanager
def _locked(out_dir: Path, task: str) -> Iterator[None]:
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / f".{task}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def write_atomically(emitted: Emitted, out_dir: Path, build=None) -> Path:
    """Write ``out_dir/<task>/`` whole or not at all. ``build(tmp_dir)`` may compile inside the
    staging folder first: if it raises, nothing in ``out_dir`` changes."""
    out_dir = Path(out_dir)
    final = out_dir / emitted.task
    with _locked(out_dir, emitted.task):
        stage = Path(tempfile.mkdtemp(prefix=f".{emitted.task}.tmp-", dir=out_dir))
        os.chmod(stage, 0o755)
        try:
            for name, data in emitted.files.items():
                (stage / name).write_bytes(data)
            if build is not None:
                build(stage)
            if final.exists():
                trash = Path(tempfile.mkdtemp(prefix=f".{emitted.task}.old-", dir=out_dir))
                os.rename(final, trash / emitted.task)
                os.rename(stage, final)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                os.rename(stage, final)
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise
    return final
