"""Any task on a MuJoCo plant built from its spec (itascc.sim.generic): the plant's kinematics
against the compiler's, measurement bindings against the model, short closed loops of tasks
on other robots and loops than the paper's, and located errors for bad bindings."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT, SPECS

import itascc
from itascc.errors import ItasccError, SpecError
from itascc.sim.cell import load_generic
from itascc.sim.dispatch import simulate
from itascc.sim.generic import GenericSimulation
from itascc.sim.urdf import mujoco_urdf

PANDA = SPECS / "panda_figure.yaml"
CARRY = SPECS / "two_arm_carry.yaml"
LASER = SPECS / "laser_tracing.yaml"


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    out = tmp_path_factory.mktemp("generated")
    return {s.stem: itascc.compile(s, out).path for s in (PANDA, CARRY, LASER)}


def _sim(spec: Path, scenario: str | None, gen) -> GenericSimulation:
    from itascc.sim.cell import default_scenario

    ts = itascc.parse_spec(spec)
    sc = default_scenario(ts) if scenario is None else load_generic(spec, ts, scenario)
    return GenericSimulation(spec, sc, gen[spec.stem])


@pytest.mark.parametrize("spec", [PANDA, CARRY, LASER], ids=lambda p: p.stem)
def test_plant_kinematics_agree_with_the_compilers(spec, gen):
    """MuJoCo's import of the URDFs (meshes, fixed links kept) and the compiler's own reading:
    the task's outputs from MuJoCo's link poses equal the compiled model's, at random q."""
    sim = _sim(spec, None, gen)
    m, d = sim.plant.model, sim.data
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = sim.task.q_nominal + 0.1 * rng.standard_normal(len(sim.task.q_nominal))
        sim.plant.reset(d, q)
        y, z = sim.truth.evaluate(q, sim.truth.links(m, d), sim.u_true, sim.task.p0)
        assert sim.truth.residual < 1e-10
        np.testing.assert_allclose(y, sim.task.outputs(q, sim.u_true), atol=1e-9)
        if len(z):
            np.testing.assert_allclose(z, sim.task.measurements(q, sim.u_true), atol=1e-9)


def test_rangefinder_binding_measures_what_the_model_says(gen):
    """The MuJoCo rangefinder at the laser frame on the table box at the loop's true object
    reads the spec's d_s of the true world (to rounding), over random configurations."""
    sim = _sim(PANDA, "short", gen)
    d = sim.data
    bd = sim.measurements.bound[0]
    assert sim.measurements.source == {"laser_distance": "sensor:rangefinder"}
    rng = np.random.default_rng(2)
    for _ in range(6):
        q = sim.task.q_nominal + 0.05 * rng.standard_normal(7)
        sim.plant.reset(d, q)
        v = sim.measurements._value(bd, 0.0, sim.plant, d)
        assert v == pytest.approx(sim.task.measurements(q, sim.u_true)[0], abs=1e-9)


def test_default_scenario_runs_any_spec_and_estimates_within_3_sigma(gen, tmp_path):
    """laser_tracing has no scenario file: the plant from the spec alone, the laser distance
    from MuJoCo's kinematics of the true world (model_on_truth), the plane's true pose drawn
    from its prior."""
    s = simulate(LASER, None, tmp_path, gen["laser_tracing"], duration=3.0, frames=5)
    assert s["scenario"] == "default" and s["cell"] == "generic"
    assert s["measurements"]["laser_distance"]["source"] == "model_on_truth"
    assert s["all_commands_finite"] and s["max_qdot_over_limit"] <= 1.0
    for name in ("spot_x", "spot_y", "distance"):
        assert abs(s["outputs"][name]["final_error"]) < 1e-3, name
    for name, u in s["uncertainty"].items():
        assert u["within_3sigma"], (name, u)
    # at one spot the tilt is not observable: the beam is perpendicular to the plane as
    # the estimate has it, so the true tilt is off by the tilt estimate's error
    u = s["uncertainty"]
    tilt_sigma = max(u["alpha_u"]["sigma"], u["beta_u"]["sigma"])
    for name in ("tilt_x", "tilt_y"):
        assert abs(s["outputs"][name]["final_error"]) < 3 * tilt_sigma, name
    for f in ("log.csv", "summary.json", "outputs.png", "uncertainty.png", "run.gif"):
        assert (tmp_path / f).stat().st_size > 0
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["outputs"].keys() == s["outputs"].keys()
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert {"true.y.spot_x", "y_d.spot_x", "chi_u.h_u", "true.chi_u.h_u", "P.h_u"} <= set(header)


def test_seven_dof_arm_traces_the_figure_and_finds_the_table(gen, tmp_path):
    s = simulate(PANDA, "short", tmp_path, gen["panda_figure"], frames=0)
    for name in ("spot_x", "spot_y", "distance", "tilt_x", "tilt_y"):
        o = s["outputs"][name]
        assert abs(o["final_error"]) <= o["tolerance"], (name, o)
        assert o["settled_at_s"] is not None and o["settled_at_s"] < 1.5, (name, o)
    for name, u in s["uncertainty"].items():
        assert u["within_3sigma"] and u["sigma"] < 0.01, (name, u)
    assert s["nees"]["mean"] / s["nees"]["dof"] < 4.0
    assert s["all_commands_finite"]


def test_two_arms_close_a_chain_through_the_carried_box(gen, tmp_path):
    s = simulate(CARRY, "short", tmp_path, gen["two_arm_carry"], frames=0)
    assert s["all_commands_finite"]
    for name in ("gap_x", "gap_y", "gap_z", "twist_a", "twist_b", "twist_c"):
        assert s["outputs"][name]["max_abs_error"] < 2e-3, name  # the grasp holds throughout
    assert s["outputs"]["height"]["final_error"] <= s["outputs"]["height"]["tolerance"]
    # the two arms move consistently: the box's welds carry little more than its weight
    assert s["welds"]["box"]["rms_internal_force_N"] < 20.0


def test_cli_simulate_without_a_scenario(gen, tmp_path, capsys):
    from itascc.cli import main

    rc = main(["simulate", str(LASER), "--duration", "0.5", "--frames", "0",
               "--generated", str(gen["laser_tracing"]), "--out", str(tmp_path)])
    assert rc == 0
    assert json.loads((tmp_path / "summary.json").read_text())["duration_s"] == 0.5


def _scenario(tmp_path: Path, spec: Path, body: str) -> Path:
    """The spec (the same bytes, its robots folder linked: the compiled task still matches)
    beside a scenario file with the given YAML."""
    dst = tmp_path / spec.name
    dst.write_bytes(spec.read_bytes())
    (tmp_path / "robots").symlink_to(spec.parent / "robots")
    (tmp_path / f"{spec.stem}.scenarios.yaml").write_text(textwrap.dedent(body))
    return dst


BAD = {
    "unknown frame": ("""\
        scenarios:
          s:
            measurements:
              laser_distance: {sensor: rangefinder, frame: lazer, axis: -z}
        """, "no frame 'lazer'", "laser", 4),
    "unknown sensor": ("""\
        scenarios:
          s:
            measurements:
              laser_distance: {sensor: sonar, frame: laser}
        """, "unknown sensor 'sonar'", "rangefinder", 4),
    "unknown measurement": ("""\
        scenarios:
          s:
            measurements:
              distance: {sensor: rangefinder, frame: laser}
        """, "no measurement 'distance'", "laser_distance", 4),
    "unknown object frame": ("""\
        scenarios:
          s:
            objects:
              - {name: t, at: spot.o3, type: box, size: [0.1, 0.1, 0.1]}
        """, "no frame 'spot.o3'", "spot.o1", 4),
    "unknown coordinate": ("""\
        scenarios:
          s:
            uncertainty: {h: 0.01}
        """, "unknown uncertainty coordinate 'h'", "h_u", 3),
    "bad function": ("""\
        scenarios:
          s:
            measurements:
              laser_distance: {sensor: function, function: "nomodule:fn"}
        """, "function 'nomodule:fn' not found", None, 4),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_bindings_are_located_errors(case, gen, tmp_path):
    body, message, choice, line = BAD[case]
    spec = _scenario(tmp_path, LASER, body)
    with pytest.raises(SpecError) as e:
        ts = itascc.parse_spec(spec)
        GenericSimulation(spec, load_generic(spec, ts, "s"), gen["laser_tracing"])
    text = str(e.value)
    assert message in text
    assert f"laser_tracing.scenarios.yaml:{line}:" in text, text
    if choice is not None:
        assert choice in text


def test_sensor_kinds_read_the_plant(gen, tmp_path):
    """joint position, frame position and orientation, force, a user function and a camera
    through a user function, on the laser task (the one measurement rebound per run)."""
    cases = {
        "joint_position": ("{sensor: joint_position, joint: arm.shoulder_pan_joint}",
                           lambda sim, q: q[0]),
        "frame_position": ("{sensor: frame_position, frame: laser, component: z}", None),
        "frame_orientation": ("{sensor: frame_orientation, frame: laser, relative_to: "
                              "arm/base_link, component: angle}", None),
        "force": ("{sensor: force, frame: arm/wrist_3_link, component: z}", None),
        "function": ("{sensor: function, function: \"sim_helpers:laser_height\"}", None),
        "camera": ("{sensor: camera, frame: laser, function: \"sim_helpers:mean_depth\", "
                   "width: 64, height: 48}", None),
    }
    for kind, (binding, expect) in cases.items():
        d = tmp_path / kind
        d.mkdir()
        spec = _scenario(d, LASER, f"""\
            scenarios:
              s:
                measurements:
                  laser_distance: {binding}
            """)
        ts = itascc.parse_spec(spec)
        sim = GenericSimulation(spec, load_generic(spec, ts, "s"), gen["laser_tracing"])
        q = sim.task.q_nominal + 0.02
        sim.plant.reset(sim.data, q)
        sim.measurements.start(sim.plant)
        v = sim.measurements._value(sim.measurements.bound[0], 0.0, sim.plant, sim.data)
        sim.measurements.close()
        assert v is not None and np.isfinite(v), kind
        if expect is not None:
            assert v == pytest.approx(expect(sim, q), abs=1e-12), kind
        if kind == "frame_position":  # the laser site's height, as MuJoCo has it
            site = sim.plant.model.site("frame:laser").id
            assert v == pytest.approx(sim.data.site_xpos[site][2], abs=1e-12)
        if kind == "function":
            assert v == pytest.approx(sim.data.site_xpos[
                sim.plant.model.site("frame:laser").id][2], abs=1e-12)


def test_urdf_for_mujoco_resolves_packages_and_replaces_collada():
    from itascc.spec.parse import package_search_path

    ts = itascc.parse_spec(PANDA)
    xml = mujoco_urdf(ts.robots[0].urdf, package_search_path())
    assert ".dae" not in xml and "package://" not in xml
    m = mujoco.MjSpec.from_string(xml).compile()
    assert m.nmesh >= 8 and m.body("panda_hand_tcp").id > 0  # fixed links kept as bodies


def test_links_without_geometry_get_primitives(tmp_path):
    urdf = tmp_path / "bare.urdf"
    urdf.write_text("""<robot name="bare">
      <link name="base"/><link name="arm"/>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
        <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1"
        velocity="1"/></joint>
    </robot>""")
    m = mujoco.MjSpec.from_string(mujoco_urdf(urdf)).compile()
    assert m.ngeom >= 2


def test_package_uri_not_found_is_a_located_error(tmp_path):
    spec = tmp_path / "t.yaml"
    text = (ROOT / "task_specs" / "laser_tracing.yaml").read_text()
    spec.write_text(text.replace("urdf: robots/ur5.urdf", "urdf: package://nope/ur5.urdf"))
    with pytest.raises(ItasccError) as e:
        itascc.parse_spec(spec)
    assert "package://nope/ur5.urdf not found on the package path" in str(e.value)
    assert "t.yaml:" in str(e.value)


def test_package_path_from_the_spec(tmp_path):
    pkg = tmp_path / "pkgs" / "myrobot" / "urdf"
    pkg.mkdir(parents=True)
    (pkg / "ur5.urdf").write_text((ROOT / "task_specs" / "robots" / "ur5.urdf").read_text())
    spec = tmp_path / "t.yaml"
    text = (ROOT / "task_specs" / "laser_tracing.yaml").read_text()
    spec.write_text("package_path: [pkgs]\n" + text.replace(
        "urdf: robots/ur5.urdf", "urdf: package://myrobot/urdf/ur5.urdf"))
    assert itascc.parse_spec(spec).robots[0].urdf == (pkg / "ur5.urdf").resolve()
