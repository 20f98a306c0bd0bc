"""Monte Carlo sweeps (itascc.sweep): the sweep file's located errors, the local engine and a
local Ray giving the same table for the same seeds, a raising and a crashing sample recorded
as rows, resuming after the sweep was killed, and a sample replayed alone bit for bit. The
sweep is `tiny` of task_specs/contour_following.sweeps.yaml: 4 samples of 0.6 s."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from itascc.errors import SpecError
from itascc.sweep.engines import run_sweep
from itascc.sweep.report import summary_rates, wilson
from itascc.sweep.sample import CRASH_ENV, RAISE_ENV
from itascc.sweep.spec import load_sweep

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "task_specs" / "contour_following.yaml"


@pytest.fixture(scope="module")
def gen(compiled):
    return compiled["contour_following"].path


@pytest.fixture(scope="module")
def local_sweep(gen, tmp_path_factory):
    """tiny on the local engine, sample 0001 raising (a test hook)."""
    out = tmp_path_factory.mktemp("sweep_local")
    with _env(RAISE_ENV, "0001"):
        counts = run_sweep(SPEC, load_sweep(SPEC, "tiny"), out, gen, workers=2,
                           progress=False)
    return out, counts


@contextlib.contextmanager
def _env(name: str, value: str):
    os.environ[name] = value
    try:
        yield
    finally:
        os.environ.pop(name)


def _rows(out: Path) -> list[str]:
    return (out / "results.csv").read_text().splitlines()


def test_local_sweep_records_a_raising_sample(local_sweep):
    out, counts = local_sweep
    assert counts["ran"] == 4 and counts["failed"] == 1
    rows = _rows(out)
    assert len(rows) == 5
    assert rows[2].startswith("0001,error,RuntimeError: test hook")
    assert all(r.split(",")[1] == "ok" for r in rows[1:] if not r.startswith("0001"))
    res = json.loads((out / "0001" / "result.json").read_text())
    assert "Traceback" in res["traceback"]


def test_ray_gives_the_same_table(local_sweep, gen, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    with _env(RAISE_ENV, "0001"):
        counts = run_sweep(SPEC, load_sweep(SPEC, "tiny"), out, gen, engine="ray", workers=2,
                           progress=False)
    assert counts["ran"] == 4
    assert _rows(out) == _rows(local_sweep[0])


def test_replay_of_a_sample_is_bit_for_bit(local_sweep, gen, tmp_path, capsys):
    from itascc.cli import main

    out = local_sweep[0]
    assert main(["simulate", str(SPEC), "--sample", str(out / "0002"), "--frames", "0",
                 "--out", str(tmp_path / "replay")]) == 0
    assert "bit for bit" in capsys.readouterr().out
    assert (tmp_path / "replay" / "log.csv").exists()
    # a sample whose stored figures differ is reported
    res_file = out / "0002" / "result.json"
    saved = res_file.read_text()
    res = json.loads(saved)
    res["metrics"]["contour_rms_error_m"] += 1e-15
    res_file.write_text(json.dumps(res))
    try:
        assert main(["simulate", str(SPEC), "--sample", str(out / "0002"), "--frames", "0",
                     "--out", str(tmp_path / "replay2")]) == 1
    finally:
        res_file.write_text(saved)


def test_report(local_sweep):
    from itascc.sweep.report import write_report

    out = local_sweep[0]
    sweep = load_sweep(SPEC, "tiny")
    files = write_report(out, sweep, SPEC)
    md = (out / "report.md").read_text()
    assert "Pass rates" in md and "Wilson" in md and "--sample" in md
    assert all(f.exists() for f in files) and (out / "metrics.png").exists()
    rates = summary_rates(out, sweep)
    assert rates["all"][1] == 4 and rates["all"][0] <= 3  # the raising sample fails all
    lo, hi = wilson(3, 4)
    assert 0.3 < lo < 0.75 < hi <= 1.0


def test_crash_is_a_row_and_resume_after_kill(gen, tmp_path):
    """A sweep killed after its first sample; the rerun runs only the rest, and a worker that
    dies is its sample's error."""
    out = tmp_path / "killed"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "itascc", "sweep", str(SPEC), "--sweep", "tiny", "--out",
           str(out), "--workers", "1", "--generated", str(gen)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while not (out / "0000" / "result.json").exists():
            assert proc.poll() is None and time.time() - t0 < 60
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = sorted(p.parent.name for p in out.glob("*/result.json"))
    assert 1 <= len(done) < 4
    stamps = {d: (out / d / "result.json").stat().st_mtime_ns for d in done}
    with _env(CRASH_ENV, "0003"):
        counts = run_sweep(SPEC, load_sweep(SPEC, "tiny"), out, gen, workers=1,
                           progress=False)
    assert counts["skipped"] == len(done) and counts["ran"] == 4 - len(done)
    assert {d: (out / d / "result.json").stat().st_mtime_ns for d in done} == stamps
    rows = _rows(out)
    assert len(rows) == 5
    assert rows[4].startswith("0003,error,worker process died (signal 9)")
    # resumed: nothing left to run
    again = run_sweep(SPEC, load_sweep(SPEC, "tiny"), out, gen, workers=1, progress=False)
    assert again["ran"] == 0 and again["skipped"] == 4


def test_itascc_imports_ray_only_for_the_ray_engine():
    code = ("import sys, itascc.cli, itascc.sweep.engines, itascc.sweep.report; "
            "itascc.cli._parser(); print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr


BASE = """sweeps:
  s:
    base: short
    samples: 3
    seed: 1
"""


@pytest.mark.parametrize("body, line, col, words", [
    ("    plant: {friction: {gauss: [0, 1]}}\n", 6, 24, ["expected one distribution",
                                                      "gauss", "uniform", "choice"]),
    ("    plant: {friction: {uniform: [0.3, 0.1]}}\n", 6, 33, ["lo <= hi"]),
    ("    plant: {friction: {normal: [0.05, 0.01]}}\n", 6, 23, ["clip"]),
    ("    plant: {frction: 0.1}\n", 6, 13, ["unknown key 'frction'", "friction"]),
    ("    plant: {contour: {sides: {uniform: [4, 6]}}}\n", 6, 31, ["integers", "choice"]),
    ("    noise: {force_N: -1}\n", 6, 22, ["at least 0"]),
    ("    persons: {runner: {speed: 2}}\n", 6, 15, ["no person 'runner'", "walker"]),
    ("    faults: [{kind: spike, at: [1]}]\n", 6, 21, ["unknown fault kind", "ft_spike"]),
    ("    criteria: {force_rms: {max: 2}}\n", 6, 16, ["unknown metric", "force_rms_error_N"]),
    ("    criteria: {y4_rms_deg: {max: 1, min: 2}}\n", 6, 28, ["min 2 > max 1"]),
    ("    plant: {contour: {sides: 3, edge: 0.05, radius: 0.1}}\n", 6, 22,
     ["no 3-sided rounded polygon"]),
])
def test_sweep_file_errors_are_located(tmp_path, body, line, col, words):
    f = tmp_path / "bad.sweeps.yaml"
    f.write_text(BASE + body)
    with pytest.raises(SpecError) as e:
        load_sweep(SPEC, "s", f)
    msg = str(e.value)
    assert msg.startswith(f"{f}:{line}:{col}:"), msg
    for w in words:
        assert w in msg, msg


def test_sweep_file_top_level_errors(tmp_path):
    f = tmp_path / "bad.sweeps.yaml"
    f.write_text(BASE.replace("base: short", "base: shrt"))
    with pytest.raises(SpecError, match=r":3:11: base: unknown scenario 'shrt'.*experiment1"):
        load_sweep(SPEC, "s", f)
    f.write_text(BASE)
    with pytest.raises(SpecError, match=r"unknown sweep 'x' \(valid: s\)"):
        load_sweep(SPEC, "x", f)
    f.write_text(BASE.replace("samples: 3", "samples: 0"))
    with pytest.raises(SpecError, match=r":4:14: .*from 1 to"):
        load_sweep(SPEC, "s", f)


def test_samples_do_not_depend_on_the_count():
    sw = load_sweep(SPEC, "experiment1_plants")
    a = sw.draw(5)
    from dataclasses import replace

    assert replace(sw, samples=3).draw(5) == a and sw.draw(6) != a
    assert a["params"]["contour.sides"] in (4, 5, 6)
