"""Evaluation of the people tracker on simulated scan sequences of increasing difficulty,
scanned with the project's MuJoCo cell (``itascc.sim.paper.scene``: 181 beams, 8 m, 1 cm
noise, 25 Hz):

(a) one walker; (b) two persons crossing (one passes behind the other); (c) three persons, one
occluding another; (d) people entering and leaving the field of view; and, in the full run,
(e) the persons of the simulation's ``experiment1`` scenario (122 s: one standing, a slow walker
passing in front of them, a far walker), replayed on the static cell.

Per sequence and filter: OSPA distance (Schuhmacher, Vo, Vo, IEEE TSP 2008; cutoff c = 1 m,
order p = 2, mean over scans), count accuracy (fraction of scans where the number of confirmed
tracks equals the number of persons in view), identity switches (changes of the track assigned
to a true person by the OSPA assignment within the cutoff), the RMS position error of the
person closest to the workpiece (the tracker's ``closest`` against the true closest person in
view, over the scans where both exist; ``miss``: scans with a person in view and no confirmed
track yet), and the time per scan (wall clock mean and max, and CPU time mean, of ``update``
and ``closest``). A person is in view when at least one beam would hit them were they alone
in the cell: one hidden by another person counts (the tracker must carry them), one behind a
wall or outside the scanner's half plane does not.

Run ``python -m itascc.sim.paper.eval_tracker [--quick]``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path as FilePath

import mujoco
import numpy as np
from scipy.optimize import linear_sum_assignment

import itascc
from itascc.sim.paper.scenario import load_scenario
from itascc.sim.paper.scene import SceneConfig, build_scene, scan, scan_angles
from itascc.tracker import BackgroundModel, PeopleTracker, TrackerConfig

SPEC = "task_specs/contour_following.yaml"
RATE = 25.0  # Hz
WORKPIECE_XY = np.array([0.5, 0.0])
PARKED = -20.0  # x of a person outside the cell
FILTERS = ("jpdaf", "sjpdaf")


@dataclass(frozen=True)
class Path:
    """Piecewise-linear path: waypoints (t, x, y); absent (parked) outside [t0, t1]."""

    points: tuple[tuple[float, float, float], ...]
    t0: float = -np.inf
    t1: float = np.inf

    def at(self, t: float) -> np.ndarray | None:
        if not self.t0 <= t <= self.t1:
            return None
        P = np.array(self.points, dtype=float)
        return np.array([np.interp(t, P[:, 0], P[:, 1]), np.interp(t, P[:, 0], P[:, 2])])


def sequences(quick: bool) -> dict[str, tuple[float, list[Path]]]:
    """name -> (duration s, paths)."""
    d = 0.5 if quick else 1.0
    walker = Path(((0, -2.0, -2.0), (3, -3.5, 0.0), (6, -2.5, 2.0), (9, -4.5, 1.0),
                   (12, -2.0, -2.0)))
    cross = [Path(((0, -1.5, -2.2), (5, -4.5, 2.2), (10, -1.5, -2.2))),
             Path(((0, -2.0, 2.2), (5, -5.0, -2.2), (10, -2.0, 2.2)))]
    occl = [Path(((0, -2.0, -2.5), (7, -2.0, 2.5), (12, -2.0, -2.5))),  # passes in front
            Path(((0, -4.2, 0.6), (12, -4.0, 0.2))),  # nearly standing, hidden for ~0.8 s
            Path(((0, -5.0, -1.0), (12, -5.5, 3.0)))]
    enter = [Path(((0, 0.2, 3.0), (3, -3.0, 2.5), (7, -3.0, -2.0), (11, 0.2, -3.0))),
             Path(((3, 0.2, -1.5), (7, -4.5, -1.0), (12, -4.5, 1.0))),
             Path(((0, -4.0, 1.5), (5, -4.0, 1.5), (10, 0.2, 1.0)))]
    seqs = {"a_one_walker": (8 * d, [walker]),
            "b_two_crossing": (10 * d, cross),
            "c_three_occlusion": (12 * d, occl),
            "d_enter_leave": (12 * d, enter)}
    if not quick:
        sc = load_scenario(FilePath(SPEC), "experiment1")
        seqs["e_experiment1"] = (sc.duration, [Path(tuple(map(tuple, p.path))) for p in
                                               sc.persons])
    return seqs


@dataclass
class Recording:
    t: np.ndarray  # (n,)
    ranges: np.ndarray  # (n, beams)
    truth: list[np.ndarray]  # per scan (k, 2) positions of the persons in view
    who: list[np.ndarray]  # per scan (k,) their path indices


class Cell:
    """The MuJoCo cell with n persons, its scanner geometry and the learned background."""

    def __init__(self, n_persons: int, seed: int = 0) -> None:
        self.scene = build_scene(itascc.parse_spec(SPEC), SceneConfig(n_persons=n_persons))
        self.data = mujoco.MjData(self.scene.model)
        cfg = self.scene.config
        self.angles = scan_angles(cfg)
        h = cfg.scanner_heading
        self.origin = np.array(cfg.scanner_pos[:2]) + 0.06 * np.array([np.cos(h), np.sin(h)])
        self.range_max = cfg.scanner_range
        self.n = n_persons
        self.rng = np.random.default_rng(seed)
        self.mocap = [self.scene.model.body(f"person{i}").mocapid[0] for i in range(n_persons)]
        self.bg: BackgroundModel | None = None

    def place(self, xy: list[np.ndarray | None]) -> None:
        for i, mid in enumerate(self.mocap):
            p = xy[i] if i < len(xy) else None
            self.data.mocap_pos[mid] = [PARKED - i, 0.0, 0.0] if p is None else [p[0], p[1], 0.0]
        mujoco.mj_kinematics(self.scene.model, self.data)

    def scan(self) -> np.ndarray:
        return scan(self.scene, self.data, self.rng)

    def background(self, k: int = 20) -> BackgroundModel:
        self.place([])
        self.bg = BackgroundModel.learn(np.array([self.scan() for _ in range(k)]),
                                        self.range_max)
        return self.bg

    def in_view(self, xy: list[np.ndarray | None], empty: np.ndarray) -> list[int]:
        """The persons in view: those that at least one beam would hit if each were alone in
        the cell (noise-free scans against the empty cell's); a person hidden by another
        one counts, one behind a wall or beside the scanner's field of view does not."""
        seen = []
        for i, p in enumerate(xy):
            if p is None:
                continue
            self.place([q if k == i else None for k, q in enumerate(xy)])
            if np.any(scan(self.scene, self.data, None) < empty - 0.05):
                seen.append(i)
        return seen

    def record(self, duration: float, paths: list[Path]) -> Recording:
        if self.bg is None:
            self.background()
        self.place([])
        empty = scan(self.scene, self.data, None)
        ts = np.arange(int(round(duration * RATE))) / RATE
        ranges, truth, who = [], [], []
        for t in ts:
            xy = [p.at(t) for p in paths]
            vis = self.in_view(xy, empty)
            self.place(xy)
            ranges.append(self.scan())
            truth.append(np.array([xy[i] for i in vis]).reshape(-1, 2))
            who.append(np.array(vis, dtype=int))
        return Recording(ts, np.array(ranges), truth, who)


def ospa(X: np.ndarray, Y: np.ndarray, c: float = 1.0, p: float = 2.0
         ) -> tuple[float, list[tuple[int, int]]]:
    """OSPA distance of point sets X (m, 2), Y (n, 2) and the optimal pairs within the cutoff."""
    m, n = len(X), len(Y)
    if m == 0 and n == 0:
        return 0.0, []
    if m == 0 or n == 0:
        return c, []
    D = np.minimum(np.linalg.norm(X[:, None, :] - Y[None, :, :], axis=2), c)
    rows, cols = linear_sum_assignment(D ** p)
    cost = float(np.sum(D[rows, cols] ** p)) + c ** p * abs(m - n)
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if D[i, j] < c]
    return (cost / max(m, n)) ** (1.0 / p), pairs


def run(rec: Recording, cell: Cell, bg: BackgroundModel, filt: str, seed: int = 0,
        config: TrackerConfig | None = None) -> dict:
    cfg = config or TrackerConfig(filter=filt)
    trk = PeopleTracker(cell.angles, tuple(cell.origin), bg, cfg, np.random.default_rng(seed))
    ospas, count_ok, times, cpu, err2 = [], [], [], [], []
    closest_missing = 0
    assigned: dict[int, int] = {}  # true person slot -> track id
    switches = 0
    for t, r, Y, who in zip(rec.t, rec.ranges, rec.truth, rec.who):
        t0, c0 = time.perf_counter(), time.process_time()
        tracks = trk.update(float(t), r)
        c = trk.closest(WORKPIECE_XY)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        conf = [tr for tr in tracks if tr.confirmed]
        X = np.array([tr.mean[:2] for tr in conf]).reshape(-1, 2)
        d, pairs = ospa(X, Y)
        ospas.append(d)
        count_ok.append(len(X) == len(Y))
        for i, j in pairs:  # identity: the track the OSPA assignment gives each person
            key = int(who[j])
            if key in assigned and assigned[key] != conf[i].id:
                switches += 1
            assigned[key] = conf[i].id
        if len(Y):
            true_c = Y[np.argmin(np.linalg.norm(Y - WORKPIECE_XY, axis=1))]
            if c is None:
                closest_missing += 1
            else:
                err2.append(float(np.sum((c[1] - true_c) ** 2)))
    times_ms = 1e3 * np.array(times)
    return {"ospa_m": float(np.mean(ospas)),
            "count_accuracy": float(np.mean(count_ok)),
            "id_switches": switches,
            "closest_person_rms_error_m": float(np.sqrt(np.mean(err2))) if err2 else None,
            "closest_missing_scans": closest_missing,
            "ms_per_scan_mean": float(np.mean(times_ms)),
            "ms_per_scan_max": float(np.max(times_ms)),
            "cpu_ms_per_scan_mean": float(1e3 * np.mean(cpu)),
            "scans": len(rec.t)}


def evaluate(quick: bool = False, seed: int = 0) -> dict:
    """{sequence: {filter: metrics}} for the four sequences and both filters."""
    results: dict[str, dict] = {}
    for name, (duration, paths) in sequences(quick).items():
        cell = Cell(len(paths), seed)
        bg = cell.background()
        rec = cell.record(duration, paths)
        results[name] = {f: run(rec, cell, bg, f, seed) for f in FILTERS}
    return results


def table(results: dict) -> str:
    head = (f"{'sequence':<20} {'filter':<7} {'OSPA m':>7} {'count':>6} {'IDsw':>5} "
            f"{'closest m':>10} {'miss':>5} {'ms mean':>8} {'ms max':>7} {'cpu ms':>7}")
    lines = [head, "-" * len(head)]
    for name, per in results.items():
        for f, m in per.items():
            ce = m["closest_person_rms_error_m"]
            lines.append(f"{name:<20} {f:<7} {m['ospa_m']:7.3f} {m['count_accuracy']:6.2f} "
                         f"{m['id_switches']:5d} {'-' if ce is None else f'{ce:.3f}':>10} "
                         f"{m['closest_missing_scans']:5d} {m['ms_per_scan_mean']:8.2f} "
                         f"{m['ms_per_scan_max']:7.2f} {m['cpu_ms_per_scan_mean']:7.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter sequences")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = evaluate(args.quick, args.seed)
    print(table(res))
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
