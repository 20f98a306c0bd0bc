"""The compile-time structure of the control problem (itascc/structure.py): independent blocks
of joints and rows found from the sparsity of A, and the generated solvers that use them. Each
is checked against the whole problem solved at once: the pinv levels against the dense kernel
on all rows and joints, the QP hierarchy against a level-by-level reference in Python (OSQP,
polished, on all joints at once), on N arms (N blocks) and on two arms holding one object (one
block coupling both robots, an inequality at level 2)."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

import itascc
from itascc.bench_tasks import write_n_arm
from itascc.structure import blocks, nominal_stack

ROOT = itascc.__file__.rsplit("/", 2)[0]


def test_blocks_of_patterns():
    # rows 0-1 on joints 0-2, row 2 on joints 3-4, row 3 on nothing, joint 5 unmoved
    st = blocks(((0, 0), (0, 1), (1, 2), (1, 1), (2, 3), (2, 4)), 4, 6)
    assert [(b.joints, b.rows) for b in st.blocks] == [((0, 1, 2), (0, 1)), ((3, 4), (2,))]
    assert st.free_rows == (3,)
    assert (st.max_joints, st.max_rows) == (3, 2)
    # one row coupling two groups makes them one block
    st = blocks(((0, 0), (1, 3), (2, 0), (2, 3)), 3, 4)
    assert [(b.joints, b.rows) for b in st.blocks] == [((0, 3), (0, 1, 2))]
    assert blocks((), 2, 3).blocks == () and blocks((), 2, 3).free_rows == (0, 1)


def test_nominal_stack_of_patterns():
    """The shape the pinv's levels met exactly take at the spec's own settings, for the
    kernel compiled at those sizes: the stacked levels' rows in play and the posture."""
    # one block, joints 0-4: rows 0-1 on all at level 0, row 2 on joints 0-1 at level 1,
    # rows 3-7 one joint each at level 2 (a posture), row 8 an inequality on all at level 0
    pat = tuple((i, j) for i in (0, 1, 8) for j in range(5)) + ((2, 0), (2, 1)) + tuple(
        (3 + j, j) for j in range(5))
    st = blocks(pat, 9, 5)
    levels = [0, 0, 1, 2, 2, 2, 2, 2, 0]
    play = [True] * 8 + [False]
    assert nominal_stack(st, pat, levels, play) == ((2, 1), True)
    assert nominal_stack(st, pat, levels, play[:8] + [True]) == ((3, 1), True)  # violated
    # a weight zero on the second level's row: one level above the posture
    assert nominal_stack(st, pat, levels, [True, True, False] + play[3:]) == ((2,), True)
    # the posture missing a joint: no posture, stacked with the rest (8 rows on 5 joints)
    assert nominal_stack(st, pat, levels, play[:7] + [False, False]) == ((), False)
    # without the posture the last level is stacked too
    assert nominal_stack(st, pat, [0, 0, 1, 2, 2, 2, 2, 2, 0],
                         [True, True, True, True, True] + [False] * 4) == ((2, 1, 2), False)
    assert nominal_stack(st, pat, [0, 0, 0, 1, 1, 1, 1, 1, 0], [True] * 9) == ((4,), True)
    # one level with rows, a first level filling the block, rows that leave the posture
    # nothing: not this path
    assert nominal_stack(st, pat, [0] * 9, play) == ((), False)
    assert nominal_stack(st, pat, [0] * 8 + [1], [True] * 9) == ((), False)
    assert nominal_stack(blocks((), 2, 3), (), [0, 1], [True, True]) == ((), False)
    pat3 = tuple((i, j) for i in range(3) for j in range(3)) + ((3, 0), (4, 1), (5, 2))
    assert nominal_stack(blocks(pat3, 6, 3), pat3, [0, 0, 1, 2, 2, 2], [True] * 6) == ((), False)


@pytest.mark.parametrize("spec, shape", [("contour_following", "{ 9 }/1"),
                                         ("two_arm_carry", "{ 6, 2 }/1"),
                                         ("panda_figure", "{ 5 }/1")])
def test_the_nominal_shape_in_the_configuration(spec, shape, tmp_path):
    """The configuration a task compiles with: the paper task's 9 primary rows (its
    inequality satisfied at the nominal configuration), two_arm_carry's 6 rows and its second
    level's 2 (the height bound violated there), each over a posture."""
    res = itascc.compile(f"{ROOT}/task_specs/{spec}.yaml", tmp_path, build=False)
    cfg = (res.path / f"{spec}_config.h").read_text()
    lm = cfg.split("#define EXACT_NOM_LM ")[1].split("\n")[0]
    post = cfg.split("#define EXACT_NOM_POSTURE ")[1].split("\n")[0]
    assert f"{lm}/{post}" == shape


def test_a_block_that_is_the_whole_problem(tmp_path):
    """BLK_WHOLE: one block with every row and joint in order is solved in place, without
    gathering it (the paper task); N arms are blocks to gather (test_pinv_blocks_equal_the_
    whole_problem checks both against the whole problem)."""
    def whole(spec, out):
        res = itascc.compile(spec, out, build=False)
        cfg = (res.path / f"{res.path.name}_config.h").read_text()
        return int(cfg.split("#define BLK_WHOLE ")[1].split("\n")[0])

    assert whole(f"{ROOT}/task_specs/contour_following.yaml", tmp_path / "a") == 1
    assert whole(write_n_arm(2, tmp_path / "spec2"), tmp_path / "b") == 0
    assert whole(write_n_arm(1, tmp_path / "spec1"), tmp_path / "c") == 1


@pytest.fixture(scope="module")
def n_arm(tmp_path_factory):
    spec = write_n_arm(3, tmp_path_factory.mktemp("n_arm") / "spec")
    res = itascc.compile(spec, tmp_path_factory.mktemp("n_arm_out"))
    return itascc.load(res.path)


@pytest.fixture(scope="module")
def carry(tmp_path_factory):
    res = itascc.compile(f"{ROOT}/task_specs/two_arm_carry.yaml",
                         tmp_path_factory.mktemp("carry_out"))
    return itascc.load(res.path)


def test_n_arm_task_has_one_block_per_arm(n_arm):
    st = n_arm.manifest["structure"]
    assert [b["joints"] for b in st["blocks"]] == [list(range(6 * i, 6 * i + 6)) for i in range(3)]
    for i, b in enumerate(st["blocks"]):  # its 6 pose rows and its 6 posture rows
        assert b["rows"] == list(range(6 * i, 6 * i + 6)) + list(range(18 + 6 * i, 24 + 6 * i))
    assert st["free_rows"] == []


def test_coupled_task_is_one_block(carry):
    st = carry.manifest["structure"]
    assert len(st["blocks"]) == 1 and st["blocks"][0]["joints"] == list(range(12))


def _moved(task, k=7):
    q = task.q_nominal + 0.1 * np.sin(np.arange(task.dims["n_q"]) + k)
    return q


@pytest.mark.parametrize("which", ["n_arm", "carry"])
def test_pinv_blocks_equal_the_whole_problem(which, request):
    """The blocks solved one by one give the dense kernel's answer on all rows and joints,
    and the level diagnostics sum over the blocks."""
    task = request.getfixturevalue(which)
    ctrl = task.controller("pinv")
    wq = np.linspace(0.5, 2.0, task.dims["n_q"])
    ctrl.set_joint_weights(wq)
    ctrl.set_joint_limits(velocity=1e9)  # no scaling
    q = _moved(task)
    ctrl.reset(q)
    qd = ctrl.step(q, None if task.dims["n_z"] == 0 else np.full(task.dims["n_z"], np.nan), 0.3)
    d = ctrl.diagnostics()
    lev = np.array([c["level_index"] for c in sorted(task.manifest["constraints"],
                                                     key=lambda c: c["row"])], np.int32)
    # rows switched off this cycle (inactive inequalities) carry weight 0
    lam, eps = task.manifest["control"]["damping"], task.manifest["control"]["sigma_threshold"]
    assert np.all(d["level_damping"] == 0.0)  # undamped: the blocks' damping cannot differ
    x = task.module.solve_levels(d["A"], d["b"], lev, d["weight_used"], wq, lam, eps)
    np.testing.assert_allclose(qd, x, atol=1e-11)
    A, b, w = d["A"], d["b"], d["weight_used"]
    for lv in range(task.manifest["levels"]):
        rows = (lev == lv) & (w > 0)
        assert d["level_rows"][lv] == rows.sum()
        e = A[rows] @ qd - b[rows]
        assert d["level_residual"][lv] == pytest.approx(np.sqrt(np.sum(w[rows] * e * e)),
                                                        rel=1e-9, abs=1e-12)
    assert d["level_rank"][0] == np.linalg.matrix_rank(A[(lev == 0) & (w > 0)])


def _osqp(P, qv, C, lo, hi):
    s = osqp.OSQP()
    s.setup(P=sp.csc_matrix(np.triu(P)), q=qv, A=sp.csc_matrix(C), l=lo, u=hi, verbose=False,
            eps_abs=1e-11, eps_rel=1e-11, polishing=True, max_iter=200000)
    r = s.solve(raise_error=False)
    assert r.info.status == "solved"
    return r.x


def qp_reference(task, ctrl, d, q):
    """The strict hierarchy of qp_levels.c level by level over all joints at once: level l
    minimises its weighted rows (plus the regularisation) holding the equality rows of the
    levels above at the values they reached, within the inequalities up to l and the joint
    velocity and position limits."""
    cons = sorted(task.manifest["constraints"], key=lambda c: c["row"])
    ctl = task.manifest["control"]
    A, b, w, y = d["A"], d["b"], d["weight_used"], d["y"]
    n = A.shape[1]
    kg = ctl["limit_gain"]
    vlo = np.maximum(-ctrl.v_max, kg * (ctrl.q_lower - q))
    vhi = np.minimum(ctrl.v_max, kg * (ctrl.q_upper - q))
    x = np.zeros(n)
    for lv in range(task.manifest["levels"]):
        obj = [c["row"] for c in cons if c["level_index"] == lv and c["kind"] != "inequality"
               and w[c["row"]] > 0]
        P = A[obj].T @ np.diag(w[obj]) @ A[obj] + ctl["qp_regularization"] * np.diag(
            ctrl.joint_weights)
        qv = -A[obj].T @ (w[obj] * b[obj])
        rows, lo, hi = [np.eye(n)], [vlo], [vhi]
        for c in cons:
            i = c["row"]
            if c["kind"] != "inequality" and c["level_index"] < lv and w[i] > 0:
                rows.append(A[[i]])
                lo.append([A[i] @ x])
                hi.append([A[i] @ x])
            elif c["kind"] == "inequality" and c["level_index"] <= lv:
                rows.append(A[[i]])
                lo.append([c["gain"] * (c["lower"] - y[i]) if c["lower"] is not None
                           else -np.inf])
                hi.append([c["gain"] * (c["upper"] - y[i]) if c["upper"] is not None
                           else np.inf])
        x = _osqp(P, qv, np.vstack(rows), np.concatenate(lo), np.concatenate(hi))
    return x


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    res = itascc.compile(f"{ROOT}/task_specs/panda_figure.yaml",
                         tmp_path_factory.mktemp("panda_out"))
    return itascc.load(res.path)


@pytest.mark.parametrize("which,velocity", [("paper", None), ("paper", 0.2), ("panda", None),
                                            ("panda", 0.1), ("carry", None)])
def test_qp_levels_below_the_first_in_the_null_space_of_the_held_rows(which, velocity, tasks,
                                                                       request):
    """A level below the first is solved over the null space of the rows the levels above
    hold, x = x_prev + N y (qp_level_null): over a closed loop the levels give the level-by-
    level reference at every checked cycle. Where that QP solves, its dual active set adds no
    held row: on the paper task (9 held rows on 12 joints) and the Panda (6 on 7) the second
    level takes fewer steps than it holds rows, also with the velocity limits binding (joints
    of the level above at their bounds: a degenerate start, more active rows than y has
    dimensions, which qp_dense leaves)."""
    task = tasks["contour_following"] if which == "paper" else request.getfixturevalue(which)
    ctrl = task.controller("qp")
    ctrl.set_estimation(False)
    if velocity is not None:
        ctrl.set_joint_limits(velocity=velocity)
    nz = task.dims["n_z"]
    q = _moved(task, 5)
    ctrl.reset(q)
    cons = task.manifest["constraints"]
    held = sum(1 for c in cons if c["level_index"] == 0 and c["kind"] != "inequality")
    steps = []
    for k in range(40):
        qd = ctrl.step(q, np.full(nz, np.nan) if nz else None, 0.002 * k)
        d = ctrl.diagnostics()
        assert all(st == "solved" for st in d["qp_status_text"])
        if k % 10 == 9:
            np.testing.assert_allclose(qd, qp_reference(task, ctrl, d, q), atol=1e-6)
        steps.append(d["qp_iterations"][1])
        q = q + 0.002 * qd
    if which != "carry":
        assert held >= task.dims["n_q"] - 3 and np.median(steps) < held


def test_a_level_solved_in_the_null_space_leaves_the_next_one_feasible(carry):
    """The second level of the carry, solved over the null space of its held rows, meets its
    inequality row: the third, whose held rows and binding bounds fix every joint, stays
    feasible (a version that relaxed the rows' bounds by 1e-12 left that row violated by
    1.7e-12, and the third level primal infeasible on 96 of these 100 cycles)."""
    ctrl = carry.controller("qp")
    ctrl.set_estimation(False)
    ctrl.set_joint_limits(velocity=0.3)
    q = carry.q_nominal + 0.1 * np.random.default_rng(0).standard_normal(carry.dims["n_q"])
    ctrl.reset(q)
    nz = carry.dims["n_z"]
    for k in range(100):
        qd = ctrl.step(q, np.full(nz, np.nan) if nz else None, 0.002 * k)
        d = ctrl.diagnostics()
        assert d["qp_failed_level"] == -1 and all(st == "solved" for st in d["qp_status_text"])
        q = q + 0.002 * qd


@pytest.mark.parametrize("which", ["n_arm", "carry"])
def test_qp_hierarchy_against_a_level_by_level_reference(which, request):
    """Velocity limits small enough to bind at level 1, so that each level is a QP with
    active inequalities; the blocks' solutions are the whole problem's."""
    task = request.getfixturevalue(which)
    ctrl = task.controller("qp")
    ctrl.set_joint_limits(velocity=0.08)
    nz = task.dims["n_z"]
    q = _moved(task, 3)
    ctrl.reset(q)
    for k in range(3):  # a few cycles: the inequality rows settle
        qd = ctrl.step(q, np.full(nz, np.nan) if nz else None, 0.002 * k)
    d = ctrl.diagnostics()
    assert all(s == "solved" for s in d["qp_status_text"])
    assert np.sum(np.isclose(np.abs(qd), 0.08, atol=1e-9)) >= 1  # a bound is active
    ref = qp_reference(task, ctrl, d, q)
    np.testing.assert_allclose(qd, ref, atol=1e-6)
    if which == "n_arm":  # each arm's pose rows fix its joints: the posture level is skipped
        assert d["qp_iterations"][1] == 0


def test_a_singular_arm_is_damped_alone(n_arm):
    """Arm 0 next to its wrist singularity (wrist_2 = 0), arms 1 and 2 well away from theirs: arm 0
    is damped, the others get exactly the undamped answer of their own block; the level
    reports the smallest sigma_min and the largest damping of its blocks."""
    ctrl = n_arm.controller("pinv")
    ctrl.set_joint_limits(velocity=1e9)
    q = _moved(n_arm)
    q[4] = 2e-3  # near (not at: there the rank drops) the singularity
    ctrl.reset(q)
    qd = ctrl.step(q, None, 0.0)
    d = ctrl.diagnostics()
    lam, eps = n_arm.manifest["control"]["damping"], n_arm.manifest["control"]["sigma_threshold"]
    assert d["level_damping"][0] > 0.9 * lam and d["level_sigma_min"][0] < 0.1 * eps
    A, b, w = d["A"], d["b"], d["weight_used"]
    lev = np.array([c["level_index"] for c in sorted(n_arm.manifest["constraints"],
                                                     key=lambda c: c["row"])], np.int32)
    sigmas = []
    for blk in n_arm.manifest["structure"]["blocks"]:
        r, j = blk["rows"], blk["joints"]
        x = n_arm.module.solve_levels(A[np.ix_(r, j)], b[r], lev[r], w[r], np.ones(len(j)), lam,
                                      eps)
        np.testing.assert_allclose(qd[j], x, atol=1e-11)
        rows0 = [i for i in r if lev[i] == 0]
        sigmas.append(np.linalg.svd(A[np.ix_(rows0, j)], compute_uv=False).min())
    assert sigmas[0] < eps < min(sigmas[1:])
    assert d["level_sigma_min"][0] == pytest.approx(sigmas[0], rel=1e-6, abs=1e-12)
    whole = n_arm.module.solve_levels(A, b, lev, w, np.ones(A.shape[1]), lam, eps)
    assert not np.allclose(whole[6:], qd[6:], atol=1e-6)  # damping the whole level differs


@pytest.mark.parametrize("spec", ["task_specs/contour_following.yaml",
                                  "task_specs/laser_tracing.yaml",
                                  "task_specs/two_arm_carry.yaml"])
def test_shared_kinematics_give_the_direct_jacobians(spec):
    """A, B and H_u from the links' body Jacobians (kin once per cycle, dr/deps J_b) equal
    those of differentiating the whole closure over q directly, at configurations off the
    nominal one."""
    import casadi as ca

    from itascc.compiler import analyse
    from itascc.lower import _block_solve, solve_features

    lt = analyse(f"{ROOT}/{spec}")
    m = lt.model
    q, f, u, p, r = m.q, m.chi_f, m.chi_u, m.p, m.residual
    J_q, J_f, J_u = ca.jacobian(r, q), ca.jacobian(r, f), ca.jacobian(r, u)
    X = _block_solve(m, J_f, ca.horzcat(J_q, J_u))
    X_q, X_u = X[:, :q.numel()], X[:, q.numel():]
    A = ca.jacobian(m.y, q) - ca.jacobian(m.y, f) @ X_q
    B = ca.jacobian(m.y, f) @ X_u - ca.jacobian(m.y, u)
    H = ca.jacobian(m.z, u) - ca.jacobian(m.z, f) @ X_u
    direct = ca.Function("direct", [q, f, u, p], [A, B, H])
    rng = np.random.default_rng(5)
    for _ in range(3):
        qk = m.q_nominal + 0.05 * rng.standard_normal(m.q_nominal.size)
        uk = m.chi_u0 + 0.01 * rng.standard_normal(m.chi_u0.size)
        x, res, _ = solve_features(lt.functions["gn"], qk, lt.chi_f_nominal, uk, m.p0)
        assert res < 1e-8  # (the last residual evaluated: one more step was taken)
        A_d, B_d, H_d = (np.asarray(v) for v in direct(qk, x, uk, m.p0))
        _, A_k, B_k = (np.asarray(v) for v in lt.functions["yAB"](qk, x, uk, m.p0))
        H_k = np.asarray(lt.functions["Hu"](qk, x, uk, m.p0))
        for got, want in ((A_k, A_d), (B_k, B_d), (H_k, H_d)):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_unmoved_joints_and_free_rows(tmp_path, solver):
    """A joint that no row moves is in no block and commanded exactly 0; a row that acts on no
    joint is a free row: counted in its level, its residual its |b| (weighted)."""
    res = itascc.compile(f"{ROOT}/tests/specs/odd_shapes.yaml", tmp_path)
    task = itascc.load(res.path)
    st = task.manifest["structure"]
    assert [b["joints"] for b in st["blocks"]] == [list(range(6))]
    w_row = task.index("y", "w")
    assert st["free_rows"] == [w_row]
    ctrl = task.controller(solver)
    q = task.q_nominal.copy()
    for k in range(20):
        qd = ctrl.step(q, [0.001], 0.002 * k)
        q = q + 0.002 * qd
    d = ctrl.diagnostics()
    assert d["status_text"] == "ok"
    np.testing.assert_array_equal(qd[6:], 0.0)
    assert np.abs(qd[:6]).max() > 1e-4
    # beyond its position limit, such a joint is driven back by the QP (the rate nearest 0
    # within K_lim (q_lim - q)); pinv, which has no position limits, leaves it
    q_out = q.copy()
    q_out[6] = ctrl.q_upper[6] + 0.1
    qd = ctrl.step(q_out, [0.001], 0.1)
    kg = task.manifest["control"]["limit_gain"]
    if solver == "qp":
        assert qd[6] == pytest.approx(max(-ctrl.v_max[6], -kg * 0.1), rel=1e-12)
    else:
        assert qd[6] == 0.0
    assert qd[7] == 0.0
    lv = next(c["level_index"] for c in task.manifest["constraints"] if c["output"] == "w")
    assert d["level_rows"][lv] == 1
    assert d["level_residual"][lv] == pytest.approx(np.sqrt(d["weight_used"][w_row])
                                                    * abs(d["b"][w_row]), rel=1e-12)
