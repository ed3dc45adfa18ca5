"""Grasp quality of a grasping OCP solution at its closure node (thesis section 3.4 and the
classical measures), from the problem's contact Jacobians and the solution's contact points."""

from __future__ import annotations

import casadi as ca
import numpy as np

from dmocc.lagrangian import rigid_body_null_space
from quality import (ferrari_canny, force_closure, grasp_matrix, hand_jacobian, isotropy_index, min_singular_value,
                     uniformity_index)


def quality_at_closure(problem, solution) -> dict[str, float]:
    """Grasp quality of a solution at the closure node: the thesis' isotropy Q1 and
    uniformity Q2 (eq. 3.29-3.30, from the grasp matrix and hand Jacobian of its contact
    constraints, eq. 3.27-3.28; a soft contact's spin taken about its normal), sigma_min(G),
    and from the contact points and normals
    on the object the Ferrari-Canny epsilon (L1, 8-edge cones, the scenario's mu and
    torsional friction, moments over the largest contact distance) and force closure."""
    v = solution.variables
    theta_k = v["theta"][problem.nk]
    q_k, p_k = (np.asarray(a) for a in problem.functions["phi"](theta_k))
    o_obj = v.get("o_obj", np.zeros((problem.nc, 0)))
    gq, go = (np.asarray(a) for a in problem.functions["contact_jacobians"](
        q_k, problem.q_obj_start, v["rho"], v["rho_obj"], o_obj))
    G = grasp_matrix(go, np.asarray(rigid_body_null_space(ca.DM(problem.q_obj_start))))
    H = hand_jacobian(gq, p_k)
    qo = problem.q_obj_start
    rho_o = np.asarray(v["rho_obj"], float).reshape(problem.nc, 3)
    points = np.array([problem.obj.point(qo, rho_o[c]) for c in range(problem.nc)])
    normals = -np.array([np.asarray(problem.obj.contact_frame(qo, rho_o[c], problem.geometry.faces[c]), float)[:, 0]
                         for c in range(problem.nc)])  # inward: the direction the digits push
    if problem.rows == 4:
        # the soft finger's spin about the contact normal (SynGrasp's soft finger), not about
        # the spin row's axis d3 x o: G's column (0, n), H's row n . omega of the digit, with
        # omega = 1/2 sum_I d_I x d_I' (from d_I' = omega x d_I, orthonormal directors) in the joint rates
        for c in range(problem.nc):
            n = normals[c]
            G[:, 4 * c + 3] = np.concatenate([np.zeros(3), n])
            body = problem.model.body(problem.scenario.contacts[c].body)
            rows = slice(12 * body.index, 12 * body.index + 12)
            d = np.asarray(q_k, float).ravel()[rows][3:12].reshape(3, 3)  # d1, d2, d3 as rows
            pb = np.asarray(p_k, float)[rows][3:12]  # d(director velocities) / d(joint rates)
            H[4 * c + 3] = 0.5 * sum(np.cross(n, d[i]) @ pb[3 * i:3 * i + 3] for i in range(3))
    wrench = dict(points=points, normals=normals, centre=qo[0:3],
                  model="hard" if problem.rows == 3 else "soft", mu=problem.scenario.friction,
                  torsional_friction=problem.scenario.torsional_friction)
    return {"Q1": isotropy_index(G), "Q2": uniformity_index(H), "sigma_min_G": min_singular_value(G),
            "epsilon_L1": ferrari_canny(**wrench), "force_closure": float(force_closure(**wrench))}
