"""The dense Goldfarb-Idnani QP solver (itascc/csrc/qp_dense.c), built into a shared library and
called through ctypes: the KKT conditions of its answers and OSQP's (or a planted) solution on
random feasible problems, dependent equalities, infeasibility, non-convexity, the iteration
limit, and that it never writes past its buffers nor reads uninitialised work space.

``ITASCC_SANITIZE=address,undefined`` builds the library with those sanitizers (run with
``LD_PRELOAD=$(gcc -print-file-name=libasan.so) ASAN_OPTIONS=detect_leaks=0``)."""

from __future__ import annotations

import ctypes
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from conftest import CSRC, runtime_library
from scipy.optimize import lsq_linear

SRC = CSRC / "qp_dense.c"
UNSOLVED, SOLVED, INFEASIBLE, MAX_ITER, NOT_CONVEX = range(5)
GUARD = 16  # entries past the end of every buffer the solver writes, checked after each call
SENTINEL = 1.2345678901234567e-300  # in the guard zones of the double buffers
ISENTINEL = -123456789  # in the guard zones of the int buffers
FEAS, STAT, XTOL = 1e-9, 1e-8, 1e-6  # relative: primal feasibility, stationarity, x vs reference
INF = np.inf


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = runtime_library(tmp_path_factory.mktemp("qp_dense") / "libqp_dense.so", SRC)
    so.itascc_qp_work_doubles.restype = ctypes.c_size_t
    so.itascc_qp_work_doubles.argtypes = [ctypes.c_int, ctypes.c_int]
    so.itascc_qp_work_ints.restype = ctypes.c_size_t
    so.itascc_qp_work_ints.argtypes = [ctypes.c_int, ctypes.c_int]
    p, i = ctypes.c_void_p, ctypes.c_int
    so.itascc_qp_solve.restype = ctypes.c_int
    so.itascc_qp_solve.argtypes = [i, i, p, p, p, i, p, p, p, p, i, p, p, p, p, p, p]
    so.itascc_qp_solve_warm.restype = ctypes.c_int
    so.itascc_qp_solve_warm.argtypes = [i, i, p, p, p, i, p, p, p, p, i, p, p, p, p, p, p, p]
    return so


class Problem(NamedTuple):
    H: np.ndarray
    g: np.ndarray
    C: np.ndarray  # m x n (m may be 0)
    lo: np.ndarray
    hi: np.ndarray
    xlo: np.ndarray | None
    xhi: np.ndarray | None
    x_star: np.ndarray | None = None  # the planted solution, when known


class Result(NamedTuple):
    status: int
    x: np.ndarray
    active: np.ndarray
    lam: np.ndarray
    iterations: int


def _ptr(a):
    return None if a is None else a.ctypes.data


def _f64(a):
    return None if a is None else np.ascontiguousarray(a, dtype=np.float64)


def solve(lib, p: Problem, max_iter=0, ldc=None, scratch=None, guard=GUARD,
          hint=None) -> Result:
    """Call the solver with guard zones after every output and work buffer (guard = 0: none,
    so that AddressSanitizer sees any access past them), the work space full of NaN (or the
    given dirty ``scratch``), C in a column-major buffer of leading dimension ldc whose
    padding rows are NaN; check the guards and that no input changed."""
    n, m = len(p.g), p.C.shape[0]
    H = np.asfortranarray(p.H, dtype=np.float64)
    g, lo, hi, xlo, xhi = map(_f64, (p.g, p.lo, p.hi, p.xlo, p.xhi))
    ldc = ldc or max(m, 1)
    C = np.full((ldc, n), np.nan, order="F")
    C[:m] = p.C
    inputs = [a.copy() for a in (H, g, C, lo, hi) + tuple(v for v in (xlo, xhi) if v is not None)]
    nd, ni = lib.itascc_qp_work_doubles(n, m), lib.itascc_qp_work_ints(n, m)
    if scratch is None:
        work = np.full(nd + guard, np.nan)
        iwork = np.full(ni + guard, -1, dtype=np.intc)
    else:
        work, iwork = scratch
    work[nd:], iwork[ni:] = SENTINEL, ISENTINEL
    x = np.full(n + guard, SENTINEL)
    lam = np.full(m + n + guard, SENTINEL)
    active = np.full(m + n + guard, ISENTINEL, dtype=np.intc)
    it = ctypes.c_int(-1)
    if hint is None:
        status = lib.itascc_qp_solve(n, m, _ptr(H), _ptr(g), _ptr(C) if m else None, ldc,
                                     _ptr(lo), _ptr(hi), _ptr(xlo), _ptr(xhi), max_iter, _ptr(x),
                                     _ptr(active), _ptr(lam), ctypes.byref(it), _ptr(work),
                                     _ptr(iwork))
    else:
        hint = np.ascontiguousarray(hint, dtype=np.intc)
        assert hint.shape == (m + n,)
        status = lib.itascc_qp_solve_warm(n, m, _ptr(H), _ptr(g), _ptr(C) if m else None, ldc,
                                          _ptr(lo), _ptr(hi), _ptr(xlo), _ptr(xhi), max_iter,
                                          _ptr(hint), _ptr(x), _ptr(active), _ptr(lam),
                                          ctypes.byref(it), _ptr(work), _ptr(iwork))
    assert np.all(work[nd:] == SENTINEL) and np.all(iwork[ni:] == ISENTINEL)
    assert np.all(x[n:] == SENTINEL) and np.all(lam[m + n:] == SENTINEL)
    assert np.all(active[m + n:] == ISENTINEL)
    after = [H, g, C, lo, hi] + [v for v in (xlo, xhi) if v is not None]
    for a, b in zip(inputs, after):
        assert np.array_equal(a, b, equal_nan=True)
    return Result(status, x[:n].copy(), active[:m + n].copy(), lam[:m + n].copy(), it.value)


def stacked(p: Problem):
    """All rows and bounds as one system l <= A x <= u."""
    n = len(p.g)
    xlo = np.full(n, -INF) if p.xlo is None else p.xlo
    xhi = np.full(n, INF) if p.xhi is None else p.xhi
    return np.vstack([p.C, np.eye(n)]), np.r_[p.lo, xlo], np.r_[p.hi, xhi]


def check_kkt(p: Problem, r: Result):
    """Primal feasibility, stationarity with the returned multipliers, their signs,
    complementarity and the reported active sides, all to relative tolerances."""
    assert r.status == SOLVED
    A, l, u = stacked(p)
    x, act, lam = r.x, r.active, r.lam
    ax = A @ x
    xn = np.linalg.norm(x)
    fin = lambda v: np.where(np.isfinite(v), np.abs(v), 0.0)  # noqa: E731
    scale = np.maximum.reduce([np.ones_like(ax), fin(l), fin(u),
                               np.linalg.norm(A, axis=1) * xn])
    with np.errstate(invalid="ignore"):
        viol = np.maximum(np.maximum(l - ax, ax - u), 0.0)
    assert np.all(viol <= FEAS * scale), np.max(viol / scale)
    res = p.H @ x + p.g - A.T @ lam
    s = max(1.0, np.linalg.norm(p.H @ x), np.linalg.norm(p.g), np.linalg.norm(A.T @ np.abs(lam)))
    assert np.linalg.norm(res) <= STAT * s, np.linalg.norm(res) / s
    eq = l == u
    assert np.all(act[eq] == 2) and np.all(np.isin(act[~eq], (-1, 0, 1)))
    assert np.all(lam[act == 0] == 0.0)
    assert np.all(lam[act == -1] >= 0.0) and np.all(lam[act == 1] <= 0.0)
    lower, upper = act == -1, act == 1
    assert np.all(np.isfinite(l[lower])) and np.all(np.isfinite(u[upper]))
    assert np.all(np.abs(ax - l)[lower] <= FEAS * scale[lower])
    assert np.all(np.abs(ax - u)[upper] <= FEAS * scale[upper])


def osqp_reference(p: Problem):
    """OSQP's answer (eps 1e-10, polished), made exact in numpy. OSQP's residuals are relative
    to ||g|| and ||A'y||, which leaves x off by up to 1e-3 where H's smallest eigenvalue is
    1e-5, polished or not; so its active set (the nonzero multipliers, the equalities) is
    taken, the minimum on it computed by the null-space method, and accepted when it
    satisfies the KKT conditions with multipliers of the right signs (bounded least squares).
    None when OSQP does not solve the problem or its active set is not the solution's."""
    A, l, u = stacked(p)
    s = osqp.OSQP()
    s.setup(P=sp.csc_matrix(np.triu(p.H)), q=p.g, A=sp.csc_matrix(A), l=l, u=u,
            eps_abs=1e-10, eps_rel=1e-10, polishing=True, verbose=False, max_iter=20000)
    out = s.solve(raise_error=False)
    if out.info.status != "solved":
        return None
    y = -out.y  # OSQP: H x + g + A'y = 0
    force = np.abs(y) * np.linalg.norm(A, axis=1)
    on = (l == u) | (force > 1e-7 * max(force.max(initial=0.0), 1e-300))
    on &= np.linalg.norm(A, axis=1) > 0
    As, b = A[on], np.where((l == u) | (y > 0), l, u)[on]
    x = np.linalg.solve(p.H, -p.g)
    if len(As):
        U, sv, Vt = np.linalg.svd(As)
        k = int(np.sum(sv > 1e-10 * sv[0]))
        xp = Vt[:k].T @ ((U[:, :k].T @ b) / sv[:k])
        Z = Vt[k:].T
        x = xp + Z @ np.linalg.solve(Z.T @ p.H @ Z, -Z.T @ (p.H @ xp + p.g)) if len(Z.T) else xp
    # multipliers of the right signs (not unique when the active normals are dependent)
    grad, rn = p.H @ x + p.g, np.linalg.norm(A, axis=1)
    lam = np.zeros(len(l))
    if len(As):
        eq, pos = (l == u)[on], (y > 0)[on]
        bounds = (np.where(eq | ~pos, -INF, 0.0), np.where(eq | pos, INF, 0.0))
        lam[on] = lsq_linear(As.T / rn[on], grad, bounds, method="bvls", tol=1e-15).x / rn[on]
    ax, xn = A @ x, np.linalg.norm(x)
    fin = lambda v: np.where(np.isfinite(v), np.abs(v), 0.0)  # noqa: E731
    scale = np.maximum.reduce([np.ones_like(ax), fin(l), fin(u), rn * xn])
    with np.errstate(invalid="ignore"):
        viol = np.maximum(np.maximum(l - ax, ax - u), 0.0)
    tight = np.abs(As @ x - b) <= FEAS * scale[on]
    stat = np.linalg.norm(grad - A.T @ lam) <= STAT * max(1.0, np.linalg.norm(p.H @ x),
                                                           np.linalg.norm(p.g))
    return x if np.all(viol <= FEAS * scale) and np.all(tight) and stat else None


def assert_close(x, ref, tol=XTOL):
    assert np.linalg.norm(x - ref) <= tol * max(1.0, np.linalg.norm(ref)), (x, ref)


def assert_close_osqp(x, p: Problem):
    """x against OSQP's answer; True when there was one to compare with."""
    ref = osqp_reference(p)
    if ref is not None:
        assert_close(x, ref)
    return ref is not None


def random_hessian(rng, n):
    """R'R + 1e-3 I with R of random rank (condition numbers up to ~1e5), scaled."""
    R = rng.standard_normal((int(rng.integers(1, n + 1)), n))
    H = (R.T @ R + 1e-3 * np.eye(n)) * 10.0 ** rng.uniform(-2, 2)
    return 0.5 * (H + H.T)


def random_problem(rng, n, m, degenerate=False) -> Problem:
    """A feasible problem built around a random x0: equality rows (at most n - 1 with the
    fixed variables), one- and two-sided rows with +-inf, rows of scale 1e-3 .. 1e3, box
    bounds (partly infinite, some variables fixed, or none at all). ``degenerate`` adds rows
    parallel to bounds, duplicated and scaled rows, zero rows, and plants the solution at x0
    with a random active set (up to n constraints, some with zero multipliers)."""
    H = random_hessian(rng, n)
    x0 = rng.standard_normal(n)
    C = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-3, 3, size=(m, 1))
    kind = rng.choice(5, size=m, p=[0.1, 0.25, 0.25, 0.3, 0.1])  # eq, lower, upper, both, free
    lo, hi = np.full(m, -INF), np.full(m, INF)
    if degenerate and m > 0:  # replace some rows by degenerate ones
        for i in np.flatnonzero(rng.random(m) < 0.3):
            j = int(rng.integers(n))
            what = rng.integers(4)
            if what == 0:  # parallel to a bound
                C[i] = 0.0
                C[i, j] = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-3, 3)
            elif what == 1 and i > 0:  # a scaled copy (maybe negated) of an earlier row
                C[i] = C[int(rng.integers(i))] * rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2)
            elif what == 2 and i > 1:  # the sum of two earlier rows
                a, b = rng.choice(i, size=2, replace=False)
                C[i] = C[a] + C[b]
            else:  # a zero row
                C[i] = 0.0
    cx0 = C @ x0
    rn = np.linalg.norm(C, axis=1)
    gap = lambda: rng.exponential(0.5, m) * rn * (rng.random(m) > 0.25)  # noqa: E731
    n_eq = 0
    for i in range(m):
        if kind[i] == 0 and n_eq < n - 1 and rn[i] > 0:
            lo[i] = hi[i] = cx0[i]
            n_eq += 1
        elif kind[i] == 0:
            kind[i] = 3
    glo, ghi = gap(), gap()
    lo = np.where(np.isin(kind, (1, 3)), cx0 - glo, lo)
    hi = np.where(np.isin(kind, (2, 3)), cx0 + ghi, hi)
    zero = rn == 0
    lo[zero & (kind != 0)] = np.minimum(lo[zero & (kind != 0)], 0.0)  # 0 must be feasible
    hi[zero & (kind != 0)] = np.maximum(hi[zero & (kind != 0)], 0.0)
    xlo = xhi = None
    if rng.random() < 0.85:
        xlo = x0 - rng.exponential(1.0, n) * (rng.random(n) > 0.25)
        xhi = x0 + rng.exponential(1.0, n) * (rng.random(n) > 0.25)
        xlo[rng.random(n) < 0.2] = -INF
        xhi[rng.random(n) < 0.2] = INF
        fixed = np.flatnonzero(rng.random(n) < 0.1)[: max(0, n - 1 - n_eq)]
        xlo[fixed] = xhi[fixed] = x0[fixed]
    p = Problem(H, np.zeros(n), C, lo, hi, xlo, xhi)
    if not degenerate:  # the unconstrained minimum away from x0: several constraints bind
        return p._replace(g=-H @ (x0 + rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 1)))
    # plant the solution at x0: multipliers on constraints that are tight there
    A, l, u = stacked(p)
    ax = A @ x0
    tight_lo = np.isfinite(l) & (np.abs(ax - l) <= 1e-12 * (1 + np.abs(l)))
    tight_hi = np.isfinite(u) & (np.abs(ax - u) <= 1e-12 * (1 + np.abs(u)))
    lam = np.zeros(len(l))
    cand = np.flatnonzero((tight_lo | tight_hi) & (np.linalg.norm(A, axis=1) > 0))
    pick = rng.permutation(cand)[: int(rng.integers(0, n + 1))]
    for k in pick:
        size = rng.exponential(1.0) * (rng.random() > 0.15) / np.linalg.norm(A[k])
        if l[k] == u[k]:
            lam[k] = size * rng.choice([-1.0, 1.0])
        else:
            lam[k] = size if tight_lo[k] else -size
    g = -H @ x0 + A.T @ lam
    return p._replace(g=g, x_star=x0)


# ---- 1. random feasible problems: KKT and OSQP -------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_warm_start_same_solution_fewer_steps(lib, seed):
    """Warm-started by the active set of the same problem slightly moved (the next control
    cycle), the solution is the cold solve's and, over the problems, there are fewer steps (a
    hinted constraint no longer active can cost an add and a drop); a hint of random sides
    changes the steps, never the solution."""
    rng = np.random.default_rng(300 + seed)
    fewer, steps_cold, steps_warm = 0, 0, 0
    for _ in range(25):
        n = int(rng.integers(2, 25))
        m = int(rng.integers(1, 40))
        p = random_problem(rng, n, m)
        r0 = solve(lib, p)
        if r0.status != SOLVED:
            continue
        moved = p._replace(g=p.g + 1e-3 * rng.standard_normal(n))
        cold = solve(lib, moved)
        warm = solve(lib, moved, hint=r0.active)
        assert warm.status == cold.status == SOLVED
        check_kkt(moved, warm)
        np.testing.assert_allclose(warm.x, cold.x, rtol=1e-9, atol=1e-9)
        steps_cold += cold.iterations
        steps_warm += warm.iterations
        fewer += warm.iterations < cold.iterations
        junk = solve(lib, moved, hint=rng.choice([-1, 0, 1, 2], size=m + n))
        assert junk.status == SOLVED
        np.testing.assert_allclose(junk.x, cold.x, rtol=1e-9, atol=1e-9)
    assert fewer >= 3 and steps_warm < steps_cold  # the warm start does save steps




@pytest.mark.parametrize("seed", range(4))
def test_random_problems_kkt_and_osqp(lib, seed):
    rng = np.random.default_rng(100 + seed)
    compared = 0
    for _ in range(30):
        n = int(rng.integers(1, 31))
        m = int(rng.integers(0, 61))
        p = random_problem(rng, n, m)
        r = solve(lib, p)
        check_kkt(p, r)
        compared += assert_close_osqp(r.x, p)
    assert compared >= 27


def test_unconstrained_and_box_only(lib):
    rng = np.random.default_rng(7)
    for n in (1, 2, 6, 20):
        H = random_hessian(rng, n)
        g = rng.standard_normal(n)
        p = Problem(H, g, np.zeros((0, n)), np.zeros(0), np.zeros(0), None, None)
        r = solve(lib, p)
        check_kkt(p, r)
        assert r.iterations == 0
        assert_close(r.x, np.linalg.solve(H, -g))
        p = p._replace(xlo=-0.1 * np.ones(n), xhi=0.1 * np.ones(n))
        r = solve(lib, p)
        check_kkt(p, r)
        assert assert_close_osqp(r.x, p)


def test_row_scaling_invariance(lib):
    """Rows scaled by 1e-3 .. 1e3 (bounds with them): the same x, multipliers scaled back."""
    rng = np.random.default_rng(8)
    for _ in range(10):
        p = random_problem(rng, 12, 20)
        r = solve(lib, p)
        f = 10.0 ** rng.uniform(-3, 3, size=20)
        q = p._replace(C=p.C * f[:, None], lo=p.lo * f, hi=p.hi * f)
        rq = solve(lib, q)
        check_kkt(q, rq)
        assert_close(rq.x, r.x)
        assert np.array_equal(rq.active, r.active)
        lam_back = rq.lam[:20] * f
        assert np.allclose(lam_back, r.lam[:20], rtol=1e-6, atol=1e-9 * np.abs(r.lam).max())


# ---- 2. dependent equalities --------------------------------------------------------------------


def _eq_problem(rng, n, rows, rhs, xlo=None, xhi=None):
    C = np.array(rows, dtype=float)
    return Problem(random_hessian(rng, n), rng.standard_normal(n), C, np.array(rhs, float),
                   np.array(rhs, float), xlo, xhi)


def _eq_reference(p: Problem, independent):
    """The equality-constrained minimum over the given independent rows (KKT system)."""
    n = len(p.g)
    E = p.C[independent]
    K = np.block([[p.H, E.T], [E, np.zeros((len(E), len(E)))]])
    return np.linalg.solve(K, np.r_[-p.g, p.lo[independent]])[:n]


def test_consistent_dependent_equalities_solve(lib):
    rng = np.random.default_rng(11)
    n = 6
    for _ in range(20):
        a, b, c = rng.standard_normal((3, n)) * 10.0 ** rng.uniform(-3, 3, size=(3, 1))
        x0 = rng.standard_normal(n)
        rows = [a, a, b, a + b, -2.5 * a, c, 3 * c - b]  # duplicate, sum, scaled, combination
        p = _eq_problem(rng, n, rows, [r @ x0 for r in rows])
        r = solve(lib, p)
        check_kkt(p, r)
        assert_close(r.x, _eq_reference(p, [0, 2, 5]))
        assert np.all(r.active == np.r_[np.full(7, 2), np.zeros(n)])


def test_dependent_equalities_with_fixed_variables(lib):
    """A row that fixes a variable already fixed by its bounds, and a row along a bound."""
    rng = np.random.default_rng(12)
    n = 5
    xlo, xhi = np.full(n, -INF), np.full(n, INF)
    xlo[1] = xhi[1] = 0.3
    rows = [np.eye(n)[1] * 4.0, np.eye(n)[1] + np.eye(n)[2], np.eye(n)[2]]
    p = _eq_problem(rng, n, rows, [1.2, 0.3 + 0.7, 0.7], xlo, xhi)
    r = solve(lib, p)
    check_kkt(p, r)
    assert r.x[1] == pytest.approx(0.3) and r.x[2] == pytest.approx(0.7)


def test_more_consistent_equalities_than_variables(lib):
    rng = np.random.default_rng(13)
    n = 3
    x0 = rng.standard_normal(n)
    rows = rng.standard_normal((5, n))
    p = _eq_problem(rng, n, rows, rows @ x0)
    r = solve(lib, p)
    check_kkt(p, r)
    assert_close(r.x, x0)


def test_inconsistent_equalities_are_infeasible(lib):
    rng = np.random.default_rng(14)
    n = 4
    a, b = rng.standard_normal((2, n))
    for rows, rhs in (([a, a], [1.0, 1.1]), ([a, b, a + b], [1.0, 2.0, 3.001]),
                      ([a, -a], [1.0, 1.0]), (list(np.eye(n)) + [a], [0, 0, 0, 0, 1])):
        r = solve(lib, _eq_problem(rng, n, rows, rhs))
        assert r.status == INFEASIBLE
    # a zero row with a nonzero right-hand side, and with zero (holds: an equality, no force)
    r = solve(lib, _eq_problem(rng, n, [np.zeros(n)], [1e-3]))
    assert r.status == INFEASIBLE
    p = _eq_problem(rng, n, [np.zeros(n), a], [0.0, 1.0])
    r = solve(lib, p)
    check_kkt(p, r)


def test_duplicated_inequalities(lib):
    """The same inequality twice (and scaled), all binding: one carries the multiplier."""
    rng = np.random.default_rng(15)
    n = 6
    for _ in range(10):
        a = rng.standard_normal(n)
        H = random_hessian(rng, n)
        g = -H @ (a * 3)  # the unconstrained minimum violates a'x <= 1
        C = np.array([a, a, 2 * a, -a])
        p = Problem(H, g, C, np.array([-INF, -INF, -INF, -1.0]), np.array([1.0, 1.0, 2.0, INF]),
                    None, None)
        r = solve(lib, p)
        check_kkt(p, r)
        assert r.x @ a == pytest.approx(1.0)
        assert np.count_nonzero(r.active[:4]) == 1
        assert assert_close_osqp(r.x, p)


def test_single_point_and_rows_along_bounds(lib):
    """A feasible set that is one point (the box corner and a row through it), a zero-width
    slab from two one-sided rows, and a row along a bound binding together with it."""
    n = 4
    H, g = np.eye(n), np.full(n, -5.0)
    p = Problem(H, g, np.ones((1, n)), np.array([4.0]), np.array([INF]), np.zeros(n),
                np.ones(n))
    r = solve(lib, p)
    check_kkt(p, r)
    assert_close(r.x, np.ones(n))
    c = np.array([1.0, -2.0, 0.5, 3.0])
    p = Problem(H, -3 * c, np.array([c, -2 * c]), np.array([1.0, -2.0]), np.array([INF, INF]),
                None, None)
    r = solve(lib, p)
    check_kkt(p, r)
    assert r.x @ c == pytest.approx(1.0)
    p = Problem(H, g, np.array([[2.0, 0, 0, 0], [0, 0, -1e-3, 0]]), np.array([-INF, -INF]),
                np.array([2.0, 0.0]), np.full(n, -INF), np.array([1.0, INF, INF, INF]))
    r = solve(lib, p)
    check_kkt(p, r)
    assert_close(r.x, np.array([1.0, 5.0, 5.0, 5.0]))
    assert abs(r.lam[0] * 2 + r.lam[2]) == pytest.approx(4.0)


# ---- 3. infeasible and non-convex problems -----------------------------------------------------


def test_box_against_row_infeasible(lib):
    n = 3
    p = Problem(np.eye(n), np.zeros(n), np.eye(n)[:1], np.array([2.0]), np.array([INF]),
                np.zeros(n), np.ones(n))
    assert solve(lib, p).status == INFEASIBLE
    p = p._replace(lo=np.array([-INF]), hi=np.array([-0.5]))
    assert solve(lib, p).status == INFEASIBLE
    p = p._replace(hi=np.array([0.5]))
    check_kkt(p, solve(lib, p))


def test_random_infeasible_problems(lib):
    """A feasible random problem with a row no point of the box can reach; a pair of rows
    that contradict each other; an empty interval."""
    rng = np.random.default_rng(21)
    for k in range(40):
        n, m = int(rng.integers(2, 20)), int(rng.integers(0, 30))
        p = random_problem(rng, n, m)
        x0 = rng.standard_normal(n)
        xlo, xhi = x0 - rng.exponential(1, n), x0 + rng.exponential(1, n)
        c = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3)
        reach = c @ np.where(c > 0, xhi, xlo)  # max of c'x over the box
        if k % 3 == 0:  # c'x >= beyond the box
            C, lo, hi = c[None], [reach * (1 + 1e-6) + 1e-3 * abs(reach) + 1e-3], [INF]
        elif k % 3 == 1:  # c'x >= 1 and 2c'x <= 1
            C, lo, hi, xlo, xhi = np.array([c, 2 * c]), [1.0, -INF], [INF, 1.0], None, None
        else:
            C, lo, hi = c[None], [1.0], [0.99]
        q = Problem(random_hessian(rng, n), rng.standard_normal(n), np.vstack([p.C, C]),
                    np.r_[p.lo, lo], np.r_[p.hi, hi], xlo, xhi)
        assert solve(lib, q).status == INFEASIBLE
        assert solve(lib, q._replace(C=q.C[::-1], lo=q.lo[::-1], hi=q.hi[::-1])).status \
            == INFEASIBLE


def test_empty_bounds_infeasible(lib):
    p = Problem(np.eye(2), np.zeros(2), np.zeros((0, 2)), np.zeros(0), np.zeros(0),
                np.array([0.0, 1.0]), np.array([1.0, 0.5]))
    assert solve(lib, p).status == INFEASIBLE


def test_not_convex(lib):
    rng = np.random.default_rng(31)
    R = rng.standard_normal((3, 5))
    for H in (np.diag([1.0, -1.0]), np.zeros((3, 3)), R.T @ R, -np.eye(4),
              np.array([[1.0, 2.0], [2.0, 1.0]])):
        n = len(H)
        p = Problem(H, np.ones(n), np.ones((1, n)), np.array([0.0]), np.array([1.0]), None, None)
        r = solve(lib, p)
        assert r.status == NOT_CONVEX
        assert np.all(r.x == 0) and np.all(r.lam == 0)


def test_invalid_arguments_unsolved(lib):
    """NaN in the data, an infinity in H, g or C, n < 1: UNSOLVED, x untouched."""
    base = Problem(np.eye(2), np.zeros(2), np.ones((1, 2)), np.array([0.0]), np.array([1.0]),
                   None, None)
    for bad in (base._replace(g=np.array([np.nan, 0.0])), base._replace(g=np.array([INF, 0.0])),
                base._replace(H=np.array([[1.0, 0.0], [INF, 1.0]])),
                base._replace(C=np.array([[1.0, -INF]])), base._replace(lo=np.array([np.nan])),
                base._replace(xhi=np.array([1.0, np.nan]), xlo=np.zeros(2))):
        r = solve(lib, bad)
        assert r.status == UNSOLVED and np.all(r.x == SENTINEL)
    assert solve(lib, base._replace(lo=np.array([-INF]))).status == SOLVED  # infinite bounds
    x = np.zeros(2)
    assert lib.itascc_qp_solve(0, 0, None, None, None, 1, None, None, None, None, 0, _ptr(x),
                               None, None, None, _ptr(x), _ptr(x)) == UNSOLVED


# ---- 4. the iteration limit ----------------------------------------------------------------------


def test_max_iter(lib):
    rng = np.random.default_rng(41)
    n, m = 10, 20
    H = random_hessian(rng, n)
    C = rng.standard_normal((m, n))
    p = Problem(H, -H @ (10 * rng.standard_normal(n)), C, np.full(m, -1.0), np.full(m, 1.0),
                None, None)
    full = solve(lib, p)
    check_kkt(p, full)
    assert full.iterations > 2
    for k in (1, 2):
        r = solve(lib, p, max_iter=k)
        assert r.status == MAX_ITER and r.iterations == k
        # the last iterate is dual feasible: stationarity holds with the returned multipliers
        A, _, _ = stacked(p)
        res = H @ r.x + p.g - A.T @ r.lam
        assert np.linalg.norm(res) <= STAT * max(1.0, np.linalg.norm(p.g))
    r = solve(lib, p, max_iter=full.iterations)
    assert r.status == SOLVED and np.array_equal(r.x, full.x)


# ---- 5. many random degenerate problems against the planted solution and OSQP ----------------


@pytest.mark.parametrize("seed", range(6))
def test_degenerate_problems(lib, seed):
    rng = np.random.default_rng(500 + seed)
    compared = 0
    full_active = 0
    for _ in range(50):
        n = int(rng.integers(1, 31))
        m = int(rng.integers(0, 61))
        p = random_problem(rng, n, m, degenerate=True)
        r = solve(lib, p)
        check_kkt(p, r)
        assert_close(r.x, p.x_star)
        full_active += np.count_nonzero(r.active) >= n
        compared += assert_close_osqp(r.x, p)
    assert compared >= 45 and full_active >= 5


@pytest.mark.parametrize("seed", range(4))
def test_degenerate_vertex_at_the_origin(lib, seed):
    """More rows than variables active at the solution x = 0 (every row's side at 0, each
    with a positive multiplier), from the unconstrained minimum -H^-1 g: the iterate's
    rounding is relative to the start's size, not to ||x|| -> 0 with |b| = 0 (where the
    solver read a rounding of 1e-17 as a violation, found the row dependent on the active
    ones and reported infeasible). A level over the null space of the rows above has this:
    x_prev with joints at their bounds."""
    rng = np.random.default_rng(900 + seed)
    for _ in range(50):
        n = int(rng.integers(2, 7))
        m = n + int(rng.integers(1, 6))
        C = rng.standard_normal((m, n))
        H = random_hessian(rng, n)
        g = C.T @ rng.uniform(0.1, 1.0, m)  # H 0 + g = C' lambda, lambda > 0: x = 0 optimal
        p = Problem(H, g, C, np.zeros(m), np.full(m, INF), None, None, np.zeros(n))
        r = solve(lib, p)
        check_kkt(p, r)
        assert_close(r.x, p.x_star)


# ---- 6. buffers: bounds, uninitialised and dirty work space, re-entrancy -----------------------


def test_buffers_leading_dimension_and_dirty_work(lib):
    """Guards past every buffer (checked in solve()) or none, NaN padding rows of C with
    ldc > m, and work space left dirty by another problem: all give the same answer."""
    rng = np.random.default_rng(61)
    nmax, mmax = 30, 60
    scratch = (np.full(lib.itascc_qp_work_doubles(nmax, mmax) + GUARD, 3.0),
               np.full(lib.itascc_qp_work_ints(nmax, mmax) + GUARD, 7, dtype=np.intc))
    for _ in range(30):
        n, m = int(rng.integers(1, nmax + 1)), int(rng.integers(0, mmax + 1))
        p = random_problem(rng, n, m, degenerate=bool(rng.integers(2)))
        r = solve(lib, p)
        check_kkt(p, r)
        r2 = solve(lib, p, ldc=m + int(rng.integers(1, 5)))
        r3 = solve(lib, p, scratch=scratch)  # dirty from the previous problems
        r4 = solve(lib, p, guard=0)  # buffers of exactly the sizes (for AddressSanitizer)
        for other in (r2, r3, r4):
            assert other.status == r.status and np.array_equal(other.x, r.x)
            assert np.array_equal(other.lam, r.lam) and np.array_equal(other.active, r.active)
    assert lib.itascc_qp_work_doubles(48, 120) <= 2 * 48 * 48 + 48 * 120


def test_reentrant_from_threads(lib):
    """ctypes releases the GIL: two threads solve at once, each with its own buffers."""
    rng = np.random.default_rng(71)
    probs = [random_problem(rng, 12, 20) for _ in range(40)]
    seq = [solve(lib, p).x for p in probs]
    with ThreadPoolExecutor(2) as pool:
        par = list(pool.map(lambda p: solve(lib, p).x, probs))
    for a, b in zip(seq, par):
        assert np.array_equal(a, b)
