"""A short closed loop of the compiled controller and estimator on the MuJoCo plant, and the
sensor models against MuJoCo's raw readings."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from conftest import SPECS

import itascc
from itascc.sim.paper import Simulation, simulate, summarize
from itascc.sim.paper.scenario import load_scenario
from itascc.sim.paper.scene import build_scene, reset
from itascc.sim.paper.sensors import SensorNoise, measure, probe_force, role_index

SPEC = SPECS / "contour_following.yaml"


@pytest.fixture(scope="module")
def short_run(compiled):
    sim = Simulation(SPEC, load_scenario(SPEC, "short"), compiled["contour_following"].path)
    out = sim.run()
    return sim, out, summarize(sim, out)


def test_short_closed_loop_keeps_contact_and_converges(short_run):
    sim, out, summary = short_run
    t, f = out["t"], out["force_true"]
    assert np.all(np.isfinite(out["qdot"]))
    first = np.argmax(f > 1.0)
    assert first == 0  # in contact from the start (the mount settled before t = 0)
    assert np.all(f > 1.0), "contact lost"
    late = t > 2.0
    assert np.mean(f[late]) == pytest.approx(summary["force_target_N"], abs=3.0)
    assert summary["contact_lost_s"] == 0.0
    assert abs(np.mean(f[late]) - 30.0) <= abs(np.mean(f[t < 0.5]) - 30.0)  # converging
    assert summary["arc_length_m"] == pytest.approx(0.03, abs=0.005)
    assert summary["person_source"] == "tracker"  # the people tracker, fed by the scanner
    # camera 2's vision estimate as z3, at 25 Hz, against the true tangent
    assert summary["vision_lost_fraction"] == 0.0 and summary["vision_frames"] == 75
    assert summary["vision_tangent_rms_error_deg"] < 3.0
    assert np.isfinite(out["z"][::4, sim.task.index("z", "z3")]).all()
    assert summary["tracker_switches"][0][3] is not None  # a track became the closest person
    ix = sim.task.index("chi_u", "x_p")
    persons = out["persons"].reshape(len(t), -1, 2)
    truth = persons[np.arange(len(t)), out["closest"]]
    err = np.linalg.norm(out["chi_u"][:, ix:ix + 2] - truth, axis=1)
    assert np.all(err[t > 1.0] < 0.15), err.max()


def test_sensor_models_against_raw_readings(tasks):
    spec = itascc.parse_spec(SPEC)
    task = tasks["contour_following"]
    sc = build_scene(spec)
    m, d = sc.model, mujoco.MjData(sc.model)
    q0 = np.r_[spec.robots[0].q_nominal, spec.robots[1].q_nominal]
    q_away = q0.copy()
    q_away[task.index("q", "robot2.shoulder_lift_joint")] += 0.3  # robot 2 lifted off the plate
    index = role_index(task.names["z"])
    zi = {r: task.index("z", n) for r, n in (("force", "z1"), ("tangent", "z2"),
                                             ("camera", "z3"), ("px", "z4"), ("py", "z5"),
                                             ("laser", "z6"))}
    quiet = SensorNoise(force_N=0, angle_rad=0, laser_m=0, person_m=0)
    reset(sc, d, q_away)
    for _ in range(300):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(probe_force(sc, d)) < 0.05  # tool weight compensated, no contact
    z = measure(sc, d, None, np.random.default_rng(0), quiet, index, 6)
    assert abs(z[zi["force"]]) < 0.05
    assert np.isnan(z[zi["tangent"]]) and np.isnan(z[zi["camera"]]) and np.isnan(z[zi["px"]])
    reset(sc, d, q0)
    for _ in range(1000):
        mujoco.mj_step(m, d)
    f = probe_force(sc, d)
    z = measure(sc, d, np.array([-3.6, 0.1]), np.random.default_rng(0), quiet, index, 6)
    force, tangent, laser = z[zi["force"]], z[zi["tangent"]], z[zi["laser"]]
    assert force == pytest.approx(np.hypot(f[0], f[1])) and force == pytest.approx(30, abs=5)
    assert tangent == pytest.approx(np.arctan2(f[0], f[1]))
    assert abs(tangent) < 0.08  # the probe's x along the tangent at the nominal pose (+ friction)
    assert laser == pytest.approx(sc.read(d, "laser")[0]) and 0.05 < laser < 0.15
    np.testing.assert_allclose([z[zi["px"]], z[zi["py"]]], [-3.6, 0.1])
    # contact force from the F/T model = MuJoCo's own contact force (normal, and friction)
    from itascc.sim.paper.truth import contact_force

    assert np.hypot(f[0], f[1]) == pytest.approx(contact_force(sc, d), rel=0.06)


def test_simulate_writes_its_outputs(tmp_path, compiled):
    s = simulate(SPEC, "short", tmp_path / "out", generated=compiled["contour_following"].path,
                 frames=3)
    names = {p.split("/")[-1] for p in s["files"]}
    assert {"log.csv", "summary.json", "fig6_contour.png", "fig7_persons.png",
            "fig8_outputs.png", "run.gif", "scans.npz", "camera1.png", "camera2.png",
            "tracks.csv"} <= names
    scans = np.load(tmp_path / "out" / "scans.npz")
    assert scans["ranges"].shape == (len(scans["t"]), 181) and len(scans["t"]) >= 3 * 25
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for key in ("force_rms_error_N", "contact_lost_s", "tangential_speed_rms_error_mps",
                "y4_rms_deg", "contour_rms_error_m", "min_person_distance_m",
                "person_distance_violation_s", "image_centering_rms_m", "arc_length_m",
                "person_source", "closest_person_rms_error_m", "realtime_factor"):
        assert key in summary
    header = (tmp_path / "out" / "log.csv").read_text().splitlines()[:2]
    assert "true.force_N" in header[0] and "person_source: tracker" in header[1]


def test_bad_scenario_is_a_located_error(tmp_path):
    with pytest.raises(itascc.SpecError, match="unknown scenario 'experiment9'") as e:
        load_scenario(SPEC, "experiment9")
    assert "experiment1" in e.value.choices


def test_the_scenarios_cell_is_the_papers(tmp_path):
    assert load_scenario(SPEC, "short").cell == "contour_plate"  # inherited from experiment1
    (tmp_path / "t.scenarios.yaml").write_text(
        "scenarios:\n  a: {cell: gantry, duration: 1, solver: pinv, person_source: tracker,"
        " seed: 0}\n")
    with pytest.raises(itascc.SpecError, match="unknown cell 'gantry'") as e:
        load_scenario(tmp_path / "t.yaml", "a")
    assert e.value.choices == ("contour_plate",) and "t.scenarios.yaml:2" in str(e.value)


def test_faults_are_gated_bounded_and_recovered_from(compiled):
    """F/T spike, laser dropout and missed control cycles in a short run: the spike is gated,
    the commands stay finite and within the joint velocity limits, contact is kept, and each
    fault is reported with its recovery time."""
    sim = Simulation(SPEC, load_scenario(SPEC, "short_faults"),
                     compiled["contour_following"].path)
    out = sim.run()
    s = summarize(sim, out)
    assert s["all_commands_finite"] and s["max_qdot_over_limit"] <= 1.0 + 1e-9
    assert s["contact_lost_s"] == 0.0
    kinds = [f["kind"] for f in s["faults"]]
    assert kinds == ["ft_spike", "laser_dropout", "camera_lost", "cycle_skip"]
    spike = s["faults"][0]
    assert spike["gated"] is True
    for f in s["faults"]:
        assert f["recovered_s"] is not None and f["recovered_s"] < 1.0, f
    assert s["cycles_skipped"] == 5
    z6 = out["z"][:, sim.task.index("z", "z6")]
    during = (out["t"] >= 1.0) & (out["t"] < 1.6)
    assert np.all(np.isnan(z6[during])) and np.all(np.isfinite(z6[out["t"] > 1.7]))
    # camera frames lost: z3 absent (NaN) for the 0.4 s, the estimator copes and takes the
    # camera again after it
    t, z3 = out["t"], out["z"][:, sim.task.index("z", "z3")]
    assert np.all(np.isnan(z3[(t >= 1.5) & (t < 1.9)]))
    assert np.isfinite(z3[(t > 1.9) & (t < 2.1)]).any()
    assert s["vision_tangent_rms_error_deg"] < 3.0


@pytest.mark.parametrize("text, match", [
    ("faults: [{kind: earthquake, at: [1]}]", "unknown fault kind 'earthquake'"),
    ("faults: [{kind: ft_spike, at: []}]", "fault times"),
    ("faults: [{kind: person_appears, at: [3]}]", "needs xy"),
    ("curvature_feedforward: true", "needs vision: true"),
])
def test_bad_fault_or_option_is_a_located_error(tmp_path, text, match):
    spec = tmp_path / "t.yaml"
    spec.write_text(SPEC.read_text())
    (tmp_path / "t.scenarios.yaml").write_text(
        "scenarios:\n  base: {duration: 1, solver: pinv, person_source: ground_truth, seed: 0}\n"
        f"  bad:\n    extends: base\n    {text}\n")
    with pytest.raises(itascc.SpecError, match=match) as e:
        load_scenario(spec, "bad")
    assert str(e.value).startswith(str(tmp_path / "t.scenarios.yaml") + ":")
