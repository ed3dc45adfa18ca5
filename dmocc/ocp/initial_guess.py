"""The default initial guess of the grasping OCP: a kinematic grasp motion (``GraspProblem``'s
start for J0; J1-J4 start from J0's solution).

Reaching interpolates the joint angles from the start posture to the closure posture (a
half cosine in time); during manipulation the arm joints perform the task with the grasp
held rigid (the object riding on the palm); the torques are the static gravity torques and
the contact forces share the object's weight and squeeze it along the contact normals. The
guess also sets the problem's torque scale (the range of its torques, ``GraspProblem``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hand_models.rotations import skew


def kinematic_guess(problem) -> dict[str, np.ndarray]:
    """A kinematic guess: reaching interpolates the joint angles from the start
    posture to the closure posture; during manipulation the forearm turns about the
    elbow to achieve the task while the object moves rigidly with the palm; torques
    are the static gravity torques, contact forces share the object's weight and
    squeeze it along the contact normals."""
    model, N, k, nm = problem.model, problem.N, problem.nk, problem.nm
    th_g = problem.closure["theta"]
    theta = np.empty((N + 1, model.nu))
    for n in range(k + 1):
        s = 0.5 - 0.5 * np.cos(np.pi * n / k)
        theta[n] = problem.theta_start + s * (th_g - problem.theta_start)
    arm_motion = manipulation_arm_motion(problem)
    S = problem.support
    for j, n in enumerate(range(k + 1, N + 1)):  # from node k+S, when the object leaves its support
        s = 0.5 - 0.5 * np.cos(np.pi * max(j + 1 - S, 0) / (nm - S))
        theta[n] = th_g + s * arm_motion
    theta = np.clip(theta, problem.lower, problem.upper)
    data = model.pin_model.createData()
    palm = palm_joint(problem)
    pin.forwardKinematics(model.pin_model, data, th_g)
    ref_pose = data.oMi[palm].copy()
    obj_pose0 = pin.SE3(problem.obj_rotation, problem.q_obj_start[:3])
    q_obj = np.empty((nm, 12))
    for j, n in enumerate(range(k + 1, N + 1)):
        pin.forwardKinematics(model.pin_model, data, theta[n])
        pose = data.oMi[palm] * ref_pose.inverse() * obj_pose0
        q_obj[j] = problem.obj.director_q(pose.translation, pose.rotation)
    tau = np.array([pin.computeGeneralizedGravity(model.pin_model, data, theta[n]) for n in range(N + 1)])
    tmax = problem.torque_bounds
    tau = np.clip(tau, -0.9 * tmax, 0.9 * tmax)
    lam = np.zeros((nm + 1, problem.n_lam))
    weight = -problem.obj.mass * model.gravity / problem.nc
    squeeze = 2.0 * np.linalg.norm(weight) / max(problem.scenario.friction, 0.1)
    for j in range(1, nm + 1):  # zero at the closure node, rising while the support holds the object
        qo = q_obj[j - 1]
        for c in range(problem.nc):
            n_obj = problem.obj.contact_frame(qo, problem.closure["rho_obj"][c], problem.geometry.faces[c])[:, 0]
            lam[j, problem.rows * c:problem.rows * c + 3] = min(j / problem.support, 1.0) * (weight - squeeze * n_obj)
    guess = {"theta": theta, "tau": tau, "T": np.full(2, problem.scenario.duration_initial), "q_obj": q_obj,
             "lam": lam, "rho": problem.closure["rho"], "rho_obj": problem.closure["rho_obj"]}
    if problem.rows == 4:
        q = model.director_q(th_g)
        o = np.zeros((problem.nc, 3))
        for c in range(problem.nc):
            _, _, qb = problem.geometry.digit(q, c, problem.closure["rho"][c])
            n_obj = problem.obj.contact_frame(problem.q_obj_start, problem.closure["rho_obj"][c],
                                              problem.geometry.faces[c])[:, 0]
            o[c] = problem.obj_rotation.T @ np.cross(np.asarray(qb[9:12]).ravel(), n_obj)
        guess["o_obj"] = o
    return guess


def palm_joint(problem) -> int:
    """The Pinocchio joint that moves the palm: that of the body the first digit's first
    link hangs from, past massless intermediate joints (0, the universe, for a hand fixed
    to the ground at its palm)."""
    pm = problem.model.pin_model
    bodies = {b.pin_joint for b in problem.model.bodies}
    first = next(iter(problem.description.digits.values()))[0]
    joint = pm.parents[pm.frames[pm.getFrameId(first)].parentJoint]
    while joint != 0 and joint not in bodies:
        joint = pm.parents[joint]
    return int(joint)


def manipulation_arm_motion(problem) -> np.ndarray:
    """Joint-angle change of the arm that performs the task with a rigid grasp
    (least squares on the palm's motion; the forearm and wrist joints only)."""
    task = problem.scenario.task
    target = np.zeros(3)
    if "lift" in task:
        target[2] = 1.2 * float(task["lift"])
    if "move" in task:
        target = np.asarray(task["move"], float)
    model = problem.model
    data = model.pin_model.createData()
    th = problem.closure["theta"]
    pin.computeJointJacobians(model.pin_model, data, th)
    pin.forwardKinematics(model.pin_model, data, th)
    frame = palm_joint(problem)
    jac = pin.getJointJacobian(model.pin_model, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    obj_offset = problem.q_obj_start[:3] - data.oMi[frame].translation
    lin = jac[:3] + skew(obj_offset).T @ jac[3:]  # velocity of the object centre riding on the palm
    lin = lin[:, problem.arm]
    step = np.zeros(model.nu)
    step[problem.arm] = np.linalg.lstsq(lin, target, rcond=None)[0]
    if "turn" in task:
        axis = np.asarray(task["turn_axis"], float)
        axis /= np.linalg.norm(axis)
        ang = jac[3:][:, problem.arm]
        step[problem.arm] += np.linalg.lstsq(ang, np.radians(task["turn"]) * axis, rcond=None)[0]
    return step
