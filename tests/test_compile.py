"""The compiled tasks: committed sources re-generate byte for byte, numbers match the goldens,
A, B and H_u are the derivatives they claim to be, the generated C equals CasADi, and bad
input or a failed build is handled cleanly."""

from __future__ import annotations

import difflib
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import GENERATED, ROOT, SPECS, TASKS
from goldens import evaluate_points, golden_file, sample_points

import itascc
from itascc.codegen import emit
from itascc.compiler import analyse
from itascc.lower import GN_FLOOR, solve_features

UPDATE_HINT = "if the change is intended, run `make golden` and commit the result"


def _diff(expected: bytes, actual: bytes, name: str) -> str:
    lines = difflib.unified_diff(expected.decode(errors="replace").splitlines(),
                                 actual.decode(errors="replace").splitlines(),
                                 f"committed/{name}", f"regenerated/{name}", lineterm="", n=2)
    return "\n".join(list(lines)[:80])


@pytest.mark.parametrize("task", TASKS)
def test_sources_match_committed(compiled, task):
    files = compiled[task].emitted.files
    committed = GENERATED / task
    assert committed.is_dir(), f"generated/{task}/ is missing: {UPDATE_HINT}"
    on_disk = {p.name for p in committed.iterdir() if p.is_file()}
    assert on_disk == set(files), f"file sets differ: {sorted(on_disk)} vs {sorted(files)}"
    for name, data in files.items():
        old = (committed / name).read_bytes()
        assert old == data, f"generated/{task}/{name} differs:\n{_diff(old, data, name)}\n" \
                            + UPDATE_HINT


def test_same_spec_gives_identical_sources():
    spec = SPECS / "laser_tracing.yaml"
    a, b = emit(analyse(spec)), emit(analyse(spec))
    assert a.files == b.files


@pytest.mark.parametrize("task", TASKS)
def test_numeric_goldens(tasks, task):
    gold = json.loads(golden_file(task).read_text())
    t = tasks[task]
    got = evaluate_points(t, gold["points"])
    for i, (g, r) in enumerate(zip(gold["points"], got)):
        for key in ("chi_f", "y", "A", "B", "z", "H_u"):
            np.testing.assert_allclose(np.array(r[key]), np.array(g[key]), rtol=1e-9, atol=1e-11,
                                       err_msg=f"{task} point {i}: {key} differs from "
                                               f"{golden_file(task).name}; {UPDATE_HINT}")
    assert gold["points"] == [{k: p[k] for k in ("q", "chi_u")} | {k: p[k] for k in p
                              if k not in ("q", "chi_u")} for p in gold["points"]]
    # the golden points are still the seeded ones
    seeded = sample_points(t)
    for g, s in zip(gold["points"], seeded):
        np.testing.assert_allclose(g["q"], s["q"], rtol=0, atol=1e-15)


def _fd_points(task, n=3, seed=1):
    return sample_points(task, seed=seed, n=n)


@pytest.mark.parametrize("task", TASKS)
def test_A_and_B_are_derivatives_of_the_outputs(tasks, task):
    """y_dot = A qdot - B chi_u_dot: central differences of outputs() along q and chi_u."""
    t = tasks[task]
    h = 1e-6
    for pt in _fd_points(t):
        q, u = np.array(pt["q"]), np.array(pt["chi_u"])
        t.reset()
        A, B = t.jacobians(q, u)
        A_fd = np.column_stack([(t.outputs(q + h * e, u) - t.outputs(q - h * e, u)) / (2 * h)
                                for e in np.eye(len(q))])
        B_fd = np.column_stack([(t.outputs(q, u + h * e) - t.outputs(q, u - h * e)) / (2 * h)
                                for e in np.eye(len(u))])
        np.testing.assert_allclose(A, A_fd, atol=2e-7 * max(1.0, np.abs(A).max()))
        np.testing.assert_allclose(-B, B_fd, atol=2e-7 * max(1.0, np.abs(B).max()))


@pytest.mark.parametrize("task", TASKS)
def test_H_u_is_the_derivative_of_the_measurements(tasks, task):
    t = tasks[task]
    h = 1e-6
    for pt in _fd_points(t, seed=2):
        q, u = np.array(pt["q"]), np.array(pt["chi_u"])
        t.reset()
        H = t.measurement_jacobian(q, u)
        H_fd = np.column_stack([(t.measurements(q, u + h * e) - t.measurements(q, u - h * e))
                                / (2 * h) for e in np.eye(len(u))])
        np.testing.assert_allclose(H, H_fd, atol=2e-7 * max(1.0, np.abs(H).max()))


@pytest.mark.parametrize("task", TASKS)
def test_generated_c_equals_casadi(compiled, tasks, task):
    t = tasks[task]
    fns = compiled[task].lowered.functions
    for pt in _fd_points(t, seed=3):
        q, u = np.array(pt["q"]), np.array(pt["chi_u"])
        x, res, _ = solve_features(fns["gn"], q, compiled[task].lowered.chi_f_nominal, u, t.p0)
        t.chi_f = x  # already closed: the C evaluates at exactly this chi_f
        args = (q, x, u, t.p0)
        A, B = t.jacobians(q, u)
        np.testing.assert_array_equal(t.chi_f, x)
        _, A_ca, B_ca = (np.asarray(m) for m in fns["yAB"](*args)[:3])
        checks = [(t.outputs(q, u), fns["y"](*args)), (A, A_ca), (B, B_ca),
                  (t.measurements(q, u), fns["z"](*args)),
                  (t.measurement_jacobian(q, u), fns["Hu"](*args)),
                  (t.feature_jacobian(q, u), fns["Jf"](*args))]
        for c_val, ca_val in checks:
            ca_val = np.asarray(ca_val).reshape(np.shape(c_val))
            np.testing.assert_allclose(c_val, ca_val, rtol=1e-12, atol=1e-12)


def test_solve_features_closes_every_loop(tasks):
    t = tasks["contour_following"]
    t.reset()
    q = t.q_nominal + 0.1
    chi_f = t.solve_features(q, t.chi_u0)
    assert 1 <= t.gn_iterations <= 8
    np.testing.assert_array_equal(chi_f, t.chi_f)
    t.chi_f = chi_f  # forget the cache: evaluate the residual at the solution itself
    np.testing.assert_array_equal(t.solve_features(q, t.chi_u0), chi_f)
    assert t.gn_iterations == 0 and t.gn_residual < 1e-14


@pytest.mark.parametrize("task", TASKS)
def test_the_control_cycles_last_newton_step_is_checked(compiled, tasks, task):
    """The control cycle takes the closure's last Newton step without evaluating gn again;
    yAB's r, at the chi_f it evaluates, checks it: the reported residual is that of the
    chi_f the controller used (CasADi's r there), below GN_FLOOR, also where the step started
    below GN_ACCEPT (a slow motion), where before the residual reported was the one before
    the step."""
    t = tasks[task]
    gn = compiled[task].lowered.functions["gn"]
    c = t.controller("pinv")
    c.set_estimation(False)
    z = np.full(t.dims["n_z"], np.nan)
    u, p = t.chi_u0, t.p0
    for amp in (0.002, 0.05):
        stepped = 0
        for k in range(40):
            q = t.q_nominal + amp * np.sin(4.0 * 0.002 * k + np.arange(t.dims["n_q"]))
            c.step(q, z, 0.002 * k)
            d = c.diagnostics()
            r = np.abs(np.asarray(gn(q, d["chi_f"], u, p)[0])).max()
            stepped += d["gn_iterations"] > 0
            assert d["gn_residual"] < GN_FLOOR
            if d["gn_iterations"] > 0:  # evaluated at the chi_f the step gave: CasADi's
                assert d["gn_residual"] == pytest.approx(r, abs=1e-15)
        assert stepped > 30


@pytest.mark.parametrize("task", TASKS)
def test_a_start_on_the_rounding_floor_is_checked_by_yABs_r(compiled, tasks, task):
    """A control cycle whose closure started below GN_FLOOR / 4 the cycle before takes its
    start unevaluated (no gn, 0 iterations): yAB's r checks it. Along a closed loop settling
    on its setpoints (the starts reach the floor as the motion slows), with a jump in q that
    puts the start far off: the residual reported is CasADi's r at the chi_f the controller
    used, below GN_FLOOR, its y and A are CasADi's there, and A is that of the loops closed
    exactly to 1e-9; the jump's cycle takes Gauss-Newton steps again."""
    t = tasks[task]
    fns = compiled[task].lowered.functions
    gn, yAB = fns["gn"], fns["yAB"]
    c = t.controller("pinv")
    c.set_estimation(False)
    z = np.full(t.dims["n_z"], np.nan)
    u, p = t.chi_u0, t.p0
    q = t.q_nominal + 0.01  # not where init closed the loops
    jump, cycles = 2400, 2600
    its = []
    for k in range(cycles):
        if k == jump:
            q = q + 0.01
        qd = np.asarray(c.step(q, z, 0.002 * k))
        d = c.diagnostics()
        its.append(d["gn_iterations"])
        assert d["gn_residual"] < GN_FLOOR
        if its[-1] == 0 or k % 100 == 0 or k == jump:
            f = d["chi_f"]
            r = np.abs(np.asarray(gn(q, f, u, p)[0])).max()
            assert d["gn_residual"] == pytest.approx(r, abs=1e-15)
            y, A, _ = (np.asarray(v) for v in yAB(q, f, u, p))
            np.testing.assert_allclose(d["y"], y.ravel(), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(d["A"], A, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(d["A"], t.jacobians(q, u)[0], atol=1e-9)
        q = q + 0.002 * qd
    its = np.array(its)
    assert (its[:jump] == 0).sum() > 100
    assert its[jump] >= 1


@pytest.mark.parametrize("task", TASKS)
def test_the_closure_after_a_correction_starts_from_its_first_order_step(compiled, tasks, task):
    """The estimator's correction moves chi_u; the loops are re-closed from chi_f - J_f^-1
    J_u (chi_u - chi_u predicted), J_u from Hu where H_u was evaluated: once the estimate has
    settled, one or two Newton steps (two or three from the first closure's solution), to the
    loops closed as exactly as before: CasADi's r at the chi_f the controller used below
    GN_FLOOR, chi_f that of the loops closed in Python to 1e-9, and A that of the closed
    loops. Measurements consistent with q, with noise."""
    t = tasks[task]
    fns = compiled[task].lowered.functions
    gn, yAB = fns["gn"], fns["yAB"]
    c = t.controller("pinv")
    rng = np.random.default_rng(1)
    its = []
    for k in range(400):
        q = t.q_nominal + 0.05 * np.sin(4.0 * 0.002 * k + np.arange(t.dims["n_q"]))
        z = np.asarray(t.measurements(q, t.chi_u0)) + 1e-3 * rng.standard_normal(t.dims["n_z"])
        c.step(q, z, 0.002 * k)
        e = c.estimate()
        if e["n_used"] > 0:  # a correction (none where every measurement was gated)
            its.append(e["closure_steps"][1] if k >= 200 else -1)
        if k % 20:
            continue
        d = c.diagnostics()
        u, p = e["chi_u"], e["p"]  # after the contours' frames absorbed their slide
        r = np.abs(np.asarray(gn(q, d["chi_f"], u, p)[0])).max()
        assert r < GN_FLOOR
        f, _, _ = solve_features(gn, q, d["chi_f"], u, p)
        np.testing.assert_allclose(d["chi_f"], f, rtol=0, atol=1e-9)
        np.testing.assert_allclose(d["A"], np.asarray(yAB(q, f, u, p)[1]), atol=1e-9)
    settled = np.array([i for i in its if i >= 0])
    assert len(settled) > 100
    # from the first closure's solution: two or three steps, none of one (both tasks)
    assert np.all(settled <= 2) and np.mean(settled == 1) >= 0.25, np.bincount(settled)


@pytest.mark.parametrize("task", TASKS)
def test_the_first_closure_starts_from_the_last_solution(compiled, tasks, task):
    """The estimator's first closure starts from the loops' last solution (not the
    extrapolation of the solutions, which holds the corrections' noise), moved by the
    first-order step of chi_u's prediction and by its own last steps less that part,
    extrapolated: once the estimate has settled one Newton step (it took two or three),
    taken unevaluated and checked by Hu's r. z_hat and H_u are CasADi's at the loops closed in
    Python at the predicted chi_u (the last chi_u moved by its rates) and the last p, to
    1e-9. Measurements consistent with q, with noise."""
    t = tasks[task]
    fns = compiled[task].lowered.functions
    gn, zf, Hu = fns["gn"], fns["z"], fns["Hu"]
    c = t.controller("pinv")
    rng = np.random.default_rng(2)
    steps, last = [], None
    for k in range(400):
        q = t.q_nominal + 0.05 * np.sin(4.0 * 0.002 * k + np.arange(t.dims["n_q"]))
        z = np.asarray(t.measurements(q, t.chi_u0)) + 1e-3 * rng.standard_normal(t.dims["n_z"])
        c.step(q, z, 0.002 * k)
        e = c.estimate()
        if k >= 200:
            steps.append(e["closure_steps"][0])
        if last is not None and k % 20 == 0:
            u_pred = last["chi_u"] + 0.002 * last["chi_u_dot"]
            f, _, _ = solve_features(gn, q, c.diagnostics()["chi_f"], u_pred, last["p"])
            np.testing.assert_allclose(e["z_hat"], np.asarray(zf(q, f, u_pred, last["p"])).ravel(),
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(e["H_u"], np.asarray(Hu(q, f, u_pred, last["p"])),
                                       rtol=0, atol=1e-9)
        last = e
    steps = np.array(steps)
    assert np.all(steps <= 2) and np.mean(steps == 1) >= 0.25, np.bincount(steps)


def test_the_first_closures_start_is_rebuilt_after_a_setting_change(tasks):
    """A setting that may change the closures' steps (here the damping, sent again unchanged)
    drops the recorded steps. The first closure's start is then rebuilt from steps recorded
    with chi_u's part taken out only: back to one Newton step by the fourth cycle after (a
    second read found two there: a step recorded before chi_u's part could be taken out was
    extrapolated with it). The paper task, every 100 cycles over 1200."""
    t = tasks["contour_following"]
    c = t.controller("pinv")
    rng = np.random.default_rng(2)
    steps = []
    for k in range(1200):
        if k % 100 == 50:
            c.set_damping()
        q = t.q_nominal + 0.05 * np.sin(4.0 * 0.002 * k + np.arange(t.dims["n_q"]))
        z = np.asarray(t.measurements(q, t.chi_u0)) + 1e-3 * rng.standard_normal(t.dims["n_z"])
        c.step(q, z, 0.002 * k)
        steps.append(c.estimate()["closure_steps"][0])
    s = np.array(steps).reshape(12, 100)[2:]  # settled; each row from a reset at column 50
    assert s[:, 50].mean() >= 2  # the history dropped: the start is the last solution's
    assert s[:, 53].mean() <= 1.3 and s[:, 80:].mean() <= 1.2, s[:, 50:60].mean(0)


def test_dims_and_names(tasks):
    t = tasks["contour_following"]
    assert t.dims == {"n_q": 12, "n_f": 24, "n_u": 8, "n_p": 3, "n_y": 22, "n_z": 6,
                      "n_loops": 4}
    assert t.names["chi_u"] == ["y_u", "theta_u", "h_u", "alpha_u", "beta_u", "phi_f", "x_p", "y_p"]
    assert t.names["y"][:10] == [f"y{i}" for i in range(1, 11)]
    assert t.names["y"][10] == "q.robot1.shoulder_pan_joint"
    assert t.names["p"] == ["a.contour.x", "a.contour.y", "a.contour.angle"]
    assert len(t.manifest["q_nominal"]) == 12
    A, B = t.jacobians(t.q_nominal, t.chi_u0)
    assert A.shape == (22, 12) and B.shape == (22, 8)
    # secondary outputs y_si = q_i: their rows of A are the identity
    np.testing.assert_allclose(A[10:], np.eye(12), atol=1e-15)
    assert t.index("z", "z6") == 5


def test_sign_convention_dy_dchi_u_is_minus_B(tasks):
    """The person's x in the world moves y7 (the distance) one for one, away from robot 1."""
    t = tasks["contour_following"]
    _, B = t.jacobians(t.q_nominal, t.chi_u0)
    i7, ix = t.index("y", "y7"), t.index("chi_u", "x_p")
    assert -B[i7, ix] == pytest.approx(-1.0, abs=0.05)  # person at x < 0: moving +x comes closer


@pytest.mark.parametrize("bad, exc, pattern", [
    (np.zeros(11), itascc.InputError, r"q: expected shape \(12,\), got \(11,\)"),
    (np.zeros((12, 1)), itascc.InputError, r"q: expected shape \(12,\), got \(12, 1\)"),
    ("abc", itascc.InputError, r"q: expected 12 numbers"),
    (None, itascc.InputError, r"q: expected 12 numbers"),
    (np.full(12, np.nan), itascc.InputError, r"q\[0\] is not finite \(nan\)"),
    (np.r_[np.zeros(11), np.inf], itascc.InputError, r"q\[11\] is not finite \(inf\)"),
    (np.zeros(12, dtype=complex), itascc.InputError, r"q: expected 12 numbers"),
    (3.0, itascc.InputError, r"q: expected 12 numbers as a float array, got float"),
])
def test_bad_input_raises_clear_errors(tasks, bad, exc, pattern):
    t = tasks["contour_following"]
    with pytest.raises(exc, match=pattern):
        t.jacobians(bad, t.chi_u0)
    assert issubclass(exc, ValueError)  # InputError is also a ValueError
    with pytest.raises(TypeError, match="takes 2 arguments"):
        t.outputs(t.q_nominal)


def test_lists_ints_and_strided_arrays_are_accepted(tasks):
    t = tasks["laser_tracing"]
    q = t.q_nominal
    y = t.outputs(q, t.chi_u0)
    wide = np.zeros((6, 2))
    wide[:, 0] = q
    np.testing.assert_array_equal(t.outputs(wide[:, 0], t.chi_u0), y)  # non-contiguous
    np.testing.assert_array_equal(t.outputs(list(q), [0, 0, 0]), y)
    np.testing.assert_array_equal(t.outputs(q, np.zeros(3, dtype=np.int64)), y)


def test_loop_closure_failure_is_an_error_and_keeps_state(tasks):
    t = tasks["laser_tracing"]
    t.reset()
    good = t.outputs(t.q_nominal, t.chi_u0)
    before = t.chi_f
    with pytest.raises(itascc.LoopClosureError, match="loop spot"):
        t.outputs(t.q_nominal, np.array([0.0, np.pi / 2, 0.0]))  # plane tilted parallel to the beam
    np.testing.assert_array_equal(t.chi_f, before)
    np.testing.assert_array_equal(t.outputs(t.q_nominal, t.chi_u0), good)


def test_check_json_budget(tmp_path):
    out = subprocess.run([sys.executable, "-m", "itascc", "check",
                          str(SPECS / "contour_following.yaml"), "--json"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    rep = json.loads(out.stdout)
    assert (rep["dof"], rep["primary"], rep["inequality"], rep["uncertainty"],
            rep["measurements"], rep["secondary"]) == (12, 10, 1, 8, 6, 12)
    assert set(rep["loops"]) == {"a", "b", "c", "d"} and rep["rank_ok"]
    assert rep["loops"]["b"]["uncertainty"] == ["x_p", "y_p"]
    # the contour loop couples both robots: one block of all 12 joints and 22 rows
    assert len(rep["blocks"]) == 1 and len(rep["blocks"][0]["joints"]) == 12
    assert rep["blocks"][0]["rows"] == 22


def test_version():
    out = subprocess.run([sys.executable, "-m", "itascc", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == f"itascc {itascc.__version__}"


def test_failed_build_leaves_nothing(tmp_path, monkeypatch):
    out = tmp_path / "out"
    monkeypatch.setenv("CC", "false")
    with pytest.raises(itascc.BuildError, match="compiling _itascc_laser_tracing failed"):
        itascc.compile(SPECS / "laser_tracing.yaml", out)
    assert [p.name for p in out.iterdir() if not p.name.endswith(".lock")] == []


def test_recompile_replaces_the_folder_whole(compiled, tmp_path):
    src = compiled["laser_tracing"].path
    out = tmp_path / "out"
    shutil.copytree(src, out / "laser_tracing")
    (out / "laser_tracing" / "stale.txt").write_text("left over")
    itascc.compile(SPECS / "laser_tracing.yaml", out)
    assert not (out / "laser_tracing" / "stale.txt").exists()
    assert itascc.load(out / "laser_tracing").dims["n_q"] == 6


def test_load_refuses_a_mismatched_manifest(compiled, tmp_path):
    dst = tmp_path / "lt"
    shutil.copytree(compiled["laser_tracing"].path, dst)
    mf = json.loads((dst / "manifest.json").read_text())
    mf["itascc_version"] = "0.0.1"
    (dst / "manifest.json").write_text(json.dumps(mf))
    with pytest.raises(itascc.LoadError, match="generated by itascc 0.0.1"):
        itascc.load(dst)
    with pytest.raises(itascc.LoadError, match="no manifest.json"):
        itascc.load(tmp_path)


def test_load_refuses_a_changed_spec(compiled, tmp_path):
    spec = tmp_path / "laser_tracing.yaml"
    spec.write_text((SPECS / "laser_tracing.yaml").read_text().replace("0.35", "0.36"))
    (tmp_path / "robots").mkdir()
    shutil.copy(SPECS / "robots" / "ur5.urdf", tmp_path / "robots")
    path = compiled["laser_tracing"].path
    assert itascc.load(path, spec=SPECS / "laser_tracing.yaml").name == "laser_tracing"
    with pytest.raises(itascc.LoadError, match="different version of"):
        itascc.load(path, spec=spec)


def test_load_builds_from_committed_sources(tmp_path):
    """A fresh clone has sources but no binaries: load() builds them."""
    dst = tmp_path / "lt"
    shutil.copytree(GENERATED / "laser_tracing", dst, ignore=shutil.ignore_patterns("build"))
    t = itascc.load(dst)
    assert (dst / "build").is_dir() and t.outputs(t.q_nominal, t.chi_u0).shape == (11,)


def test_task_independent_objects_are_compiled_once_and_shared(tmp_path, monkeypatch):
    """The QP solver and the levels' solver read no task configuration: one object each in
    the machine's cache serves tasks of other sizes, and each task runs with it."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("ITASCC_CACHE", str(cache))
    monkeypatch.chdir(tmp_path)  # output folders given relative, as `itascc compile` defaults
    from itascc.build import warm_cache

    assert warm_cache() > 0.0  # what `make setup` does: the objects a task's build then finds
    warmed = sorted(p.name for p in cache.glob("*.o"))
    paths = [itascc.compile(spec, name).path
             for name, spec in (("a", SPECS / "laser_tracing.yaml"),
                                ("b", ROOT / "tests" / "specs" / "odd_shapes.yaml"),
                                ("c", ROOT / "tests" / "specs" / "odd_shapes.yaml"))]
    objects = sorted(p.name.split("-")[0] for p in cache.glob("*.o"))
    assert objects == ["levels", "qp_dense"]  # one each: the build folders' names not in the key
    assert sorted(p.name for p in cache.glob("*.o")) == warmed
    dofs = set()
    for path in paths:
        t = itascc.load(path)
        c = t.controller("pinv")
        c.set_estimation(False)
        qd = c.step(t.q_nominal + 0.01, np.full(t.dims["n_z"], np.nan), 0.0)
        assert np.all(np.isfinite(qd)) and c.diagnostics()["level_rank"][0] > 0
        dofs.add(t.dims["n_q"])
    assert len(dofs) == 2  # two sizes, one object


@pytest.mark.parametrize("task", TASKS)
def test_the_extension_wrapper_compiles_without_warnings(task, tmp_path):
    """The CPython wrapper of a task, with the build's flags and -Wextra -Werror: its names
    clash with no system header's (MAX_INPUT is <linux/limits.h>'s)."""
    import sysconfig

    from itascc.build import EXTRA_FLAGS, _compiler

    src = GENERATED / task / f"{task}_module.c"
    inc = [sysconfig.get_paths()["include"], np.get_include(), str(src.parent)]
    flags = [f for f in EXTRA_FLAGS if f != "-shared"]
    proc = subprocess.run([_compiler(), "-O2", *flags, "-Wextra", "-Werror",
                           *(f"-I{i}" for i in inc), "-c", str(src), "-o",
                           str(tmp_path / "module.o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_spec_with_few_moving_coordinates_builds_under_the_sanitizer(tmp_path, monkeypatch):
    """The runtime compiles with -Werror under -fsanitize=address as well, where gcc's flow
    analysis is different (odd_shapes: an uncertainty coordinate the spec never moves made it
    warn 'may be used uninitialized' on an array written before it is read)."""
    monkeypatch.setenv("ITASCC_SANITIZE", "address")
    monkeypatch.setenv("ITASCC_CACHE", str(tmp_path / "cache"))
    code = "import sys, itascc; itascc.compile(sys.argv[1], sys.argv[2], build=True)"
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    proc = subprocess.run([sys.executable, "-c", code, str(ROOT / "tests" / "specs" /
                                                           "odd_shapes.yaml"), str(tmp_path)],
                          env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_itascc_march_builds_for_the_processor_with_the_same_results(tmp_path, monkeypatch):
    """ITASCC_MARCH=native compiles every unit with -march=native, a separate build (its own
    key and cached objects); the controller's commands and estimates are the default build's
    to rounding along a closed loop with measurements. A value that is not a processor name
    is refused with the examples, and one gcc does not know fails the build with gcc's list."""
    from itascc.build import MARCH_ENV, march_flags, task_built_path

    monkeypatch.setenv("ITASCC_CACHE", str(tmp_path / "cache"))
    spec = ROOT / "task_specs" / "laser_tracing.yaml"
    runs = {}
    for march in ("", "native"):
        monkeypatch.setenv(MARCH_ENV, march)
        res = itascc.compile(spec, tmp_path / (march or "default"))
        assert march_flags() == ((f"-march={march}",) if march else ())
        built = task_built_path(res.path, res.emitted.manifest)
        assert built.exists()
        t = itascc.load(res.path)
        rng = np.random.default_rng(3)
        c = t.controller("pinv")
        out = []
        for k in range(200):
            q = t.q_nominal + 0.05 * np.sin(4.0 * 0.002 * k + np.arange(t.dims["n_q"]))
            z = np.asarray(t.measurements(q, t.chi_u0)) + 1e-3 * rng.standard_normal(
                t.dims["n_z"])
            out.append(np.r_[c.step(q, z, 0.002 * k), c.estimate()["chi_u"]])
        runs[march] = (built, np.array(out))
    assert runs[""][0].name != runs["native"][0].name  # another build key
    cpu = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if platform.machine() == "x86_64" and " avx " in cpu and shutil.which("objdump"):
        # this processor's AVX: the VEX forms of the scalar instructions (v...sd)
        vex = [subprocess.run(["objdump", "-d", str(runs[m][0])], capture_output=True,
                              text=True).stdout.count("vmovsd") for m in ("", "native")]
        assert vex[0] == 0 and vex[1] > 100, vex
    np.testing.assert_allclose(runs["native"][1], runs[""][1], rtol=0, atol=1e-10)
    monkeypatch.setenv(MARCH_ENV, "native -O0")
    with pytest.raises(itascc.BuildError, match=r"ITASCC_MARCH='native -O0': expected a "
                       r"processor name .*x86-64-v3"):
        march_flags()
    monkeypatch.setenv(MARCH_ENV, "no-such-cpu")
    with pytest.raises(itascc.BuildError, match="no-such-cpu"):
        itascc.compile(spec, tmp_path / "bad")
    assert not (tmp_path / "bad" / "laser_tracing").exists()  # nothing half-written


def test_a_failed_closures_factors_are_not_the_next_corrections_start(tmp_path):
    """A closure that fails (q jumped where the loops do not close) leaves J_f's factors of its
    last iterate, wherever it wandered: they are dropped with it. The next cycle, back at the
    q before the jump, closes its first loop at once (no Newton step, so no new factors) and
    must not start its second closure from those factors (a step of 1e-2 instead of 1e-11,
    and two Newton steps instead of one). panda_figure, whose loops cannot close 1 rad away."""
    t = itascc.load(itascc.compile(ROOT / "task_specs" / "panda_figure.yaml", tmp_path).path)
    nq, nz = t.dims["n_q"], t.dims["n_z"]
    jump = np.random.default_rng(11).standard_normal((2, nq))[1]
    c = t.controller("pinv")
    rng = np.random.default_rng(5)

    def q_at(k):
        return t.q_nominal + 0.05 * np.sin(4.0 * 0.002 * k + np.arange(nq))

    for k in range(20):
        c.step(q_at(k), np.asarray(t.measurements(q_at(k), t.chi_u0))
               + 1e-3 * rng.standard_normal(nz), 0.002 * k)
    c.step(q_at(20) + jump, np.full(nz, np.nan), 0.002 * 20)
    d, e = c.diagnostics(), c.estimate()
    assert d["status"] == 2 and e["closure_steps"][0] == 30  # the loops did not close
    q = q_at(19)
    c.step(q, np.asarray(t.measurements(q, e["chi_u"])) + 1e-11, 0.002 * 21)
    d, e = c.diagnostics(), c.estimate()
    assert d["status"] == 0 and e["n_used"] > 0
    assert list(e["closure_steps"]) == [0, 1]


def test_an_unwritable_template_cache_only_costs_the_templates_compile(tmp_path, monkeypatch):
    """The templates' compiled code is cached in the machine's cache; where it cannot be
    written there (another user's directory, a full disk: jinja2 lets the OSError through),
    the templates are compiled again and the sources come out the same."""
    import jinja2.bccache

    from itascc import codegen

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "templates"))

    monkeypatch.setenv("ITASCC_CACHE", str(tmp_path))
    monkeypatch.setattr(jinja2.bccache.tempfile, "NamedTemporaryFile", refuse)
    codegen.compile_templates()  # raised before the cache's writes were guarded
    assert not list((tmp_path / "templates").glob("*.cache"))
    a = emit(analyse(SPECS / "laser_tracing.yaml")).files
    monkeypatch.undo()
    assert emit(analyse(SPECS / "laser_tracing.yaml")).files == a
