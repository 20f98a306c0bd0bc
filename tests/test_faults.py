"""The faults of issue 18 in short closed loops of the paper's cell, one at a time (the
parameters of the scenario short_faults_more): a drifting F/T bias, camera frames 40 ms late,
a stuck joint, quantised encoders, a hidden person, a burst of missed cycles. Each: commands
finite and within the joint velocity limits, contact kept, the fault reported with its
outcome and recovery."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SPECS

import itascc
from itascc.sim.paper import Simulation, summarize
from itascc.sim.paper.faults import parse_faults
from itascc.sim.paper.scenario import load_scenario
from itascc.sim.paper.sensors import DriveMonitor, QuantisedEncoders
from itascc.spec.yamlsrc import load_yaml

SPEC = SPECS / "contour_following.yaml"


def run_one(compiled, kind, vision=False, duration=3.0, fault=None, **params):
    """short with one fault of short_faults_more (its parameters changed by params, its
    times by fault)."""
    base = load_scenario(SPEC, "short_faults_more")
    f = next(f for f in base.faults if f.kind == kind)
    f = dataclasses.replace(f, params={**f.params, **params}, **(fault or {}))
    sc = dataclasses.replace(base, faults=(f,), vision=vision, duration=duration)
    sim = Simulation(SPEC, sc, compiled["contour_following"].path)
    out = sim.run()
    s = summarize(sim, out)
    assert s["all_commands_finite"] and s["max_qdot_over_limit"] <= 1.0 + 1e-9
    assert s["contact_lost_s"] == 0.0
    (rep,) = s["faults"]
    assert rep["kind"] == kind and "window" in rep
    return sim, out, s, rep


def test_ft_drift_biases_the_force_and_is_recovered_after_the_tare(compiled):
    """1 N/s for 1.5 s along the force read: the reading is 1.5 N high at the end, the
    controller (one F/T sensor, nothing to check the force against) presses 1.5 N less; after
    the tare the force is back."""
    sim, out, s, rep = run_one(compiled, "ft_drift")
    t, f = out["t"], out["force_true"]
    read = out["z"][:, sim.task.index("z", "z1")] - f  # the reading's error
    before, end = (t >= 0.3) & (t < 0.5), (t >= 1.9) & (t < 2.0)
    assert read[end].mean() - read[before].mean() == pytest.approx(1.45, abs=0.3)
    # pressed less by about the bias (the force loop lags it), back after the tare
    assert f[t > 2.7].mean() - f[(t >= 1.8) & (t < 2.0)].mean() == pytest.approx(1.1, abs=0.5)
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 1.0


def test_camera_delay_feeds_each_frame_late_and_compensated(compiled):
    """Frames 40 ms late: the frame captured at 0.40 s reaches z3 at 0.44 s, shifted by what
    the estimator's prediction of z3 did meanwhile; the estimator uses the delayed frames."""
    sim, out, s, rep = run_one(compiled, "camera_delay", vision=True)
    t, z3 = out["t"], out["z"][:, sim.task.index("z", "z3")]
    v = out["vision"]
    at = {round(float(tc), 3): th for tc, ok, th in v[:, :3] if ok}
    k40, k44 = np.flatnonzero(np.isclose(t, 0.40))[0], np.flatnonzero(np.isclose(t, 0.44))[0]
    assert np.isnan(z3[k40])  # captured, not yet delivered
    assert z3[k44] == pytest.approx(at[0.40], abs=0.01)  # the 0.40 s frame
    assert rep["z3_frames"] >= 45 and rep["z3_used_frames"] >= 0.9 * rep["z3_frames"]
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 0.1
    assert rep["window"]["y4_rms_deg"] < 3.0 and s["vision_tangent_rms_error_deg"] < 3.0


def test_a_stuck_joint_is_found_and_the_others_take_over(compiled):
    """robot 2's shoulder lift holds for 0.5 s whatever it is commanded: the cell's drive
    monitor finds it within 0.1 s (its rate under a quarter of the command), the controller
    holds it through its velocity limit (the limits in priority move the other joints), and
    the force stays within a few newtons; no other joint is reported."""
    sim, out, s, rep = run_one(compiled, "joint_stuck")
    t = out["t"]
    j = sim.task.names["q"].index("robot2.shoulder_lift_joint")
    held = (t >= 1.01) & (t < 1.5)
    assert np.ptp(out["q"][held, j]) < 2e-3  # it did not follow
    stops = s["drive_stops"]
    assert stops and all(name == "robot2.shoulder_lift_joint" for _, name in stops)
    assert 1.0 < stops[0][0] < 1.1 and all(tt < 1.6 for tt, _ in stops)
    assert rep["window"]["max_force_error_N"] < 5.0  # 28 N without the monitor
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 1.0
    # the limits given back at the end of the run
    np.testing.assert_array_equal(sim.ctrl.v_max, sim.task.controller("pinv").v_max)


def test_drive_monitor_leaves_a_joint_at_its_stop_alone():
    """A joint commanded into its joint stop does not follow either: not a drive fault."""
    mon = DriveMonitor(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    q = np.array([-1.0, 0.0])
    for k in range(40):
        held = mon.update(0.002 * k, q, np.array([-0.1, 0.1]), np.array([0.0, 0.0]))
    assert mon.events and all(j == 1 for _, j in mon.events)  # only the free joint
    assert held.tolist() == [False, True]


def test_quantised_encoders_do_not_make_the_command_chatter(compiled):
    """12-bit encoders (1.5 mrad steps, 0.8 mm at the probe): the command's change per cycle
    over the fault stays that of the run's other cycles (the sensor noise)."""
    sim, out, s, rep = run_one(compiled, "encoder_quantisation", duration=5.0,
                               fault={"at": (0.5,), "duration": 1.0}, counts_per_rev=4096)
    w = rep["window"]
    assert w["command_jitter_rad_s"] < 1.5 * w["baseline_jitter_rad_s"]
    assert w["force_rms_error_N"] < 2.0
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 1.0


def test_quantised_encoder_reading_stays_within_its_count():
    step = 2 * np.pi / 4096
    enc = QuantisedEncoders()
    q = np.array([0.1234, -1.0])
    rng = np.random.default_rng(0)
    last = None
    for _ in range(200):
        qd = rng.normal(0, 0.05, 2)
        r = enc.read(q, step, True, last, 0.002)
        assert np.all(np.abs(r - np.round(q / step) * step) <= step / 2 + 1e-15)
        q, last = q + 0.002 * qd, qd
    raw = enc.read(q, step, False, last, 0.002)
    assert np.allclose(raw / step, np.round(raw / step))


def test_a_hidden_person_is_carried_or_lost_and_found_again(compiled):
    """The standing person returns no echo for 1.5 s: the tracker's closest-person estimate
    strays from the truth, and is within 0.15 m of it again soon after they reappear."""
    sim, out, s, rep = run_one(compiled, "person_hidden")
    assert rep["max_person_error_m"] > 0.15
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 1.0
    assert rep["min_distance_m"] > 3.65


@pytest.mark.parametrize("missed, lo, hi", [(1.0, 50, 50), (0.5, 10, 40)])
def test_a_burst_of_missed_cycles(compiled, missed, lo, hi):
    sim, out, s, rep = run_one(compiled, "cycle_burst", missed=missed)
    assert lo <= rep["cycles_missed"] <= hi and s["cycles_skipped"] == rep["cycles_missed"]
    assert rep["window"]["max_force_error_N"] < 5.0
    assert rep["recovered_s"] is not None and rep["recovered_s"] < 1.0


@pytest.mark.parametrize("text, match", [
    ("{kind: cycle_burst, at: [1], missed: 0}", "missed: expected a number from 0 to 1"),
    ("{kind: camera_delay, at: [1], delay: 2}", "delay: expected a number from 0 to 1"),
    ("{kind: person_hidden, at: [1]}", "needs person"),
    ("{kind: encoder_quantisation, at: [1], counts_per_rev: 3}", "counts_per_rev"),
    ("{kind: ft_drift, at: [1], observer: true}", "unknown key 'observer'"),
])
def test_bad_new_fault_is_a_located_error(text, match):
    node = load_yaml("s.yaml", f"faults:\n  - {text}\n").as_map().req("faults")
    with pytest.raises(itascc.SpecError, match=match) as e:
        parse_faults(node)
    assert "s.yaml:2:" in str(e.value)


def test_unknown_stuck_joint_or_hidden_person_is_located(compiled):
    base = load_scenario(SPEC, "short_faults_more")
    for kind, key in (("joint_stuck", "joint"), ("person_hidden", "person")):
        f = next(f for f in base.faults if f.kind == kind)
        f = dataclasses.replace(f, params={**f.params, key: "nobody"})
        with pytest.raises(itascc.SpecError, match=f"{kind}: unknown") as e:
            Simulation(SPEC, dataclasses.replace(base, faults=(f,)),
                       compiled["contour_following"].path)
        assert "contour_following.scenarios.yaml:" in str(e.value)
