"""The generated controller as a C library: the header compiles as C99 and C++, the static
library needs no allocator, no stdio and no Python, two tasks link into one program, objects
share no state and can be moved, and the plain-C example loop (examples/c_loop) commands the
same qdot as the Python extension."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
from conftest import ROOT

from itascc import contract

CC = shutil.which("gcc") or "cc"
CXX = shutil.which("g++")
# under `make asan` the libraries are instrumented: programs linking them are too
SANITIZE = os.environ.get("ITASCC_SANITIZE", "")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
          *([f"-fsanitize={SANITIZE}"] if SANITIZE else [])]


def _lib(compiled, task):
    path = compiled[task].path
    return path, path / "build" / f"lib{task}.a"


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def test_the_header_compiles_as_c99_and_as_cpp(compiled, tmp_path):
    """Both tasks' headers in one translation unit, as strict C99 and as C++."""
    src = tmp_path / "both.c"
    src.write_text('#include "contour_following.h"\n#include "laser_tracing.h"\n'
                   "size_t sizes(void) { return contour_following_memory_size()"
                   " + laser_tracing_memory_size(); }\n")
    inc = [f"-I{compiled[t].path}" for t in ("contour_following", "laser_tracing")]
    _run([CC, *STRICT, *inc, "-c", src, "-o", tmp_path / "c.o"])
    if CXX is None:
        pytest.skip("no C++ compiler (g++)")
    _run([CXX, "-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", *inc,
          "-c", src, "-o", tmp_path / "cpp.o"])


ALLOWED_UNDEFINED = {
    # <math.h> and <string.h>: nothing else
    "sin", "cos", "sqrt", "fabs", "fmax", "fmin", "atan2", "tan", "asin", "acos", "atan",
    "exp", "log", "pow", "floor", "ceil", "fmod", "sinh", "cosh", "tanh", "hypot", "copysign",
    "sincos",  # gcc fuses sin and cos of one angle
    "remainder",  # an angle's difference wrapped
    "memcpy", "memset", "memmove", "memcmp", "strcmp",
    "_GLOBAL_OFFSET_TABLE_",  # position-independent code's, resolved by the linker
}


@pytest.mark.parametrize("task", ["contour_following", "laser_tracing"])
def test_the_library_needs_no_allocator_no_stdio_and_no_python(compiled, task):
    if SANITIZE:
        pytest.skip("an instrumented library calls the sanitizer's runtime")
    _, lib = _lib(compiled, task)
    undefined = {line.split()[-1].split("@")[0] for line in
                 _run(["nm", "-u", lib]).splitlines() if line.strip() and ":" not in line}
    forbidden = {s for s in undefined if s in {"malloc", "calloc", "realloc", "free"}
                 or s.startswith(("Py", "_Py", "printf", "fprintf", "puts", "fputs", "fwrite",
                                  "fopen", "stdout", "stderr", "snprintf", "sprintf", "perror"))}
    assert not forbidden, forbidden
    assert undefined <= ALLOWED_UNDEFINED, undefined - ALLOWED_UNDEFINED
    # only the C API is global: the runtime's and CasADi's symbols are local to the library
    defined = [line.split()[-1] for line in _run(["nm", "-g", "--defined-only", lib]).splitlines()
               if line.strip() and ":" not in line]
    assert defined and all(s.startswith(f"{task}_") for s in defined), defined


TWO_TASKS = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "contour_following.h"
#include "laser_tracing.h"

static double m1[1 << 18], m2[1 << 18], m3[1 << 18];

int main(void) {
    contour_following_controller* a = contour_following_init(m1, sizeof m1, ITASCC_SOLVER_QP);
    laser_tracing_controller* b = laser_tracing_init(m3, sizeof m3, ITASCC_SOLVER_PINV);
    if (!a || !b || contour_following_memory_size() > sizeof m1) return 1;
    double q[CONTOUR_FOLLOWING_NQ], z[CONTOUR_FOLLOWING_NZ], qd[CONTOUR_FOLLOWING_NQ];
    double qd2[CONTOUR_FOLLOWING_NQ], ql[LASER_TRACING_NQ], zl[LASER_TRACING_NZ],
        qdl[LASER_TRACING_NQ];
    memcpy(q, contour_following_q_nominal(), sizeof q);
    memcpy(ql, laser_tracing_q_nominal(), sizeof ql);
    for (int i = 0; i < CONTOUR_FOLLOWING_NZ; ++i) z[i] = NAN;
    for (int i = 0; i < LASER_TRACING_NZ; ++i) zl[i] = NAN;
    for (int k = 0; k < 50; ++k) {
        if (contour_following_step(a, q, z, 0.002 * k, qd) != 0) return 2;
        if (laser_tracing_step(b, ql, zl, 0.002 * k, qdl) != 0) return 3;
        for (int j = 0; j < CONTOUR_FOLLOWING_NQ; ++j) q[j] += 0.002 * qd[j];
        for (int j = 0; j < LASER_TRACING_NQ; ++j) ql[j] += 0.002 * qdl[j];
    }
    /* a controller's memory moved elsewhere goes on exactly as the original */
    memcpy(m2, m1, contour_following_memory_size());
    contour_following_controller* c = (contour_following_controller*)(void*)m2;
    if (contour_following_step(a, q, z, 0.1, qd) != 0) return 4;
    if (contour_following_step(c, q, z, 0.1, qd2) != 0) return 5;
    if (memcmp(qd, qd2, sizeof qd) != 0) return 6;
    /* bad arguments are refused, nothing changes */
    if (contour_following_step(a, NULL, z, 0.1, qd) != ITASCC_E_ARGUMENT) return 7;
    q[0] = NAN;
    if (contour_following_step(a, q, z, 0.1, qd) != ITASCC_E_ARGUMENT) return 8;
    if (contour_following_init(m1, 16, ITASCC_SOLVER_PINV) != NULL) return 9;
    if (contour_following_set_weight(a, contour_following_find(ITASCC_NAME_Y, "y7"), -1.0)
        != ITASCC_E_ARGUMENT) return 10;
    if (contour_following_find(ITASCC_NAME_Y, "nope") != -1) return 11;
    printf("%d %d\n", contour_following_diagnostics(a)->steps,
           laser_tracing_diagnostics(b)->steps);
    return 0;
}
"""


def test_two_tasks_link_into_one_program_and_share_nothing(compiled, tmp_path):
    """Two tasks' libraries in one C program (no clashing symbol), a QP and a pinv
    controller side by side, a controller's memory copied elsewhere continuing bit for bit,
    and bad arguments refused with ITASCC_E_ARGUMENT."""
    (tmp_path / "two.c").write_text(TWO_TASKS)
    cf, lib_cf = _lib(compiled, "contour_following")
    lt, lib_lt = _lib(compiled, "laser_tracing")
    exe = tmp_path / "two"
    _run([CC, *STRICT, "-O1", f"-I{cf}", f"-I{lt}", tmp_path / "two.c", lib_cf, lib_lt, "-lm",
          "-o", exe])
    assert _run([exe]).split() == ["51", "50"]


def test_two_python_controllers_share_no_state(tasks):
    """Interleaved QP controllers give what each gives alone (the QP solver's work space is
    the controller's own memory)."""
    t = tasks["contour_following"]
    z = np.full(6, np.nan)

    def run(ctrl, q0, n=20):
        ctrl.reset(q0)
        q, out = q0.copy(), []
        for k in range(n):
            qd = ctrl.step(q, z, 0.002 * k)
            out.append(qd)
            q = q + 0.002 * qd
        return np.array(out)

    qa, qb = t.q_nominal, t.q_nominal + 0.01
    alone_a, alone_b = run(t.controller("qp"), qa), run(t.controller("qp"), qb)
    ca, cb = t.controller("qp"), t.controller("qp")
    ca.reset(qa)
    cb.reset(qb)
    xa, xb, ya, yb = qa.copy(), qb.copy(), [], []
    for k in range(20):
        da, db = ca.step(xa, z, 0.002 * k), cb.step(xb, z, 0.002 * k)
        ya.append(da)
        yb.append(db)
        xa, xb = xa + 0.002 * da, xb + 0.002 * db
    np.testing.assert_array_equal(np.array(ya), alone_a)
    np.testing.assert_array_equal(np.array(yb), alone_b)


def test_the_python_mirrors_start_from_the_c_defaults(tasks):
    """The task's tables in C and itascc.Controller's mirrors come from one function
    (contract.defaults): they agree at start-up, setting by setting."""
    for t in tasks.values():
        for solver in ("pinv", "qp"):
            ctrl = t.controller(solver)
            d = contract.defaults(t.manifest)
            for name in ("kind", "level", "prof", "gain", "weight", "lower", "upper", "band",
                         "max_rate", "prof_par", "wq", "q_lo", "q_hi", "v_max", "u_mean0",
                         "u_sigma0", "u_qn", "reset_after", "z_sigma", "z_gate", "scalars", "p"):
                got = ctrl._impl._get(name)
                np.testing.assert_array_equal(got, np.asarray(d[name], float), err_msg=name)
            np.testing.assert_array_equal(ctrl._impl._get("tab")[:len(d["tab"])], d["tab"])
            np.testing.assert_array_equal(ctrl._impl._get("wq"), ctrl.joint_weights)


def _python_loop(t, n):
    """examples/c_loop/main.c, step for step, through the Python extension."""
    ctrl = t.controller("pinv")
    truth = type(t)(t.path, t.manifest, t.module)
    chi = ctrl.estimate()["chi_u"].copy()
    for name, v in (("h_u", 0.002), ("alpha_u", 0.01), ("beta_u", -0.008), ("phi_f", 0.05)):
        chi[t.index("chi_u", name)] = v
    ix, iy, icam = t.index("chi_u", "x_p"), t.index("chi_u", "y_p"), t.index("z", "z3")
    q, out = t.q_nominal.copy(), []
    for k in range(n):
        tk = k * 0.002
        chi[ix] = -3.75 + 0.25 * np.sin(0.2 * tk)
        chi[iy] = 0.5 * np.sin(0.1 * tk)
        truth.p = ctrl.estimate()["p"]
        z = truth.measurements(q, chi)
        if k % 20:
            z[icam] = np.nan
        qd = ctrl.step(q, z, tk)
        out.append(qd)
        q = q + 0.002 * qd
    return np.array(out)


def test_the_c_example_commands_what_the_extension_commands(compiled, tasks, tmp_path):
    """examples/c_loop built as `make c-example` builds it, 1000 cycles: qdot equals the
    Python extension's to 1e-12 (the same library behind both)."""
    path, lib = _lib(compiled, "contour_following")
    exe = tmp_path / "c_loop"
    _run([CC, *STRICT, "-O2", f"-I{path}", ROOT / "examples" / "c_loop" / "main.c", lib, "-lm",
          "-o", exe])
    traj = tmp_path / "qdot.txt"
    report = _run([exe, "1000", "--trajectory", traj])
    assert "median" in report and "p99" in report and "max" in report
    c_qdot = np.loadtxt(traj)
    py_qdot = _python_loop(tasks["contour_following"], 1000)
    assert c_qdot.shape == (1000, 12)
    assert np.abs(py_qdot).max() > 1e-3  # the loop moves the robots
    np.testing.assert_allclose(c_qdot, py_qdot, rtol=0, atol=1e-12)


def test_the_link_line_builds_a_program_from_the_task_folder(compiled, tmp_path):
    """build/link.txt is the command a user copies: run in the task's folder (its paths are
    relative to it, so the folder may move), it builds examples/c_loop."""
    path, _ = _lib(compiled, "laser_tracing")
    line = [ln for ln in (path / "build" / "link.txt").read_text().splitlines()
            if ln and not ln.startswith("#")]
    assert len(line) == 1 and str(path) not in line[0]
    moved = tmp_path / "moved"
    shutil.copytree(path, moved)
    src = tmp_path / "loop.c"
    src.write_text("#include <math.h>\n#include <stdlib.h>\n#include \"laser_tracing.h\"\n"
                   "int main(void) {\n"
                   "    size_t n = laser_tracing_memory_size();\n"
                   "    void* mem = aligned_alloc(64, (n + 63) / 64 * 64);\n"
                   "    laser_tracing_controller* c = laser_tracing_init(mem, n, 0);\n"
                   "    double qd[6], z[1] = {NAN};\n"
                   "    return c && laser_tracing_step(c, laser_tracing_q_nominal(), z, 0.0, qd) "
                   ">= 0 ? 0 : 1;\n}\n")
    cmd = line[0].replace("your_loop.c", str(src)).replace("-std=c99", "-std=c11").split()
    _run([*cmd, *([f"-fsanitize={SANITIZE}"] if SANITIZE else []), "-o", tmp_path / "loop"],
         cwd=moved)
    _run([tmp_path / "loop"])


def test_loading_and_running_a_task_imports_no_compiler(compiled):
    """The runtime and the controller read the manifest and the contract only: neither
    casadi, jinja2 nor osqp is imported to load and step a compiled task."""
    import sys

    code = ("import sys, numpy as np, itascc\n"
            f"t = itascc.load({str(compiled['laser_tracing'].path)!r})\n"
            "t.controller('qp').step(t.q_nominal, np.full(1, np.nan), 0.0)\n"
            "print([m for m in ('casadi', 'jinja2', 'osqp') if m in sys.modules])\n")
    assert _run([sys.executable, "-c", code]).strip() == "[]"


CARRY = ROOT / "task_specs" / "two_arm_carry.yaml"

CARRY_C = r"""
#include <stdio.h>
#include <string.h>
#include "two_arm_carry.h"
static double mem[1 << 18];
int main(void) {
    two_arm_carry_controller* c = two_arm_carry_init(mem, sizeof mem, ITASCC_SOLVER_QP);
    if (c == NULL) return 1;
    double q[TWO_ARM_CARRY_NQ], qd[TWO_ARM_CARRY_NQ];
    memcpy(q, two_arm_carry_q_nominal(), sizeof q);
    int height = two_arm_carry_find(ITASCC_NAME_Y, "height");
    for (int k = 0; k < 750; ++k) {          /* no measurements: z may be NULL */
        if (two_arm_carry_step(c, q, NULL, 0.002 * k, qd) != ITASCC_CYCLE_OK) return 2;
        for (int j = 0; j < TWO_ARM_CARRY_NQ; ++j) q[j] += 0.002 * qd[j];
    }
    printf("%.6f\n", two_arm_carry_diagnostics(c)->y[height]);
    return 0;
}
"""


def test_a_task_of_another_shape_runs_from_python_and_from_c(tmp_path):
    """A spec written for neither paper task: two arms carrying one object (a loop coupling
    both robots), three levels with an inequality and a table profile on the second, no
    uncertainty and no measurements. Both solvers keep the grasp (level 1) exact, lift the
    object to its bound and follow the table; the C library runs it with z = NULL."""
    import itascc

    res = itascc.compile(CARRY, tmp_path / "gen")
    t = itascc.load(res.path)
    assert t.dims["n_u"] == 0 and t.dims["n_z"] == 0
    gap = [t.index("y", n) for n in ("gap_x", "gap_y", "gap_z", "twist_a", "twist_b", "twist_c")]
    ih, iside = t.index("y", "height"), t.index("y", "side")
    y0 = t.outputs(t.q_nominal, t.chi_u0)
    final = {}
    for solver in ("pinv", "qp"):
        ctrl = t.controller(solver)
        q = t.q_nominal.copy()
        for k in range(750):
            qd = ctrl.step(q, None, 0.002 * k)
            q = q + 0.002 * qd
        d = ctrl.diagnostics()
        assert d["status_text"] == "ok", solver
        y = t.outputs(q, t.chi_u0)
        np.testing.assert_allclose(y[gap], y0[gap], atol=2e-4, err_msg=solver)  # the grasp
        assert y[ih] >= 0.45 - 2e-3, (solver, y[ih])   # lifted to the bound from 0.412
        assert abs(y[iside] - (-0.05)) < 0.02, (solver, y[iside])  # following the table
        final[solver] = y
    exe = tmp_path / "carry"
    (tmp_path / "carry.c").write_text(CARRY_C)
    _run([CC, *STRICT, "-O1", f"-I{res.path}", tmp_path / "carry.c",
          res.path / "build" / "libtwo_arm_carry.a", "-lm", "-o", exe])
    assert float(_run([exe])) >= 0.45 - 2e-3
