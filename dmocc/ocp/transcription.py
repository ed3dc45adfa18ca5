"""The transcription of the grasping OCP into one sparse NLP (thesis 4.4, fig. 4.2): the
variables, then the terms of each phase in turn.

:func:`transcribe` builds ``problem.program`` from a :class:`dmocc.ocp.problem.GraspProblem`
whose hand, object, geometry and closure posture are set up. The terms, in the order they are
added:

- ``hand_dynamics``: the hand's DEL rows at every node and its rest at both ends;
- ``object_dynamics``: the object's DEL rows once its support lets it go, its internal
  constraints (eq. 2.2), and the load moving from the support to the digits;
- ``manipulation_contacts``: the closure event at node ``k`` (``dmocc.ocp.closure``) and, from
  there on, the contact rows, normal forces, friction cones, clearance and alignment;
- ``reaching``: no penetration while the digits approach, the event ramps, the landing, the
  finger couplings, the task (``dmocc.ocp.task_terms``);
- ``resolved_motion``: bounds on the rotation per step and its first and second changes;
- ``costs``: the registered objectives (``dmocc.ocp.objectives``), weighted by parameters,
  and the smoothing of torques and contact forces.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from dmocc.lagrangian import internal_constraints
from dmocc.ocp import objectives
from dmocc.ocp.closure import closure_constraints
from dmocc.ocp.geometry import CLEARANCE_DEPTH, CONTACT_DEPTH
from dmocc.ocp.joint_variables import joint_angles, joint_torques
from dmocc.ocp.node_terms import SPIN_ARM, node_calls, node_functions
from dmocc.ocp.task_terms import event_ramps, task_constraints
from dmocc.program import MathematicalProgram


def transcribe(problem) -> None:
    """Build ``problem.program`` and the problem's handles on it: ``vars`` (the variable
    blocks by name), ``weights``, ``smoothing`` and ``numbers`` (parameters), ``functions``
    (the node functions), ``clearance_lower``, ``held_clearance`` (the clearance rows kept
    after the closure: ``GraspGeometry.held_clearance_rows``), ``locked_hold`` (``None``, or the
    joints and the pose that a grasp's contacts lock: ``GraspGeometry.locked_hold``), ``objective_names``,
    ``objective_function`` and ``smoothing_function``."""
    t = Transcription(problem)
    t.hand_dynamics()
    t.object_dynamics()
    normal_forces = t.manipulation_contacts()
    t.reaching()
    t.resolved_motion()
    t.costs(normal_forces)


class Transcription:
    """The program's variables by node: ``th(n)`` joint angles, ``qs[n]`` the hand's director
    configuration, ``tq(n)`` torques, ``qo(n)`` the object (fixed until its support lets it go),
    ``lm(n)`` contact multipliers (nodes ``k..N``), ``dt(n)`` the step of interval ``n``."""

    def __init__(self, problem):
        self.problem = p = problem
        sc = p.scenario
        nk, nm, N, nc = p.nk, p.nm, p.N, p.nc
        self.k, self.N, self.S = nk, N, p.support
        prog = self.prog = p.program = MathematicalProgram(sc.name)
        lo_t = np.tile(p.lower, (N + 1, 1))
        hi_t = np.tile(p.upper, (N + 1, 1))
        lo_t[0] = hi_t[0] = p.theta_start
        self.theta = theta = joint_angles(p, prog, lo_t, hi_t)
        # the torque, duration and final object bounds and the parameters below: GraspProblem.pose_numbers
        self.tau = tau = joint_torques(p, prog)
        T = prog.new_variables("T", (2,))
        self.q_obj = q_obj = prog.new_variables("q_obj", (nm, 12))
        lam_lo, lam_hi = np.full((nm + 1, p.n_lam), -50.0), np.full((nm + 1, p.n_lam), 50.0)
        lam_lo[0] = lam_hi[0] = 0.0  # node k: the contacts close at zero force
        self.lam = lam = prog.new_variables("lam", (nm + 1, p.n_lam), lam_lo, lam_hi)
        self.rho, self.rho_o = rho, rho_o = p.geometry.contact_point_variables(prog)
        self.o_obj = o_obj = prog.new_variables("o_obj", (nc, 3), -1.5, 1.5) if p.rows == 4 else ca.SX(nc, 0)
        p.objective_names = objectives.names()  # the weights' order, as registered when built
        p.per_node = [objectives.get(name).per_node for name in p.objective_names]
        p.weights = prog.new_parameters("weights", (len(p.objective_names),), objectives.weights("J0"))
        p.smoothing = prog.new_parameters("smoothing", (2,), [0.0, 0.0])
        numbers = p.numbers_by_name()
        p.numbers = prog.new_parameters("scenario numbers", (sum(v.size for v in numbers.values()),))
        self.par, at = {}, 0  # the parameters by name, in the order of numbers_by_name
        for name, value in numbers.items():
            self.par[name] = p.numbers[at:at + value.size]
            at += value.size
        p.vars = {"theta": theta, "tau": tau, "T": T, "q_obj": q_obj, "lam": lam, "rho": rho, "rho_obj": rho_o}
        if p.rows == 4:
            p.vars["o_obj"] = o_obj
        p.functions, p.clearance_lower = node_functions(p)
        p.held_clearance = p.geometry.held_clearance_rows(p.closure, p.q_obj_start)
        p.locked_hold = p.geometry.locked_hold(p.closure, p.q_obj_start)
        self.F = p.functions
        self.dtk, self.dtm = T[0] / nk, T[1] / nm
        # q_n = Phi(theta_n) for the expressions below; the hand's DEL rows and the contact and
        # gap rows are kept as calls of node functions of the joint angles (``node_calls``)
        self.qs = [self.F["phi"](self.th(n))[0] for n in range(N + 1)]
        self.E = node_calls(p, self.F)
        self.q_ini = ca.DM(p.q_obj_start)

    def dt(self, n):  # interval n: between nodes n and n+1
        return self.dtk if n < self.k else self.dtm

    def th(self, n):
        return self.theta[n, :].T

    def tq(self, n):
        return self.tau[n, :].T

    def qo(self, n):
        return self.q_ini if n <= self.k else self.q_obj[n - self.k - 1, :].T

    def lm(self, n):
        return self.lam[n - self.k, :].T

    def call(self, fn, lb=0.0, ub=0.0, *, args, group, label):
        """A row of a node function, kept as a call (or inlined into the one SX graph, for
        comparison: ``keep_calls=False``, ``dmocc bench derivatives``)."""
        if self.problem.keep_calls:
            self.prog.add_constraint(fn, lb, ub, group=group, label=label, args=args)
        else:
            self.prog.add_constraint(fn(*args), lb, ub, group=group, label=label)

    # ------------------------------------------------------------------ the phases
    def hand_dynamics(self) -> None:
        """The hand: initial momentum, DEL at every node, final momentum (rest to rest)."""
        E, th, tq, dt, lm, qo, k, N = self.E, self.th, self.tq, self.dt, self.lm, self.qo, self.k, self.N
        rho, rho_o, o_obj = self.rho, self.rho_o, self.o_obj
        self.call(E["initial"], args=(th(0), th(1), tq(0), dt(0)), group="initial momentum hand", label="node 0")
        for n in range(1, N):
            if n <= k:  # the contacts close at zero force: no contact force at the closure node
                self.call(E["del_free"], args=(th(n - 1), th(n), th(n + 1), tq(n), dt(n - 1), dt(n)),
                          group="DEL hand", label=f"node {n}")
            else:
                self.call(E["del_contact"], args=(th(n - 1), th(n), th(n + 1), tq(n), dt(n - 1), dt(n),
                                                  lm(n), rho, rho_o, o_obj, qo(n)),
                          group="DEL hand", label=f"node {n}")
        self.call(E["final"], args=(th(N - 1), th(N), tq(N), self.dtm, lm(N), rho, rho_o, o_obj, qo(N)),
                  group="final momentum hand", label=f"node {N}")

    def object_dynamics(self) -> None:
        """The object: fixed until closure (eq. 4.43). The contacts close at zero force (lam_k =
        0): the digits arrive at the object without an impact and their forces grow from zero,
        while the support carries the object over the first S manipulation steps (q_k..q_k+S
        fixed). From node k+S on it moves under gravity and the contact forces only, starting at
        rest. (With the contact impulse at node k, the digits struck the object: the hand's
        velocity reversed in one step, and the object turned by the step bound in its first
        step.)

        The load moves from the support to the digits while the support holds the object, as a
        smooth transfer: its reaction R_n = -(sum of the contact forces) + m g goes from the
        whole weight at node k (and before) to zero at node k+S (the object's own equation holds
        there) and after, each component of R_n+1 - 2 R_n + R_n-1 within +-6 W / S^2 (an
        S-shaped transfer needs 4 W / S^2). Without it the digits took half the weight in the
        step of lift-off, and the forearm's torque stepped with it (oscillation 0.34-0.41 of its
        range, tip pinch J2). Per component (the bounds: ``GraspProblem.pose_numbers``): linear
        rows, which IPOPT takes in its stride (as one norm row per node, J0 took 360 iterations,
        not 81)."""
        prog, F, qo, lm, qs, k, N, S = self.prog, self.F, self.qo, self.lm, self.qs, self.k, self.N, self.S
        rho, rho_o, o_obj, dtm = self.rho, self.rho_o, self.o_obj, self.dtm
        mass = self.par["object mass"]
        for n in range(k + S, N):
            prog.add_constraint(F["obj_del"](qo(n - 1), qo(n), qo(n + 1), dtm, qs[n], lm(n), rho, rho_o, o_obj, mass),
                                group="DEL object", label=f"node {n}")
        prog.add_constraint(F["obj_final"](qo(N - 1), qo(N), dtm, qs[N], lm(N), rho, rho_o, o_obj, mass),
                            group="final momentum object", label=f"node {N}")
        for n in range(k + S + 1, N + 1):
            prog.add_constraint(internal_constraints(qo(n)), group="object internal", label=f"node {n}")

        rows, nc = self.problem.rows, self.problem.nc
        weight_vec = -mass * ca.DM(self.problem.model.gravity)
        reaction = ([weight_vec] + [-(sum(lm(n)[rows * c:rows * c + 3] for c in range(nc)))
                                    + weight_vec for n in range(k, k + S)] + [ca.DM.zeros(3)] * 2)
        for j in range(1, S + 2):
            prog.add_constraint(reaction[j + 1] - 2 * reaction[j] + reaction[j - 1], group="load transfer",
                                label=f"node {k + j - 1}")

    def manipulation_contacts(self) -> list:
        """The contacts: closed from node k on; the forces push and stay in the friction
        cones; the digits neither enter the object nor tilt into it about their contact
        points. Returns the normal forces of nodes k+1..N (for J3)."""
        p, prog, E, F, th, qo, lm, k, N = self.problem, self.prog, self.E, self.F, self.th, self.qo, self.lm, self.k, self.N
        rho, rho_o, o_obj = self.rho, self.rho_o, self.o_obj
        mu, gamma = self.par["friction"], self.par["torsional friction"]
        closure_constraints(p, prog, self.qs[k], self.q_ini, rho, rho_o, th(k))
        normal_forces = []
        for n in range(k + 1, N + 1):
            if p.locked_hold is None:
                self.call(E["contact"], args=(th(n), qo(n), rho, rho_o, o_obj), group="contact", label=f"node {n}")
                self.call(E["alignment"], args=(th(n), qo(n), rho, rho_o), group="contact alignment",
                          label=f"node {n}")
            else:  # (the contact and alignment rows follow from the closure's and these)
                self.call(E["locked hold"], args=(th(n - 1), th(n), qo(n - 1), qo(n)), group="locked hold",
                          label=f"node {n}")
            fn, cone, tors = F["forces"](qo(n), lm(n), rho_o, mu, gamma)
            normal_forces.append(fn)
            prog.add_constraint(fn, -np.inf, 0.0, group="normal force", label=f"node {n}")
            prog.add_constraint(cone, 0.0, np.inf, group="friction cone", label=f"node {n}")
            if p.rows == 4:
                prog.add_constraint(tors, 0.0, np.inf, group="torsional friction", label=f"node {n}")
            # (the closure node's rows are in closure_constraints)
            self.call(E["held clearance"], p.clearance_lower[p.held_clearance], np.inf, args=(th(n), qo(n)),
                      group="digit clearance", label=f"node {n}")
        if p.rows == 4:
            q_k = self.qs[k]
            for c in range(p.nc):
                _, _, qb = p.geometry.digit(q_k, c, rho[c, :].T)
                n_obj = p.obj.contact_frame(self.q_ini, rho_o[c, :].T, p.geometry.faces[c])[:, 0]
                o_world = ca.DM(p.obj_rotation) @ o_obj[c, :].T
                prog.add_constraint(o_world - ca.cross(qb[9:12], n_obj), group="soft contact frame",
                                    label=f"contact {c}")
        return normal_forces

    def reaching(self) -> None:
        """The reach: no penetration of the contact points (gap >= 0) nor of the phalanges
        (digit clearance >= 0), the hand at rest at its events, the digits landing on the
        object, the finger couplings; and the task at the end."""
        p, prog, E, th, k = self.problem, self.prog, self.E, self.th, self.k
        sc, theta, rho = p.scenario, self.theta, self.rho
        for n in range(1, k):
            self.call(E["gap"], 0.0, np.inf, args=(th(n), rho), group="gap", label=f"node {n}")
            # every row clear by CLEARANCE_DEPTH; the contact digits by 0 over the landing steps,
            # where their contact points come within landing_step of the object
            landing = n >= k - sc.landing_steps
            touch = p.clearance_lower + CONTACT_DEPTH  # on the contact bodies' rows (lower < 0)
            lower = np.where(p.clearance_lower < 0, touch if landing else touch + CLEARANCE_DEPTH,
                             p.clearance_lower)
            self.call(E["clearance"], lower, np.inf, args=(th(n), self.q_ini), group="digit clearance",
                      label=f"node {n}")
        # from node 1: node 0 is the prescribed start posture (coupled by start_posture), and a
        # row on fixed variables only is a zero row of the Jacobian IPOPT sees, which makes its
        # KKT matrices singular (tip_pinch_soft J0: the smallest singular value, 1.6e-13)
        event_ramps(p, prog, theta, self.qo)
        # the digits land on the object: over the last landing_steps reaching steps each contact
        # point moves at most j * landing_step in the j-th step before closure (a deceleration of
        # at most landing_step per step^2 onto the object, instead of a stop within one step while
        # the support holds the object); in units of landing_step, so that the solver's tolerance
        # is small against the bound
        for j in range(1, min(sc.landing_steps, k) + 1):
            self.call(E["landing"], -np.inf, float(j) ** 2, args=(th(k - j), th(k - j + 1), rho, sc.landing_step),
                      group="landing", label=f"step {k - j}")
        for n in (n for n in range(1, k) if n not in p.synergy_nodes):  # (the synergies couple theirs)
            for pip, dip, ratio in p.coupled_pairs():
                prog.add_constraint(theta[n, dip] - ratio * theta[n, pip], group="finger coupling",
                                    label=f"node {n}")
        task_constraints(p, prog, self.qo(self.N), self.par["turn"])

    def resolved_motion(self) -> None:
        """At most max_step_rotation per time step, for every joint and the object. In the
        midpoint rule on directors a step that turns a body by alpha carries the momentum
        sin(alpha) / h, like a step of pi - alpha: large steps are aliases the optimiser can use
        (joint steps of 53-160 deg at the thesis' grid without this bound). And at most
        max_step_acceleration change of those rotations from one step to the next (for the
        object: the rotation between its consecutive body-frame steps, trace((R_n-1^T R_n)^T
        R_n^T R_n+1) = 1 + 2 cos(beta); the motion starts and ends at rest: the first and the
        last step count as changes); and the joints' acceleration changes by at most
        max_step_jerk per step (third differences, the rest before and after counted): a cubic
        spline through the nodes, which is what the audit's inverse dynamics reads, follows a
        motion whose jerk steps; it cannot follow an acceleration that reverses within one step
        (the thumb at closure, RNEA 11-13 % off)."""
        sc, prog, theta, qo, k, N, S = self.problem.scenario, self.prog, self.theta, self.qo, self.k, self.N, self.S
        step = np.radians(sc.max_step_rotation)
        for n in range(N):
            prog.add_constraint(theta[n + 1, :].T - theta[n, :].T, -step, step, group="joint step",
                                label=f"step {n}")
        for n in range(k + S, N):  # trace(R_n^T R_n+1) = 1 + 2 cos(alpha)
            a, b = qo(n), qo(n + 1)
            prog.add_constraint(ca.dot(a[3:12], b[3:12]) - (1.0 + 2.0 * np.cos(step)), 0.0, np.inf,
                                group="object step", label=f"step {n}")
        accel = np.radians(sc.max_step_acceleration)
        for n in range(N + 1):
            change = (theta[min(n + 1, N), :] - theta[n, :] - (theta[n, :] - theta[max(n - 1, 0), :])).T
            prog.add_constraint(change, -accel, accel, group="joint acceleration", label=f"node {n}")
        jerk = np.radians(sc.max_step_jerk)

        def node(n):
            return theta[min(max(n, 0), N), :]

        for n in range(-1, N + 1):
            third = (node(n + 2) - 3 * node(n + 1) + 3 * node(n) - node(n - 1)).T
            prog.add_constraint(third, -jerk, jerk, group="joint jerk", label=f"nodes {n}..{n + 2}")
        for n in range(k + S, N):
            prog.add_constraint(_step_change(qo(n - 1), qo(n), qo(n + 1)) - (1.0 + 2.0 * np.cos(accel)), 0.0, np.inf,
                                group="object acceleration", label=f"node {n}")
        prog.add_constraint(ca.dot(qo(N - 1)[3:12], qo(N)[3:12]) - (1.0 + 2.0 * np.cos(accel)), 0.0, np.inf,
                            group="object acceleration", label=f"node {N}")

    def costs(self, normal_forces: list) -> None:
        """The objectives (J0-J4, eq. 4.46-4.50, and any registered ones), weighted by
        parameters, and the smoothing (a small term in every objective; the thesis' objectives
        leave the motion between the nodes free): the torque rate of every joint relative to
        its torque scale, and the contact forces' rate relative to the object's weight (spin
        moments: weight x torsional friction), so that the forces rise while the support holds
        the object instead of at once. Each part is scaled by its value at the start
        (``dmocc.ocp.solve_strategy``).

        The torques' second differences (their grid-scale curvature, which the audit's torque
        oscillation measures) weigh ``curvature_weight`` times the rate, and the start torque
        is drawn to gravity's at the start posture (the hand held still before t = 0; with
        damping a start torque off it sets the joints moving within I / D, faster than any
        step). The second differences stay within each phase: at the closure node the contact
        forces start to load the digits, so the torques turn there (a kink a hand makes), and
        the steps change length there (T_k / N_k to T_m / N_m, where a torque of constant slope
        has a second difference). Across it, refinement sharpened that kink at a growing cost
        (f^2 weight, steps 1 / f): the lateral pinch's J3 rose by 6.9 % and 6.4 % from 30 to 60
        to 120 nodes; within the phases by 4.6 % and 4.1 %."""
        p, prog, tau, lam, dt, k, N = self.problem, self.prog, self.tau, self.lam, self.dt, self.k, self.N
        sc, model = p.scenario, p.model
        terms = objectives.Terms(theta=self.theta, tau=tau, dt=dt, nk=k, N=N,
                                 contact_centroid=self.F["centroid"](self.qs[k], self.rho),
                                 object_start=self.q_ini, normal_forces=normal_forces, arm=p.arm,
                                 forearm=p.forearm, lower=p.lower, upper=p.upper)
        names = p.objective_names
        exprs = {name: objectives.get(name).expression(terms) for name in names}
        prog.add_cost(p.weights[0] * exprs[names[0]], names[0])
        scale = self.par["torque scale"].T
        rate_tau = 0
        for n in range(N):
            rate_tau += 0.5 * ca.sumsqr((tau[n + 1, :] - tau[n, :]) / scale) / dt(n)
        for n in (*range(1, k), *range(k + 1, N)):
            rate_tau += sc.curvature_weight * 0.5 * ca.sumsqr((tau[n + 1, :] - 2 * tau[n, :] + tau[n - 1, :]) / scale) / dt(n)
        rate_tau += sc.start_weight * 0.5 * ca.sumsqr((tau[0, :] - p.holding_torque.reshape(1, -1)) / scale) / dt(0)
        mass, gamma = self.par["object mass"], self.par["torsional friction"]
        weight = mass * float(np.linalg.norm(model.gravity))
        lam_scale = ca.repmat(ca.horzcat(*([weight] * 3 + [weight * gamma / SPIN_ARM] * (p.rows - 3))), 1, p.nc)
        rate_lam = 0
        for j in range(p.nm):
            rate_lam += 0.5 * ca.sumsqr((lam[j + 1, :] - lam[j, :]) / lam_scale) / self.dtm
        prog.add_cost(p.smoothing[0] * rate_tau + p.smoothing[1] * rate_lam, "smoothing")
        for i, name in enumerate(names[1:], start=1):
            prog.add_cost(p.weights[i] * exprs[name], name)
        x_all, p_all = prog.decision_symbols(), prog.parameter_symbols()
        p.objective_function = ca.Function("objectives", [x_all, p_all],
                                           [ca.vertcat(*(exprs[name] for name in names[1:]))])
        p.smoothing_function = ca.Function("smoothing", [x_all, p_all], [ca.vertcat(rate_tau, rate_lam)])


def _step_change(a, b, c):
    """``trace((R_a^T R_b)^T (R_b^T R_c))`` of three object configurations (directors as the
    rotations' columns): ``1 + 2 cos`` of the angle between the two body-frame steps."""
    da = [a[3 + 3 * i:6 + 3 * i] for i in range(3)]
    db = [b[3 + 3 * i:6 + 3 * i] for i in range(3)]
    dc = [c[3 + 3 * i:6 + 3 * i] for i in range(3)]
    return sum(ca.dot(da[i], db[j]) * ca.dot(db[i], dc[j]) for i in range(3) for j in range(3))
