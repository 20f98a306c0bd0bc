"""The levels' least-squares solver (itascc/csrc/levels.c) alone, built into a shared library
as the runtime's object cache builds it (it reads no task configuration): its diagnostics,
which the controller reports per level, against numpy's SVD."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from conftest import CSRC, runtime_library

# levels.c calls the task's fixed-size first level where a task compiles one (levels_fixed.c);
# here no size is fixed, so that every level runs through levels.c itself
NO_FIXED = """#include "levels.h"
const int itascc_gram_fixed_n = 0;
int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
    (void)ws; (void)Z; (void)eps; (void)wl; (void)xs; (void)d;
    return 0;
}
"""


class Diag(ctypes.Structure):
    _fields_ = [("rank", ctypes.c_int), ("rows", ctypes.c_int), ("iterations", ctypes.c_int),
                ("sigma_min", ctypes.c_double), ("damping", ctypes.c_double),
                ("residual", ctypes.c_double)]


class Work(ctypes.Structure):
    _fields_ = [(f, ctypes.c_void_p) for f in ("Z", "Zn", "GT", "T", "S", "Sc", "bt", "tau", "v",
                                               "xs", "as_", "t", "perm", "nz")]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("levels")
    (tmp / "no_fixed.c").write_text(NO_FIXED)
    so = runtime_library(tmp / "liblevels.so", CSRC / "levels.c", tmp / "no_fixed.c")
    so.itascc_level_work_doubles.restype = ctypes.c_size_t
    so.itascc_level_work_doubles.argtypes = [ctypes.c_int, ctypes.c_int]
    p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    so.itascc_level_work_carve.argtypes = [p, p, i, i]
    so.itascc_solve_levels.argtypes = [p, i, i, i, p, p, p, i, p, d, d, p, p, p, p]
    return so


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
@pytest.mark.parametrize("m", [4, 9])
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
