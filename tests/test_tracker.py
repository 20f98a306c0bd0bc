"""The laser-scanner people tracker: VB mixture, JPDA probabilities, background model,
occlusions, person count, the two filters, and a MuJoCo scan sequence."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from itascc.errors import InputError
from itascc.tracker import BackgroundModel, PeopleTracker, TrackerConfig, vbgmm
from itascc.tracker.count import PersonCount
from itascc.tracker.jpdaf import joint_association

ANGLES = np.pi + (np.arange(181) / 180 - 0.5) * np.pi  # the cell's scanner: 181 beams, 180 deg
ORIGIN = np.array([-0.66, 0.0])
WALL = 6.0
RATE = 25.0
WORKPIECE = np.array([0.5, 0.0])


def synth_scan(persons: list[np.ndarray], rng: np.random.Generator,
               sigma: float = 0.01) -> np.ndarray:
    """Ranges of the beams to the nearest leg (two circles r = 0.07 at +-0.1 m in y of each
    person) or to a round wall at 6 m, with Gaussian noise."""
    d = np.c_[np.cos(ANGLES), np.sin(ANGLES)]
    r = np.full(len(ANGLES), WALL)
    for p in persons:
        for dy in (-0.1, 0.1):
            c = np.asarray(p, dtype=float) + [0.0, dy] - ORIGIN
            b = d @ c
            disc = b * b - (c @ c - 0.07 ** 2)
            t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
            r = np.minimum(r, np.where(t > 0, t, np.inf))
    return r + sigma * rng.standard_normal(len(r))


def background(rng: np.random.Generator) -> BackgroundModel:
    return BackgroundModel.learn(np.array([synth_scan([], rng) for _ in range(10)]), 8.0)


def walker(t: float) -> np.ndarray:
    return np.array([-3.0 + 0.3 * np.sin(0.5 * t), -1.0 + 0.8 * t])


def run_tracker(filt: str, paths, duration: float, seed: int = 0, hide=None):
    """Track synthetic scans; returns the tracker and per-scan (t, tracks, truths)."""
    rng = np.random.default_rng(seed)
    bg = background(rng)
    trk = PeopleTracker(ANGLES, tuple(ORIGIN), bg, TrackerConfig(filter=filt),
                        np.random.default_rng(seed))
    log = []
    for k in range(int(duration * RATE)):
        t = k / RATE
        truth = [p(t) for p in paths if p(t) is not None]
        visible = [x for i, x in enumerate(truth) if not (hide and hide(t, i))]
        tracks = trk.update(t, synth_scan(visible, rng))
        trk.closest(WORKPIECE)
        log.append((t, tracks, truth))
    return trk, log


# ------------------------------------------------------------------ VB mixture
@pytest.mark.parametrize("centers", [[(0, 0)], [(0, 0), (2, 0)],
                                     [(0, 0), (2, 0), (0, 2), (2, 2.5)]])
def test_vb_mixture_finds_the_clusters(centers):
    rng = np.random.default_rng(3)
    C = np.array(centers, dtype=float)
    X = np.vstack([c + 0.1 * rng.standard_normal((30, 2)) for c in C])
    fit = vbgmm.fit(X, k_max=8, seed=0)
    assert len(fit.means) == len(C)
    assert np.allclose(np.sort(fit.counts), 30, atol=1.0)
    for c in C:
        assert np.min(np.linalg.norm(fit.means - c, axis=1)) < 0.05


def test_vb_mixture_does_not_split_one_blob():
    rng = np.random.default_rng(4)
    X = rng.standard_normal((80, 2)) * [0.15, 0.08] + [1.0, -2.0]
    for seed in range(3):
        fit = vbgmm.fit(X, k_max=8, seed=seed)
        assert len(fit.means) == 1
        assert np.allclose(fit.means[0], X.mean(axis=0), atol=1e-3)
        assert np.allclose(fit.covs[0], np.cov(X.T), atol=0.01)


def test_vb_mixture_keeps_two_legs_as_one_person():
    rng = np.random.default_rng(5)
    legs = [np.array([-3.0, y]) + 0.03 * rng.standard_normal((5, 2)) for y in (-0.1, 0.1)]
    X = np.vstack(legs)
    fit = vbgmm.fit(X, k_max=8, init=np.array([-3.0, -0.1, -3.0, 0.1]).reshape(2, 2))
    means, _, counts = vbgmm.merge_close(fit.means, fit.covs, fit.counts, 0.35)
    assert len(means) == 1 and counts[0] == pytest.approx(10.0)


def test_vb_mixture_rejects_bad_points():
    with pytest.raises(InputError):
        vbgmm.fit(np.zeros((5, 3)))
    with pytest.raises(InputError):
        vbgmm.fit(np.array([[0.0, np.nan]]))
    assert len(vbgmm.fit(np.zeros((0, 2))).means) == 0


# ------------------------------------------------------------------ JPDA
def test_jpda_probabilities_by_hand():
    """Two tracks, two features, all gated: the seven feasible joint events by hand."""
    g = np.array([[2.0, 0.5],  # track 1: g_11, g_21
                  [1.0, 3.0]])  # track 2: g_12, g_22
    pd, lam, pg = 0.8, 0.1, 0.99
    a = pd / lam  # an assigned pair contributes P_D g / lambda
    u = 1 - pd * pg  # an undetected track contributes 1 - P_D P_G
    # events as (feature of track 1, feature of track 2), 0 = none
    w = {}
    for e1, e2 in itertools.product(range(3), range(3)):
        if e1 and e1 == e2:
            continue
        f1 = a * g[0, e1 - 1] if e1 else u
        f2 = a * g[1, e2 - 1] if e2 else u
        w[(e1, e2)] = f1 * f2
    assert len(w) == 7
    tot = sum(w.values())
    beta = joint_association(g, pd, lam, pg)
    for j in range(2):
        for i in range(3):  # 0 = none, stored in the last column
            want = sum(v for e, v in w.items() if e[j] == i) / tot
            col = 2 if i == 0 else i - 1
            assert beta[j, col] == pytest.approx(want, rel=1e-12)
    assert np.allclose(beta.sum(axis=1), 1.0)


def test_jpda_respects_the_gate_and_per_track_detection():
    g = np.array([[1.0, 0.0], [0.0, 2.0]])  # each track gates only its own feature
    beta = joint_association(g, np.array([0.9, 0.02]), 0.05)
    assert beta[0, 1] == 0.0 and beta[1, 0] == 0.0
    # independent tracks: track 1 detected with P_D g / lambda against 1 - P_D
    assert beta[0, 0] == pytest.approx(18 / (18 + 0.1))
    assert beta[1, 1] == pytest.approx(0.8 / (0.8 + 0.98))


def test_jpda_clusters_match_brute_force():
    """Random gated cases: the clustered enumeration equals the sum over all assignments."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        T, M = rng.integers(1, 5), rng.integers(0, 5)
        g = rng.random((T, M)) * (rng.random((T, M)) < 0.5)
        pd, lam, pg = rng.uniform(0.1, 0.95, T), 0.3, 0.97
        ref = np.zeros((T, M + 1))
        for ev in itertools.product(range(M + 1), repeat=T):  # M = no feature
            used = [i for i in ev if i < M]
            if len(used) != len(set(used)) or any(i < M and g[j, i] == 0
                                                   for j, i in enumerate(ev)):
                continue
            w = np.prod([pd[j] * g[j, i] / lam if i < M else 1 - pd[j] * pg
                         for j, i in enumerate(ev)])
            ref[np.arange(T), list(ev)] += w
        ref /= ref[0].sum()
        assert np.allclose(joint_association(g, pd, lam, pg), ref)


# ------------------------------------------------------------------ background
def test_background_selects_the_person_not_the_wall():
    rng = np.random.default_rng(1)
    bg = background(rng)
    person = np.array([-2.5, 0.2])
    r = synth_scan([person], rng)
    sel = bg.select(r, 0.9)
    hit = r < WALL - 0.5
    assert hit.sum() >= 6
    assert np.array_equal(sel, hit)
    pts = ORIGIN + r[sel, None] * np.c_[np.cos(ANGLES[sel]), np.sin(ANGLES[sel])]
    assert np.all(np.linalg.norm(pts - person, axis=1) < 0.2)


def test_background_threshold_and_missing_beams():
    rng = np.random.default_rng(2)
    bg = background(rng)
    r = synth_scan([], rng)
    r[10] = WALL - 0.08  # ambiguous: a few sigma in front of the wall
    r[20] = np.nan  # a missing beam
    r[30] = 1.0  # clearly in front
    post = bg.posterior(r)
    assert 0.05 < post[10] < 0.999
    for p_ud in (0.5, 0.9, 0.99, 0.999):
        assert np.array_equal(bg.select(r, p_ud), post >= p_ud)
    assert bg.select(r, 0.01)[10] and not bg.select(r, 0.9999)[10]
    assert not bg.select(r, 0.01)[20] and bg.select(r, 0.95)[30]
    assert np.sum(bg.select(r, 0.9)) == 1
    with pytest.raises(InputError):
        bg.select(r[:-1])
    with pytest.raises(InputError):
        bg.select(r, p_ud=1.5)


def test_tracker_rejects_bad_input():
    rng = np.random.default_rng(0)
    bg = background(rng)
    with pytest.raises(InputError):
        PeopleTracker(ANGLES, (0, 0), bg, TrackerConfig(filter="kalman"))
    with pytest.raises(InputError):
        PeopleTracker(ANGLES[:-1], (0, 0), bg)
    trk = PeopleTracker(ANGLES, tuple(ORIGIN), bg)
    with pytest.raises(InputError):
        trk.update(0.0, np.zeros((2, 181)))
    with pytest.raises(InputError):
        trk.update(0.0, -np.ones(181))
    trk.update(1.0, synth_scan([], rng))
    with pytest.raises(InputError):
        trk.update(0.5, synth_scan([], rng))
    r = synth_scan([np.array([-3.0, 0.0])], rng)
    r[:90] = np.nan  # half the beams missing: no error, the rest is used
    trk.update(1.04, r)
    with pytest.raises(InputError):
        trk.closest([np.nan, 0.0])


# ------------------------------------------------------------------ filters
@pytest.mark.parametrize("filt", ["jpdaf", "sjpdaf"])
def test_track_survives_an_occlusion(filt):
    """The walker disappears for 0.5 s (1.5 s to 2.0 s) and keeps its track id."""
    trk, log = run_tracker(filt, [walker], 3.5, hide=lambda t, i: 1.5 <= t < 2.0)
    ids = {t: [tr.id for tr in tracks if tr.confirmed] for t, tracks, _ in log}
    before = ids[log[int(1.4 * RATE)][0]]
    assert len(before) == 1
    for t, tracks, truth in log[int(0.5 * RATE):]:
        conf = [tr for tr in tracks if tr.confirmed]
        assert [tr.id for tr in conf] == before, t
        err = np.hypot(*(conf[0].mean[:2] - truth[0]))
        assert err < (0.35 if 1.5 <= t < 2.1 else 0.1), (t, err)
    hidden = [tracks[0].cov[0, 0] for t, tracks, _ in log if 1.5 <= t < 2.0]
    assert all(b > a for a, b in zip(hidden, hidden[1:]))  # predicted only: grows


def test_sjpdaf_and_jpdaf_agree_on_a_walker():
    _, log_k = run_tracker("jpdaf", [walker], 3.0, seed=0)
    _, log_p = run_tracker("sjpdaf", [walker], 3.0, seed=0)
    diffs, errs = [], []
    for (t, tk, truth), (_, tp, _) in zip(log_k[10:], log_p[10:]):
        ck = [tr for tr in tk if tr.confirmed]
        cp = [tr for tr in tp if tr.confirmed]
        assert len(ck) == len(cp) == 1, t
        diffs.append(np.hypot(*(ck[0].mean[:2] - cp[0].mean[:2])))
        errs.append(np.hypot(*(cp[0].mean[:2] - truth[0])))
    assert np.mean(diffs) < 0.03 and max(diffs) < 0.1
    assert np.mean(errs) < 0.05
    assert np.hypot(*(ck[0].mean[2:] - cp[0].mean[2:])) < 0.3  # velocities too


# ------------------------------------------------------------------ count
def test_count_filter_follows_the_features():
    c = PersonCount()
    seq = [0] * 15 + [1] * 20 + [2] * 20 + [3] * 20 + [1] * 20 + [0] * 20
    est = [c.update(m) for m in seq]
    for k in (14, 34, 54, 74, 94, 114):
        assert est[k] == seq[k]
    # a track known to be occluded keeps the count when its feature is missing
    c = PersonCount()
    for _ in range(20):
        c.update(2, [0.9, 0.9])
    for _ in range(25):
        c.update(1, [0.9, 0.02])
    assert c.map == 2


def test_tracker_count_follows_people_entering_and_leaving():
    def a(t):
        return np.array([-2.5, -1.0 + 0.3 * t]) if t < 4.0 else None

    def b(t):
        return np.array([-4.0, 1.5 - 0.2 * t]) if t >= 1.5 else None

    trk, log = run_tracker("jpdaf", [a, b], 6.0)
    counts = {round(t, 2): (len([tr for tr in tracks if tr.confirmed]), len(truth))
              for t, tracks, truth in log}
    wrong = [t for t, (c, n) in counts.items() if c != n]
    # a person entering is confirmed within two scans; one vanishing in view is first taken
    # for an occlusion and dropped once the count has fallen (under a second)
    assert all(t <= 0.08 or 1.5 <= t <= 1.58 or 4.0 <= t < 5.0 for t in wrong), wrong
    assert trk.n_estimate == 1


def test_closest_person_and_switches():
    def near(t):
        return np.array([-1.5 - 0.5 * t, 1.0])  # walks away from the robot

    def far(t):
        return np.array([-3.0, -1.0])

    trk, log = run_tracker("jpdaf", [near, far], 4.0)
    ids = [tr.id for tr in log[-1][1] if tr.confirmed]
    assert len(ids) == 2
    # the walker is nearer until t = 3 s, then the standing person: one switch, no flicker
    (t0, none, first), (t1, old, new) = trk.switches
    assert none is None and t0 < 0.1 and old == first and new != first
    assert abs(t1 - 3.0) < 0.1
    cid, xy, cov = trk.closest(WORKPIECE)
    assert cid == new and np.hypot(*(xy - far(0.0))) < 0.1 and cov.shape == (2, 2)


# ------------------------------------------------------------------ MuJoCo
def test_mujoco_walker_is_tracked():
    from itascc.sim.paper import eval_tracker as ev

    path = ev.Path(((0, -2.0, -1.5), (2, -3.0, 0.0), (4, -2.5, 1.5)))
    cell = ev.Cell(1, seed=0)
    bg = cell.background(10)
    rec = cell.record(3.0, [path])
    assert all(len(y) == 1 for y in rec.truth)
    trk = PeopleTracker(cell.angles, tuple(cell.origin), bg, TrackerConfig(),
                        np.random.default_rng(0))
    errs = []
    for t, r, y in zip(rec.t, rec.ranges, rec.truth):
        trk.update(float(t), r)
        c = trk.closest(ev.WORKPIECE_XY)
        if t >= 0.2:
            assert c is not None
            errs.append(np.hypot(*(c[1] - y[0])))
    assert max(errs) < 0.15
    assert np.sqrt(np.mean(np.square(errs))) < 0.05
    assert len(trk.last_features) == 1
    m = ev.run(rec, cell, bg, "sjpdaf")
    assert m["closest_person_rms_error_m"] < 0.15 and m["id_switches"] == 0
