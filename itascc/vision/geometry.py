"""Geometry between camera 2, the modelled front plane and the probe, from what the robots'
kinematics know (no ground truth): the plane-to-image homography and its inverse. The cell
is read through a ``CameraRig`` of plain data (names in the MuJoCo model, a constant pose),
which the simulator builds (``itascc.sim.paper.scene.camera_rig``).

- the modelled plate frame is the rig's plane body (robot 1's ``tool0``) composed with the
  plane's constant pose on it (the spec's ``workpiece`` offset; not the ``plate`` body, which
  carries the true, unknown front-plane error);
- the camera pose is MuJoCo's camera of the rig, ``camera2`` (robot 2's kinematics and the
  spec's camera frame);
- the probe frame is the rig's site, ``probe_tip`` on robot 2: x along the direction of travel,
  y along the outward contour normal (the task's convention: the probe centre lies at
  y_a > 0), z along the probe axis, out of the plate;
- the contact point is the probe centre displaced by R along minus the probe's y axis (the
  probe's y axis as the estimate of the outward normal: at theta_a of a few degrees the error
  is R sin(theta_a) along the tangent, well under a millimetre).

Reference: Smits et al., iTASC, Sec. VI-B.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraRig:
    """Where camera_geometry reads the cell in a MuJoCo model."""

    plane_body: str  # the body the modelled plane is fixed to
    T_body_plane: np.ndarray  # (4, 4) the modelled plane's constant pose on that body
    camera: str  # the camera
    probe_site: str  # the probe's frame
    probe_radius: float  # m


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def camera_geometry(model: mujoco.MjModel, data: mujoco.MjData, rig: CameraRig
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T_cam_plane (4, 4), p_contact_cam (3,), R_cam_probe (3, 3)) in the MuJoCo camera
    frame of the rig's camera (-z along the ray, y up)."""
    b = model.body(rig.plane_body).id
    T_w_plane = _pose(data.xmat[b].reshape(3, 3), data.xpos[b]) @ rig.T_body_plane
    c = model.camera(rig.camera).id
    T_w_cam = _pose(data.cam_xmat[c].reshape(3, 3), data.cam_xpos[c])
    T_cam_w = np.linalg.inv(T_w_cam)
    s = model.site(rig.probe_site).id
    R_w_probe = data.site_xmat[s].reshape(3, 3)
    R = rig.probe_radius
    p_contact_w = data.site_xpos[s] - R * R_w_probe[:, 1]
    T_cam_plane = T_cam_w @ T_w_plane
    p_contact = T_cam_w[:3, :3] @ p_contact_w + T_cam_w[:3, 3]
    return T_cam_plane, p_contact, T_cam_w[:3, :3] @ R_w_probe


def plane_to_cam(T_cam_plane: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(..., 2) points of the plane (its frame, z = 0) -> (..., 3) camera-frame points."""
    xy = np.asarray(xy, dtype=float)
    return xy @ T_cam_plane[:3, :2].T + T_cam_plane[:3, 3]


def rays_to_plane(T_cam_plane: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(..., 3) camera rays -> (..., 2) plane coordinates of their intersections with the
    plane (the inverse homography)."""
    n = T_cam_plane[:3, 2]
    t = T_cam_plane[:3, 3]
    rays = np.asarray(rays, dtype=float)
    s = (n @ t) / (rays @ n)
    P = s[..., None] * rays - t
    return P @ T_cam_plane[:3, :2]


def seed_pixel(cam, T_cam_plane: np.ndarray, p_contact_cam: np.ndarray,
               R_cam_probe: np.ndarray, inset: float = 0.03) -> tuple[float, float]:
    """The pixel a user would click: a point of the plate ``inset`` m inside the contact
    point (along minus the probe's y axis, the outward normal), on the modelled plane."""
    p = p_contact_cam - inset * R_cam_probe[:, 1]
    n = T_cam_plane[:3, 2]
    p = p - (n @ (p - T_cam_plane[:3, 3])) * n  # onto the plane
    u, v = cam.project(p)
    return float(u), float(v)
