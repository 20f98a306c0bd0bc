"""The levels' least-squares solver (itascc/csrc/levels.c) alone, built into a shared library
as the runtime's object cache builds it (it reads no task configuration): its diagnostics,
which the controller reports per level, against numpy's SVD."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from conftest import CSRC, hierarchy, runtime_library, runtime_object

# levels.c calls the task's fixed-size first level where a task compiles one (levels_fixed.c),
# and the levels met exactly at the spec's own shape (levels_exact_nominal.c, here compiled for
# no shape); here no size is fixed, so that every level runs through levels.c itself
NO_FIXED = """#include "levels.h"
const int itascc_gram_fixed_n = 0;
int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
    (void)ws; (void)Z; (void)eps; (void)wl; (void)xs; (void)d;
    return 0;
}
"""

# levels_exact_nominal.c compiled for one shape (a task's configuration of only what it
# reads), its entry renamed so that a wrapper counts the solves it took
NOMINAL_CONFIG = """#define BLK_MAXQ {n}
#define EXACT_NOM_NUP {nup}
#define EXACT_NOM_LM {{ {lm} }}
#define EXACT_NOM_MUP {mup}
#define EXACT_NOM_POSTURE {posture}
"""
NOMINAL_COUNTED = """#include "levels.h"
const int itascc_gram_fixed_n = %d;
int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
    (void)ws; (void)Z; (void)eps; (void)wl; (void)xs; (void)d;
    return 0;
}
int nominal_impl(itascc_level_work* ws, const double* A, int lda, int rows, const double* b,
                 const int* lev, const double* w, int nlev, const double* isq, double eps,
                 double* xs, double* qdot, double* warm, itascc_level_diag* diag, int last);
int nominal_taken = 0;
int itascc_levels_exact_nominal(itascc_level_work* ws, const double* A, int lda, int rows,
                                const double* b, const int* lev, const double* w, int nlev,
                                const double* isq, double eps, double* xs, double* qdot,
                                double* warm, itascc_level_diag* diag, int last) {
    const int r = nominal_impl(ws, A, lda, rows, b, lev, w, nlev, isq, eps, xs, qdot, warm,
                               diag, last);
    nominal_taken += r > 0;
    return r;
}
"""


class Diag(ctypes.Structure):
    _fields_ = [("rank", ctypes.c_int), ("rows", ctypes.c_int), ("iterations", ctypes.c_int),
                ("sigma_min", ctypes.c_double), ("damping", ctypes.c_double),
                ("residual", ctypes.c_double)]


class Work(ctypes.Structure):
    _fields_ = [(f, ctypes.c_void_p) for f in ("Z", "Zn", "GT", "T", "S", "Sc", "bt", "tau", "v",
                                               "xs", "as_", "t", "perm", "nz")]


def _declare(so):
    so.itascc_level_work_doubles.restype = ctypes.c_size_t
    so.itascc_level_work_doubles.argtypes = [ctypes.c_int, ctypes.c_int]
    p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    so.itascc_level_work_carve.argtypes = [p, p, i, i]
    so.itascc_solve_levels.argtypes = [p, i, i, i, p, p, p, i, p, d, d, p, p, p, p]
    return so


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("levels")
    (tmp / "no_fixed.c").write_text(NO_FIXED)
    (tmp / "cfg.h").write_text(NOMINAL_CONFIG.format(n=12, nup=0, lm=0, mup=0, posture=0))
    none = runtime_object(tmp / "nominal.o", CSRC / "levels_exact_nominal.c", f"-I{tmp}",
                          '-DITASCC_CONFIG="cfg.h"')
    return _declare(runtime_library(tmp / "liblevels.so", CSRC / "levels.c", tmp / "no_fixed.c",
                                    none))


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    """nominal(sizes, posture, n): levels.c with levels_exact_nominal.c compiled for that
    shape at n joints, and the count of the solves the nominal kernel took."""
    built = {}

    def get(sizes, posture, n=12):
        key = (tuple(sizes), bool(posture), n)
        if key not in built:
            tmp = tmp_path_factory.mktemp("nominal")
            (tmp / "cfg.h").write_text(NOMINAL_CONFIG.format(
                n=n, nup=len(sizes), lm=", ".join(map(str, sizes)), mup=sum(sizes),
                posture=int(posture)))
            (tmp / "counted.c").write_text(NOMINAL_COUNTED % n)
            obj = runtime_object(tmp / "nominal.o", CSRC / "levels_exact_nominal.c",
                                 f"-I{tmp}", '-DITASCC_CONFIG="cfg.h"',
                                 "-Ditascc_levels_exact_nominal=nominal_impl")
            so = _declare(runtime_library(tmp / "libnominal.so", CSRC / "levels.c",
                                          tmp / "counted.c", obj))
            built[key] = (so, ctypes.c_int.in_dll(so, "nominal_taken"))
        return built[key]

    return get


def solve(lib, A, b, lev, w, wq, lam, eps, warm=None):
    """qdot and the per-level diagnostics; warm (levels x n) is read and written in place."""
    rows, n = A.shape
    nlev = int(lev.max()) + 1
    A = np.asfortranarray(A, dtype=float)
    b, w, wq = (np.ascontiguousarray(v, dtype=float) for v in (b, w, wq))
    lev = np.ascontiguousarray(lev, dtype=np.int32)
    buf = np.zeros(lib.itascc_level_work_doubles(rows, n) + 8)
    ws = Work()
    lib.itascc_level_work_carve(ctypes.byref(ws), buf.ctypes.data, rows, n)
    qdot = np.zeros(n)
    diag = (Diag * nlev)()
    lib.itascc_solve_levels(A.ctypes.data, rows, rows, n, b.ctypes.data, lev.ctypes.data,
                            w.ctypes.data, nlev, wq.ctypes.data, lam, eps, qdot.ctypes.data,
                            warm.ctypes.data if warm is not None else None, diag,
                            ctypes.byref(ws))
    return qdot, diag


def with_singular_values(rng, m, n, sv):
    U = np.linalg.qr(rng.standard_normal((m, m)))[0]
    V = np.linalg.qr(rng.standard_normal((n, n)))[0]
    return U @ np.diag(sv) @ V[:m]


@pytest.mark.parametrize("gap", [2.0, 1.01, 1.0001])
@pytest.mark.parametrize("m", [2, 4, 9])
def test_sigma_min_is_the_svds_however_close_the_next(lib, gap, m):
    """Away from the damping (sigma_min above eps) sigma_min is a diagnostic: to 1e-7 of the
    SVD's, cold and warm started, also where the next singular value is 1 % above it (the
    inverse iteration crawls there, and the Jacobi SVD of the triangle takes over); where the
    two are within 1e-4 the iteration settles in their plane, at a value between them."""
    rng = np.random.default_rng(int(1000 * gap) + m)
    n = 12
    sv = np.r_[np.linspace(3.0, 1.5, m - 2), 0.5 * gap, 0.5]
    A0 = with_singular_values(rng, m, n, sv)
    A = np.vstack([A0, 0.1 * np.eye(n)])  # the first level, then the posture
    lev = np.r_[np.zeros(m), np.ones(n)].astype(np.int32)
    w, wq = np.ones(m + n), np.ones(n)
    warm = np.zeros((2, n))
    for k in range(4):  # a cold start, then three warm ones along a slowly turning level
        Ak = A.copy()
        Ak[:m] = A0 @ np.linalg.qr(np.eye(n) + 0.01 * k * rng.standard_normal((n, n)))[0]
        x, d = solve(lib, Ak, rng.standard_normal(m + n), lev, w, wq, 0.1, 0.01, warm)
        assert d[0].rank == m and d[0].damping == 0.0
        if gap > 1.001:
            assert d[0].sigma_min == pytest.approx(0.5, rel=1e-7)
        else:
            assert 0.5 * (1 - 1e-12) <= d[0].sigma_min <= 0.5 * gap * (1 + 1e-12)
        assert np.all(np.isfinite(x)) and np.abs(warm[0]).max() > 0.0


POSTURES = ["uniform", "joint_weights", "posture_weights", "shuffled", "a_joint_twice",
            "a_joint_missing", "coupled_posture"]


@pytest.mark.parametrize("kernel", ["levels.c", "nominal"])
@pytest.mark.parametrize("posture", POSTURES)
@pytest.mark.parametrize("n, m", [(12, 9), (7, 6), (6, 1), (24, 18)])
def test_a_task_and_its_posture_against_the_level_by_level_reference(lib, nominal, posture, n,
                                                                     m, kernel):
    """The common pair of levels, a task and a joint-space posture below it, is solved by its
    KKT system when the posture's Gram matrix is diagonal (uniform or not: the Cholesky of
    G1 G1' or of G1 M^-1 G1'); a posture that misses a joint or couples two goes the general
    way. Either way: the reference's solution, ranks, sigma_min (cold and warm), residuals.
    By levels.c's kernel, and by levels_exact_nominal.c's compiled for m rows and a posture,
    which takes every solve with a posture and none without (the missing joint, the coupled
    pair: no posture, another shape)."""
    taken = None
    if kernel == "nominal":
        lib, taken = nominal((m,), True, n)
        taken.value = 0
    rng = np.random.default_rng(n * 100 + m + POSTURES.index(posture))
    A1 = with_singular_values(rng, m, n, np.linspace(2.0, 0.5, m))
    P = np.eye(n)
    w2, wq = np.full(n, 0.01), np.ones(n)
    if posture == "joint_weights":
        wq = rng.uniform(0.5, 2.0, n)
    elif posture == "posture_weights":
        w2 = rng.uniform(0.005, 0.02, n)
    elif posture == "a_joint_twice":  # M's diagonal sums both rows
        P = np.vstack([P, 2.0 * np.eye(n)[2]])
        w2 = np.r_[w2, 0.02]
    elif posture == "a_joint_missing":
        P, w2 = P[1:], w2[1:]
    elif posture == "coupled_posture":
        P[0, 1] = 0.5
    A = np.vstack([A1, 0.7 * P])
    lev = np.r_[np.zeros(m), np.ones(len(P))].astype(np.int32)
    w = np.r_[rng.uniform(0.5, 2.0, m), w2]
    if posture == "shuffled":  # rows in output order, not level order
        order = rng.permutation(len(lev))
        A, lev, w = A[order], lev[order], w[order]
    warm = np.zeros((2, n))
    for k in range(3):  # cold, then warm along a slowly turning first level
        Ak = A.copy()
        turn = np.linalg.qr(np.eye(n) + 0.01 * k * rng.standard_normal((n, n)))[0]
        Ak[lev == 0] = A[lev == 0] @ turn
        b = rng.standard_normal(len(lev))
        x, d = solve(lib, Ak, b, lev, w, wq, 0.1, 0.01, warm)
        ref, svs = hierarchy(Ak, b, lev, w, wq)
        np.testing.assert_allclose(x, ref, atol=1e-10 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(Ak[lev == 0] @ x, b[lev == 0], atol=1e-11)
        e = Ak @ x - b
        for level in (0, 1):
            sel = lev == level
            sv = svs[level]
            rank = int(np.sum(sv > 1e-10 * max(sv[0], 1.0)))
            assert d[level].rows == sel.sum() and d[level].rank == rank
            assert d[level].damping == 0.0
            assert d[level].sigma_min == pytest.approx(sv[rank - 1], rel=1e-7)
            assert d[level].residual == pytest.approx(np.sqrt(np.sum(w[sel] * e[sel] ** 2)),
                                                      rel=1e-9, abs=1e-13)
        if posture in ("uniform", "shuffled"):
            assert d[1].iterations == 0  # the KKT path: sigma_min of a uniform posture is d
    if taken is not None:
        no_posture = posture in ("a_joint_missing", "coupled_posture")
        assert taken.value == (0 if no_posture else 3)


def test_a_posture_below_eps_is_damped_as_before(lib):
    """A posture whose smallest weight puts sigma_min below eps is not the KKT path's (no
    damping there): the general path damps it, as it did."""
    rng = np.random.default_rng(7)
    n, m = 8, 5
    A = np.vstack([with_singular_values(rng, m, n, np.linspace(2.0, 0.5, m)), np.eye(n)])
    lev = np.r_[np.zeros(m), np.ones(n)].astype(np.int32)
    w = np.r_[np.ones(m), np.full(n, 1e-6)]  # sigma = 1e-3 < eps = 0.01
    x, d = solve(lib, A, rng.standard_normal(m + n), lev, w, np.ones(n), 0.1, 0.01)
    assert d[1].damping > 0.0 and d[1].sigma_min == pytest.approx(1e-3, rel=1e-7)
    assert np.all(np.isfinite(x))


STACKS = [((4, 3), True), ((3, 2, 2), True), ((2, 1, 1, 1), True), ((3, 2), False),
          ((6, 6), False), ((5, 4, 2), False)]


@pytest.mark.parametrize("kernel", ["levels.c", "nominal"])
@pytest.mark.parametrize("posture_weights", [False, True])
@pytest.mark.parametrize("sizes, posture", STACKS)
def test_levels_met_exactly_against_the_level_by_level_reference(lib, nominal, sizes, posture,
                                                                 posture_weights, kernel):
    """Levels that together have full row rank are each met exactly: one Cholesky of their
    stacked Gram matrix (its diagonal blocks are each level's Gram matrix in the null space of
    the ones above) and the posture's KKT system, or the least-norm solution without one.
    Against the level-by-level reference: the solution, every level's rank, sigma_min (cold
    and warm), residual; rows in output order, not level order. By levels.c's kernel at
    run-time sizes, and by levels_exact_nominal.c's compiled for this shape, which must take
    every solve."""
    taken = None
    if kernel == "nominal":
        lib, taken = nominal(sizes, posture)
        taken.value = 0
    rng = np.random.default_rng(sum(sizes) * 10 + len(sizes) + 3 * posture + posture_weights)
    n = 12
    lev = np.concatenate([np.full(k, i) for i, k in enumerate(sizes)])
    A = rng.standard_normal((lev.size, n))
    w = rng.uniform(0.5, 2.0, lev.size)
    if posture:
        lev = np.r_[lev, np.full(n, len(sizes))]
        A = np.vstack([A, 0.8 * np.eye(n)])
        w = np.r_[w, rng.uniform(0.005, 0.02, n) if posture_weights else np.full(n, 0.01)]
    wq = rng.uniform(0.5, 2.0, n) if posture_weights else np.ones(n)
    order = rng.permutation(lev.size)
    A, lev, w = A[order], lev[order].astype(np.int32), w[order]
    warm = np.zeros((lev.max() + 1, n))
    for k in range(3):  # cold, then warm along slowly turning rows
        Ak = A.copy()
        turn = np.linalg.qr(np.eye(n) + 0.01 * k * rng.standard_normal((n, n)))[0]
        Ak[lev < len(sizes)] = A[lev < len(sizes)] @ turn
        b = rng.standard_normal(lev.size)
        x, d = solve(lib, Ak, b, lev, w, wq, 0.1, 0.01, warm)
        ref, svs = hierarchy(Ak, b, lev, w, wq)
        np.testing.assert_allclose(x, ref, atol=1e-9 * max(1.0, np.abs(ref).max()))
        above = lev < len(sizes)
        np.testing.assert_allclose(Ak[above] @ x, b[above], atol=1e-10)  # all met
        e = Ak @ x - b
        for level in range(lev.max() + 1):
            sel = lev == level
            sv = svs[level]
            rank = int(np.sum(sv > 1e-10 * max(sv[0], 1.0))) if sv.size else 0
            assert d[level].rows == sel.sum() and d[level].rank == rank
            assert d[level].damping == 0.0
            if rank:
                assert d[level].sigma_min == pytest.approx(sv[rank - 1], rel=1e-7)
            assert d[level].residual == pytest.approx(np.sqrt(np.sum(w[sel] * e[sel] ** 2)),
                                                      rel=1e-8, abs=1e-12)
        if posture and not posture_weights:
            assert d[len(sizes)].iterations == 0  # met exactly: a uniform posture's sigma is d
    _, d = solve(lib, Ak, b, lev, w, wq, 0.1, 0.01, warm)  # the same rows again: the warm
    for level in range(len(sizes)):                       # vectors are the singular vectors,
        assert d[level].iterations == (d[level].rows > 2)  # closed form to 2 rows
    if taken is not None:
        assert taken.value == 4


@pytest.mark.parametrize("sizes, posture", [((4, 3), True), ((3, 2), False), ((9,), True)])
def test_the_nominal_kernel_leaves_other_shapes_to_levels_c(lib, nominal, rng_levels, sizes,
                                                           posture):
    """levels_exact_nominal.c compiled for one shape takes no other (a level with a row more
    or less, a level more, a posture missing or added, the same rows at other levels): they
    go to levels.c's kernel, the same solution as the library without the nominal kernel."""
    so, taken = nominal(sizes, posture)
    n = 12
    others = [((4, 2), True), ((4, 4), True), ((4, 3, 1), True), ((4, 3), False),
              ((3, 2), True), ((3, 3), False), ((8,), True), ((10,), True), ((9,), False)]
    for other, post in others:
        if (other, post) == (tuple(sizes), posture):
            continue
        lev = np.concatenate([np.full(k, i) for i, k in enumerate(other)])
        A = rng_levels.standard_normal((lev.size, n))
        w = np.ones(lev.size)
        if post:
            lev = np.r_[lev, np.full(n, len(other))]
            A = np.vstack([A, np.eye(n)])
            w = np.r_[w, np.full(n, 0.01)]
        lev = lev.astype(np.int32)
        b = rng_levels.standard_normal(lev.size)
        taken.value = 0
        x, _ = solve(so, A, b, lev, w, np.ones(n), 0.1, 0.01)
        assert taken.value == 0, (other, post)
        x0, _ = solve(lib, A, b, lev, w, np.ones(n), 0.1, 0.01)
        np.testing.assert_array_equal(x, x0)
        np.testing.assert_allclose(x, hierarchy(A, b, lev, w, np.ones(n))[0], atol=1e-9)


@pytest.fixture
def rng_levels():
    return np.random.default_rng(23)


def test_levels_not_met_together_go_the_general_way(lib):
    """A second level the first already spans in part (stacked, rank deficient) is not met
    exactly: the general path, rank-revealing, gives the reference's least squares."""
    rng = np.random.default_rng(11)
    n = 10
    A1 = rng.standard_normal((4, n))
    A2 = np.vstack([A1[0] + A1[1], rng.standard_normal((2, n))])
    A = np.vstack([A1, A2, np.eye(n)])
    lev = np.r_[np.zeros(4), np.ones(3), np.full(n, 2)].astype(np.int32)
    w = np.r_[np.ones(7), np.full(n, 0.01)]
    b = rng.standard_normal(lev.size)
    x, d = solve(lib, A, b, lev, w, np.ones(n), 0.1, 0.0)
    ref, _ = hierarchy(A, b, lev, w, np.ones(n))
    np.testing.assert_allclose(x, ref, atol=1e-9)
    assert d[1].rank == 2 and d[2].rank == n - 6


@pytest.mark.parametrize("seed", range(6))
def test_a_posture_of_close_weights_cold(lib, seed):
    """A posture of nearly equal weights and joint weights (M not uniform, its singular values
    on the null space close): from a cold start the inverse iteration crawls, and the basis of
    the null space with the Jacobi SVD gives sigma_min; the solution is the KKT system's."""
    rng = np.random.default_rng(seed)
    n, m = 7, 3
    A = np.vstack([rng.standard_normal((m, n)), np.eye(n)])
    lev = np.r_[np.zeros(m), np.ones(n)].astype(np.int32)
    w = np.r_[np.ones(m), 0.5 * (1.0 + 0.05 * rng.uniform(-1.0, 1.0, n))]
    wq = 1.0 + 0.05 * rng.uniform(-1.0, 1.0, n)
    b = rng.standard_normal(m + n)
    x, d = solve(lib, A, b, lev, w, wq, 0.1, 0.01, np.zeros((2, n)))
    ref, svs = hierarchy(A, b, lev, w, wq)
    np.testing.assert_allclose(x, ref, atol=1e-10)
    assert d[1].rank == n - m
    assert d[1].sigma_min == pytest.approx(svs[1][-1], rel=1e-7)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e78])
def test_two_rows_sigma_min_in_closed_form_at_any_scale(lib, scale):
    """A level of two rows: sigma_min in closed form, its squares taken of the triangle scaled
    by its largest entry (the fourth powers of 1e78 overflowed: sigma 0 and full damping)."""
    A = scale * np.array([[1.0, 0.0, 0.0], [0.0, 1e-5, 0.0]])
    b = scale * np.array([1.0, 1e-5])
    x, d = solve(lib, A, b, np.zeros(2, np.int32), np.ones(2), np.ones(3), 0.1, 1e-8 * scale)
    assert d[0].rank == 2 and d[0].damping == 0.0
    assert d[0].sigma_min == pytest.approx(1e-5 * scale, rel=1e-12)
    np.testing.assert_allclose(x, [1.0, 1.0, 0.0], rtol=1e-12)


def test_a_last_level_on_some_joints_is_stacked(lib):
    """A last level of single-joint rows that leaves a joint out is no posture (M singular):
    it is stacked with the levels above and all are met exactly, the least-norm solution."""
    rng = np.random.default_rng(5)
    n = 6
    A = np.vstack([rng.standard_normal((3, n)), np.eye(n)[[2]]])
    lev = np.array([0, 0, 0, 1], np.int32)
    b = rng.standard_normal(4)
    x, d = solve(lib, A, b, lev, np.ones(4), np.ones(n), 0.1, 0.01, np.zeros((2, n)))
    ref, svs = hierarchy(A, b, lev, np.ones(4), np.ones(n))
    np.testing.assert_allclose(x, ref, atol=1e-12)
    np.testing.assert_allclose(A @ x, b, atol=1e-12)
    assert d[1].rank == 1 and d[1].sigma_min == pytest.approx(svs[1][0], rel=1e-9)


LOWER_BOUNDS_HARNESS = r"""
#include "levels_kernels.h"

/* random block lower triangular matrices: the blocks' lower bounds from the one pass over L
 * against sigma_lower_bound of each block alone, bit for bit; returns the mismatches */
int lb_mismatches(int trials) {
    unsigned long long s = 12345;
    int bad = 0;
    for (int t = 0; t < trials; ++t) {
        int nb, m[4], k = 0;
        double L[28 * 28], d[28], col[28], lbb[4], Lk[28 * 28], dk[28];
        s = s * 6364136223846793005ULL + 1442695040888963407ULL;
        nb = 1 + (int)(s >> 62);
        for (int b = 0; b < nb; ++b) {
            s = s * 6364136223846793005ULL + 1442695040888963407ULL;
            m[b] = 1 + (int)((s >> 33) % 7);
            k += m[b];
        }
        for (int j = 0; j < k; ++j)
            for (int i = 0; i < k; ++i) {
                s = s * 6364136223846793005ULL + 1442695040888963407ULL;
                double u = (double)(s >> 11) / 9007199254740992.0;
                L[i + j * k] = i < j ? 0.0 : i == j ? 0.2 + u : u - 0.5;
            }
        for (int i = 0; i < k; ++i) d[i] = 1.0 / L[i + i * k];
        const double whole = sigma_lower_bounds_blocked(L, d, k, nb, m, col, lbb);
        if (whole != sigma_lower_bound(L, d, k, 1, col)) ++bad;
        for (int b = 0, o = 0; b < nb; o += m[b++]) {
            diagonal_block(L, d, k, o, m[b], Lk, dk);
            if (lbb[b] != sigma_lower_bound(Lk, dk, m[b], 1, col)) ++bad;
        }
    }
    return bad;
}
"""


def _mismatch_counter(tmp_path, source, name):
    """The C harness ``source`` compiled with the runtime's headers: its ``int name(int)``."""
    src = tmp_path / f"{name}.c"
    src.write_text(source)
    fn = getattr(runtime_library(tmp_path / f"{name}.so", src), name)
    fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
    return fn


def test_the_stacked_levels_lower_bounds_are_each_blocks_own(tmp_path):
    """levels_met_exactly takes each stacked level's lower bound on sigma_min from the one pass
    over the stack's L (sigma_lower_bounds_blocked): the same, bit for bit, as the block's
    own pass gave before (and L's), on 300 random block lower triangular matrices."""
    assert _mismatch_counter(tmp_path, LOWER_BOUNDS_HARNESS, "lb_mismatches")(300) == 0


RUNTIME_SIZES_HARNESS = r"""
#include "levels_kernels.h"

/* the plain loops that levels.c's kernels at run-time sizes (LEVELS_LANES: four columns of
 * L^-1 in one pass, the column updates in lanes) must equal bit for bit */
static double ref_lower_bound(const double* S, const double* d, int k, int lower) {
    double f = 0.0, col[40];
    for (int j = 0; j < k; ++j) {
        if (lower) {
            for (int i = j; i < k; ++i) col[i] = 0.0;
            col[j] = 1.0;
            for (int c = j; c < k; ++c) {
                double xc = col[c] *= d[c];
                for (int i = c + 1; i < k; ++i) col[i] -= S[i + c * k] * xc;
            }
            for (int c = j; c < k; ++c) f += col[c] * col[c];
        } else {
            for (int i = 0; i <= j; ++i) col[i] = 0.0;
            col[j] = 1.0;
            for (int c = j; c >= 0; --c) {
                double xc = col[c] *= d[c];
                for (int i = 0; i < c; ++i) col[i] -= S[i + c * k] * xc;
                f += xc * xc;
            }
        }
    }
    return f > 0.0 && f < INFINITY ? 1.0 / sqrt(f) : 0.0;
}

static void ref_trsv(const double* S, const double* d, int k, int lower, double* x) {
    if (lower)
        for (int j = 0; j < k; ++j) {
            double xj = x[j] *= d[j];
            for (int i = j + 1; i < k; ++i) x[i] -= S[i + j * k] * xj;
        }
    else
        for (int j = k - 1; j >= 0; --j) {
            double xj = x[j] *= d[j];
            for (int i = 0; i < j; ++i) x[i] -= S[i + j * k] * xj;
        }
}

static unsigned long long s = 2718281828ULL;
static double uniform(void) {
    s = s * 6364136223846793005ULL + 1442695040888963407ULL;
    return (double)(s >> 11) / 9007199254740992.0;
}

/* random triangles of 1 to 40 rows, lower and upper, and block lower triangles of up to four
 * blocks of 1 to 12 rows: the mismatches */
int runtime_size_mismatches(int trials) {
    int bad = 0;
    for (int t = 0; t < trials; ++t) {
        double L[40 * 40], d[40], col[40], x[40], xr[40], lbb[4];
        const int k = 1 + t % 40, lower = (t / 40) % 2;
        for (int j = 0; j < k; ++j)
            for (int i = 0; i < k; ++i) {
                const double u = uniform();
                L[i + j * k] = (lower ? i < j : i > j) ? 0.0 : i == j ? 0.2 + u : u - 0.5;
            }
        for (int i = 0; i < k; ++i) d[i] = 1.0 / L[i + i * k];
        if (sigma_lower_bound(L, d, k, lower, col) != ref_lower_bound(L, d, k, lower)) ++bad;
        for (int i = 0; i < k; ++i) x[i] = xr[i] = uniform() - 0.5;
        trsv(L, d, k, lower, 0, x);
        ref_trsv(L, d, k, lower, xr);
        for (int i = 0; i < k; ++i) bad += x[i] != xr[i];
        if (lower) {  /* as blocks: each block's bound its own triangle's */
            int nb = 0, m[4], o = 0;
            while (nb < 4 && o < k) {
                m[nb] = 1 + (int)(uniform() * 12.0);
                if (o + m[nb] > k) m[nb] = k - o;
                o += m[nb++];
            }
            if (o < k) m[nb - 1] += k - o;
            if (sigma_lower_bounds_blocked(L, d, k, nb, m, col, lbb)
                != ref_lower_bound(L, d, k, 1)) ++bad;
            for (int b = 0, r0 = 0; b < nb; r0 += m[b++]) {
                double Lk[40 * 40], dk[40];
                diagonal_block(L, d, k, r0, m[b], Lk, dk);
                if (lbb[b] != ref_lower_bound(Lk, dk, m[b], 1)) ++bad;
            }
        }
    }
    return bad;
}
"""


def test_the_run_time_size_kernels_are_the_plain_loops_bit_for_bit(tmp_path):
    """levels.c's kernels at run-time sizes compute four columns of L^-1 in one pass (the
    lower bound on sigma_min of a coupled block of more than 12 joints was a chain of
    dependent multiplies and subtractions a column) and update columns in lanes: on 800
    random triangles of 1 to 40 rows, lower and upper, and on block triangles, the bounds and
    the triangular solves are the plain loops' bit for bit."""
    assert _mismatch_counter(tmp_path, RUNTIME_SIZES_HARNESS, "runtime_size_mismatches")(800) == 0
