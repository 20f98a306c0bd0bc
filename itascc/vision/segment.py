"""Initialisation of the contour tracker once contact is established (Smits et al., iTASC,
Sec. VI-B): cue integration by voting and a flood fill whose threshold is chosen
automatically, then a natural cubic spline through the boundary near the contact point.

1. cues per pixel: defocus (local gradient energy of the slightly smoothed grey image: the
   plate near the focus distance is sharp, the background blurred), hue and saturation (HSV);
2. voting: each cue votes in [0, 1] for foreground by its similarity to the statistics of the
   seed region (a window around the pixel the user clicks): hue by its circular distance,
   saturation by its distance, sharpness one-sidedly (sharper than the seed is foreground);
   the similarity map is the weighted mean of the votes;
3. flood fill from the seed at each threshold of a sweep (the connected component of
   {similarity >= threshold} holding the seed); each threshold's quality is voted from
   (i) the number of segmented pixels (neither a speck nor most of the image), (ii) the growth
   from the previous threshold (a jump is a leak into the background, and every lower
   threshold inherits it), (iii) the mean similarity under the mask and (iv) how much of the
   image border the region covers; the best threshold wins;
4. the region's boundary near the contact point (the boundary component closest to it,
   within a radius), ordered along its principal axis, binned and smoothed, resampled at equal
   arc length into knots of a natural cubic spline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from itascc.vision.spline import EdgeSpline


def rgb_to_hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(..., 3) RGB (uint8 or float in [0, 255]) -> hue in [0, 1), saturation, value in
    [0, 1]."""
    x = np.asarray(rgb, dtype=np.float32) / 255.0
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    mx = np.max(x, axis=-1)
    mn = np.min(x, axis=-1)
    c = mx - mn
    cs = np.where(c > 1e-6, c, 1.0)
    h = np.where(mx == r, (g - b) / cs, np.where(mx == g, 2.0 + (b - r) / cs,
                                                  4.0 + (r - g) / cs))
    h = np.where(c > 1e-6, (h / 6.0) % 1.0, 0.0)
    s = np.where(mx > 1e-6, c / np.where(mx > 1e-6, mx, 1.0), 0.0)
    return h.astype(np.float32), s.astype(np.float32), mx


def hue_distance(h: np.ndarray, h0: float) -> np.ndarray:
    """Circular distance of hues in [0, 1) (at most 1/2)."""
    d = np.abs(h - h0) % 1.0
    return np.minimum(d, 1.0 - d)


def circular_mean(h: np.ndarray, w: np.ndarray | None = None) -> float:
    a = 2 * np.pi * h
    w = np.ones_like(a) if w is None else w
    return float((np.arctan2(np.sum(w * np.sin(a)), np.sum(w * np.cos(a))) / (2 * np.pi)) % 1)


@dataclass(frozen=True)
class SegmentConfig:
    seed_window: int = 25  # px, side of the seed region
    sharp_sigma: float = 1.5  # px, pre-smoothing of the grey image for the defocus cue
    sharp_window: int = 15  # px, window of the local gradient energy
    colour_window: int = 5  # px, box filter before the HSV conversion
    k_sigma: float = 2.5  # a cue votes 1/2 at about this many seed standard deviations
    hue_floor: float = 0.02  # floors of the seed's standard deviations
    sat_floor: float = 0.04
    sharp_floor: float = 0.3  # in log gradient energy
    # defocus, hue, saturation: the defocus cue weighs least (the blurred floor's checker edges
    # carry gradient energy close to the weakly grained parts of the plate)
    weights: tuple[float, float, float] = (0.5, 1.0, 1.5)
    thresholds: tuple[float, ...] = tuple(np.round(np.linspace(0.9, 0.2, 15), 3))
    leak_growth: float = 0.25  # relative growth to the next threshold that zeroes stability
    far_margin: float = 20.0  # px beyond the contact point: the background side
    border_weight: float = 2.0
    min_area_frac: float = 0.02
    max_area_frac: float = 0.85
    max_border_frac: float = 0.65  # of the image border's pixels
    ring_px: int = 3
    contrast_weight: float = 2.0
    edge_radius: float = 70.0  # px around the contact point
    n_knots: int = 13


@dataclass
class Cues:
    hue: np.ndarray
    sat: np.ndarray
    sharp: np.ndarray  # log local gradient energy


@dataclass
class Segmentation:
    mask: np.ndarray
    similarity: np.ndarray
    threshold: float
    quality: np.ndarray  # per swept threshold
    areas: np.ndarray
    spline: EdgeSpline | None
    fg_hue: float
    fg_hue_sd: float
    fg_sat: float
    fg_sat_sd: float
    inside_sign: float  # the spline normal's sign that points into the region


def compute_cues(img: np.ndarray, cfg: SegmentConfig) -> Cues:
    f = img.astype(np.float32)
    grey = f.mean(axis=2)
    g = ndimage.gaussian_filter(grey, cfg.sharp_sigma)
    energy = ndimage.sobel(g, 0) ** 2 + ndimage.sobel(g, 1) ** 2
    sharp = np.log(ndimage.uniform_filter(energy, cfg.sharp_window) + 1.0)
    h, s, _ = rgb_to_hsv(ndimage.uniform_filter(f, (cfg.colour_window, cfg.colour_window, 1)))
    return Cues(h, s, sharp)


def _window(shape, seed: tuple[float, float], size: int) -> tuple[slice, slice]:
    u, v = int(round(seed[0])), int(round(seed[1]))
    r = size // 2
    return (slice(max(v - r, 0), min(v + r + 1, shape[0])),
            slice(max(u - r, 0), min(u + r + 1, shape[1])))


def vote_similarity(cues: Cues, seed: tuple[float, float], cfg: SegmentConfig
                    ) -> tuple[np.ndarray, dict[str, float]]:
    """Per-pixel foreground similarity in [0, 1]: each cue's vote, weighted mean."""
    win = _window(cues.hue.shape, seed, cfg.seed_window)
    hh, ss, kk = cues.hue[win], cues.sat[win], cues.sharp[win]
    h0 = circular_mean(hh, ss + 1e-3)
    sd_h = max(float(np.sqrt(np.mean(hue_distance(hh, h0) ** 2))), cfg.hue_floor)
    s0, sd_s = float(np.median(ss)), max(float(np.std(ss)), cfg.sat_floor)
    k0, sd_k = float(np.median(kk)), max(float(np.std(kk)), cfg.sharp_floor)
    k = cfg.k_sigma / np.sqrt(2 * np.log(2))  # a vote of 1/2 at k_sigma deviations

    def vote(d):
        return np.exp(-0.5 * (d / k) ** 2)

    v_sharp = vote(np.maximum(k0 - cues.sharp, 0.0) / sd_k)
    v_hue = vote(hue_distance(cues.hue, h0) / sd_h)
    v_sat = vote((cues.sat - s0) / sd_s)
    w = np.asarray(cfg.weights, dtype=float)
    sim = (w[0] * v_sharp + w[1] * v_hue + w[2] * v_sat) / w.sum()
    stats = {"hue": h0, "hue_sd": sd_h, "sat": s0, "sat_sd": sd_s}
    return sim.astype(np.float32), stats


def _border_frac(mask: np.ndarray) -> float:
    b = np.r_[mask[0, :], mask[-1, :], mask[1:-1, 0], mask[1:-1, -1]]
    return float(np.mean(b))


def _far_border(shape, seed: tuple[float, float], contact: np.ndarray,
                margin: float) -> np.ndarray:
    """Mask of the image border pixels beyond the contact point as seen from the seed: the
    background side of the edge (the seed is inside the plate, the contact on its edge)."""
    h, w = shape
    far = np.zeros(shape, dtype=bool)
    d = np.asarray(contact, float) - np.asarray(seed, float)
    nd = np.linalg.norm(d)
    if nd < 1e-6:
        return far
    d /= nd
    vv, uu = np.indices(shape)
    beyond = (uu - contact[0]) * d[0] + (vv - contact[1]) * d[1] > margin
    far[[0, -1], :] = True
    far[:, [0, -1]] = True
    return far & beyond


def flood_sweep(sim: np.ndarray, seed: tuple[float, float], contact: np.ndarray,
                cfg: SegmentConfig) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """(mask, threshold, quality per threshold, area per threshold) of the flood fill from
    the seed with the automatically chosen threshold."""
    u, v = int(round(seed[0])), int(round(seed[1]))
    n = sim.size
    far = _far_border(sim.shape, seed, contact, cfg.far_margin)
    masks = []
    for tau in cfg.thresholds:
        lab, _ = ndimage.label(sim >= tau)
        lv = lab[v, u]
        masks.append((lab == lv) if lv > 0 else np.zeros_like(sim, dtype=bool))
    areas = np.array([int(m.sum()) for m in masks])
    quality = np.zeros(len(masks))
    for k, m in enumerate(masks):
        a = areas[k]
        if a == 0:
            continue
        frac = a / n
        q_area = float(cfg.min_area_frac <= frac <= cfg.max_area_frac)
        # stability (a maximally stable region): little growth towards the next threshold;
        # a jump is a leak
        nxt = areas[min(k + 1, len(areas) - 1)]
        q_growth = float(np.clip(1.0 - (nxt / a - 1.0) / cfg.leak_growth, 0.0, 1.0))
        # the mean cue value under the mask against a ring just outside it: a region that
        # ends at a cliff of the similarity scores high, one cut through the plate's grain
        # scores low
        ring = ndimage.binary_dilation(m, iterations=cfg.ring_px) & ~m
        q_mean = float(sim[m].mean() - (sim[ring].mean() if ring.any() else 0.0))
        # the region may reach the image border on the plate's side, not beyond the edge
        # (inherited by every lower threshold: the regions are nested)
        q_border = float(not (m & far).any() and _border_frac(m) <= cfg.max_border_frac)
        quality[k] = (q_area + q_growth + cfg.contrast_weight * q_mean
                      + cfg.border_weight * q_border)
    best = int(np.argmax(quality))
    return masks[best], float(cfg.thresholds[best]), quality, areas


def clean_mask(mask: np.ndarray, seed: tuple[float, float]) -> np.ndarray:
    m = ndimage.binary_closing(mask, iterations=2)
    m = ndimage.binary_opening(m, iterations=1)
    m = ndimage.binary_fill_holes(m)
    lab, _ = ndimage.label(m)
    lv = lab[int(round(seed[1])), int(round(seed[0]))]
    return lab == lv if lv > 0 else mask


def boundary_near(mask: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """(n, 2) boundary pixels (u, v) of the region near ``center``: the connected piece of the
    boundary (not the image border) closest to it, within ``radius``."""
    edge = mask & ~ndimage.binary_erosion(mask)
    edge[:2, :] = edge[-2:, :] = False
    edge[:, :2] = edge[:, -2:] = False
    vv, uu = np.nonzero(edge)
    if len(uu) == 0:
        return np.zeros((0, 2))
    d = np.hypot(uu - center[0], vv - center[1])
    near = d <= radius
    sub = np.zeros_like(edge)
    sub[vv[near], uu[near]] = True
    lab, _ = ndimage.label(sub, structure=np.ones((3, 3)))
    if not near.any():
        return np.zeros((0, 2))
    i = int(np.argmin(np.where(near, d, np.inf)))
    keep = lab[vv, uu] == lab[vv[i], uu[i]]
    return np.c_[uu[keep & near], vv[keep & near]].astype(float)


def fit_edge_spline(pts: np.ndarray, n_knots: int, bin_px: float = 3.0,
                    smooth: float = 1.5) -> EdgeSpline | None:
    """Order boundary pixels along their principal axis, average them in bins, smooth, and
    put ``n_knots`` knots at equal arc length on the result."""
    if len(pts) < 2 * n_knots:
        return None
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    t = (pts - c) @ vt[0]
    k = np.floor((t - t.min()) / bin_px).astype(int)
    cnt = np.bincount(k)
    ok = cnt > 0
    poly = np.c_[np.bincount(k, pts[:, 0])[ok], np.bincount(k, pts[:, 1])[ok]] / cnt[ok, None]
    if len(poly) < 4:
        return None
    poly = ndimage.gaussian_filter1d(poly, smooth, axis=0, mode="nearest")
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    if s[-1] < 4 * n_knots:
        return None
    sk = np.linspace(0.0, s[-1], n_knots)
    knots = np.c_[np.interp(sk, s, poly[:, 0]), np.interp(sk, s, poly[:, 1])]
    return EdgeSpline(knots)


def initialise(img: np.ndarray, seed: tuple[float, float], contact_px: np.ndarray,
               cfg: SegmentConfig) -> Segmentation:
    cues = compute_cues(img, cfg)
    sim, st = vote_similarity(cues, seed, cfg)
    mask, tau, quality, areas = flood_sweep(sim, seed, np.asarray(contact_px, float), cfg)
    mask = clean_mask(mask, seed)
    pts = boundary_near(mask, np.asarray(contact_px, float), cfg.edge_radius)
    spline = fit_edge_spline(pts, cfg.n_knots)
    sign = 1.0
    if spline is not None:
        s_mid = 0.5 * spline.length
        p = spline.point(s_mid) + 4.0 * spline.normal(s_mid)
        u = int(np.clip(round(p[0]), 0, mask.shape[1] - 1))
        v = int(np.clip(round(p[1]), 0, mask.shape[0] - 1))
        sign = 1.0 if mask[v, u] else -1.0
    return Segmentation(mask, sim, tau, quality, areas, spline, st["hue"], st["hue_sd"],
                        st["sat"], st["sat_sd"], sign)
