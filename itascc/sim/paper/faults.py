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
  last command); recovered when the true force is back within 3 N of its target.

Recovery is looked for during ``RECOVERY_WINDOW_S`` after the fault ends; a fault not
recovered by then is reported with ``recovered_s: null``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from itascc.spec.yamlsrc import YNode

FAULT_KINDS = ("ft_spike", "laser_dropout", "scanner_occlusion", "person_appears",
               "camera_lost", "cycle_skip")
RECOVERY_WINDOW_S = 20.0
FORCE_OK_N = 3.0
PERSON_OK_M = 0.15
_PARAMS = {"ft_spike": {"magnitude": 150.0}, "scanner_occlusion": {"from_deg": -30.0,
                                                                   "to_deg": 10.0},
           "person_appears": {"xy": None}}


@dataclass(frozen=True)
class Fault:
    kind: str
    at: tuple[float, ...]
    duration: float
    params: dict[str, Any] = field(default_factory=dict)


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
        params = dict(_PARAMS.get(kind, {}))
        for key in extra:
            if key in m:
                params[key] = m.req(key).as_floats(2) if key == "xy" else m.req(key).as_float()
        if kind == "person_appears" and params["xy"] is None:
            raise m.error("a person_appears fault needs xy: [x, y], where the person stands")
        faults.append(Fault(kind, at, duration, params))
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
        self.events = [Event(f.kind, a, a + max(f.duration, control_dt if f.kind in (
            "ft_spike", "cycle_skip") else 0.0), dict(f.params)) for f in faults for a in f.at]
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
        laser_used, person_err, person_dist_ok, vision_ok, z1_gated; missing keys: unknown."""
        for e in self.events:
            if e.recovered_at is not None:
                continue
            if e.start <= t < e.end:  # during the fault
                if e.kind == "ft_spike" and state.get("z1_gated"):
                    e.detail["gated"] = True
                if e.kind == "person_appears" and "person_dist" in state:
                    e.detail["min_distance_m"] = min(e.detail.get("min_distance_m", np.inf),
                                                     state["person_dist"])
                    if state.get("person_dist_ok"):
                        e.recovered_at = t
                continue
            if e.kind == "person_appears":
                continue
            if t < e.end or t > e.end + RECOVERY_WINDOW_S:
                continue
            ok = {
                "ft_spike": state.get("force_err", np.inf) < FORCE_OK_N,
                "cycle_skip": state.get("force_err", np.inf) < FORCE_OK_N,
                "laser_dropout": bool(state.get("laser_used")),
                "scanner_occlusion": state.get("person_err", np.inf) < PERSON_OK_M,
                "person_appears": bool(state.get("person_dist_ok")),
                "camera_lost": bool(state.get("vision_ok")),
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
            if "min_distance_m" in r:
                r["min_distance_m"] = float(r["min_distance_m"])
            out.append(r)
        return out
