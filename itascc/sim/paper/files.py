"""The files of a run of the paper's cell: ``log.csv``, the figures, the scans, the tracks,
the cameras' images and the overview animation."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from itascc.sim.paper.scene import scan_angles

if TYPE_CHECKING:
    from itascc.sim.paper.loop import Simulation


def write_outputs(sim: Simulation, out: dict[str, Any], summary: dict[str, Any],
                  out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = sim.task
    cols, blocks = ["t"], [out["t"][:, None]]
    for key, names in (("q", task.names["q"]), ("qdot", [f"qdot.{n}" for n in task.names["q"]]),
                       ("y", [f"y_hat.{n}" for n in task.names["y"]]),
                       ("y_d", [f"y_d.{n}" for n in task.names["y"]]),
                       ("z", [f"z.{n}" for n in task.names["z"]]),
                       ("chi_u", [f"chi_u.{n}" for n in task.names["chi_u"]]),
                       ("P_diag", [f"P.{i}" for i in range(out["P_diag"].shape[1])])):
        cols += names
        blocks.append(out[key])
    cols += ["true.force_N", "true.contact_x", "true.contact_y", "true.contact_s", "true.y4"]
    blocks += [out["force_true"][:, None], out["contact_xy"], out["contact_s"][:, None],
               out["y4_true"][:, None]]
    for name in [p.name for p in sim.scenario.persons] + [
            f"fault_person{i}" for i in range(sim.faults.n_persons())]:
        cols += [f"true.{name}.x", f"true.{name}.y"]
    blocks.append(out["persons"])
    cols += ["true.closest_person", "true.closest_distance_m"]
    blocks += [out["closest"][:, None], out["dist_true"][:, None]]
    table = np.hstack([np.asarray(b, float).reshape(len(out["t"]), -1) for b in blocks])
    files = [out_dir / "log.csv", out_dir / "summary.json"]
    header = ",".join(cols) + f"\n# person_source: {sim.scenario.person_source}"
    np.savetxt(files[0], table, delimiter=",", header=header, comments="", fmt="%.9g")
    from itascc.sim.paper.plots import plot_all

    files += plot_all(sim, out, out_dir)
    sc = out["scans"]
    cfg = sim.scene.config
    np.savez_compressed(out_dir / "scans.npz", t=sc["t"], ranges=sc["ranges"],
                        persons_true=sc["persons_true"], angles=scan_angles(cfg),
                        scanner_pos=np.array(cfg.scanner_pos), range_max=cfg.scanner_range)
    files.append(out_dir / "scans.npz")
    tr = out.get("tracker")
    if tr is not None:  # the people tracker's confirmed tracks, a row a track and sweep
        files.append(out_dir / "tracks.csv")
        np.savetxt(files[-1], tr["tracks"], delimiter=",", header="t,track,x,y", comments="",
                   fmt=["%.3f", "%d", "%.4f", "%.4f"])
    v = out.get("vision")
    if v is not None:  # camera 2's estimate, a row a frame
        files.append(out_dir / "vision.csv")
        np.savetxt(files[-1], v, delimiter=",", header="t,ok,theta,var,curvature,true_theta,"
                   "true_curvature,ms", comments="", fmt="%.9g")
    from PIL import Image

    for cam, img in out["cameras"].items():
        files.append(out_dir / f"{cam}.png")
        Image.fromarray(img).save(files[-1])
    if out["images"]:
        imgs = [Image.fromarray(a) for a in out["images"]]
        gif = out_dir / "run.gif"
        imgs[0].save(gif, save_all=True, append_images=imgs[1:], duration=100, loop=0)
        files.append(gif)
    return files
