"""PNG plots mirroring the paper's figures: the contour and its curvature (Fig. 6), the persons
(Fig. 7), the outputs y3 to y10 with their desired values (Fig. 8)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def plot_all(sim, out: dict[str, Any], out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task, src = sim.task, sim.scenario.person_source
    files = []
    # Fig. 6: estimated vs true contour, curvature
    tr = out["trail"]
    pts, _, kap = sim.scene.config.contour.sample(0.001)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(pts[:, 0], pts[:, 1], "k-", lw=1, label="true contour")
    ax[0].plot(tr["x"], tr["y"], "r-", lw=1.5, label="estimated (trail of f1)")
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x in o1 (m)")
    ax[0].set_ylabel("y in o1 (m)")
    ax[0].legend(loc="best", fontsize=8)
    ax[0].set_title("Fig. 6a: contour")
    s_true = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    ax[1].plot(s_true, kap, "k-", lw=1, label="true")
    ax[1].plot(tr["s"], tr["curvature"], "r.", ms=2, label="estimated")
    ax[1].set_xlabel("arc length s (m)")
    ax[1].set_ylabel("curvature (1/m)")
    ax[1].legend(fontsize=8)
    ax[1].set_title("Fig. 6b: curvature")
    fig.tight_layout()
    files.append(out_dir / "fig6_contour.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    # Fig. 7: persons
    t = out["t"]
    P = out["persons"].reshape(len(t), -1, 2)
    ix = task.index("chi_u", "x_p")
    fig, ax = plt.subplots(figsize=(6, 5))
    for j, p in enumerate(sim.scenario.persons):
        ax.plot(P[:, j, 0], P[:, j, 1], "-", lw=1, label=f"{p.name} (true)")
    tr = out.get("tracker")
    if tr is not None and len(tr["tracks"]):
        ids = tr["tracks"][:, 1].astype(int)
        for n_id, i in enumerate(np.unique(ids)):
            sel = ids == i
            ax.plot(tr["tracks"][sel, 2], tr["tracks"][sel, 3], ".", ms=1.2, alpha=0.6,
                    label="tracks (tracker)" if n_id == 0 else None)
    ax.plot(out["chi_u"][:, ix], out["chi_u"][:, ix + 1], "k.", ms=1.5,
            label=f"closest person, estimated ({src})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 7: persons")
    fig.tight_layout()
    files.append(out_dir / "fig7_persons.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    # Fig. 8: outputs y3 .. y10
    names = [n for n in ("y3", "y4", "y5", "y6", "y7", "y8", "y9", "y10") if n in task.names["y"]]
    fig, axs = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    s_axis = out["arc"]
    for a, n in zip(axs.ravel(), names):
        i = task.index("y", n)
        a.plot(s_axis, out["y"][:, i], "b-", lw=1, label=f"{n} estimated")
        a.plot(s_axis, out["y_d"][:, i], "k--", lw=1, label="desired")
        if n == "y4":
            a.plot(s_axis, out["y4_true"], "g-", lw=0.8, label="true")
        if n == "y7":
            a.plot(s_axis, out["dist_true"], "g-", lw=0.8, label="true")
            lower = next(c["lower"] for c in task.manifest["constraints"] if c["output"] == n)
            a.axhline(lower, color="r", lw=0.8, label="bound")
        a.set_ylabel(n)
        a.legend(fontsize=6, loc="best")
    for a in axs[-1]:
        a.set_xlabel("arc length s (m)")
    fig.suptitle(f"Fig. 8: outputs ({sim.scenario.name}, persons: {src})")
    fig.tight_layout()
    files.append(out_dir / "fig8_outputs.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files
