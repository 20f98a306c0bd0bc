"""The vision-based contour estimator of camera 2 (Smits et al., iTASC, Sec. VI-B): the
contour's tangent at the contact point (measurement z3 = theta_a) and its curvature, from
a spline initialised by cue voting and a flood fill (``segment``) and tracked every frame by
knot voting with an ISEF edge detector (``track``, Shen & Castan 1992).

The outputs:

- the contact point (camera frame) is projected onto the modelled front plane along its
  normal (the probe centre lies 1 cm below the front face, whose edge is what the camera sees)
  and into the image (where the tracker looks); the tangent point is the spline point
  closest, in the plane, to the probe centre (the contact point + R along the probe's y
  axis): the true contact's definition, independent of the normal's estimate;
- the spline's tangent and second derivative there are mapped to the plane through the
  plane-image homography (spline points within +-fit_px (+-curv_px for the curvature), each
  back-projected onto the plane exactly, and a quadratic fitted to them), giving the metric
  tangent and the signed curvature d(angle)/ds along the direction of travel (the probe's x
  axis), the convention of ``itascc.sim.paper.contour``;
- theta_a = heading(probe x) - heading(tangent) about the plane's normal, the tangent oriented
  within 90 degrees of the probe's x axis (the convention of ``y4_true`` in the simulation);
- the tangent from a cubic over +-fit_px (a line-to-arc transition is followed without the lag
  of a quadratic over that window), the curvature from a quadratic over +-curv_px;
- a temporal prior (issue 18, item 5): the knots are predicted from the plate's motion
  relative to the camera (their plane coordinates fixed, projected with this frame's
  ``T_cam_plane``), and a memory of the edge on the modelled plane, learnt from the knots
  that agreed with their votes, holds a knot that would jump off it; when most knots leave
  it together the tracker coasts on the prediction (no tangent) for up to ``max_hold``
  frames before a loss;
- its variance from the corrected knots' scatter about a cubic through them and their mean
  vote, as the variance of the slope of a line through the knots within the tangent's window,
  floored at ``var_floor``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from itascc.errors import InputError
from itascc.vision.camera import CameraModel
from itascc.vision.geometry import plane_to_cam, rays_to_plane
from itascc.vision.segment import Segmentation, SegmentConfig, initialise
from itascc.vision.spline import EdgeSpline
from itascc.vision.track import TrackConfig, offsets_to_curve, recentre, search_box, track


@dataclass(frozen=True)
class VisionConfig:
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    var_floor: float = np.radians(0.5) ** 2  # rad^2
    probe_radius: float = 0.01  # m, R: the probe centre is the contact point + R y_probe
    fit_px: float = 30.0  # px either side of the tangent point: the tangent's window
    fit_degree: int = 3
    curv_px: float = 30.0  # ... and the curvature's (a quadratic)
    contact_margin: float = 2.0  # px, the contact point's image must be this far inside
    # the temporal prior: the knots predicted from the plate's motion relative to the camera
    # (the robots' kinematics), and a memory of the edge on the plate that a knot may not leave
    predict: bool = True
    memory: bool = True
    memory_rate: float = 0.02  # the memory's step towards each frame's edge
    memory_after: int = 10  # tracked frames before the memory gates the knots
    memory_step_px: float = 2.0  # px between the memory's points
    memory_extend_px: float = 0.0  # px, the memory continued straight beyond its ends
    max_hold: int = 25  # frames the tracker may coast on the memory (no z3) before a loss


@dataclass
class VisionResult:
    ok: bool
    theta: float
    var: float
    curvature: float
    knots_px: np.ndarray
    reason: str = ""
    contact_px: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    initialised: bool = False  # this frame (re-)initialised the tracker


def _check(name: str, x, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} is not an array of numbers", value=type(x)) from e
    if a.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {a.shape}", value=a.shape)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} has non-finite values")
    return a


class VisionContourEstimator:
    def __init__(self, cam: CameraModel, config: VisionConfig | None = None) -> None:
        self.cam = cam
        self.cfg = config or VisionConfig()
        self.reset()

    def reset(self) -> None:
        self.spline: EdgeSpline | None = None
        self.outward = 1.0
        self.fg_hue = 0.0
        self.fg_sat = 0.0
        self.span = 0.0
        self.lost = False
        self.segmentation: Segmentation | None = None
        self._forget()

    def _forget(self) -> None:
        """Drop the temporal prior (a new initialisation starts it again)."""
        self.T_prev: np.ndarray | None = None  # the plane's pose in the last tracked frame
        self.memory: np.ndarray | None = None  # (n, 2) the edge on the modelled plane
        self.n_tracked = 0  # frames tracked since the initialisation
        self.n_hold = 0  # consecutive frames coasting on the memory

    @property
    def tracking(self) -> bool:
        return self.spline is not None and not self.lost

    def roi(self, T_cam_plane: np.ndarray | None = None) -> tuple[int, int, int, int] | None:
        """The pixels (u0, v0, u1, v1) that the next frame's tracking reads, while tracking;
        None when the next frame needs the whole image (initialisation). A camera model may
        process only this band. With the next frame's ``T_cam_plane``, the band of the knots
        predicted for it (what ``process`` searches with ``predict``)."""
        if not self.tracking:
            return None
        sp = self._predicted(T_cam_plane) if T_cam_plane is not None else None
        sp = sp or self.spline
        return search_box(sp.knots, self.outward * sp.normal(sp.s), self.cfg.track,
                          self.cam.width, self.cam.height)

    def _to_image(self, T: np.ndarray, xy: np.ndarray) -> np.ndarray | None:
        """Plane points (n, 2) -> pixels (n, 2); None if any is behind the camera."""
        P = plane_to_cam(T, xy)
        if np.any(P[:, 2] >= -1e-6):
            return None
        return self.cam.project(P)

    def _predicted(self, T: np.ndarray) -> EdgeSpline | None:
        """The spline's knots carried by the plate's motion from the last tracked frame to a
        frame with the plane at T (the knots are on the plate: their plane coordinates are
        fixed); None without a last frame or if the prediction degenerates."""
        if not self.cfg.predict or self.T_prev is None or self.spline is None:
            return None
        xy = rays_to_plane(self.T_prev, self.cam.ray(self.spline.knots))
        uv = self._to_image(np.asarray(T, float), xy)
        if uv is None or not np.all(np.isfinite(uv)):
            return None
        try:
            return EdgeSpline(uv)
        except InputError:
            return None

    def _prior(self, T: np.ndarray) -> np.ndarray | None:
        """The memory of the edge as a polyline in this image, once it gates."""
        if (not self.cfg.memory or self.memory is None
                or self.n_tracked < self.cfg.memory_after):
            return None
        uv = self._to_image(T, self.memory)
        if uv is None:
            return None
        # continued straight by memory_extend_px at both ends: the knots that the span's
        # recentring moves just past the memory are gated too (at a 3 cm corner, 48 px in
        # the image, a straight 5 px departs 0.3 px from the arc)
        e = self.cfg.memory_extend_px
        t0, t1 = uv[0] - uv[1], uv[-1] - uv[-2]
        return np.vstack([uv[0] + e * t0 / np.linalg.norm(t0), uv,
                          uv[-1] + e * t1 / np.linalg.norm(t1)])

    def _remember(self, sp: EdgeSpline, T: np.ndarray, prior: np.ndarray | None,
                  measured: np.ndarray) -> None:
        """The memory after a tracked frame: this frame's edge between its first and last
        ``measured`` knots (those that agreed with their votes: not the spline's straight
        extrapolation past them, nor the knots held on the memory), each point moved from the
        memory towards it by ``memory_rate`` (all the way while the memory is young): it
        follows the slow drift of the modelled plane's error, not a jump onto another edge.
        The memory beyond this frame's edge is kept, up to a span past either end (the span
        moves back and forth with the contact point: what it leaves is not learnt anew)."""
        cfg = self.cfg
        if len(measured) < 2:
            return
        a0, a1 = sorted((sp.closest(measured[0])[0], sp.closest(measured[-1])[0]))
        if a1 - a0 < cfg.memory_step_px:
            return
        s = np.linspace(a0, a1, max(int((a1 - a0) / cfg.memory_step_px), 3))
        pts = sp.point(s)
        mem = self._to_image(T, self.memory) if self.memory is not None else None
        if mem is not None and self.n_tracked >= cfg.memory_after:
            nrm = sp.normal(s)
            d = offsets_to_curve(pts, nrm, prior if prior is not None else mem,
                                 cfg.track.half_length)
            d = np.where(np.isfinite(d), d, 0.0)
            pts = pts + (1.0 - cfg.memory_rate) * d[:, None] * nrm
            a = (mem - pts[0]) @ sp.tangent(a0)  # < 0: before this edge's start
            b = (mem - pts[-1]) @ sp.tangent(a1)  # > 0: after its end
            h = 0.5 * cfg.memory_step_px
            pts = np.vstack([mem[(a < -h) & (a > -self.span)], pts,
                             mem[(b > h) & (b < self.span)]])
        self.memory = rays_to_plane(T, self.cam.ray(pts))

    def _fail(self, reason: str, contact_px: np.ndarray, init: bool = False) -> VisionResult:
        knots = self.spline.knots.copy() if self.spline is not None else np.zeros((0, 2))
        return VisionResult(False, float("nan"), float("nan"), float("nan"), knots, reason,
                            contact_px, init)

    def process(self, image_rgb: np.ndarray, T_cam_plane: np.ndarray,
                p_contact_cam: np.ndarray, R_cam_probe: np.ndarray,
                seed_px: tuple[float, float] | None = None) -> VisionResult:
        """One frame. Un-initialised or lost, a ``seed_px`` (a pixel on the plate) initialises
        the tracker on this frame; while tracking, a seed is ignored. Lost (too few good knots,
        a degenerate spline, the contact point outside the image or far from the spline),
        the estimator stays lost until a new seed or ``reset()``."""
        cam, cfg = self.cam, self.cfg
        if not isinstance(image_rgb, np.ndarray) or image_rgb.dtype != np.uint8:
            raise InputError("image_rgb must be a uint8 numpy array",
                             value=getattr(image_rgb, "dtype", type(image_rgb)))
        if image_rgb.shape != (cam.height, cam.width, 3):
            raise InputError(f"image_rgb must have shape {(cam.height, cam.width, 3)}, got "
                             f"{image_rgb.shape}", value=image_rgb.shape)
        T = _check("T_cam_plane", T_cam_plane, (4, 4))
        p = _check("p_contact_cam", p_contact_cam, (3,))
        R = _check("R_cam_probe", R_cam_probe, (3, 3))
        n = T[:3, 2]
        p_plane = p - (n @ (p - T[:3, 3])) * n
        c_px = cam.project(p_plane) if p_plane[2] < 0 else np.full(2, np.nan)
        if not (np.all(np.isfinite(c_px)) and cam.inside(c_px, cfg.contact_margin)):
            self.lost = self.spline is not None or self.lost
            return self._fail("contact point outside the image", c_px)
        init = False
        if not self.tracking:
            if seed_px is None:
                return self._fail("lost" if self.lost else "not initialised", c_px)
            seed = _check("seed_px", seed_px, (2,))
            if not cam.inside(seed):
                raise InputError("seed_px is outside the image", value=tuple(seed))
            seg = initialise(image_rgb, (float(seed[0]), float(seed[1])), c_px, cfg.segment)
            self.segmentation = seg
            if seg.spline is None:
                self.spline = None
                return self._fail("initialisation found no edge near the contact point", c_px,
                                  True)
            self.spline = seg.spline
            self.outward = -seg.inside_sign
            self.fg_hue, self.fg_sat = seg.fg_hue, seg.fg_sat
            self.span = seg.spline.length
            self.lost = False
            self._forget()
            init = True
        else:
            pred = self._predicted(T)
            if pred is not None:
                self.spline = pred
        prior = self._prior(T)
        tr = track(image_rgb, self.spline, self.outward, c_px, self.fg_hue, self.fg_sat,
                   self.span, cfg.segment.n_knots, cfg.track, prior)
        if not tr.ok and tr.off_memory and self.n_hold < cfg.max_hold:
            # most knots left the memory together (a far object's edge along the plate's):
            # coast on the kinematics' prediction, no measurement, for up to max_hold frames
            sp, _ = recentre(self.spline, c_px, self.span, cfg.segment.n_knots)
            if sp is not None:
                self.spline, self.T_prev = sp, T.copy()
                self.n_hold += 1
                return self._fail(f"held on the contour's memory ({tr.reason})", c_px, init)
        if not tr.ok:
            self.lost = True
            self._forget()
            if tr.spline is not None:
                self.spline = tr.spline
            return self._fail(tr.reason, c_px, init)
        old = self.spline
        self.spline = tr.spline
        use = tr.good & ~tr.held
        measured = (old.knots + (tr.offsets * use)[:, None] * self.outward
                    * old.normal(old.s))[use]
        self._remember(tr.spline, T, prior, measured)
        self.T_prev = T.copy()
        self.n_tracked += 1
        self.n_hold = 0
        centre = p + cfg.probe_radius * R[:, 1]
        theta, kappa, t_img, p_img = self._tangent(tr.spline, centre, T, R)
        var = self._variance(old, tr, t_img, p_img)
        return VisionResult(True, theta, var, kappa, tr.spline.knots.copy(), "", c_px, init)

    def _tangent(self, sp: EdgeSpline, centre: np.ndarray, T: np.ndarray, R: np.ndarray
                 ) -> tuple[float, float, np.ndarray, np.ndarray]:
        # the tangent point: the contour point closest to the probe centre, in the plane
        # (metric, and independent of the normal used to place the contact point)
        c = (T[:3, :3].T @ (centre - T[:3, 3]))[:2]
        ss = np.linspace(0.0, sp.length, 300)
        Xs = rays_to_plane(T, self.cam.ray(sp.point(ss)))
        s0 = float(ss[int(np.argmin(np.sum((Xs - c) ** 2, axis=1)))])
        # quadratics in the spline's parameter through back-projected points: the tangent
        # from +-fit_px, the curvature (noisier: a second derivative) from +-curv_px
        d1 = self._fit(sp, s0, T, self.cfg.fit_px, self.cfg.fit_degree)[0]
        c1, c2 = self._fit(sp, s0, T, self.cfg.curv_px, 2)
        kappa = float((c1[0] * c2[1] - c1[1] * c2[0]) / np.linalg.norm(c1) ** 3)
        x_probe = (T[:3, :3].T @ R[:, 0])[:2]
        if d1 @ x_probe < 0:  # along the direction of travel
            d1, kappa = -d1, -kappa
        theta = np.arctan2(x_probe[1], x_probe[0]) - np.arctan2(d1[1], d1[0])
        theta = float((theta + np.pi) % (2 * np.pi) - np.pi)
        return theta, kappa, sp.tangent(s0), sp.point(s0)

    def _fit(self, sp: EdgeSpline, s0: float, T: np.ndarray, half: float, degree: int
             ) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivatives in the plane (m per px of the spline parameter) at s0,
        of a polynomial fitted to spline points within +-half px back-projected onto it."""
        sig = np.linspace(-1.0, 1.0, 13) * half
        X = rays_to_plane(T, self.cam.ray(sp.point(s0 + sig)))
        c = np.polynomial.polynomial.polyfit(sig, X, degree)  # (degree + 1, 2)
        return c[1], 2.0 * c[2]

    def _variance(self, old: EdgeSpline, tr, t_img: np.ndarray, p_img: np.ndarray) -> float:
        """The tangent's variance: the corrected knots' scatter about a cubic through them (in
        the tangent/normal frame at the tangent point), inflated by a poor mean vote, as the
        variance of the slope of a line through the knots within the tangent's window."""
        moved = old.knots + (tr.offsets * tr.good)[:, None] * self.outward * old.normal(old.s)
        moved = moved[tr.good]
        n_img = np.array([-t_img[1], t_img[0]])
        a, b = (moved - p_img) @ t_img, (moved - p_img) @ n_img
        deg = 3 if len(a) >= 6 else 2
        c = np.polynomial.polynomial.polyfit(a, b, deg)
        r = b - np.polynomial.polynomial.polyval(a, c)
        res2 = float(np.sum(r ** 2) / max(len(a) - deg - 1, 1))
        vote = max(float(np.mean(tr.votes[tr.good])), 0.1)
        sig2 = (res2 + 0.2 ** 2) / vote ** 2
        spacing = old.length / max(len(old.knots) - 1, 1)
        near = np.abs(a) <= self.cfg.fit_px + 0.5 * spacing
        var = sig2 / max(float(np.sum(a[near] ** 2)), spacing ** 2)
        return float(max(var, self.cfg.var_floor))
