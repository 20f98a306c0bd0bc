"""Runtime input fuzzing: the generated extension given wrong shapes, dtypes, layouts,
non-finite and huge values, and the controller's settings given bad names and values.

Every bad input raises a clear error (``InputError``, a ``ValueError``; ``TypeError`` for a
wrong argument count) naming the argument and what was expected; NaN in z is an absent
measurement; ``step`` never returns a non-finite qdot, and never one above the velocity
limits. Run under AddressSanitizer by ``make asan``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from itascc.errors import InputError, LoopClosureError

FUZZ = settings(derandomize=True, deadline=None, max_examples=150,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
CF = "contour_following"
NQ, NU, NZ = 12, 8, 6


def bad_vectors(n: int) -> dict[str, object]:
    """Arguments that are not a length-n float vector."""
    v = np.zeros(n)
    return {
        "complex": v.astype(complex), "object": np.array(["a"] * n, dtype=object),
        "str": "abc", "str_array": np.array(["1"] * n), "bytes": b"\0" * (8 * n), "None": None,
        "0-d": np.float64(1.0), "scalar": 1.0, "2-d": np.zeros((1, n)), "2-d_T": np.zeros((n, 1)),
        "short": v[:-1], "long": np.r_[v, 0.0], "empty": np.zeros(0), "dict": {},
        "nested": [[0.0] * n], "generator": (x for x in v), "longdouble": v.astype(np.longdouble),
        "datetime": np.zeros(n, "datetime64[s]"), "python_int_too_big": [10 ** 400] * n,
        "ragged": [0.0, [0.0, 1.0]] + [0.0] * (n - 2),
    }


def same_vectors(v: np.ndarray) -> dict[str, object]:
    """The same numbers in other layouts and types: all must read as ``v``."""
    w = np.zeros(2 * len(v))
    w[::2] = v
    un = np.frombuffer(b"\0" + v.tobytes(), dtype=float, offset=1)  # unaligned
    return {"list": list(v), "tuple": tuple(v), "strided": w[::2],
            "reversed_twice": v[::-1].copy()[::-1], "big_endian": v.astype(">f8"),
            "unaligned": un, "fortran_1d": np.asfortranarray(v), "memoryview": memoryview(v.copy())}


# ------------------------------------------------------------------ the Task methods


METHODS = ("outputs", "jacobians", "measurements", "measurement_jacobian", "feature_jacobian",
           "solve_features")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", sorted(bad_vectors(1)))
def test_task_methods_refuse_bad_q_and_chi_u(tasks, method, kind):
    t = tasks[CF]
    f = getattr(t, method)
    with pytest.raises(InputError, match=rf"^q: expected (shape \({NQ},\)|{NQ} numbers)"):
        f(bad_vectors(NQ)[kind], t.chi_u0)
    with pytest.raises(InputError, match=rf"^chi_u: expected (shape \({NU},\)|{NU} numbers)"):
        f(t.q_nominal, bad_vectors(NU)[kind])
    assert np.all(np.isfinite(t.outputs(t.q_nominal, t.chi_u0)))  # and the object still works


@pytest.mark.parametrize("value, message", [
    (np.nan, r"q\[3\] is not finite \(nan\)"), (np.inf, r"q\[3\] is not finite \(inf\)"),
    (-np.inf, r"q\[3\] is not finite \(-inf\)"), (1e308, r"q\[3\] = 1e\+308 is out of range"),
    (-1e13, r"q\[3\] = -1e\+13 is out of range")])
def test_task_methods_refuse_non_finite_and_huge(tasks, value, message):
    t = tasks[CF]
    q = t.q_nominal.copy()
    q[3] = value
    with pytest.raises(InputError, match=message):
        t.outputs(q, t.chi_u0)
    with pytest.raises(InputError, match=message.replace("q", "chi_f")):
        t.chi_f = np.r_[np.zeros(3), value, np.zeros(t.dims["n_f"] - 4)]
    assert np.all(np.isfinite(t.outputs(t.q_nominal, t.chi_u0)))


def test_task_methods_read_any_layout(tasks):
    t = tasks[CF]
    t.reset()
    y0 = t.outputs(t.q_nominal, t.chi_u0)
    for kind, q in same_vectors(t.q_nominal).items():
        np.testing.assert_array_equal(t.outputs(q, t.chi_u0), y0, err_msg=kind)
    for dtype in (np.float32, np.float16, np.int64, np.int8):  # safe casts to float64
        qi = np.round(t.q_nominal).astype(dtype)
        np.testing.assert_allclose(t.outputs(qi, t.chi_u0), t.outputs(qi.astype(float),
                                                                      t.chi_u0))


def test_task_methods_argument_count(tasks):
    t = tasks[CF]
    with pytest.raises(TypeError, match=r"outputs\(q, chi_u\) takes 2 arguments, got 1"):
        t.outputs(t.q_nominal)
    with pytest.raises(TypeError):
        t.outputs(q=t.q_nominal, chi_u=t.chi_u0)


# ------------------------------------------------------------------ Controller.step


@pytest.fixture(params=["pinv", "qp"])
def ctrl(request, tasks):
    return tasks[CF].controller(request.param)


Z_ABSENT = np.full(NZ, np.nan)


@pytest.mark.parametrize("kind", sorted(bad_vectors(1)))
def test_step_refuses_bad_q_and_z(tasks, ctrl, kind):
    q = tasks[CF].q_nominal
    with pytest.raises(InputError, match=rf"^q: expected (shape \({NQ},\)|{NQ} numbers)"):
        ctrl.step(bad_vectors(NQ)[kind], Z_ABSENT, 0.0)
    with pytest.raises(InputError, match=rf"^z: expected (shape \({NZ},\)|{NZ} numbers)"):
        ctrl.step(q, bad_vectors(NZ)[kind], 0.0)  # None too: absent is NaN, not None
    assert np.all(np.isfinite(ctrl.step(q, Z_ABSENT, 0.0)))


@pytest.mark.parametrize("t, message", [
    (np.nan, "t is not finite"), (np.inf, "t is not finite"), (1e308, "t is out of range"),
    ("1", "t: expected a number"), (None, "t: expected a number"),
    (np.array([0.0, 1.0]), "t: expected a number"), (1j, "t: expected a number"),
    (10 ** 400, "t: expected a number")])
def test_step_refuses_bad_t(tasks, ctrl, t, message):
    with pytest.raises(InputError, match=message):
        ctrl.step(tasks[CF].q_nominal, Z_ABSENT, t)


def test_step_argument_count(tasks, ctrl):
    with pytest.raises(TypeError, match=r"step\(q, z, t\[, out\]\) takes 3 or 4 arguments, got 2"):
        ctrl.step(tasks[CF].q_nominal, Z_ABSENT)


def test_step_into_out(tasks, ctrl):
    """step(q, z, t, out) writes qdot into out and returns out itself; a wrong out is refused
    before the cycle runs."""
    t = tasks[CF]
    ref = t.controller(ctrl.diagnostics()["solver"])
    q = t.q_nominal + 0.01
    out = np.full(t.dims["n_q"], np.nan)
    assert ctrl.step(q, Z_ABSENT, 0.0, out) is out
    np.testing.assert_array_equal(out, ref.step(q, Z_ABSENT, 0.0))
    steps = ctrl.diagnostics()["steps"]
    for bad in (np.zeros(t.dims["n_q"], np.float32), np.zeros(t.dims["n_q"] + 1),
                np.zeros((2, t.dims["n_q"]))[:, 0], [0.0] * t.dims["n_q"]):
        with pytest.raises(InputError, match="out: expected a writeable contiguous float64"):
            ctrl.step(q, Z_ABSENT, 0.0, bad)
    ro = np.zeros(t.dims["n_q"])
    ro.flags.writeable = False
    with pytest.raises(InputError, match="out"):
        ctrl.step(q, Z_ABSENT, 0.0, ro)
    assert ctrl.diagnostics()["steps"] == steps


@pytest.mark.parametrize("value, message", [
    (np.inf, r"z\[3\] is not finite \(inf\): use NaN for an absent measurement"),
    (-np.inf, r"z\[3\] is not finite \(-inf\)"), (1e300, r"z\[3\] = 1e\+300 is out of range")])
def test_step_refuses_infinite_and_huge_z(tasks, ctrl, value, message):
    z = Z_ABSENT.copy()
    z[3] = value
    with pytest.raises(InputError, match=message):
        ctrl.step(tasks[CF].q_nominal, z, 0.0)


def test_nan_in_z_is_an_absent_measurement(tasks, ctrl):
    t = tasks[CF]
    z = t.measurements(t.q_nominal, t.chi_u0)
    z[[0, 3]] = np.nan
    ctrl.reset(t.q_nominal)
    qd = ctrl.step(t.q_nominal, z, 0.0)
    e = ctrl.estimate()
    assert e["used"][0] == 0 and e["used"][3] == 0 and e["used"][4] == 1
    assert np.isnan(e["innovation"][0]) and np.all(np.isfinite(qd))


def test_step_reads_any_layout_the_same(tasks, ctrl):
    t = tasks[CF]
    z = t.measurements(t.q_nominal, t.chi_u0)
    ctrl.reset(t.q_nominal)
    ref = ctrl.step(t.q_nominal, z, 0.0)
    for kind, q in same_vectors(t.q_nominal).items():
        for zkind, zz in same_vectors(z).items():
            ctrl.reset(t.q_nominal)
            # (OSQP keeps its warm start across reset: equal to its tolerance)
            np.testing.assert_allclose(ctrl.step(q, zz, 0.0), ref, rtol=1e-6, atol=1e-12,
                                       err_msg=str((kind, zkind)))


def test_a_refused_call_changes_nothing(tasks):
    """q is read and checked whole before anything is written: a refused step leaves the
    controller exactly where it was."""
    t = tasks[CF]
    a, b = t.controller("pinv"), t.controller("pinv")
    bad = t.q_nominal.copy()
    bad[-1] = np.nan
    for k in range(5):
        q = t.q_nominal + 0.01 * k
        with pytest.raises(InputError):
            a.step(np.r_[q[:-1], np.nan], Z_ABSENT, 0.01 * k)
        with pytest.raises(InputError):
            a.step(q, np.r_[Z_ABSENT[:-1], np.inf], 0.01 * k)
        np.testing.assert_array_equal(a.step(q, Z_ABSENT, 0.01 * k),
                                      b.step(q, Z_ABSENT, 0.01 * k))


def _limits(ctrl) -> np.ndarray:
    return np.where(ctrl.v_max > 0, ctrl.v_max, np.inf) * (1 + 1e-9)


@FUZZ
@given(dq=hnp.arrays(float, NQ, elements=st.floats(-1.5, 1.5)),
       z=hnp.arrays(float, NZ, elements=st.one_of(st.just(np.nan), st.floats(-50, 50))),
       t=st.floats(0, 1e6))
def test_random_finite_inputs_give_a_finite_bounded_command(tasks, dq, z, t):
    """Any finite q (within 1.5 rad of nominal), z and t: finite qdot within the velocity
    limits, for both solvers, cycle after cycle."""
    task = tasks[CF]
    for solver in ("pinv", "qp"):
        c = _controllers(tasks)[solver]
        q = task.q_nominal + dq
        for k in range(2):
            qd = c.step(q, z, t + 0.002 * k)
            assert qd.shape == (NQ,) and np.all(np.isfinite(qd)), c.diagnostics()["status_text"]
            assert np.all(np.abs(qd) <= _limits(c))


_CACHE: dict[str, object] = {}


def _controllers(tasks):
    if not _CACHE:
        _CACHE.update({s: tasks[CF].controller(s) for s in ("pinv", "qp")})
    return _CACHE


_DTYPES = st.sampled_from([np.float64, np.float32, np.int32, np.int64, np.complex128,
                           np.bool_, np.uint8, ">f8", "<f4", np.float16])


@FUZZ
@given(arr=hnp.arrays(_DTYPES, hnp.array_shapes(min_dims=0, max_dims=3, max_side=14),
                      elements=None), which=st.sampled_from(["q", "z"]))
def test_random_arrays_are_read_or_refused_clearly(tasks, arr, which):
    """Arrays of random dtype, shape and values (NaN, inf, huge included) as q or z: a
    finite command or an InputError naming the argument; never a crash."""
    task = tasks[CF]
    c = _controllers(tasks)["pinv"]
    args = [task.q_nominal, Z_ABSENT, 0.0]
    args[0 if which == "q" else 1] = arr
    try:
        qd = c.step(*args)
    except InputError as e:
        assert str(e).startswith((f"{which}:", f"{which}[")), str(e)
    else:
        assert np.all(np.isfinite(qd))


# ------------------------------------------------------------------ settings


@pytest.fixture
def pinv(tasks):
    return tasks[CF].controller("pinv")


BAD_SETTINGS = [
    ("set_weight", ("y7", np.nan), "weight of y7: expected a finite number >= 0"),
    ("set_weight", ("y7", np.inf), "weight of y7"), ("set_weight", ("y7", 1e308), "weight of y7"),
    ("set_weight", ("y7", -1.0), "weight of y7"), ("set_weight", ("y7", "a"), "weight of y7"),
    ("set_weight", ("y7", None), "weight of y7"), ("set_weight", ("y7", [1, 2]), "weight of y7"),
    ("set_weight", ("y7", 1j), "weight of y7"),
    ("set_weight", ("y77", 1.0), "no constrained output named 'y77'"),
    ("set_weight", (None, 1.0), "expected an output name"),
    ("set_weight", (7, 1.0), "expected an output name"),
    ("set_weight", ("level:x", 1.0), "no constrained output named 'level:x'"),
    ("set_weight", ("level:99", 1.0), "no constrained output named 'level:99'"),
    ("set_weight", ("q.robot3", 1.0), "no constrained output named 'q.robot3'"),
    ("set_weight", ("", 1.0), "no constrained output named ''"),
    ("set_gain", ("y3", 1e13), "gain of y3"), ("set_gain", ("y3", -0.5), "gain of y3"),
    ("set_max_rate", ("y7", np.nan), "max_rate of y7"),
    ("set_damping", (np.nan,), "damping lam_max"), ("set_damping", (1e308,), "damping lam_max"),
    ("set_damping", (-1.0,), "damping lam_max"),
    ("set_damping", (None, -1.0), "damping sigma_threshold"),
    ("set_joint_limits", ((), (), -1.0), "velocity: expected numbers > 0"),
    ("set_joint_limits", ((), (), 0.0), "velocity: expected numbers > 0"),
    ("set_joint_limits", ((), (), np.nan), "velocity: expected numbers > 0"),
    ("set_joint_limits", ((), (), [1.0, 2.0]), r"velocity: expected shape \(12,\)"),
    ("set_joint_limits", ((), (), "fast"), r"velocity: expected shape \(12,\)"),
    ("set_joint_limits", (1.0, -1.0), "lower <= upper"),
    ("set_joint_limits", (np.nan,), "lower <= upper"),
    ("set_joint_weights", (np.zeros(NQ),), "joint weights: expected 12 positive numbers"),
    ("set_joint_weights", (np.full(NQ, 1e308),), "joint weights"),
    ("set_joint_weights", (np.ones(3),), "joint weights"),
    ("set_joint_weights", ("a",), "joint weights: expected numbers"),
    ("set_uncertainty", (np.full(NU, np.nan),), r"chi_u\[0\] is NaN"),
    ("set_uncertainty", (np.full(NU, np.inf),), r"chi_u\[0\] is out of range"),
    ("set_uncertainty", (np.zeros(3),), "chi_u: expected 8 values, got 3"),
    ("set_uncertainty", ("abc",), "chi_u: expected numbers"),
    ("set_uncertainty", (np.zeros(NU), np.full(NU, 1e300)), r"chi_u_dot\[0\] is out of range"),
    ("set_bounds", ("y7", np.nan), "lower of y7"), ("set_bounds", ("y7", 5.0, 1.0), "is above"),
    ("set_bounds", ("y1", 0.0, 1.0), "y1 is not an inequality"),
    ("set_target", ("y1", np.nan), "target of y1"), ("set_target", ("y1", "a"), "target of y1"),
    ("set_target", ("y1", {}), "unknown profile None"),
    ("set_target", ("y1", {"kind": "sine", "params": [0, 1e308, 1, 0]}), "profile params"),
    ("set_target", ("y1", {"kind": "table", "table": [[0, 1]]}), "a table is"),
    ("set_target", ("y1", {"kind": "table", "table": "ab"}), "profile table"),
    ("set_target", ("y1", {"kind": "table", "table": [[i, 0] for i in range(999)]}),
     "tables hold at most"),
    ("set_target", ("y7", 1.0), "y7 is an inequality"),
    ("set_measurement_sigma", ("z4", 0.0), "sigma of z4"),
    ("set_measurement_sigma", ("z4", 1e-300), "too small"),
    ("set_measurement_sigma", ("z4", "a"), "sigma of z4"),
    ("set_measurement_sigma", ("zz", 1.0), "no measurement named 'zz'"),
    ("set_frame_state", (np.full(3, np.inf),), r"p\[0\] is out of range"),
    ("set_frame_state", (np.zeros(2),), "p: expected 3 values, got 2"),
]


def _call(ctrl, method, args):
    if method == "set_joint_limits":  # () stands for "not given"
        args = tuple(None if isinstance(a, tuple) and not a else a for a in args)
    return getattr(ctrl, method)(*args)


@pytest.mark.parametrize("method, args, message", BAD_SETTINGS,
                         ids=[f"{m}{i}" for i, (m, _, _) in enumerate(BAD_SETTINGS)])
def test_bad_settings_are_refused_and_change_nothing(tasks, pinv, method, args, message):
    t = tasks[CF]
    ref = t.controller("pinv").step(t.q_nominal, Z_ABSENT, 0.0)
    with pytest.raises(InputError, match=message):
        _call(pinv, method, args)
    np.testing.assert_array_equal(pinv.step(t.q_nominal, Z_ABSENT, 0.0), ref)


@FUZZ
@given(gain=st.floats(0, 1e12), weight=st.floats(0, 1e12), lam=st.floats(0, 1e12),
       eps=st.floats(0, 1e12), wq=st.floats(1e-12, 1e12), v=st.floats(1e-300, 1e12))
def test_extreme_but_valid_settings_give_a_finite_bounded_command(tasks, gain, weight, lam, eps,
                                                                  wq, v):
    task = tasks[CF]
    for solver in ("pinv", "qp"):
        c = task.controller(solver)
        c.set_gain("y3", gain)
        c.set_weight("y7", weight)
        c.set_damping(lam, eps)
        c.set_joint_weights(np.full(NQ, wq))
        c.set_joint_limits(velocity=v)
        qd = c.step(task.q_nominal + 0.05, Z_ABSENT, 0.0)
        assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= v * (1 + 1e-9))


def test_private_set_refuses_bad_keys_and_values(pinv):
    with pytest.raises(KeyError, match="unknown controller setting 'nope'"):
        pinv._impl._set("nope", [1.0])
    with pytest.raises(TypeError):
        pinv._impl._set(5, [1.0])
    with pytest.raises(InputError, match="tab: expected at most"):
        pinv._impl._set("tab", np.zeros(10 ** 6))
    with pytest.raises(InputError, match=r"scalars\[7\] = 1e\+300 is out of range"):
        pinv._impl._set("scalars", np.r_[np.zeros(7), 1e300])


# ------------------------------------------------------------------ the estimator


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_an_outlier_taken_after_gating_is_undone_not_fatal(tasks, solver):
    """The people tracker reports 1e6 m for 40 cycles: gated, then (regain_after) taken,
    which moves the person where the loops cannot close. The correction is undone (counted
    in estimate()["undone"]), the command stays finite, and good measurements are used
    again at once (before: the safe command for ever)."""
    t = tasks[CF]
    c = t.controller(solver)
    z = Z_ABSENT.copy()
    for k in range(40):
        z[3] = 1e6
        qd = c.step(t.q_nominal, z, 0.002 * k)
        assert np.all(np.isfinite(qd))
    assert c.estimate()["undone"] > 0
    for k in range(40, 80):
        z[3] = -3.6
        qd = c.step(t.q_nominal, z, 0.002 * k)
    assert c.diagnostics()["status_text"] == "ok"
    assert c.estimate()["chi_u"][t.index("chi_u", "x_p")] == pytest.approx(-3.6, abs=1e-3)


def test_time_going_backwards_keeps_a_finite_state(tasks, ctrl):
    t = tasks[CF]
    z = t.measurements(t.q_nominal, t.chi_u0)
    for tt in (10.0, 5.0, 0.0, -3.0, 1.0):
        assert np.all(np.isfinite(ctrl.step(t.q_nominal, z, tt)))
    e = ctrl.estimate()
    assert np.all(np.isfinite(e["P"])) and np.all(np.isfinite(e["chi_u"]))


def test_loop_closure_errors_are_clear(tasks):
    t = tasks["laser_tracing"]
    with pytest.raises(LoopClosureError, match="the position loops do not close"):
        t.outputs(t.q_nominal, [0.0, np.pi / 2, 0.0])  # the plane along the beam
    t.reset()
