"""Number of persons in view: a discrete Bayes filter (a hidden Markov model) over n = 0..N_max.

Transition: between scans a person enters with probability ``p_enter`` (n -> n + 1) and one
leaves with probability ``p_leave`` (n -> n - 1), else n stays. Observation: the number m of
features in the scan given n persons, of whom ``n_hidden`` are known to be occluded (the
tracker predicts them behind a nearer object): each of the n - n_hidden visible persons gives a
feature with probability P_D, and clutter adds a Poisson(mu_c) number of features,

    P(m | n) = sum_d Binomial(d; n - n_hidden, P_D) Poisson(m - d; mu_c).

The MAP n drives the tracker's track confirmation and deletion (Schulz et al. 2003 estimate
the number of persons in the same spirit; they use a Bayes filter over the number of tracks).
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

from itascc.errors import InputError


class PersonCount:
    def __init__(self, n_max: int = 8, p_enter: float = 0.02, p_leave: float = 0.02,
                 p_d: float = 0.9, clutter_rate: float = 0.2) -> None:
        if n_max < 1 or not (0 <= p_enter < 0.5 and 0 <= p_leave < 0.5):
            raise InputError("the count model needs n_max >= 1 and p_enter, p_leave < 0.5")
        self.n_max = n_max
        self.p_d = p_d
        self.clutter_rate = clutter_rate
        n = n_max + 1
        A = np.zeros((n, n))  # A[a, b] = P(n_t = b | n_{t-1} = a)
        for a in range(n):
            up = p_enter if a < n_max else 0.0
            down = p_leave if a > 0 else 0.0
            A[a, a] = 1.0 - up - down
            if a < n_max:
                A[a, a + 1] = up
            if a > 0:
                A[a, a - 1] = down
        self.A = A
        self.belief = np.full(n, 1.0 / n)

    def likelihood(self, m: int, n_hidden: int = 0) -> np.ndarray:
        """(n_max + 1,) P(m features | n persons) for every n."""
        ns = np.arange(self.n_max + 1)
        vis = np.maximum(ns - n_hidden, 0)
        d = np.arange(m + 1)
        nn, dd = vis[:, None], d[None, :]
        ok = dd <= nn
        k = np.where(ok, dd, 0)
        ln_binom = (gammaln(nn + 1.0) - gammaln(k + 1.0) - gammaln(np.where(ok, nn - dd, 0) + 1.0)
                    + k * np.log(self.p_d) + (nn - k) * np.log1p(-self.p_d))
        pd = np.where(ok, np.exp(ln_binom), 0.0)  # (n, d) Binomial(d; n_visible, P_D)
        c = m - d
        pc = np.exp(c * np.log(self.clutter_rate) - self.clutter_rate - gammaln(c + 1.0))
        return pd @ pc

    def update(self, m: int, n_hidden: int = 0) -> int:
        """One scan with m features; returns the MAP number of persons."""
        b = self.belief @ self.A
        b = b * self.likelihood(int(m), int(n_hidden))
        s = b.sum()
        self.belief = b / s if s > 0 else np.full_like(b, 1.0 / len(b))
        return self.map

    @property
    def map(self) -> int:
        return int(np.argmax(self.belief))
