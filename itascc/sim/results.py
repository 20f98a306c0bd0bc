"""The results of a generic run: ``summary.json`` (outputs, uncertainty, measurements,
commands), ``log.csv``, a plot of every output against its desired value, one of every
estimate against its truth with its 3-sigma band, and ``run.gif``.

Output errors are those of the true outputs (the spec's expressions on MuJoCo's kinematics
of the true world), not of the controller's estimates: an equality row's ``y_true - y_d``,
an inequality's distance outside its bounds, a rate row's ``ydot_true - ydot_d``. NEES is
the normalised estimation error squared, (estimate - true)^2 / sigma^2, averaged over the
run (1 for a consistent estimator); the joint one is over all coordinates (its mean is the
number of coordinates when consistent).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from itascc.sim.cell import DEFAULT_TOLERANCE


def _row_error(c: dict, y: np.ndarray, y_d: np.ndarray, ydot: np.ndarray,
               ydot_d: np.ndarray) -> np.ndarray:
    if c["kind"] == "inequality":
        lo = -np.inf if c["lower"] is None else c["lower"]
        hi = np.inf if c["upper"] is None else c["upper"]
        return np.maximum(lo - y, 0.0) + np.maximum(y - hi, 0.0)
    if c["kind"] == "rate":
        return ydot - ydot_d
    return y - y_d


def _settled_at(t: np.ndarray, ok: np.ndarray) -> float | None:
    """The first time after which the error stays within tolerance (None: it never does)."""
    if not len(ok) or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0]) if not len(bad) else float(t[min(bad[-1] + 1, len(t) - 1)])


def summarize(sim: Any, out: dict[str, Any]) -> dict[str, Any]:
    task, sc = sim.task, sim.scenario
    t = out["t"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    y_true = out["y_true"]
    ydot_true = np.gradient(y_true, t, axis=0) if len(t) > 2 else np.zeros_like(y_true)
    outputs = {}
    for c in task.manifest["constraints"]:
        i = c["row"]
        name = c["output"]
        e = _row_error(c, y_true[:, i], out["y_d"][:, i], ydot_true[:, i], out["ydot_d"][:, i])
        tol = sc.tolerance.get(name, DEFAULT_TOLERANCE)
        ok = np.abs(e) <= tol
        outputs[name] = {
            "kind": c["kind"], "level": c["level"], "tolerance": tol,
            "rms_error": float(np.sqrt(np.mean(e ** 2))) if len(e) else None,
            "final_error": float(e[-1]) if len(e) else None,
            "max_abs_error": float(np.max(np.abs(e))) if len(e) else None,
            "time_within_tolerance_s": float(np.sum(ok) * dt),
            "fraction_within_tolerance": float(np.mean(ok)) if len(ok) else None,
            "settled_at_s": _settled_at(t, ok),
            # the controller's own estimate of the output against the true one
            "model_rms_error": float(np.sqrt(np.mean((out["y"][:, i] - y_true[:, i]) ** 2))),
        }
    names_u = task.names["chi_u"]
    unc = {}
    nees_joint = None
    if len(names_u):
        err = out["chi_u"] - sim.u_true[None, :]
        var = np.maximum(out["P_diag"], 1e-300)
        for j, name in enumerate(names_u):
            nees = err[:, j] ** 2 / var[:, j]
            s = float(np.sqrt(var[-1, j]))
            unc[name] = {"true": float(sim.u_true[j]), "estimate": float(out["chi_u"][-1, j]),
                         "sigma": s, "error": float(err[-1, j]),
                         "within_3sigma": bool(abs(err[-1, j]) <= 3 * s),
                         "fraction_within_3sigma": float(np.mean(np.abs(err[:, j])
                                                                 <= 3 * np.sqrt(var[:, j]))),
                         "nees_mean": float(np.mean(nees))}
        nees_joint = {"mean": float(np.mean(np.sum(err ** 2 / var, axis=1))),
                      "dof": len(names_u), "note": "diagonal of P: a consistent estimator with "
                      "uncorrelated errors averages the number of coordinates"}
    meas = {}
    for j, name in enumerate(task.names["z"]):
        zc = out["z"][:, j]
        sig = sim.measurements.sigma[j]
        b = sim.measurements.by_name.get(name)
        meas[name] = {"source": sim.measurements.source[name],
                      "sigma": float(sig if b is None or b.sigma is None else b.sigma),
                      "readings_fraction": float(np.mean(np.isfinite(zc))) if len(zc) else 0.0}
    qd = out["qdot"]
    summary = {
        "task": task.name, "scenario": sc.name, "cell": "generic", "solver": sc.solver,
        "seed": sc.seed, "duration_s": float(sc.duration),
        "outputs": outputs,
        "uncertainty": unc,
        "nees": nees_joint,
        "measurements": meas,
        "all_commands_finite": bool(np.all(np.isfinite(qd))),
        "max_qdot_over_limit": float(np.max(np.abs(qd) / sim.ctrl.v_max)) if len(qd) else 0.0,
        "max_truth_closure_residual": float(np.max(out["closure"])) if len(t) else 0.0,
        "realtime_factor": float(sc.duration / out["wall_s"]) if out["wall_s"] > 0 else None,
    }
    if sim.plant.welds:
        w = out["weld_N"]
        summary["welds"] = {wd.name: {"max_internal_force_N": float(np.max(w[:, k])),
                                      "rms_internal_force_N": float(np.sqrt(np.mean(w[:, k] ** 2)))}
                            for k, wd in enumerate(sim.plant.welds)}
    return summary


def write_outputs(sim: Any, out: dict[str, Any], summary: dict[str, Any],
                  out_dir: Path) -> list[Path]:
    """The run's files, summary.json last (summary's "files" set to them)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    task = sim.task
    cols, blocks = ["t"], [out["t"][:, None]]
    for key, prefix, names in (("q", "", task.names["q"]),
                               ("qdot", "qdot.", task.names["q"]),
                               ("y", "y_hat.", task.names["y"]),
                               ("y_d", "y_d.", task.names["y"]),
                               ("y_true", "true.y.", task.names["y"]),
                               ("z", "z.", task.names["z"]),
                               ("z_true", "true.z.", task.names["z"]),
                               ("chi_u", "chi_u.", task.names["chi_u"]),
                               ("P_diag", "P.", task.names["chi_u"])):
        cols += [prefix + n for n in names]
        blocks.append(np.asarray(out[key], float).reshape(len(out["t"]), -1))
    cols += [f"true.chi_u.{n}" for n in task.names["chi_u"]]
    blocks.append(np.tile(sim.u_true, (len(out["t"]), 1)))
    files = [out_dir / "log.csv", out_dir / "summary.json"]
    np.savetxt(files[0], np.hstack(blocks), delimiter=",", header=",".join(cols), comments="",
               fmt="%.9g")
    files += _plots(sim, out, out_dir)
    if out["images"]:
        from PIL import Image

        imgs = [Image.fromarray(a) for a in out["images"]]
        gif = out_dir / "run.gif"
        imgs[0].save(gif, save_all=True, append_images=imgs[1:], duration=100, loop=0)
        files.append(gif)
    summary["files"] = [str(f) for f in files]
    files[1].write_text(json.dumps(summary, indent=2) + "\n")
    return files


def _grid(n: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(3, max(n, 1))
    rows = (max(n, 1) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return plt, fig, axes.ravel()


def _plots(sim: Any, out: dict[str, Any], out_dir: Path) -> list[Path]:
    task = sim.task
    t = out["t"]
    files = []
    cons = task.manifest["constraints"]
    plt, fig, axes = _grid(len(cons))
    for ax, c in zip(axes, cons):
        i = c["row"]
        ax.plot(t, out["y_true"][:, i], label="true (plant)")
        ax.plot(t, out["y"][:, i], "--", lw=0.8, label="controller's estimate")
        if c["kind"] == "inequality":
            for b in (c["lower"], c["upper"]):
                if b is not None:
                    ax.axhline(b, color="k", lw=0.8, ls=":")
        elif c["kind"] != "rate":
            ax.plot(t, out["y_d"][:, i], "k:", lw=1.0, label="desired")
        ax.set_title(f"{c['output']} ({c['kind']}, level {c['level']})", fontsize=9)
        ax.set_xlabel("t (s)", fontsize=8)
    files.append(_save(plt, fig, axes, out_dir / "outputs.png"))
    names = task.names["chi_u"]
    if names:
        plt, fig, axes = _grid(len(names))
        for j, (ax, name) in enumerate(zip(axes, names)):
            est, s = out["chi_u"][:, j], np.sqrt(np.maximum(out["P_diag"][:, j], 0.0))
            ax.fill_between(t, est - 3 * s, est + 3 * s, alpha=0.25, label="3 sigma")
            ax.plot(t, est, label="estimate")
            ax.axhline(sim.u_true[j], color="k", ls=":", label="true")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("t (s)", fontsize=8)
        files.append(_save(plt, fig, axes, out_dir / "uncertainty.png"))
    return files


def _save(plt, fig, axes, path: Path) -> Path:
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
