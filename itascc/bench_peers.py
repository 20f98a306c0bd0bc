"""The peers of `make bench`, run in their own venv and process (``.venv-bench``): placo (C++,
on an older Pinocchio) and mink (Python, MuJoCo kinematics, DAQP). Standalone: this file
imports neither itascc nor anything of the main venv.

    python itascc/bench_peers.py n_arm_<n>.json -n CYCLES

reads the N-arm cell that itascc.bench_tasks wrote (one URDF of all arms, every tool's target
pose, the posture, the velocity limits) and prints, as JSON, per peer the best mean time of a
closed-loop cycle (set q, kinematics, solve, integrate) and the largest tool position error
left at the end (that the peer solved the same task).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _best(fn, n: int, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def run_placo(job: dict, n: int) -> dict:
    import placo

    robot = placo.RobotWrapper(job["urdf"], placo.Flags.ignore_collisions)
    for a in job["arms"]:
        for j, v, vmax in zip(job["joints"], a["q_nominal"], job["velocity_limits"]):
            robot.set_joint(a["prefix"] + j, v)
            robot.set_velocity_limit(a["prefix"] + j, vmax)
    robot.update_kinematics()
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(True)
    solver.dt = job["dt"]
    solver.enable_velocity_limits(True)
    solver.enable_joint_limits(False)
    tasks = []
    for a in job["arms"]:
        t = solver.add_frame_task(a["prefix"] + "tool0", np.array(a["target"]))
        t.configure(a["prefix"] + "pose", "soft", 1.0, 1.0)
        tasks.append(t)
    posture = solver.add_joints_task()
    posture.set_joints({a["prefix"] + j: v for a in job["arms"]
                        for j, v in zip(job["joints"], a["q_nominal"])})
    posture.configure("posture", "soft", job["posture_weight"])

    def cycle() -> None:
        robot.update_kinematics()
        solver.solve(True)

    t = _best(cycle, n)
    robot.update_kinematics()
    err = max(float(np.linalg.norm(robot.get_T_world_frame(a["prefix"] + "tool0")[:3, 3]
                                   - np.array(a["target"])[:3, 3])) for a in job["arms"])
    return {"cycle_s": t, "final_position_error_m": err}


def run_mink(job: dict, n: int) -> dict:
    import mink
    import mujoco

    model = mujoco.MjModel.from_xml_path(job["urdf"])
    q0 = np.concatenate([a["q_nominal"] for a in job["arms"]])
    conf = mink.Configuration(model, q0.copy())
    tasks = []
    for a in job["arms"]:
        t = mink.FrameTask(a["prefix"] + "tool0", "body", position_cost=1.0,
                           orientation_cost=1.0, gain=1.0)
        t.set_target(mink.SE3.from_matrix(np.array(a["target"])))
        tasks.append(t)
    posture = mink.PostureTask(model, cost=job["posture_weight"])
    posture.set_target(q0)
    tasks.append(posture)
    vel = {a["prefix"] + j: vmax for a in job["arms"]
           for j, vmax in zip(job["joints"], job["velocity_limits"])}
    limits = [mink.VelocityLimit(model, vel)]
    dt = job["dt"]

    def cycle() -> None:
        v = mink.solve_ik(conf, tasks, dt, "daqp", damping=1e-6, limits=limits)
        conf.integrate_inplace(v, dt)

    t = _best(cycle, n)
    err = max(float(np.linalg.norm(conf.get_transform_frame_to_world(a["prefix"] + "tool0", "body")
                                   .translation() - np.array(a["target"])[:3, 3]))
              for a in job["arms"])
    return {"cycle_s": t, "final_position_error_m": err}


PEERS = (("placo", run_placo), ("mink", run_mink))


def main(argv: list[str] | None = None, peers=PEERS) -> int:
    """Run each (name, run(job, n)) of ``peers`` and print their results as JSON."""
    ap = argparse.ArgumentParser()
    ap.add_argument("job")
    ap.add_argument("-n", type=int, default=2000)
    args = ap.parse_args(argv)
    with open(args.job) as f:
        job = json.load(f)
    out = {}
    for name, run in peers:
        try:
            out[name] = run(job, args.n)
        except Exception as e:  # a peer that fails is reported, the other still measured
            out[name] = {"error": f"{type(e).__name__}: {e}"}
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
