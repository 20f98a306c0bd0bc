"""The contour's image as a natural cubic spline through a set of knots, parametrised by the
chord length between knots (an arc-length parametrisation to second order), with linear
extrapolation along the end tangents. Reference: Smits et al., iTASC, Sec. VI-B."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from itascc.errors import InputError


class EdgeSpline:
    def __init__(self, knots: np.ndarray) -> None:
        knots = np.asarray(knots, dtype=float)
        if knots.ndim != 2 or knots.shape[1] != 2 or len(knots) < 3:
            raise InputError("a spline needs (n >= 3, 2) knots", value=knots.shape)
        seg = np.linalg.norm(np.diff(knots, axis=0), axis=1)
        if np.any(seg < 1e-6):
            raise InputError("coincident spline knots")
        self.knots = knots
        self.s = np.r_[0.0, np.cumsum(seg)]
        self.length = float(self.s[-1])
        self._cs = CubicSpline(self.s, knots, bc_type="natural")
        self._d1 = self._cs.derivative(1)
        self._d2 = self._cs.derivative(2)

    def point(self, s: np.ndarray | float) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        sc = np.clip(s, 0.0, self.length)
        p = self._cs(sc)
        lo, hi = s < 0.0, s > self.length
        if np.any(lo) or np.any(hi):  # linear beyond the ends
            p = np.array(p, copy=True)
            t0, t1 = self.tangent(0.0), self.tangent(self.length)
            p[lo] = self.knots[0] + s[lo][..., None] * t0
            p[hi] = self.knots[-1] + (s[hi] - self.length)[..., None] * t1
        return p

    def d1(self, s: np.ndarray | float) -> np.ndarray:
        return self._d1(np.clip(s, 0.0, self.length))

    def d2(self, s: np.ndarray | float) -> np.ndarray:
        return self._d2(np.clip(s, 0.0, self.length))

    def tangent(self, s: np.ndarray | float) -> np.ndarray:
        d = self.d1(s)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def normal(self, s: np.ndarray | float) -> np.ndarray:
        """The tangent turned by +90 degrees in the image (u, v)."""
        t = self.tangent(s)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature in 1/px, positive turning from u towards v."""
        a, b = self.d1(s), self.d2(s)
        return (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]) / np.linalg.norm(a, axis=-1) ** 3

    def closest(self, p: np.ndarray, n: int = 200) -> tuple[float, float]:
        """(parameter, distance) of the spline point closest to p (the spline's span only)."""
        s = np.linspace(0.0, self.length, n)
        d = np.linalg.norm(self.point(s) - p, axis=1)
        i = int(np.argmin(d))
        fine = np.linspace(s[max(i - 1, 0)], s[min(i + 1, n - 1)], 41)
        d = np.linalg.norm(self.point(fine) - p, axis=1)
        j = int(np.argmin(d))
        return float(fine[j]), float(d[j])
