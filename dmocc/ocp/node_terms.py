"""The per-node terms of the grasping OCP as CasADi functions, built once per problem and
called at every node (their derivatives are formed once, and can be compiled).

``node_functions`` gives them in director coordinates: the hand's reduced DEL residual
(eq. 4.31) and its first and last nodes, the object's DEL residual (eq. 4.32) with the contact
forces, the contact rows (eq. 3.15, 3.19) and their Jacobians, the normal forces and friction
cones (eq. 3.17, 3.20), the reaching gaps and the digits' clearance. ``node_calls`` turns the
hand's into functions of the joint angles (``q = Phi(theta)``), with the passive joint damping.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from dmocc.lagrangian import damping_velocity, midpoint_gradients, rigid_body_null_space
from hand_models.objects import Box

CONE_EPS = 1e-3  # N: margin of the friction cones, far below the contact forces of a lift (0.05 N and up)
# m: a soft contact's spin multiplier (``lam[3]`` of the contact, a program variable) is its moment
# about the normal over this arm, a force of the order of the contact forces. IPOPT's steps,
# barrier and tolerances act on the variables in their own units: as the moment itself (N m,
# 1e-5-1e-4 in a pinch) the spin made IPOPT correct the inertia of its KKT matrices up to a
# Hessian regularisation of 1e11 on drawn soft tip pinches, at 3-5 s an iteration (2043 s for a
# J2 of 480 iterations; 136 iterations and 34 s with the spin in N; docs/2026-12-24-spin-multiplier-scale.md)
SPIN_ARM = 2e-3


def node_functions(problem) -> tuple[dict[str, ca.Function], np.ndarray]:
    """The per-node residuals as SX functions, built once and called at every node
    (their derivatives are generated once, too)."""
    model, obj, nu, nc = problem.model, problem.obj, problem.model.nu, problem.nc
    th = ca.SX.sym("theta", nu)
    q_p, q, q_n = ca.SX.sym("q_prev", model.nq), ca.SX.sym("q", model.nq), ca.SX.sym("q_next", model.nq)
    tau = ca.SX.sym("tau", nu)
    h_p, h = ca.SX.sym("dt_prev"), ca.SX.sym("dt")
    lam = ca.SX.sym("lam", problem.n_lam)
    rho, rho_o = ca.SX.sym("rho", nc, 3), ca.SX.sym("rho_obj", nc, 3)
    o_obj = ca.SX.sym("o_obj", nc, 3) if problem.rows == 4 else ca.SX(nc, 0)
    qo_p, qo, qo_n = ca.SX.sym("qo_prev", 12), ca.SX.sym("qo", 12), ca.SX.sym("qo_next", 12)
    mass, mu, gamma = ca.SX.sym("mass"), ca.SX.sym("friction"), ca.SX.sym("torsional_friction")
    om = problem.obj_mech
    q_th = model.Phi(th)
    phi = ca.Function("phi", [th], [q_th, ca.jacobian(q_th, th)])
    P = ca.SX.sym("P", model.nq, nu)
    none = ca.SX(0, 1)
    g = problem.geometry.contact_rows(q, qo, rho, rho_o, o_obj)
    gq, go = ca.jacobian(g, q), ca.jacobian(g, qo)
    lam_g = contact_multipliers(lam, problem.rows)  # the rows' multipliers, the spin as a moment
    hand_force = P.T @ (gq.T @ lam_g)
    obj_force = rigid_body_null_space(qo).T @ (go.T @ lam_g)
    h_avg = (h_p + h) / 2
    # The reduced DEL residual (eq. 4.31) with P = dPhi/dtheta; the midpoint discrete
    # Lagrangian's gradients written out (``midpoint_gradients``: constant M, gravity potential linear in q),
    # and P^T Bt = I turns the discrete forces into torques. The torques are node values,
    # linear in time between nodes, and the discrete forces the trapezoidal rule's
    # (eq. 4.30 with f^-_n = h_n / 2 tau_n, f^+_n = h_n / 2 tau_n+1): node n sees
    # (h_n-1 + h_n) / 2 tau_n, so every node torque is fixed by the motion. With one torque
    # per interval and the symmetric split, node n saw (tau_n-1 + tau_n) / 2, and the
    # alternating sequence tau_n = (-1)^n c was invisible to the DEL but felt by a hand.
    M = ca.DM(model.M)
    grad_v = ca.DM(potential_gradient(model))
    d2 = midpoint_gradients(M, q - q_p, h_p, grad_v)[0]  # D2 Ld(q_prev, q)
    d1 = midpoint_gradients(M, q_n - q, h, grad_v)[1]  # D1 Ld(q, q_next)
    del_free = P.T @ (d2 + d1) + h_avg * tau
    initial = P.T @ midpoint_gradients(M, q_n - q, h, grad_v)[1] + h / 2 * tau  # p_0 = 0 (rest)
    final = P.T @ midpoint_gradients(M, q - q_p, h, grad_v)[0] + h / 2 * tau  # p_N = 0 (rest)
    f = {
        "phi": phi,
        "del_free": ca.Function("del_free", [q_p, q, q_n, P, tau, h_p, h], [del_free / h_avg]),
        "del_contact": ca.Function("del_contact",
                                   [q_p, q, q_n, P, tau, h_p, h, lam, rho, rho_o, o_obj, qo],
                                   [(del_free - h * hand_force) / h_avg]),
        "initial": ca.Function("initial", [q, q_n, P, tau, h], [initial / h]),
        "final": ca.Function("final", [q_p, q, P, tau, h, lam, rho, rho_o, o_obj, qo],
                             [(final - h / 2 * hand_force) / h]),
        "obj_del": ca.Function("obj_del", [qo_p, qo, qo_n, h, q, lam, rho, rho_o, o_obj, mass],
                               [(mass * om.del_residual(qo_p, qo, qo_n, none, none, h, h) - h * obj_force) / h]),
        "obj_final": ca.Function("obj_final", [qo_p, qo, h, q, lam, rho, rho_o, o_obj, mass],
                                 [(mass * om.final_momentum_residual(qo_p, qo, ca.DM.zeros(6), none, h)
                                   - h / 2 * obj_force) / h]),
        "contact": ca.Function("contact", [q, qo, rho, rho_o, o_obj], [g]),
        "contact_jacobians": ca.Function("contact_jacobians", [q, qo, rho, rho_o, o_obj], [gq, go]),
    }
    fn, cone, tors = [], [], []
    for c in range(nc):
        lc = lam[problem.rows * c:problem.rows * c + problem.rows]
        force = lc[0:3]
        n_obj = obj.contact_frame(qo, rho_o[c, :].T, problem.geometry.faces[c])[:, 0]
        n_norm2 = ca.sumsqr(n_obj)  # 1 on the surface; kept exact off it during iterations
        fnc = ca.dot(n_obj, force) / ca.sqrt(n_norm2)
        ft2 = ca.sumsqr(ca.cross(n_obj, force)) / n_norm2
        fn.append(fnc)
        # Coulomb cone (eq. 3.17) with a margin, -mu f_n - sqrt(|f_t|^2 + EPS^2) >= 0 (in N; it
        # implies f_n <= -EPS / mu): its gradient in the force has a norm between mu and
        # sqrt(1 + mu^2) everywhere. Squared, mu^2 f_n^2 - |f_t|^2 >= EPS^2 with f_n <= 0 (the
        # same set), the gradient shrinks to 2 mu EPS at the apex and vanishes between the
        # sheets: a power grasp's J2 whose palm unloads at lift-off (robustness draw 0164) drove
        # the palm's f_n to +2e-6 N, with multipliers of 5e17 on its cone, and IPOPT stalled for
        # over 40 minutes; this form solves it in 73 iterations (docs/2026-12-24-cone-apex.md).
        cone.append(-mu * fnc - ca.sqrt(ft2 + CONE_EPS**2))
        if problem.rows == 4:  # torsional friction (eq. 3.20 as rebuilt): |m_n| <= gamma (-f_n)
            # in N^2: f_n^2 - (m_n / gamma)^2 >= EPS^2. Written as gamma^2 f_n^2 -
            # m_n^2, its gradient was gamma^2 = 4e-6 times the cone's, and Newton steps could not
            # close a 1e-9 violation of it near the apex (tip_pinch_soft J3)
            tors.append(fnc**2 - (SPIN_ARM * lc[3] / gamma) ** 2 - CONE_EPS**2)
    f["forces"] = ca.Function("forces", [qo, lam, rho_o, mu, gamma],
                              [ca.vertcat(*fn), ca.vertcat(*cone), ca.vertcat(*tors) if tors else ca.SX(0, 1)])
    gaps, points = [], []
    q_ini = ca.DM(problem.q_obj_start)
    for c in range(nc):
        x, _, _ = problem.geometry.digit(q, c, rho[c, :].T)
        # boxes: a smooth clearance from the whole solid (a face's plane alone is not enough);
        # cylinders and spheres: the signed distance to the curved surface
        gaps.append(obj.clearance(q_ini, x) if isinstance(obj, Box) else obj.gap(q_ini, x, problem.geometry.faces[c]))
        points.append(x)
    f["gap"] = ca.Function("gap", [q, rho], [ca.vertcat(*gaps)])
    clear, clearance_lower = problem.geometry.clearance_rows(q, qo)
    f["clearance"] = ca.Function("clearance", [q, qo], [clear])
    f["alignment"] = ca.Function("alignment", [q, qo, rho, rho_o], [problem.geometry.alignment_rows(q, qo, rho, rho_o)])
    f["centroid"] = ca.Function("centroid", [q, rho], [sum(points) / nc])
    f["points"] = ca.Function("points", [q, rho], [ca.vertcat(*points)])
    return f, clearance_lower


def node_calls(problem, F: dict[str, ca.Function]) -> dict[str, ca.Function]:
    """The node functions of the joint angles that the program keeps as calls: the
    hand's DEL residuals (with ``q = Phi(theta)``, ``P = dPhi/dtheta`` inside), contact,
    gap and digit clearance rows. Their derivatives are formed once for all nodes."""
    nu = problem.model.nu
    th_p, th, th_n = (ca.SX.sym(s, nu) for s in ("theta_prev", "theta", "theta_next"))
    (q_p, _), (q, P), (q_n, _) = (F["phi"](t) for t in (th_p, th, th_n))
    tau = ca.SX.sym("tau", nu)
    h_p, h = ca.SX.sym("dt_prev"), ca.SX.sym("dt")
    lam = ca.SX.sym("lam", problem.n_lam)
    rho, rho_o = ca.SX.sym("rho", problem.nc, 3), ca.SX.sym("rho_obj", problem.nc, 3)
    step = ca.SX.sym("landing_step")  # m: the landing rows in its units
    o_obj = ca.SX.sym("o_obj", problem.nc, 3) if problem.rows == 4 else ca.SX(problem.nc, 0)
    qo = ca.SX.sym("qo", 12)
    contact = (lam, rho, rho_o, o_obj, qo)
    # the rows that hold the object after closure, without dependent ones (none but for
    # planar or overconstrained hands: then a largest independent set)
    keep_contact, keep_alignment = problem.geometry.independent_held_rows(problem.closure, problem.q_obj_start)
    held_rows = problem.geometry.contact_rows(q, qo, rho, rho_o, o_obj, held=True)
    aligned_rows = F["alignment"](q, qo, rho, rho_o)
    if len(keep_contact) < held_rows.shape[0]:  # (a subset is chosen in the object's frame)
        held_rows = problem.geometry.contact_rows(q, qo, rho, rho_o, o_obj, held=True, object_frame=True)[keep_contact]
    if len(keep_alignment) < aligned_rows.shape[0]:
        aligned_rows = aligned_rows[keep_alignment]
    # and the digits' clearance rows that the hold lets change (``problem.held_clearance``: all,
    # but for a grasp that locks a phalanx to the object)
    clearance = ca.Function("hand_clearance", [th, qo], [F["clearance"](q, qo)])
    held_clearance = clearance
    if len(problem.held_clearance) < clearance.size1_out(0):
        held_clearance = ca.Function("hand_held_clearance", [th, qo], [F["clearance"](q, qo)[problem.held_clearance]])
    # passive joint damping, per unit time of the node (the DEL rows are divided by it); at
    # the ends half a node, the hand at rest before the start and after the end
    D = ca.DM(problem.damping)
    damp = D * damping_velocity(th_p, th, th_n, h_p, h)
    damp_start = 0.5 * D * damping_velocity(th, th, th_n, h, h)
    damp_end = 0.5 * D * damping_velocity(th_p, th, th, h, h)
    calls = {}
    if problem.locked_hold is not None:  # the contacts lock the grasp: its joints and pose, node to node
        qo_p = ca.SX.sym("qo_prev", 12)
        rows = problem.geometry.locked_hold_rows(problem.locked_hold, th_p, th, q_p, q, qo_p, qo)
        calls["locked hold"] = ca.Function("hand_locked_hold", [th_p, th, qo_p, qo], [rows])
    return calls | {
        "del_free": ca.Function("hand_del_free", [th_p, th, th_n, tau, h_p, h],
                                [F["del_free"](q_p, q, q_n, P, tau, h_p, h) - damp]),
        "del_contact": ca.Function("hand_del_contact", [th_p, th, th_n, tau, h_p, h, *contact],
                                   [F["del_contact"](q_p, q, q_n, P, tau, h_p, h, *contact) - damp]),
        "initial": ca.Function("hand_initial", [th, th_n, tau, h], [F["initial"](q, q_n, P, tau, h) - damp_start]),
        "final": ca.Function("hand_final", [th_p, th, tau, h, *contact],
                             [F["final"](q_p, q, P, tau, h, *contact) - damp_end]),
        "contact": ca.Function("hand_contact", [th, qo, rho, rho_o, o_obj], [held_rows]),
        "gap": ca.Function("hand_gap", [th, rho], [F["gap"](q, rho)]),
        "landing": ca.Function("hand_landing", [th_p, th, rho, step],
                               [per_contact_sumsqr((F["points"](q, rho) - F["points"](q_p, rho)) / step, problem.nc)]),
        "clearance": clearance,
        "held clearance": held_clearance,
        "alignment": ca.Function("hand_alignment", [th, qo, rho, rho_o], [aligned_rows]),
    }


def contact_multipliers(lam, rows: int):
    """The contact rows' multipliers (eq. 4.33) from the program's ``lam`` (SX): the forces as
    they are, a soft contact's spin (every fourth entry) times ``SPIN_ARM``, its moment about
    the normal (N m)."""
    if rows != 4:
        return lam
    return ca.vertcat(*[SPIN_ARM * lam[i] if i % 4 == 3 else lam[i] for i in range(lam.shape[0])])


def potential_gradient(model) -> np.ndarray:
    """Gradient of the gravity potential in director coordinates (constant)."""
    grad = np.zeros(model.nq)
    for b in model.bodies:
        grad[12 * b.index:12 * b.index + 3] = -b.mass * model.gravity
    return grad


def per_contact_sumsqr(v, nc: int):
    """``|v_c|^2`` of each contact's 3-vector in ``v`` (3 nc rows)."""
    return ca.vertcat(*[ca.sumsqr(v[3 * c:3 * c + 3]) for c in range(nc)])
