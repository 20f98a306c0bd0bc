"""The CasADi kinematics built from the URDF agree with Pinocchio and with MuJoCo, both of
which read the very same file."""

from __future__ import annotations

import casadi as ca
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import SPECS

from itascc.kinematics import RobotKinematics

URDF = SPECS / "robots" / "ur5.urdf"
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
LINKS = ("tool0", "wrist_3_link", "forearm_link", "shoulder_link")


def casadi_pose_and_jacobian(link: str):
    """(T(q), J(q)) with J = [J_linear; J_angular] of the link origin, world-aligned."""
    rk = RobotKinematics.from_urdf("arm", URDF, JOINTS)
    q = ca.SX.sym("q", 6)
    T = rk.link_pose(link, q)
    p, R = T[:3, 3], T[:3, :3]
    Jp = ca.jacobian(p, q)
    cols = []
    for i in range(6):
        dR = ca.jacobian(ca.vec(R), q[i]).reshape((3, 3))
        W = dR @ R.T
        cols.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
    return ca.Function("fk", [q], [T, ca.vertcat(Jp, ca.horzcat(*cols))])


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(7)


@pytest.mark.parametrize("link", LINKS)
def test_against_pinocchio(link, rng):
    fk = casadi_pose_and_jacobian(link)
    model = pin.buildModelFromUrdf(str(URDF))
    data = model.createData()
    fid = model.getFrameId(link)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        T, J = (np.asarray(x) for x in fk(q))
        pin.framesForwardKinematics(model, data, q)
        J_pin = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(T, data.oMf[fid].homogeneous, atol=1e-14)
        np.testing.assert_allclose(J, J_pin, atol=1e-13)


@pytest.mark.parametrize("link", LINKS)
def test_against_mujoco(link, rng):
    fk = casadi_pose_and_jacobian(link)
    m = mujoco.MjModel.from_xml_path(str(URDF))
    d = mujoco.MjData(m)
    adr = [m.joint(j).qposadr[0] for j in JOINTS]
    dof = [m.joint(j).dofadr[0] for j in JOINTS]
    bid = m.body(link).id
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        d.qpos[adr] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_jacBody(m, d, jacp, jacr, bid)
        T, J = (np.asarray(x) for x in fk(q))
        np.testing.assert_allclose(T[:3, 3], d.xpos[bid], atol=1e-12)
        np.testing.assert_allclose(T[:3, :3], d.xmat[bid].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(J[:3], jacp[:, dof], atol=1e-12)
        np.testing.assert_allclose(J[3:], jacr[:, dof], atol=1e-12)


def test_unaligned_axes_and_limits(tmp_path, rng):
    """Revolute joints about a non-principal axis (Pinocchio's RevoluteUnaligned)."""
    text = URDF.read_text().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0.6 0.8"/>')
    urdf = tmp_path / "tilted.urdf"
    urdf.write_text(text)
    rk = RobotKinematics.from_urdf("arm", urdf, JOINTS)
    assert rk.limits[2].lower == pytest.approx(-np.pi) and rk.limits[0].velocity == 3.15
    q = ca.SX.sym("q", 6)
    f = ca.Function("f", [q], [rk.link_pose("tool0", q)])
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    for _ in range(10):
        qv = rng.uniform(-np.pi, np.pi, 6)
        pin.framesForwardKinematics(model, data, qv)
        np.testing.assert_allclose(np.asarray(f(qv)),
                                   data.oMf[model.getFrameId("tool0")].homogeneous, atol=1e-14)
