"""Running a sweep: the samples not yet finished in ``DIR`` are sent to an engine, and each
result, as it comes back, is written to ``DIR/ID/result.json`` and the table
``DIR/results.csv`` (one row per sample, in id order) is rewritten from them. A rerun skips the
samples whose ``result.json`` exists (``retry_failed``: except the failed ones).

Engines:
- ``local``: a pool of worker processes (spawned, one sample at a time each); a worker that
  dies (a crash of MuJoCo, the OOM killer) is recorded as its sample's error and replaced;
- ``ray``: one Ray task per sample (``max_retries=0``: a crash is recorded, not retried),
  on a local Ray started for the sweep or on the cluster at ``address``. Ray is imported
  only here, and only for this engine.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from itascc.errors import ItasccError
from itascc.sweep.sample import job_of, run_job
from itascc.sweep.spec import METRICS, Sweep

ENGINES = ("local", "ray")
# the workers' environment: off-screen rendering, one BLAS thread each (a sample is one core)
WORKER_ENV = {"MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


class SweepError(ItasccError):
    """A sweep cannot run (its folder holds another sweep, an engine is missing)."""


# ---------------------------------------------------------------------------------- results
def write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    os.replace(tmp, path)


def read_results(out: Path) -> dict[str, dict[str, Any]]:
    res = {}
    for f in sorted(Path(out).glob("*/result.json")):
        r = json.loads(f.read_text())
        res[r["id"]] = r
    return res


def row_of(job: dict[str, Any], result: dict[str, Any], sweep: Sweep) -> dict[str, Any]:
    row: dict[str, Any] = {"id": job["id"], "status": result["status"],
                           "error": result["error"]}
    row.update(job["params"])
    m = result["metrics"]
    row.update({k: m.get(k) for k in METRICS})
    oks = []
    for c in sweep.criteria:
        ok = result["status"] == "ok" and c.passes(m.get(c.metric))
        row[f"pass.{c.metric}"] = int(ok)
        oks.append(ok)
    row["pass.all"] = int(result["status"] == "ok" and all(oks))
    return row


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # the shortest text that reads back as the same double
    return str(v)


def write_table(out: Path, rows: list[dict[str, Any]]) -> Path:
    """``results.csv``: the union of the rows' columns, in first-seen order."""
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    # metrics and verdicts after every parameter, whatever the rows' order
    tail = [c for c in cols if c in METRICS or c.startswith("pass.")]
    cols = [c for c in cols if c not in tail] + tail
    path = Path(out) / "results.csv"
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------------- driver
def run_sweep(spec_path: Path, sweep: Sweep, out: Path, generated: Path, engine: str = "local",
              workers: int | None = None, address: str | None = None, limit: int | None = None,
              retry_failed: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run the sweep's unfinished samples (the first ``limit`` only, if given) into ``out``;
    returns counts. Raises SweepError if ``out`` holds samples drawn differently."""
    if engine not in ENGINES:
        raise SweepError(f"unknown engine '{engine}'", value=engine, choices=ENGINES)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = sweep.samples if limit is None else min(limit, sweep.samples)
    jobs = [job_of(spec_path, generated, sweep, i) for i in range(n)]
    done = read_results(out)
    todo = []
    for job in jobs:
        d = out / job["id"]
        pfile = d / "params.json"
        if pfile.exists():
            old = json.loads(pfile.read_text())
            if (old["params"], old["faults"], old["base"]) != (job["params"], job["faults"],
                                                                job["base"]):
                raise SweepError(f"{d} holds a sample drawn from another sweep definition "
                                 f"(use a new --out): sweep '{sweep.name}' of {sweep.file}",
                                 value=str(d))
        r = done.get(job["id"])
        if r is not None and not (retry_failed and r["status"] != "ok"):
            continue
        d.mkdir(exist_ok=True)
        write_json(pfile, job)
        todo.append(job)
    write_json(out / "sweep.json", {"spec": str(Path(spec_path)), "sweep": sweep.name,
                                    "file": str(sweep.file), "base": sweep.base,
                                    "samples": sweep.samples, "seed": sweep.seed,
                                    "criteria": [c.__dict__ for c in sweep.criteria]})
    by_id = {j["id"]: j for j in jobs}
    rows = {i: row_of(by_id[i], r, sweep) for i, r in done.items() if i in by_id}
    failed = sum(1 for r in rows.values() if r["status"] != "ok")
    bar = _Progress(len(todo), len(jobs) - len(todo), progress)
    if rows:
        write_table(out, [rows[k] for k in sorted(rows)])
    t0 = time.perf_counter()
    runner = _local if engine == "local" else _ray
    kwargs = {"address": address} if engine == "ray" else {}
    ran = 0
    for job, result in runner(todo, workers or os.cpu_count() or 1, **kwargs):
        d = out / job["id"]
        write_json(d / "result.json", result)
        if result.get("summary") is not None:
            write_json(d / "summary.json", result["summary"])
        rows[job["id"]] = row_of(job, result, sweep)
        write_table(out, [rows[k] for k in sorted(rows)])
        ran += 1
        failed += result["status"] != "ok"
        bar.step(failed, job["id"], result)
    bar.close()
    return {"samples": len(jobs), "ran": ran, "skipped": len(jobs) - len(todo),
            "failed": sum(1 for r in rows.values() if r["status"] != "ok"),
            "passed_all": sum(r["pass.all"] for r in rows.values()),
            "seconds": time.perf_counter() - t0, "table": str(out / "results.csv")}


class _Progress:
    def __init__(self, n: int, skipped: int, on: bool) -> None:
        self.n, self.k, self.skipped, self.on = n, 0, skipped, on
        self.t0 = time.perf_counter()
        if on:
            sys.stderr.write(f"{n} samples to run" + (f" ({skipped} already done)\n"
                                                      if skipped else "\n"))
            self._draw(0, "")

    def step(self, failed: int, sid: str, result: dict[str, Any]) -> None:
        self.k += 1
        if self.on:
            self._draw(failed, f" last {sid}: {result['status']}")

    def _draw(self, failed: int, last: str) -> None:
        el = time.perf_counter() - self.t0
        eta = el / self.k * (self.n - self.k) if self.k else float("nan")
        bar = "#" * int(40 * self.k / max(self.n, 1))
        sys.stderr.write(f"\r[{bar:<40}] {self.k}/{self.n} failed {failed} "
                         f"{el:6.0f} s elapsed, eta {eta:5.0f} s{last}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.on:
            sys.stderr.write("\n")


# ----------------------------------------------------------------------------- local engine
def _worker_main(conn) -> None:
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            conn.send(run_job(job))
        except (BrokenPipeError, OSError):
            return


def _crash(job: dict[str, Any], why: str) -> dict[str, Any]:
    return {"id": job["id"], "status": "error", "error": why, "metrics": {}, "summary": None,
            "traceback": ""}


def _local(jobs: list[dict[str, Any]], workers: int) -> Iterator[tuple[dict, dict]]:
    """A pool of ``workers`` spawned processes; each result as it comes."""
    if not jobs:
        return
    ctx = mp.get_context("spawn")
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    for k, v in WORKER_ENV.items():  # the children's BLAS reads them at import
        os.environ.setdefault(k, v)
    queue = list(reversed(jobs))
    busy: dict[Any, tuple[Any, Any, dict]] = {}  # sentinel/conn -> (process, conn, job)
    procs: list[Any] = []

    def start() -> tuple[Any, Any]:
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        p.start()
        child.close()
        procs.append(p)
        return p, parent

    idle = [start() for _ in range(min(workers, len(jobs)))]
    try:
        while queue or busy:
            while queue and idle:
                p, conn = idle.pop()
                job = queue.pop()
                conn.send(job)
                busy[conn] = (p, conn, job)
            ready = wait([c for c in busy] + [b[0].sentinel for b in busy.values()])
            for conn in [c for c in busy if c in ready]:
                p, _, job = busy.pop(conn)
                try:
                    result = conn.recv()
                except (EOFError, OSError):
                    p.join(5)
                    yield job, _crash(job, _died(p))
                    if queue:
                        idle.append(start())
                    continue
                idle.append((p, conn))
                yield job, result
            for conn, (p, _, job) in list(busy.items()):
                if p.sentinel in ready and conn not in ready and not p.is_alive():
                    if conn.poll():  # it sent its result before it ended
                        continue
                    busy.pop(conn)
                    yield job, _crash(job, _died(p))
                    if queue:
                        idle.append(start())
    finally:
        for _p, conn in idle:
            try:
                conn.send(None)
            except OSError:
                pass
        for p in procs:
            p.join(2)
            if p.is_alive():
                p.terminate()
                p.join(2)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _died(p) -> str:
    code = p.exitcode
    if code is not None and code < 0:
        return f"worker process died (signal {-code})"
    return f"worker process died (exit code {code})"


# ------------------------------------------------------------------------------- ray engine
def _ray(jobs: list[dict[str, Any]], workers: int,
         address: str | None = None) -> Iterator[tuple[dict, dict]]:
    """One Ray task per sample; each result as it comes."""
    if not jobs:
        return
    try:
        import ray
    except ImportError:
        raise SweepError("--engine ray needs Ray: pip install 'itascc[ray]'") from None
    started = not ray.is_initialized()
    if started:
        env = {k: v for k, v in os.environ.items() if k.startswith("ITASCC_")}
        if address:
            ray.init(address=address, runtime_env={"env_vars": {**WORKER_ENV, **env}},
                     log_to_driver=False)
        else:
            saved = {k: os.environ.get(k) for k in WORKER_ENV}
            os.environ.update(WORKER_ENV)  # the local raylet's workers inherit them
            try:
                # a Ray of its own even where another runs on this machine (address
                # "local"; without it, ray.init joins the cluster /tmp/ray names)
                ray.init(address="local", num_cpus=workers, include_dashboard=False,
                         log_to_driver=False,
                         object_store_memory=200 * 2 ** 20, configure_logging=False)
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_run)
    try:
        pending = {task.remote(job): job for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - the worker died: the sample's error
                    result = _crash(job, f"ray: {type(e).__name__}: "
                                    + str(e).strip().splitlines()[0][:300])
                yield job, result
    finally:
        if started:
            ray.shutdown()


def _ray_run(job: dict[str, Any]) -> dict[str, Any]:
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    return run_job(job)


Runner = Callable[..., Iterator[tuple[dict, dict]]]
