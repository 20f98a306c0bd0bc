"""The loops' Jacobians from the factors' screws and adjoints (itascc.model.chain_closure)
against CasADi's derivative of the residual through its chain of transforms, on every task
spec here: exact anywhere (gn's Newton step starts far from closure), and the at-closure form
(E = I) that yAB and Hu use the same to the order of the residual at closure."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from conftest import ROOT, SPECS

from itascc.model import build_model
from itascc.spec.parse import parse_spec

ALL_SPECS = sorted(p for d in (SPECS, ROOT / "tests" / "specs") for p in d.glob("*.yaml")
                   if not p.name.endswith((".scenarios.yaml", ".sweeps.yaml")))


def _factor_functions(m):
    """Per loop, each chain's factors' transforms at (q, chi_f, chi_u, p), one Function each:
    the residual's check multiplies them in numpy, apart from chain_closure's products."""
    syms = [m.q, m.chi_f, m.chi_u, m.p]
    return [tuple([ca.Function("T", syms, [ca.substitute(fac.T, m.L, m.link_fk)]) for fac in side]
                  for side in (left, right))
            for left, right in m.chains]


def _numpy_residual(factor_fns, q, f, u, p):
    """The loops' residual from the factors' transforms, multiplied and compared in numpy:
    the translation and 2 sin(theta/2) axis of E = prod(right)^-1 prod(left)."""
    out = []
    for left, right in factor_fns:
        T_left, T_right = (np.linalg.multi_dot([np.eye(4), np.eye(4)]
                                               + [np.array(fn(q, f, u, p)) for fn in side])
                           for side in (left, right))
        E = np.linalg.solve(T_right, T_left)
        R = E[:3, :3]
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        out.append(np.r_[E[:3, 3], w / np.sqrt(max(1.0 + np.trace(R), 1e-12))])
    return np.concatenate(out)


def _functions(path: Path):
    m = build_model(parse_spec(path))
    eps, f, u = m.eps, m.chi_f, m.chi_u
    zero = ca.SX.zeros(eps.numel())
    r_ad = ca.substitute(m.residual_L, eps, zero)
    J_ad = ca.substitute(ca.jacobian(m.residual_L, ca.vertcat(eps, f, u)), eps, zero)
    on_q = [ca.substitute(e, m.L, m.link_fk)
            for e in (r_ad, J_ad, m.closure_r, m.closure_J, m.closure_J0)]
    return m, ca.Function("closure", [m.q, f, u, m.p], on_q)


@pytest.mark.parametrize("path", ALL_SPECS, ids=lambda p: p.stem)
def test_the_adjoint_jacobians_are_the_residuals_derivative(path):
    rng = np.random.default_rng(0)
    m, fn = _functions(path)
    factor_fns = _factor_functions(m)
    assert len(m.chains) == len(m.loops)
    assert m.closure_J.shape == (m.residual_L.numel(),
                                 m.eps.numel() + m.chi_f.numel() + m.chi_u.numel())
    for _ in range(10):  # anywhere: far from closure, the rotation errors large
        q = m.q_nominal + 0.5 * rng.standard_normal(m.q.numel())
        f = m.chi_f_guess + 0.3 * rng.standard_normal(m.chi_f.numel())
        u = m.chi_u0 + 0.1 * rng.standard_normal(m.chi_u.numel())
        _, J_ad, r, J, J0 = (np.array(x) for x in fn(q, f, u, m.p0))
        assert np.abs(r).max() > 1e-2
        # the residual itself against the chains' factors multiplied in numpy (residual_L
        # is closure_r with the links moved: no check of r)
        np.testing.assert_allclose(r.ravel(), _numpy_residual(factor_fns, q, f, u, m.p0),
                                   rtol=0, atol=1e-11)
        for lo in range(0, r.size, 6):  # the rounding as the rotation error's conditioning
            w = r[lo + 3:lo + 6].ravel()  # 2 sin(theta/2) axis: 1 + cos(theta) = 2 - |w|^2 / 2
            cond = (2.0 - 0.5 * float(w @ w)) ** -1.5
            np.testing.assert_allclose(J[lo:lo + 6], J_ad[lo:lo + 6], rtol=0,
                                       atol=1e-13 * cond * max(1.0, np.abs(J_ad).max()))
        # the at-closure form is not the derivative away from closure
        assert np.abs(J0 - J_ad).max() > 1e-3


@pytest.mark.parametrize("path", ALL_SPECS, ids=lambda p: p.stem)
def test_at_closure_the_two_forms_agree_to_the_residuals_order(path):
    rng = np.random.default_rng(1)
    m, fn = _functions(path)
    ne, nf = m.eps.numel(), m.chi_f.numel()
    q = m.q_nominal + 0.05 * rng.standard_normal(m.q.numel())
    f, u = m.chi_f_guess.copy(), m.chi_u0
    for _ in range(30):  # Newton on the exact Jacobian (loops' blocks: J_f is block diagonal)
        _, _, r, J, _ = (np.array(x) for x in fn(q, f, u, m.p0))
        if np.abs(r).max() < 1e-13:
            break
        f = f - np.linalg.solve(J[:, ne:ne + nf], r).ravel()
    r_ad, J_ad, r, J, J0 = (np.array(x) for x in fn(q, f, u, m.p0))
    assert np.abs(r).max() < 1e-12
    scale = max(1.0, np.abs(J_ad).max())
    np.testing.assert_allclose(J0, J_ad, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-12 * scale)


def test_the_generated_controller_on_loops_of_unusual_shapes(tmp_path):
    """chain_shapes (a camera on a mid link with an uncertain mount seen from another arm
    through inverted sub-chains, a loop on one arm through two declared feature frames):
    along a closed loop with measurements the controller's loops are closed in CasADi's r
    below GN_FLOOR, its A is CasADi's there, and the estimate reaches the true mount (from
    a prior 10 mrad and 5 mm off)."""
    import itascc
    from itascc.lower import GN_FLOOR

    res = itascc.compile(ROOT / "tests" / "specs" / "chain_shapes.yaml", tmp_path)
    t, fns = itascc.load(res.path), res.lowered.functions
    c = t.controller("pinv")
    rng = np.random.default_rng(0)
    truth = t.chi_u0 + np.array([0.01, 0.005])
    q = t.q_nominal.copy()
    for k in range(400):
        z = np.asarray(t.measurements(q, truth)) + 1e-3 * rng.standard_normal(t.dims["n_z"])
        qd = np.asarray(c.step(q, z, 0.002 * k))
        d, e = c.diagnostics(), c.estimate()
        assert d["status"] == 0
        r = np.asarray(fns["gn"](q, d["chi_f"], e["chi_u"], e["p"])[0])
        assert np.abs(r).max() < GN_FLOOR
        if k % 50 == 0:
            A = np.asarray(fns["yAB"](q, d["chi_f"], e["chi_u"], e["p"])[1])
            np.testing.assert_allclose(d["A"], A, rtol=1e-12, atol=1e-12)
        q = q + 0.002 * qd
    np.testing.assert_allclose(e["chi_u"], truth, rtol=0, atol=2e-3)  # the true mount
