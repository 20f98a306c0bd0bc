"""Joint probabilistic data association filter (JPDAF) with constant-velocity Kalman filters
(Bar-Shalom and Fortmann, *Tracking and Data Association*, 1988; Fortmann, Bar-Shalom,
Scheffe, IEEE J. Oceanic Eng. 1983).

Each person is a Kalman filter on the state (x, y, vx, vy) with the constant-velocity motion
model and white-acceleration process noise of spectral density ``q`` (m^2/s^3). At a scan the
features z_i that fall in a track's validation gate (squared Mahalanobis distance below
``gate``) are candidates for it. A joint association event theta assigns each track at most one
feature and each feature at most one track (the rest is clutter); its posterior is

    P(theta | Z) ~ prod_{(i, j) in theta} P_D^j g_ij / lambda  prod_{j undetected} (1 - P_D^j P_G)

with g_ij = N(z_i; H x_j, S_j), the clutter density lambda (1/m^2) and the gate probability
P_G. The events are enumerated exactly (``joint_association``, gated, depth-first) and summed
into the marginal probabilities beta_ij (feature i is track j's) and beta_0j (no feature is);
tracks that share no gated feature form clusters whose events are enumerated apart (the
joint probability factorises over them).
The JPDA update then uses the combined innovation nu_j = sum_i beta_ij nu_ij:

    x_j <- x_j + K_j nu_j
    P_j <- beta_0j P_j + (1 - beta_0j) (P_j - K_j S_j K_j^T)
           + K_j (sum_i beta_ij nu_ij nu_ij^T - nu_j nu_j^T) K_j^T       (spread of innovations)

A track with no feature is only predicted: its covariance grows with the motion model, which
carries it through occlusions. ``joint_association`` is shared with the sample-based SJPDAF.
"""

from __future__ import annotations

import numpy as np

from itascc.errors import InputError

H = np.hstack([np.eye(2), np.zeros((2, 2))])


def cv_model(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of the constant-velocity model over dt with white acceleration density q."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    q3, q2, q1 = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
    Q = np.array([[q3, 0, q2, 0], [0, q3, 0, q2], [q2, 0, q1, 0], [0, q2, 0, q1]])
    return F, Q


def joint_association(g: np.ndarray, p_d: np.ndarray | float, clutter: float,
                      p_g: float = 1.0) -> np.ndarray:
    """Marginal association probabilities of the JPDAF by exact enumeration of the feasible
    joint events.

    g: (T, M) likelihood g_ij of feature i under track j (transposed: row = track), zero where
    the feature is outside the track's gate; p_d: detection probability, scalar or (T,) per
    track; clutter: the clutter density lambda; p_g: the gate probability.
    Returns beta (T, M + 1): beta[j, i] for feature i, beta[j, M] for "no feature".
    """
    g = np.asarray(g, dtype=float)
    if g.ndim != 2:
        raise InputError(f"g must be (tracks, features), got shape {g.shape}")
    T, M = g.shape
    if clutter <= 0:
        raise InputError(f"the clutter density must be positive, got {clutter}")
    pd = np.broadcast_to(np.asarray(p_d, dtype=float), (T,))
    # factor of each (track, choice): feature i -> P_D g / lambda, none -> 1 - P_D P_G
    fac = np.empty((T, M + 1))
    fac[:, :M] = pd[:, None] * g / clutter
    fac[:, M] = 1.0 - pd * p_g
    beta = np.zeros((T, M + 1))
    if T == 0:
        return beta
    gated = g > 0
    # tracks that share no gated feature (even through others) are independent: the joint
    # events factorise over these clusters, so each is enumerated on its own
    cluster = np.arange(T)
    for i in range(M):
        js = np.nonzero(gated[:, i])[0]
        if len(js) > 1:
            cluster[np.isin(cluster, cluster[js])] = cluster[js[0]]
    for c in np.unique(cluster):
        _enumerate(fac, gated, np.nonzero(cluster == c)[0], beta)
    return beta


def _enumerate(fac: np.ndarray, gated: np.ndarray, tracks: np.ndarray, beta: np.ndarray) -> None:
    """Add the marginals of one cluster of tracks to beta (depth-first over the feasible
    events: each track one of its gated features or none, no feature used twice)."""
    M = gated.shape[1]
    options = [[M] + [int(i) for i in np.nonzero(gated[j])[0]] for j in tracks]
    T = len(tracks)
    events: list[list[int]] = []
    stack: list[tuple[int, list[int], int]] = [(0, [], 0)]
    while stack:
        k, chosen, used = stack.pop()
        if k == T:
            events.append(chosen)
            continue
        for i in options[k]:
            if i == M or not used >> i & 1:
                stack.append((k + 1, chosen + [i], used | (1 << i) if i < M else used))
    E = np.array(events, dtype=int)  # (n_events, T)
    w = np.prod(fac[tracks[None, :], E], axis=1)
    w /= w.sum()
    for k, j in enumerate(tracks):
        np.add.at(beta[j], E[:, k], w)


class KalmanTrack:
    """The Kalman state of one JPDAF track."""

    def __init__(self, z: np.ndarray, pos_std: float, vel_std: float) -> None:
        self.x = np.array([z[0], z[1], 0.0, 0.0])
        self.P = np.diag([pos_std ** 2, pos_std ** 2, vel_std ** 2, vel_std ** 2])

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    @property
    def mean(self) -> np.ndarray:
        return self.x

    @property
    def cov(self) -> np.ndarray:
        return self.P

    def innovation(self, Z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(innovations (M, 2), S (2, 2)) of features Z against the predicted position."""
        S = self.P[:2, :2] + R
        return Z - self.x[:2], S

    def likelihoods(self, Z: np.ndarray, R: np.ndarray, gate: float) -> np.ndarray:
        """(M,) gated g_ij = N(z_i; H x, S), zero outside the gate."""
        return gaussian_gated(*self.innovation(Z, R), gate)

    def update(self, Z: np.ndarray, beta: np.ndarray, R: np.ndarray) -> None:
        """JPDA update with this track's row of beta (M + 1,)."""
        M = len(Z)
        b0 = beta[M]
        if M == 0 or b0 >= 1.0 - 1e-12:
            return
        nu_i, S = self.innovation(Z, R)
        b = beta[:M]
        K = self.P[:, :2] @ np.linalg.inv(S)
        nu = b @ nu_i
        spread = (nu_i * b[:, None]).T @ nu_i - np.outer(nu, nu)
        self.x = self.x + K @ nu
        Pc = self.P - K @ S @ K.T
        self.P = b0 * self.P + (1.0 - b0) * Pc + K @ spread @ K.T
        self.P = 0.5 * (self.P + self.P.T)


def gaussian_gated(nu: np.ndarray, S: np.ndarray, gate: float) -> np.ndarray:
    """(M,) N(nu; 0, S) for innovations nu (M, 2), zero where nu^T S^-1 nu > gate."""
    Si = np.linalg.inv(S)
    d2 = np.einsum("mi,ij,mj->m", nu, Si, nu)
    g = np.exp(-0.5 * d2) / (2.0 * np.pi * np.sqrt(np.linalg.det(S)))
    g[d2 > gate] = 0.0
    return g
