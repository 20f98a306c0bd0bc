"""Variational Bayesian Gaussian mixture for 2-D points (Bishop, *Pattern Recognition and
Machine Learning*, 2006, section 10.2).

The mixture weights have a Dirichlet prior Dir(pi | alpha0) and each component's mean and
precision a Gaussian-Wishart prior N(mu | m0, (beta0 Lambda)^-1) W(Lambda | W0, nu0). The
factorised posterior q(Z) q(pi) q(mu, Lambda) is found by coordinate ascent on the evidence lower
bound (Bishop eqs. 10.46-10.63; the bound is eqs. 10.70-10.77), iterated until the bound changes
by less than ``tol`` (relative). With a small alpha0 the posterior weight of a component that
explains no data goes to zero (automatic relevance determination), so starting with more
components than needed (``k_max``) the mixture itself chooses how many it uses; components with
an expected count N_k below ``min_count`` are dropped at the end.

Every quantity is vectorised over components and points; the 2x2 matrices are inverted in
closed form. Initialisation is either given (means, e.g. warm-started or from a pre-segmentation
of the scan) or k-means++ with a seeded generator, so fits are deterministic.

For people tracking the Wishart prior's expected covariance E[Lambda]^-1 = W0^-1 / nu0 is set
to ``scale**2 I`` with ``scale`` about a person's size (0.2 m): a component then prefers to cover
both legs of one person, and two components on one person cost more bound than they gain.
``merge_close`` additionally moment-matches components whose means are closer than a leg spacing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import digamma, gammaln

from itascc.errors import InputError

_LN2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class VBPrior:
    alpha0: float = 1e-3  # Dirichlet concentration: small, so unused components die
    beta0: float = 1e-2  # precision scale of the prior on the means (weak)
    nu0: float = 5.0  # Wishart degrees of freedom (> D - 1); larger = stronger shape prior
    scale: float = 0.2  # m, prior expected component standard deviation (a person's size)


@dataclass
class VBResult:
    means: np.ndarray  # (K, 2) posterior means m_k of the kept components
    covs: np.ndarray  # (K, 2, 2) posterior expected covariances E[Lambda_k^-1]
    counts: np.ndarray  # (K,) expected number of points N_k
    weights: np.ndarray  # (K,) expected mixture weights E[pi_k]
    labels: np.ndarray  # (N,) index into the kept components (most responsible), -1 if none
    bound: float  # final lower bound
    n_iter: int


def kmeans_pp(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding: (min(k, N), 2) initial means picked among the points."""
    n = len(X)
    k = min(k, n)
    centers = [X[rng.integers(n)]]
    d2 = np.sum((X - centers[0]) ** 2, axis=1)
    for _ in range(1, k):
        tot = d2.sum()
        if tot <= 0:
            break
        c = X[rng.choice(n, p=d2 / tot)]
        centers.append(c)
        d2 = np.minimum(d2, np.sum((X - c) ** 2, axis=1))
    return np.array(centers)


def _ln_b(logdet_w: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """ln B(W, nu) of the Wishart normaliser (Bishop B.79), D = 2."""
    return -0.5 * nu * logdet_w - (nu * np.log(2.0) + 0.5 * np.log(np.pi)
                                   + gammaln(0.5 * nu) + gammaln(0.5 * (nu - 1.0)))


def _ln_c(alpha: np.ndarray) -> float:
    return float(gammaln(alpha.sum()) - gammaln(alpha).sum())


def fit(X: np.ndarray, k_max: int = 8, init: np.ndarray | None = None,
        prior: VBPrior | None = None, max_iter: int = 200, tol: float = 1e-5,
        min_count: float = 1.0, seed: int = 0) -> VBResult:
    """Fit the VB mixture to (N, 2) points; see the module docstring."""
    pr = prior or VBPrior()
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 2:
        raise InputError(f"points must be (N, 2), got shape {X.shape}", value=X.shape)
    if not np.all(np.isfinite(X)):
        raise InputError("points must be finite")
    n = len(X)
    if n == 0:
        return VBResult(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0),
                        np.zeros(0, dtype=int), 0.0, 0)
    if init is None:
        mu0 = kmeans_pp(X, k_max, np.random.default_rng(seed))
    else:
        mu0 = np.asarray(init, dtype=float).reshape(-1, 2)[:k_max]
    K = len(mu0)
    # initial responsibilities: hard assignment to the nearest initial mean
    d2 = np.sum((X[:, None, :] - mu0[None, :, :]) ** 2, axis=2)
    R = np.zeros((n, K))
    R[np.arange(n), np.argmin(d2, axis=1)] = 1.0

    m0x, m0y = (float(v) for v in X.mean(axis=0))
    a0, b0, nu0 = pr.alpha0, pr.beta0, pr.nu0
    w0inv = nu0 * pr.scale ** 2  # W0^-1 = w0inv I
    lnb0 = float(_ln_b(np.array(-2.0 * np.log(w0inv)), np.array(nu0)))
    lnc0 = _ln_c(np.full(K, a0))
    x, y = X[:, 0], X[:, 1]
    # the sufficient statistics of a point, and the terms of a quadratic form in it: the
    # M-step and the E-step are then one matrix product each
    stats = np.stack([np.ones(n), x, y, x * x, x * y, y * y], axis=1)
    ln2 = np.log(2.0)
    const_b = 2.0 * np.log(b0 / (2.0 * np.pi))
    bound_prev = -np.inf
    ent = 0.0  # sum R ln R of the current responsibilities (hard at the start: 0)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        # M-step (Bishop 10.51-10.53, 10.58, 10.60-10.63); symmetric 2x2 matrices are kept
        # as their (xx, xy, yy) entries
        Nk, sx, sy, sxx, sxy, syy = (R.T @ stats).T
        Nk = Nk + 1e-12
        xb, yb = sx / Nk, sy / Nk
        sxx, sxy, syy = sxx - Nk * xb * xb, sxy - Nk * xb * yb, syy - Nk * yb * yb  # N_k S_k
        alpha = a0 + Nk
        beta = b0 + Nk
        mx = (b0 * m0x + Nk * xb) / beta
        my = (b0 * m0y + Nk * yb) / beta
        ex, ey = xb - m0x, yb - m0y
        c = b0 * Nk / beta
        vxx = w0inv + sxx + c * ex * ex  # W_k^-1
        vxy = sxy + c * ex * ey
        vyy = w0inv + syy + c * ey * ey
        det_v = vxx * vyy - vxy * vxy
        wxx, wxy, wyy = vyy / det_v, -vxy / det_v, vxx / det_v  # W_k
        logdet_w = -np.log(det_v)
        nu = nu0 + Nk
        # digamma and ln Gamma of [nu / 2, (nu - 1) / 2, alpha, sum alpha] in one call each
        args = np.concatenate([0.5 * nu, 0.5 * (nu - 1.0), alpha, [alpha.sum()]])
        dg, lg = digamma(args), gammaln(args)
        eln_lam = dg[:K] + dg[K:2 * K] + 2.0 * ln2 + logdet_w
        eln_pi = dg[2 * K:3 * K] - dg[3 * K]
        ln_b = -0.5 * nu * logdet_w - (nu * ln2 + 0.5 * np.log(np.pi) + lg[:K] + lg[K:2 * K])
        ln_c = lg[3 * K] - lg[2 * K:3 * K].sum()
        # lower bound (Bishop 10.70-10.77) with the current q(Z) and the new q(pi, mu, Lambda)
        fx, fy = xb - mx, yb - my
        gx, gy = mx - m0x, my - m0y
        q_fit = wxx * fx * fx + 2.0 * wxy * fx * fy + wyy * fy * fy
        q_pri = wxx * gx * gx + 2.0 * wxy * gx * gy + wyy * gy * gy
        tr_sw = sxx * wxx + 2.0 * sxy * wxy + syy * wyy
        H = -ln_b - 0.5 * (nu - 3.0) * eln_lam + nu  # Wishart entropies
        per_k = (0.5 * (Nk * (eln_lam - 2.0 / beta - nu * q_fit - 2.0 * _LN2PI) - nu * tr_sw)
                 + Nk * eln_pi  # E[ln p(Z | pi)]
                 + 0.5 * (const_b + eln_lam - 2.0 * b0 / beta - b0 * nu * q_pri
                          - nu * w0inv * (wxx + wyy))
                 + 0.5 * (nu0 - 3.0) * eln_lam
                 - (alpha - 1.0) * eln_pi
                 - (0.5 * eln_lam + np.log(beta / (2.0 * np.pi)) - 1.0 - H))
        bound = float(per_k.sum() + lnc0 + (a0 - 1.0) * eln_pi.sum() + K * lnb0
                      - ent - ln_c)
        # E-step (Bishop 10.46, 10.64-10.67): ln rho_nk = a_k - nu_k / 2 (x - m_k)^T W_k (.)
        a_k = eln_pi + 0.5 * eln_lam - 1.0 / beta
        lx, ly = wxx * mx + wxy * my, wxy * mx + wyy * my  # W_k m_k
        coef = -0.5 * nu * np.array([mx * lx + my * ly, -2.0 * lx, -2.0 * ly, wxx, 2.0 * wxy,
                                     wyy])
        coef[0] = coef[0] + a_k
        ln_rho = stats @ coef
        ln_rho -= ln_rho.max(axis=1, keepdims=True)
        R = np.exp(ln_rho)
        tot = R.sum(axis=1, keepdims=True)
        R /= tot
        ent = float((R * (ln_rho - np.log(tot))).sum())
        if abs(bound - bound_prev) <= tol * abs(bound):
            break
        bound_prev = bound
    m = np.stack([mx, my], axis=1)
    Winv = np.stack([vxx, vxy, vxy, vyy], axis=1).reshape(K, 2, 2)
    keep = Nk >= min_count
    covs = Winv[keep] / (nu[keep] - 3.0)[:, None, None]  # E[Lambda^-1] = W^-1 / (nu - D - 1)
    idx = np.full(K, -1)
    idx[keep] = np.arange(int(keep.sum()))
    labels = idx[np.argmax(R, axis=1)] if keep.any() else np.full(n, -1)
    return VBResult(means=m[keep], covs=covs, counts=Nk[keep],
                    weights=(alpha / alpha.sum())[keep], labels=labels, bound=bound,
                    n_iter=it)


def merge_close(means: np.ndarray, covs: np.ndarray, counts: np.ndarray,
                dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moment-match groups of components whose means are within ``dist`` of each other
    (single linkage): the legs of one person become one feature."""
    K = len(means)
    if K < 2 or dist <= 0:
        return means, covs, counts
    parent = np.arange(K)

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    close = np.sum((means[:, None, :] - means[None, :, :]) ** 2, axis=2) < dist * dist
    for i, j in zip(*np.nonzero(np.triu(close, 1))):
        parent[root(int(i))] = root(int(j))
    roots = np.array([root(i) for i in range(K)])
    groups = np.unique(roots)
    if len(groups) == K:
        return means, covs, counts
    G = (roots[None, :] == groups[:, None]).astype(float)  # (G, K)
    n_g = G @ counts
    w = G * counts[None, :] / n_g[:, None]
    mu_g = w @ means
    d = means[None, :, :] - mu_g[:, None, :]  # (G, K, 2)
    cov_g = np.einsum("gk,kij->gij", w, covs) + np.einsum("gk,gki,gkj->gij", w, d, d)
    return mu_g, cov_g, n_g
