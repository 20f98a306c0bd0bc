"""The generated estimator: EKF against a numpy reference step for step, NEES consistency over
Monte Carlo runs, recovery of the laser-tracing plane from a wrong guess, gating, missing
measurements, reset to the prior, and the velocity-level contour frame on a known circle and
a known straight edge."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SPECS, wrist_free
from scipy import stats

import itascc
from itascc.errors import InputError

DT = 0.002



def compile_variant(tmp_path, text: str, name: str = "variant"):
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "ur5.urdf").write_text((SPECS / "robots" / "ur5.urdf").read_text())
    p = tmp_path / f"{name}.yaml"
    p.write_text(text)
    return itascc.load(itascc.compile(p, tmp_path / "gen").path)


@pytest.fixture(scope="module")
def moving_plane(tmp_path_factory):
    """laser_tracing with a plane that drifts: h_u constant velocity, tilts random walks."""
    text = (SPECS / "laser_tracing.yaml").read_text()
    text = text.replace("task: laser_tracing", "task: laser_tracing_cv").replace(
        """  plane_pose:                # real plane = modelled plane * Tz(h) Rx(alpha) Ry(beta)
    coords: [h_u, alpha_u, beta_u]
    model: constant
    sigma0: [0.02, 0.05, 0.05]""",
        """  plane_height:
    coords: [h_u]
    model: constant_velocity
    sigma0: [0.02]
    process_noise: [0.01]
  plane_tilt:
    coords: [alpha_u, beta_u]
    model: constant
    sigma0: [0.05, 0.05]
    process_noise: [0.002, 0.002]
    reset_after: 0.2""")
    assert "plane_height" in text
    return compile_variant(tmp_path_factory.mktemp("cv"), text, "laser_tracing_cv")


def circle_q(task, k, radius=0.15, period=4.0):
    """A joint path that sweeps the laser spot around (observability of the tilts)."""
    t = k * DT
    q = task.q_nominal.copy()
    q[0] += radius * np.sin(2 * np.pi * t / period)
    q[1] += 0.5 * radius * np.cos(2 * np.pi * t / period)
    q[2] -= 0.5 * radius * np.cos(2 * np.pi * t / period)
    return q


class ReferenceEKF:
    """The same filter in numpy, on the task's compiled h and H_u."""

    def __init__(self, task):
        mf = task.manifest
        self.task = task
        self.groups = mf["uncertainty"]
        self.nu = task.dims["n_u"]
        self.vel = []
        for g in self.groups:
            for _ in g["coords"]:
                self.vel.append(g["model"] == "constant_velocity")
        self.iv = {i: self.nu + k for k, i in enumerate(np.flatnonzero(self.vel))}
        self.nx = self.nu + len(self.iv)
        self.qn = np.concatenate([g["process_noise"] for g in self.groups])
        self.x = np.zeros(self.nx)
        self.x[:self.nu] = np.concatenate([g["mean0"] for g in self.groups])
        s0 = np.concatenate([g["sigma0"] for g in self.groups])
        self.P = np.diag(np.r_[s0, s0[list(self.iv)]] ** 2)
        self.R = np.array([z["sigma"] for z in mf["measurements"]]) ** 2
        self.gate = np.array([z["gate"] for z in mf["measurements"]])
        self.t = None

    def step(self, q, z, t):
        dt = 0.0 if self.t is None else t - self.t
        self.t = t
        F, Q = np.eye(self.nx), np.zeros((self.nx, self.nx))
        for i in range(self.nu):
            q2 = self.qn[i] ** 2
            if i in self.iv:
                v = self.iv[i]
                F[i, v] = dt
                Q[i, i], Q[i, v], Q[v, i], Q[v, v] = q2 * dt**3 / 3, q2 * dt**2 / 2, \
                    q2 * dt**2 / 2, q2 * dt
            else:
                Q[i, i] = q2 * dt
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q
        u = self.x[:self.nu]
        zh = self.task.measurements(q, u)
        H = np.zeros((len(zh), self.nx))
        H[:, :self.nu] = self.task.measurement_jacobian(q, u)
        rows = []
        self.gated = []
        self.innov = z - zh
        for i in range(len(z)):
            if np.isnan(z[i]):
                continue
            s = H[i] @ self.P @ H[i] + self.R[i]
            if (z[i] - zh[i]) ** 2 <= self.gate[i] ** 2 * s:
                rows.append(i)
            else:
                self.gated.append(i)
        self.nis = 0.0
        if rows:
            Hm, Rm = H[rows], np.diag(self.R[rows])
            S = Hm @ self.P @ Hm.T + Rm
            nu = z[rows] - zh[rows]
            self.nis = float(nu @ np.linalg.solve(S, nu))
            K = self.P @ Hm.T @ np.linalg.inv(S)
            self.x = self.x + K @ (z[rows] - zh[rows])
            IKH = np.eye(self.nx) - K @ Hm
            self.P = IKH @ self.P @ IKH.T + K @ Rm @ K.T
        return rows


@pytest.mark.parametrize("which", ["laser_tracing", "cv"])
def test_generated_ekf_matches_numpy(tasks, moving_plane, which):
    t = tasks["laser_tracing"] if which == "laser_tracing" else moving_plane
    ctrl = t.controller("pinv")
    ref = ReferenceEKF(t)
    rng = np.random.default_rng(5)
    truth = t.chi_u0 + np.array([0.01, 0.02, -0.015])
    ctrl.reset(circle_q(t, 0))
    ctrl.set_estimation(True)
    gated = 0
    for k in range(400):
        q = circle_q(t, k)
        z = t.measurements(q, truth) + 0.0005 * rng.standard_normal(1)
        if k % 7 == 3:
            z[:] = np.nan  # missing now and then
        if k in (200, 201):
            z += 0.05  # a spike: gated
        ctrl.step(q, z, k * DT)
        ref.step(q, z, k * DT)
        e = ctrl.estimate()
        nu = t.dims["n_u"]
        np.testing.assert_allclose(e["chi_u"], ref.x[:nu], rtol=0, atol=1e-9)
        np.testing.assert_allclose(e["chi_u_dot"][list(ref.iv)], ref.x[nu:], rtol=0, atol=1e-9)
        np.testing.assert_allclose(e["P"], ref.P, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(e["innovation"], ref.innov, rtol=0, atol=1e-9)
        assert e["nis"] == pytest.approx(ref.nis, rel=1e-6, abs=1e-12)
        assert [i for i, u in enumerate(e["used"]) if u == 2] == ref.gated
        gated += len(ref.gated)
    assert gated == 2


def test_plane_recovered_from_a_wrong_guess(tasks):
    """The plane 3 cm higher and tilted by 0.04 and -0.03 rad from the model: laser distances
    along the sweep recover it."""
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    truth = np.array([0.03, 0.04, -0.03])
    rng = np.random.default_rng(1)
    ctrl.reset(circle_q(t, 0))
    for k in range(2000):
        q = circle_q(t, k)
        z = t.measurements(q, truth) + 0.0005 * rng.standard_normal(1)
        ctrl.step(q, z, k * DT)
    e = ctrl.estimate()
    np.testing.assert_allclose(e["chi_u"], truth, atol=2e-3)
    assert np.all(np.sqrt(np.diag(e["P"])) < 5e-3)


def test_nees_is_chi_square_consistent(tasks):
    """Monte Carlo: truth drawn from the prior, noisy laser distances. At fixed instants the
    NEES averaged over the independent runs lies in its two-sided 99 % chi-square interval
    (N runs: N * mean NEES ~ chi2(n N))."""
    t = tasks["laser_tracing"]
    sigma0 = np.array(t.manifest["uncertainty"][0]["sigma0"])
    runs, steps, n = 40, 250, 3
    check = (25, 100, 249)
    rng = np.random.default_rng(2)
    nees = {k: [] for k in check}
    ctrl = t.controller("pinv")
    for _ in range(runs):
        truth = t.chi_u0 + sigma0 * rng.standard_normal(n)
        ctrl.reset(circle_q(t, 0))
        for k in range(steps):
            q = circle_q(t, 5 * k)
            z = t.measurements(q, truth) + 0.0005 * rng.standard_normal(1)
            ctrl.step(q, z, 5 * k * DT)
            if k in nees:
                e = ctrl.estimate()
                err = e["chi_u"] - truth
                nees[k].append(err @ np.linalg.solve(e["P"], err))
    lo, hi = stats.chi2.ppf([0.005, 0.995], df=n * runs) / runs
    for k, v in nees.items():
        assert lo < np.mean(v) < hi, (k, np.mean(v), lo, hi)


def test_a_spike_is_gated_and_absence_is_no_row(tasks):
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    ctrl.reset(circle_q(t, 0))
    truth = t.chi_u0
    for k in range(200):
        q = circle_q(t, k)
        ctrl.step(q, t.measurements(q, truth), k * DT)
    before = ctrl.estimate()
    q = circle_q(t, 200)
    ctrl.step(q, t.measurements(q, truth) + 0.05, 200 * DT)  # 100 sigma
    e = ctrl.estimate()
    assert e["used"] == [2] and e["gated_names"] == ["laser_distance"]
    np.testing.assert_array_equal(e["chi_u"], before["chi_u"])
    ctrl.step(q, [np.nan], 201 * DT)
    e = ctrl.estimate()
    assert e["used"] == [0] and e["n_used"] == 0 and np.isnan(e["innovation"][0])
    np.testing.assert_array_equal(e["chi_u"], before["chi_u"])
    ctrl.step(q, t.measurements(q, truth), 202 * DT)
    e = ctrl.estimate()
    assert e["used"] == [1] and e["S"].shape == (1, 1)
    assert e["nis"] == pytest.approx(e["innovation"][0] ** 2 / e["S"][0, 0])


def test_constant_velocity_group_and_reset_after(moving_plane):
    """The plane rises at 1 cm/s: the rate is estimated; with the laser gone for longer than
    reset_after, the tilt group returns to its prior (its rate-free value), the height does not
    (no reset_after on it)."""
    t = moving_plane
    ctrl = t.controller("pinv")
    ctrl.reset(circle_q(t, 0))
    rng = np.random.default_rng(4)
    for k in range(1500):
        truth = np.array([0.01 * k * DT, 0.01, 0.0])
        q = circle_q(t, k)
        ctrl.step(q, t.measurements(q, truth) + 0.0005 * rng.standard_normal(1), k * DT)
    e = ctrl.estimate()
    assert e["chi_u_dot"][0] == pytest.approx(0.01, abs=2e-3)
    assert e["chi_u"][0] == pytest.approx(0.01 * 1499 * DT, abs=2e-3)
    assert e["resets"] == 0
    for k in range(1500, 1700):
        ctrl.step(circle_q(t, k), [np.nan], k * DT)
    e = ctrl.estimate()
    assert e["resets"] == 1
    np.testing.assert_array_equal(e["chi_u"][1:], [0.0, 0.0])  # mean0 of the tilt group
    assert e["P"][1, 1] == pytest.approx(0.05 ** 2, rel=1e-3)  # plus a little process noise
    assert e["chi_u"][0] > 0.02  # the height keeps going on its rate


# ----------------------------------------------------------------------------- the contour


def contact_data(task, ctrl, shape, R, K):
    """z1 (force) and z2 (tangent angle) of the probe against the true contour ``shape``,
    from the controller's own frame state (the robots are integrated kinematically)."""
    d = ctrl.diagnostics()
    e = ctrl.estimate()
    f, u = d["chi_f"], e["chi_u"]
    x, y, a = e["p"]
    s_a, y_a, th_a = f[task.index("chi_f", "s_a")], f[task.index("chi_f", "y_a")], \
        f[task.index("chi_f", "theta_a")]
    y_u, th_u = u[task.index("chi_u", "y_u")], u[task.index("chi_u", "theta_u")]
    # f1 (real) = state * Tx(s_a) Ty(y_u) Rz(theta_u); probe centre = f1 * Ty(y_a)
    x += s_a * np.cos(a)
    y += s_a * np.sin(a)
    x -= y_u * np.sin(a)
    y += y_u * np.cos(a)
    a += th_u
    px, py = x - y_a * np.sin(a), y + y_a * np.cos(a)
    heading = a + th_a
    dist, normal = shape(px, py)  # signed distance outside the material, outward normal
    tangent = np.arctan2(-normal[0], normal[1])  # the frame whose y axis is the normal
    force = K * max(R - dist, 0.0)
    ang = (heading - tangent + np.pi) % (2 * np.pi) - np.pi
    return np.array([force, ang, np.nan, np.nan, np.nan, np.nan])


def circle(cx, cy, rho):
    def shape(px, py):
        v = np.array([px - cx, py - cy])
        r = np.linalg.norm(v)
        return r - rho, v / r
    return shape


def line(y0, slope_angle):
    n = np.array([np.sin(slope_angle), -np.cos(slope_angle)])  # outward: below the edge

    def shape(px, py):
        return float(n @ (np.array([px, py]) - np.array([0.0, y0]))), n
    return shape


@pytest.mark.parametrize("case", ["circle", "line"])
def test_contour_frame_reproduces_a_known_contour(tasks, case):
    t = tasks["contour_following"]
    R, K = 0.01, 5000.0
    rho = 0.08
    if case == "circle":  # tangent at the start point (0, -0.1), material inside
        shape = circle(0.0, -0.1 + rho, rho)
    else:  # a straight edge 2 mm off and turned by 0.05 rad from the modelled start
        shape = line(-0.098, -0.05)
    ctrl = wrist_free(t.controller("pinv"))
    ctrl.set_gain("y3", 8.0)
    q = t.q_nominal.copy()
    ctrl.reset(q)
    z = np.full(6, np.nan)
    arc = []
    for k in range(5000):
        qd = ctrl.step(q, z, k * DT)
        q = q + DT * qd
        z = contact_data(t, ctrl, shape, R, K)
        arc.append(ctrl.estimate()["s_total"][0])
    c = ctrl.contour()
    s, x, y = c["s"], c["x"], c["y"]
    # y2 = s_dot = 1 cm/s is the probe's slide along the tangent; on a circle of radius rho the
    # contact point (the frame origin) is y_a = R - 6 mm nearer the centre than the probe
    # centre, so it advances at s_dot rho / (rho + y_a); on a straight edge at s_dot
    rate = (arc[-1] - arc[-1000]) / (999 * DT)
    expected_rate = 0.01 * rho / (rho + R - 0.006) if case == "circle" else 0.01
    assert rate == pytest.approx(expected_rate, rel=2e-3)
    late = s > 0.02
    dist = np.array([shape(px, py)[0] for px, py in zip(x[late], y[late])])
    # the trail is the contact point: on the true contour (within the estimate's accuracy)
    assert np.sqrt(np.mean(dist ** 2)) < 1e-3, np.sqrt(np.mean(dist ** 2))
    z1 = contact_data(t, ctrl, shape, R, K)[0]
    assert z1 == pytest.approx(30.0, abs=3.0)  # the force setpoint is held
    k = c["curvature"][late]
    k = k[np.isfinite(k)]
    expected = -1.0 / rho if case == "circle" else 0.0
    assert np.median(k) == pytest.approx(expected, abs=1.5)


def test_external_estimate_weighs_by_its_own_covariance(tasks):
    """z4, z5 come from the people tracker with its covariance each cycle: a confident
    tracker moves the person estimate further than an unsure one."""
    t = tasks["contour_following"]
    ix = t.index("chi_u", "x_p")
    moved = {}
    for sigma in (0.01, 1.0):
        ctrl = t.controller("pinv")
        ctrl.set_measurement_sigma("z4", sigma)
        ctrl.set_measurement_sigma("z5", sigma)
        z = np.full(6, np.nan)
        z[3], z[4] = t.chi_u0[ix] + 0.3, t.chi_u0[ix + 1]
        ctrl.step(t.q_nominal, z, 0.0)
        e = ctrl.estimate()
        assert e["used_names"] == ["z4", "z5"]
        moved[sigma] = e["chi_u"][ix] - t.chi_u0[ix]
    prior = next(g for g in t.manifest["uncertainty"] if g["name"] == "person")["sigma0"][0] ** 2
    assert moved[0.01] == pytest.approx(0.3 * prior / (prior + 0.01 ** 2), rel=1e-9)
    assert moved[1.0] == pytest.approx(0.3 * prior / (prior + 1.0), rel=1e-9)
    with pytest.raises(itascc.InputError, match="no measurement named 'z9'"):
        ctrl.set_measurement_sigma("z9", 1.0)


def test_front_plane_returns_to_zero_without_the_laser(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ih = t.index("chi_u", "h_u")
    q = t.q_nominal
    z = np.full(6, np.nan)
    z6 = t.measurements(q, t.chi_u0)[5]
    for k in range(50):  # the laser says the plane is 2 mm off
        z[5] = z6 - 0.002
        ctrl.step(q, z, k * DT)
    assert abs(ctrl.estimate()["chi_u"][ih]) > 1e-3
    z[5] = np.nan
    for k in range(50, 50 + int(0.6 / DT)):
        ctrl.step(q, z, k * DT)
    e = ctrl.estimate()
    assert e["resets"] >= 1 and e["chi_u"][ih] == 0.0


def test_switching_the_estimator_off_and_on_does_not_jump(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ix = t.index("chi_u", "x_p")
    z = np.full(6, np.nan)
    z[3], z[4] = t.chi_u0[ix] + 0.02, t.chi_u0[ix + 1]
    for k in range(100):  # the person walks at 1 m/s ... as the tracker says
        z[3] += 1.0 * DT
        ctrl.step(t.q_nominal, z, k * DT)
    ctrl.set_estimation(False)
    before = ctrl.estimate()
    for k in range(100, 1100):  # two seconds off
        ctrl.step(t.q_nominal, np.full(6, np.nan), k * DT)
    ctrl.set_estimation(True)
    ctrl.step(t.q_nominal, np.full(6, np.nan), 1100 * DT)
    after = ctrl.estimate()
    assert abs(after["chi_u"][ix] - before["chi_u"][ix]) < 1e-9  # no 2 s of prediction at once
    assert after["P"][ix, ix] == pytest.approx(before["P"][ix, ix], rel=1e-9)


def test_task_without_uncertainty_or_measurements(tmp_path):
    text = (SPECS / "laser_tracing.yaml").read_text()
    text = text.replace("task: laser_tracing", "task: no_uncertainty")
    text = text[:text.index("uncertainty:")] + text[text.index("loops:"):]
    for m in ("      - {tz: h_u}\n", "      - {rx: alpha_u}\n", "      - {ry: beta_u}\n"):
        text = text.replace(m, "")
    text = text[:text.index("measurements:")]
    t = compile_variant(tmp_path, text, "no_uncertainty")
    assert t.dims["n_u"] == 0 and t.dims["n_z"] == 0
    ctrl = t.controller("pinv")
    qd = ctrl.step(t.q_nominal, [], 0.0)
    assert np.all(np.isfinite(qd)) and ctrl.estimate()["P"].shape == (0, 0)


def test_contour_trail_going_back(tasks):
    t = tasks["contour_following"]
    ctrl = wrist_free(t.controller("pinv"))
    q = t.q_nominal.copy()
    for rate, n in ((0.01, 400), (-0.01, 400)):
        ctrl.set_target("y2", rate)
        for k in range(n):
            q = q + DT * ctrl.step(q, np.full(6, np.nan), k * DT)
    c = ctrl.contour()
    assert len(c["s"]) > 10 and c["s"].max() > c["s"][-1] + 0.003  # it went back
    assert np.all(np.abs(c["curvature"][np.isfinite(c["curvature"])]) < 1.0)  # a straight edge


def test_absorbed_coordinates_are_used_nowhere_else(tmp_path):
    text = (SPECS / "contour_following.yaml").read_text()
    bad = text.replace("      - {euler_zxy: [theta_d, phi_d, psi_d]}",
                       "      - {euler_zxy: [theta_d, phi_d, psi_d]}\n      - {rz: theta_u}")
    p = tmp_path / "bad.yaml"
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "ur5.urdf").write_text((SPECS / "robots" / "ur5.urdf").read_text())
    p.write_text(bad)
    with pytest.raises(itascc.SpecError, match="'theta_u' is absorbed into the contour state"):
        itascc.parse_spec(p)
    p.write_text(text.replace("  y4: theta_a ", "  y4: theta_a + theta_u "))
    with pytest.raises(itascc.SpecError, match="outputs.y4: 'theta_u' is absorbed"):
        itascc.parse_spec(p)


def test_a_jump_is_reacquired_not_read_as_a_velocity(tasks):
    """The closest person switches: z4 jumps by 1.5 m. After regain_after gated cycles the
    estimate takes the new position, and the person's rate is not the jump over 50 ms."""
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ix = t.index("chi_u", "x_p")
    z = np.full(6, np.nan)
    x0 = t.chi_u0[ix]
    for k in range(200):
        z[3], z[4] = x0, 0.0
        ctrl.step(t.q_nominal, z, k * DT)
    for k in range(200, 300):
        z[3], z[4] = x0 + 1.5, 0.0
        ctrl.step(t.q_nominal, z, k * DT)
    e = ctrl.estimate()
    assert e["chi_u"][ix] == pytest.approx(x0 + 1.5, abs=0.05)
    assert abs(e["chi_u_dot"][ix]) < 0.5


def test_curvature_feedforward_removes_the_tangent_lag(tasks):
    """On a circle of radius 8 cm, without feed-forward the tangent turns at s_dot / rho =
    0.12 rad/s ahead of the estimate and y4 lags; with the circle's curvature fed forward
    (set_curvature) the contour frame turns with it and the lag is gone."""
    t = tasks["contour_following"]
    R, K, rho = 0.01, 5000.0, 0.08
    shape = circle(0.0, -0.1 + rho, rho)
    lag = {}
    for kappa in (None, -1.0 / rho):
        ctrl = wrist_free(t.controller("pinv"))
        ctrl.set_gain("y3", 8.0)
        q = t.q_nominal.copy()
        ctrl.reset(q)
        ctrl.set_curvature(kappa)
        z = np.full(6, np.nan)
        ang, force = [], []
        for k in range(4000):
            qd = ctrl.step(q, z, k * DT)
            q = q + DT * qd
            z = contact_data(t, ctrl, shape, R, K)
            ang.append(z[1])
            force.append(z[0])
        late = slice(2000, None)
        lag[kappa] = (np.sqrt(np.mean(np.square(ang[late]))), np.mean(force[late]))
        e = ctrl.estimate()
        if kappa is not None:
            assert e["curvature"][0] == kappa
            # the rotation coordinate's rate is kappa times the slide rate (the cycle before's)
            i = t.index("chi_u", "theta_u")
            assert e["chi_u_dot"][i] == pytest.approx(kappa * e["s_rate"][0], rel=1e-5)
            # with the turn anticipated, B also carries the rotation's effect on s_a (f2 sits
            # y_a off the rotation axis): the contact point itself slides at y2's 1 cm/s
            # (without, the corrections after the fact leave it at s_dot rho / (rho + y_a))
            assert e["s_rate"][0] == pytest.approx(0.01, rel=1e-3)
    (off, f_off), (on, f_on) = lag[None], lag[-1.0 / rho]
    assert off > 0.01  # a visible lag without (rad)
    assert on < 0.25 * off, (on, off)
    assert abs(f_on - 30.0) <= abs(f_off - 30.0) + 0.5


def test_set_curvature_checks_its_input(tasks):
    ctrl = tasks["contour_following"].controller("pinv")
    with pytest.raises(InputError, match="expected 1 value"):
        ctrl.set_curvature([1.0, 2.0])
    ctrl.set_curvature(float("nan"))  # off
    assert np.isnan(ctrl.estimate()["curvature"][0])
    ctrl.set_curvature(None)
    laser = tasks["laser_tracing"].controller("pinv")  # no contour
    laser.set_curvature([])
    with pytest.raises(InputError, match="expected 0 value"):
        laser.set_curvature(1.0)
