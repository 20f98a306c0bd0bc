"""Sensor and timing faults injected into a simulation (scenario key ``faults``), and the
record of how the controller and estimator came through each one.

Each fault is ``{kind: K, at: [t, ...], duration: d, ...}`` (times in s of simulated time):

- ``ft_spike``: the F/T sensor reads ``magnitude`` N more, in a random direction across the
  probe, for ``duration`` (default one control cycle): z1 and z2 are wrong. The estimator
  should gate them; recovered when the true force is back within 3 N of its target;
- ``laser_dropout``: the laser distance sensor gives nothing (z6 absent) for ``duration``;
  recovered when the estimator uses z6 again after it;
- ``scanner_occlusion``: the beams between ``from_deg`` and ``to_deg`` (headings relative to
  the scanner's middle beam) return no echo (the sensor's maximum range, as with a covered or
  dazzled window) for ``duration``: the persons there are hidden and the tracker carries
  them on its motion model; recovered when the closest-person estimate is within 0.15 m of
  the truth again. (An object standing close in front of the scanner would instead read as
  a person who appeared: that is ``person_appears``.)
- ``person_appears``: a person stands at ``xy`` from t to t + duration, closer than the
  minimum distance; recovered (counted from t) when robot 1 has backed off so far that the
  true distance is back at the bound (minus 5 cm) while the person still stands there;
- ``camera_lost``: camera 2's frames are lost for ``duration`` (z3 absent, no curvature);
  recovered when the vision estimate is valid again;
- ``cycle_skip``: the controller misses its deadlines for ``duration`` (the drives keep the
  last command); recovered when the true force is back within 3 N of its target;
- ``ft_drift``: the F/T sensor's bias drifts (a strain gauge warming up): from 0 at t it grows
  by ``rate`` N/s (default 0.2) along the measured force turned by ``direction_deg`` (0: the
  force read grows; 90: across it, z2 turns), and the sensor is re-zeroed at t + duration.
  One F/T sensor: the estimator cannot tell a slow bias from the contact (nothing gates it),
  the true force is off by the bias; recovered when it is back within 3 N after the tare;
- ``camera_delay``: camera 2's frames reach the controller ``delay`` s after their capture
  (default 0.04 s: a slow transfer, two frames behind at 25 Hz) for ``duration``. The frames
  carry their capture time: with ``compensated`` (default) the loop adds to z3 how much the
  estimator's prediction of it changed since the capture (z3 + z_hat(now) - z_hat(capture));
  the outcome reports the share of the delayed frames the estimator used; recovered when z3
  is used again after it;
- ``joint_stuck``: the drive of ``joint`` (default robot2.wrist_1_joint) stops following its
  command for ``duration`` (default 0.5 s): it holds where it is. The controller does not
  know; the loop must stay bounded (commands within the velocity limits) and recover:
  recovered when the true force is back within 3 N of its target;
- ``encoder_quantisation``: the joint encoders read in steps of 2 pi / ``counts_per_rev``
  (default 16384, a 14-bit encoder) for ``duration``. With ``observer`` (default) the loop
  reads q as its integral of the commanded rates kept inside the encoder's count (a reading
  says q lies within half a count of it), so the command does not chatter with the steps;
  the outcome is the RMS of the command's change per cycle over the fault against the run's
  other cycles (``command_jitter_rad_s``, ``baseline_jitter_rad_s``); recovered when the true
  force is back within 3 N after it;
- ``person_hidden``: the scanner sees nothing of ``person`` (as when another person stands
  between them and the scanner) for ``duration``: the tracker carries the track on its
  motion model or loses it; recovered when the closest-person estimate is within 0.15 m of
  the truth again (``max_person_error_m``, ``min_distance_m`` during it);
- ``cycle_burst``: a burst of missed control cycles: for ``duration``, each cycle is missed
  with probability ``missed`` (default 1: all of them), the drives keeping the last command;
  recovered when the true force is back within 3 N of its target (``cycles_missed``).

Recovery is looked for during ``RECOVERY_WINDOW_S`` after the fault ends; a fault not
recovered by then is reported with ``recovered_s: null``. Each fault's report also has the
run's figures over its window (from its start to ``WINDOW_AFTER_S`` after its end, ``window``:
force, y4, contact lost and short separations, minimum person distance, command jitter;
``metrics.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from itascc.spec.yamlsrc import YNode

FAULT_KINDS = ("ft_spike", "laser_dropout", "scanner_occlusion", "person_appears",
               "camera_lost", "cycle_skip", "ft_drift", "camera_delay", "joint_stuck",
               "encoder_quantisation", "person_hidden", "cycle_burst")
RECOVERY_WINDOW_S = 20.0
WINDOW_AFTER_S = 2.0
FORCE_OK_N = 3.0
PERSON_OK_M = 0.15
# each kind's parameters with their defaults (None: required) and, for numbers, their range
_PARAMS: dict[str, dict[str, Any]] = {
    "ft_spike": {"magnitude": 150.0},
    "scanner_occlusion": {"from_deg": -30.0, "to_deg": 10.0},
    "person_appears": {"xy": None},
    "ft_drift": {"rate": 0.2, "direction_deg": 0.0},
    "camera_delay": {"delay": 0.04, "compensated": True},
    "joint_stuck": {"joint": "robot2.wrist_1_joint"},
    "encoder_quantisation": {"counts_per_rev": 16384.0, "observer": True},
    "person_hidden": {"person": ""},
    "cycle_burst": {"missed": 1.0},
}
_RANGES = {"magnitude": (0.0, 1e4), "from_deg": (-180.0, 180.0), "to_deg": (-180.0, 180.0),
           "rate": (-100.0, 100.0), "direction_deg": (-360.0, 360.0), "delay": (0.0, 1.0),
           "counts_per_rev": (16.0, 2.0 ** 30), "missed": (0.0, 1.0)}
# kinds that last at least one control cycle
_ONE_CYCLE = ("ft_spike", "cycle_skip", "cycle_burst")


@dataclass(frozen=True)
class Fault:
    kind: str
    at: tuple[float, ...]
    duration: float
    params: dict[str, Any] = field(default_factory=dict)
    loc: Any = field(default=None, compare=False)  # where in the scenario file


def _param(node: YNode, key: str, default: Any) -> Any:
    if key == "xy":
        return node.as_floats(2)
    if isinstance(default, bool):
        return node.as_scalar().as_bool()
    if isinstance(default, str):
        return node.as_str()
    v = node.as_float()
    lo, hi = _RANGES[key]
    if not (lo <= v <= hi) or (key == "missed" and v == 0.0):
        raise node.error(f"fault parameter {key}: expected a number from {lo:g} to {hi:g}"
                         + (" (not 0)" if key == "missed" else "") + f", got {v:g}", value=v)
    return v


def parse_faults(node: YNode) -> tuple[Fault, ...]:
    faults = []
    for item in node.as_seq():
        m = item.as_map()
        kind_node = m.req("kind")
        kind = kind_node.as_str()
        if kind not in FAULT_KINDS:
            raise kind_node.error(f"unknown fault kind '{kind}'", value=kind, choices=FAULT_KINDS)
        extra = tuple(_PARAMS.get(kind, {}))
        m.check_keys(("kind", "at", "duration", *extra), required=("kind", "at"))
        at = tuple(m.req("at").as_floats())
        if not at or any(a < 0 for a in at):
            raise m.req("at").error("fault times are a list of times >= 0 s", value=list(at))
        duration = m.req("duration").as_float() if "duration" in m else 0.0
        if not duration >= 0 or not np.isfinite(duration):
            raise m.req("duration").error("a fault duration is >= 0 s", value=duration)
        if kind == "joint_stuck" and "duration" not in m:
            duration = 0.5
        params = dict(_PARAMS.get(kind, {}))
        for key in extra:
            if key in m:
                params[key] = _param(m.req(key), key, params[key])
        if kind == "person_appears" and params["xy"] is None:
            raise m.error("a person_appears fault needs xy: [x, y], where the person stands")
        if kind == "person_hidden" and not params["person"]:
            raise m.error("a person_hidden fault needs person: the name of the scenario's "
                          "person the scanner does not see")
        faults.append(Fault(kind, at, duration, params, m.loc))
    return tuple(faults)


@dataclass
class Event:
    kind: str
    start: float
    end: float
    detail: dict[str, Any] = field(default_factory=dict)
    recovered_at: float | None = None

    def report(self) -> dict[str, Any]:
        # a person who appeared is escaped from while they stand there: from the start
        ref = self.start if self.kind == "person_appears" else self.end
        rec = None if self.recovered_at is None else round(self.recovered_at - ref, 4)
        return {"kind": self.kind, "t": self.start, "duration_s": self.end - self.start,
                "recovered_s": rec, **self.detail}


class FaultInjector:
    """Answers, each control cycle, which faults are active, alters readings accordingly and
    follows each fault until it is recovered from."""

    def __init__(self, faults: tuple[Fault, ...], control_dt: float,
                 rng: np.random.Generator) -> None:
        self.control_dt = control_dt
        self.rng = rng
        self.events = [Event(f.kind, a, a + max(f.duration, control_dt if f.kind in _ONE_CYCLE
                                                else 0.0), dict(f.params))
                       for f in faults for a in f.at]
        self.events.sort(key=lambda e: e.start)
        for e in self.events:
            if e.kind == "person_appears":
                e.detail["xy"] = list(e.detail["xy"])
        self._dirs: dict[int, np.ndarray] = {}

    def active(self, kind: str, t: float) -> list[Event]:
        return [e for e in self.events if e.kind == kind and e.start <= t < e.end]

    def any(self, kind: str, t: float) -> bool:
        return bool(self.active(kind, t))

    def persons(self, t: float) -> np.ndarray:
        """(k, 2) positions of the fault persons standing now (k = number of person faults;
        far outside the cell when not)."""
        ev = [e for e in self.events if e.kind == "person_appears"]
        return np.array([e.detail["xy"] if e.start <= t < e.end else [-20.0 - i, 0.0]
                         for i, e in enumerate(ev)]).reshape(-1, 2)

    def n_persons(self) -> int:
        return sum(1 for e in self.events if e.kind == "person_appears")

    def force_offset(self, t: float) -> np.ndarray:
        """Extra force (probe frame, N) that the F/T sensor reads now."""
        f = np.zeros(3)
        for e in self.active("ft_spike", t):
            d = self._dirs.setdefault(id(e), self._direction())
            f += e.detail["magnitude"] * d
        return f

    def force_drift(self, t: float) -> tuple[float, float] | None:
        """The drifting bias of the F/T sensor now: (N, direction from the measured force,
        rad), or None."""
        ev = self.active("ft_drift", t)
        if not ev:
            return None
        b = sum(e.detail["rate"] * (t - e.start) for e in ev)
        return b, float(np.radians(ev[0].detail["direction_deg"]))

    def camera_delay(self, t: float) -> tuple[float, bool] | None:
        """(delay s, compensated) of a camera frame captured now, or None (on time)."""
        ev = self.active("camera_delay", t)
        return (ev[0].detail["delay"], bool(ev[0].detail["compensated"])) if ev else None

    def near(self, kind: str, t: float, margin: float) -> bool:
        """Whether a fault of this kind is active, or was within ``margin`` s before t."""
        return any(e.kind == kind and e.start <= t < e.end + margin for e in self.events)

    def stuck_joints(self, t: float) -> list[str]:
        return [e.detail["joint"] for e in self.active("joint_stuck", t)]

    def quantisation(self, t: float) -> tuple[float, bool] | None:
        """(encoder step rad, observer) now, or None."""
        ev = self.active("encoder_quantisation", t)
        if not ev:
            return None
        return 2 * np.pi / min(e.detail["counts_per_rev"] for e in ev), bool(
            ev[0].detail["observer"])

    def hidden(self, t: float) -> set[str]:
        """The names of the persons the scanner does not see now."""
        return {e.detail["person"] for e in self.active("person_hidden", t)}

    def missed(self, t: float) -> bool:
        """Whether the controller misses this cycle (a cycle_skip, or a burst's draw)."""
        if self.any("cycle_skip", t):
            return True
        hit = False
        for e in self.active("cycle_burst", t):
            if e.detail["missed"] >= 1.0 or self.rng.random() < e.detail["missed"]:
                hit = True
                e.detail["cycles_missed"] = e.detail.get("cycles_missed", 0) + 1
        return hit

    def _direction(self) -> np.ndarray:
        a = self.rng.uniform(-np.pi, np.pi)
        return np.array([np.cos(a), np.sin(a), 0.0])

    def occlude(self, t: float, ranges: np.ndarray, angles_rel: np.ndarray,
                range_max: float) -> np.ndarray:
        """The scan with the blocked beams returning no echo (``range_max``)."""
        for e in self.active("scanner_occlusion", t):
            lo, hi = np.radians(sorted((e.detail["from_deg"], e.detail["to_deg"])))
            blocked = (angles_rel >= lo) & (angles_rel <= hi)
            ranges = ranges.copy()
            ranges[blocked] = range_max
        return ranges

    def follow(self, t: float, state: dict[str, Any]) -> None:
        """Record, for each fault that has ended and is not yet recovered from, whether the
        condition of its recovery holds at t. ``state`` holds this cycle's figures: force_err,
        laser_used, person_err, person_dist, person_dist_ok, vision_ok, z1_gated, z3_fresh (a
        camera frame delivered this cycle), z3_used; missing keys: unknown."""
        for e in self.events:
            if e.recovered_at is not None:
                continue
            if e.start <= t < e.end:  # during the fault
                if e.kind == "ft_spike" and state.get("z1_gated"):
                    e.detail["gated"] = True
                if e.kind in ("person_hidden", "scanner_occlusion") and "person_err" in state:
                    e.detail["max_person_error_m"] = max(e.detail.get("max_person_error_m",
                                                                      0.0), state["person_err"])
                if e.kind == "camera_delay" and state.get("z3_fresh"):
                    e.detail["z3_frames"] = e.detail.get("z3_frames", 0) + 1
                    e.detail["z3_used_frames"] = (e.detail.get("z3_used_frames", 0)
                                                  + int(bool(state.get("z3_used"))))
                if e.kind in ("person_appears", "person_hidden") and "person_dist" in state:
                    e.detail["min_distance_m"] = min(e.detail.get("min_distance_m", np.inf),
                                                     state["person_dist"])
                    if e.kind == "person_appears" and state.get("person_dist_ok"):
                        e.recovered_at = t
                continue
            if e.kind == "person_appears":
                continue
            if t < e.end or t > e.end + RECOVERY_WINDOW_S:
                continue
            force_ok = state.get("force_err", np.inf) < FORCE_OK_N
            person_ok = state.get("person_err", np.inf) < PERSON_OK_M
            ok = {
                "ft_spike": force_ok, "cycle_skip": force_ok, "ft_drift": force_ok,
                "joint_stuck": force_ok, "encoder_quantisation": force_ok,
                "cycle_burst": force_ok,
                "laser_dropout": bool(state.get("laser_used")),
                "scanner_occlusion": person_ok, "person_hidden": person_ok,
                "person_appears": bool(state.get("person_dist_ok")),
                "camera_lost": bool(state.get("vision_ok")),
                "camera_delay": bool(state.get("z3_used")),
            }[e.kind]
            if ok:
                e.recovered_at = t

    def watching(self, t: float) -> bool:
        """Whether any fault is active or awaiting recovery (the figures are needed)."""
        return any(e.start <= t <= e.end + RECOVERY_WINDOW_S and e.recovered_at is None
                   for e in self.events)

    def report(self) -> list[dict[str, Any]]:
        out = []
        for e in self.events:
            r = e.report()
            if e.kind == "ft_spike":
                r.setdefault("gated", False)
            for key in ("min_distance_m", "max_person_error_m"):
                if key in r:
                    r[key] = round(float(r[key]), 4)
            if e.kind == "cycle_burst":
                r.setdefault("cycles_missed", 0)
            out.append(r)
        return out
