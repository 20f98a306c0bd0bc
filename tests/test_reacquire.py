"""Re-acquisition after a run of gated cycles (estimation.regain_after, and each
measurement's own ``regain_after``): a candidate is taken as it is when no other measurement
of the cycle informs its uncertainty group (the world moved), and only if it agrees with them
when some do (tests/specs/two_lasers.yaml: two rangefinders on one beam)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import itascc

SPEC = Path(__file__).resolve().parent / "specs" / "two_lasers.yaml"
DT = 0.002
D0 = 0.40  # the distance both lasers read at first (m)


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    return itascc.load(itascc.compile(SPEC, tmp_path_factory.mktemp("gen")).path)


def run(task, readings, ctrl=None, k0=0):
    """Cycles with the arm held at q_nominal; readings: (laser_a, laser_b) per cycle (NaN:
    absent). Returns the controller and, per cycle, h_u and the rows' used codes."""
    ctrl = ctrl or task.controller("pinv")
    hs, used = [], []
    for k, z in enumerate(readings):
        ctrl.step(task.q_nominal, np.asarray(z, dtype=float), (k0 + k) * DT)
        e = ctrl.estimate()
        hs.append(e["chi_u"][0])
        used.append(list(e["used"]))
    return ctrl, np.array(hs), np.array(used)


def settled(task):
    ctrl, hs, _ = run(task, [(D0, D0)] * 300)
    return ctrl, hs[-1]


def test_regain_after_per_measurement_and_its_default(task):
    ms = {m["name"]: m["regain_after"] for m in task.manifest["measurements"]}
    assert ms == {"laser_a": 10, "laser_b": None}
    assert task.manifest["estimation"]["regain_after"] == 50


def test_own_regain_after_takes_a_step_of_the_world(task):
    """Both lasers jump 3 cm (the plane moved): both gated; laser_a is a candidate after its
    own 10 cycles, nothing used informs the plane's height, so it is taken (not after the
    task's 50) and laser_b agrees with the new state at once."""
    ctrl, h0 = settled(task)
    ctrl, hs, used = run(task, [(D0 + 0.03, D0 + 0.03)] * 30, ctrl, 300)
    assert np.all(used[:10] == 2)
    assert used[10, 0] == 1  # laser_a re-acquired at its 11th cycle
    assert np.all(used[12:] == 1)
    assert abs(hs[-1] - h0) == pytest.approx(0.03, abs=1e-3)
    e = ctrl.estimate()
    assert e["reacquired"] == 1 and e["refused"] == 0


def test_a_reacquisition_that_disagrees_with_the_others_is_refused(task):
    """laser_a reads 3 cm more (a bias) while laser_b agrees with the state: laser_a's
    candidate is checked against laser_b's correction and refused, cycle after cycle; the
    estimate stays where laser_b says. Without laser_b (absent) the same candidate has
    nothing to be checked against and is taken after 10 cycles."""
    ctrl, h0 = settled(task)
    ctrl, hs, used = run(task, [(D0 + 0.03, D0)] * 200, ctrl, 300)
    assert np.all(used[:, 0] == 2) and np.all(used[:, 1] == 1)
    assert np.max(np.abs(hs - h0)) < 5e-4
    e = ctrl.estimate()
    assert e["reacquired"] == 0 and e["refused"] == 190
    # the bias gone: laser_a within its gate again, used at once
    ctrl, hs, used = run(task, [(D0, D0)] * 5, ctrl, 500)
    assert np.all(used == 1)
    # alone, the same reading is taken after its 10 gated cycles
    ctrl, _ = settled(task)
    ctrl, hs, used = run(task, [(D0 + 0.03, np.nan)] * 30, ctrl, 300)
    assert np.all(used[:10, 0] == 2) and np.all(used[10:, 0] == 1)
    assert abs(hs[-1] - h0) == pytest.approx(0.03, abs=1e-3)


def test_regain_after_zero_gates_for_ever(task, tmp_path):
    text = SPEC.read_text().replace("regain_after: 10}", "regain_after: 0}").replace(
        "task: two_lasers", "task: two_lasers_never")
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "ur5.urdf").write_text((SPEC.parent / "robots" / "ur5.urdf")
                                                  .read_text())
    p = tmp_path / "never.yaml"
    p.write_text(text)
    t = itascc.load(itascc.compile(p, tmp_path / "gen").path)
    ctrl, h0 = settled(t)
    ctrl, hs, used = run(t, [(D0 + 0.03, np.nan)] * 80, ctrl, 300)
    assert np.all(used[:, 0] == 2) and np.max(np.abs(hs - h0)) < 5e-4


@pytest.mark.parametrize("value, message", [
    ("-1", "expected a whole number from 0 to 1000000000, got -1"),
    ("2.5", "expected a whole number, got 2.5"),
    ("1e10", "expected a whole number from 0 to 1000000000, got 1e10"),
    ("many", "many"),
])
def test_bad_regain_after_is_located(tmp_path, value, message):
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "ur5.urdf").write_text((SPEC.parent / "robots" / "ur5.urdf")
                                                  .read_text())
    p = tmp_path / "bad.yaml"
    p.write_text(SPEC.read_text().replace("regain_after: 10}", f"regain_after: {value}}}"))
    line = next(i for i, s in enumerate(p.read_text().splitlines(), 1) if "laser_a:" in s)
    with pytest.raises(itascc.SpecError, match=message) as err:
        itascc.parse_spec(p)
    assert f"bad.yaml:{line}:" in str(err.value)
