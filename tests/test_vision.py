"""Camera 2's vision-based contour estimator (issue 7, the paper's Sec. VI-B) on frames
rendered from the MuJoCo cell, robots placed kinematically near the task's nominal contact
configuration: the segmentation and spline against the true edge projected into the image,
the knot tracker following a moving contour, the tangent against the true theta_a, loss,
the ISEF filter, input checks."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import SPECS

import itascc
from itascc.errors import InputError
from itascc.sim.paper.eval_vision import Replay
from itascc.sim.paper.scene import build_scene, camera_rig
from itascc.vision import (
    CameraModel,
    CameraRenderer,
    VisionConfig,
    VisionContourEstimator,
    camera_geometry,
    seed_pixel,
)
from itascc.vision.segment import SegmentConfig, initialise
from itascc.vision.track import isef, isef_edges, isef_kernel


@pytest.fixture(scope="module")
def cell():
    spec = itascc.parse_spec(SPECS / "contour_following.yaml")
    scene = build_scene(spec)
    cam = CameraModel()
    rend = CameraRenderer(scene.model, cam, seed=3)
    q0 = np.r_[spec.robots[0].q_nominal, spec.robots[1].q_nominal]
    yield scene, cam, rend, Replay(scene), q0
    rend.close()


def true_edge_px(scene, cam, d) -> np.ndarray:
    """The true contour (the plate body's front face) projected into camera 2."""
    m = scene.model
    b, c = m.body("plate").id, m.camera("camera2").id
    pts, _, _ = scene.config.contour.sample(0.0005)
    Pw = pts @ d.xmat[b].reshape(3, 3)[:, :2].T + d.xpos[b]
    Pc = (Pw - d.cam_xpos[c]) @ d.cam_xmat[c].reshape(3, 3)
    uv = cam.project(Pc)
    return uv[(Pc[:, 2] < 0) & cam.inside(uv, -20)]


def edge_rms(sp, edge: np.ndarray) -> float:
    p = sp.point(np.linspace(0, sp.length, 60))
    d = np.min(np.linalg.norm(p[:, None, :] - edge[None, :, :], axis=2), axis=1)
    return float(np.sqrt(np.mean(d ** 2)))


def true_theta(scene, rep: Replay, d) -> float:
    """y4's true value, as ``Simulation._record`` computes it."""
    m = scene.model
    b, s = m.body("plate").id, m.site("probe_tip").id
    R, pos = d.xmat[b].reshape(3, 3), d.xpos[b]
    p = R.T @ (d.site_xpos[s] - pos)
    i = int(np.argmin(np.sum((rep.pts - p[:2]) ** 2, axis=1)))
    x = R.T @ d.site_xmat[s].reshape(3, 3)[:, 0]
    return float((np.arctan2(x[1], x[0]) - rep.ang[i] + np.pi) % (2 * np.pi) - np.pi)


def frame(cell, q):
    scene, cam, rend, rep, _ = cell
    d = rep.set(q)
    return d, rend.capture(d), *camera_geometry(scene.model, d, camera_rig(scene))


def test_segmentation_and_spline_fit_the_true_edge(cell):
    scene, cam, rend, rep, q0 = cell
    d, img, T, p, R = frame(cell, q0)
    seed = seed_pixel(cam, T, p, R)
    n = T[:3, 2]
    c_px = cam.project(p - (n @ (p - T[:3, 3])) * n)
    seg = initialise(img, seed, c_px, SegmentConfig())
    assert seg.spline is not None
    # the mask is the plate: the seed inside, the probe's cylinder and the background out
    assert seg.mask[int(seed[1]), int(seed[0])]
    frac = seg.mask.mean()
    assert 0.2 < frac < 0.8
    edge = true_edge_px(scene, cam, d)
    assert edge_rms(seg.spline, edge) < 2.0
    # and the tracker's first correction makes it sub-pixel-accurate
    est = VisionContourEstimator(cam, VisionConfig())
    res = est.process(img, T, p, R, seed)
    assert res.ok and res.initialised
    assert edge_rms(est.spline, edge) < 1.5


def test_tracker_follows_a_moving_contour_and_the_tangent(cell):
    """Robot 1's wrist turns the plate in its plane and its shoulder moves it: the contour
    moves across the image by several pixels a frame; the tracker follows without
    re-initialising and the tangent stays within 3 degrees of the truth."""
    scene, cam, rend, rep, q0 = cell
    est = VisionContourEstimator(cam, VisionConfig())
    errs, rms, moved = [], [], []
    start = None
    for k in range(10):
        q = q0.copy()
        q[5] += 0.01 * k  # robot 1's wrist 3: the plate turns about its normal
        q[0] += 0.003 * k  # its shoulder: the plate moves across the image
        d, img, T, p, R = frame(cell, q)
        res = est.process(img, T, p, R, seed_pixel(cam, T, p, R) if k == 0 else None)
        assert res.ok, res.reason
        assert res.initialised == (k == 0)
        edge = true_edge_px(scene, cam, d)
        rms.append(edge_rms(est.spline, edge))
        errs.append(res.theta - true_theta(scene, rep, d))
        assert res.var >= np.radians(0.5) ** 2
        start = edge if start is None else start
        moved.append(np.median(np.abs(edge[:, 0] - np.median(start[:, 0]))))
    assert max(rms) < 2.0
    assert np.degrees(np.sqrt(np.mean(np.square(errs)))) < 3.0
    assert np.degrees(np.max(np.abs(errs))) < 4.0
    assert moved[-1] > 5.0  # px: the edge did move across the image


def test_tangent_sign_and_curvature_on_the_straight_edge(cell):
    scene, cam, rend, rep, q0 = cell
    est = VisionContourEstimator(cam, VisionConfig())
    for dq in (-0.05, 0.0, 0.05):  # robot 2's wrist 3 turns the probe about its axis
        q = q0.copy()
        q[11] += dq
        est.reset()
        for k in range(3):  # initialised, then tracked over two more frames (new noise)
            d, img, T, p, R = frame(cell, q)
            res = est.process(img, T, p, R, seed_pixel(cam, T, p, R) if k == 0 else None)
            assert res.ok
        assert res.theta == pytest.approx(true_theta(scene, rep, d), abs=np.radians(3.0))
        assert abs(res.curvature) < 10.0  # 1/m (the corners have 10 to 33), the edge is straight


def test_lost_when_the_contour_leaves_the_image(cell):
    scene, cam, rend, rep, q0 = cell
    est = VisionContourEstimator(cam, VisionConfig())
    d, img, T, p, R = frame(cell, q0)
    assert est.process(img, T, p, R, seed_pixel(cam, T, p, R)).ok
    lost = None
    for k in range(1, 8):  # robot 1 turns away
        q = q0.copy()
        q[0] += 0.08 * k
        d, img, T, p, R = frame(cell, q)
        res = est.process(img, T, p, R)
        if not res.ok:
            lost = res
            break
    assert lost is not None and np.isnan(lost.theta) and np.isnan(lost.curvature)
    # stays lost without a new seed, even back at the start
    d, img, T, p, R = frame(cell, q0)
    res = est.process(img, T, p, R)
    assert not res.ok and np.isnan(res.theta)
    assert est.process(img, T, p, R, seed_pixel(cam, T, p, R)).ok  # a new click
    est.reset()
    assert not est.process(img, T, p, R).ok  # reset: un-initialised


def test_isef_is_the_exponential_kernel_convolution():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((3, 150))
    for b in (0.3, 0.6, 0.85):
        half = 200
        k = isef_kernel(b, half)
        assert k.sum() == pytest.approx(1.0, abs=1e-12)
        ref = np.array([np.convolve(np.pad(r, half, mode="edge"), k, mode="same")[half:-half]
                        for r in x])
        np.testing.assert_allclose(isef(x, b), ref, atol=1e-10)
        np.testing.assert_allclose(isef(x.T, b, axis=0), ref.T, atol=1e-10)
    # a step: the edge strength peaks at the step
    step = np.r_[np.zeros(30), np.ones(30)] * 50 + rng.normal(0, 0.5, 60)
    strength, pos = isef_edges(step, 0.6)
    j = int(np.argmax(strength))
    assert abs(j - 29.5) <= 1.0 and abs(pos[j] - 29.5) <= 0.5


def test_bad_inputs_raise_input_error(cell):
    scene, cam, rend, rep, q0 = cell
    d, img, T, p, R = frame(cell, q0)
    est = VisionContourEstimator(cam, VisionConfig())
    with pytest.raises(InputError):
        est.process(img.astype(np.float32), T, p, R)
    with pytest.raises(InputError):
        est.process(img[:, :, :2], T, p, R)
    with pytest.raises(InputError):
        est.process(img[:100], T, p, R)
    with pytest.raises(InputError):
        est.process(img, T[:3], p, R)
    with pytest.raises(InputError):
        est.process(img, T, np.r_[p, 1.0], R)
    with pytest.raises(InputError):
        est.process(img, T, p * np.nan, R)
    with pytest.raises(InputError):
        est.process(img, T, p, R, seed_px=(1e4, 1e4))


def test_camera_model_projects_onto_the_depth_buffer(cell):
    """The intrinsics agree with MuJoCo's rendering: the probe tip's axis point lands on
    the probe in the depth image at the depth of its camera-frame z, and the defocus leaves
    the in-focus plate sharp."""
    scene, cam, rend, rep, q0 = cell
    d = rep.set(q0)
    rgb, depth = rend.render(d)
    m = scene.model
    c = m.camera("camera2").id
    s = m.site("probe_tip").id
    Rs = d.site_xmat[s].reshape(3, 3)
    # a point on the probe's surface facing the camera, 2 cm up its axis
    pw = d.site_xpos[s] + 0.02 * Rs[:, 2]
    pc = (pw - d.cam_xpos[c]) @ d.cam_xmat[c].reshape(3, 3)
    u, v = cam.project(pc)
    z = depth[int(round(v)), int(round(u))]
    assert z == pytest.approx(-pc[2], abs=0.012)  # within the probe's radius
    assert cam.coc_px(np.array([cam.focus_distance]))[0] == pytest.approx(0.0)
    assert cam.coc_px(np.array([2.0]))[0] > 3.0
    blurred = cam.apply(rgb, depth, None).astype(float)
    assert blurred.shape == rgb.shape


def test_the_camera_band_is_all_the_tracker_reads(cell):
    """While tracking, the camera model runs on the band of the estimator's roi(T): there its
    blur is the whole frame's bit for bit, and the tracker's result does not change when
    every pixel outside the band is replaced by noise."""
    scene, cam, rend, rep, q0 = cell
    est = VisionContourEstimator(cam, VisionConfig())
    d, img, T, p, R = frame(cell, q0)
    assert est.roi() is None  # not tracking: the whole frame
    assert est.process(img, T, p, R, seed_pixel(cam, T, p, R)).ok
    q = q0.copy()
    q[5] += 0.01
    d = rep.set(q)
    T, p, R = camera_geometry(scene.model, d, camera_rig(scene))
    u0, v0, u1, v1 = roi = est.roi(T)  # around the knots predicted for this frame
    assert 0 <= u0 < u1 <= cam.width and 0 <= v0 < v1 <= cam.height
    assert (u1 - u0) * (v1 - v0) < 0.5 * cam.width * cam.height  # a band, not the frame
    rgb, depth = rend.render(d)
    whole = cam.apply(rgb, depth, None)
    band = cam.apply(rgb, depth, None, roi)
    np.testing.assert_array_equal(band[v0:v1, u0:u1], whole[v0:v1, u0:u1])
    garbage = np.random.default_rng(0).integers(0, 256, whole.shape, dtype=np.uint8)
    garbage[v0:v1, u0:u1] = whole[v0:v1, u0:u1]
    est2 = copy.deepcopy(est)
    a, b = est.process(whole, T, p, R), est2.process(garbage, T, p, R)
    assert a.ok and b.ok
    assert a.theta == b.theta and a.var == b.var
    np.testing.assert_array_equal(a.knots_px, b.knots_px)


def test_geoms_outside_the_frustum_are_culled_and_the_frame_is_the_same(cell):
    """The renderer leaves out of the scene the geoms and sites whose bounding spheres lie
    outside the camera's frustum (the persons, robot 2's base, the scanner): the frame and its
    depth are the same bit for bit at several poses, with fewer geoms drawn; a window of the
    frame culls more. The model is as it was after each frame."""
    scene, cam, rend, rep, q0 = cell
    rng = np.random.default_rng(11)
    groups = scene.model.geom_group.copy()
    for k in range(4):
        d = rep.set(q0 + (0.0 if k == 0 else 0.1) * rng.standard_normal(q0.shape))
        rend.cull.enabled = False
        rgb, depth = rend.render(d)
        n_all = rend.renderer.scene.ngeom
        rend.cull.enabled = True
        rgb_c, depth_c = rend.render(d)
        n_seen = rend.renderer.scene.ngeom
        np.testing.assert_array_equal(rgb_c, rgb)
        np.testing.assert_array_equal(depth_c, depth)
        assert n_seen < n_all
        rend.render(d, (140, 40, 197, 207))
        assert rend.renderer.scene.ngeom < n_seen
        np.testing.assert_array_equal(scene.model.geom_group, groups)


def test_only_a_fovy_camera_without_reflections_is_culled():
    """The cull's frustum is the fovy camera's: a camera given by its sensor size, or a
    scene with a reflective material (geoms out of view seen in a mirror), culls nothing."""
    import mujoco

    from itascc.vision.camera import _FrustumCull

    def cull(camera: str, material: str = "") -> bool:
        m = mujoco.MjModel.from_xml_string(f"""<mujoco><asset>{material}</asset><worldbody>
            <camera name="fovy" fovy="50"/>
            <camera name="sensor" sensorsize="0.01 0.0075" focal="0.01 0.01"
                    resolution="320 240"/>
            <geom size="0.1"/></worldbody></mujoco>""")
        return _FrustumCull(m, camera, CameraModel(), mujoco.MjvOption()).enabled

    assert cull("fovy")
    assert not cull("sensor")
    assert not cull("fovy", '<material name="mirror" reflectance="0.5"/>')


def test_a_window_of_the_frame_is_rendered_alone(cell):
    """capture(roi) renders only the band and the blur's reach around it, through that window
    of the frustum: its pixels are the whole frame's to the rasteriser's rounding (a few in a
    hundred differ by a grey level, a pixel centre on a silhouette may fall to the other
    side), the rest is black with no depth, and the tracker's tangent is the same to a small
    fraction of a degree."""
    scene, cam, rend, rep, q0 = cell
    est = VisionContourEstimator(cam, VisionConfig())
    d, img, T, p, R = frame(cell, q0)
    assert est.process(img, T, p, R, seed_pixel(cam, T, p, R)).ok
    q = q0.copy()
    q[5] += 0.01
    d = rep.set(q)
    T, p, R = camera_geometry(scene.model, d, camera_rig(scene))
    roi = est.roi(T)
    r = cam.blur_radius
    u0, v0, u1, v1 = box = (max(roi[0] - r, 0), max(roi[1] - r, 0),
                            min(roi[2] + r, cam.width), min(roi[3] + r, cam.height))
    rgb, depth = rend.render(d)
    rgb_w, depth_w = rend.render(d, box)
    diff = np.abs(rgb_w[v0:v1, u0:u1].astype(int) - rgb[v0:v1, u0:u1].astype(int)).max(axis=2)
    assert np.mean(diff > 0) < 0.1 and np.mean(diff > 2) < 0.005
    zd = np.abs(depth_w[v0:v1, u0:u1] / depth[v0:v1, u0:u1] - 1.0)
    assert np.mean(zd > 1e-5) < 0.005
    outside = np.ones(depth.shape, bool)
    outside[v0:v1, u0:u1] = False
    assert not rgb_w[outside].any() and np.isnan(depth_w[outside]).all()
    est2 = copy.deepcopy(est)
    a = est.process(cam.apply(rgb, depth, None, roi), T, p, R)
    b = est2.process(cam.apply(rgb_w, depth_w, None, roi), T, p, R)
    assert a.ok and b.ok
    assert abs(np.degrees(a.theta - b.theta)) < 0.05
    rgb_e, depth_e = rend.render(d, (10, 10, 10, 20))  # an empty window: nothing rendered
    assert not rgb_e.any() and np.isnan(depth_e).all()


def test_the_defocus_computes_only_the_levels_its_pixels_take(cell):
    """CameraModel.defocus leaves out the blur levels that no pixel's hat weight takes and
    filters the masked colour and the mask in one pass: the image is, bit for bit, the blend
    of every level computed one by one (the model as first written), on a rendered band and
    on random ones of every blur."""
    from scipy import ndimage

    scene, cam, rend, rep, q0 = cell

    def every_level(rgb, depth):
        img = rgb.astype(np.float32)
        sig = np.linspace(0.0, cam.max_blur_sigma, cam.blur_levels)
        sigma_px = 0.5 * cam.coc_px(depth)
        levels = [img]
        for sk in sig[1:]:
            m = (sigma_px >= 0.5 * sk).astype(np.float32)
            num = ndimage.gaussian_filter(img * m[..., None], (sk, sk, 0), truncate=2.5)
            den = ndimage.gaussian_filter(m, sk, truncate=2.5)[..., None]
            levels.append(np.where(den > 1e-3, num / np.maximum(den, 1e-3), img))
        x = np.clip(sigma_px / (sig[1] - sig[0]), 0, cam.blur_levels - 1 - 1e-6).astype(
            np.float32)
        out = np.zeros_like(img)
        for k, level in enumerate(levels):
            out += np.maximum(0.0, 1.0 - np.abs(x - k))[..., None] * level
        return out

    rgb, depth = rend.render(rep.set(q0))
    bands = [(rgb[40:207, 132:189], depth[40:207, 132:189]), (rgb, depth)]
    rng = np.random.default_rng(4)
    for k in range(12):
        h, w = rng.integers(4, 90, 2)
        dz = rng.choice([cam.focus_distance, 0.3, 0.6, 2.0, 6.0], (h, w)) * rng.uniform(
            0.95, 1.05, (h, w))
        bands.append((rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
                      (np.full((h, w), cam.focus_distance) if k % 4 == 0 else dz).astype(
                          np.float32)))
    for rgb_b, depth_b in bands:
        np.testing.assert_array_equal(cam.defocus(rgb_b, depth_b), every_level(rgb_b, depth_b))


def test_the_spline_is_scipys_natural_cubic_spline(cell):
    """EdgeSpline solves its natural spline itself: points, derivatives and curvature are
    scipy's CubicSpline(bc_type="natural") on the chord-length parameter, to rounding, inside
    the span and at its knots; beyond the ends it extends linearly."""
    from scipy.interpolate import CubicSpline

    from itascc.vision.spline import EdgeSpline

    rng = np.random.default_rng(2)
    for n in (3, 4, 7, 12, 25):
        knots = np.cumsum(rng.uniform(1.0, 15.0, (n, 2)) * rng.choice([-1, 1], (n, 2)), axis=0)
        sp = EdgeSpline(knots)
        ref = CubicSpline(sp.s, knots, bc_type="natural")
        s = np.r_[np.linspace(0.0, sp.length, 97), sp.s]
        scale = np.max(np.abs(knots))
        np.testing.assert_allclose(sp.point(s), ref(s), rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(sp.d1(s), ref(s, 1), rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(sp.d2(s), ref(s, 2), rtol=0, atol=1e-9 * scale)
        assert sp.point(1.0).shape == (2,) and sp.curvature(1.0).shape == ()
        t1 = sp.tangent(sp.length)
        np.testing.assert_allclose(sp.point(sp.length + 2.0), knots[-1] + 2.0 * t1)


def far_edge_frames(cell, n: int = 32, rate: float = 0.4):
    """Frames of a moving plate (as in the tracker test) with a far object of the plate's own
    mean colour right behind the lower half of its edge, out of focus (blurred), that grows
    outwards by ``rate`` px a frame: its boundary is an edge like the plate's, a few pixels
    beyond it (the person's jacket behind the plate in experiment 1 at 94-98 s)."""
    from scipy import ndimage

    scene, cam, rend, rep, q0 = cell
    rng = np.random.default_rng(5)
    frames, colour = [], None
    for k in range(n):
        q = q0.copy()
        q[5] += 0.004 * k
        q[0] += 0.0015 * k
        d = rep.set(q)
        rgb, depth = rend.render(d)
        img = cam.apply(rgb, depth, None).astype(np.float32)
        if colour is None:
            colour = img[depth < 0.25].reshape(-1, 3).mean(axis=0)  # the plate's
        near = depth < 0.5
        band = ~near & (ndimage.distance_transform_edt(~near) <= rate * k)
        band &= np.arange(cam.height)[:, None] > cam.height // 2
        m = ndimage.gaussian_filter(band.astype(np.float32), 2.0)[..., None]
        img = img * (1 - m) + m * colour
        img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        # the truth now: the replay's MjData is the next frame's too
        frames.append((true_theta(scene, rep, d), true_edge_px(scene, cam, d), img,
                       *camera_geometry(scene.model, d, camera_rig(scene))))
    return frames


def test_tracker_stays_on_the_plate_with_a_far_edge_behind_it(cell):
    """Issue 18, item 5: the knots are predicted from the plate's motion (the kinematics) and
    held on the memory of the edge on the plate when they would jump outwards onto the far
    object's edge: the tangent stays within 3 degrees. Without that prior the same frames
    pull the knots onto the far edge (the tracker before the fix)."""
    scene, cam, rend, rep, q0 = cell
    frames = far_edge_frames(cell)
    errs = {}
    for prior in (True, False):
        est = VisionContourEstimator(cam, VisionConfig(predict=prior, memory=prior))
        e = []
        for k, (theta, _, img, T, p, R) in enumerate(frames):
            res = est.process(img, T, p, R, seed_pixel(cam, T, p, R) if k == 0 else None)
            if res.ok:
                e.append(res.theta - theta)
            else:
                assert prior and "held on the contour's memory" in res.reason, res.reason
        errs[prior] = np.degrees(np.abs(e))
        if prior:
            assert len(e) >= 0.8 * len(frames)
            assert edge_rms(est.spline, frames[-1][1]) < 2.0
    assert np.sqrt(np.mean(errs[True] ** 2)) < 1.5 and errs[True].max() < 3.0
    assert errs[False].max() > 8.0  # the far edge does pull the unprimed tracker


def test_the_knots_are_predicted_from_the_plates_motion(cell):
    """Robot 1's elbow moves the plate between two frames so that its edge jumps 20 px in the
    image, twice the search segment: the knots predicted from the kinematics (their plane
    coordinates are fixed on the plate) find the edge; the previous frame's knots do not."""
    from itascc.vision.spline import EdgeSpline

    scene, cam, rend, rep, q0 = cell
    for predict in (True, False):
        est = VisionContourEstimator(cam, VisionConfig(predict=predict))
        d, img, T, p, R = frame(cell, q0)
        assert est.process(img, T, p, R, seed_pixel(cam, T, p, R)).ok
        before = EdgeSpline(est.spline.knots.copy())
        q = q0.copy()
        q[2] += 0.03
        d, img, T, p, R = frame(cell, q)
        edge = true_edge_px(scene, cam, d)
        assert edge_rms(before, edge) > 15.0  # px
        res = est.process(img, T, p, R)
        if predict:
            assert res.ok, res.reason
            assert edge_rms(est.spline, edge) < 1.0
            assert res.theta == pytest.approx(true_theta(scene, rep, d), abs=np.radians(2.0))
        else:
            assert not res.ok or edge_rms(est.spline, edge) > 5.0


def test_offsets_to_curve():
    from itascc.vision.track import offsets_to_curve

    curve = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    pts = np.array([[5.0, 3.0], [15.0, -2.0], [30.0, 1.0], [5.0, 20.0]])
    nrm = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    d = offsets_to_curve(pts, nrm, curve, 10.0)
    np.testing.assert_allclose(d[:2], [-3.0, 2.0])
    assert np.isnan(d[2]) and np.isnan(d[3])  # beyond the curve's end; beyond the reach


def test_the_replay_reads_the_persons_and_the_lost_camera_frames(tmp_path):
    """eval_vision stands the logged persons where they were (what camera 2 sees behind the
    plate) and drops a scenario's camera_lost frames."""
    from itascc.sim.paper.eval_vision import camera_lost_windows, person_columns

    log = tmp_path / "log.csv"
    log.write_text("t,true.contact_x,true.contact_y,true.walker.x,true.walker.y,"
                   "true.fault_person0.x,true.fault_person0.y,true.y4\n0,0,0,1,2,3,4,0\n")
    assert person_columns(log) == [("true.walker.x", "true.walker.y"),
                                   ("true.fault_person0.x", "true.fault_person0.y")]
    assert camera_lost_windows(None) == []
    assert camera_lost_windows("experiment1_faults") == [(42.0, 43.0), (90.0, 91.0)]
