"""Camera 2: off-screen rendering of the MuJoCo cell and a realistic camera model on top.

- pinhole intrinsics from MuJoCo's vertical field of view and the image size (square pixels,
  principal point at the image centre); MuJoCo cameras look along -z with y up, image rows
  grow downwards: ``u = cx + f x / (-z)``, ``v = cy - f y / (-z)`` (pixel centres at integer
  coordinates);
- thin-lens defocus: the circle of confusion of a point at depth z for a lens of aperture
  diameter A focused at z_f is ``c = f_px A |1/z - 1/z_f|`` pixels (z_f much larger than the
  focal length); the image is blurred with a few Gaussian levels (sigma = c / 2) and each
  pixel blends the two levels that bracket its own circle of confusion, computed from
  MuJoCo's depth buffer (the plate near the focus distance stays sharp, the far background is
  blurred: the defocus cue of the paper's Sec. VI-B); each level is a normalised convolution
  over the pixels at least that much out of focus, so that the sharp plate occluding the far
  background does not bleed into the background's blur (a gather approximation of partial
  occlusion);
- sensor noise: Gaussian read noise plus signal-dependent shot noise, quantised to 8 bits.

Reference: Smits et al., "iTASC: a tool for multi-sensor integration in robot manipulation",
Sec. VI-B (camera 2 estimates the contour tangent at the contact point).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class CameraModel:
    width: int = 320
    height: int = 240
    fovy_deg: float = 50.0
    focus_distance: float = 0.16  # m, camera 2 to its contact point
    aperture: float = 0.003  # m, lens aperture diameter
    blur_levels: int = 4  # Gaussian levels, sigma from 0 to max_blur_sigma
    max_blur_sigma: float = 3.0  # px
    read_noise: float = 2.0  # DN, standard deviation
    shot_noise: float = 0.05  # DN per DN of signal (variance)

    @property
    def f(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.height / np.tan(np.radians(self.fovy_deg) / 2)

    @property
    def cx(self) -> float:
        return 0.5 * (self.width - 1)

    @property
    def cy(self) -> float:
        return 0.5 * (self.height - 1)

    @property
    def K(self) -> np.ndarray:
        """Intrinsics of the camera with z along the ray and y down (the OpenCV convention);
        the MuJoCo frame is diag(1, -1, -1) of it."""
        return np.array([[self.f, 0, self.cx], [0, self.f, self.cy], [0, 0, 1.0]])

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """(..., 3) points in the MuJoCo camera frame -> (..., 2) pixels (u column, v row)."""
        p = np.asarray(p_cam, dtype=float)
        zf = -p[..., 2]
        return np.stack([self.cx + self.f * p[..., 0] / zf,
                         self.cy - self.f * p[..., 1] / zf], axis=-1)

    def ray(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 3) ray directions in the MuJoCo camera frame (z = -1)."""
        uv = np.asarray(uv, dtype=float)
        return np.stack([(uv[..., 0] - self.cx) / self.f, -(uv[..., 1] - self.cy) / self.f,
                         -np.ones(uv.shape[:-1])], axis=-1)

    def inside(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        return ((uv[..., 0] >= margin) & (uv[..., 0] <= self.width - 1 - margin)
                & (uv[..., 1] >= margin) & (uv[..., 1] <= self.height - 1 - margin))

    def coc_px(self, depth: np.ndarray) -> np.ndarray:
        """Circle-of-confusion diameter in pixels of points at ``depth`` (m, along the axis)."""
        z = np.maximum(np.asarray(depth, dtype=float), 1e-6)
        return self.f * self.aperture * np.abs(1.0 / z - 1.0 / self.focus_distance)

    def defocus(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Thin-lens blur of a (H, W, 3) image given its (H, W) depth: float32 result.

        Level k blurs by a normalised convolution over the pixels that are themselves at
        least that much out of focus, so that a sharp occluding edge (the plate in front of
        the far background) does not bleed its colour into the blurred background behind it.
        """
        img = rgb.astype(np.float32)
        sig = np.linspace(0.0, self.max_blur_sigma, self.blur_levels)
        sigma_px = 0.5 * self.coc_px(depth)
        step = sig[1] - sig[0]
        x = np.clip(sigma_px / step, 0, self.blur_levels - 1 - 1e-6).astype(np.float32)
        # each pixel blends the two levels that bracket it: hat weights max(0, 1 - |x - k|);
        # a level no pixel takes is not computed (the band of the tracker: the plate in focus
        # and a background a level or two out of it)
        out = np.zeros_like(img)
        for k, sk in enumerate(sig):
            w = np.maximum(0.0, 1.0 - np.abs(x - k))
            if not w.any():
                continue
            level = img
            if k > 0:
                m = (sigma_px >= 0.5 * sk).astype(np.float32)
                # the masked colour and the mask in one pass (channel by channel the same)
                f = ndimage.gaussian_filter(np.concatenate([img * m[..., None], m[..., None]],
                                                           axis=2), (sk, sk, 0), truncate=2.5)
                num, den = f[..., :3], f[..., 3:]
                level = np.where(den > 1e-3, num / np.maximum(den, 1e-3), img)
            out += w[..., None] * level
        return out

    def noise(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Read and shot noise on a float image (DN), quantised to uint8."""
        sd = np.sqrt(self.read_noise ** 2 + self.shot_noise * np.maximum(img, 0))
        out = img + sd * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    @property
    def blur_radius(self) -> int:
        """Pixels that the blur of one pixel reads around it (the Gaussians' truncation)."""
        return int(2.5 * self.max_blur_sigma + 0.5) + 1

    def blur_box(self, roi: tuple[int, int, int, int], width: int, height: int
                 ) -> tuple[int, int, int, int]:
        """The pixels (u0, v0, u1, v1; end-exclusive) that the blur of the band ``roi`` reads:
        the band grown by the blur's reach, clipped to a width x height image."""
        r = self.blur_radius
        u0, v0, u1, v1 = (int(x) for x in roi)
        return max(u0 - r, 0), max(v0 - r, 0), min(u1 + r, width), min(v1 + r, height)

    def apply(self, rgb: np.ndarray, depth: np.ndarray, rng: np.random.Generator | None,
              roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The camera's image of an ideal (pinhole, noiseless) rendering and its depth.

        ``roi`` (u0, v0, u1, v1): only that band is modelled (blur and noise), from the band
        grown by the blur's reach, so that its pixels are those of the whole frame's blur
        (the noise is drawn for the band's pixels only); outside it the image is the ideal
        rendering. The tracker reads only its band (VisionContourEstimator.roi)."""
        if roi is None:
            return self._digitise(self.defocus(rgb, depth), rng)
        h, w = depth.shape
        u0, v0, u1, v1 = (int(x) for x in roi)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        out = rgb.copy()
        if u1 <= u0 or v1 <= v0:
            return out
        a0, b0, a1, b1 = self.blur_box((u0, v0, u1, v1), w, h)
        img = self.defocus(rgb[b0:b1, a0:a1], depth[b0:b1, a0:a1])
        img = img[v0 - b0:v1 - b0, u0 - a0:u1 - a0]
        out[v0:v1, u0:u1] = self._digitise(img, rng)
        return out

    def _digitise(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The sensor's 8-bit output of a float image: with noise, or only rounded."""
        if rng is None:
            return np.clip(np.rint(img), 0, 255).astype(np.uint8)
        return self.noise(img, rng)


class CameraRenderer:
    """Renders a MuJoCo camera off screen (no shadows, no multisampling, no drawn rangefinder
    rays) as RGB and depth, and applies the camera model."""

    def __init__(self, model: mujoco.MjModel, cam: CameraModel, camera: str = "camera2",
                 seed: int | None = 0) -> None:
        self.cam = cam
        self.camera = camera
        samples = model.vis.quality.offsamples
        model.vis.quality.offsamples = 0  # read when the GL context is made, then restored
        try:
            self.renderer = mujoco.Renderer(model, cam.height, cam.width)
        finally:
            model.vis.quality.offsamples = samples
        self.option = mujoco.MjvOption()
        self.option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0
        self.cull = _FrustumCull(model, camera, cam, self.option)
        self.rng = np.random.default_rng(seed) if seed is not None else None
        fovy = float(model.cam_fovy[model.camera(camera).id])
        if abs(fovy - cam.fovy_deg) > 1e-6:
            raise ValueError(f"camera {camera} has fovy {fovy} deg, the model {cam.fovy_deg}")

    def render(self, data: mujoco.MjData, box: tuple[int, int, int, int] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 ideal image and (H, W) depth in m along the optical axis, both read
        from one rendering pass (the OpenGL depth buffer undone as mujoco.Renderer does).

        With ``box`` (u0, v0, u1, v1; end-exclusive, clipped to the image) only those pixels
        are rendered: the same projection restricted to that window of the frustum (its
        pixels are the whole frame's to the rasteriser's rounding: a pixel centre on a
        silhouette may fall to the other side), and the geoms outside that smaller frustum
        are culled; the rest of the image is black and its depth NaN."""
        H, W = self.cam.height, self.cam.width
        u0, v0, u1, v1 = (0, 0, W, H) if box is None else (int(x) for x in box)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W), min(v1, H)
        rgb = np.zeros((H, W, 3), np.uint8)
        depth = np.full((H, W), np.nan, np.float32)
        if u1 <= u0 or v1 <= v0:
            return rgb, depth
        window = (u0, v0, u1, v1) != (0, 0, W, H)
        r = self.renderer
        with self.cull.hidden(data, (u0, v0, u1, v1)):
            r.update_scene(data, camera=self.camera, scene_option=self.option)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        ctx = r._mjr_context  # mujoco.Renderer keeps its context and viewport private
        if r._gl_context:
            r._gl_context.make_current()
        if r.scene.camera[0].orthographic:
            raise ValueError(f"camera {self.camera} is orthographic: the depth is perspective")
        rect = r._rect
        if window:  # the window's part of the frustum, on a viewport of its size
            for c in (r.scene.camera[0], r.scene.camera[1]):  # mono: mjr_render averages
                top, bottom = c.frustum_top, c.frustum_bottom
                half = c.frustum_width or 0.5 * W / H * (top - bottom)  # what mjr_render takes
                left = c.frustum_center - half
                dx, dy = 2.0 * half / W, (top - bottom) / H
                c.frustum_center = left + 0.5 * (u0 + u1) * dx
                c.frustum_width = 0.5 * (u1 - u0) * dx
                # image rows grow downwards, OpenGL's upwards
                c.frustum_bottom, c.frustum_top = bottom + (H - v1) * dy, bottom + (H - v0) * dy
            rect = mujoco.MjrRect(0, 0, u1 - u0, v1 - v0)
        mujoco.mjr_render(rect, r.scene, ctx)
        a = np.empty((v1 - v0, u1 - u0, 3), np.uint8)
        zbuf = np.empty((v1 - v0, u1 - u0), np.float32)
        mujoco.mjr_readPixels(a, zbuf, rect, ctx)
        rgb[v0:v1, u0:u1] = a[::-1]
        depth[v0:v1, u0:u1] = self._metric_depth(zbuf)[::-1]
        return rgb, depth

    def _metric_depth(self, zbuf: np.ndarray) -> np.ndarray:
        """OpenGL depth (reversed Z, perspective) -> metric depth along the axis, in float32
        precision for the projection terms as mujoco.Renderer computes them."""
        m = self.renderer.model
        extent = m.stat.extent
        zfar, znear = np.float32(m.vis.map.zfar * extent), np.float32(m.vis.map.znear * extent)
        c = -(zfar + znear) / (zfar - znear)
        d = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c = np.float32(-0.5) * c - np.float32(0.5)
        d = np.float32(-0.5) * d
        return (d / (zbuf.astype(np.float64) + c)).astype(np.float32)

    def capture(self, data: mujoco.MjData,
                roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The camera's image; with ``roi``, rendered and modelled only in that band and the
        blur's reach around it (CameraModel.apply), the rest black."""
        box = None if roi is None else self.cam.blur_box(roi, self.cam.width, self.cam.height)
        rgb, depth = self.render(data, box)
        return self.cam.apply(rgb, depth, self.rng, roi)

    def close(self) -> None:
        self.renderer.close()


class _FrustumCull:
    """The geoms and sites wholly outside the camera's view frustum left out of its scene.

    The software rasteriser (EGL without a GPU: Mesa's llvmpipe) spends most of a frame on
    the vertices of every geom in the scene, seen or not, about 0.1 ms each: the persons, the
    other arm, the pillar are behind or beside camera 2. A geom is left out where its bounding
    sphere (MuJoCo's ``geom_rbound`` about ``geom_xpos``, grown by a margin) lies beyond one
    of the frustum's six planes, so nothing it would draw can reach the image: with no shadows
    and no reflections (refused below) the frame is the same pixel for pixel, which the tests
    check. Planes and other unbounded geoms are always drawn. The geoms are left out through a
    visualisation group the model does not use (hidden in this camera's option): their group
    is moved there for mjv_updateScene and moved back at once, so the model is unchanged for
    the physics and the other renderers. Without a free group, with a reflective material or
    for a camera given by its sensor size (its frustum is not the fovy one) nothing is
    culled."""

    MARGIN = 1.01  # the radius grown by 1 % and 1 mm
    BOUNDED = {int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE),
               int(mujoco.mjtGeom.mjGEOM_ELLIPSOID), int(mujoco.mjtGeom.mjGEOM_CYLINDER),
               int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_MESH)}

    def __init__(self, model: mujoco.MjModel, camera: str, cam: CameraModel,
                 option: mujoco.MjvOption) -> None:
        self.model = model
        self.cam_id = model.camera(camera).id
        free_g = sorted(set(range(mujoco.mjNGROUP)) - set(model.geom_group.tolist()))
        free_s = sorted(set(range(mujoco.mjNGROUP)) - set(model.site_group.tolist()))
        reflective = bool(np.any(model.mat_reflectance > 0))
        # the frustum below is the fovy camera's: a camera given by its sensor size and
        # intrinsics (a shifted or other frustum) is not culled
        intrinsic = bool(np.any(model.cam_sensorsize[self.cam_id] > 0))
        self.enabled = bool(free_g and free_s) and not reflective and not intrinsic
        if not self.enabled:
            return
        self.g_free, self.s_free = free_g[-1], free_s[-1]
        option.geomgroup[self.g_free] = 0
        option.sitegroup[self.s_free] = 0
        self.ty = np.tan(np.radians(float(model.cam_fovy[self.cam_id])) / 2)
        self.tx = self.ty * cam.width / cam.height
        self.size = (cam.width, cam.height)
        extent = model.stat.extent
        self.znear, self.zfar = model.vis.map.znear * extent, model.vis.map.zfar * extent
        bounded = np.isin(model.geom_type, list(self.BOUNDED)) & (model.geom_rbound > 0)
        self.geoms = np.flatnonzero(bounded)
        self.geom_r = self.MARGIN * model.geom_rbound[self.geoms] + 1e-3
        self.site_r = self.MARGIN * np.sum(np.abs(model.site_size), axis=1) + 1e-3

    def outside(self, data: mujoco.MjData, pos: np.ndarray, r: np.ndarray,
                box: tuple[int, int, int, int]) -> np.ndarray:
        """Spheres (centres pos, radii r) wholly outside the frustum of the pixels in box."""
        c = self.cam_id
        p = (pos - data.cam_xpos[c]) @ data.cam_xmat[c].reshape(3, 3)  # camera axes, -z ahead
        depth = -p[:, 2]
        (W, H), (u0, v0, u1, v1) = self.size, box
        # the window's side planes x = k depth (y = k depth), k the slopes of its edges
        kl, kr = self.tx * (2.0 * u0 / W - 1.0), self.tx * (2.0 * u1 / W - 1.0)
        kt, kb = self.ty * (1.0 - 2.0 * v0 / H), self.ty * (1.0 - 2.0 * v1 / H)
        x, y = p[:, 0], p[:, 1]
        return ((depth + r < self.znear) | (depth - r > self.zfar)
                | (x - kr * depth > r * np.hypot(1.0, kr))
                | (kl * depth - x > r * np.hypot(1.0, kl))
                | (y - kt * depth > r * np.hypot(1.0, kt))
                | (kb * depth - y > r * np.hypot(1.0, kb)))

    @contextlib.contextmanager
    def hidden(self, data: mujoco.MjData, box: tuple[int, int, int, int]) -> Iterator[None]:
        """The geoms and sites outside the frustum of the pixels in box hidden for a
        mjv_updateScene inside the block."""
        if not self.enabled:
            yield
            return
        m = self.model
        g = self.geoms[self.outside(data, data.geom_xpos[self.geoms], self.geom_r, box)]
        s = np.flatnonzero(self.outside(data, data.site_xpos, self.site_r, box))
        g_was, s_was = m.geom_group[g].copy(), m.site_group[s].copy()
        m.geom_group[g] = self.g_free
        m.site_group[s] = self.s_free
        try:
            yield
        finally:
            m.geom_group[g] = g_was
            m.site_group[s] = s_was
