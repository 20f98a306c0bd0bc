"""The generated control law: the prioritised weighted damped least-squares kernel against
numpy, the QP levels against OSQP's Python interface, setpoint profiles, run-time settings,
and closed kinematic loops on the paper's task."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from conftest import hierarchy, wrist_free

import itascc

DT = 0.002
NO_Z = None


def kernel(tasks):
    return tasks["laser_tracing"].module.solve_levels


def wpinv(A, b, w, wq):
    """min ||W^1/2 (A x - b)||, then min x' W_q x: through the scaled system and lstsq."""
    sw, sq = np.sqrt(w), 1.0 / np.sqrt(wq)
    As = sw[:, None] * A * sq[None, :]
    xs = np.linalg.lstsq(As, sw * b, rcond=None)[0]
    return sq * xs


def null(A, wq):
    """W_q-orthogonal projector onto the null space of A (in the original coordinates)."""
    sq = 1.0 / np.sqrt(wq)
    As = A * sq[None, :]
    P = np.eye(A.shape[1]) - np.linalg.pinv(As) @ As
    return sq[:, None] * P / sq[None, :]


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(11)


# ----------------------------------------------------------------------------- the kernel


def test_single_level_is_the_pseudoinverse(tasks, rng):
    f = kernel(tasks)
    for m, n in ((4, 7), (7, 7), (9, 4)):
        A, b = rng.standard_normal((m, n)), rng.standard_normal(m)
        x = f(A, b, np.zeros(m, np.int32), np.ones(m), np.ones(n), 0.0, 0.0)
        np.testing.assert_allclose(x, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-12)


def test_weights(tasks, rng):
    f = kernel(tasks)
    for m, n in ((3, 6), (8, 5)):
        A, b = rng.standard_normal((m, n)), rng.standard_normal(m)
        w, wq = rng.uniform(0.1, 5, m), rng.uniform(0.1, 5, n)
        x = f(A, b, np.zeros(m, np.int32), w, wq, 0.0, 0.0)
        np.testing.assert_allclose(x, wpinv(A, b, w, wq), atol=1e-11)


@pytest.fixture(scope="module")
def one_arm(tmp_path_factory):
    """The N-arm task with one arm: its first level (the 6-D pose) square on its 6 joints."""
    from itascc.bench_tasks import write_n_arm

    spec = write_n_arm(1, tmp_path_factory.mktemp("one_arm") / "spec")
    return itascc.load(itascc.compile(spec, tmp_path_factory.mktemp("one_arm_out")).path)


@pytest.mark.parametrize("which", ["one_arm", "laser_tracing"])
def test_square_levels_at_the_tasks_block_size(tasks, one_arm, rng, which):
    """A square first level of the task's block size (6 joints): in the one-arm task, whose
    own first level is square, the level solver compiled at that size with its loops
    unrolled (levels_fixed.c); in the laser task (5 rows at its first level, no such kernel
    compiled), levels.c's. Weighted, below a second level left with no freedom, and near a
    singularity (damped, by the QR instead), it gives what the reference and the any-size
    solver give."""
    task = one_arm if which == "one_arm" else tasks["laser_tracing"]
    n = max(len(b["joints"]) for b in task.manifest["structure"]["blocks"])
    assert n == 6
    cfg = (task.path / f"{task.manifest['task']}_config.h").read_text()
    assert f"#define NOM_FIRST_SQUARE {int(which == 'one_arm')}" in cfg
    f = task.module.solve_levels
    lam, eps = 0.1, 0.02
    def conditioned():  # singular values in [0.5, 2]: above eps, scaled or not
        U, _, Vt = np.linalg.svd(rng.standard_normal((n, n)))
        return U @ np.diag(rng.uniform(0.5, 2.0, n)) @ Vt

    for _ in range(20):
        A, b = conditioned(), rng.standard_normal(n)
        w, wq = rng.uniform(0.1, 5, n), rng.uniform(0.1, 5, n)
        x = f(A, b, np.zeros(n, np.int32), w, wq, lam, eps)
        np.testing.assert_allclose(x, wpinv(A, b, w, wq), rtol=0, atol=1e-10)
        A2 = rng.standard_normal((3, n))  # the level below: no freedom left, no change
        x2 = f(np.vstack([A, A2]), np.r_[b, rng.standard_normal(3)],
               np.r_[np.zeros(n), np.ones(3)].astype(np.int32), np.r_[w, np.ones(3)], wq, lam,
               eps)
        np.testing.assert_allclose(x2, x, rtol=0, atol=1e-12)
    # at 7 joints (not the block size) the same problem, padded with a joint no row uses
    A, b = conditioned(), rng.standard_normal(n)
    x7 = f(np.c_[A, np.zeros(n)], b, np.zeros(n, np.int32), np.ones(n), np.ones(n + 1), lam, eps)
    np.testing.assert_allclose(f(A, b, np.zeros(n, np.int32), np.ones(n), np.ones(n), lam, eps),
                               x7[:n], rtol=0, atol=1e-12)
    assert x7[n] == 0.0
    # near a singularity the square level is damped: sigma / (sigma^2 + lambda^2)
    U, _, Vt = np.linalg.svd(rng.standard_normal((n, n)))
    s = np.array([2.0, 1.5, 1.0, 0.7, 0.4, 0.005])
    A = U @ np.diag(s) @ Vt
    b = rng.standard_normal(n)
    lam2 = lam**2 * (1 - (s[-1] / eps) ** 2)
    ref = Vt.T @ ((s / (s**2 + lam2)) * (U.T @ b))
    x = f(A, b, np.zeros(n, np.int32), np.ones(n), np.ones(n), lam, eps)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-9)


def test_rank_deficient_gives_the_minimum_norm_solution(tasks, rng):
    f = kernel(tasks)
    A = rng.standard_normal((3, 6))
    A = np.vstack([A, A[0] + A[1]])  # rank 3 with 4 rows
    b = rng.standard_normal(4)
    x = f(A, b, np.zeros(4, np.int32), np.ones(4), np.ones(6), 0.0, 0.0)
    np.testing.assert_allclose(x, np.linalg.pinv(A) @ b, atol=1e-11)


def test_rank_deficient_tall_and_square_levels_with_no_damping(tasks, rng):
    """With eps 0 (no damping) a rank-deficient level, square, wide or with more rows than joints,
    is left to the rank-revealing QR (the Cholesky paths refuse it): the minimum-norm
    least-squares solution, also as the last level in the null space of a first."""
    f = kernel(tasks)
    for m, n in ((6, 6), (9, 5), (4, 6)) * 10:  # rounding decides a Cholesky's last pivot
        k = min(m, n) - 1
        A = rng.standard_normal((m, k)) @ rng.standard_normal((k, n))  # rank min(m, n) - 1
        b = rng.standard_normal(m)
        x = f(A, b, np.zeros(m, np.int32), np.ones(m), np.ones(n), 0.0, 0.0)
        np.testing.assert_allclose(x, np.linalg.pinv(A) @ b, atol=1e-9)
    n = 8
    A1 = rng.standard_normal((3, n))
    N = np.linalg.svd(A1)[2][3:].T  # an orthonormal basis of A1's null space (5 columns)
    A2 = rng.standard_normal((7, 4)) @ rng.standard_normal((4, 5)) @ N.T  # rank 4 there
    b1, b2 = rng.standard_normal(3), rng.standard_normal(7)
    x = f(np.vstack([A1, A2]), np.r_[b1, b2], np.r_[np.zeros(3), np.ones(7)].astype(np.int32),
          np.ones(10), np.ones(n), 0.0, 0.0)
    x1 = np.linalg.pinv(A1) @ b1
    np.testing.assert_allclose(x, x1 + N @ (np.linalg.pinv(A2 @ N) @ (b2 - A2 @ x1)), atol=1e-9)


def test_two_levels_is_equation_22(tasks, rng):
    f = kernel(tasks)
    n = 8
    A1, b1 = rng.standard_normal((3, n)), rng.standard_normal(3)
    A2, b2 = rng.standard_normal((6, n)), rng.standard_normal(6)
    w1, w2, wq = np.ones(3), rng.uniform(0.5, 2, 6), rng.uniform(0.5, 2, n)
    x = f(np.vstack([A1, A2]), np.r_[b1, b2], np.r_[np.zeros(3), np.ones(6)].astype(np.int32),
          np.r_[w1, w2], wq, 0.0, 0.0)
    x1 = wpinv(A1, b1, w1, wq)
    N1 = null(A1, wq)
    # the secondary solved in the null space of the primary, in the joint metric W_q
    sq = 1.0 / np.sqrt(wq)
    As2 = np.sqrt(w2)[:, None] * (A2 @ N1) * sq[None, :]
    x2 = sq * np.linalg.lstsq(As2, np.sqrt(w2) * (b2 - A2 @ x1), rcond=1e-10)[0]
    np.testing.assert_allclose(x, x1 + N1 @ x2, atol=1e-10)
    np.testing.assert_allclose(A1 @ x, b1, atol=1e-12)  # the primary is met exactly


@pytest.mark.parametrize("sizes", [(3, 1, 2, 12), (6, 5, 12), (2, 1, 1, 1, 3), (4, 2, 3)])
def test_many_levels_against_a_level_by_level_reference(tasks, rng, sizes):
    """Several levels below the first, of few rows (the next null space then comes from the
    reflectors applied to Z from the right) and of more (from Q's columns), one of them rank
    deficient: each level optimal in the null space of the ones above."""
    f = kernel(tasks)
    n = 12
    lev = np.concatenate([np.full(k, i) for i, k in enumerate(sizes)]).astype(np.int32)
    A = rng.standard_normal((lev.size, n))
    if sizes[1] >= 2:
        A[sizes[0] + 1] = 2.0 * A[sizes[0]]  # the second level rank deficient
    b = rng.standard_normal(lev.size)
    w, wq = rng.uniform(0.5, 2, lev.size), rng.uniform(0.5, 2, n)
    x = f(A, b, lev, w, wq, 0.0, 0.0)
    np.testing.assert_allclose(x, hierarchy(A, b, lev, w, wq)[0], atol=1e-9)
    np.testing.assert_allclose(A[lev == 0] @ x, b[lev == 0], atol=1e-12)


@pytest.mark.parametrize("wq_spread", [0.0, 0.5])
def test_a_task_and_its_posture_at_the_tasks_block_size(tasks, rng, wq_spread):
    """A task and a joint-space posture below it at the laser task's block size (6 joints),
    in the laser task's own library: its 5 rows over the posture by the kernel compiled at
    that shape (levels_exact_nominal.c), 1 and 3 rows by levels.c's at run-time sizes. The
    level-by-level solution, with uniform joint weights and with spread ones."""
    f = kernel(tasks)
    n = tasks["laser_tracing"].dims["n_q"]
    for m in (1, 3, 5):
        A = np.vstack([rng.standard_normal((m, n)), np.eye(n)])
        lev = np.r_[np.zeros(m), np.ones(n)].astype(np.int32)
        w = np.r_[np.ones(m), np.full(n, 0.01)]
        wq = 1.0 + wq_spread * rng.uniform(-1.0, 1.0, n)
        b = rng.standard_normal(m + n)
        x = f(A, b, lev, w, wq, 0.1, 0.01)
        np.testing.assert_allclose(x, hierarchy(A, b, lev, w, wq)[0], atol=1e-10)


@pytest.mark.parametrize("case", ["wide", "tall", "square", "tall_small_rows"])
def test_rows_the_levels_above_span_are_rank_zero_without_damping(tasks, rng, case):
    """With eps 0 (no damping), a level whose rows the levels above already span projects to
    rounding noise: it is rank 0 and changes nothing, as the pivoted QR finds it; the Gram
    paths (Cholesky of G G' or G'G) must not solve the noise (a command of 1e15 did)."""
    f = kernel(tasks)
    n = 4 if case != "square" else 6
    if case == "wide":  # one row, then one, then a multiple of the first
        a = rng.standard_normal(n)
        A = np.vstack([a, rng.standard_normal(n), 2.0 * a])
        lev = np.array([0, 1, 2], np.int32)
    elif case == "tall":  # three rows, then two more rows of their span in the 1 left
        A0 = rng.standard_normal((3, n))
        A = np.vstack([A0, 2.0 * A0[0], A0[1] - A0[2]])
        lev = np.array([0, 0, 0, 1, 1], np.int32)
    elif case == "square":  # a square first level of rows at rounding's scale: numerically zero
        A = 1e-17 * rng.standard_normal((n, n))
        lev = np.zeros(n, np.int32)
    else:  # many rows each under the QR's floor, their column's norm above it (a review's case)
        n = 2
        A = np.vstack([[1.0, 0.0], *([[0.0, 5e-11]] * 16)])
        lev = np.r_[0, np.ones(16)].astype(np.int32)
    b = rng.standard_normal(lev.size)
    w, wq = np.ones(lev.size), np.ones(n)
    x = f(A, b, lev, w, wq, 0.0, 0.0)
    assert np.all(np.isfinite(x)) and np.abs(x).max() < 10.0
    top = lev < lev.max() if case != "square" else np.zeros(lev.size, bool)
    if top.any():  # the levels above alone give the same command
        np.testing.assert_allclose(x, f(A[top], b[top], lev[top], w[top], wq, 0.0, 0.0),
                                   atol=1e-12)
    else:
        np.testing.assert_array_equal(x, np.zeros(n))


def test_lower_levels_never_change_the_primary(tasks, rng):
    f = kernel(tasks)
    n = 12
    A = rng.standard_normal((22, n))
    b = rng.standard_normal(22)
    lev = np.r_[np.zeros(9), np.ones(8), 2 * np.ones(5)].astype(np.int32)
    x_all = f(A, b, lev, np.ones(22), np.ones(n), 0.0, 0.0)
    x_one = f(A[:9], b[:9], lev[:9], np.ones(9), np.ones(n), 0.0, 0.0)
    np.testing.assert_allclose(A[:9] @ x_all, A[:9] @ x_one, atol=1e-12)
    np.testing.assert_allclose(A[:9] @ x_all, b[:9], atol=1e-12)
    x_two = f(A[:17], b[:17], lev[:17], np.ones(17), np.ones(n), 0.0, 0.0)
    np.testing.assert_allclose(A[:17] @ x_all - b[:17], A[:17] @ x_two - b[:17], atol=1e-11)


def test_analytic_cases(tasks):
    f = kernel(tasks)
    # one row on three joints: the minimum-norm solution spreads it
    x = f(np.array([[1.0, 1.0, 0.0]]), np.array([2.0]), np.zeros(1, np.int32), np.ones(1),
          np.ones(3), 0.0, 0.0)
    np.testing.assert_allclose(x, [1.0, 1.0, 0.0], atol=1e-15)
    # joint weights: the heavy joint moves less (W_q = diag(1, 4): x = (4/5, 1/5) * 1)
    x = f(np.array([[1.0, 1.0]]), np.array([1.0]), np.zeros(1, np.int32), np.ones(1),
          np.array([1.0, 4.0]), 0.0, 0.0)
    np.testing.assert_allclose(x, [0.8, 0.2], atol=1e-15)
    # primary x0 + x1 = 1; secondary x0 = 5 can only act along (1, -1)
    x = f(np.array([[1.0, 1.0], [1.0, 0.0]]), np.array([1.0, 5.0]),
          np.array([0, 1], np.int32), np.ones(2), np.ones(2), 0.0, 0.0)
    np.testing.assert_allclose(x, [5.0, -4.0], atol=1e-14)


def test_damping_bounds_the_solution_near_singularity(tasks):
    f = kernel(tasks)
    lam, eps = 0.05, 0.02
    norms = []
    for s in (1e-1, 1e-3, 1e-6, 1e-9, 0.0):
        A = np.diag([1.0, s])
        x = f(A, np.array([0.0, 1.0]), np.zeros(2, np.int32), np.ones(2), np.ones(2), lam, eps)
        l2 = lam ** 2 * (1 - (s / eps) ** 2) if s < eps else 0.0
        expected = s / (s * s + l2) if s > 1e-10 else 0.0
        np.testing.assert_allclose(x[1], expected, rtol=1e-12, atol=1e-300)
        norms.append(np.linalg.norm(x))
    assert max(norms) <= 1.0 / (2 * lam) * 1.0001  # sigma / (sigma^2 + lambda^2) <= 1 / 2lambda


# ----------------------------------------------------------------------------- the controller


def closed_loop(task, ctrl, q0, seconds, *, chi_u=None, chi_u_dot=None, record=None):
    """Integrate qdot kinematically at 500 Hz; returns the q trajectory."""
    q = np.array(q0, dtype=float)
    ctrl.reset(q)
    if chi_u is not None:
        ctrl.set_uncertainty(chi_u, chi_u_dot)
    z = np.full(task.dims["n_z"], np.nan)
    u = np.array(task.chi_u0 if chi_u is None else chi_u, dtype=float)
    for k in range(int(round(seconds / DT))):
        t = k * DT
        if chi_u_dot is not None:
            ctrl.set_uncertainty(u, chi_u_dot)
        qd = ctrl.step(q, z, t)
        assert np.all(np.isfinite(qd))
        if record is not None:
            record(t, ctrl.diagnostics())
        q = q + DT * qd
        if chi_u_dot is not None:
            u = u + DT * np.asarray(chi_u_dot)
    return q


EQUALITY = ["y1", "y3", "y4", "y5", "y6", "y8", "y9", "y10"]


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_paper_task_reaches_its_setpoints(tasks, solver):
    """From a perturbed start, along a straight (known) contour: every equality output
    converges, the arc length advances at 1 cm/s."""
    t = tasks["contour_following"]
    ctrl = t.controller(solver)
    rng = np.random.default_rng(3)
    q0 = t.q_nominal + 0.03 * rng.standard_normal(12)
    wrist_free(ctrl)  # the test is about convergence, not robot 2's wrist-3 limit
    log = []
    arc = []
    closed_loop(t, ctrl, q0, 6.0, record=lambda tt, d: (log.append((tt, d["y"], d["y_d"])),
                                                       arc.append(ctrl.estimate()["s_total"][0])))
    d = ctrl.diagnostics()
    idx = [t.index("y", n) for n in EQUALITY]
    err0 = np.abs(log[0][1][idx] - log[0][2][idx])
    err = np.abs(d["y"][idx] - d["y_d"][idx])
    assert np.all(err < 0.02 * err0 + 1e-5), dict(zip(EQUALITY, err))
    assert d["status"] == 0
    # y2 = s_dot = 0.01 m/s: the contour frame advances 1 cm a second
    rate = np.diff(np.array(arc[-500:])) / DT
    np.testing.assert_allclose(rate, 0.01, atol=2e-4)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_inequality_is_met_and_then_never_violated(tasks, solver):
    """The closest person 3.62 m away: y7 >= 3.7 m is restored, then held while the person
    keeps walking towards robot 1 at 2 cm/s (the uncertainty rate feeds forward through B;
    robot 1 backs off 14 cm in all, well inside its reach)."""
    t = tasks["contour_following"]
    ctrl = t.controller(solver)
    ctrl.set_gain("y7", 4.0)
    u = t.chi_u0.copy()
    i_x = t.index("chi_u", "x_p")
    u[i_x] += 0.63  # person from x = -3.6 to -2.97: y7 = 3.62
    udot = np.zeros_like(u)
    udot[i_x] = 0.02
    i7 = t.index("y", "y7")
    y7 = []
    closed_loop(t, ctrl, t.q_nominal, 4.0, chi_u=u, chi_u_dot=udot,
                record=lambda tt, d: y7.append(d["y"][i7]))
    y7 = np.array(y7)
    assert y7[0] < 3.65
    assert ctrl.diagnostics()["status"] == 0
    met = np.argmax(y7 >= 3.7 - 1e-4)
    assert 0 < met < 2500, "the minimum distance was never restored"
    assert y7[met:].min() >= 3.7 - 2e-3, y7[met:].min()


def test_inequality_switches_with_hysteresis(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ctrl.reset(t.q_nominal)
    z = np.full(6, np.nan)
    i_x = t.index("chi_u", "x_p")
    u = t.chi_u0.copy()
    ctrl.step(t.q_nominal, z, 0.0)
    assert ctrl.diagnostics()["active_inequalities"] == []
    assert ctrl.diagnostics()["level_rows"][0] == 9  # 10 primary, y7 inactive
    u[i_x] += 0.7  # too close
    ctrl.set_uncertainty(u)
    ctrl.step(t.q_nominal, z, 0.0)
    d = ctrl.diagnostics()
    assert d["active_inequalities"] == ["y7"] and d["level_rows"][0] == 10
    u[i_x] -= 0.16  # y7 = 3.71: inside the 2 cm band, still active
    ctrl.set_uncertainty(u)
    ctrl.step(t.q_nominal, z, 0.0)
    assert ctrl.diagnostics()["active_inequalities"] == ["y7"]
    u[i_x] -= 0.02  # y7 = 3.73: beyond the band, released
    ctrl.set_uncertainty(u)
    ctrl.step(t.q_nominal, z, 0.0)
    assert ctrl.diagnostics()["active_inequalities"] == []


def test_secondary_level_does_not_disturb_the_primary(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    q = t.q_nominal + 0.05
    z = np.full(6, np.nan)
    ctrl.reset(q)
    qd_all = ctrl.step(q, z, 0.0)
    d = ctrl.diagnostics()
    prim = [i for i in range(10) if d["weight_used"][i] > 0]
    ctrl.set_weight("q", 0.0)
    qd_prim = ctrl.step(q, z, 0.0)
    A = d["A"]
    assert not np.allclose(qd_all, qd_prim)  # the secondary level does act
    np.testing.assert_allclose(A[prim] @ qd_all, A[prim] @ qd_prim, atol=1e-10)


def test_controller_pinv_matches_numpy(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ctrl.set_weight("y8", 0.3)
    ctrl.set_joint_weights(np.linspace(0.5, 2.0, 12))
    q = t.q_nominal + 0.02
    ctrl.reset(q)
    qd = ctrl.step(q, np.full(6, np.nan), 0.5)
    d = ctrl.diagnostics()
    assert not d["velocity_scaled"]
    A, b, w = d["A"], d["b"], d["weight_used"]
    wq = ctrl.joint_weights
    p = [i for i in range(22) if i < 10 and w[i] > 0]
    s = [i for i in range(10, 22)]
    x1 = wpinv(A[p], b[p], w[p], wq)
    N1 = null(A[p], wq)
    sq = 1.0 / np.sqrt(wq)
    As2 = np.sqrt(w[s])[:, None] * (A[s] @ N1) * sq[None, :]
    x2 = sq * np.linalg.lstsq(As2, np.sqrt(w[s]) * (b[s] - A[s] @ x1), rcond=1e-10)[0]
    np.testing.assert_allclose(qd, x1 + N1 @ x2, atol=1e-10)


def test_sigma_min_away_from_the_damping_is_the_svds(tasks):
    """Where the lower bound excludes damping, sigma_min is a diagnostic, estimated warm from
    the last cycle's vector: along a closed loop (the vector moves), each level's sigma_min
    within 1e-7 of the SVD of its scaled rows in the null space of the levels above."""
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ctrl.set_estimation(False)
    ctrl.set_joint_weights(np.linspace(0.5, 2.0, 12))
    lev = np.array([c["level_index"] for c in sorted(t.manifest["constraints"],
                                                     key=lambda c: c["row"])])
    q = t.q_nominal + 0.02
    ctrl.reset(q)
    sq = 1.0 / np.sqrt(ctrl.joint_weights)
    checked = 0
    for k in range(60):
        qd = ctrl.step(q, np.full(6, np.nan), 0.002 * k)
        d = ctrl.diagnostics()
        if k % 6 == 5:
            w = d["weight_used"]
            N = np.eye(12)
            for level in (0, 1):
                rows = (lev == level) & (w > 0)
                G = np.sqrt(w[rows])[:, None] * d["A"][rows] * sq[None, :] @ N
                sv = np.linalg.svd(G, compute_uv=False)
                sv = sv[sv > 1e-10 * sv[0]]
                assert d["level_rank"][level] == sv.size
                assert d["level_damping"][level] == 0.0
                assert d["level_sigma_min"][level] == pytest.approx(sv.min(), rel=1e-7)
                N = N @ np.linalg.svd(G)[2][sv.size:].T
            checked += 1
        q = q + 0.002 * qd
    assert checked == 10


def test_sigma_min_starts_from_the_vectors_extrapolated(tasks):
    """sigma_min's inverse iteration starts from the last two cycles' singular vectors
    extrapolated: along a smooth closed loop one step reaches its tolerance (from the last
    vector alone it took three), and the value stays the SVD's (the test above)."""
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    ctrl.set_estimation(False)
    q = t.q_nominal + 0.02
    ctrl.reset(q)
    its = []
    for k in range(80):
        qd = ctrl.step(q, np.full(6, np.nan), 0.002 * k)
        its.append(ctrl.diagnostics()["level_iterations"][0])
        q = q + 0.002 * qd
    assert np.mean(np.array(its[5:]) == 1) > 0.9, its


def test_qp_level_matches_osqp_python(tasks):
    """Level 1 of the paper task rebuilt from the diagnostics and solved by OSQP's Python
    interface with the same settings. OSQP's generated C has no polishing, so both are
    solutions to the solver's tolerance: they agree in the task space and in the objective
    (the joint-space directions the level leaves free are set only by the 1e-6
    regularisation, so they are not compared)."""
    t = tasks["contour_following"]
    ctrl = t.controller("qp")
    u = t.chi_u0.copy()
    u[t.index("chi_u", "x_p")] += 0.7  # y7 bound in play
    q = t.q_nominal + 0.02
    ctrl.reset(q)
    ctrl.set_uncertainty(u)
    ctrl.set_weight("q", 0.0)  # compare the first level alone
    ctrl.set_gain("y7", 5.0)  # back off at 0.7 m/s: more than the equalities alone give
    qd = ctrl.step(q, np.full(6, np.nan), 0.0)
    d = ctrl.diagnostics()
    assert d["qp_status_text"][0] == "solved"
    A, b, w, y = d["A"], d["b"], d["weight_used"], d["y"]
    eq = [i for i in range(10) if i != 6 and w[i] > 0]
    reg = t.manifest["control"]["qp_regularization"]
    P = A[eq].T @ np.diag(w[eq]) @ A[eq] + reg * np.diag(ctrl.joint_weights)
    qv = -A[eq].T @ (w[eq] * b[eq])
    i7 = t.index("y", "y7")
    lo7 = 5.0 * (3.7 - y[i7])
    vlo = np.maximum(-ctrl.v_max, 5.0 * (ctrl.q_lower - q))
    vhi = np.minimum(ctrl.v_max, 5.0 * (ctrl.q_upper - q))
    Acon = np.vstack([A[[i7]], np.eye(12)])
    eps = t.manifest["control"]["qp_eps"]
    s = osqp.OSQP()
    s.setup(P=sp.csc_matrix(np.triu(P)), q=qv, A=sp.csc_matrix(Acon), l=np.r_[lo7, vlo],
            u=np.r_[np.inf, vhi], verbose=False, eps_abs=eps, eps_rel=eps, polishing=False,
            max_iter=t.manifest["control"]["qp_max_iter"], adaptive_rho_interval=25,
            check_termination=5)
    r = s.solve(raise_error=False)
    assert r.info.status == "solved"
    np.testing.assert_allclose(A[eq] @ qd, A[eq] @ r.x, atol=50 * eps)
    np.testing.assert_allclose(A[i7] @ qd, lo7, atol=50 * eps)  # y7's bound is the active one
    np.testing.assert_allclose(A[i7] @ r.x, lo7, atol=50 * eps)

    def cost(x):
        return 0.5 * x @ P @ x + qv @ x

    assert cost(qd) == pytest.approx(cost(r.x), rel=1e-4, abs=1e-7)


def test_qp_respects_joint_position_limits(tasks):
    t = tasks["laser_tracing"]
    ctrl = t.controller("qp")
    q = t.q_nominal.copy()
    lo, hi = q - 0.01, q + 0.01
    ctrl.set_joint_limits(lower=lo, upper=hi)
    ctrl.set_target("spot_x", 0.2)  # a big move
    ctrl.reset(q)
    for k in range(400):
        qd = ctrl.step(q, np.full(1, np.nan), k * DT)
        q = q + DT * qd
        assert np.all(q <= hi + 1e-6) and np.all(q >= lo - 1e-6)
    assert np.min(np.minimum(hi - q, q - lo)) < 1e-3  # some joint ran up against a limit


def test_qp_failure_is_a_status_and_a_safe_command(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("qp")
    u = t.chi_u0.copy()
    u[t.index("chi_u", "x_p")] += 2.0  # the person 2.25 m away: y7 >= 3.7 needs 1.45 m/s
    ctrl.set_uncertainty(u)
    ctrl.set_joint_limits(velocity=0.05)  # ... that the joints cannot give
    ctrl.set_gain("y7", 10.0)
    qd = ctrl.step(t.q_nominal, np.full(6, np.nan), 0.0)
    d = ctrl.diagnostics()
    assert d["status_text"] == "solver failed: safe command"
    assert "infeasible" in d["qp_status_text"][0]
    np.testing.assert_array_equal(qd, np.zeros(12))


def test_velocity_limits_scale_the_pinv_command(tasks):
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    ctrl.set_joint_limits(velocity=0.01)
    ctrl.set_target("spot_x", 0.3)
    qd = ctrl.step(t.q_nominal, [np.nan], 0.0)
    d = ctrl.diagnostics()
    assert d["velocity_scaled"] and np.max(np.abs(qd)) == pytest.approx(0.01)


def test_bounded_near_a_singular_configuration(tasks):
    """Straighten the UR5's elbow under a downward beam (the arm points up; the laser
    distance can no longer change): the smallest singular value goes to zero, damping takes
    over, qdot stays bounded."""
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    ctrl.set_joint_limits(velocity=1e9)  # no scaling: the damping alone must bound qdot
    ctrl.set_weight("q", 0.0)
    lam = t.manifest["control"]["damping"]
    seen = []
    for e in (0.3, 1e-2, 1e-4, 1e-7, 0.0):
        q = np.array([0.0, -np.pi / 2, e, -e, -np.pi / 2, 0.0])  # elbow angle e
        ctrl.reset(q)
        ctrl.set_target("distance", t.outputs(q, t.chi_u0)[2] - 0.1)
        qd = ctrl.step(q, [np.nan], 0.0)
        d = ctrl.diagnostics()
        assert np.all(np.isfinite(qd))
        seen.append((d["level_sigma_min"][0], d["level_damping"][0], np.linalg.norm(qd)))
        seen[-1] += (d["level_rank"][0],)
    sig = [s[0] for s in seen]
    assert sig[3] < 1e-6 < sig[0] and sig[0] > sig[1] > sig[2] > sig[3]
    assert seen[2][1] > 0.9 * lam and seen[3][1] > 0.9 * lam  # fully damped near it
    assert seen[0][1] == 0.0  # and not at all away from it
    assert seen[-1][3] == 4  # at it, the lost direction is left alone: rank 4 of 5
    b_max = np.abs(ctrl.diagnostics()["b"]).max()
    assert max(s[2] for s in seen) < 10 * b_max / (2 * lam)


def test_setpoint_profiles_in_c(tasks):
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    z = [np.nan]
    i = t.index("y", "spot_x")
    cases = [({"kind": "ramp", "params": [0.1, 0.02, 0, 0]}, 1.5, 0.1 + 0.03, 0.02),
             ({"kind": "sine", "params": [0.0, 0.05, 0.5, 0.2]}, 0.7,
              0.05 * np.sin(np.pi * 0.7 + 0.2), 0.05 * np.pi * np.cos(np.pi * 0.7 + 0.2)),
             ({"kind": "table", "table": [[0, 0.0], [1, 0.1], [3, -0.1]]}, 2.0, 0.0, -0.1),
             ({"kind": "table", "table": [[0, 0.0], [1, 0.1], [3, -0.1]]}, 5.0, -0.1, 0.0),
             (0.04, 9.0, 0.04, 0.0)]
    for prof, tt, v, dv in cases:
        ctrl.set_target("spot_x", prof)
        ctrl.step(t.q_nominal, z, tt)
        d = ctrl.diagnostics()
        assert d["y_d"][i] == pytest.approx(v, abs=1e-14)
        assert d["ydot_d"][i] == pytest.approx(dv, abs=1e-14)
        gain = t.manifest["constraints"][0]["gain"]
        assert d["b"][i] == pytest.approx(dv + gain * (v - d["y"][i]), abs=1e-14)


def test_spec_profiles_reach_the_manifest(tmp_path):
    from conftest import SPECS

    text = (SPECS / "laser_tracing.yaml").read_text().replace(
        "{output: spot_x, equal: 0.0, gain: 2.0}",
        "{output: spot_x, equal: {sine: {amplitude: 0.05, frequency: 0.2}}, gain: 2.0}").replace(
        "{output: spot_y, equal: 0.0, gain: 2.0}",
        "{output: spot_y, equal: {table: [[0, 0], [2, 0.1]]}, gain: 2.0}")
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "ur5.urdf").write_text((SPECS / "robots" / "ur5.urdf").read_text())
    p = tmp_path / "lt.yaml"
    p.write_text(text)
    from itascc.codegen import manifest_of
    from itascc.compiler import analyse

    m = manifest_of(analyse(p), "x", "-O2")
    assert m["constraints"][0]["profile"] == {"kind": "sine", "params": [0.0, 0.05, 0.2, 0.0],
                                              "table": []}
    assert m["constraints"][1]["profile"]["table"] == [[0.0, 0.0], [2.0, 0.1]]
    q_rows = [c for c in m["constraints"] if c["output"].startswith("q.")]
    assert q_rows[0]["profile"]["params"][0] == pytest.approx(0.0)  # nominal shoulder_pan


def test_runtime_settings(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    z = np.full(6, np.nan)
    for name in ("y7", "y8", "y9", "y10"):  # the paper's experiment 2
        ctrl.set_weight(name, 0.0)
    ctrl.step(t.q_nominal, z, 0.0)
    assert ctrl.diagnostics()["level_rows"] == [6, 12]
    ctrl.set_gain("y3", 8.0)
    ctrl.step(t.q_nominal, z, 0.0)
    d = ctrl.diagnostics()
    i3 = t.index("y", "y3")
    assert d["b"][i3] == pytest.approx(8.0 * (0.006 - d["y"][i3]))
    ctrl.set_damping(0.1, 0.05)
    ctrl.set_weight("q.robot1", 1.0)  # one robot's nominal-position rows
    assert ctrl.rows("q.robot1") == list(range(10, 16))
    ctrl.step(t.q_nominal, z, 0.0)
    w = ctrl.diagnostics()["weight_used"]
    np.testing.assert_array_equal(w[10:16], 1.0)
    np.testing.assert_array_equal(w[16:22], 0.01)
    with pytest.raises(itascc.InputError, match="no constrained output named 'y11'"):
        ctrl.set_weight("y11", 1.0)
    with pytest.raises(itascc.InputError, match="expected a finite number >= 0"):
        ctrl.set_gain("y3", -1.0)
    with pytest.raises(itascc.InputError, match="unknown solver 'lu'"):
        t.controller("lu")


def test_step_input_errors(tasks):
    t = tasks["contour_following"]
    ctrl = t.controller("pinv")
    q = t.q_nominal
    with pytest.raises(itascc.InputError, match=r"q: expected shape \(12,\)"):
        ctrl.step(q[:5], np.full(6, np.nan), 0.0)
    with pytest.raises(itascc.InputError, match=r"z: expected shape \(6,\), got \(5,\)"):
        ctrl.step(q, np.zeros(5), 0.0)
    with pytest.raises(itascc.InputError, match=r"z\[2\] is not finite \(inf\): use NaN"):
        ctrl.step(q, np.array([0, 0, np.inf, 0, 0, 0.0]), 0.0)
    with pytest.raises(itascc.InputError, match="t is not finite"):
        ctrl.step(q, np.full(6, np.nan), np.nan)
    with pytest.raises(itascc.InputError, match="q\\[1\\] is not finite"):
        ctrl.step(np.r_[0.0, np.nan, np.zeros(10)], np.full(6, np.nan), 0.0)
    qd = ctrl.step(q, np.full(6, np.nan), 0.0)  # and it still works
    assert np.all(np.isfinite(qd))


def test_unclosable_loops_give_the_safe_command(tasks):
    t = tasks["laser_tracing"]
    ctrl = t.controller("pinv")
    ctrl.set_uncertainty([0.0, np.pi / 2, 0.0])  # plane parallel to the beam
    qd = ctrl.step(t.q_nominal, [np.nan], 0.0)
    assert ctrl.diagnostics()["status_text"] == "loops not closed: safe command"
    np.testing.assert_array_equal(qd, np.zeros(6))
