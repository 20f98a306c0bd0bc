"""The acceleration-level peer of `make bench`: TSID (task-space inverse dynamics on
Pinocchio), run in a venv and process of its own (``.venv-tsid``: the tsid wheel that installs
here links Pinocchio 3.4, neither itascc's 4.1 nor placo's 3.8). Standalone: this file imports
neither itascc nor anything of the main venv, only bench_peers.py beside it (its main).

    python itascc/bench_tsid.py n_arm_<n>.json -n CYCLES

reads the N-arm cell that itascc.bench_tasks wrote (one URDF of all arms, every tool's target
pose, the posture, the velocity limits) and prints, as JSON, ``{"tsid": {...}}``: the best
mean time (of 5 runs of CYCLES cycles from the nominal posture) of TSID's per-cycle work
from Python (computeProblemData + HQP solve + getAccelerations; the integration at 500 Hz
runs in the loop but outside the timing), and the tool error left at the end. Per arm, a 6-D
pose task (TaskSE3Equality on tool0, kp 100, kd 2 sqrt(kp), weight 1) and for all joints a
posture task (TaskJointPosture, same gains, weight 1e-2), both at priority 1; the joints'
velocity bounds (TaskJointBounds, the URDF's limits) at priority 0; solver eiquadprog
(SolverHQuadProgFast).
"""

from __future__ import annotations

import time

import numpy as np

KP = 100.0
KD = 2.0 * np.sqrt(KP)


def _tsid():
    import pinocchio  # noqa: F401  (loads the libraries that tsid links against)

    # the 1.7.1 wheel puts the package's __init__ one folder too deep; the binding is the same
    from tsid import tsid_pywrap

    return tsid_pywrap


def run_tsid(job: dict, n: int, repeats: int = 5) -> dict:
    import pinocchio as pin

    tsid = _tsid()
    robot = tsid.RobotWrapper(job["urdf"], [], False)
    model = robot.model()
    form = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
    q0 = np.zeros(model.nq)
    vmax = np.zeros(model.nv)
    for a in job["arms"]:
        for j, v, vm in zip(job["joints"], a["q_nominal"], job["velocity_limits"]):
            jm = model.joints[model.getJointId(a["prefix"] + j)]
            q0[jm.idx_q], vmax[jm.idx_v] = v, vm
    ees = []
    for a in job["arms"]:
        frame = a["prefix"] + "tool0"
        task = tsid.TaskSE3Equality(f"{a['prefix']}pose", robot, frame)
        task.setKp(KP * np.ones(6))
        task.setKd(KD * np.ones(6))
        target = pin.SE3(np.array(a["target"]))
        task.setReference(tsid.TrajectorySE3Constant(f"{a['prefix']}target", target)
                          .computeNext())
        form.addMotionTask(task, 1.0, 1, 0.0)
        ees.append((model.getFrameId(frame), target))
    posture = tsid.TaskJointPosture("posture", robot)
    posture.setKp(KP * np.ones(model.nv))
    posture.setKd(KD * np.ones(model.nv))
    posture.setReference(tsid.TrajectoryEuclidianConstant("posture", q0).computeNext())
    form.addMotionTask(posture, job["posture_weight"], 1, 0.0)
    dt = job["dt"]
    bounds = tsid.TaskJointBounds("joint_bounds", robot, dt)
    bounds.setVelocityBounds(-vmax, vmax)
    form.addMotionTask(bounds, 1.0, 0, 0.0)
    solver = tsid.SolverHQuadProgFast("eiquadprog")
    solver.resize(form.nVar, form.nEq, form.nIn)

    best, q = np.inf, q0
    for _ in range(repeats):
        q, v = q0.copy(), np.zeros(model.nv)
        spent = 0.0
        for k in range(n):
            t0 = time.perf_counter()
            data = form.computeProblemData(k * dt, q, v)
            sol = solver.solve(data)
            dv = form.getAccelerations(sol)
            spent += time.perf_counter() - t0
            if sol.status != 0:
                raise RuntimeError(f"TSID's QP failed at cycle {k} (status {sol.status})")
            v = v + dt * dv
            q = pin.integrate(model, q, dt * v)
        best = min(best, spent / n)
    pdata = model.createData()
    pin.framesForwardKinematics(model, pdata, q)
    pos = max(float(np.linalg.norm(pdata.oMf[f].translation - T.translation)) for f, T in ees)
    rot = max(float(np.linalg.norm(pin.log3(T.rotation.T @ pdata.oMf[f].rotation)))
              for f, T in ees)
    return {"cycle_s": best, "final_position_error_m": pos, "final_rotation_error_rad": rot,
            "dof": int(model.nv), "cycles": n, "tsid": tsid.__name__}


def main(argv: list[str] | None = None) -> int:
    from bench_peers import main as run_peers  # this script's folder is first on sys.path

    return run_peers(argv, (("tsid", run_tsid),))


if __name__ == "__main__":
    raise SystemExit(main())
