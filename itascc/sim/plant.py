"""The MuJoCo plant of any task, built from its spec and a generic scenario.

- each robot from its URDF (``itascc.sim.urdf``: meshes where MuJoCo can read them,
  primitive geometry otherwise) at the spec's base pose, gravity compensated, the task's
  joints behind velocity servos (MuJoCo's integrated-velocity actuator: the command
  integrates into a position reference held by kp (q_ref - q) - kv qdot), every other joint
  (fingers, say) held where it is by an equality;
- every frame of the task as a site at its true pose (the uncertainty coordinates at their
  true values), drawn as a small triad;
- the scenario's objects at their true poses, welded to a second frame where they close a
  chain;
- the sensors that the scenario's measurement bindings need (``itascc.sim.bindings``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from itascc import se3
from itascc.sim.cell import GenericScenario
from itascc.sim.truth import WORLD, TruthModel, body_pose
from itascc.sim.urdf import mujoco_urdf
from itascc.spec.schema import TaskSpec

SERVO_KP = 20000.0  # N m / rad, the velocity servos' position gain
SERVO_KV = 400.0  # N m s / rad
ARMATURE = 0.05  # kg m^2, rotor inertia at each joint
TRIAD = 0.04  # m, the length of a frame's drawn axes
GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
              "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
              "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "plane": mujoco.mjtGeom.mjGEOM_PLANE}


def quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


@dataclass
class Plant:
    model: mujoco.MjModel
    spec: TaskSpec
    scenario: GenericScenario
    qpos_adr: np.ndarray  # (n_q,) in the task's q order
    qvel_adr: np.ndarray
    actuators: np.ndarray
    sites: dict[str, str]  # task frame -> its site's name
    welds: list[Weld]

    def reset(self, data: mujoco.MjData, q: np.ndarray) -> None:
        """Joints at q, their servos holding q; welded objects where their first frame is,
        each weld's relative pose the one of this configuration (no internal force)."""
        m = self.model
        mujoco.mj_resetData(m, data)
        data.qpos[self.qpos_adr] = q
        data.act[m.actuator_actadr[self.actuators]] = q
        mujoco.mj_kinematics(m, data)
        for wd in self.welds:
            T = body_pose(m, data, wd.body) @ wd.T
            adr = m.jnt_qposadr[m.joint(f"object:{wd.name}").id]
            data.qpos[adr:adr + 3] = T[:3, 3]
            data.qpos[adr + 3:adr + 7] = quat(T[:3, :3])
        mujoco.mj_kinematics(m, data)
        for wd in self.welds:
            for eq_name in wd.equalities:
                e = m.equality(eq_name).id
                T1 = body_pose(m, data, m.body(m.eq_obj1id[e]).name)
                T2 = body_pose(m, data, m.body(m.eq_obj2id[e]).name)
                rel = np.linalg.solve(T1, T2)  # body2 in body1's frame
                m.eq_data[e, 0:3] = 0.0
                m.eq_data[e, 3:6] = rel[:3, 3]
                m.eq_data[e, 6:10] = quat(rel[:3, :3])
        mujoco.mj_forward(m, data)


@dataclass(frozen=True)
class Weld:
    name: str  # the object's
    body: str  # the body of its first frame
    T: np.ndarray  # the object's pose on that body
    equalities: tuple[str, ...]


def _site_name(frame: str) -> str:
    return "frame:" + frame


def _add_triad(body: mujoco.MjsBody, T: np.ndarray, name: str) -> None:
    """The frame's site and its axes drawn as sites too (rays, as a rangefinder's, pass
    through sites: the drawing never changes a measurement)."""
    body.add_site(name=name, pos=T[:3, 3], quat=quat(T[:3, :3]), size=[0.006, 0, 0],
                  rgba=[0.9, 0.9, 0.2, 0.8])
    for k, rgba in enumerate(([0.9, 0.1, 0.1, 1], [0.1, 0.8, 0.1, 1], [0.1, 0.2, 0.9, 1])):
        body.add_site(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.002, 0, 0], rgba=rgba,
                      fromto=np.r_[T[:3, 3], T[:3, 3] + TRIAD * T[:3, k]])


def build_plant(spec: TaskSpec, scenario: GenericScenario, truth: TruthModel,
                u_true: np.ndarray, control_dt: float) -> tuple[Plant, mujoco.MjSpec]:
    """The plant (compiled) and the MjSpec it came from (bindings add their sensors to the
    MjSpec before ``compile_plant``)."""
    s = mujoco.MjSpec()
    s.compiler.degree = False
    s.option.timestep = scenario.timestep
    sub = control_dt / scenario.timestep
    if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
        raise _error(None, f"timestep {scenario.timestep} s does not divide the control period "
                     f"{control_dt} s")
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.visual.global_.offwidth = 640
    s.visual.global_.offheight = 480
    w = s.worldbody
    w.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4, 4, 0.1],
               rgba=[0.55, 0.55, 0.52, 1], contype=0, conaffinity=0, group=1)
    w.add_light(pos=[0, 0, 4], dir=[0, 0, -1], diffuse=[0.7, 0.7, 0.7])
    w.add_light(pos=[2, -2, 3], dir=[-0.5, 0.5, -1], diffuse=[0.4, 0.4, 0.4])
    s.visual.headlight.ambient = [0.35, 0.35, 0.35]
    for r in spec.robots:
        arm = mujoco.MjSpec.from_string(mujoco_urdf(r.urdf, spec.package_path))
        T = se3.pose_matrix(r.base.xyz, r.base.rpy)
        frame = w.add_frame(pos=T[:3, 3], quat=quat(T[:3, :3]))
        frame.attach_body(arm.worldbody.first_body(), f"{r.name}/", "")
    for b in s.bodies:
        if "/" in b.name:
            b.gravcomp = 1.0
    for g in s.geoms:  # the robots do not collide with each other or themselves
        if g.name == "" or "/" in g.name:
            g.contype = 0
            g.conaffinity = 0
    body_names = {b.name for b in s.bodies} | {WORLD}

    def body_of(anchor_body: str) -> mujoco.MjsBody:
        return w if anchor_body == WORLD else s.body(anchor_body)

    sites = {}
    for name in truth.anchor_names():
        if name == WORLD or "/" in name:
            continue
        a = truth.anchor(name, u_true)
        if a.body not in body_names:
            raise _error(None, f"frame {name}: MuJoCo's import of the URDF has no body "
                         f"{a.body}")
        sites[name] = _site_name(name)
        _add_triad(body_of(a.body), a.T, sites[name])
    welds: list[Weld] = []
    for ob in scenario.objects:
        names = truth.anchor_names()
        for key, target in (("at", ob.at), ("weld_to", ob.weld_to)):
            if target is not None and target not in names:
                raise _error(ob.node, f"object {ob.name}: {key}: no frame '{target}'",
                             value=target, choices=names)
        a = truth.anchor(ob.at, u_true)
        T = a.T @ se3.pose_matrix(ob.xyz, ob.rpy)
        size = list(ob.size) + [0.0] * (3 - len(ob.size))
        geom = dict(name=f"object:{ob.name}", type=GEOM_TYPES[ob.type], size=size,
                    rgba=list(ob.rgba), friction=[ob.friction, 0.005, 0.0001])
        if ob.weld_to is None:  # fixed to the body that carries its frame
            body = body_of(a.body).add_body(name=f"object:{ob.name}", pos=T[:3, 3],
                                            quat=quat(T[:3, :3]))
            body.add_geom(**geom)
            continue
        # a free body welded to the bodies of both frames: a closed chain through it (its
        # pose and the welds' relative poses are set at reset, from the initial q)
        body = w.add_body(name=f"object:{ob.name}")
        body.add_freejoint(name=f"object:{ob.name}")
        body.add_geom(mass=0.2, **geom)
        eqs = []
        for target in (ob.at, ob.weld_to):
            eq = s.add_equality(name=f"weld:{ob.name}:{target}", type=mujoco.mjtEq.mjEQ_WELD,
                                objtype=mujoco.mjtObj.mjOBJ_BODY, name1=f"object:{ob.name}",
                                name2=truth.anchor(target, u_true).body)
            eq.solref = [0.005, 1.0]
            eqs.append(eq.name)
        welds.append(Weld(ob.name, a.body, T, tuple(eqs)))
    # velocity servos on the task's joints; the robots' other joints held in place
    q_names = [(r.name, j) for r in spec.robots for j in r.joints or ()]
    task_joints = {f"{r}/{j}" for r, j in q_names}
    for rname, j in q_names:
        s.joint(f"{rname}/{j}").armature = ARMATURE
        add_velocity_servo(s, f"{rname}/{j}", SERVO_KP, SERVO_KV, 4 * np.pi)
    for jt in s.joints:
        if "/" in jt.name and jt.name not in task_joints and jt.type in (
                mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            lo, hi = (jt.range[0], jt.range[1]) if jt.range[1] > jt.range[0] else (0.0, 0.0)
            hold = float(np.clip(0.0, lo, hi))
            eq = s.add_equality(name=f"hold:{jt.name}", type=mujoco.mjtEq.mjEQ_JOINT,
                                objtype=mujoco.mjtObj.mjOBJ_JOINT, name1=jt.name)
            eq.data[:5] = [hold, 0, 0, 0, 0]
            jt.ref = 0.0
            jt.armature = ARMATURE
    plant = Plant(None, spec, scenario, np.zeros(0, int), np.zeros(0, int), np.zeros(0, int),
                  sites, welds)
    return plant, s


def add_velocity_servo(s: mujoco.MjSpec, joint: str, kp: float, kv: float,
                       reference_range: float) -> mujoco.MjsActuator:
    """An industrial velocity interface on a joint: MuJoCo's integrated-velocity actuator
    (act = q_ref, d/dt q_ref = ctrl; force = kp (q_ref - q) - kv qdot), its reference within
    +-reference_range."""
    act = s.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    act.gainprm[0] = kp
    act.biasprm[:3] = [0.0, -kp, -kv]
    act.actlimited = True
    act.actrange = [-reference_range, reference_range]
    return act


def compile_plant(plant: Plant, s: mujoco.MjSpec) -> Plant:
    m = s.compile()
    q_names = [f"{r.name}/{j}" for r in plant.spec.robots for j in r.joints or ()]
    plant.model = m
    plant.qpos_adr = np.array([m.joint(n).qposadr[0] for n in q_names])
    plant.qvel_adr = np.array([m.joint(n).dofadr[0] for n in q_names])
    plant.actuators = np.array([m.actuator(n).id for n in q_names])
    return plant


def _error(node, message: str, **kw):
    from itascc.errors import SpecError

    return node.error(message, **kw) if node is not None else SpecError(message, **kw)
