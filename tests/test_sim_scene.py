"""The MuJoCo cell of the paper's experiment: built from the task's own URDFs and frames, its
velocity servos track, and at the nominal configuration the probe presses the contour with the
force the task model predicts."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import SPECS

import itascc
from itascc import se3
from itascc.sim.paper.contour import default_contour
from itascc.sim.paper.scene import SceneConfig, build_scene, reset


@pytest.fixture(scope="module")
def spec():
    return itascc.parse_spec(SPECS / "contour_following.yaml")


@pytest.fixture(scope="module")
def scene(spec):
    return build_scene(spec)


def test_robots_come_from_the_task_urdfs(spec, scene):
    """tool0 of each arm in MuJoCo = Pinocchio's forward kinematics of the same file, placed
    at the spec's base pose."""
    m, d = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(-2, 2, 12)
        reset(scene, d, q)
        k = 0
        for r in spec.robots:
            model = pin.buildModelFromUrdf(str(r.urdf))
            data = model.createData()
            qr = q[k:k + 6]
            k += 6
            pin.framesForwardKinematics(model, data, qr)
            T_tool = data.oMf[model.getFrameId("tool0")].homogeneous
            T = se3.pose_matrix(r.base.xyz, r.base.rpy) @ T_tool
            b = m.body(f"{r.name}/tool0").id
            np.testing.assert_allclose(d.xpos[b], T[:3, 3], atol=1e-10)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), T[:3, :3], atol=1e-10)


def test_velocity_servos_track(spec, scene):
    m, d = scene.model, mujoco.MjData(scene.model)
    q0 = np.r_[spec.robots[0].q_nominal, spec.robots[1].q_nominal]
    q0[11] += np.pi  # off robot 2's wrist-3 limit (-2 pi), where it starts in the task
    reset(scene, d, q0)
    qd = 0.05 * np.sin(np.arange(12))
    n = int(0.5 / m.opt.timestep)
    for _ in range(n):
        d.ctrl[scene.actuators] = qd
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qvel[scene.qvel_adr], qd, atol=2e-3)
    np.testing.assert_allclose(d.qpos[scene.qpos_adr], q0 + 0.5 * qd, atol=2e-3)


def test_nominal_contact_matches_the_task_model(spec, scene):
    """At q_nominal the task predicts y3 = R - y_a = 6 mm, so 30 N at K = 5000 N/m: the probe on
    its compliant mount presses the plate with that force, touching nothing else."""
    m, d = scene.model, mujoco.MjData(scene.model)
    q0 = np.r_[spec.robots[0].q_nominal, spec.robots[1].q_nominal]
    reset(scene, d, q0)
    for _ in range(1000):
        d.ctrl[scene.actuators] = 0.0
        mujoco.mj_step(m, d)
    from itascc.sim.paper.sensors import probe_force

    f = probe_force(scene, d)
    # 30 N less what the arms' servo stiffness gives way under the load (about 1 mm)
    assert np.hypot(f[0], f[1]) == pytest.approx(30.0, abs=5.0)
    pairs = {(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact[:d.ncon]}
    assert pairs <= {("probe", "plate"), ("plate", "probe")} and pairs


def test_laser_reads_the_true_front_plane(spec, scene, tasks):
    t = tasks["contour_following"]
    m, d = scene.model, mujoco.MjData(scene.model)
    q0 = t.q_nominal
    reset(scene, d, q0)
    mujoco.mj_forward(m, d)
    dz, ax, ay = scene.config.front_plane_error
    u = t.chi_u0.copy()
    for name, v in (("h_u", dz), ("alpha_u", ax), ("beta_u", ay)):
        u[t.index("chi_u", name)] = v
    z6 = t.measurements(q0, u)[t.index("z", "z6")]
    assert scene.read(d, "laser")[0] == pytest.approx(z6, abs=1e-9)
    z6_modelled = t.measurements(q0, t.chi_u0)[t.index("z", "z6")]
    assert abs(z6 - z6_modelled) > 1e-3  # the error is there to be estimated


def test_contour_is_about_1_2_m_with_varying_curvature():
    c = default_contour()
    assert c.perimeter == pytest.approx(1.2, abs=0.05)
    pts, ang, kap = c.sample(0.001)
    np.testing.assert_allclose(pts[0], [0.0, -0.1])  # the task's contour start
    assert ang[0] == pytest.approx(np.pi)
    radii = sorted({round(-1 / k, 3) for k in kap if k < 0})
    assert radii == sorted(c.radii) and np.any(kap == 0.0)
    cfg = SceneConfig()
    assert cfg.contour == c


def test_laser_scanner_sees_walls_and_persons(spec, scene):
    from itascc.sim.paper.scene import scan

    m, d = scene.model, mujoco.MjData(scene.model)
    reset(scene, d, np.r_[spec.robots[0].q_nominal, spec.robots[1].q_nominal])
    ranges_empty = scan(scene, d)
    cfg = scene.config
    assert ranges_empty.shape == (cfg.scanner_beams,) == (181,)
    assert np.all(ranges_empty <= cfg.scanner_range) and np.min(ranges_empty) > 4.0  # walls
    d.mocap_pos[m.body("person0").mocapid[0]] = [-3.5, 0.8, 0.0]
    mujoco.mj_forward(m, d)
    r = scan(scene, d)
    hit = np.flatnonzero(r < ranges_empty - 0.5)
    sx, sy, _ = cfg.scanner_pos
    expected = np.hypot(-3.5 - sx, 0.8 - sy)
    assert hit.size >= 2 and abs(r[hit].min() - (expected - 0.07 - 0.06)) < 0.1  # the legs
    noisy = scan(scene, d, np.random.default_rng(0), sigma=0.01)
    assert 0.003 < np.std(noisy[hit] - r[hit]) < 0.03
