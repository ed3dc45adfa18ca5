"""Rotation matrices for NumPy arrays and CasADi symbols alike.

The exponential map (Rodrigues' formula) is the rotation update of the nodal
reparameterisation (thesis eq. 2.3 and 2.7): rotating by ``exp(theta * n)``
about a unit axis ``n`` turns a joint by exactly ``theta``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def skew(v):
    """The matrix ``[v]x`` with ``[v]x w = v x w`` (NumPy or CasADi)."""
    if isinstance(v, np.ndarray):
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
    )


def director_rotation(q12) -> np.ndarray:
    """The rotation matrix of a body's director configuration ``q12 = (x, d1, d2, d3)``
    (thesis eq. 2.1): the directors as its columns."""
    return np.asarray(q12)[3:12].reshape(3, 3).T


def rotation_taking_z_to(direction) -> np.ndarray:
    """A rotation whose third column is the unit ``direction`` (the identity when it is z
    already; otherwise its first column is the part of x, or of y for a direction near x,
    normal to it)."""
    z = np.asarray(direction, float)
    z = z / np.linalg.norm(z)
    if abs(z[2] - 1.0) < 1e-12:
        return np.eye(3)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = helper - (helper @ z) * z
    x = x / np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def rotation_about(axis, angle):
    """Rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues' formula)."""
    k = skew(axis)
    if isinstance(k, np.ndarray):
        return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)
    return ca.DM.eye(3) + ca.sin(angle) * k + (1.0 - ca.cos(angle)) * (k @ k)


def exp_so3(theta):
    """Rotation matrix ``exp([theta]x)`` of a rotation vector (NumPy or CasADi).

    The CasADi version switches to the Taylor series of ``sin(t)/t`` and
    ``(1 - cos t)/t^2`` below ``t^2 = 1e-4``, so it is smooth with exact first
    and second derivatives at ``theta = 0`` (where the null-space matrix is
    evaluated).
    """
    k = skew(theta)
    if isinstance(k, np.ndarray):
        t = float(np.linalg.norm(theta))
        if t < 1e-8:
            a, b = 1.0 - t * t / 6.0, 0.5 - t * t / 24.0
        else:
            a, b = np.sin(t) / t, (1.0 - np.cos(t)) / t**2
        return np.eye(3) + a * k + b * (k @ k)
    t2 = ca.dot(theta, theta)
    small = t2 < 1e-4
    t = ca.sqrt(ca.if_else(small, 1.0, t2))
    a = ca.if_else(small, 1 - t2 / 6 + t2**2 / 120 - t2**3 / 5040, ca.sin(t) / t)
    b = ca.if_else(small, 0.5 - t2 / 24 + t2**2 / 720 - t2**3 / 40320, (1 - ca.cos(t)) / t2)
    return ca.DM.eye(3) + a * k + b * (k @ k)


def log_so3(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (NumPy), the inverse of :func:`exp_so3`."""
    cos_t = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    t = np.arccos(cos_t)
    w = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    if t < 1e-8:
        return w / 2.0
    if np.pi - t < 1e-6:
        # Near pi: the axis is the dominant column of (R + I) / 2.
        m = (rotation + np.eye(3)) / 2.0
        axis = m[:, int(np.argmax(np.diag(m)))]
        axis = axis / np.linalg.norm(axis)
        return t * axis
    return t / (2.0 * np.sin(t)) * w


def rpy_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of a rotation matrix."""
    r = np.asarray(rotation)
    pitch = np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0]))
    if np.hypot(r[0, 0], r[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        return np.array([np.arctan2(-r[1, 2], r[1, 1]), pitch, 0.0])
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def cardan_xyz(rotation):
    """Cardan angles (alpha, beta, gamma) of ``R = Rx(alpha) Ry(beta) Rz(gamma)``, thesis eq. 4.36.

    Flexion/extension ``alpha``, adduction/abduction ``beta`` and
    pronation/supination ``gamma``. Works on NumPy arrays and CasADi symbols.
    """
    if isinstance(rotation, np.ndarray):
        atan2, sqrt = np.arctan2, np.sqrt
        out = np.array
    else:
        atan2, sqrt = ca.atan2, ca.sqrt
        out = lambda xs: ca.vertcat(*xs)  # noqa: E731
    r = rotation
    alpha = atan2(-r[1, 2], r[2, 2])
    beta = atan2(r[0, 2], sqrt(r[1, 2] ** 2 + r[2, 2] ** 2))
    gamma = atan2(-r[0, 1], r[0, 0])
    return out([alpha, beta, gamma])
