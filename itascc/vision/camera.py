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
        levels = [img]
        for sk in sig[1:]:
            m = (sigma_px >= 0.5 * sk).astype(np.float32)
            num = ndimage.gaussian_filter(img * m[..., None], (sk, sk, 0), truncate=2.5)
            den = ndimage.gaussian_filter(m, sk, truncate=2.5)[..., None]
            levels.append(np.where(den > 1e-3, num / np.maximum(den, 1e-3), img))
        step = sig[1] - sig[0]
        x = np.clip(sigma_px / step, 0, self.blur_levels - 1 - 1e-6).astype(np.float32)
        # each pixel blends the two levels that bracket it: hat weights max(0, 1 - |x - k|)
        out = np.zeros_like(img)
        for k, level in enumerate(levels):
            w = np.maximum(0.0, 1.0 - np.abs(x - k))
            if w.any():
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
        r = self.blur_radius
        a0, b0, a1, b1 = max(u0 - r, 0), max(v0 - r, 0), min(u1 + r, w), min(v1 + r, h)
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
        self.rng = np.random.default_rng(seed) if seed is not None else None
        fovy = float(model.cam_fovy[model.camera(camera).id])
        if abs(fovy - cam.fovy_deg) > 1e-6:
            raise ValueError(f"camera {camera} has fovy {fovy} deg, the model {cam.fovy_deg}")

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 ideal image and (H, W) depth in m along the optical axis, both read
        from one rendering pass (the OpenGL depth buffer undone as mujoco.Renderer does)."""
        r = self.renderer
        r.update_scene(data, camera=self.camera, scene_option=self.option)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        ctx = r._mjr_context  # mujoco.Renderer keeps its context and viewport private
        if r._gl_context:
            r._gl_context.make_current()
        if r.scene.camera[0].orthographic:
            raise ValueError(f"camera {self.camera} is orthographic: the depth is perspective")
        mujoco.mjr_render(r._rect, r.scene, ctx)
        rgb = np.empty((self.cam.height, self.cam.width, 3), np.uint8)
        zbuf = np.empty((self.cam.height, self.cam.width), np.float32)
        mujoco.mjr_readPixels(rgb, zbuf, r._rect, ctx)
        return np.flipud(rgb), np.flipud(self._metric_depth(zbuf))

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
        """The camera's image; with ``roi``, modelled only in that band (CameraModel.apply)."""
        rgb, depth = self.render(data)
        return self.cam.apply(rgb, depth, self.rng, roi)

    def close(self) -> None:
        self.renderer.close()
