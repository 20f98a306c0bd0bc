"""The contour's image as a natural cubic spline through a set of knots, parametrised by the
chord length between knots (an arc-length parametrisation to second order), with linear
extrapolation along the end tangents. Reference: Smits et al., iTASC, Sec. VI-B.

The spline is solved here rather than by scipy's CubicSpline (the same natural spline, to
rounding): the tracker builds a few per camera frame, and scipy's construction costs about
0.45 ms of checks and objects for a dozen knots, ten times the arithmetic."""

from __future__ import annotations

import numpy as np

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
        # the second derivatives m at the knots (zero at the ends): the tridiagonal system
        # h[i-1] m[i-1] + 2 (h[i-1] + h[i]) m[i] + h[i] m[i+1] = 6 (slope[i] - slope[i-1])
        h = seg
        slope = np.diff(knots, axis=0) / h[:, None]
        n = len(knots)
        m = np.zeros((n, 2))  # n >= 3: at least one interior knot
        T = np.diag(2.0 * (h[:-1] + h[1:]))
        i = np.arange(n - 3)
        T[i, i + 1] = h[1:-1]
        T[i + 1, i] = h[1:-1]
        m[1:-1] = np.linalg.solve(T, 6.0 * np.diff(slope, axis=0))
        # per interval: p(s_i + t) = knots[i] + b t + c t^2 + d t^3
        self._b = slope - h[:, None] * (2.0 * m[:-1] + m[1:]) / 6.0
        self._c = 0.5 * m[:-1]
        self._d = (m[1:] - m[:-1]) / (6.0 * h[:, None])

    def _at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """The interval of each (clipped) s and the offset t into it (PPoly's convention: a
        knot belongs to the interval on its right, the last knot to the last interval)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        return i, (s - self.s[i])[..., None]

    def _eval(self, s: np.ndarray | float) -> np.ndarray:
        i, t = self._at(s)
        return self.knots[i] + t * (self._b[i] + t * (self._c[i] + t * self._d[i]))

    def point(self, s: np.ndarray | float) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        p = self._eval(s)  # clipped to the span
        lo, hi = s < 0.0, s > self.length
        if np.any(lo) or np.any(hi):  # linear beyond the ends
            p = np.array(p, copy=True)
            t0, t1 = self.tangent(0.0), self.tangent(self.length)
            p[lo] = self.knots[0] + s[lo][..., None] * t0
            p[hi] = self.knots[-1] + (s[hi] - self.length)[..., None] * t1
        return p

    def d1(self, s: np.ndarray | float) -> np.ndarray:
        i, t = self._at(s)
        return self._b[i] + t * (2.0 * self._c[i] + 3.0 * t * self._d[i])

    def d2(self, s: np.ndarray | float) -> np.ndarray:
        i, t = self._at(s)
        return 2.0 * self._c[i] + 6.0 * t * self._d[i]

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
