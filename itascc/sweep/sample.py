"""One sample of a sweep: the base scenario and the paper's cell with the sample's drawn plant
(``SceneConfig``), sensor noise (``SensorNoise``), persons and faults, run in closed loop;
its row of the results table. The same function runs on every engine, in a worker process
or a Ray task, and again alone for ``itascc simulate --sample DIR/ID``.

A sample's folder ``DIR/ID`` holds ``params.json`` (written before it runs: everything
needed to run it again, bit for bit) and, once finished, ``result.json`` (its row, and the
whole summary or the error's traceback).
"""

from __future__ import annotations

import json
import os
import signal
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from itascc.sweep.spec import METRICS, polygon_of

# test-only hooks (ids, comma-separated): the sample raises / its worker process dies
RAISE_ENV = "ITASCC_SWEEP_TEST_RAISE"
CRASH_ENV = "ITASCC_SWEEP_TEST_CRASH"
NOISE_FIELDS = ("force_N", "force_bias_N", "angle_rad", "angle_bias_rad", "laser_m",
                "laser_bias_m", "person_m", "scanner_m")


def sample_id(i: int) -> str:
    return f"{i:04d}"


def job_of(spec_path: Path, generated: Path, sweep: Any, i: int) -> dict[str, Any]:
    """Everything a sample needs, as plain data (``params.json``)."""
    drawn = sweep.draw(i)
    return {"id": sample_id(i), "index": i, "spec": str(Path(spec_path).resolve()),
            "generated": str(Path(generated).resolve()), "sweep": sweep.name,
            "sweep_file": str(Path(sweep.file).resolve()), "base": sweep.base,
            "duration": sweep.duration, **drawn}


def build(job: dict[str, Any]):
    """(Scenario, SceneConfig, SensorNoise) of a sample."""
    from itascc.sim.paper.faults import Fault
    from itascc.sim.paper.scenario import Person, load_scenario
    from itascc.sim.paper.scene import SceneConfig
    from itascc.sim.paper.sensors import SensorNoise

    p = job["params"]
    sc = load_scenario(Path(job["spec"]), job["base"])
    persons = []
    for person in sc.persons:
        key = f"persons.{person.name}."
        speed = float(p.get(key + "speed", 1.0))
        delay = float(p.get(key + "delay", 0.0))
        dx, dy = float(p.get(key + "dx", 0.0)), float(p.get(key + "dy", 0.0))
        path = person.path.copy()
        path[:, 0] = delay + path[:, 0] / speed
        path[:, 1] += dx
        path[:, 2] += dy
        persons.append(Person(person.name, path))
    faults = tuple(Fault(f["kind"], tuple(f["at"]), float(f["duration"]), {
        **_fault_defaults(f["kind"]), **f["params"]}) for f in job["faults"])
    sc = replace(sc, name=f"{job['sweep']}/{job['id']}", seed=int(p["seed"]),
                 persons=tuple(persons), faults=sc.faults + faults,
                 duration=float(job["duration"] or sc.duration))
    cfg: dict[str, Any] = {}
    if "contour.sides" in p:
        cfg["contour"] = polygon_of(p)
    if "friction" in p:
        cfg["friction"] = float(p["friction"])
    if "mount_stiffness" in p:
        cfg["mount_stiffness"] = float(p["mount_stiffness"])
    if any(k.startswith("front_plane.") for k in p):
        d0 = SceneConfig().front_plane_error
        cfg["front_plane_error"] = tuple(float(p.get(f"front_plane.{k}", d))
                                         for k, d in zip(("offset", "tilt_x", "tilt_y"), d0))
    noise = {k: float(p[f"noise.{k}"]) for k in NOISE_FIELDS if f"noise.{k}" in p}
    return sc, SceneConfig(**cfg), SensorNoise(**noise)


def _fault_defaults(kind: str) -> dict[str, Any]:
    from itascc.sim.paper.faults import _PARAMS

    return dict(_PARAMS.get(kind, {}))


def metrics_of(summary: dict[str, Any]) -> dict[str, Any]:
    """The table's figures of a run's summary (reproducible ones only)."""
    out: dict[str, Any] = {}
    for k in METRICS:
        if k == "faults_unrecovered":
            out[k] = sum(1 for f in summary.get("faults", []) if f.get("recovered_s") is None)
        else:
            v = summary.get(k)
            out[k] = int(v) if isinstance(v, bool) else v
    return out


def _hook(env: str, sid: str) -> bool:
    return sid in os.environ.get(env, "").split(",")


def simulate_job(job: dict[str, Any], out_dir: Path | None = None, frames: int = 0,
                 progress: bool = False) -> dict[str, Any]:
    """Run a sample; its summary (outputs written to ``out_dir`` if given)."""
    from itascc.sim.paper import Simulation, summarize, write_outputs

    sid = job["id"]
    if _hook(CRASH_ENV, sid):
        os.kill(os.getpid(), signal.SIGKILL)
    if _hook(RAISE_ENV, sid):
        raise RuntimeError(f"test hook {RAISE_ENV}: sample {sid} raises")
    scenario, config, noise = build(job)
    sim = Simulation(Path(job["spec"]), scenario, Path(job["generated"]), config=config,
                     noise=noise)
    out = sim.run(progress=progress, frames=frames)
    summary = summarize(sim, out)
    if out_dir is not None:
        summary["files"] = [str(f) for f in write_outputs(sim, out, summary, Path(out_dir))]
        (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """A sample's result, never an exception: {"id", "status": "ok" | "error", "error",
    "metrics", "summary", "traceback"}."""
    try:
        summary = simulate_job(job)
    except BaseException as e:  # noqa: BLE001 - a sample's failure is a row, not a lost sweep
        if isinstance(e, KeyboardInterrupt):
            raise
        msg = f"{type(e).__name__}: {e}".replace("\n", " ")
        return {"id": job["id"], "status": "error", "error": msg, "metrics": {},
                "summary": None, "traceback": traceback.format_exc()}
    return {"id": job["id"], "status": "ok", "error": "", "metrics": metrics_of(summary),
            "summary": _plain(summary), "traceback": ""}


def _plain(x: Any) -> Any:
    """JSON-safe (numpy scalars to Python's)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def replay(sample_dir: Path, spec_path: Path | None = None, out_dir: Path | None = None,
           frames: int = 120, progress: bool = False,
           generated: Path | None = None) -> tuple[dict[str, Any], list[str]]:
    """Run sample ``DIR/ID`` again from its ``params.json``, writing its outputs (log.csv,
    figures, summary.json) to ``out_dir`` (default ``DIR/ID/replay``); returns its summary
    and the metrics that differ from the sweep's row (none: bit for bit)."""
    from itascc.errors import SpecError

    sample_dir = Path(sample_dir)
    pfile = sample_dir / "params.json"
    if not pfile.exists():
        raise SpecError(f"{sample_dir} is not a sample of a sweep: no params.json",
                        value=str(sample_dir))
    job = json.loads(pfile.read_text())
    if spec_path is not None:  # the spec given (the sweep's folder may have moved)
        if Path(spec_path).name != Path(job["spec"]).name:
            raise SpecError(f"sample {sample_dir} is of {job['spec']}, not {spec_path}",
                            value=str(spec_path))
        job["spec"] = str(Path(spec_path).resolve())
    if generated is not None:
        job["generated"] = str(Path(generated).resolve())
    elif not (Path(job["generated"]) / "manifest.json").exists():
        job["generated"] = str((Path("generated") / Path(job["spec"]).stem).resolve())
    out_dir = Path(out_dir) if out_dir else sample_dir / "replay"
    summary = simulate_job(job, out_dir=out_dir, frames=frames, progress=progress)
    diffs = []
    rfile = sample_dir / "result.json"
    if rfile.exists():
        stored = json.loads(rfile.read_text())
        if stored["status"] != "ok":
            diffs.append(f"the sweep's run failed ({stored['error']}); this one did not")
        else:
            now = _plain(metrics_of(summary))
            diffs += [f"{k}: sweep {stored['metrics'].get(k)!r}, now {v!r}"
                      for k, v in now.items() if stored["metrics"].get(k) != v]
    return summary, diffs
