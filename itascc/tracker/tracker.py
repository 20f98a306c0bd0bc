"""The people tracker of the paper's Section VI-A: laser scan -> foreground beams -> VB mixture
features -> JPDAF or SJPDAF tracks -> the person closest to the robot.

Per scan (``PeopleTracker.update``):

1. foreground: the beams whose P(not environment | range) >= ``p_ud`` (``background``), as
   world points;
2. features: a pre-segmentation of the foreground beams at range jumps gives the VB mixture
   its initial components (usually one per leg, so more than needed); the VB mixture
   (``vbgmm``, person-size Wishart prior) decides how many it keeps, and components closer
   than ``merge_dist`` (a leg spacing) are moment-matched into one feature. The scanner sees
   the front halves of the legs; the centroid of a half circle's visible points lies
   (pi / 4) r behind the surface, so each feature is moved ``surface_offset`` away from the
   scanner;
3. tracks: every track is predicted with the constant-velocity model; its detection
   probability falls from P_D to ``p_d_hidden`` with the fraction of the beams across it
   that end well before it (occluded by someone nearer or by the environment), and is
   ``p_d_hidden`` out of the field of view (or within a person's width of its edge); the
   exact joint association (``jpdaf.joint_association``) gives beta and each track is
   updated (``jpdaf.KalmanTrack`` or ``sjpdaf.ParticleTrack``);
4. count: the number of features and the tracks' detection probabilities update the
   ``count.PersonCount`` Bayes filter; features no track explains start tentative tracks,
   confirmed after ``confirm_hits`` detections while the count exceeds the confirmed tracks
   (or after ``confirm_hits_hard`` regardless); a confirmed track is deleted when unseen for
   ``delete_after`` s while the count is below the confirmed tracks, unseen for
   ``delete_after_hard`` s, out of view for ``delete_after_out`` s, too uncertain
   (``max_pos_std``), or coalesced with an older track;
5. closest: ``closest(point)`` returns the confirmed track nearest a point, switching only
   when another track is nearer by ``hysteresis`` (5 mm; optionally for ``switch_scans``
   consecutive calls). The distances compared are each track's distance fitted by a straight
   line over the last ``trend_s`` (1 s) and evaluated now: for distances that change
   steadily (a person walking past) this smooths the estimates' noise without lag, so the
   choice does not flicker between two near-equidistant tracks, yet follows a real change
   at once. (A wide distance band instead would keep the wrong person, metres away, for as
   long as two slowly changing distances take to drift apart by it.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from itascc.errors import InputError
from itascc.tracker import vbgmm
from itascc.tracker.background import BackgroundModel, beam_points, check_ranges
from itascc.tracker.count import PersonCount
from itascc.tracker.jpdaf import KalmanTrack, cv_model, joint_association
from itascc.tracker.sjpdaf import ParticleTrack


@dataclass(frozen=True)
class TrackerConfig:
    filter: str = "jpdaf"  # "jpdaf" | "sjpdaf"
    p_ud: float = 0.9  # foreground threshold on P(not environment | range)
    # features
    jump: float = 0.15  # m, range jump that splits the pre-segmentation
    k_max: int = 8
    vb_prior: vbgmm.VBPrior = field(default_factory=vbgmm.VBPrior)
    vb_tol: float = 1e-3
    vb_max_iter: int = 50
    merge_dist: float = 0.35  # m, components closer than this are one person (two legs)
    min_points: float = 1.0  # a feature needs this many expected points (one beam)
    surface_offset: float = 0.055  # m, (pi / 4) * leg radius 0.07
    # filters
    q: float = 2.0  # m^2 / s^3, white acceleration density of the CV model
    meas_std: float = 0.06  # m, feature position noise
    p_d: float = 0.9
    p_d_hidden: float = 0.02  # detection probability of an occluded / out-of-view track
    clutter: float = 0.02  # 1 / m^2, clutter density lambda
    gate: float = 11.8  # squared Mahalanobis gate (chi^2, 2 dof, 99.73 %)
    n_particles: int = 250
    init_pos_std: float = 0.08
    init_vel_std: float = 0.6
    # track management
    confirm_hits: int = 2
    confirm_hits_hard: int = 10
    tentative_max_missed: int = 2
    spawn_min_dist: float = 0.4  # m, no new track this close to a confirmed one
    delete_after: float = 0.6  # s unseen, when the count says there are fewer persons
    delete_after_hard: float = 3.0  # s unseen
    delete_after_out: float = 0.0  # s unseen and out of the field of view (0: at once)
    max_pos_std: float = 1.0  # m
    coalesce_dist: float = 0.2  # m
    coalesce_time: float = 0.4  # s
    occlusion_margin: float = 0.3  # m: a beam this much shorter than the track hides it
    person_radius: float = 0.25  # m, half a person's width seen by the scanner (legs)
    # count model
    n_max: int = 8
    p_enter: float = 0.02
    p_leave: float = 0.02
    count_p_d: float = 0.9
    clutter_rate: float = 0.1  # expected clutter features per scan
    # closest person: switch to another track when it has been nearer by ``hysteresis`` for
    # ``switch_scans`` consecutive scans
    hysteresis: float = 0.005  # m
    switch_scans: int = 1
    trend_s: float = 1.0  # s of distances fitted by a line (0: the raw distances)


@dataclass
class Track:
    id: int
    mean: np.ndarray  # (4,) x, y, vx, vy
    cov: np.ndarray  # (4, 4)
    confirmed: bool
    age: int  # scans since the track was started
    missed: int  # consecutive scans without a detection


@dataclass
class Feature:
    mean: np.ndarray  # (2,) world xy (surface offset applied)
    cov: np.ndarray  # (2, 2)
    count: float  # expected number of points


@dataclass
class _State:
    id: int
    filt: KalmanTrack | ParticleTrack
    confirmed: bool = False
    age: int = 0
    hits: int = 1
    missed: int = 0
    unseen: float = 0.0  # s since the last detection
    out: bool = False  # unseen and out of view at the last scan
    out_time: float = 0.0  # s unseen and out of view
    close_time: float = 0.0  # s within coalesce_dist of an older track


def segments(idx: np.ndarray, pts: np.ndarray, jump: float) -> list[np.ndarray]:
    """Split consecutive foreground beams (indices idx, points pts) where the beam index skips
    more than one beam or neighbouring points are more than ``jump`` apart."""
    if len(idx) == 0:
        return []
    gap = (np.diff(idx) > 2) | (np.linalg.norm(np.diff(pts, axis=0), axis=1) > jump)
    cuts = np.nonzero(gap)[0] + 1
    return np.split(np.arange(len(idx)), cuts)


class PeopleTracker:
    def __init__(self, angles: np.ndarray, origin: tuple[float, float],
                 background: BackgroundModel, config: TrackerConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.cfg = cfg = config or TrackerConfig()
        if cfg.filter not in ("jpdaf", "sjpdaf"):
            raise InputError(f"unknown filter {cfg.filter!r}", value=cfg.filter,
                             choices=("jpdaf", "sjpdaf"))
        self.angles = np.asarray(angles, dtype=float)
        if self.angles.ndim != 1 or not np.all(np.isfinite(self.angles)):
            raise InputError("angles must be a finite (n_beams,) array")
        if background.n_beams != len(self.angles):
            raise InputError(f"the background model has {background.n_beams} beams, the "
                             f"scanner {len(self.angles)}")
        self.origin = np.asarray(origin, dtype=float).reshape(-1)[:2]
        if self.origin.shape != (2,) or not np.all(np.isfinite(self.origin)):
            raise InputError(f"origin must be a finite (x, y), got {origin!r}")
        self.bg = background
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.count = PersonCount(cfg.n_max, cfg.p_enter, cfg.p_leave, cfg.count_p_d,
                                 cfg.clutter_rate)
        self.R = cfg.meas_std ** 2 * np.eye(2)
        self._tracks: list[_State] = []
        self._next_id = 1
        self._t: float | None = None
        self._closest: int | None = None
        self._nearer = 0  # consecutive calls another track was nearer than the current one
        self._dist: dict[int, list[tuple[float, float]]] = {}  # track id -> (t, distance)
        self.switches: list[tuple[float, int | None, int | None]] = []
        self.last_features: list[Feature] = []
        self.n_estimate = 0
        self._ang_lo, self._ang_hi = self._fov()

    def _fov(self) -> tuple[float, float]:
        """The beams' heading interval, unwrapped around the middle beam."""
        mid = self.angles[len(self.angles) // 2]
        rel = np.angle(np.exp(1j * (self.angles - mid)))
        return mid + rel.min(), mid + rel.max()

    # ---------------------------------------------------------------- features
    def features(self, ranges: np.ndarray) -> list[Feature]:
        """The clustered person features of one scan (``ranges`` already checked)."""
        cfg = self.cfg
        fg = self.bg.select(ranges, cfg.p_ud)
        idx = np.nonzero(fg)[0]
        if len(idx) == 0:
            return []
        pts = beam_points(ranges[idx], self.angles[idx], self.origin)
        segs = segments(idx, pts, cfg.jump)
        init = np.array([pts[s].mean(axis=0) for s in segs])
        if len(init) > cfg.k_max:  # keep the largest segments as the initial components
            order = np.argsort([-len(s) for s in segs], kind="stable")[:cfg.k_max]
            init = init[np.sort(order)]
        fit = vbgmm.fit(pts, cfg.k_max, init=init, prior=cfg.vb_prior, max_iter=cfg.vb_max_iter,
                        tol=cfg.vb_tol)
        means, covs, counts = vbgmm.merge_close(fit.means, fit.covs, fit.counts, cfg.merge_dist)
        keep = counts >= cfg.min_points
        means, covs, counts = means[keep], covs[keep], counts[keep]
        d = means - self.origin
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        means = means + cfg.surface_offset * d
        return [Feature(m, c, float(n)) for m, c, n in zip(means, covs, counts)]

    # ---------------------------------------------------------------- tracks
    def _new_filter(self, z: np.ndarray) -> KalmanTrack | ParticleTrack:
        cfg = self.cfg
        if cfg.filter == "jpdaf":
            return KalmanTrack(z, cfg.init_pos_std, cfg.init_vel_std)
        return ParticleTrack(z, cfg.init_pos_std, cfg.init_vel_std, cfg.n_particles, self.rng)

    def _visibility(self, ranges: np.ndarray, pos: np.ndarray) -> tuple[bool, float]:
        """(in the field of view, occluded fraction) of a predicted position: the fraction of
        the beams across a person's width (``person_radius``) at its bearing that end well
        before it (or are missing)."""
        d = pos - self.origin
        rho = float(np.hypot(*d))
        phi = float(np.arctan2(d[1], d[0]))
        mid = self.angles[len(self.angles) // 2]
        phi = mid + float(np.angle(np.exp(1j * (phi - mid))))
        margin = self.cfg.person_radius / max(rho, 0.1)
        if rho >= self.bg.range_max or not (self._ang_lo + margin <= phi <= self._ang_hi - margin):
            return False, 1.0
        half = max(margin, 0.5 * abs(self.angles[1] - self.angles[0]))
        near = np.abs(np.angle(np.exp(1j * (self.angles - phi)))) <= half
        r = ranges[near]
        if len(r) == 0:
            return True, 0.0
        short = np.isnan(r) | (r < rho - self.cfg.occlusion_margin)
        return True, float(short.mean())

    def update(self, t: float, ranges: np.ndarray) -> list[Track]:
        """Process one scan taken at time t (s); returns the current tracks."""
        cfg = self.cfg
        r = check_ranges(ranges, len(self.angles))
        t = float(t)
        if not np.isfinite(t):
            raise InputError(f"the scan time must be finite, got {t}")
        if self._t is not None and t < self._t:
            raise InputError(f"scan times must not decrease: {t} after {self._t}")
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        feats = self.features(r)
        self.last_features = feats
        Z = np.array([f.mean for f in feats]).reshape(-1, 2)
        M = len(Z)

        F, Q = cv_model(dt, cfg.q)
        pd = np.empty(len(self._tracks))
        in_view = np.empty(len(self._tracks), dtype=bool)
        for k, s in enumerate(self._tracks):
            if dt > 0:
                s.filt.predict(F, Q)
            s.age += 1
            in_view[k], frac = self._visibility(r, s.filt.mean[:2])
            pd[k] = cfg.p_d_hidden + (cfg.p_d - cfg.p_d_hidden) * (1.0 - frac)
        g = np.array([s.filt.likelihoods(Z, self.R, cfg.gate) for s in self._tracks])
        beta = joint_association(g.reshape(len(self._tracks), M), pd, cfg.clutter)
        for k, s in enumerate(self._tracks):
            s.filt.update(Z, beta[k], self.R)
            if beta[k, :M].sum() > 0.5:
                s.hits += 1
                s.missed = 0
                s.unseen = 0.0
            else:
                s.missed += 1
                s.unseen += dt
            s.out = not in_view[k] and s.missed > 0
            s.out_time = s.out_time + dt if s.out else 0.0

        # count, then confirmation and deletion
        self.n_estimate = self.count.update(
            M, [pd[k] for k, s in enumerate(self._tracks) if s.confirmed])
        self._manage(dt)
        explained = beta[:, :M].sum(axis=0)  # (M,) probability that some track owns feature i
        confirmed = [s.filt.mean[:2] for s in self._tracks if s.confirmed]
        for i in np.nonzero(explained < 0.3)[0]:
            if confirmed and min(np.hypot(*(Z[i] - c)) for c in confirmed) < cfg.spawn_min_dist:
                continue
            self._tracks.append(_State(self._next_id, self._new_filter(Z[i])))
            self._next_id += 1
        return self.tracks

    def _manage(self, dt: float) -> None:
        cfg = self.cfg
        n_conf = sum(s.confirmed for s in self._tracks)
        for s in self._tracks:
            if not s.confirmed and s.missed == 0 and s.hits >= cfg.confirm_hits and (
                    self.n_estimate > n_conf or s.hits >= cfg.confirm_hits_hard):
                s.confirmed = True
                n_conf += 1
        # coalescence: a track that sits on an older one for a while is a duplicate
        for k, s in enumerate(self._tracks):
            near = any(np.hypot(*(s.filt.mean[:2] - o.filt.mean[:2])) < cfg.coalesce_dist
                       for o in self._tracks[:k])
            s.close_time = s.close_time + dt if near else 0.0
        keep = []
        for s in self._tracks:
            pos_std = float(np.sqrt(max(np.linalg.eigvalsh(s.filt.cov[:2, :2]).max(), 0.0)))
            if not s.confirmed:
                drop = s.missed > cfg.tentative_max_missed or s.close_time > 0
            else:
                drop = ((s.unseen >= cfg.delete_after and self.n_estimate < n_conf)
                        or s.unseen >= cfg.delete_after_hard
                        or (s.out and s.out_time >= cfg.delete_after_out)
                        or pos_std > cfg.max_pos_std
                        or s.close_time >= cfg.coalesce_time)
            if drop and s.confirmed:
                n_conf -= 1
            if not drop:
                keep.append(s)
        self._tracks = keep

    # ---------------------------------------------------------------- outputs
    @property
    def tracks(self) -> list[Track]:
        return [Track(s.id, s.filt.mean.copy(), s.filt.cov.copy(), s.confirmed, s.age, s.missed)
                for s in self._tracks]

    def _trend(self, track_id: int, d: float) -> float:
        """The track's distance now, from a line fitted to its last ``trend_s`` of them."""
        t = self._t if self._t is not None else 0.0
        hist = [h for h in self._dist.get(track_id, []) if t - h[0] < self.cfg.trend_s]
        hist.append((t, d))
        self._dist[track_id] = hist
        if len(hist) < 3 or self.cfg.trend_s <= 0:
            return d
        ts, ds = np.array(hist).T
        a, b = np.polyfit(ts - t, ds, 1)
        return float(b)

    def closest(self, point_xy: np.ndarray) -> tuple[int, np.ndarray, np.ndarray] | None:
        """(id, xy, 2x2 covariance) of the confirmed track nearest point_xy, with hysteresis:
        the previous choice is kept unless another track is nearer by ``hysteresis``."""
        p = np.asarray(point_xy, dtype=float).reshape(-1)
        if p.shape[0] < 2 or not np.all(np.isfinite(p[:2])):
            raise InputError(f"point_xy must be a finite (x, y), got {point_xy!r}")
        conf = [s for s in self._tracks if s.confirmed]
        if not conf:
            new = None
        else:
            d = np.array([self._trend(s.id, float(np.hypot(*(s.filt.mean[:2] - p[:2]))))
                          for s in conf])
            self._dist = {s.id: self._dist[s.id] for s in conf}
            best = int(np.argmin(d))
            cur = [k for k, s in enumerate(conf) if s.id == self._closest]
            if cur and best != cur[0]:
                nearer = d[best] < d[cur[0]] - self.cfg.hysteresis
                self._nearer = self._nearer + 1 if nearer else 0
                if self._nearer < self.cfg.switch_scans:
                    best = cur[0]
            new = conf[best]
        if new is None or new.id != self._closest:
            self._nearer = 0
        new_id = None if new is None else new.id
        if new_id != self._closest:
            self.switches.append((self._t if self._t is not None else 0.0, self._closest,
                                  new_id))
            self._closest = new_id
        if new is None:
            return None
        return new.id, new.filt.mean[:2].copy(), new.filt.cov[:2, :2].copy()
