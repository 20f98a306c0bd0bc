"""Frame-to-frame tracking of the contour's spline without re-initialising (Smits et al.,
iTASC, Sec. VI-B): each knot is corrected along the line segment perpendicular to the spline
at that knot, the new position chosen by voting over

- the hue/saturation averages on either side of a candidate (the inner side like the plate's
  statistics from the initialisation, the outer side unlike them),
- their difference across the candidate,
- an ISEF edge detector (Shen & Castan 1992, "An optimal linear operator for step edge
  detection", CVGIP 54(2)): the infinite symmetric exponential filter, realised as a causal
  and an anti-causal first-order recursion, smooths the grey and the saturation profiles along
  the search line; edges are the zero crossings of the band-limited Laplacian (smoothed minus
  original) with a large gradient of the smoothed profile, the crossing giving the sub-pixel
  position,
- the distance to the previous knot,
- defocus: the sharpness (grey gradient energy) on the inner side against the outer side
  (the plate is at the focus distance, what lies behind its edge is not);

each of a few parallel search lines around the knot votes on its own and the knot takes the
median of their winners; a knot whose correction stands out of a smooth (quadratic) function
of the knot index is dropped (the plate's grain, the probe's silhouette); then the spline is
refitted through the corrected knots and the knots are redistributed at
equal arc length over a span centred on the contact point. With a ``prior`` (the estimator's
memory of the edge, moved by the kinematics), a knot with a good vote that lands more than
``prior_gate_px`` off it is held on it (a far object's edge just behind the plate's). Loss
is detected when too few knots find a good vote (or agree with the prior), the spline
degenerates, or the contact point is outside the image or far from the spline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from itascc.vision.segment import hue_distance, rgb_to_hsv
from itascc.vision.spline import EdgeSpline


def isef(x: np.ndarray, b: float, axis: int = -1) -> np.ndarray:
    """The ISEF smoothing of x along ``axis``: convolution with the normalised kernel
    ``(1 - b) / (1 + b) * b**|n|`` by a causal and an anti-causal recursion
    ``y[n] = (1 - b) x[n] + b y[n -/+ 1]`` (each started from the edge value)."""
    x = np.asarray(x, dtype=float)
    a = [1.0 - b]
    den = [1.0, -b]
    xf = np.moveaxis(x, axis, -1)
    zi = (b * xf[..., :1])  # steady state of a constant signal at the edge
    y1, _ = signal.lfilter(a, den, xf, axis=-1, zi=zi)
    xr = xf[..., ::-1]
    y2, _ = signal.lfilter(a, den, xr, axis=-1, zi=b * xr[..., :1])
    y = (y1 + y2[..., ::-1] - (1.0 - b) * xf) / (1.0 + b)
    return np.moveaxis(y, -1, axis)


def isef_kernel(b: float, half: int) -> np.ndarray:
    n = np.arange(-half, half + 1)
    return (1.0 - b) / (1.0 + b) * b ** np.abs(n)


def isef_edges(profile: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray]:
    """(strength, crossing) per sample of (..., n) profiles: the gradient magnitude of the
    ISEF smoothed profile at the zero crossings of the band-limited Laplacian (smoothed -
    original), spread to the two samples around each crossing (0 elsewhere), and the
    crossing's sub-sample position (linear interpolation of the Laplacian; NaN where none)."""
    sm = isef(profile, b)
    bll = sm - profile
    grad = np.abs(np.gradient(sm, axis=-1))
    zc = np.zeros(profile.shape, dtype=bool)
    cross = np.signbit(bll[..., 1:]) != np.signbit(bll[..., :-1])
    zc[..., 1:] |= cross
    zc[..., :-1] |= cross
    a, c = bll[..., :-1], bll[..., 1:]
    t = np.where(cross, a / np.where(cross, a - c, 1.0), np.nan)
    pos = np.full(profile.shape, np.nan)
    idx = np.arange(profile.shape[-1] - 1) + t
    pos[..., :-1] = np.where(cross, idx, np.nan)
    # the sample after a crossing points back at it too
    pos[..., 1:] = np.where(cross & np.isnan(pos[..., 1:]), idx, pos[..., 1:])
    return np.where(zc, grad, 0.0), pos


@dataclass(frozen=True)
class TrackConfig:
    half_length: float = 10.0  # px, the search segment either side of a knot
    step: float = 0.5  # px between samples along it
    side_px: float = 5.0  # px, window of the side averages
    across: tuple[float, ...] = (-4.0, -2.0, 0.0, 2.0, 4.0)  # px, parallel lines averaged
    isef_b: float = 0.6  # ISEF pole (larger: smoother)
    dist_sigma: float = 5.0  # px, the distance-to-previous vote
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.5, 0.3)  # side, diff, ISEF, dist
    sharp_weight: float = 1.0  # the defocus vote: the plate side sharp, the far side blurred
    good_vote: float = 0.55
    min_good_frac: float = 0.5
    max_contact_dist: float = 25.0  # px, contact point to spline
    min_length_frac: float = 0.4  # of the initial span
    max_curvature: float = 0.2  # 1/px
    outlier_px: float = 1.0  # a knot's correction this far off its neighbours' is dropped
    prior_gate_px: float = 1.0  # a knot this far off the contour's memory keeps the memory's
    min_measured_frac: float = 0.3  # knots that must agree with the memory (else: lost)
    hue_sd: float = 0.03
    sat_sd: float = 0.08


@dataclass
class TrackResult:
    spline: EdgeSpline | None
    ok: bool
    reason: str
    votes: np.ndarray  # best vote per knot
    good: np.ndarray  # bool per knot
    offsets: np.ndarray  # px, the correction of each knot along its normal
    held: np.ndarray | None = None  # bool per knot: placed on the memory, not on its vote
    off_memory: bool = False  # failed because too few knots agree with the memory


def offsets_to_curve(points: np.ndarray, normals: np.ndarray, curve: np.ndarray,
                     reach: float) -> np.ndarray:
    """Signed distance along each of the (k, 2) unit ``normals`` from ``points`` to the
    polyline ``curve`` (n, 2): where the line ``point + t normal`` first crosses it within
    ``|t| <= reach`` (the crossing nearest the point); NaN where it does not."""
    a, b = curve[:-1], curve[1:]
    e = b - a  # (n-1, 2)
    d = a[None, :, :] - points[:, None, :]  # (k, n-1, 2)
    nx, ny = normals[:, None, 0], normals[:, None, 1]
    den = nx * e[None, :, 1] - ny * e[None, :, 0]  # cross(normal, e)
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = (d[..., 0] * e[None, :, 1] - d[..., 1] * e[None, :, 0]) / den  # along the normal
    u = (d[..., 0] * ny - d[..., 1] * nx) / den  # along the segment
    hit = ok & (u >= 0.0) & (u <= 1.0) & (np.abs(t) <= reach)
    t = np.where(hit, t, np.inf)
    j = np.argmin(np.abs(t), axis=1)
    out = t[np.arange(len(points)), j]
    return np.where(np.isfinite(out), out, np.nan)


def _sample(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples (..., 3) of an (H, W, 3) image at (..., 2) points (u, v)."""
    coords = [pts[..., 1].ravel(), pts[..., 0].ravel()]
    out = np.stack([ndimage.map_coordinates(img[..., c], coords, order=1, mode="nearest")
                    for c in range(img.shape[2])], axis=-1)
    return out.reshape(pts.shape[:-1] + (img.shape[2],))


def knot_votes(img: np.ndarray, knots: np.ndarray, normals: np.ndarray, fg_hue: float,
               fg_sat: float, cfg: TrackConfig
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(offsets (k, l, m), votes (k, l, m), ISEF zero-crossing offsets (k, l, m), NaN where
    none) for the m candidates along each of a knot's l parallel search lines; ``normals``
    point from the plate outwards."""
    offs = np.arange(-cfg.half_length, cfg.half_length + 1e-9, cfg.step)
    tang = np.c_[normals[:, 1], -normals[:, 0]]
    w = int(round(cfg.side_px / cfg.step))
    ext = np.arange(-cfg.half_length - cfg.side_px, cfg.half_length + cfg.side_px + 1e-9,
                    cfg.step)
    a = np.asarray(cfg.across)
    pts = (knots[:, None, None, :] + a[None, :, None, None] * tang[:, None, None, :]
           + ext[None, None, :, None] * normals[:, None, None, :])
    rgb = _sample(img, pts)  # (k, n_lines, n_ext, 3): each parallel line votes on its own
    g = img.mean(axis=-1)
    sharp = _sample(np.hypot(ndimage.sobel(g, 0), ndimage.sobel(g, 1))[..., None], pts)[..., 0]
    h, s, _ = rgb_to_hsv(rgb)
    grey = rgb.mean(axis=-1)
    # side averages through cumulative sums: the inner window ends at the candidate, the
    # outer one starts there (hue through its unit vector, circular)
    def box(x):
        c = np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(x, axis=-1)], axis=-1)
        inner = (c[..., w:w + len(offs)] - c[..., 0:len(offs)]) / w
        outer = (c[..., 2 * w + 1:2 * w + 1 + len(offs)] - c[..., w + 1:w + 1 + len(offs)]) / w
        return inner, outer

    ang = 2 * np.pi * h
    ci, co = box(np.cos(ang) * (s + 1e-3))
    si, so = box(np.sin(ang) * (s + 1e-3))
    h_in = (np.arctan2(si, ci) / (2 * np.pi)) % 1.0
    h_out = (np.arctan2(so, co) / (2 * np.pi)) % 1.0
    s_in, s_out = box(s)

    def like(hh, ss):
        return np.exp(-0.5 * ((hue_distance(hh, fg_hue) / cfg.hue_sd) ** 2
                              + ((ss - fg_sat) / cfg.sat_sd) ** 2))

    v_side = 0.5 * (like(h_in, s_in) + 1.0 - like(h_out, s_out))
    diff = np.hypot(hue_distance(h_in, h_out) / cfg.hue_sd, (s_in - s_out) / cfg.sat_sd)
    v_diff = 1.0 - np.exp(-0.5 * (diff / 3.0) ** 2)
    # ISEF on the grey and the saturation profiles (the plate and the floor behind it can
    # be alike in grey): each channel's strength normalised along its line, the channel with
    # the stronger edge gives the sub-pixel crossing
    v_isef, zc = None, None
    for prof in (grey, 255.0 * s):
        e, pos = isef_edges(prof, cfg.isef_b)
        e = e[..., w:w + len(offs)]
        e = e / (np.max(e, axis=-1, keepdims=True) + 1.0)
        z = ext[0] + pos[..., w:w + len(offs)] * cfg.step
        if v_isef is None:
            v_isef, zc = e, z
        else:
            zc = np.where(e > v_isef, z, zc)
            v_isef = 0.5 * (v_isef + e)
    v_dist = np.exp(-0.5 * (offs / cfg.dist_sigma) ** 2)
    # defocus: the plate, at the focus distance, is sharp (its grain), what lies behind its
    # edge far out of focus; a candidate with a blurred inner side (a red jacket behind the
    # edge, of a hue near the wood's) is not the plate's edge
    sh_in, sh_out = box(sharp)
    v_sharp = sh_in / (sh_in + sh_out + 1.0)
    wt = np.asarray(cfg.weights)
    votes = (wt[0] * v_side + wt[1] * v_diff + wt[2] * v_isef + wt[3] * v_dist
             + cfg.sharp_weight * v_sharp) / (wt.sum() + cfg.sharp_weight)
    return np.broadcast_to(offs, votes.shape), votes, zc


def _outliers(off: np.ndarray, votes: np.ndarray, good: np.ndarray, tol: float) -> np.ndarray:
    """Knots whose correction disagrees with their neighbours': the contour moves coherently
    between frames, so the corrections along the knots are a smooth function of the knot's
    index; a knot caught by the plate's grain or the probe's silhouette stands out of a
    vote-weighted quadratic through them (iterated once without the worst)."""
    out = np.zeros(len(off), dtype=bool)
    idx = np.arange(len(off), dtype=float)
    for _ in range(2):
        use = good & ~out
        if use.sum() < 5:
            break
        c = np.polynomial.polynomial.polyfit(idx[use], off[use], 2, w=votes[use])
        r = np.abs(off - np.polynomial.polynomial.polyval(idx, c))
        worst = int(np.argmax(np.where(use, r, -1.0)))
        if r[worst] <= tol:
            break
        out[worst] = True
    return out


# pixels beyond the sample points that the votes read: bilinear samples (1) of a Sobel
# gradient (its 3 x 3 stencil, 1 more)
SEARCH_MARGIN = 3


def search_box(knots: np.ndarray, normals: np.ndarray, cfg: TrackConfig, width: int,
               height: int) -> tuple[int, int, int, int]:
    """The pixels (u0, v0, u1, v1), end-exclusive and clipped to the image, that the votes of
    ``knot_votes`` read for these knots: the search lines along the normals, the parallel
    lines across, and SEARCH_MARGIN."""
    reach = cfg.half_length + cfg.side_px + cfg.step
    across = float(np.max(np.abs(cfg.across)))
    tang = np.c_[normals[:, 1], -normals[:, 0]]
    corners = [knots + sn * reach * normals + st * across * tang
               for sn in (-1, 1) for st in (-1, 1)]
    pts = np.concatenate(corners)
    lo = np.floor(np.min(pts, axis=0)) - SEARCH_MARGIN
    hi = np.ceil(np.max(pts, axis=0)) + SEARCH_MARGIN + 1
    u0, v0 = int(max(lo[0], 0)), int(max(lo[1], 0))
    u1, v1 = int(min(hi[0], width)), int(min(hi[1], height))
    return u0, v0, max(u1, u0), max(v1, v0)


def recentre(sp: EdgeSpline, contact_px: np.ndarray, span: float, n_knots: int
             ) -> tuple[EdgeSpline | None, float]:
    """(the spline's knots at equal arc length over ``span`` around the point closest to the
    contact point (None if degenerate), that point's distance to the contact point)."""
    sc, dist = sp.closest(np.asarray(contact_px, float))
    sk = sc + np.linspace(-0.5 * span, 0.5 * span, n_knots)
    try:
        return EdgeSpline(sp.point(sk)), dist
    except Exception:
        return None, dist


def track(img: np.ndarray, spline: EdgeSpline, outward: float, contact_px: np.ndarray,
          fg_hue: float, fg_sat: float, span: float, n_knots: int, cfg: TrackConfig,
          prior: np.ndarray | None = None) -> TrackResult:
    """One frame: correct the knots along their normals, refit, recentre on the contact.

    ``prior`` (n, 2): the contour's memory in this image (a polyline; the estimator's rigid
    model of the edge on the plate, moved by the kinematics). A knot whose correction lands
    more than ``prior_gate_px`` off it (a far object's edge behind the plate's, which the knot
    would follow) is held on the memory instead; too few knots that agree with it is a loss."""
    h, w = img.shape[:2]
    k = len(spline.knots)
    s_k = spline.s
    knots = spline.knots
    normals = outward * spline.normal(s_k)
    # only the band the votes read (the rest of the frame is never looked at): the same
    # votes as on the whole image, where that band does not touch the image's border
    u0, v0, u1, v1 = search_box(knots, normals, cfg, w, h)
    if u1 - u0 < 2 or v1 - v0 < 2:
        return TrackResult(None, False, "the search band is outside the image",
                           np.zeros(k), np.zeros(k, dtype=bool), np.zeros(k))
    band = img[v0:v1, u0:u1].astype(np.float32)
    shift = np.array([u0, v0], dtype=float)
    offs, votes, zc = knot_votes(band, knots - shift, normals, fg_hue, fg_sat, cfg)
    j = np.argmax(votes, axis=-1)[..., None]
    best_l = np.take_along_axis(votes, j, -1)[..., 0]
    off_l = np.take_along_axis(offs, j, -1)[..., 0]
    # sub-pixel: the ISEF zero crossing at the winning candidate, where it is one
    z = np.take_along_axis(zc, j, -1)[..., 0]
    off_l = np.where(np.isfinite(z) & (np.abs(z - off_l) <= cfg.step), z, off_l)
    # the knot's correction: the median of its parallel lines' (robust to a line that
    # crosses the probe's silhouette or a grain line)
    off = np.median(off_l, axis=1)
    best = np.median(best_l, axis=1)
    inside = (knots[:, 0] > 1) & (knots[:, 0] < w - 2) & (knots[:, 1] > 1) & (knots[:, 1] < h - 2)
    good = (best >= cfg.good_vote) & inside
    good &= ~_outliers(off, best, good, cfg.outlier_px)
    held = np.zeros(k, dtype=bool)
    if prior is not None:
        mem = offsets_to_curve(knots, normals, prior, cfg.half_length)
        # a knot with a good vote off the memory is held on it; one without a good vote is
        # dropped as before (held on the memory's straight continuation past its end, such
        # knots would carry the memory straight on at a corner)
        held = good & np.isfinite(mem) & (np.abs(off - mem) > cfg.prior_gate_px)
        agree = good & ~held
        if agree.sum() < max(cfg.min_measured_frac * k, 3):
            return TrackResult(None, False, "too few knots on the contour's memory", best,
                               good, off, held, off_memory=True)
        off = np.where(held, mem, off)
    if good.sum() < max(cfg.min_good_frac * k, 3):
        return TrackResult(None, False, "too few knots with a good vote", best, good, off, held)
    new = knots + np.where(good, off, 0.0)[:, None] * normals
    new = new[good]
    try:
        sp = EdgeSpline(new)
    except Exception:
        return TrackResult(None, False, "degenerate spline", best, good, off, held)
    if sp.length < cfg.min_length_frac * span:
        return TrackResult(None, False, "degenerate spline (short)", best, good, off, held)
    sp, dist = recentre(sp, contact_px, span, n_knots)
    if sp is None:
        return TrackResult(None, False, "degenerate spline", best, good, off, held)
    if np.max(np.abs(sp.curvature(np.linspace(0, sp.length, 50)))) > cfg.max_curvature:
        return TrackResult(sp, False, "degenerate spline (kinked)", best, good, off, held)
    if dist > cfg.max_contact_dist:
        return TrackResult(sp, False, "contact point far from the contour", best, good, off,
                           held)
    return TrackResult(sp, True, "", best, good, off, held)
