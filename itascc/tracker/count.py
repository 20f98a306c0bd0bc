"""Number of persons in view: a discrete Bayes filter (a hidden Markov model) over n = 0..N_max.

Transition: between scans a person enters with probability ``p_enter`` (n -> n + 1) and one
leaves with probability ``p_leave`` (n -> n - 1), else n stays. Observation: the number m of
features in the scan given n persons. Person k gives a feature with probability p_k: the
tracker's detection probability of its k-th most detectable confirmed track (small for a track
predicted behind a nearer object or out of view), P_D for persons beyond the known tracks;
clutter adds a Poisson(mu_c) number of features,

    P(m | n) = sum_d PoissonBinomial(d; p_1..p_n) Poisson(m - d; mu_c).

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

    def likelihood(self, m: int, p_tracks: np.ndarray | None = None) -> np.ndarray:
        """(n_max + 1,) P(m features | n persons) for every n. ``p_tracks`` are the detection
        probabilities of the known (confirmed) tracks, e.g. small for an occluded one: with n
        persons the n most detectable of them are present (the others have left) and persons
        beyond the known tracks are detected with P_D. The number of detections is then
        Poisson-binomial; clutter adds Poisson(mu_c) features."""
        pk = np.sort(np.asarray(p_tracks if p_tracks is not None else [], dtype=float))[::-1]
        c = m - np.arange(m + 1)
        clut = np.exp(c * np.log(self.clutter_rate) - self.clutter_rate - gammaln(c + 1.0))
        out = np.empty(self.n_max + 1)
        dist = np.zeros(m + 2)  # P(d detections), d = 0..m, and the mass beyond m
        dist[0] = 1.0
        for n in range(self.n_max + 1):
            out[n] = dist[:m + 1] @ clut
            p = pk[n] if n < len(pk) else self.p_d
            shifted = np.concatenate([[0.0], dist[:-1]])
            shifted[-1] += dist[-1]
            dist = (1.0 - p) * dist + p * shifted
        return out

    def update(self, m: int, p_tracks: np.ndarray | None = None) -> int:
        """One scan with m features; returns the MAP number of persons."""
        b = self.belief @ self.A
        b = b * self.likelihood(int(m), p_tracks)
        s = b.sum()
        self.belief = b / s if s > 0 else np.full_like(b, 1.0 / len(b))
        return self.map

    @property
    def map(self) -> int:
        return int(np.argmax(self.belief))
