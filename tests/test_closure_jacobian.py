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
    assert m.closure_J.shape == (m.residual_L.numel(),
                                 m.eps.numel() + m.chi_f.numel() + m.chi_u.numel())
    for _ in range(10):  # anywhere: far from closure, the rotation errors large
        q = m.q_nominal + 0.5 * rng.standard_normal(m.q.numel())
        f = m.chi_f_guess + 0.3 * rng.standard_normal(m.chi_f.numel())
        u = m.chi_u0 + 0.1 * rng.standard_normal(m.chi_u.numel())
        r_ad, J_ad, r, J, J0 = (np.array(x) for x in fn(q, f, u, m.p0))
        assert np.abs(r).max() > 1e-2
        np.testing.assert_allclose(r, r_ad, rtol=0, atol=1e-13)
        np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-12 * max(1.0, np.abs(J_ad).max()))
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
