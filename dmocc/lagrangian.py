"""Discrete Lagrangian and discrete Euler-Lagrange (DEL) residuals (thesis 4.3).

With the constant director mass matrix ``M`` and the potential ``V``, the
midpoint discrete Lagrangian (eq. 4.15) is

    Ld(q0, q1) = dt * [ 1/2 ((q1 - q0)/dt)^T M ((q1 - q0)/dt) - V((q0 + q1)/2) ],

and ``D1 Ld``, ``D2 Ld`` are its exact gradients (CasADi AD). Joint torques
enter as discrete forces (eq. 4.30): torque ``tau_n`` acts on the interval
``[t_n, t_n+1]``, and by default it is split symmetrically between the two
nodes, ``f-_n = f+_n = dt/2 Bt tau_n`` ("symmetric"); the option "left" puts
it all on the left node, ``f-_n = dt Bt tau_n``, ``f+_n = 0``. Since
``P^T Bt = I`` (tested in ``tests/test_director_model.py``), the reduced
forces are ``dt/2 (tau_n-1 + tau_n)`` or ``dt tau_n``.

The reduced DEL residual of the hand at node ``n`` (eq. 4.31) is

    P(q_n)^T [ D2 Ld(q_n-1, q_n) + D1 Ld(q_n, q_n+1) + f+_n-1 + f-_n ],

with ``q_n+1 = Fd(u_n+1, q_n)`` in forward simulation or ``q_n+1`` given by
the optimiser. The discrete Legendre transforms give the momenta at the ends:
``p_0 = -D1 Ld(q_0, q_1) - f-_0`` and ``p_N = D2 Ld(q_N-1, q_N) + f+_N-1``.

Passive joint damping ``-D theta_dot`` (the URDF's ``<dynamics damping>``) is a discrete
force of the Lagrange-d'Alembert principle (eq. 4.30 with a dissipative force); at node
``n`` it acts over the node's time ``(dt_n-1 + dt_n) / 2`` with the velocity of
:func:`damping_velocity`.

All functions take ``dt`` as an input, so a phase duration can be an unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hand_models.rotations import skew

FORCE_SPLITS = ("symmetric", "left")


# The damping velocity at a node leans towards the step after it: v_n = (1/2 + e) s_n +
# (1/2 - e) s_n-1 with the step velocities s_n = (theta_n+1 - theta_n) / dt_n. The light
# phalanges are overdamped at the grid's steps (I / D about 2e-5 s against 17 ms): for a stiff
# mode one step multiplies s by (1 - delta (1 - 2e)) / (1 + delta (1 + 2e)) with delta = D dt /
# (2 I) of several hundred, which tends to -(1 - 2e) / (1 + 2e). The centred velocity (e = 0)
# leaves that alternating mode undamped (the thumb's step velocities zigzagged by 0.02 rad/s
# through the whole manipulation, 10 % of the audit's torque floor); e = 0.25 divides it by 3
# per step at a first-order error e dt D theta_ddot. Measured on the tip pinch's J0 (20 + 20
# nodes, the start torque held near gravity's): the audit's largest RNEA error was 0.46 of a
# torque range with e = 0.1, 0.14 with 0.25 and 0.16 with 0.5 (the step after the node alone).
DAMPING_OFF_CENTRE = 0.25


def damping_velocity(theta_prev, theta, theta_next, dt_prev, dt):
    """The joint velocity at which the damping acts at a node (the off-centred mean of the two
    step velocities, :data:`DAMPING_OFF_CENTRE`). At a node at rest before it (the start) pass
    ``theta_prev = theta``; at rest after it (the end) ``theta_next = theta``."""
    e = DAMPING_OFF_CENTRE
    return (0.5 + e) * (theta_next - theta) / dt + (0.5 - e) * (theta - theta_prev) / dt_prev


def midpoint_gradients(M, step, dt, grad_v):
    """``(D2 Ld(q0, q1), D1 Ld(q0, q1))`` of the midpoint discrete Lagrangian (eq. 4.15) with a
    constant mass matrix ``M``, for the step ``step = q1 - q0`` of length ``dt`` and the
    potential's gradient ``grad_v`` at the step's midpoint:
    ``D2 Ld = M step / dt - dt / 2 grad V`` and ``D1 Ld = -M step / dt - dt / 2 grad V``.
    The one written-out form of these gradients: the increments form below and the grasping
    OCP's DEL rows (``dmocc.ocp.node_terms``) use it; ``D1Ld`` and ``D2Ld`` are CasADi's
    gradients of ``Ld`` itself (``tests/test_integrator.py`` checks the two agree)."""
    return M @ step / dt - dt / 2 * grad_v, -(M @ step) / dt - dt / 2 * grad_v


def _check_split(force_split: str) -> None:
    if force_split not in FORCE_SPLITS:
        raise ValueError(f"force_split must be one of {FORCE_SPLITS}, not {force_split!r}")


@dataclass(frozen=True, eq=False)
class DiscreteMechanics:
    """DEL functions of a system with constant mass matrix ``M`` and potential ``V``.

    Build with :func:`hand_mechanics` (a hand model) or :func:`object_mechanics`
    (a rigid object). Attributes are CasADi functions; ``n`` is the number of
    redundant coordinates and ``nu`` the number of reduced equations.

    Ld(q0, q1, dt), D1Ld(q0, q1, dt), D2Ld(q0, q1, dt)
        discrete Lagrangian (eq. 4.15) and its gradients.
    P(q)
        the null-space matrix of the system.
    del_residual(q_prev, q, q_next, tau_prev, tau, dt_prev, dt)
        the reduced DEL residual (eq. 4.31 for the hand; eq. 4.32 with zero
        torques for an object); ``dt_prev`` and ``dt`` are the steps of the
        intervals before and after node ``n`` (they differ at a phase switch).
    initial_momentum_residual(q0, q1, nu0, tau0, dt)
        ``P(q0)^T [M P(q0) nu0 + D1 Ld(q0, q1) + f-_0]``: zero when the first
        step starts with the generalised velocity ``nu0``.
    final_momentum_residual(q_prev, q, nu, tau_last, dt)
        ``P(q)^T [D2 Ld(q_prev, q) + f+ - M P(q) nu]``: zero when the last step
        ends with the generalised velocity ``nu``.
    momentum(q_prev, q, tau_prev, dt)
        redundant momentum ``p+ = D2 Ld(q_prev, q) + f+`` (right Legendre
        transform; its projection on the tangent space is the physical momentum).
    del_residual_increments(dq_prev, q, dq_next, tau_prev, tau, dt_prev, dt),
    initial_momentum_residual_increments(q0, dq1, nu0, tau0, dt),
    momentum_increments(dq_prev, q, tau_prev, dt)
        the same with ``q_prev = q - dq_prev`` and ``q_next = q + dq_next``
        written in the increments, so that no velocity is formed as a difference
        of nearly equal positions (the forward simulator's form).
    """

    n: int
    nu: int
    M: np.ndarray
    force_split: str
    Ld: ca.Function
    D1Ld: ca.Function
    D2Ld: ca.Function
    P: ca.Function
    del_residual: ca.Function
    initial_momentum_residual: ca.Function
    final_momentum_residual: ca.Function
    momentum: ca.Function
    del_residual_increments: ca.Function
    initial_momentum_residual_increments: ca.Function
    momentum_increments: ca.Function


def _build(n: int, nu: int, M: np.ndarray, V: ca.Function, P: ca.Function, Bt: ca.Function | None,
           force_split: str) -> DiscreteMechanics:
    _check_split(force_split)
    q0, q1, q2 = ca.SX.sym("q0", n), ca.SX.sym("q1", n), ca.SX.sym("q2", n)
    dt = ca.SX.sym("dt")
    dt_prev = ca.SX.sym("dt_prev")
    ntau = nu if Bt is not None else 0
    tau_a, tau_b = ca.SX.sym("tau_prev", ntau), ca.SX.sym("tau", ntau)
    nu0 = ca.SX.sym("nu", nu)
    Mdm = ca.DM(M)

    vel = (q1 - q0) / dt
    ld = dt * (0.5 * ca.dot(vel, Mdm @ vel) - V((q0 + q1) / 2))
    Ld = ca.Function("Ld", [q0, q1, dt], [ld], ["q0", "q1", "dt"], ["Ld"])
    d1 = ca.gradient(ld, q0)
    d2 = ca.gradient(ld, q1)
    D1Ld = ca.Function("D1Ld", [q0, q1, dt], [d1], ["q0", "q1", "dt"], ["D1Ld"])
    D2Ld = ca.Function("D2Ld", [q0, q1, dt], [d2], ["q0", "q1", "dt"], ["D2Ld"])

    def f_minus(q, tau, h=dt):  # force at the left node of an interval of length h
        if Bt is None:
            return ca.DM.zeros(n)
        scale = h / 2 if force_split == "symmetric" else h
        return scale * (Bt(q) @ tau)

    def f_plus(q, tau, h=dt):  # force at the right node of an interval of length h
        if Bt is None or force_split == "left":
            return ca.DM.zeros(n)
        return h / 2 * (Bt(q) @ tau)

    p1 = P(q1)
    r = p1.T @ (D2Ld(q0, q1, dt_prev) + D1Ld(q1, q2, dt) + f_plus(q1, tau_a, dt_prev) + f_minus(q1, tau_b))
    del_residual = ca.Function("del_residual", [q0, q1, q2, tau_a, tau_b, dt_prev, dt], [r],
                               ["q_prev", "q", "q_next", "tau_prev", "tau", "dt_prev", "dt"], ["r"])
    p0 = P(q0)
    r0 = p0.T @ (Mdm @ (p0 @ nu0) + D1Ld(q0, q1, dt) + f_minus(q0, tau_b))
    initial = ca.Function("initial_momentum_residual", [q0, q1, nu0, tau_b, dt], [r0],
                          ["q0", "q1", "nu0", "tau0", "dt"], ["r"])
    rn = p1.T @ (D2Ld(q0, q1, dt) + f_plus(q1, tau_a) - Mdm @ (p1 @ nu0))
    final = ca.Function("final_momentum_residual", [q0, q1, nu0, tau_a, dt], [rn],
                        ["q_prev", "q", "nu", "tau_last", "dt"], ["r"])
    mom = ca.Function("momentum", [q0, q1, tau_a, dt], [D2Ld(q0, q1, dt) + f_plus(q1, tau_a)],
                      ["q_prev", "q", "tau_prev", "dt"], ["p"])
    # The same residuals in increments: D2 Ld(q - dq, q) = M dq/dt - dt/2 grad V(q - dq/2),
    # D1 Ld(q, q + dq) = -M dq/dt - dt/2 grad V(q + dq/2).
    qs, dqa, dqb = ca.SX.sym("q", n), ca.SX.sym("dq_prev", n), ca.SX.sym("dq_next", n)
    grad_v = ca.Function("grad_V", [qs], [ca.gradient(V(qs), qs)])
    d2_inc = midpoint_gradients(Mdm, dqa, dt_prev, grad_v(qs - dqa / 2))[0]
    d1_inc = midpoint_gradients(Mdm, dqb, dt, grad_v(qs + dqb / 2))[1]
    ps = P(qs)
    r_inc = ps.T @ (d2_inc + d1_inc + f_plus(qs, tau_a, dt_prev) + f_minus(qs, tau_b))
    del_inc = ca.Function("del_residual_increments", [dqa, qs, dqb, tau_a, tau_b, dt_prev, dt], [r_inc],
                          ["dq_prev", "q", "dq_next", "tau_prev", "tau", "dt_prev", "dt"], ["r"])
    r0_inc = ps.T @ (Mdm @ (ps @ nu0) + d1_inc + f_minus(qs, tau_b))
    initial_inc = ca.Function("initial_momentum_residual_increments", [qs, dqb, nu0, tau_b, dt], [r0_inc],
                              ["q0", "dq1", "nu0", "tau0", "dt"], ["r"])
    mom_inc = ca.Function("momentum_increments", [dqa, qs, tau_a, dt_prev],
                          [ca.substitute(d2_inc + f_plus(qs, tau_a, dt_prev), dt, dt_prev)],
                          ["dq_prev", "q", "tau_prev", "dt"], ["p"])
    return DiscreteMechanics(n, nu, M, force_split, Ld, D1Ld, D2Ld, P, del_residual, initial, final, mom,
                             del_inc, initial_inc, mom_inc)


def hand_mechanics(model, force_split: str = "symmetric", gravity=None) -> DiscreteMechanics:
    """DEL functions of a hand model (:class:`hand_models.HandModel`); ``gravity``
    (m/s^2) defaults to the model's."""
    g = model.gravity if gravity is None else np.asarray(gravity, float)
    q = ca.SX.sym("q", model.nq)
    potential = 0
    for b in model.bodies:
        potential -= b.mass * ca.dot(ca.DM(g), q[12 * b.index:12 * b.index + 3])
    V = ca.Function("V", [q], [potential])
    return _build(model.nq, model.nu, model.M, V, model.P, model.Bt, force_split)


def rigid_body_null_space(q):
    """Null-space matrix of one free rigid body (12 x 6): translation of the centre of
    mass, then world angular velocity (``d_I' = omega x d_I``)."""

    lib_zero = ca.SX.zeros(3, 3) if isinstance(q, ca.SX) else ca.DM.zeros(3, 3)
    blocks = [ca.horzcat(ca.DM.eye(3), lib_zero)]
    for k in range(3):
        blocks.append(ca.horzcat(lib_zero, -skew(q[3 + 3 * k:6 + 3 * k])))
    return ca.vertcat(*blocks)


def object_mechanics(obj, gravity=(0.0, 0.0, -9.81)) -> DiscreteMechanics:
    """DEL functions of a rigid object (:mod:`hand_models.objects`), eq. 4.32 (no torques;
    its internal constraints are imposed separately at every node)."""
    q = ca.SX.sym("q", 12)
    V = ca.Function("V_object", [q], [obj.potential(q, gravity)])
    P = ca.Function("P_object", [q], [rigid_body_null_space(q)])
    return _build(12, 6, obj.M, V, P, None, "symmetric")


def internal_constraints(q):
    """Eq. 2.2 for one body: orthonormality of the directors (6 rows)."""
    d1, d2, d3 = q[3:6], q[6:9], q[9:12]
    return ca.vertcat(0.5 * (ca.dot(d1, d1) - 1), 0.5 * (ca.dot(d2, d2) - 1), 0.5 * (ca.dot(d3, d3) - 1),
                      ca.dot(d1, d2), ca.dot(d3, d1), ca.dot(d2, d3))


def momentum_maps(n_blocks: int):
    """CasADi function of ``(q, p)``: total linear momentum (sum over the centre-of-mass
    blocks) and angular momentum ``sum_a x_a x p_a`` over all 3-vector blocks of the
    redundant coordinates (the quantities conserved by the discrete Noether theorem)."""
    q, p = ca.SX.sym("q", 12 * n_blocks), ca.SX.sym("p", 12 * n_blocks)
    lin, ang = ca.DM.zeros(3), ca.DM.zeros(3)
    for b in range(n_blocks):
        lin = lin + p[12 * b:12 * b + 3]
        for a in range(4):
            s = slice(12 * b + 3 * a, 12 * b + 3 * a + 3)
            ang = ang + ca.cross(q[s], p[s])
    return ca.Function("momentum_maps", [q, p], [lin, ang], ["q", "p"], ["linear", "angular"])
