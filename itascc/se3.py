"""Homogeneous transforms as 4x4 CasADi SX matrices (or numpy arrays for constants).

``T_a_b`` is the pose of frame b in frame a: it maps coordinates in b to coordinates in a.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


def rot_axis(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues), as a 4x4 transform."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    c, s = ca.cos(angle), ca.sin(angle)
    K = ca.SX(ca.DM([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]))
    R = ca.SX.eye(3) + s * K + (1 - c) * (K @ K)
    # simplify exact zeros for the principal axes, keeping expressions small
    for i in (0, 1, 2):
        if np.allclose(a, np.eye(3)[i]):
            return rot(i, angle)
    T = ca.SX.eye(4)
    T[:3, :3] = R
    return T


def rot(i: int, angle: ca.SX) -> ca.SX:
    """Rotation about principal axis ``i`` (0 = x, 1 = y, 2 = z)."""
    c, s = ca.cos(angle), ca.sin(angle)
    j, k = (i + 1) % 3, (i + 2) % 3
    T = ca.SX.eye(4)
    T[j, j] = c
    T[j, k] = -s
    T[k, j] = s
    T[k, k] = c
    return T


def trans_axis(axis: np.ndarray, d: ca.SX) -> ca.SX:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    T = ca.SX.eye(4)
    for i in range(3):
        if a[i] != 0.0:
            T[i, 3] = a[i] * d
    return T


def trans(i: int, d: ca.SX) -> ca.SX:
    T = ca.SX.eye(4)
    T[i, 3] = d
    return T


def const(T: np.ndarray) -> ca.SX:
    """A numeric 4x4 transform as SX, with exact zeros and ones kept structural."""
    T = np.asarray(T, dtype=float)
    out = ca.SX.eye(4)
    for i in range(3):
        for j in range(4):
            v = float(T[i, j])
            if abs(v) < 1e-15:
                v = 0.0
            out[i, j] = v
    return out


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """Fixed-axis roll-pitch-yaw, as URDF: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def inv(T: ca.SX) -> ca.SX:
    """Inverse of a rigid transform: (R, p)^-1 = (R^T, -R^T p)."""
    R = T[:3, :3]
    p = T[:3, 3]
    out = ca.SX.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ p
    return out


def perturbed(L: ca.SX, eps: ca.SX) -> ca.SX:
    """[L; 0 0 0 1] (I + hat(eps)): the pose whose [R | p] entries (column-major) are the 12
    symbols L, moved by the body twist eps = (v, w) to first order (its derivative at eps = 0
    is the body Jacobian's)."""
    T = ca.SX.eye(4)
    T[:3, :4] = ca.reshape(L, 3, 4)
    H = ca.SX.zeros(4, 4)
    H[:3, :3] = ca.skew(eps[3:6])
    H[:3, 3] = eps[:3]
    return T @ (ca.SX.eye(4) + H)


def body_jacobian(T: ca.SX, q: ca.SX) -> ca.SX:
    """The body Jacobian (6 x n, rows v then w) of the pose T(q): T(q + dq) = T (I + hat(J dq))
    to first order."""
    Ti = inv(T)
    cols = []
    for i in range(q.numel()):
        dT = ca.reshape(ca.jacobian(ca.vec(T), q[i]), 4, 4)
        if dT.nnz() == 0:
            cols.append(ca.SX(6, 1))
            continue
        B = Ti @ dT
        cols.append(ca.vertcat(B[:3, 3], B[2, 1], B[0, 2], B[1, 0]))
    return ca.horzcat(*cols) if cols else ca.SX(6, 0)


def rotation_error(R: ca.SX) -> ca.SX:
    """2 sin(theta/2) * axis of the rotation R: vee(R - R^T) / sqrt(1 + tr R).

    A diffeomorphism of rotations below 180 degrees onto a ball, with derivative the identity
    at R = I, so Gauss-Newton on it converges from far-off guesses while its Jacobians at
    closure are exactly the twist Jacobians of the velocity loop closure.
    """
    w = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    return w / ca.sqrt(ca.fmax(1.0 + R[0, 0] + R[1, 1] + R[2, 2], 1e-12))


def pose_error(E: ca.SX) -> ca.SX:
    """The translation and the rotation error of the pose E: zero iff E = I."""
    return ca.vertcat(E[:3, 3], rotation_error(E[:3, :3]))


def closure_residual(T_left: ca.SX, T_right: ca.SX) -> ca.SX:
    """Six-vector that vanishes iff the two poses of one frame agree: the translation error
    and the rotation error of E = T_right^-1 T_left, both in the right frame. At closure its
    differential is the relative twist, so its Jacobians are the velocity loop closure."""
    return pose_error(inv(T_right) @ T_left)


def ad_apply(T: ca.SX, X: ca.SX) -> ca.SX:
    """Ad(T) X: the twists X (6 x k, rows v then w, in T's frame) in the frame T is expressed
    in, (R v + p x R w, R w)."""
    R, p = T[:3, :3], T[:3, 3]
    w = R @ X[3:6, :]
    return ca.vertcat(R @ X[:3, :] + ca.skew(p) @ w, w)


def adinv_apply(T: ca.SX, X: ca.SX) -> ca.SX:
    """Ad(T^-1) X = (R^T (v - p x w), R^T w): the twists X (6 x k, in the frame T is expressed
    in) in T's own frame."""
    R, p = T[:3, :3], T[:3, 3]
    return ca.vertcat(R.T @ (X[:3, :] - ca.skew(p) @ X[3:6, :]), R.T @ X[3:6, :])
