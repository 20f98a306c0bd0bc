"""The benchmark's scaling task: N UR5 arms, each with a 6-D pose loop and a posture level.

``write_n_arm(n, folder)`` writes ``n_arm_<n>.yaml`` (an ordinary itascc spec, beside a copy of
the UR5 URDF) and ``n_arm_<n>.json``: the same cell for the peer libraries (bench_peers.py),
with every arm's base, nominal joints, joint-velocity limits and tool target as numbers, and
``n_arm_<n>.urdf``: all arms in one URDF (the peers take one robot).

The task, per arm i: a target frame ``goal_i`` at the arm's nominal tool pose; loop ``pose_i``
from ``goal_i`` to ``tool_i`` (on ``arm_i/tool0``) through (x, y, z, ZXY angles); at level 1
the tool goes to (OFFSET) in its goal frame, at level 2 every joint to its nominal value
(weight 0.01). The joints' velocity limits are the URDF's.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
UR5 = ROOT / "task_specs" / "robots" / "ur5.urdf"
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
Q_NOMINAL = (0.3, -1.6, 1.7, -1.7, -1.57, 0.2)
OFFSET = (0.05, -0.03, 0.04, 0.1, -0.05, 0.08)  # x y z (m), then ZXY angles (rad)
POSE_GAIN, POSTURE_GAIN, POSTURE_WEIGHT = 2.0, 1.0, 0.01
SPACING = 1.2  # m between bases, on a grid


def bases(n: int) -> list[tuple[float, float]]:
    cols = int(np.ceil(np.sqrt(n)))
    return [(SPACING * (i % cols), SPACING * (i // cols)) for i in range(n)]


def _ur5_tool_and_limits(q: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """The UR5's tool pose at q and its joints' velocity limits (one parse of the URDF)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(UR5))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    limits = [float(model.velocityLimit[model.joints[model.getJointId(j)].idx_v])
              for j in JOINTS]
    return data.oMf[model.getFrameId("tool0")].homogeneous.copy(), limits


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Fixed-axis roll, pitch, yaw with R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF's)."""
    pitch = float(np.arcsin(-np.clip(R[2, 0], -1.0, 1.0)))
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def goal_of_target(T_goal: np.ndarray) -> np.ndarray:
    """The tool pose that the level-1 rows ask for: goal * T(x, y, z) * Rz Rx Ry."""
    T = np.eye(4)
    T[:3, 3] = OFFSET[:3]
    T[:3, :3] = _rot(2, OFFSET[3]) @ _rot(0, OFFSET[4]) @ _rot(1, OFFSET[5])
    return T_goal @ T


def _num(x: float) -> str:
    return f"{x:.12g}"


def write_n_arm(n: int, folder: Path) -> Path:
    """Write the N-arm task's spec, peer description and combined URDF; return the spec."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "robots").mkdir(exist_ok=True)
    shutil.copyfile(UR5, folder / "robots" / "ur5.urdf")
    q0 = np.array(Q_NOMINAL)
    T_tool, v_limits = _ur5_tool_and_limits(q0)
    lines = [f"# {n} UR5 arms, a 6-D pose loop each and a posture level (itascc.bench_tasks)",
             f"task: n_arm_{n}", f"description: {n} UR5 arms, 6-D pose each, posture level.",
             "", "robots:"]
    frames, loops, outputs, cons = ["frames:"], ["loops:"], ["outputs:"], ["constraints:"]
    peers = {"dof": 6 * n, "arms": [], "joints": list(JOINTS), "dt": 0.002,
             "pose_gain": POSE_GAIN, "posture_gain": POSTURE_GAIN,
             "posture_weight": POSTURE_WEIGHT}
    names = "x y z a b c".split()
    for i, (bx, by) in enumerate(bases(n)):
        T_base = np.eye(4)
        T_base[:2, 3] = bx, by
        T_goal = T_base @ T_tool
        lines += [f"  arm{i}:", "    urdf: robots/ur5.urdf", f"    base: {{xyz: [{bx}, {by}, 0]}}",
                  f"    joints: [{', '.join(JOINTS)}]",
                  f"    q_nominal: [{', '.join(map(_num, q0))}]"]
        xyz = ", ".join(map(_num, T_goal[:3, 3]))
        rpy = ", ".join(map(_num, _rpy(T_goal[:3, :3])))
        frames.append(f"  goal{i}: {{on: world, xyz: [{xyz}], rpy: [{rpy}]}}")
        frames.append(f"  tool{i}: {{on: arm{i}/tool0}}")
        f = [f"{c}{i}" for c in names]
        loops += [f"  pose{i}:", f"    o1: goal{i}", f"    o2: tool{i}",
                  "    features: {" + ", ".join(f"{v}: 0.0" for v in f) + "}",
                  f"    o1_to_f1: [{{tx: {f[0]}}}, {{ty: {f[1]}}}, {{tz: {f[2]}}}]",
                  f"    f1_to_f2: [{{euler_zxy: [{f[3]}, {f[4]}, {f[5]}]}}]",
                  "    f2_to_o2: []"]
        for v, off in zip(f, OFFSET):
            outputs.append(f"  y_{v}: {v}")
            cons.append(f"  - {{output: y_{v}, equal: {off}, gain: {POSE_GAIN}}}")
        peers["arms"].append({"prefix": f"arm{i}_", "base": T_base.tolist(),
                              "q_nominal": q0.tolist(),
                              "target": goal_of_target(T_goal).tolist()})
    cons.append(f"  - {{output: q, equal: nominal, gain: {POSTURE_GAIN}, "
                f"weight: {POSTURE_WEIGHT}, level: 2}}")
    text = "\n".join(lines + [""] + frames + [""] + loops + [""] + outputs + [""] + cons
                     + ["", "measurements: {}", ""])
    spec = folder / f"n_arm_{n}.yaml"
    spec.write_text(text)
    peers["urdf"] = str(write_combined_urdf(n, folder))
    peers["velocity_limits"] = v_limits
    (folder / f"n_arm_{n}.json").write_text(json.dumps(peers, indent=1))
    return spec


def write_combined_urdf(n: int, folder: Path) -> Path:
    """All N arms in one URDF (names prefixed arm<i>_), each base fixed to a world link."""
    body = UR5.read_text()
    inner = body[body.index(">", body.index("<robot")) + 1:body.rindex("</robot>")]
    inner = re.sub(r"<mujoco>.*?</mujoco>", "", inner, flags=re.S)
    inner = re.sub(r"<!--.*?-->", "", inner, flags=re.S)
    parts = ['<?xml version="1.0"?>', f'<robot name="n_arm_{n}">',
             '  <mujoco><compiler angle="radian" fusestatic="false" discardvisual="true"/>'
             '</mujoco>',
             '  <link name="world"/>']
    for i, (bx, by) in enumerate(bases(n)):
        pre = f"arm{i}_"
        arm = re.sub(r'(<link name=|<joint name=|<parent link=|<child link=)"([^"]+)"',
                     lambda m, pre=pre: f'{m.group(1)}"{pre}{m.group(2)}"', inner)
        parts.append(f'  <joint name="{pre}mount" type="fixed"><parent link="world"/>'
                     f'<child link="{pre}base_link"/><origin xyz="{bx} {by} 0"/></joint>')
        parts.append(arm)
    parts.append("</robot>")
    path = folder / f"n_arm_{n}.urdf"
    path.write_text("\n".join(parts) + "\n")
    return path
