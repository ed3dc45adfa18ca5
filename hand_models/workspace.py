"""Workspaces of a serial digit: joint-space grids, fingertip point clouds and the
internal rotation of a bone (thesis chapter 2.4).

The kinematics are the director model's: the joint axes ``n_i`` and points ``p_i`` of
:class:`~hand_models.model.Joint` at the reference posture, composed as a product of
exponentials, ``g(theta) = exp(xi_1 theta_1) ... exp(xi_k theta_k) g(0)`` -- the same
rigid displacements that ``Fd`` applies (eq. 2.3, 2.7), evaluated for a whole grid of
postures at once with NumPy (371 293 postures of a thumb in a fraction of a second).
``tests/test_thumb_workspace.py`` checks it against ``Phi`` and Pinocchio.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hand_models.model import HandModel


def rom_grid(limits: np.ndarray, divisions: int = 13) -> np.ndarray:
    """All combinations of ``divisions`` equally spaced values of each joint between its
    limits (``limits`` k x 2, rad): a (divisions^k) x k array (thesis: 13 per DoF)."""
    limits = np.asarray(limits, float)
    axes = [np.linspace(lo, hi, divisions) for lo, hi in limits]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


def _rodrigues(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotations about a unit ``axis`` by each angle: (n, 3, 3)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def chain(model: HandModel, body: str) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The revolute axes ``(n, p, dof)`` from the ground to ``body``, base first."""
    by_child = {j.child: j for j in model.joints if j.kind != "fixed"}
    path = []
    link = body
    while link in by_child:
        joint = by_child[link]
        if joint.kind not in ("revolute", "cardan", "oblique_cardan", "nino"):
            raise ValueError(f"joint {joint.name!r} ({joint.kind}) is not a chain of revolute axes")
        path.append(joint)
        link = joint.parent
    if link != model.ground:
        raise ValueError(f"{body!r} is not connected to the fixed ground {model.ground!r}")
    axes = []
    for joint in reversed(path):
        for k, (n, p) in enumerate(zip(joint.axes, joint.points)):
            axes.append((np.asarray(n, float), np.asarray(p, float), joint.dofs.start + k))
    return axes


def poses(model: HandModel, body: str, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (n, 3, 3) and translation (n, 3) of the rigid displacement of ``body`` from
    the reference posture, for joint values ``thetas`` (n x nu, rad): a point ``x0`` of the
    body at the reference posture is at ``R x0 + t``."""
    thetas = np.atleast_2d(np.asarray(thetas, float))
    n = thetas.shape[0]
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    t = np.zeros((n, 3))
    for axis, point, dof in chain(model, body):
        Ri = _rodrigues(axis, thetas[:, dof])
        ti = point - Ri @ point  # rotation about the line through `point`: (n, 3)
        t = t + np.einsum("nij,nj->ni", R, ti)
        R = R @ Ri
    return R, t


def frame_point(model: HandModel, frame: str) -> tuple[str, np.ndarray]:
    """The body a Pinocchio frame (e.g. the URDF's ``thumb_tip``) is fixed to, and the
    frame origin's world position at the reference posture."""
    fid = model.pin_model.getFrameId(frame)
    if fid >= model.pin_model.nframes:
        raise ValueError(f"{model.name}: no frame {frame!r}")
    data = model.pin_model.createData()
    pin.framesForwardKinematics(model.pin_model, data, model.theta_ref)
    joint = model.pin_model.frames[fid].parentJoint
    body = next((b.link for b in model.bodies if b.pin_joint == joint), None)
    if body is None:
        raise ValueError(f"{model.name}: frame {frame!r} is not on a moving body")
    return body, data.oMf[fid].translation.copy()


def tip_cloud(model: HandModel, thetas: np.ndarray, frame: str) -> np.ndarray:
    """World positions (n x 3, m) of the origin of ``frame`` for each row of ``thetas``."""
    body, x0 = frame_point(model, frame)
    R, t = poses(model, body, thetas)
    return R @ x0 + t


def internal_rotation(model: HandModel, body: str, thetas: np.ndarray) -> np.ndarray:
    """Third Cardan angle (eq. 4.36, ``R = Rx(a) Ry(b) Rz(g)``) of ``body`` relative to its
    reference orientation, in the frame of the joint that moves it: x along the joint's
    first axis, y along the part of its second axis normal to the first, z = x X y (the
    bone's long axis for a universal joint). Identically zero for a universal joint,
    ``R = Rx(theta_1) Ry(theta_2)``; not for axes that are not orthogonal (nino)."""
    joint = next(j for j in model.joints if j.child == body)
    if len(joint.axes) != 2:
        raise ValueError(f"{body!r} is moved by a {joint.kind} joint; internal rotation needs a two-axis joint")
    x = joint.axes[0] / np.linalg.norm(joint.axes[0])
    y = joint.axes[1] - np.dot(joint.axes[1], x) * x
    y /= np.linalg.norm(y)
    E = np.column_stack([x, y, np.cross(x, y)])
    R, _ = poses(model, body, thetas)
    Rl = np.einsum("ji,njk,kl->nil", E, R, E)  # E^T R E
    return np.arctan2(-Rl[:, 0, 1], Rl[:, 0, 0])
