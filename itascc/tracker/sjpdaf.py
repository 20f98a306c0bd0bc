"""Sample-based joint probabilistic data association filter (SJPDAF; Schulz, Burgard, Fox,
Cremers, "People tracking with mobile robots using sample-based joint probabilistic data
association filters", IJRR 22(2), 2003).

Each person is a particle filter over (x, y, vx, vy), predicted with the same constant-velocity
model as the JPDAF (each particle gets a white-acceleration sample drawn from Q). The likelihood
of feature z_i under track j is the particle average

    g_ij = sum_n w_j^n N(z_i; x_j^n, R),

gated by the Mahalanobis distance to the particle mean with the particle covariance + R. The
joint association probabilities beta_ij and beta_0j come from the same exact enumeration as
the JPDAF (``jpdaf.joint_association``). The posterior of track j is then the beta-weighted
mixture of the association hypotheses, sum_i beta_ij p(x | z_i) + beta_0j p(x), so each
particle is reweighted by

    w_j^n <- w_j^n (beta_0j + sum_i beta_ij N(z_i; x_j^n, R) / g_ij)

(the first term is the no-detection hypothesis: the prediction itself), and the set is
resampled with systematic resampling from the filter's generator (deterministic given the
seed) whenever the effective sample size 1 / sum w^2 drops below half the particles (between
resamplings the weights carry over). Without features beta_0j = 1: the particles only spread
with the motion model.
"""

from __future__ import annotations

import numpy as np

from itascc.tracker.jpdaf import gaussian_gated


def systematic_resample(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices of a systematic resampling of normalised weights w (one uniform draw)."""
    n = len(w)
    u = (rng.random() + np.arange(n)) / n
    c = np.cumsum(w)
    c[-1] = 1.0
    return np.searchsorted(c, u)


class ParticleTrack:
    """The weighted particle set of one SJPDAF track."""

    resample_ess = 0.5

    def __init__(self, z: np.ndarray, pos_std: float, vel_std: float, n: int,
                 rng: np.random.Generator) -> None:
        self.rng = rng
        self.X = np.empty((n, 4))
        self.X[:, :2] = z[:2] + pos_std * rng.standard_normal((n, 2))
        self.X[:, 2:] = vel_std * rng.standard_normal((n, 2))
        self.w = np.full(n, 1.0 / n)  # normalised particle weights
        self._stats()

    def _stats(self) -> None:
        self._mean = self.w @ self.X
        d = self.X - self._mean
        self._cov = (d * self.w[:, None]).T @ d

    @property
    def mean(self) -> np.ndarray:
        return self._mean

    @property
    def cov(self) -> np.ndarray:
        return self._cov

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        L = np.linalg.cholesky(Q + 1e-12 * np.eye(4))
        self.X = self.X @ F.T + self.rng.standard_normal(self.X.shape) @ L.T
        self._stats()

    def _point_likelihoods(self, Z: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(M, N) N(z_i; x^n, R) for every feature and particle."""
        Ri = np.linalg.inv(R)
        d = Z[:, None, :] - self.X[None, :, :2]
        d2 = (d @ Ri * d).sum(axis=2)
        return np.exp(-0.5 * d2) / (2.0 * np.pi * np.sqrt(np.linalg.det(R)))

    def likelihoods(self, Z: np.ndarray, R: np.ndarray, gate: float) -> np.ndarray:
        """(M,) gated particle-average likelihoods g_ij (weighted by the particle weights)."""
        if len(Z) == 0:
            return np.zeros(0)
        inside = gaussian_gated(Z - self._mean[:2], self._cov[:2, :2] + R, gate) > 0
        g = self._point_likelihoods(Z, R) @ self.w
        return np.where(inside & (g > 1e-300), g, 0.0)

    def update(self, Z: np.ndarray, beta: np.ndarray, R: np.ndarray) -> None:
        """Reweight by the beta-mixture likelihood (beta: (M + 1,)); resample when the
        effective sample size falls below ``resample_ess`` of the particles."""
        M = len(Z)
        b0 = beta[M]
        if M == 0 or b0 >= 1.0 - 1e-12:
            return
        use = beta[:M] > 1e-9
        lik = self._point_likelihoods(Z[use], R)  # (M', N)
        g = lik @ self.w
        w = self.w * (b0 + (beta[:M][use] / np.maximum(g, 1e-300)) @ lik)
        w /= w.sum()
        if 1.0 / (w @ w) < self.resample_ess * len(w):
            self.X = self.X[systematic_resample(w, self.rng)]
            w = np.full(len(w), 1.0 / len(w))
        self.w = w
        self._stats()
