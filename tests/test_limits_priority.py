"""The velocity pinv within the joints' bounds, the lowest level giving way first (issue 18,
item 1: saturation in the null space, level by level). On laser_tracing with three levels
(tests/specs/laser_levels.yaml: the spot's position, then the laser distance and tilt, then
the posture) and on the paper's task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import itascc

HERE = Path(__file__).resolve().parent
NAN1 = [np.nan]


@pytest.fixture(scope="module")
def levels(tmp_path_factory):
    res = itascc.compile(HERE / "specs" / "laser_levels.yaml", tmp_path_factory.mktemp("ll"))
    return itascc.load(res.path)


def _step(ctrl, q, velocity, off=()):
    for n in off:
        ctrl.set_weight(n, 0.0)
    ctrl.set_joint_limits(velocity=velocity)
    ctrl.reset(q)
    qd = ctrl.step(q, NAN1, 0.0).copy()
    return qd, ctrl.diagnostics()


def _fresh(task):
    ctrl = task.controller("pinv")
    ctrl.set_target("spot_x", 0.05)    # level 1: 0.1 m/s of the spot
    ctrl.set_target("distance", 0.45)  # level 2: 0.2 m/s of the distance
    return ctrl


def _share(x0, x1, v):
    """The largest s in [0, 1] with |x0 + s (x1 - x0)| <= v."""
    s = 1.0
    for a, d in zip(x0, x1 - x0):
        if abs(a + s * d) > v:
            s = min(s, (np.sign(d) * v - a) / d)
    return s


def test_the_lowest_level_gives_way_first(levels):
    """With the velocity limits binding, the spot keeps its rows exactly; the distance and
    tilt level is met at least as well as by the levels-1 solution plus the largest share of
    level 2's that fits (the reference: each solved without bounds); the command is within
    the bounds, with a joint at its bound."""
    q, v = levels.q_nominal, 0.3
    x0, _ = _step(_fresh(levels), q, 1e9, off=("distance", "tilt_x", "tilt_y", "q"))
    x1, d1 = _step(_fresh(levels), q, 1e9, off=("q",))
    assert np.max(np.abs(x1)) > v > np.max(np.abs(x0))  # level 1 fits, levels 1-2 do not
    ref = x0 + _share(x0, x1, v) * (x1 - x0)
    ctrl = _fresh(levels)
    qd, d = _step(ctrl, q, v)
    A, b = d1["A"], d1["b"]
    l2 = np.asarray(ctrl._a["level"]) == 1  # the distance and tilt rows
    assert np.all(np.abs(qd) <= v * (1 + 1e-12)) and np.max(np.abs(qd)) == pytest.approx(v)
    assert d["velocity_scaled"] and d["level_residual"][0] < 1e-12 and d["level_met"][0]
    assert np.linalg.norm(A[l2] @ qd - b[l2]) <= np.linalg.norm(A[l2] @ ref - b[l2]) + 1e-12
    assert not d["level_met"][1]


def test_uniform_scaling_would_have_broken_the_top_level(levels):
    """The same problem, scaled uniformly as before: the spot's rows lose their motion too."""
    q, v = levels.q_nominal, 0.3
    x_all, d_all = _step(_fresh(levels), q, 1e9)
    uniform = x_all * v / np.max(np.abs(x_all))
    A = d_all["A"][:2]  # the spot's rows
    b = d_all["b"][:2]
    qd, _ = _step(_fresh(levels), q, v)
    assert np.linalg.norm(A @ uniform - b) > 0.01
    assert np.linalg.norm(A @ qd - b) < 1e-12


def test_a_held_joint_hands_its_motion_to_the_others(levels):
    """Only the spot asked for, one joint's limit tight: that joint is held at its bound and
    the other joints take over, the level whole (saturation in the null space)."""
    off = ("distance", "tilt_x", "tilt_y", "q")
    q = levels.q_nominal
    free, _ = _step(_fresh(levels), q, 1e9, off=off)
    for j in range(5):
        v = np.full(6, 1e9)
        v[j] = 0.5 * abs(free[j])
        qd, d = _step(_fresh(levels), q, v, off=off)
        assert qd[j] == pytest.approx(np.sign(free[j]) * v[j], rel=1e-12), j
        assert d["joints_saturated"] == 1 and d["level_scale"][0] == 1.0, j
        assert d["level_residual"][0] < 1e-12 and d["velocity_scaled"], j
        assert np.all(np.abs(qd) <= v * (1 + 1e-12)), j


def test_every_level_within_the_limits_if_none_binds(levels):
    """Limits that do not bind change nothing: the same command, scale 1 everywhere."""
    q = levels.q_nominal
    a, _ = _step(_fresh(levels), q, 1e9)
    b, d = _step(_fresh(levels), q, 1.1 * np.max(np.abs(a)))
    np.testing.assert_array_equal(a, b)
    assert list(d["level_scale"]) == [1.0, 1.0, 1.0] and not d["velocity_scaled"]


@pytest.mark.parametrize("v", [0.05, 0.2, 0.5])
def test_random_configurations_stay_within_bounds_and_keep_the_order(levels, v):
    """At random configurations and targets: the command within the bounds, and a level is
    scaled only if every level below it gave way entirely."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        ctrl = levels.controller("pinv")
        q = levels.q_nominal + rng.uniform(-0.4, 0.4, 6)
        ctrl.set_target("spot_x", rng.uniform(-0.1, 0.1))
        ctrl.set_target("distance", rng.uniform(0.25, 0.5))
        qd, d = _step(ctrl, q, v)
        assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= v * (1 + 1e-12))
        sc = d["level_scale"]
        for lv in range(3):
            if sc[lv] < 1.0:
                assert all(x == 0.0 for x in sc[lv + 1:])
