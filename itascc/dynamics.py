"""Robot dynamics from URDF in CasADi: recursive Newton-Euler (RNEA) joint torques, the
joint-space inertia matrix M(q) and the bias forces h(q, qdot) of a task's robots.

As for the kinematics (kinematics.py), Pinocchio parses the model and the recursion is
rebuilt here in SX. Joints of the URDF that are not task joints (a gripper's fingers) are
locked at 0 (clipped to their limits) with ``pin.buildReducedModel``, which keeps their
bodies' inertia attached to the parent. Spatial vectors are pairs of 3-vectors (linear,
angular) at the joint frame's origin, in Pinocchio's conventions, so no 6x6 products of
symbols are formed:

    forward   v_i = X_i v_p + S_i qd_i,  a_i = X_i a_p + S_i qdd_i + v_i x S_i qd_i  (a_0 = -g)
              f_i = I_i a_i + v_i x* I_i v_i
    backward  tau_i = S_i^T f_i,  f_p += X_i^T f_i

with X_i = [M_i exp(S_i q_i)]^-1 as motion transform, M_i the joint placement in its parent.
M is the Jacobian of the torques (without gravity and velocity) w.r.t. qdd (exact: RNEA is
linear in qdd). Tests check M and h against Pinocchio's ``crba``/``rnea`` and against
MuJoCo's ``mj_fullM``/``qfrc_bias`` on the same URDF.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from itascc import se3
from itascc.errors import KinematicsError
from itascc.kinematics import _PRISMATIC, _REVOLUTE, RobotKinematics

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class _Body:
    """One joint of the reduced model, all numeric: where its torque goes (``iq``, index into
    the robot's task joints), its parent (index into the list, -1 for the base), placement
    (R, p), motion (revolute or prismatic about ``axis``) and its body's inertia."""

    iq: int
    parent: int
    R: np.ndarray
    p: np.ndarray
    revolute: bool
    axis: np.ndarray
    principal: int | None  # 0, 1, 2 for an axis along x, y, z
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # about the COM


def _clean(a: np.ndarray) -> np.ndarray:
    """Exact zeros (and ones) where rpy round-off left 1e-17, so CasADi drops those terms."""
    a = np.array(a, dtype=float)
    a[np.abs(a) < 1e-15] = 0.0
    a[np.abs(a - 1.0) < 1e-15] = 1.0
    a[np.abs(a + 1.0) < 1e-15] = -1.0
    return a


def _locked_config(model) -> np.ndarray:
    import pinocchio as pin

    q = pin.neutral(model)
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nq == 1:
            i = jm.idx_q
            q[i] = np.clip(0.0, model.lowerPositionLimit[i], model.upperPositionLimit[i])
    return q


def reduced_model(rk: RobotKinematics):
    """The Pinocchio model with every joint that is not one of ``rk.joints`` locked at 0
    (clipped to its limits); the locked bodies' inertia stays on their parents."""
    return _reduced(str(rk.urdf), tuple(rk.joints))


@lru_cache(maxsize=32)
def _reduced(urdf: str, joints: tuple[str, ...]):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    lock = [jid for jid in range(1, model.njoints) if model.names[jid] not in joints]
    if not lock:
        return model
    return pin.buildReducedModel(model, lock, _locked_config(model))


@lru_cache(maxsize=32)
def _bodies_of(urdf: str, joints: tuple[str, ...]) -> tuple[_Body, ...]:
    m = _reduced(urdf, joints)
    bodies: list[_Body] = []
    index = {0: -1}
    for jid in range(1, m.njoints):
        jm = m.joints[jid]
        kind = jm.shortname()
        if kind in _REVOLUTE or kind in _PRISMATIC:
            k = _REVOLUTE.get(kind, _PRISMATIC.get(kind))
            axis, principal = np.eye(3)[k], k
        elif kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned",
                      "JointModelRevoluteUnboundedUnaligned"):
            axis = np.asarray(jm.extract().axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            hits = [i for i in range(3) if np.allclose(axis, np.eye(3)[i])]
            principal = hits[0] if hits else None
        else:
            raise KinematicsError(f"{Path(urdf).name}: joint '{m.names[jid]}' of type {kind} "
                                  "is not supported by the dynamics", value=kind)
        M = m.jointPlacements[jid]
        inert = m.inertias[jid]
        index[jid] = len(bodies)
        bodies.append(_Body(
            iq=joints.index(m.names[jid]), parent=index[m.parents[jid]],
            R=_clean(M.rotation), p=_clean(M.translation),
            revolute="Prismatic" not in kind and kind not in _PRISMATIC,
            axis=_clean(axis), principal=principal, mass=float(inert.mass),
            com=_clean(inert.lever), inertia=_clean(inert.inertia)))
    return tuple(bodies)


def _c(a: np.ndarray) -> ca.SX:
    return ca.SX(ca.DM(np.asarray(a, dtype=float)))


def _joint_rotation(b: _Body, qi: ca.SX) -> ca.SX:
    if b.principal is not None:
        return se3.rot(b.principal, qi)[:3, :3]
    return se3.rot_axis(b.axis, qi)[:3, :3]


class _Link:
    """The symbolic transform of one joint: parent -> child for motions, child -> parent for
    forces, in two stages (the constant placement, then the joint's own motion)."""

    def __init__(self, b: _Body, qi: ca.SX) -> None:
        self.b = b
        self.RM, self.pM = _c(b.R), _c(b.p)
        if b.revolute:
            self.Rj = _joint_rotation(b, qi)
        else:
            self.d = _c(b.axis) * qi  # the joint's translation

    def motion_in(self, v: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX]:
        """A motion (v, w) of the parent frame, expressed in the child joint frame."""
        RMt = self.RM.T
        v1, w1 = RMt @ (v + ca.cross(w, self.pM)), RMt @ w
        if self.b.revolute:
            Rjt = self.Rj.T
            return Rjt @ v1, Rjt @ w1
        return v1 + ca.cross(w1, self.d), w1

    def force_out(self, f: ca.SX, n: ca.SX) -> tuple[ca.SX, ca.SX]:
        """A force (f, n) at the child joint frame, expressed at the parent frame."""
        if self.b.revolute:
            f1, n1 = self.Rj @ f, self.Rj @ n
        else:
            f1, n1 = f, n + ca.cross(self.d, f)
        f0 = self.RM @ f1
        return f0, self.RM @ n1 + ca.cross(self.pM, f0)


def _inertia_times(b: _Body, v: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The body's spatial inertia applied to the motion (v, w): (f, n) at the joint frame."""
    c = _c(b.com)
    f = b.mass * (v - ca.cross(c, w))
    return f, _c(b.inertia) @ w + ca.cross(c, f)


def rnea(rk: RobotKinematics, q: ca.SX, qd: ca.SX, qdd: ca.SX,
         gravity_base: np.ndarray) -> ca.SX:
    """tau(q, qd, qdd): the joint torques of one robot (its task joints in ``rk.joints``
    order; q, qd, qdd are that robot's slices in that order), with ``gravity_base`` the
    gravity vector in the robot's base frame."""
    bodies = _bodies_of(str(rk.urdf), tuple(rk.joints))
    n = len(rk.joints)
    if n == 0:
        return ca.SX(0, 1)
    g = np.asarray(gravity_base, dtype=float).reshape(3)
    links, vel, acc, frc = [], [], [], []
    for b in bodies:
        link = _Link(b, q[b.iq])
        if b.parent < 0:
            vp, wp = ca.SX.zeros(3), ca.SX.zeros(3)
            ap, alp = _c(-g), ca.SX.zeros(3)
        else:
            (vp, wp), (ap, alp) = vel[b.parent], acc[b.parent]
        v, w = link.motion_in(vp, wp)
        a, al = link.motion_in(ap, alp)
        s = _c(b.axis)
        sd, sdd = s * qd[b.iq], s * qdd[b.iq]
        if b.revolute:  # S qd = (0, s qd); v x S qd = (v x s qd, w x s qd)
            a, al = a + ca.cross(v, sd), al + sdd + ca.cross(w, sd)
            w = w + sd
        else:  # S qd = (s qd, 0); v x S qd = (w x s qd, 0)
            a = a + sdd + ca.cross(w, sd)
            v = v + sd
        hf, hn = _inertia_times(b, v, w)
        f, nn = _inertia_times(b, a, al)
        f = f + ca.cross(w, hf)  # v x* (h, l) = (w x h, w x l + v x h)
        nn = nn + ca.cross(w, hn) + ca.cross(v, hf)
        links.append(link)
        vel.append((v, w))
        acc.append((a, al))
        frc.append([f, nn])
    tau = [ca.SX(0)] * n
    for i in reversed(range(len(bodies))):
        b, (f, nn) = bodies[i], frc[i]
        tau[b.iq] = ca.dot(_c(b.axis), nn if b.revolute else f)
        if b.parent >= 0:
            f0, n0 = links[i].force_out(f, nn)
            frc[b.parent][0] = frc[b.parent][0] + f0
            frc[b.parent][1] = frc[b.parent][1] + n0
    return ca.vertcat(*tau)


def gravity_in_base(xyz, rpy) -> np.ndarray:
    """The world's gravity (0, 0, -9.81) expressed in a base at pose (xyz, rpy) in the world."""
    return se3.pose_matrix(xyz, rpy)[:3, :3].T @ GRAVITY_WORLD


def task_dynamics(model) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(qdot, M, h) for the whole task: a new symbol ``qdot`` (n_q), the joint-space inertia
    matrix M(q) (n_q x n_q, block diagonal over the robots) and the bias forces h(q, qdot)
    (Coriolis, centrifugal, gravity), in ``model.q``'s order, so that tau = M qdd + h."""
    n_q = model.q.numel()
    qdot = ca.SX.sym("qdot", n_q)
    blocks, hs = [], []
    k = 0
    for rk, r in zip(model.robots, model.spec.robots, strict=True):
        n = len(rk.joints)
        q, qd = model.q[k:k + n], qdot[k:k + n]
        k += n
        if n == 0:
            continue
        qdd = ca.SX.sym(f"qdd_{rk.name}", n)
        tau_a = rnea(rk, q, ca.SX.zeros(n), qdd, np.zeros(3))
        blocks.append(ca.densify(ca.jacobian(tau_a, qdd)))
        hs.append(rnea(rk, q, qd, ca.SX.zeros(n), gravity_in_base(r.base.xyz, r.base.rpy)))
    M = ca.diagcat(*blocks) if blocks else ca.SX(0, 0)
    h = ca.vertcat(*hs) if hs else ca.SX(0, 1)
    return qdot, M, h


def torque_limits(model) -> np.ndarray:
    """The URDFs' effort limits (N m or N) of the task's joints, in ``model.q``'s order."""
    out = []
    for rk in model.robots:
        m = rk.model
        out += [float(m.effortLimit[m.joints[m.getJointId(j)].idx_v]) for j in rk.joints]
    return np.array(out)
