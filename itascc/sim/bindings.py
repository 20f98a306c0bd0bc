"""The measurements of a task on the plant.

A bound measurement is read from a MuJoCo sensor that the binding adds at a frame of the task
(its true pose): a rangefinder along one of the frame's axes (NaN when the beam hits
nothing), the force or torque through the frame's body (MuJoCo's force/torque sensor: what
the body's subtree exerts on its parent, in the frame), a frame's position or orientation
against another frame, a joint's position, a camera at the frame (its z the optical axis, x
right, y down in the image) whose image a user function turns into the value, or any user
function of the plant's state. A measurement left unbound is computed from MuJoCo's
kinematics of the true world through the spec's own expression (``TruthModel``), labelled
``model_on_truth``. Either way the value gets the binding's bias and Gaussian noise of its
sigma (the spec's sigma unless the binding gives one).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from itascc.errors import SpecError
from itascc.sim.cell import Binding, GenericScenario
from itascc.sim.plant import Plant, quat
from itascc.sim.truth import WORLD, TruthModel
from itascc.spec.schema import TaskSpec

AXIS_ROT = {  # a rotation taking +z onto the axis
    "+z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0]),
    "+x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
    "-x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),
    "+y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "-y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
}
KIND = {"rangefinder": mujoco.mjtSensor.mjSENS_RANGEFINDER,
        "force": mujoco.mjtSensor.mjSENS_FORCE, "torque": mujoco.mjtSensor.mjSENS_TORQUE,
        "frame_position": mujoco.mjtSensor.mjSENS_FRAMEPOS,
        "frame_orientation": mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        "joint_position": mujoco.mjtSensor.mjSENS_JOINTPOS}


def _user_function(b: Binding) -> Callable[..., Any]:
    mod, _, attr = (b.function or "").partition(":")
    where = b.node.as_map().req("function") if b.node is not None else None
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError, ValueError) as e:
        msg = f"measurements.{b.measurement}: function '{b.function}' not found " \
              f"(module:callable): {e}"
        raise (where.error(msg, value=b.function) if where else SpecError(msg)) from None
    if not callable(fn):
        raise SpecError(f"measurements.{b.measurement}: {b.function} is not callable")
    return fn


def _located(b: Binding, key: str, message: str, value: object, choices: list[str]):
    node = b.node.as_map().req(key) if b.node is not None and key in b.node.as_map() else None
    if node is not None:
        return node.error(message, value=value, choices=choices)
    return SpecError(message, value=value, choices=choices)


@dataclass
class _Bound:
    binding: Binding
    index: int  # in z
    sigma: float
    sensor: str | None = None  # MuJoCo sensor name
    fn: Callable[..., Any] | None = None
    renderer: Any = None
    camera: str | None = None


class Measurements:
    """Adds the bound sensors to the plant's MjSpec (``attach``), then reads z each cycle."""

    def __init__(self, spec: TaskSpec, scenario: GenericScenario, truth: TruthModel,
                 u_true: np.ndarray, rng: np.random.Generator) -> None:
        self.spec, self.truth, self.u_true, self.rng = spec, truth, u_true, rng
        self.names = [m.name for m in spec.measurements]
        self.sigma = np.array([m.sigma for m in spec.measurements], dtype=float)
        self.by_name = {b.measurement: b for b in scenario.bindings}
        self.bound: list[_Bound] = []
        self.source = {n: ("sensor:" + self.by_name[n].sensor if n in self.by_name
                           else "model_on_truth") for n in self.names}

    def attach(self, s: mujoco.MjSpec, plant: Plant) -> None:
        bodies = {b.name for b in s.bodies if "/" in b.name}
        frames = list(dict.fromkeys(self.truth.anchor_names() + sorted(bodies)))
        joints = [j.name for j in s.joints if "/" in j.name]
        for i, name in enumerate(self.names):
            b = self.by_name.get(name)
            if b is None:
                continue
            sig = self.sigma[i] if b.sigma is None else b.sigma
            bd = _Bound(b, i, float(sig))
            for key in ("frame", "relative_to"):
                v = getattr(b, key)
                if key == "relative_to" and v == WORLD:
                    continue
                if v is not None and v not in frames:
                    raise _located(b, key, f"measurements.{name}: no frame '{v}' in the task "
                                   "or the plant", v, frames)
            if b.sensor == "joint_position":
                jn = (b.joint or "").replace(".", "/", 1)
                if jn not in joints:
                    raise _located(b, "joint", f"measurements.{name}: no joint '{b.joint}'",
                                   b.joint, [j.replace("/", ".", 1) for j in joints])
                bd.sensor = f"z:{name}"
                s.add_sensor(name=bd.sensor, type=KIND[b.sensor], objname=jn,
                             objtype=mujoco.mjtObj.mjOBJ_JOINT)
            elif b.sensor in KIND:
                a = self.truth.anchor(b.frame, self.u_true) if "/" not in b.frame or \
                    b.frame in self.truth.anchor_names() else None
                body, T = (a.body, a.T) if a is not None else (b.frame, np.eye(4))
                R = T[:3, :3] @ (AXIS_ROT[b.axis] if b.sensor == "rangefinder" else np.eye(3))
                site = f"z:{name}"
                parent = s.worldbody if body == WORLD else s.body(body)
                parent.add_site(name=site, pos=T[:3, 3], quat=quat(R), size=[0.004, 0, 0],
                                rgba=[1, 0.2, 0.2, 0.6])
                bd.sensor = site
                kw: dict[str, Any] = {}
                if b.sensor in ("frame_position", "frame_orientation") and b.relative_to != WORLD:
                    ra = self.truth.anchor(b.relative_to, self.u_true) \
                        if b.relative_to in self.truth.anchor_names() else None
                    rbody, rT = (ra.body, ra.T) if ra else (b.relative_to, np.eye(4))
                    ref = f"zref:{name}"
                    (s.worldbody if rbody == WORLD else s.body(rbody)).add_site(
                        name=ref, pos=rT[:3, 3], quat=quat(rT[:3, :3]))
                    kw = {"reftype": mujoco.mjtObj.mjOBJ_SITE, "refname": ref}
                sen = s.add_sensor(name=site, type=KIND[b.sensor], objname=site,
                                   objtype=mujoco.mjtObj.mjOBJ_SITE, **kw)
                if b.sensor == "rangefinder":
                    sen.intprm[0] = 1  # data: the distance
                if b.sensor in ("force", "torque") and body == WORLD:
                    raise _located(b, "frame", f"measurements.{name}: a {b.sensor} sensor "
                                   "needs a frame on a moving body, not the world", b.frame,
                                   [f for f in frames if f != WORLD])
            elif b.sensor == "camera":
                a = self.truth.anchor(b.frame, self.u_true)
                R = a.T[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo's: -z along the ray
                bd.camera = f"z:{name}"
                (s.worldbody if a.body == WORLD else s.body(a.body)).add_camera(
                    name=bd.camera, pos=a.T[:3, 3], quat=quat(R), fovy=b.camera[2])
                bd.fn = _user_function(b)
            else:
                bd.fn = _user_function(b)
            self.bound.append(bd)
        w = max((bd.binding.camera[0] for bd in self.bound if bd.camera), default=0)
        h = max((bd.binding.camera[1] for bd in self.bound if bd.camera), default=0)
        s.visual.global_.offwidth = max(s.visual.global_.offwidth, w)
        s.visual.global_.offheight = max(s.visual.global_.offheight, h)

    def start(self, plant: Plant) -> None:
        for bd in self.bound:
            if bd.camera:
                w, h, _ = bd.binding.camera
                bd.renderer = mujoco.Renderer(plant.model, h, w)

    def close(self) -> None:
        for bd in self.bound:
            if bd.renderer is not None:
                bd.renderer.close()
                bd.renderer = None

    def read(self, k: int, t: float, plant: Plant, data: mujoco.MjData,
             z_truth: np.ndarray) -> np.ndarray:
        """This cycle's z: the bound sensors (NaN between the readings of a slower one and
        where a sensor sees nothing), model_on_truth for the rest, with noise and bias."""
        z = np.asarray(z_truth, float) + self.sigma * self.rng.standard_normal(len(self.names))
        for bd in self.bound:
            b = bd.binding
            noise = bd.sigma * self.rng.standard_normal()
            if k % b.every:
                z[bd.index] = np.nan
                continue
            v = self._value(bd, t, plant, data)
            z[bd.index] = np.nan if v is None or not np.isfinite(v) else v + b.bias + noise
        return z

    def _value(self, bd: _Bound, t: float, plant: Plant, data: mujoco.MjData) -> float | None:
        b, m = bd.binding, plant.model
        if bd.sensor is not None:
            sid = m.sensor(bd.sensor).id
            adr, dim = m.sensor_adr[sid], m.sensor_dim[sid]
            v = data.sensordata[adr:adr + dim]
            if b.sensor == "rangefinder":
                return None if v[0] < 0 else float(v[0])
            if b.sensor == "joint_position":
                return float(v[0])
            if b.sensor == "frame_orientation":
                R = np.zeros(9)
                mujoco.mju_quat2Mat(R, v)
                R = R.reshape(3, 3)
                if b.component == "angle":
                    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
                rpy = (np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-np.clip(R[2, 0], -1, 1)),
                       np.arctan2(R[1, 0], R[0, 0]))
                return float(rpy[("roll", "pitch", "yaw").index(b.component)])
            return float(v["xyz".index(b.component)])
        if bd.camera is not None:
            r = bd.renderer
            r.update_scene(data, camera=bd.camera)
            rgb = r.render().copy()
            r.enable_depth_rendering()
            r.update_scene(data, camera=bd.camera)
            depth = r.render().copy()
            r.disable_depth_rendering()
            w, h, fovy = b.camera
            f = 0.5 * h / np.tan(np.radians(fovy) / 2)
            cid = m.camera(bd.camera).id
            T = np.eye(4)
            T[:3, :3] = data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
            T[:3, 3] = data.cam_xpos[cid]
            info = {"t": t, "K": np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]]),
                    "T_world_camera": T, "measurement": b.measurement}
            return bd.fn(rgb, depth, info)
        return bd.fn({"t": t, "model": m, "data": data, "plant": plant,
                      "measurement": b.measurement})
