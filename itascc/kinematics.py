"""Robot kinematics from URDF: Pinocchio parses the model, CasADi gets the expressions.

The PyPI ``pin`` wheel has no ``pinocchio.casadi``, so the numeric model (joint placements,
axes, frame placements) is read once with Pinocchio and rebuilt symbolically here:

    T_base_link(q) = prod_i [ M_i * exp(axis_i q_i) ] * M_frame

with ``M_i`` the joint placement in its parent joint's frame. Tests check the result against
Pinocchio's own forward kinematics and Jacobians and against MuJoCo's ``mj_jac*`` on the same
URDF file.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from itascc import se3
from itascc.errors import KinematicsError, Location

log = logging.getLogger(__name__)

_REVOLUTE = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2,
             "JointModelRUBX": 0, "JointModelRUBY": 1, "JointModelRUBZ": 2}
_PRISMATIC = {"JointModelPX": 0, "JointModelPY": 1, "JointModelPZ": 2}


@dataclass(frozen=True)
class JointLimits:
    lower: float
    upper: float
    velocity: float  # rad/s or m/s


@dataclass
class RobotKinematics:
    """One robot: its Pinocchio model and the spec's joint order (indices into ``q``)."""

    name: str
    urdf: Path
    model: object  # pinocchio.Model
    joints: tuple[str, ...]
    limits: tuple[JointLimits, ...]

    @classmethod
    def from_urdf(cls, name: str, urdf: Path, joints: tuple[str, ...],
                  loc: Location | None = None) -> RobotKinematics:
        import pinocchio as pin

        if not Path(urdf).is_file():
            raise KinematicsError(f"robot {name}: URDF file not found: {urdf}", location=loc,
                                  value=str(urdf))
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except (RuntimeError, ValueError) as e:
            raise KinematicsError(f"robot {name}: Pinocchio cannot read {urdf}: {e}",
                                  location=loc, value=str(urdf)) from e
        movable = [model.names[i] for i in range(1, model.njoints)]
        limits = []
        for j in joints:
            if j not in movable:
                raise KinematicsError(f"robot {name}: the URDF has no movable joint '{j}'",
                                      location=loc, value=j, choices=movable)
            jid = model.getJointId(j)
            jm = model.joints[jid]
            if jm.nv != 1:
                raise KinematicsError(f"robot {name}: joint '{j}' ({jm.shortname()}) has "
                                      f"{jm.nv} degrees of freedom; only revolute, continuous "
                                      "and prismatic joints are supported", location=loc, value=j)
            iq, iv = jm.idx_q, jm.idx_v
            limits.append(JointLimits(float(model.lowerPositionLimit[iq]),
                                      float(model.upperPositionLimit[iq]),
                                      float(model.velocityLimit[iv])))
        return cls(name, Path(urdf), model, tuple(joints), tuple(limits))

    @property
    def links(self) -> list[str]:
        import pinocchio as pin

        return [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]

    def link_pose(self, link: str, q: ca.SX, loc: Location | None = None) -> ca.SX:
        """T_base_link(q): pose of ``link`` in the robot's base (URDF root) frame.
        ``q`` holds this robot's joints in the spec's order."""
        import pinocchio as pin

        m = self.model
        if not m.existFrame(link, pin.FrameType.BODY):
            raise KinematicsError(f"robot {self.name}: no link '{link}' in {self.urdf.name}",
                                  location=loc, value=link, choices=self.links)
        frame = m.frames[m.getFrameId(link, pin.FrameType.BODY)]
        path = []
        jid = frame.parentJoint
        while jid > 0:
            path.append(jid)
            jid = m.parents[jid]
        T = ca.SX.eye(4)
        for jid in reversed(path):
            jname = m.names[jid]
            if jname not in self.joints:
                raise KinematicsError(f"robot {self.name}: link '{link}' moves with joint "
                                      f"'{jname}', which robots.{self.name}.joints does not "
                                      "list", location=loc, value=jname, choices=self.joints)
            qi = q[self.joints.index(jname)]
            T = T @ se3.const(m.jointPlacements[jid].homogeneous) @ self._motion(jid, qi)
        return T @ se3.const(frame.placement.homogeneous)

    def _motion(self, jid: int, qi: ca.SX) -> ca.SX:
        jm = self.model.joints[jid]
        kind = jm.shortname()
        if kind in _REVOLUTE:
            return se3.rot(_REVOLUTE[kind], qi)
        if kind in _PRISMATIC:
            return se3.trans(_PRISMATIC[kind], qi)
        if kind == "JointModelRevoluteUnaligned":
            return se3.rot_axis(np.asarray(jm.extract().axis), qi)
        if kind == "JointModelPrismaticUnaligned":
            return se3.trans_axis(np.asarray(jm.extract().axis), qi)
        raise KinematicsError(f"robot {self.name}: joint type {kind} is not supported",
                              value=kind)
