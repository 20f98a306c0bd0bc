"""The acceleration-based scheme (control: {scheme: acceleration}): the generated
d/dt (A qdot - B chi_u_dot) against finite differences, the torques against the dynamics, the
limits, a closed loop at acceleration level, the spec's errors, and the paper's cell in torque
mode."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, SPECS

import itascc
from itascc.errors import InputError, ItasccError

LASER_ACC = ROOT / "tests" / "specs" / "laser_acceleration.yaml"
PAPER_ACC = SPECS / "contour_following_acceleration.yaml"


@pytest.fixture(scope="module")
def compiled_acc(tmp_path_factory):
    out = tmp_path_factory.mktemp("generated_acc")
    return {p.stem: itascc.compile(p, out) for p in (LASER_ACC, PAPER_ACC)}


def _v(task, q, u, qd, ud):
    A, B = task.jacobians(q, u)
    return A @ qd - B @ ud


@pytest.mark.parametrize("name", ["laser_acceleration", "contour_following_acceleration"])
def test_adq_is_the_time_derivative_of_the_velocity_closure(name, compiled_acc):
    res = compiled_acc[name]
    task = itascc.load(res.path)
    acc = res.lowered.functions["acc"]
    rng = np.random.default_rng(3)
    nq, nu = len(task.q_nominal), len(task.chi_u0)
    for _ in range(3):
        q = task.q_nominal + 0.05 * rng.standard_normal(nq)
        u = task.chi_u0 + 0.002 * rng.standard_normal(nu)
        qd, ud = 0.3 * rng.standard_normal(nq), 0.05 * rng.standard_normal(nu)
        h = 1e-6
        fd = (_v(task, q + h * qd, u + h * ud, qd, ud)
              - _v(task, q - h * qd, u - h * ud, qd, ud)) / (2 * h)
        task.outputs(q, u)
        adq = np.asarray(acc(q, task.chi_f, u, task.p0, qd, ud,
                             np.zeros(acc.size1_in(6)))).ravel()
        np.testing.assert_allclose(adq, fd, atol=1e-6 * (1 + np.max(np.abs(fd))))


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_torques_are_the_dynamics_of_the_solved_accelerations(solver, compiled_acc):
    res = compiled_acc["contour_following_acceleration"]
    task = itascc.load(res.path)
    dyn = res.lowered.functions["dyn"]
    c = task.controller(solver)
    rng = np.random.default_rng(4)
    q = task.q_nominal + 0.02 * rng.standard_normal(12)
    qd = 0.2 * rng.standard_normal(12)
    w = 5.0 * rng.standard_normal(6)
    c.set_wrench(c.links[1], w)
    tau = c.step_acc(q, qd, np.full(6, np.nan), 0.0)
    d = c.diagnostics()
    wr = np.r_[np.zeros(6), w]
    M, h = dyn(q, d["chi_f"], c.estimate()["chi_u"], task.p0, qd, c.estimate()["chi_u_dot"], wr)
    np.testing.assert_allclose(tau, np.asarray(M) @ d["qdd"] + np.asarray(h).ravel(),
                               atol=1e-9)
    assert d["status"] == 0 and np.all(np.abs(tau) <= c.tau_max)
    assert np.all(np.abs(d["qdd"]) <= c.a_max + 1e-9)


def test_torque_limits_scale_the_acceleration(compiled_acc):
    task = itascc.load(compiled_acc["laser_acceleration"].path)
    c = task.controller("pinv")
    q = task.q_nominal + 0.1
    free = c.step_acc(q, np.zeros(6), [np.nan], 0.0).copy()
    c.reset(q)
    c._impl._set("tau_max", np.full(6, 0.5 * np.max(np.abs(free))))
    tau = c.step_acc(q, np.zeros(6), [np.nan], 0.0)
    d = c.diagnostics()
    assert d["torque_limited"] and np.all(np.abs(tau) <= 0.5 * np.max(np.abs(free)) + 1e-9)


def test_closed_loop_at_acceleration_level_converges(compiled_acc):
    """A kinematic double integrator (qdd as commanded): the outputs settle as the rows'
    PD gains say, the sine of spot_x followed."""
    task = itascc.load(compiled_acc["laser_acceleration"].path)
    for solver in ("pinv", "qp"):
        c = task.controller(solver)
        c.set_estimation(False)
        q, qd, dt = task.q_nominal + 0.03, np.zeros(6), 0.002
        for k in range(2500):
            c.step_acc(q, qd, [np.nan], dt * k)
            qdd = c.diagnostics()["qdd"]
            q, qd = q + dt * qd + 0.5 * dt * dt * qdd, qd + dt * qdd
        d = c.diagnostics()
        err = d["y"][:5] - d["y_d"][:5]
        assert np.max(np.abs(err)) < 2e-4, (solver, err)


def test_schemes_refuse_the_other_step(compiled_acc, tasks):
    acc = itascc.load(compiled_acc["laser_acceleration"].path).controller("pinv")
    with pytest.raises(InputError, match="acceleration scheme"):
        acc.step(acc.task.q_nominal, [np.nan], 0.0)
    vel = tasks["laser_tracing"].controller("pinv")
    with pytest.raises(InputError, match="velocity scheme"):
        vel.step_acc(vel.task.q_nominal, np.zeros(6), [np.nan], 0.0)
    with pytest.raises(InputError, match="unknown link"):
        acc.set_wrench("arm/wrist_1_link", np.zeros(6))


BAD = {
    "gains in the velocity scheme": (
        "constraints:\n  - {output: spot_x, equal: 0.0, kp: 10.0}\n", "velocity", "gains of "
        "the acceleration scheme"),
    "unknown scheme": ("control: {scheme: torque}\n", "torque", "unknown 'torque'"),
    "kp with bandwidth": (
        "control: {scheme: acceleration}\nconstraints:\n"
        "  - {output: spot_x, equal: 0.0, kp: 10.0, bandwidth: 3.0}\n", None, "not both"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_acceleration_specs(case, tmp_path):
    body, _, message = BAD[case]
    spec = tmp_path / "t.yaml"
    spec.write_text(f"task: t\nextends: {SPECS}/laser_tracing.yaml\n{body}")
    with pytest.raises(ItasccError) as e:
        itascc.parse_spec(spec)
    assert message in str(e.value) and "t.yaml:" in str(e.value)


def test_extends_errors(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("task: a\nextends: b.yaml\n")
    b.write_text("task: b\nextends: a.yaml\n")
    with pytest.raises(ItasccError, match="extend each other"):
        itascc.parse_spec(a)
    (tmp_path / "c.yaml").write_text("task: c\nextends: nope.yaml\n")
    with pytest.raises(ItasccError, match="no spec file"):
        itascc.parse_spec(tmp_path / "c.yaml")


def test_paper_cell_in_torque_mode_keeps_the_contact(compiled_acc, tmp_path):
    """The paper's experiment 1 in the acceleration scheme on motors (3 s): the contact is
    kept and the force reaches its target."""
    from itascc.sim.dispatch import simulate

    s = simulate(SPECS / "contour_following.yaml", "short_acceleration", tmp_path,
                 compiled_acc["contour_following_acceleration"].path, frames=0)
    assert s["scheme"] == "acceleration" and s["all_commands_finite"]
    assert s["contact_lost_s"] == 0.0
    assert s["force_rms_error_N"] < 2.0
    assert s["peak_torque_fraction"] <= 1.0
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["peak_torque_Nm"] == s["peak_torque_Nm"]


def test_a_saturated_joint_hands_its_motion_to_the_others(compiled_acc):
    """pinv in the acceleration scheme saturates in the null space: a joint held at a tight
    acceleration bound keeps it, and the other joints still meet the first level (the arm
    has one redundant joint) where clipping would leave the rows short."""
    task = itascc.load(compiled_acc["laser_acceleration"].path)
    c = task.controller("pinv")
    q, qd = task.q_nominal + 0.005, np.zeros(6)
    c.step_acc(q, qd, [np.nan], 0.0)
    free = c.diagnostics()
    assert np.max(np.abs(free["qdd"])) < 5.0  # well inside the velocity limits' bounds
    A = free["A"][:5]
    # the joint whose loss leaves the first level best conditioned (without it the others
    # can meet the rows exactly; near a singularity they are damped)
    j = int(np.argmax([np.linalg.svd(np.delete(A, i, axis=1), compute_uv=False).min()
                       for i in range(6)]))
    a_max = np.full(6, 1e4)  # only joint j binds
    a_max[j] = 0.5 * abs(free["qdd"][j])
    c.reset(q)
    c._impl._set("a_max", a_max)
    c.step_acc(q, qd, [np.nan], 0.0)
    d = c.diagnostics()
    assert abs(d["qdd"][j]) <= a_max[j] + 1e-9
    rows = np.arange(5)
    np.testing.assert_allclose((d["A"] @ d["qdd"])[rows], d["b"][rows], atol=1e-6)
