"""Foreground selection for a 2-D laser scanner: a per-beam model of the static environment.

Each beam k has a learned model of what the empty cell returns (learned from scans of the empty
cell, after the beam-based sensor models of Thrun, Burgard, Fox, *Probabilistic Robotics*,
ch. 6.3):

    p(r | env)  = (1 - f_k) [(1 - eps) N(r; mu_k, s_k^2) + eps U(r; 0, r_max)]    r < r_max
    P(r_max | env) = f_k                                  (the beam hit nothing: max range)

with mu_k, s_k the mean and spread of the beam's learned hits (s_k floored at ``sigma_min``) and
f_k the (Laplace-smoothed) fraction of max-range readings. An object in front of the
environment (a person) gives a short reading, uniform in front of the learned range:

    p(r | fg) = (1 - eps_fg) U(r; 0, mu_k)  +  eps_fg U(r; 0, r_max),   P(r_max | fg) = eps_fg.

With a prior P(fg) the posterior P(fg | r) = P(fg) p(r|fg) / (P(fg) p(r|fg) + P(env) p(r|env))
is the probability that the reading is *not* the environment; a beam is foreground when it is
>= the user's threshold ``p_ud``. NaN readings are missing beams: never foreground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from itascc.errors import InputError

_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


def check_ranges(ranges: object, n_beams: int, what: str = "ranges") -> np.ndarray:
    """``ranges`` as a float (n_beams,) array, or InputError; NaN entries are kept (missing)."""
    try:
        r = np.asarray(ranges, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be an array of numbers: {exc}", value=ranges) from None
    if r.shape != (n_beams,):
        raise InputError(f"{what} must have shape ({n_beams},), got {r.shape}", value=r.shape)
    if np.any(np.isinf(r)) or np.any(r[~np.isnan(r)] < 0):
        raise InputError(f"{what} must be finite and non-negative (NaN marks a missing beam)")
    return r


@dataclass(frozen=True)
class BackgroundModel:
    """Per-beam mixture model of the empty cell (see the module docstring)."""

    mu: np.ndarray  # (n_beams,) learned range of the environment (r_max where nothing is hit)
    sigma: np.ndarray  # (n_beams,) spread of the environment's readings
    f_max: np.ndarray  # (n_beams,) probability of a max-range reading from the environment
    range_max: float
    eps: float = 2e-3  # environment outlier weight (uniform over the whole range)
    eps_fg: float = 1e-3  # foreground outlier weight
    prior_fg: float = 0.1  # prior probability that a beam sees something that is not the cell

    @property
    def n_beams(self) -> int:
        return int(self.mu.shape[0])

    @classmethod
    def learn(cls, empty_scans: np.ndarray, range_max: float, sigma_min: float = 0.03,
              **kwargs: float) -> BackgroundModel:
        """The model from (k, n_beams) scans of the empty cell; readings >= range_max (within
        1 mm) count as max-range. NaN readings are ignored."""
        S = np.asarray(empty_scans, dtype=float)
        if S.ndim == 1:
            S = S[None, :]
        if S.ndim != 2 or S.shape[0] < 1 or S.shape[1] < 1:
            raise InputError(f"empty_scans must be (k, n_beams), got shape {S.shape}",
                             value=S.shape)
        if not np.isfinite(range_max) or range_max <= 0:
            raise InputError(f"range_max must be positive, got {range_max}", value=range_max)
        valid = ~np.isnan(S)
        is_max = valid & (S >= range_max - 1e-3)
        hit = valid & ~is_max
        n_valid = valid.sum(axis=0)
        n_hit = hit.sum(axis=0)
        f_max = (is_max.sum(axis=0) + 0.5) / (n_valid + 1.0)  # Laplace (Jeffreys) smoothing
        Sh = np.where(hit, S, 0.0)
        mu = np.where(n_hit > 0, Sh.sum(axis=0) / np.maximum(n_hit, 1), range_max)
        var = np.where(hit, (S - mu) ** 2, 0.0).sum(axis=0) / np.maximum(n_hit - 1, 1)
        sigma = np.maximum(np.sqrt(var), sigma_min)
        return cls(mu=mu, sigma=sigma, f_max=f_max, range_max=float(range_max), **kwargs)

    def posterior(self, ranges: np.ndarray) -> np.ndarray:
        """(n_beams,) P(not environment | r) per beam; 0 for NaN (missing) beams."""
        r = check_ranges(ranges, self.n_beams)
        missing = np.isnan(r)
        r = np.where(missing, self.range_max, r)
        at_max = r >= self.range_max - 1e-3
        z = (r - self.mu) / self.sigma
        gauss = np.exp(-0.5 * z * z - _LOG_SQRT_2PI) / self.sigma
        u_all = 1.0 / self.range_max
        p_env = (1.0 - self.f_max) * ((1.0 - self.eps) * gauss + self.eps * u_all)
        in_front = r < self.mu
        p_fg = (1.0 - self.eps_fg) * np.where(in_front, 1.0 / np.maximum(self.mu, 1e-6), 0.0)
        p_fg = p_fg + self.eps_fg * u_all
        p_env = np.where(at_max, self.f_max, p_env)
        p_fg = np.where(at_max, self.eps_fg, p_fg)
        num = self.prior_fg * p_fg
        post = num / (num + (1.0 - self.prior_fg) * p_env)
        post[missing] = 0.0
        return post

    def select(self, ranges: np.ndarray, p_ud: float = 0.9) -> np.ndarray:
        """(n_beams,) bool: the beams with P(not environment | r) >= p_ud."""
        if not 0.0 < p_ud <= 1.0:
            raise InputError(f"p_ud must be in (0, 1], got {p_ud}", value=p_ud)
        return self.posterior(ranges) >= p_ud


def beam_points(ranges: np.ndarray, angles: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(n, 2) world points of beams with ranges r along world headings ``angles`` from
    ``origin``."""
    o = np.asarray(origin, dtype=float)
    return np.stack([o[0] + ranges * np.cos(angles), o[1] + ranges * np.sin(angles)], axis=1)
