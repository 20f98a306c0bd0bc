"""The CasADi dynamics (RNEA, M(q), h(q, qdot)) agree with Pinocchio's rnea/crba and with
MuJoCo's mj_fullM/qfrc_bias, all three reading the same URDF file."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import casadi as ca
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import SPECS

import itascc
from itascc import dynamics as dy
from itascc.kinematics import RobotKinematics
from itascc.model import build_model
from itascc.sim.urdf import mujoco_urdf
from itascc.spec.parse import package_search_path
from itascc.spec.schema import Pose

UR5 = SPECS / "robots" / "ur5.urdf"
UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
TILT = (0.3, 0.0, 0.0)  # a base rolled about x: gravity then has a y component in the base
# MuJoCo reads the URDF's numbers from text as Pinocchio does and computes in double; what
# differs is the order of operations (and its principal-axes rotation of each inertia), so
# agreement is at round-off, scaled by the largest entry.
MJ_RTOL = 1e-10


def _panda():
    r = itascc.parse_spec(SPECS / "panda_figure.yaml").robots[0]
    return r.urdf, tuple(r.joints)


def _functions(rk: RobotKinematics, g: np.ndarray):
    n = len(rk.joints)
    q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
    tau = dy.rnea(rk, q, qd, qdd, g)
    M = ca.jacobian(dy.rnea(rk, q, ca.SX.zeros(n), qdd, np.zeros(3)), qdd)
    h = dy.rnea(rk, q, qd, ca.SX.zeros(n), g)
    return (ca.Function("rnea", [q, qd, qdd], [tau], {"cse": True}),
            ca.Function("Mh", [q, qd], [M, h], {"cse": True}))


def _pin_M(model, data, q):
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def _pin_order(rk, model):
    """Index of each reduced-model joint's velocity in the task's joint order."""
    return [rk.joints.index(model.names[j]) for j in range(1, model.njoints)]


def _against_pinocchio(rk: RobotKinematics, g: np.ndarray, rng, trials: int = 10):
    f_tau, f_Mh = _functions(rk, g)
    model = dy.reduced_model(rk)
    model.gravity.linear = g
    data = model.createData()
    assert model.nv == len(rk.joints)
    perm = _pin_order(rk, model)  # pin vector[k] = ours[perm[k]]
    lo = np.array([lim.lower for lim in rk.limits])
    hi = np.array([lim.upper for lim in rk.limits])
    worst = 0.0
    for _ in range(trials):
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
        qd, qdd = rng.uniform(-2, 2, (2, len(q)))
        tau = np.asarray(f_tau(q, qd, qdd)).ravel()
        M, h = (np.asarray(x) for x in f_Mh(q, qd))
        qp, qdp, qddp = q[perm], qd[perm], qdd[perm]
        errs = (np.abs(tau[perm] - pin.rnea(model, data, qp, qdp, qddp)).max(),
                np.abs(M[np.ix_(perm, perm)] - _pin_M(model, data, qp)).max(),
                np.abs(h.ravel()[perm] - pin.rnea(model, data, qp, qdp, 0 * qp)).max())
        worst = max(worst, *errs)
    assert worst < 1e-10
    return worst


@pytest.fixture
def rng():
    return np.random.default_rng(15)


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), TILT])
def test_ur5_against_pinocchio(rpy, rng):
    rk = RobotKinematics.from_urdf("arm", UR5, UR5_JOINTS)
    _against_pinocchio(rk, dy.gravity_in_base((0, 0, 0), rpy), rng)


def test_panda_fingers_locked(rng):
    """The fingers are not task joints: the reduced model has the 7 arm joints, and its M and h
    are the full model's arm block at finger q = 0, qd = 0 (their bodies stay attached)."""
    urdf, joints = _panda()
    rk = RobotKinematics.from_urdf("panda", urdf, joints)
    g = dy.gravity_in_base((0, 0, 0), TILT)
    _against_pinocchio(rk, g, rng)
    full = pin.buildModelFromUrdf(str(urdf))
    full.gravity.linear = g
    data = full.createData()
    assert full.nv == 9
    _, f_Mh = _functions(rk, g)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 7)
        qd = rng.uniform(-2, 2, 7)
        M, h = (np.asarray(x) for x in f_Mh(q, qd))
        qf, qdf = np.r_[q, 0, 0], np.r_[qd, 0, 0]
        np.testing.assert_allclose(M, _pin_M(full, data, qf)[:7, :7], atol=1e-12)
        np.testing.assert_allclose(h.ravel(), pin.rnea(full, data, qf, qdf, 0 * qf)[:7],
                                   atol=1e-11)


def test_unaligned_prismatic_and_spec_order(tmp_path, rng):
    """Revolute joints about a non-principal axis, a prismatic joint, and task joints listed
    out of the URDF's order."""
    text = UR5.read_text().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0.6 0.8"/>', 1)
    text = text.replace('<joint name="elbow_joint" type="revolute">',
                        '<joint name="elbow_joint" type="prismatic">')
    assert 'type="prismatic"' in text
    urdf = tmp_path / "odd.urdf"
    urdf.write_text(text)
    joints = tuple(reversed(UR5_JOINTS))
    rk = RobotKinematics.from_urdf("odd", urdf, joints)
    kinds = {m.shortname() for m in dy.reduced_model(rk).joints}
    assert {"JointModelRevoluteUnaligned", "JointModelPY"} <= kinds
    _against_pinocchio(rk, dy.gravity_in_base((0, 0, 0), TILT), rng)


def _tilted(spec):
    """two_arm_carry with the right robot's base also rolled (its yaw pi kept)."""
    left, right = spec.robots
    right = dataclasses.replace(right, base=Pose(right.base.xyz, (TILT[0], 0.0, np.pi)))
    return dataclasses.replace(spec, robots=(left, right))


@pytest.mark.parametrize("tilt", [False, True])
def test_two_arm_task_dynamics(tilt, rng):
    spec = itascc.parse_spec(SPECS / "two_arm_carry.yaml")
    if tilt:
        spec = _tilted(spec)
    model = build_model(spec)
    qdot, M, h = dy.task_dynamics(model)
    n = model.q.numel()
    assert M.shape == (n, n) and h.shape == (n, 1) and qdot.shape == (n, 1)
    f = ca.Function("Mh", [model.q, qdot], [M, h], {"cse": True})
    assert f.n_instructions() < 4000  # two UR5: about 1300 each
    np.testing.assert_array_equal(dy.torque_limits(model), [150, 150, 150, 28, 28, 28] * 2)
    pm = pin.buildModelFromUrdf(str(UR5))
    data = pm.createData()
    for _ in range(5):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)
        Mn, hn = (np.asarray(x) for x in f(q, qd))
        np.testing.assert_array_equal(Mn[:6, 6:], 0)
        k = 0
        for r in spec.robots:
            pm.gravity.linear = dy.gravity_in_base(r.base.xyz, r.base.rpy)
            s = slice(k, k + 6)
            np.testing.assert_allclose(Mn[s, s], _pin_M(pm, data, q[s]), atol=1e-10)
            np.testing.assert_allclose(hn[s].ravel(), pin.rnea(pm, data, q[s], qd[s],
                                                              np.zeros(6)), atol=1e-10)
            k += 6
    if tilt:  # the rolled base sees gravity with a y component
        g = dy.gravity_in_base(spec.robots[1].base.xyz, spec.robots[1].base.rpy)
        assert abs(g[1]) > 2.0 and np.linalg.norm(g) == pytest.approx(9.81)


def test_ur5_instruction_count():
    rk = RobotKinematics.from_urdf("arm", UR5, UR5_JOINTS)
    f_tau, f_Mh = _functions(rk, dy.gravity_in_base((0, 0, 0), (0, 0, 0)))
    assert f_tau.n_instructions() < 1000
    assert f_Mh.n_instructions() < 2000


def _mujoco(urdf, g):
    spec = mujoco.MjSpec.from_string(mujoco_urdf(urdf, package_search_path()))
    for j in spec.joints:
        j.armature = 0.0
    m = spec.compile()
    m.opt.gravity[:] = g
    return m


def _urdf_inertias(urdf):
    """(mass, principal moments) of each link with an <inertial>, from the file's text."""
    out = {}
    for link in ET.parse(urdf).getroot().findall("link"):
        el = link.find("inertial")
        if el is None:
            continue
        i = {k: float(el.find("inertia").get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz",
                                                             "iyz")}
        tensor = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                           [i["ixz"], i["iyz"], i["izz"]]])
        out[link.get("name")] = (float(el.find("mass").get("value")),
                                 np.sort(np.linalg.eigvalsh(tensor)))
    return out


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_against_mujoco(robot, rng):
    """M and h against MuJoCo; MuJoCo's inertias are the URDF's (balanceinertia, which
    mujoco_urdf turns on, changed none: each one satisfies the triangle inequality); for the
    Panda the fingers stay at q = 0, qd = 0 and only the arm's rows and columns compare."""
    urdf, joints = (UR5, UR5_JOINTS) if robot == "ur5" else _panda()
    g = dy.gravity_in_base((0, 0, 0), TILT)
    m = _mujoco(urdf, g)
    d = mujoco.MjData(m)
    for name, (mass, moments) in _urdf_inertias(urdf).items():
        b = m.body(name).id
        assert m.body_mass[b] == pytest.approx(mass, rel=1e-15)
        np.testing.assert_allclose(np.sort(m.body_inertia[b]), moments, rtol=1e-12, atol=1e-18)
    rk = RobotKinematics.from_urdf(robot, urdf, joints)
    _, f_Mh = _functions(rk, g)
    adr = [m.joint(j).qposadr[0] for j in joints]
    dof = [m.joint(j).dofadr[0] for j in joints]
    assert m.nv == (6 if robot == "ur5" else 9)
    full = np.zeros((m.nv, m.nv))
    worst = 0.0
    for _ in range(10):
        q, qd = rng.uniform(-1.5, 1.5, len(joints)), rng.uniform(-2, 2, len(joints))
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        d.qpos[adr], d.qvel[dof] = q, qd
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        M, h = (np.asarray(x) for x in f_Mh(q, qd))
        M_mj, h_mj = full[np.ix_(dof, dof)], d.qfrc_bias[dof]
        worst = max(worst, np.abs(M - M_mj).max() / np.abs(M_mj).max(),
                    np.abs(h.ravel() - h_mj).max() / np.abs(h_mj).max())
    assert worst < MJ_RTOL
