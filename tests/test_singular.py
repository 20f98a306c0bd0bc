"""Singularities and infeasibility, driven kinematically (q += dt qdot from ``ctrl.step``):
the arm stretched into its elbow singularity by a target out of reach, and the paper's task
with a person closer than the robots can ever get away from. The command stays finite and
within the joint velocity limits, the primary level degrades (its residual reported, no NaN),
and the diagnostics say what is going on (damping, smallest singular value, the level not
met, the inequality active and unmet). The exact elbow singularity (rank drop at a fixed q)
is ``test_control.test_bounded_near_a_singular_configuration``."""

from __future__ import annotations

import numpy as np
import pytest

DT = 0.01


def _bounded(ctrl, qd) -> bool:
    return bool(np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= ctrl.v_max * (1 + 1e-9)))


def test_stretching_into_the_elbow_singularity(tasks):
    """laser_tracing with a laser distance of 1.5 m asked of an arm that reaches 0.85 m: the
    arm straightens its elbow (elbow_joint -> 0) and stays there, damped."""
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    ctrl.set_weight("q", 0.0)  # nothing to pull the elbow back: the singularity is reached
    ctrl.set_target("distance", 1.5)
    lam = t.manifest["control"]["damping"]
    q = t.q_nominal.copy()
    ctrl.reset(q)
    log = []
    for k in range(600):
        qd = ctrl.step(q, [np.nan], k * DT)
        assert _bounded(ctrl, qd), k
        d = ctrl.diagnostics()
        log.append((d["level_sigma_min"][0], d["level_damping"][0], d["level_residual"][0],
                    d["level_met"][0], d["velocity_scaled"], q[2]))
        q = q + DT * qd
    sig, damp, res, met, limited, elbow = (np.array(c) for c in zip(*log))
    assert abs(elbow[-1]) < 1e-2  # the elbow is straight
    assert sig[-1] < 1e-3 * sig[0]  # the smallest singular value collapses ...
    assert damp[0] == 0.0 and damp[-1] > 0.99 * lam  # ... and the damping rises to lam_max
    assert np.all(np.isfinite(res)) and res[-1] > 0.1  # the target is out of reach: reported
    # at the start the velocity limits bind (the level not met, and reported so: the
    # residual is the command's); at the end the target is out of reach
    assert limited[0] and not met[0] and not met[-1]
    assert t.outputs(q, t.chi_u0)[2] == pytest.approx(0.85, abs=0.02)  # as far as it goes


def _person_closing_in(t, solver, steps=300):
    """The closest person 1 m from the workpiece, walking in to 0.5 m: y7 >= 3.7 m cannot be
    met within the robots' reach."""
    ctrl = t.controller(solver)
    q = t.q_nominal.copy()
    ctrl.reset(q)
    i7 = t.index("y", "y7")
    x_work = t.chi_u0[t.index("chi_u", "x_p")] + t.outputs(q, t.chi_u0)[i7]  # person: x < it
    out = []
    for k in range(steps):
        z = np.full(6, np.nan)
        z[3] = x_work - (1.0 - 0.5 * k / steps)  # x_p: 1 m in front, coming to 0.5 m
        z[4] = 0.0
        qd = ctrl.step(q, z, k * DT)
        assert _bounded(ctrl, qd), (solver, k)
        out.append((qd, ctrl.diagnostics()))
        q = q + DT * qd
    return ctrl, out, i7


def test_a_person_too_close_to_escape_pinv(tasks):
    t = tasks["contour_following"]
    ctrl, out, i7 = _person_closing_in(t, "pinv")
    d = out[-1][1]
    assert d["status_text"] == "ok"  # the least-squares solution, not a failure
    assert "y7" in d["active_inequalities"] and "y7" in d["unmet_inequalities"]
    assert d["y"][i7] < 3.7
    assert not d["level_met"][0]  # the primary level degrades ...
    assert np.all(np.isfinite(d["level_residual"])) and d["level_residual"][0] > 0.1
    # ... by moving away as fast as the limits allow: y7 grows while the person walks in
    y7 = np.array([o[1]["y"][i7] for o in out])
    assert np.all(np.isfinite(y7)) and y7[-1] > 0.5 + 0.1  # the person stands at 0.5 m
    assert any(o[1]["velocity_scaled"] for o in out)


def test_a_person_too_close_to_escape_qp(tasks):
    """The QP holds y7's row as a hard constraint: infeasible. Reported as such, and the
    command is the safe one (zero), finite and within the limits, every cycle."""
    t = tasks["contour_following"]
    ctrl, out, i7 = _person_closing_in(t, "qp", steps=100)
    d = out[-1][1]
    assert d["status_text"] == "solver failed: safe command"
    assert "infeasible" in d["qp_status_text"][0]
    assert "y7" in d["unmet_inequalities"]
    np.testing.assert_array_equal(out[-1][0], np.zeros(12))
