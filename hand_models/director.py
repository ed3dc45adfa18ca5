"""CasADi functions of the director formulation (thesis chapters 2 and 4.1).

Given the bodies and joints found by :mod:`hand_models.loading` and the
reference configuration ``q0``, :func:`build_functions` returns SX functions:

``Fd(u, q)``
    Nodal reparameterisation (eq. 2.3, 2.7). Each joint turns its child about
    the joint's current axis by the exponential map, then the child follows
    its parent's displacement. For a two-axis joint the first axis is fixed in
    the parent and the second in the child (eq. 2.7: ``R_1 R_11 R_12``). So
    ``Fd(du, q(theta)) == q(theta + du)`` exactly on the constraint manifold.
``Fd_increment(u, q)``
    ``Fd(u, q) - q`` computed without cancellation (for long simulations).
``P(q)``
    Null-space matrix ``dFd/du (0, q)`` (eq. 4.9, remark 2: ``dq/dt = P nu``).
``Bt(q)``
    Actuation matrix (thesis sec. 3.3): joint torque ``tau_k`` acts as equal and
    opposite couples on child and parent (forces at a common point for a
    prismatic joint); the couple of a two-axis joint is
    ``N (N^T N)^-1 tau`` with ``N = [n1 n2]``, so that ``P^T Bt = I``.
``g(q)``, ``G(q)``
    Internal constraints (eq. 2.2), then per joint: revolute (3 point + 2 axis),
    prismatic (3 orientation + 2 position), cardan (3 point + ``n1.n2 = c``),
    nino (eq. 2.6); and the Jacobian ``G = dg/dq``.
``V(q)``
    Gravity potential ``-sum_b m_b gravity . phi_b``.
``joint_angles(q)``
    Cardan angles XYZ (eq. 4.36) of each joint's relative link rotation with
    respect to the reference posture, three per non-free joint.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hand_models.rotations import cardan_xyz, exp_so3, skew


def _frame(q, i):
    """``(phi, D)`` of body ``i`` in the configuration vector ``q`` (SX or DM)."""
    return q[12 * i:12 * i + 3], ca.horzcat(q[12 * i + 3:12 * i + 6], q[12 * i + 6:12 * i + 9],
                                            q[12 * i + 9:12 * i + 12])


def _perpendicular_pair(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    m1 = helper - (helper @ n) * n
    m1 /= np.linalg.norm(m1)
    return m1, np.cross(n, m1)


class _Frames:
    """Reference frames of the bodies and of the ground, and coefficient helpers."""

    def __init__(self, bodies, q0: np.ndarray, ground: str):
        self.index = {b.link: b.index for b in bodies}
        self.ground = ground
        self.ref = {b.link: (q0[12 * b.index:12 * b.index + 3],
                             q0[12 * b.index + 3:12 * b.index + 12].reshape(3, 3).T) for b in bodies}

    def is_ground(self, name: str) -> bool:
        return name not in self.index

    def vector(self, name: str, v: np.ndarray) -> np.ndarray:
        """Coefficients of a world vector in body ``name``'s reference directors."""
        if self.is_ground(name):
            return np.asarray(v, float)
        return self.ref[name][1].T @ v

    def point(self, name: str, p: np.ndarray) -> np.ndarray:
        """Coefficients of a world point relative to body ``name``'s reference centre of mass."""
        if self.is_ground(name):
            return np.asarray(p, float)
        phi, d = self.ref[name]
        return d.T @ (p - phi)

    def current(self, q, name: str):
        """``(phi, D)`` of body ``name`` (constant for the ground)."""
        if self.is_ground(name):
            return ca.DM.zeros(3), ca.DM.eye(3)
        return _frame(q, self.index[name])


def configuration_function(pin_model, bodies) -> ca.Function:
    """``Phi(theta)``: director configuration of a Pinocchio configuration, by forward
    kinematics with Pinocchio's joint placements and axes (revolute and prismatic joints;
    a free root takes ``theta = (position, quaternion xyzw)`` as Pinocchio does). Equal to
    ``HandModel.director_q`` and, on the manifold, to ``Fd(theta - theta_ref, q_ref)``, but a
    smaller expression, which is what an optimiser differentiates twice."""
    import pinocchio as pin

    theta = ca.SX.sym("theta", pin_model.nq)
    data = pin_model.createData()
    pin.forwardKinematics(pin_model, data, pin.neutral(pin_model))
    rot, pos = {0: ca.DM.eye(3)}, {0: ca.DM.zeros(3)}
    for j in range(1, pin_model.njoints):
        parent, placement, jm = pin_model.parents[j], pin_model.jointPlacements[j], pin_model.joints[j]
        r = rot[parent] @ ca.DM(placement.rotation)
        p = pos[parent] + rot[parent] @ ca.DM(placement.translation)
        name = jm.shortname()
        if name == "JointModelFreeFlyer":
            x, quat = theta[jm.idx_q:jm.idx_q + 3], theta[jm.idx_q + 3:jm.idx_q + 7]
            p = p + r @ x
            r = r @ _quaternion_matrix(quat)
        else:
            s = np.asarray(data.joints[j].S).reshape(6, -1)[:, 0]
            if name.startswith(("JointModelRUB", "JointModelRevoluteUnbounded")):
                axis = s[3:] / np.linalg.norm(s[3:])
                c, sn = theta[jm.idx_q], theta[jm.idx_q + 1]
                k = skew(ca.DM(axis))
                r = r @ (ca.DM.eye(3) + sn * k + (1 - c) * (k @ k))
            elif np.linalg.norm(s[3:]) > 0:
                axis = s[3:] / np.linalg.norm(s[3:])
                k = skew(ca.DM(axis))
                a = theta[jm.idx_q]
                r = r @ (ca.DM.eye(3) + ca.sin(a) * k + 2 * ca.sin(a / 2) ** 2 * (k @ k))
            else:
                p = p + r @ (ca.DM(s[:3] / np.linalg.norm(s[:3])) * theta[jm.idx_q])
        rot[j], pos[j] = r, p
    out = []
    for b in bodies:
        r = rot[b.pin_joint]
        d = r @ ca.DM(b.principal_axes)
        out += [pos[b.pin_joint] + r @ ca.DM(b.com), d[:, 0], d[:, 1], d[:, 2]]
    return ca.Function("Phi", [theta], [ca.vertcat(*out)], ["theta"], ["q"])


def _quaternion_matrix(quat):
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def build_functions(bodies, joints, q0: np.ndarray, ground: str, gravity: np.ndarray) -> dict[str, ca.Function]:
    nb = len(bodies)
    nq = 12 * nb
    nu = max((j.dofs.stop for j in joints if j.kind != "fixed"), default=0)
    fr = _Frames(bodies, q0, ground)
    q = ca.SX.sym("q", nq)
    u = ca.SX.sym("u", nu)
    by_child = {j.child: j for j in joints if j.kind != "fixed"}

    # ---------------------------------------------------------------- Fd (eq. 2.3, 2.7)
    # Each body's update is a rigid displacement of the world, x -> x + A x + t with
    # A = R - I, composed down the tree (the parent's displacement after the joint's
    # own rotations), so round-off in one body's directors never feeds into its
    # children's. Working with A = R - I and t (both small for small increments)
    # gives the increment q_next - q without cancellation (Fd_increment).
    def about(n, p, angle):
        k = skew(n)
        a = ca.sin(angle) * k + 2 * ca.sin(angle / 2) ** 2 * (k @ k)
        return a, -(a @ p)

    def compose(first, second):  # displacement "second, then first"
        a1, t1 = first
        a2, t2 = second
        return a1 + a2 + a1 @ a2, t1 + t2 + a1 @ t2

    disp, delta = {}, {}
    for b in bodies:
        joint = by_child[b.link]
        k = joint.dofs.start
        phi, d = _frame(q, b.index)
        if joint.kind == "free":
            a = exp_so3(u[k + 3:k + 6]) - ca.DM.eye(3)
            local = (a, u[k:k + 3] - a @ phi)
        elif joint.kind == "revolute":
            local = about(d @ fr.vector(b.link, joint.axes[0]), phi + d @ fr.point(b.link, joint.points[0]), u[k])
        elif joint.kind == "prismatic":
            local = (ca.SX.zeros(3, 3), u[k] * (d @ fr.vector(b.link, joint.axes[0])))
        else:  # two-axis: turn about the child's axis, then about the parent's (eq. 2.7)
            pphi, pd = fr.current(q, joint.parent)
            w2 = about(d @ fr.vector(b.link, joint.axes[1]), phi + d @ fr.point(b.link, joint.points[1]), u[k + 1])
            w1 = about(pd @ fr.vector(joint.parent, joint.axes[0]),
                       pphi + pd @ fr.point(joint.parent, joint.points[0]), u[k])
            local = compose(w1, w2)
        if joint.kind != "free" and not fr.is_ground(joint.parent):
            local = compose(disp[joint.parent], local)
        disp[b.link] = local
        delta[b.link] = (local[0] @ phi + local[1], local[0] @ d)
    dq_expr = ca.vertcat(*[ca.vertcat(delta[b.link][0], ca.vec(delta[b.link][1])) for b in bodies])
    fd_expr = q + dq_expr
    Fd = ca.Function("Fd", [u, q], [fd_expr], ["u", "q"], ["q_next"])
    Fd_increment = ca.Function("Fd_increment", [u, q], [dq_expr], ["u", "q"], ["dq"])
    P_expr = ca.substitute(ca.jacobian(fd_expr, u), u, ca.DM.zeros(nu))
    P = ca.Function("P", [q], [P_expr], ["q"], ["P"])

    # ---------------------------------------------------------------- Bt
    bt = ca.SX.zeros(nq, nu)

    def add_couple(name, col, moment):
        if fr.is_ground(name):
            return
        i = fr.index[name]
        _, dd = _frame(q, i)
        for axis in range(3):
            rows = slice(12 * i + 3 + 3 * axis, 12 * i + 6 + 3 * axis)
            bt[rows, col] = bt[rows, col] + 0.5 * ca.cross(moment, dd[:, axis])

    def add_force(name, col, force, point):
        if fr.is_ground(name):
            return
        i = fr.index[name]
        pp, dd = _frame(q, i)
        bt[12 * i:12 * i + 3, col] = bt[12 * i:12 * i + 3, col] + force
        for axis in range(3):
            rows = slice(12 * i + 3 + 3 * axis, 12 * i + 6 + 3 * axis)
            bt[rows, col] = bt[rows, col] + ca.dot(dd[:, axis], point - pp) * force

    for b in bodies:
        joint = by_child[b.link]
        k = joint.dofs.start
        phi, d = _frame(q, b.index)
        if joint.kind == "free":
            for a in range(3):
                e = ca.DM.zeros(3)
                e[a] = 1.0
                add_force(b.link, k + a, e, phi)
                add_couple(b.link, k + 3 + a, e)
        elif joint.kind == "revolute":
            n = d @ fr.vector(b.link, joint.axes[0])
            add_couple(b.link, k, n)
            add_couple(joint.parent, k, -n)
        elif joint.kind == "prismatic":
            n = d @ fr.vector(b.link, joint.axes[0])
            add_force(b.link, k, n, phi)
            add_force(joint.parent, k, -n, phi)
        else:
            pphi, pd = fr.current(q, joint.parent)
            n_mat = ca.horzcat(pd @ fr.vector(joint.parent, joint.axes[0]), d @ fr.vector(b.link, joint.axes[1]))
            a_mat = n_mat @ ca.inv(n_mat.T @ n_mat)
            for c in range(2):
                add_couple(b.link, k + c, a_mat[:, c])
                add_couple(joint.parent, k + c, -a_mat[:, c])
    Bt = ca.Function("Bt", [q], [bt], ["q"], ["Bt"])

    # ---------------------------------------------------------------- g (eq. 2.2, 2.6, ...)
    rows = []
    for b in bodies:
        _, d = _frame(q, b.index)
        d1, d2, d3 = d[:, 0], d[:, 1], d[:, 2]
        rows += [0.5 * (ca.dot(d1, d1) - 1), 0.5 * (ca.dot(d2, d2) - 1), 0.5 * (ca.dot(d3, d3) - 1),
                 ca.dot(d1, d2), ca.dot(d3, d1), ca.dot(d2, d3)]
    for b in bodies:
        joint = by_child[b.link]
        if joint.kind == "free":
            continue
        phi, d = _frame(q, b.index)
        pphi, pd = fr.current(q, joint.parent)
        if joint.kind in ("revolute", "prismatic"):
            n_w, p_w = joint.axes[0], joint.points[0]
            m1, m2 = _perpendicular_pair(n_w)
            n_p = pd @ fr.vector(joint.parent, n_w)
            pc = phi + d @ fr.point(b.link, p_w)
            pp = pphi + pd @ fr.point(joint.parent, p_w)
            m1_c, m2_c = d @ fr.vector(b.link, m1), d @ fr.vector(b.link, m2)
            if joint.kind == "revolute":
                rows += [pp - pc, ca.dot(n_p, m1_c), ca.dot(n_p, m2_c)]
            else:
                m1_p, m2_p = pd @ fr.vector(joint.parent, m1), pd @ fr.vector(joint.parent, m2)
                rows += [ca.dot(n_p, m1_c), ca.dot(n_p, m2_c), ca.dot(m1_p, m2_c),
                         ca.dot(pc - pp, m1_p), ca.dot(pc - pp, m2_p)]
        elif joint.kind in ("cardan", "oblique_cardan"):
            n1 = pd @ fr.vector(joint.parent, joint.axes[0])
            n2 = d @ fr.vector(b.link, joint.axes[1])
            p_w = joint.points[0]
            rows += [pphi + pd @ fr.point(joint.parent, p_w) - (phi + d @ fr.point(b.link, p_w)),
                     ca.dot(n1, n2) - float(joint.axes[0] @ joint.axes[1])]
        elif joint.kind == "nino":
            n1 = pd @ fr.vector(joint.parent, joint.axes[0])
            n2 = d @ fr.vector(b.link, joint.axes[1])
            dvec = phi + d @ fr.point(b.link, joint.points[1]) - (pphi + pd @ fr.point(joint.parent, joint.points[0]))
            d0 = joint.points[1] - joint.points[0]
            n10, n20 = joint.axes
            rows += [ca.dot(dvec, dvec) - float(d0 @ d0), ca.dot(n1, dvec) - float(n10 @ d0),
                     ca.dot(n2, dvec) - float(n20 @ d0), ca.dot(n1, n2) - float(n10 @ n20)]
        else:
            raise AssertionError(joint.kind)
    g_expr = ca.vertcat(*rows)
    g = ca.Function("g", [q], [g_expr], ["q"], ["g"])
    G = ca.Function("G", [q], [ca.jacobian(g_expr, q)], ["q"], ["G"])

    # ---------------------------------------------------------------- V, joint angles
    v_expr = 0
    for b in bodies:
        phi, _ = _frame(q, b.index)
        v_expr -= b.mass * ca.dot(ca.DM(gravity), phi)
    V = ca.Function("V", [q], [v_expr], ["q"], ["V"])

    angles = []
    axes_of = {b.link: b.principal_axes for b in bodies}
    for b in bodies:
        joint = by_child[b.link]
        if joint.kind == "free":
            continue
        _, d = _frame(q, b.index)
        rc = d @ axes_of[b.link].T
        rc0 = fr.ref[b.link][1] @ axes_of[b.link].T
        if fr.is_ground(joint.parent):
            rp, rp0 = ca.DM.eye(3), np.eye(3)
        else:
            _, pd = _frame(q, fr.index[joint.parent])
            rp = pd @ axes_of[joint.parent].T
            rp0 = fr.ref[joint.parent][1] @ axes_of[joint.parent].T
        rel0 = rp0.T @ rc0
        angles.append(cardan_xyz(ca.DM(rel0.T) @ (rp.T @ rc)))
    joint_angles = ca.Function("joint_angles", [q], [ca.vertcat(*angles) if angles else ca.SX(0, 1)],
                               ["q"], ["angles"])
    return {"Fd": Fd, "Fd_increment": Fd_increment, "P": P, "Bt": Bt, "g": g, "G": G, "V": V, "joint_angles": joint_angles}
