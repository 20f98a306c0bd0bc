"""The 2.5D workpiece's contour: a closed convex curve of straight parts and arcs.

A rounded rectangle with a different radius at each corner: curvature jumps between 0 on the
straight parts and 1/r_i on the arcs, as in the paper's Fig. 6. Coordinates are in the plane
of the workpiece frame o1 (z along the front face's normal), traversed clockwise seen from +z,
so that the frame with x along the tangent has its y axis along the outward normal (the
task's convention).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Contour:
    xmin: float
    xmax: float
    ymin: float
    ymax: float
    # corner radii, in the order (xmin, ymin), (xmin, ymax), (xmax, ymax), (xmax, ymin)
    radii: tuple[float, float, float, float]

    @property
    def perimeter(self) -> float:
        w, h = self.xmax - self.xmin, self.ymax - self.ymin
        return 2 * (w + h) - (2 - np.pi / 2) * sum(self.radii)

    def sample(self, ds: float = 0.001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (n, 2), tangent angles (n,) and curvatures (n,) every ``ds`` of arc,
        starting in the middle of the bottom edge and heading in -x (clockwise)."""
        segs = self._segments()
        total = sum(s[0] for s in segs)
        n = int(np.ceil(total / ds))
        s = np.linspace(0.0, total, n, endpoint=False)
        pts, ang, kap = np.zeros((n, 2)), np.zeros(n), np.zeros(n)
        s0 = 0.0
        for length, fn in segs:
            m = (s >= s0) & (s < s0 + length)
            p, a, k = fn(s[m] - s0)
            pts[m], ang[m], kap[m] = p, a, k
            s0 += length
        return pts, ang, kap

    def _segments(self):
        (r0, r1, r2, r3) = self.radii
        x0, x1, y0, y1 = self.xmin, self.xmax, self.ymin, self.ymax
        xm = 0.5 * (x0 + x1)

        def line(p, heading):
            d = np.array([np.cos(heading), np.sin(heading)])
            return lambda u: (p + u[:, None] * d, np.full(len(u), heading), np.zeros(len(u)))

        def arc(c, r, a0):  # clockwise: the tangent turns by -pi/2
            def f(u):
                phi = a0 - u / r  # polar angle of the point about c
                pts = c + r * np.c_[np.cos(phi), np.sin(phi)]
                return pts, phi - np.pi / 2, np.full(len(u), -1.0 / r)
            return f

        return [
            (xm - (x0 + r0), line(np.array([xm, y0]), np.pi)),
            (np.pi / 2 * r0, arc(np.array([x0 + r0, y0 + r0]), r0, -np.pi / 2)),
            (y1 - r1 - (y0 + r0), line(np.array([x0, y0 + r0]), np.pi / 2)),
            (np.pi / 2 * r1, arc(np.array([x0 + r1, y1 - r1]), r1, np.pi)),
            (x1 - r2 - (x0 + r1), line(np.array([x0 + r1, y1]), 0.0)),
            (np.pi / 2 * r2, arc(np.array([x1 - r2, y1 - r2]), r2, np.pi / 2)),
            (y1 - r2 - (y0 + r3), line(np.array([x1, y1 - r2]), -np.pi / 2)),
            (np.pi / 2 * r3, arc(np.array([x1 - r3, y0 + r3]), r3, 0.0)),
            (x1 - r3 - xm, line(np.array([x1 - r3, y0]), np.pi)),
        ]

    @cached_property
    def _fine(self) -> np.ndarray:
        return self.sample(0.0005)[0]

    def distance(self, p: np.ndarray) -> float:
        """Signed distance of a point from the contour, positive outside (the contour is
        convex and clockwise: inside is to the right of every edge)."""
        pts = self._fine
        d = float(np.min(np.linalg.norm(pts - p, axis=1)))
        e = np.roll(pts, -1, axis=0) - pts
        r = p - pts
        inside = bool(np.all(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0] <= 0.0))
        return -d if inside else d


def default_contour() -> Contour:
    """About 1.2 m around, through the task's contour start (0, -0.1) on the bottom edge."""
    return Contour(-0.19, 0.19, -0.10, 0.18, (0.03, 0.06, 0.10, 0.045))


@dataclass(frozen=True)
class RoundedPolygon:
    """A convex polygon with rounded corners, for plants other than the paper's (the sweeps
    of ``itascc.sweep``). Edge k runs from ``vertices[k - 1]`` to ``vertices[k]`` (clockwise
    seen from +z); edge 0 is the one the probe starts on, and ``sample`` starts at its
    middle. Corner k (at ``vertices[k]``, between edges k and k + 1) has radius
    ``radii[k]``. Same interface as ``Contour``."""

    vertices: tuple[tuple[float, float], ...]
    radii: tuple[float, ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or len(self.radii) != len(v):
            raise ValueError("a rounded polygon needs n >= 3 vertices (x, y) and n radii")
        for k, (t_in, t_out) in enumerate(self._tangent_lengths()):
            if t_in < 0 or t_out < 0:
                raise ValueError(f"corner {k} of the polygon is not convex (clockwise)")
        straight = self._straights()
        if np.any(straight < 0):
            k = int(np.argmin(straight))
            raise ValueError(f"edge {k} of the polygon is shorter than its corners' arcs need")

    def _headings(self) -> np.ndarray:
        v = np.asarray(self.vertices, dtype=float)
        e = v - np.roll(v, 1, axis=0)  # edge k: vertices[k - 1] -> vertices[k]
        return np.arctan2(e[:, 1], e[:, 0])

    def _turns(self) -> np.ndarray:
        """The clockwise turn at each corner (rad, > 0 for a convex clockwise polygon)."""
        h = self._headings()
        return (h - np.roll(h, -1) + np.pi) % (2 * np.pi) - np.pi

    def _tangent_lengths(self) -> list[tuple[float, float]]:
        turns = self._turns()
        return [(float(r * np.tan(a / 2)), float(r * np.tan(a / 2)))
                for r, a in zip(self.radii, turns)]

    def _straights(self) -> np.ndarray:
        v = np.asarray(self.vertices, dtype=float)
        lengths = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1)
        t = np.array([a for a, _ in self._tangent_lengths()])
        return lengths - t - np.roll(t, 1)  # edge k loses corner k - 1's and corner k's

    @property
    def perimeter(self) -> float:
        return float(sum(length for length, _ in self._segments()))

    # points, tangent angles and curvatures every ds of arc from the middle of edge 0
    sample = Contour.sample

    def _segments(self):
        v = np.asarray(self.vertices, dtype=float)
        n = len(v)
        h = self._headings()
        turns = self._turns()
        t = [r * np.tan(a / 2) for r, a in zip(self.radii, turns)]

        def line(p, heading):
            d = np.array([np.cos(heading), np.sin(heading)])
            return lambda u: (p + u[:, None] * d, np.full(len(u), heading), np.zeros(len(u)))

        def arc(c, r, a0):  # clockwise about c from polar angle a0
            def f(u):
                phi = a0 - u / r
                return c + r * np.c_[np.cos(phi), np.sin(phi)], phi - np.pi / 2, \
                    np.full(len(u), -1.0 / r)
            return f

        def d(k):
            return np.array([np.cos(h[k % n]), np.sin(h[k % n])])

        segs = []
        mid = 0.5 * (v[-1] + v[0])
        segs.append((float(np.linalg.norm(v[0] - mid) - t[0]), line(mid, h[0])))
        for k in range(n):
            r, a = self.radii[k], turns[k]
            start = v[k] - t[k] * d(k)  # where the arc leaves edge k
            normal_in = np.array([d(k)[1], -d(k)[0]])  # to the right of the heading: inside
            c = start + r * normal_in
            segs.append((float(r * a), arc(c, r, float(np.arctan2(*(start - c)[::-1])))))
            k1 = (k + 1) % n
            begin = v[k] + t[k] * d(k1)
            if k1 == 0:  # back to the middle of edge 0
                segs.append((float(np.linalg.norm(mid - begin)), line(begin, h[0])))
            else:
                end = v[k1] - t[k1] * d(k1)
                segs.append((float(np.linalg.norm(end - begin)), line(begin, h[k1])))
        return segs

    @cached_property
    def _fine(self) -> np.ndarray:
        return self.sample(0.0005)[0]

    def distance(self, p: np.ndarray) -> float:
        """Signed distance of a point from the contour, positive outside."""
        return Contour.distance(self, p)  # type: ignore[arg-type]


def rounded_rectangle_polygon(c: Contour) -> RoundedPolygon:
    """``c`` as a RoundedPolygon (the same curve; a check of the general form)."""
    verts = ((c.xmin, c.ymin), (c.xmin, c.ymax), (c.xmax, c.ymax), (c.xmax, c.ymin))
    return RoundedPolygon(verts, tuple(c.radii))
