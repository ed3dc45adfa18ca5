"""The hybrid two-phase grasping optimal control problem (thesis 4.4, fig. 4.2).

Time grid: nodes ``0..N`` with ``N = N_k + N_m``; reaching intervals ``0..N_k-1`` of
length ``T_k / N_k`` and manipulation intervals of length ``T_m / N_m``; the
contacts close at node ``k = N_k``. Unknowns:

=========  ===============  ===================================================
name       shape            meaning
=========  ===============  ===================================================
theta      (N+1, nu)        joint angles (the hand configuration is
                            ``q_n = Phi(theta_n)``, which equals
                            ``Fd(theta_n - theta_ref, q_ref)``, so the increments
                            are ``u_n+1 = theta_n+1 - theta_n``)
tau        (N+1, nu)        joint torques at the nodes (N m), linear between them
T          (2,)             phase durations ``T_k, T_m`` (s)
q_obj      (N_m, 12)        object configurations at nodes ``k+1..N``
                            (nodes ``0..k`` are fixed by eq. 4.43, and nodes
                            ``k+1..k+S`` too: the support holds it for the
                            ``S = support_steps`` in which the forces build up)
lam        (N_m+1, n_lam)   contact multipliers at nodes ``k..N`` (zero at ``k``:
                            the contacts close at zero force)
rho        (n_c, 3)         contact points on the digits
rho_obj    (n_c, 3)         contact points on the object (eq. 3.18 holds through
                            the closure constraint at node ``k``)
o_obj      (n_c, 3)         soft contacts only: the object-fixed tangent of eq. 3.19
=========  ===============  ===================================================

Beyond the thesis, so that a solution is a motion a hand could make (``dmocc.audit``
checks each from outside the OCP): the joints are damped (the hand description's passive
joint damping, a discrete force in the DEL rows); the hand is at rest at its start, closure,
lift-off and end, reaching and leaving each within ``j^2 ramp_step`` in the j-th step from it
(``dmocc.task_terms.event_ramps``); every joint and the object turn by at most
``max_step_rotation`` per step and change that by at most ``max_step_acceleration`` from
one step to the next, and that change by at most ``max_step_jerk`` (from rest and into rest); the contacts close at zero force and the
object's support holds it for ``support_steps`` while the forces build up; from the closure
on, each contact digit's normal stays on the object's (``contact alignment``) and every
phalanx stays out of the object (``digit clearance``, at every node, at the closure and at
the start posture); contact points keep ``edge_margin`` from their face's edges; small
smoothing terms on the torque and contact-force rates in every objective.

Lifting the joint angles (instead of eliminating the configurations by the
recursion ``q_n+1 = Fd(u_n+1, q_n)``) keeps the KKT system sparse; the DEL
residuals are the thesis' equations unchanged, divided by the time step so that
they are forces (N, N m) and a tolerance of 1e-8 means something physical. The
hand's DEL rows, the contact rows and the reaching clearances are node functions
of the joint angles, kept as calls (``MathematicalProgram.add_constraint(f,
args=...)``): their Hessians are formed once per function, not once per node
(tip pinch: 8.7 s instead of 41.3 s to form them, ``dmocc bench derivatives``), and can be compiled
(``dmocc --compile``).

The objectives J0-J4 (eq. 4.46-4.50) are all in the program, weighted by
parameters, so one built solver serves every objective of a study.
"""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.linalg import qr

from dmocc import objectives
from dmocc.closure_quality import quality_at_closure
from dmocc.initial_guess import kinematic_guess
from dmocc.lagrangian import damping_velocity, internal_constraints, object_mechanics, rigid_body_null_space
from dmocc.program import MathematicalProgram
from dmocc.scenario import Scenario, object_from_spec, orientation_from_spec
from dmocc.solve_strategy import solve
from dmocc.task_terms import event_ramps, final_object_bounds, task_constraints, turn_target
from hand_models import load_hand
from hand_models.contact_geometry import (BOX_COVER_BULGE, BOX_COVER_BULGE_AWAY, clearance_spheres, contact_surface,
                                          digit_point, sphere_centre)
from hand_models.description import load_description
from hand_models.objects import Box, Cylinder, default_face
from hand_models.loading import BUNDLED
from synergies.santello import SynergyMap

# the scenario's [torque_bounds] key of each joint role of the hand description
_BOUND_KEYS = {"base": "forearm", "arm": "forearm", "wrist": "wrist", "thumb": "thumb", "finger": "fingers"}
_CLEARANCE_DEPTH = 0.5e-3  # m: deepest entry of an object edge between the clearance points of a phalanx
_CONTACT_DEPTH = 0.5e-3  # m: how far a contact digit's clearance rows may go below zero (its axis is one radius off)
_CONE_EPS = 1e-3  # N: margin of the friction cones, far below the contact forces of a lift (0.05 N and up)


def joint_torque_bounds(scenario: Scenario, description, joint_names: list[str]) -> np.ndarray:
    """Per joint (N m): the scenario's ``[torque_bounds]`` of the joint's role in the hand
    description, else the description's bound (default the URDF's ``effort``)."""
    out = []
    for name in joint_names:
        given = scenario.torque_bounds.get(_BOUND_KEYS[description.roles[name]])
        out.append(float(given) if given is not None else float(description.torque_bounds[name]))
    return np.array(out)


def _hand_source(scenario: Scenario) -> str:
    if scenario.hand in BUNDLED or scenario.hand.startswith("allegro"):
        return scenario.hand
    path = Path(scenario.hand)
    if not path.is_absolute() and scenario.source:
        path = Path(scenario.source).parent / path
    return str(path)


class GraspProblem:
    """The optimal control problem of a scenario, built once (see the module docstring).

    ``solve(objective, initial_guess)`` returns a :class:`dmocc.solution.GraspSolution`
    (it sets the objective's weights, parameters of the program); ``update(scenario)``
    poses the problem for another scenario of the same structure (other friction, masses,
    bounds or task targets) without building it again. ``keep_calls=False`` inlines the
    node functions into one SX graph (the same problem; its derivatives take longer to form).
    """

    def __init__(self, scenario: Scenario, keep_calls: bool = True):
        t0 = time.perf_counter()
        self.keep_calls = keep_calls
        self.scenario = sc = scenario
        self.hand_source = _hand_source(sc)
        self.torques = "nodal"  # node values, linear in between (trapezoidal discrete forces)
        self.model = model = load_hand(self.hand_source, mounted=True)
        self.obj = object_from_spec(sc.object)
        self.nk, self.nm = sc.nodes_reaching, sc.nodes_manipulation
        self.N = self.nk + self.nm
        self.nc = len(sc.contacts)
        self.support = sc.support_steps  # 1 to nodes_manipulation - 2 (checked by dmocc.scenario)
        self.rows = 3 if sc.contact_model == "hard" else 4
        self.n_lam = self.rows * self.nc
        try:  # each contact's surface on the digit: a link's collision cylinder or sphere
            self.surfaces = [contact_surface(model, c.body, c.digit_face) for c in sc.contacts]
        except (KeyError, ValueError) as err:
            raise ValueError(f"scenario {sc.source or sc.name}: {err.args[0]}") from None
        for c, surface in zip(sc.contacts, self.surfaces):
            if surface.kind != "cylinder" and [d.body for d in sc.contacts].count(c.body) > 1:
                raise ValueError(f"scenario {sc.source or sc.name}: two contacts on the {surface.kind} of {c.body!r}; "
                                 "a second contact on one body needs a digit cylinder (its line of contact)")
            if surface.kind != "cylinder" and sc.contact_model == "soft":
                raise ValueError(f"scenario {sc.source or sc.name}: the soft contact model needs a digit cylinder "
                                 f"(its spin axis is the cylinder's d3), and {c.body!r} touches with a {surface.kind}")
        self.joint_names = [model.pin_model.names[j] for j in range(1, model.pin_model.njoints)
                            if model.pin_model.joints[j].nv == 1]
        if len(self.joint_names) != model.nu:
            raise ValueError(f"scenario {sc.name}: the grasping OCP needs a hand whose joints have one degree of "
                             "freedom each (a free root is held by a mount, load_hand(mounted=True))")
        if "approach" in sc.task and not model.floating_base:
            raise ValueError(f"scenario {sc.source or sc.name}: [task] approach moves a free root, and {sc.hand!r} "
                             "has a fixed base")
        # what the OCP knows of the hand beyond its URDF: joint roles, couplings, torque bounds
        self.description = load_description(model)
        roles = self.description.roles
        # a contact's role (eq. 4.39) unless the scenario gives it: "thumb" on a body that a
        # joint of the description's thumb group moves
        moved_by = {b.index: model.pin_model.names[b.pin_joint] for b in model.bodies}
        self.contact_roles = [c.role or ("thumb" if roles.get(moved_by[model.body(c.body).index]) == "thumb"
                                         else "finger") for c in sc.contacts]
        self.torque_bounds = joint_torque_bounds(sc, self.description, self.joint_names)
        self.lower = model.pin_model.lowerPositionLimit.copy()
        self.upper = model.pin_model.upperPositionLimit.copy()
        self.arm = np.array([roles[n] in ("base", "arm", "wrist") for n in self.joint_names])
        self.forearm = np.array([roles[n] in ("arm", "base") for n in self.joint_names])  # J2 leaves them out
        # the object's mechanics per unit mass (its mass matrix and weight are linear in the
        # mass, a parameter of the program: ``_numbers``)
        self.obj_mech = object_mechanics(object_from_spec({**sc.object, "mass": 1.0}), model.gravity)
        self.faces = [c.face or default_face(self.obj) for c in sc.contacts]
        self.edge_margins = self._edge_margins()
        self.obj_rotation = orientation_from_spec(sc.object)
        self.closure = self._closure_posture()
        self.q_obj_start = self.obj.director_q(self.closure["object_position"], self.obj_rotation)
        self.theta_start = self._start_posture()
        self.torque_scale = self._torque_scale()
        self.damping = np.array([self.description.damping[n] if sc.joint_damping else 0.0 for n in self.joint_names])
        # a reach driven by postural synergies (thesis eq. 6.2-6.3, 6.9): at the synergy nodes the
        # fingers' joint angles are theta_start + B_z z_n (z_n the amplitudes, summed increments)
        self.synergy_basis, self.synergy_nodes = None, []
        if sc.synergies:
            self.synergy_basis = SynergyMap(model, sc.synergies["n_z"]).B_z  # (its wrist rows are zero)
            self.synergy_nodes = list(range(1, self.nk - sc.synergies["hybrid"] + 1))
        self._build()
        self.build_time = time.perf_counter() - t0
        self.solver_build_time: dict[str, float] = {}

    def _torque_scale(self) -> np.ndarray:
        """Per joint: the range of its torque along the default initial guess (the static
        gravity torques of the kinematic grasp motion), at least 1 % of its torque bound
        (N m): the torques this task works with, the scale the audit judges them by."""
        tau = self.default_initial_guess()["tau"]
        return np.maximum(np.ptp(tau, axis=0), 0.01 * self.torque_bounds)

    # ------------------------------------------------------------------ helpers
    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)

    def _phi(self, theta):
        """Director configuration of joint angles (SX or numbers)."""
        return self.model.Phi(theta)

    def _digit(self, q, c: int, rho):
        """World contact point and digit normal (eq. 4.38) of contact ``c``."""
        body = self.model.body(self.scenario.contacts[c].body)
        qb = q[12 * body.index:12 * body.index + 12]
        return digit_point(qb, rho), self.surfaces[c].normal(qb, rho), qb

    def _coupled_pairs(self) -> list[tuple[int, int, float]]:
        """(followed, coupled, ratio) joint indices of the hand description's couplings,
        ``theta[coupled] = ratio theta[followed]`` (the fingers' DIP = 2/3 PIP, eq. 4.44)."""
        return [(self.joint_index(follows), self.joint_index(joint), ratio)
                for joint, follows, ratio in self.description.couplings]

    def _contact_rows(self, q, qo, rho, rho_o, o_obj, held: bool = False):
        """Contact constraints g_C (eq. 3.15 / 3.19) of all contacts.

        ``held=True`` gives the rows kept after the closure node, without redundant ones:
        two contacts of one digit body with the object fix the distance of their points on
        both bodies, so once the closure rows hold at node ``k`` (eq. 3.9-3.11 for every
        contact), one of the second contact's three position rows follows from the other
        five at every later node, and its soft-contact row from the first contact's. Kept
        in, those rows make the constraint Jacobian rank-deficient (by one row per node and
        shared body), which IPOPT can only regularise. So the second contact keeps its
        position error ``e`` along the object normal ``n`` and along ``n x d/|d|`` (``d`` from
        the first contact to it): two rows; on a box face only the second, since the first
        contact's alignment rows (``_alignment_rows``) keep the digit's line of contact, and
        the second point, in the face. The contact forces are unchanged (three multipliers
        per contact in the DEL equations, from the full rows)."""
        shared = self._shared_bodies() if held else {}
        rows = []
        for c in range(self.nc):
            x, _, qb = self._digit(q, c, rho[c, :].T)
            e = x - self.obj.point(qo, rho_o[c, :].T)
            if c in shared:
                d = x - self._digit(q, shared[c], rho[shared[c], :].T)[0]
                n = self.obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])[:, 0]
                if not isinstance(self.obj, Box):
                    rows.append(ca.dot(n, e))
                # (on a flat face the first contact's alignment rows keep the digit's line of
                # contact in the face, and the second point with it: its row along n is implied)
                rows.append(ca.dot(ca.cross(n, d), e) / ca.norm_2(d))
                continue
            rows.append(e)
            if self.rows == 4:
                o = o_obj[c, 0] * qo[3:6] + o_obj[c, 1] * qo[6:9] + o_obj[c, 2] * qo[9:12]
                rows.append(ca.dot(qb[9:12], o))
        return ca.vertcat(*rows)

    def _alignment_rows(self, q, qo, rho, rho_o):
        """``n_digit . t = n_digit . o = 0`` for the object's contact tangents ``t, o``: the
        digit's surface normal (eq. 4.38) along the object's normal at the contact point.
        Rigid surfaces that touch without entering each other share their normal; the
        thesis' tangential angle (eq. 4.40, >= 150 deg) at the closure node only let the
        digits pivot about their contact points into the object (up to 11.5 mm). Held from
        the closure node to the end, as a path constraint (no force: the hand's torques keep
        the digits from rolling). It also keeps a soft contact's constrained axis ``d3 x o``
        (eq. 3.19) exactly on the normal, since ``d3`` is normal to the digit's. A second
        contact on one body follows (both points on one face and one digit generatrix)."""
        shared = self._shared_bodies()
        rows = []
        for c in range(self.nc):
            if c in shared:
                continue
            _, n, _ = self._digit(q, c, rho[c, :].T)
            frame = self.obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])
            rows += [ca.dot(n, frame[:, 1]), ca.dot(n, frame[:, 2])]
        return ca.vertcat(*rows)

    def _independent_held_rows(self) -> tuple[list[int], list[int]]:
        """The rows of ``_contact_rows(held=True)`` and of ``_alignment_rows`` that the
        manipulation nodes keep: a largest independent set of them (a QR with column pivoting
        of their Jacobian's transpose, in the hand's joint angles and the object's six motions,
        at the closure posture). A planar hand, such as a parallel gripper whose joint axes are
        all normal to one plane, holding an object across that plane has a row among them that
        follows from the others at every posture in the plane: 10 rows of rank 9 for the test
        gripper's pinch of a ball (``tests/test_unseen_gripper.py``). Kept in, the constraint
        Jacobian is rank-deficient at every manipulation node, the multipliers are not
        determined, and IPOPT crawled at violations of 1e-6 with a dual infeasibility of 3e4.
        The human hands' rows have full rank (``test_contacts_after_closure_have_no_redundant_rows``)
        and are all kept. Soft contacts are not reduced (their spin rows depend on the
        object-fixed tangent, a variable without a value at the closure posture)."""
        c = self.closure
        theta, xi = ca.SX.sym("theta", self.model.nu), ca.SX.sym("xi", 6)
        qo = self.q_obj_start + rigid_body_null_space(ca.DM(self.q_obj_start)) @ xi
        q, rho, rho_o = self.model.Phi(theta), ca.DM(c["rho"]), ca.DM(c["rho_obj"])
        o_obj = ca.DM(self.nc, 3) if self.rows == 4 else ca.DM(self.nc, 0)
        held = self._contact_rows(q, qo, rho, rho_o, o_obj, held=True)
        aligned = self._alignment_rows(q, qo, rho, rho_o)
        n_held, n_aligned = held.shape[0], aligned.shape[0]
        if self.rows == 4:
            return list(range(n_held)), list(range(n_aligned))
        rows = ca.vertcat(held, aligned)
        jac = np.asarray(ca.Function("j", [theta, xi], [ca.jacobian(rows, ca.vertcat(theta, xi))])(c["theta"], np.zeros(6)))
        _, r, pivots = qr(jac.T, mode="economic", pivoting=True)
        diag = np.abs(np.diag(r))
        rank = int(np.sum(diag > 1e-8 * max(diag.max(initial=0.0), 1e-300)))
        keep = sorted(int(i) for i in pivots[:rank])
        return [i for i in keep if i < n_held], [i - n_held for i in keep if i >= n_held]

    def _clearance_rows(self, q, qo) -> tuple:
        """The digits' collision geometry kept out of the object (rows >= lower): spheres
        covering each primitive of every digit link (``clearance_spheres``: points on each
        phalanx axis at the phalanx radius, spaced so that an edge of the object between two
        of them enters by at most ``_CLEARANCE_DEPTH``) keep their radius from the solid
        (``clearance``, a smooth signed distance); the rows keep that much more, so nothing
        enters between them either. From the closure on, a contact digit's surface touches
        the object at its contact point, so the rows of a contact body may then go
        ``_CONTACT_DEPTH`` below zero (the returned lower bounds; while the hand reaches,
        ``_build`` raises theirs), and those of a box face that touches (a palm) that much below
        ``-BOX_COVER_BULGE``, the value where the object lies on the face."""
        contact_bodies = {self.model.body(c.body).index for c in self.scenario.contacts}
        # a box surface that touches (a palm's face) has spheres reaching BOX_COVER_BULGE beyond it
        box_bodies = {self.model.body(c.body).index for c, s in zip(self.scenario.contacts, self.surfaces)
                      if s.kind == "box"}
        rows, lower = [], []
        for b, link in self._digit_links():
            qb = q[12 * b.index:12 * b.index + 12]
            bulge = BOX_COVER_BULGE if b.index in contact_bodies else BOX_COVER_BULGE_AWAY
            touch = -bulge if b.index in box_bodies else 0.0  # the rows' value where the object touches
            for centre, radius in clearance_spheres(self.model, link, _CLEARANCE_DEPTH, bulge):
                rows.append(self.obj.clearance(qo, sphere_centre(qb, centre)) - radius)
                lower.append(touch - _CONTACT_DEPTH if b.index in contact_bodies else _CLEARANCE_DEPTH)
        return ca.vertcat(*rows), np.array(lower)

    def _digit_links(self) -> list:
        """(body, link) of every link of the description's digits, in body order (a body's
        own link first, then the links fixed to it)."""
        digit_links = {link for chain in self.description.digits.values() for link in chain}
        pm = self.model.pin_model
        out = []
        for b in self.model.bodies:
            fixed = [f.name for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint == b.pin_joint
                     and f.name != b.link]
            out += [(b, link) for link in [b.link, *fixed] if link in digit_links]
        return out

    def _edge_margins(self) -> list[float]:
        """Per contact: how far its point on the object keeps from the face's edges (m)."""
        out = []
        for c, spec in enumerate(self.scenario.contacts):
            margin = self.scenario.edge_margin
            if isinstance(self.obj, Box):
                k, _ = self.obj._face(self.faces[c])
                narrowest = min(h for j, h in enumerate(self.obj.half_extents) if j != k)
            elif isinstance(self.obj, Cylinder):
                narrowest = self.obj.half_length
            else:
                narrowest = np.inf
            if margin < 0 or margin >= narrowest:
                raise ValueError(f"scenario {self.scenario.source or self.scenario.name}: edge_margin {margin:g} m "
                                 f"leaves no room on face {self.faces[c]!r} of contacts[{c}] (half width "
                                 f"{narrowest:g} m)")
            out.append(float(margin))
        return out

    def _shared_bodies(self) -> dict[int, int]:
        """Contacts on a digit body that an earlier contact is on already: ``{c: first}``."""
        first, shared = {}, {}
        for c, spec in enumerate(self.scenario.contacts):
            if spec.body in first:
                shared[c] = first[spec.body]
            else:
                first[spec.body] = c
        return shared

    # ------------------------------------------------------------------ closure posture
    def _closure_posture(self) -> dict:
        """A kinematic grasp posture: joint angles, contact points (and the object position
        when the scenario says ``position = "auto"``) satisfying the closure constraints,
        with the finger joints as comfortable as possible (a small NLP). Solved twice: with
        the contact constraints alone, then from there with the digits' alignment and
        clearance at the closure and at the start posture (the start opens the digits of
        this posture, so it must clear the object too). The clearance rows enter first with
        slacks at an exact (l1) penalty, which finds a clear posture where one starting
        inside the object would stall (the palmar pinch), then without them."""
        posture = self._solve_closure(None, "contacts")
        for stage in ("alignment", "elastic", "clearance"):
            posture = self._solve_closure(posture, stage)
        return posture

    def _solve_closure(self, start: dict | None, stage: str) -> dict:
        sc, model = self.scenario, self.model
        full = start is not None
        prog = MathematicalProgram("closure posture")
        span = self.upper - self.lower
        scale = span.copy()  # of the comfort term: a mount's limits are no range of motion, but the
        if self.model.floating_base:  # hand's size and a radian scale its translations and turns
            scale[self.model.joints[0].dofs] = [0.1, 0.1, 0.1, 1.0, 1.0, 1.0]
        mid = (self.upper + self.lower) / 2
        ref = mid.copy()
        for name, deg in sc.task.get("arm_posture", {}).items():
            ref[self.joint_index(name)] = np.radians(deg)
        theta = prog.new_variables("theta", (model.nu,), self.lower + 0.02 * span, self.upper - 0.02 * span, ref)
        auto = isinstance(sc.object.get("position"), str)
        pos = prog.new_variables("position", (3,), -1.0, 1.0, 0.0) if auto else ca.DM(sc.object["position"])
        rho, rho_o = self._contact_point_variables(prog)
        q = self._phi(theta)
        qo = ca.vertcat(pos, ca.vec(ca.DM(self.obj_rotation)))
        self._closure_constraints(prog, q, qo, rho, rho_o, theta, geometry=stage)
        if stage in ("elastic", "clearance"):
            rows, _ = self._clearance_rows(self._phi(self._start_from(theta)), qo)
            if stage == "elastic":
                rows = rows + _elastic_slack(prog, rows.shape[0], "start")
            prog.add_constraint(rows, _CLEARANCE_DEPTH, np.inf, group="digit clearance", label="start posture")
        weights = np.where(self.arm, 0.3, 1.0)
        prog.add_cost(0.5 * ca.sumsqr(weights * (theta - ref) / scale), "comfort")
        prog.add_cost(0.5 * ca.sumsqr(self._off_centre(rho_o)), "contacts off their faces' centres")
        if full:
            prog.set_initial_guess(theta, start["theta"])
            prog.set_initial_guess(rho, start["rho"])
            prog.set_initial_guess(rho_o, start["rho_obj"])
            if auto:
                prog.set_initial_guess(pos, start["object_position"])
        elif auto:
            # a first guess for the object: between the contact areas of the reference posture
            q_mid = np.asarray(self._phi(ca.DM(ref))).ravel()
            centre = np.mean([np.asarray(self._digit(q_mid, c, np.zeros(3))[0]).ravel() for c in range(self.nc)],
                             axis=0)
            prog.set_initial_guess(pos, centre)
        result = prog.solve(options={"tol": 1e-10})
        if not result.success:
            raise RuntimeError(f"scenario {sc.name}: no kinematic closure posture found"
                               f"{'' if stage == 'contacts' else ' with the ' + stage + ' constraints'} ({result.status}); "
                               f"worst constraint: {result.violations()[0]}")
        return {"theta": result.value("theta"),
                "object_position": result.value("position") if auto else np.asarray(sc.object["position"], float),
                "rho": result.value("rho"), "rho_obj": result.value("rho_obj")}

    def _off_centre(self, rho_o):
        """Per contact, how far its object point is from the middle of its face (a box face's
        centre, a cylinder's mid-length), over the face's half widths: the kinematic closure
        prefers centred contacts, away from edges."""
        rows = []
        for c in range(self.nc):
            if isinstance(self.obj, Box):
                k, _ = self.obj._face(self.faces[c])
                rows += [rho_o[c, j] / self.obj.half_extents[j] for j in range(3) if j != k]
            elif isinstance(self.obj, Cylinder):
                rows.append(rho_o[c, 2] / self.obj.half_length)
        return ca.vertcat(*rows) if rows else ca.SX(0, 1)

    def _contact_point_variables(self, prog):
        """The contact points on the digits ``rho`` (in the body's directors, on its contact
        surface: on a cylinder of radius r ``rho_x^2 + rho_y^2 = r^2``, on a sphere
        ``|rho - c|^2 = r^2``, on a box face its plane, the "digit surface" rows) and on the
        object. On a box face the area is also kept within the face.

        The scenario's area ``lower <= rho <= upper`` (eq. 3.32) is kept for the axial
        coordinate and for radial bounds inside the radius. A radial bound at +-r or beyond
        (on a sphere: +-r about its centre, in every coordinate) is implied by the surface and
        is left out: at +-r it touches the surface, so where a contact point reaches it (the
        pulp's centre, y = -r) its gradient is parallel to the digit surface row's, the active constraints are linearly dependent and the
        multipliers of the two are not determined. With those bounds the four studies took
        2807 IPOPT iterations, without them 1869 (the lateral pinch's J4 1112 against 400;
        docs/chapter5_report.md)."""
        lo = np.array([c.rho_lower for c in self.scenario.contacts], float)
        hi = np.array([c.rho_upper for c in self.scenario.contacts], float)
        lo_var, hi_var = lo.copy(), hi.copy()
        guess = np.zeros((self.nc, 3))
        for c, surface in enumerate(self.surfaces):
            middle = (lo[c] + hi[c]) / 2
            guess[c] = surface.point_towards(middle)
            if surface.kind == "box":  # within the face; the plane row fixes the normal coefficient
                normal = np.abs(np.asarray(surface.axis)) > 0.5
                lo_var[c] = np.where(normal, -np.inf, np.maximum(lo[c], surface.lower))
                hi_var[c] = np.where(normal, np.inf, np.minimum(hi[c], surface.upper))
                if np.any(lo_var[c] > hi_var[c]):
                    raise ValueError(f"scenario {self.scenario.source or self.scenario.name}: contacts[{c}]'s area "
                                     f"[{lo[c]}, {hi[c]}] misses face {self.scenario.contacts[c].digit_face} of "
                                     f"{self.scenario.contacts[c].body!r} ({surface.lower} to {surface.upper})")
                guess[c] = surface.point_towards(np.clip(middle, surface.lower, surface.upper))
                continue
            implied = surface.radius * (1.0 - 1e-9)
            if surface.kind == "cylinder":
                lo_var[c, :2] = np.where(lo[c, :2] <= -implied, -np.inf, lo[c, :2])
                hi_var[c, :2] = np.where(hi[c, :2] >= implied, np.inf, hi[c, :2])
            else:
                centre = np.asarray(surface.centre)
                lo_var[c] = np.where(lo[c] <= centre - implied, -np.inf, lo[c])
                hi_var[c] = np.where(hi[c] >= centre + implied, np.inf, hi[c])
        rho = prog.new_variables("rho", (self.nc, 3), lo_var, hi_var, guess)
        rho_o = prog.new_variables("rho_obj", (self.nc, 3), -1.0, 1.0, 0.0)
        return rho, rho_o

    def _closure_constraints(self, prog, q, qo, rho, rho_o, theta, geometry: str = "clearance"):
        """Constraints at the closure node: contact points coincide and lie on both
        surfaces (3.9-3.11, 3.31-3.36), normal and tangential angles (4.39, 4.40),
        contact height (4.41), finger coupling (4.44); ``geometry``: "contacts" (these
        only), "alignment" (and the digits aligned with the object's normals), "elastic"
        (and the digits' clearance with slacks) or "clearance" (and the digits clear of
        the object)."""
        sc, obj = self.scenario, self.obj
        task = sc.task
        normals = []
        shared = self._shared_bodies() if geometry != "contacts" and isinstance(obj, Box) else {}
        for c in range(self.nc):
            x, n, _ = self._digit(q, c, rho[c, :].T)
            prog.add_constraint(x - obj.point(qo, rho_o[c, :].T), group="contact closure", label=f"contact {c}")
            if c in shared:
                # a second contact of a digit on a flat face, the digit aligned with the face at the
                # first: both lie on the digit's line of contact with the face. (On the cylinder and
                # on the face plane instead, the two surfaces would meet tangentially there, and
                # their rows' gradients would be parallel.)
                prog.add_constraint(rho[c, 0:2] - rho[shared[c], 0:2], group="digit surface",
                                    label=f"contact {c} on the line of contact {shared[c]}")
            else:
                prog.add_constraint(self.surfaces[c].surface_row(rho[c, :]), group="digit surface",
                                    label=f"contact {c}")
                prog.add_constraint(obj.surface_constraint(rho_o[c, :].T, self.faces[c]), group="object surface",
                                    label=f"contact {c}")
            prog.add_constraint(obj.surface_limits(rho_o[c, :].T, self.faces[c], self.edge_margins[c]), -np.inf, 0.0,
                                group="object surface limits", label=f"contact {c}")
            n_obj = obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])[:, 0]
            if "tangential_angle" in task:
                prog.add_constraint(ca.dot(n, n_obj) - np.cos(np.radians(task["tangential_angle"])), -np.inf, 0.0,
                                    group="tangential angle", label=f"contact {c}")
            normals.append(n)
        if geometry != "contacts":
            prog.add_constraint(self._alignment_rows(q, qo, rho, rho_o), group="contact alignment", label="closure")
        if geometry in ("elastic", "clearance"):
            rows, lower = self._clearance_rows(q, qo)
            if geometry == "elastic":
                rows = rows + _elastic_slack(prog, rows.shape[0], "closure")
            prog.add_constraint(rows, lower, np.inf, group="digit clearance", label="closure")
        if "normal_angle" in task:
            thumbs = [c for c, role in enumerate(self.contact_roles) if role == "thumb"]
            fingers = [c for c, role in enumerate(self.contact_roles) if role != "thumb"]
            for t in thumbs:
                for f in fingers:
                    prog.add_constraint(ca.dot(normals[t], normals[f]) - np.cos(np.radians(task["normal_angle"])),
                                        -np.inf, 0.0, group="normal angle", label=f"contacts {t}-{f}")
        if "contact_height" in task and self.scenario.object["shape"] == "cylinder":
            for i in range(self.nc):
                for j in range(i + 1, self.nc):
                    prog.add_constraint((rho_o[i, 2] - rho_o[j, 2]) ** 2 - task["contact_height"] ** 2, -np.inf, 0.0,
                                        group="contact height", label=f"contacts {i}-{j}")
        for pip, dip, ratio in self._coupled_pairs():
            prog.add_constraint(theta[dip] - ratio * theta[pip], group="finger coupling", label="closure")

    def _start_posture(self) -> np.ndarray:
        """The initial posture: the closure posture with the digits opened."""
        return np.asarray(self._start_from(ca.DM(self.closure["theta"])), float).ravel()

    def _start_from(self, theta):
        """The start posture of a closure posture ``theta`` (numbers or SX): its arm joints,
        the digits opened to the scenario's ``[start]`` angles (default: the hand
        description's rest posture), the couplings (DIP = 2/3 PIP, eq. 4.44)."""
        rest = self.description.rest
        values = [theta[i] if self.arm[i] else rest[name] for i, name in enumerate(self.joint_names)]
        if "approach" in self.scenario.task:  # a mount's translations (world axes): a reach to the grasp
            first = self.model.joints[0].dofs.start
            for axis, offset in enumerate(self.scenario.task["approach"]):
                values[first + axis] = values[first + axis] + float(offset)
        for name, deg in self.scenario.start.items():
            values[self.joint_index(name)] = float(np.radians(deg))
        for pip, dip, ratio in self._coupled_pairs():
            values[dip] = ratio * values[pip]
        return ca.vertcat(*values)

    # ------------------------------------------------------------------ the program
    def _node_functions(self) -> dict[str, ca.Function]:
        """The per-node residuals as SX functions, built once and called at every node
        (their derivatives are generated once, too)."""
        model, obj, nu, nc = self.model, self.obj, self.model.nu, self.nc
        th = ca.SX.sym("theta", nu)
        q_p, q, q_n = ca.SX.sym("q_prev", model.nq), ca.SX.sym("q", model.nq), ca.SX.sym("q_next", model.nq)
        tau = ca.SX.sym("tau", nu)
        h_p, h = ca.SX.sym("dt_prev"), ca.SX.sym("dt")
        lam = ca.SX.sym("lam", self.n_lam)
        rho, rho_o = ca.SX.sym("rho", nc, 3), ca.SX.sym("rho_obj", nc, 3)
        o_obj = ca.SX.sym("o_obj", nc, 3) if self.rows == 4 else ca.SX(nc, 0)
        qo_p, qo, qo_n = ca.SX.sym("qo_prev", 12), ca.SX.sym("qo", 12), ca.SX.sym("qo_next", 12)
        mass, mu, gamma = ca.SX.sym("mass"), ca.SX.sym("friction"), ca.SX.sym("torsional_friction")
        om = self.obj_mech
        q_th = model.Phi(th)
        phi = ca.Function("phi", [th], [q_th, ca.jacobian(q_th, th)])
        P = ca.SX.sym("P", model.nq, nu)
        none = ca.SX(0, 1)
        g = self._contact_rows(q, qo, rho, rho_o, o_obj)
        gq, go = ca.jacobian(g, q), ca.jacobian(g, qo)
        hand_force = P.T @ (gq.T @ lam)
        obj_force = rigid_body_null_space(qo).T @ (go.T @ lam)
        h_avg = (h_p + h) / 2
        # The reduced DEL residual (eq. 4.31) with P = dPhi/dtheta; the midpoint discrete
        # Lagrangian's gradients are written out (constant M, gravity potential linear in q),
        # and P^T Bt = I turns the discrete forces into torques. The torques are node values,
        # linear in time between nodes, and the discrete forces the trapezoidal rule's
        # (eq. 4.30 with f^-_n = h_n / 2 tau_n, f^+_n = h_n / 2 tau_n+1): node n sees
        # (h_n-1 + h_n) / 2 tau_n, so every node torque is fixed by the motion. With one torque
        # per interval and the symmetric split, node n saw (tau_n-1 + tau_n) / 2, and the
        # alternating sequence tau_n = (-1)^n c was invisible to the DEL but felt by a hand.
        M = ca.DM(model.M)
        grad_v = ca.DM(self._potential_gradient())
        d2 = M @ (q - q_p) / h_p - h_p / 2 * grad_v  # D2 Ld(q_prev, q)
        d1 = -(M @ (q_n - q)) / h - h / 2 * grad_v  # D1 Ld(q, q_next)
        del_free = P.T @ (d2 + d1) + h_avg * tau
        initial = P.T @ (-(M @ (q_n - q)) / h - h / 2 * grad_v) + h / 2 * tau  # p_0 = 0 (rest)
        final = P.T @ (M @ (q - q_p) / h - h / 2 * grad_v) + h / 2 * tau  # p_N = 0 (rest)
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
            lc = lam[self.rows * c:self.rows * c + self.rows]
            force = lc[0:3]
            n_obj = obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])[:, 0]
            n_norm2 = ca.sumsqr(n_obj)  # 1 on the surface; kept exact off it during iterations
            fnc = ca.dot(n_obj, force) / ca.sqrt(n_norm2)
            ft2 = ca.sumsqr(ca.cross(n_obj, force)) / n_norm2
            fn.append(fnc)
            # Coulomb cone (eq. 3.17) squared, mu^2 f_n^2 - |f_t|^2 >= EPS^2 (with f_n <= 0): the
            # small margin keeps the forces off the apex, where the constraint gradient vanishes.
            cone.append(mu**2 * fnc**2 - ft2 - _CONE_EPS**2)
            if self.rows == 4:  # torsional friction (eq. 3.20 as rebuilt): |m_n| <= gamma (-f_n)
                # in N^2 like the cone: f_n^2 - (m_n / gamma)^2 >= EPS^2. Written as gamma^2 f_n^2 -
                # m_n^2, its gradient was gamma^2 = 4e-6 times the cone's, and Newton steps could not
                # close a 1e-9 violation of it near the apex (tip_pinch_soft J3)
                tors.append(fnc**2 - (lc[3] / gamma) ** 2 - _CONE_EPS**2)
        f["forces"] = ca.Function("forces", [qo, lam, rho_o, mu, gamma],
                                  [ca.vertcat(*fn), ca.vertcat(*cone), ca.vertcat(*tors) if tors else ca.SX(0, 1)])
        gaps, points = [], []
        q_ini = ca.DM(self.q_obj_start)
        for c in range(nc):
            x, _, _ = self._digit(q, c, rho[c, :].T)
            # boxes: a smooth clearance from the whole solid (a face's plane alone is not enough);
            # cylinders and spheres: the signed distance to the curved surface
            gaps.append(obj.clearance(q_ini, x) if isinstance(obj, Box) else obj.gap(q_ini, x, self.faces[c]))
            points.append(x)
        f["gap"] = ca.Function("gap", [q, rho], [ca.vertcat(*gaps)])
        clear, self.clearance_lower = self._clearance_rows(q, qo)
        f["clearance"] = ca.Function("clearance", [q, qo], [clear])
        f["alignment"] = ca.Function("alignment", [q, qo, rho, rho_o], [self._alignment_rows(q, qo, rho, rho_o)])
        f["centroid"] = ca.Function("centroid", [q, rho], [sum(points) / nc])
        f["points"] = ca.Function("points", [q, rho], [ca.vertcat(*points)])
        return f

    def _node_calls(self, F: dict[str, ca.Function]) -> dict[str, ca.Function]:
        """The node functions of the joint angles that the program keeps as calls: the
        hand's DEL residuals (with ``q = Phi(theta)``, ``P = dPhi/dtheta`` inside), contact,
        gap and digit clearance rows. Their derivatives are formed once for all nodes."""
        nu = self.model.nu
        th_p, th, th_n = (ca.SX.sym(s, nu) for s in ("theta_prev", "theta", "theta_next"))
        (q_p, _), (q, P), (q_n, _) = (F["phi"](t) for t in (th_p, th, th_n))
        tau = ca.SX.sym("tau", nu)
        h_p, h = ca.SX.sym("dt_prev"), ca.SX.sym("dt")
        lam = ca.SX.sym("lam", self.n_lam)
        rho, rho_o = ca.SX.sym("rho", self.nc, 3), ca.SX.sym("rho_obj", self.nc, 3)
        step = ca.SX.sym("landing_step")  # m: the landing rows in its units
        o_obj = ca.SX.sym("o_obj", self.nc, 3) if self.rows == 4 else ca.SX(self.nc, 0)
        qo = ca.SX.sym("qo", 12)
        contact = (lam, rho, rho_o, o_obj, qo)
        # the rows that hold the object after closure, without dependent ones (none but for
        # planar or overconstrained hands: then a largest independent set)
        keep_contact, keep_alignment = self._independent_held_rows()
        held_rows = self._contact_rows(q, qo, rho, rho_o, o_obj, held=True)
        aligned_rows = F["alignment"](q, qo, rho, rho_o)
        if len(keep_contact) < held_rows.shape[0]:
            held_rows = held_rows[keep_contact]
        if len(keep_alignment) < aligned_rows.shape[0]:
            aligned_rows = aligned_rows[keep_alignment]
        # passive joint damping, per unit time of the node (the DEL rows are divided by it); at
        # the ends half a node, the hand at rest before the start and after the end
        D = ca.DM(self.damping)
        damp = D * damping_velocity(th_p, th, th_n, h_p, h)
        damp_start = 0.5 * D * damping_velocity(th, th, th_n, h, h)
        damp_end = 0.5 * D * damping_velocity(th_p, th, th, h, h)
        return {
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
                                   [_per_contact_sumsqr((F["points"](q, rho) - F["points"](q_p, rho)) / step, self.nc)]),
            "clearance": ca.Function("hand_clearance", [th, qo], [F["clearance"](q, qo)]),
            "alignment": ca.Function("hand_alignment", [th, qo, rho, rho_o], [aligned_rows]),
        }

    def _build(self) -> None:
        sc, model = self.scenario, self.model
        nk, nm, N, nc, nu = self.nk, self.nm, self.N, self.nc, model.nu
        k = nk
        prog = self.program = MathematicalProgram(sc.name)
        lo_t = np.tile(self.lower, (N + 1, 1))
        hi_t = np.tile(self.upper, (N + 1, 1))
        lo_t[0] = hi_t[0] = self.theta_start
        theta = self._joint_angles(prog, lo_t, hi_t)
        # the torque, duration and final object bounds and the parameters below: _pose_numbers
        tau = prog.new_variables("tau", (N + 1, nu))
        T = prog.new_variables("T", (2,))
        q_obj = prog.new_variables("q_obj", (nm, 12))
        lam_lo, lam_hi = np.full((nm + 1, self.n_lam), -50.0), np.full((nm + 1, self.n_lam), 50.0)
        lam_lo[0] = lam_hi[0] = 0.0  # node k: the contacts close at zero force
        lam = prog.new_variables("lam", (nm + 1, self.n_lam), lam_lo, lam_hi)
        rho, rho_o = self._contact_point_variables(prog)
        o_obj = prog.new_variables("o_obj", (nc, 3), -1.5, 1.5) if self.rows == 4 else ca.SX(nc, 0)
        self.objective_names = objectives.names()  # the weights' order, as registered when built
        self._per_node = [objectives.get(name).per_node for name in self.objective_names]
        weights = prog.new_parameters("weights", (len(self.objective_names),), objectives.weights("J0"))
        self.smoothing = prog.new_parameters("smoothing", (2,), [0.0, 0.0])
        numbers = self._numbers()
        self.numbers = prog.new_parameters("scenario numbers", (sum(v.size for v in numbers.values()),))
        par, at = {}, 0  # the parameters by name, in the order of _numbers
        for name, value in numbers.items():
            par[name] = self.numbers[at:at + value.size]
            at += value.size
        mass, mu, gamma = par["object mass"], par["friction"], par["torsional friction"]
        self.vars = {"theta": theta, "tau": tau, "T": T, "q_obj": q_obj, "lam": lam, "rho": rho, "rho_obj": rho_o}
        if self.rows == 4:
            self.vars["o_obj"] = o_obj
        self.weights = weights
        F = self.functions = self._node_functions()

        dtk, dtm = T[0] / nk, T[1] / nm

        def dt(n):  # interval n: between nodes n and n+1
            return dtk if n < k else dtm

        def th(n):
            return theta[n, :].T

        # q_n = Phi(theta_n) for the expressions below; the hand's DEL rows and the contact and
        # gap rows are kept as calls of node functions of the joint angles (``_node_calls``)
        qs = [F["phi"](th(n))[0] for n in range(N + 1)]
        E = self._node_calls(F)

        def add_call(fn, lb=0.0, ub=0.0, *, args, group, label):
            if self.keep_calls:
                prog.add_constraint(fn, lb, ub, group=group, label=label, args=args)
            else:  # inlined into the one SX graph (for comparison, ``dmocc bench derivatives``)
                prog.add_constraint(fn(*args), lb, ub, group=group, label=label)

        def tq(n):
            return tau[n, :].T

        q_ini = ca.DM(self.q_obj_start)

        def qo(n):
            return q_ini if n <= k else q_obj[n - k - 1, :].T

        def lm(n):
            return lam[n - k, :].T

        # --- hand: initial momentum, DEL at every node, final momentum (rest to rest)
        add_call(E["initial"], args=(th(0), th(1), tq(0), dt(0)), group="initial momentum hand", label="node 0")
        for n in range(1, N):
            if n <= k:  # the contacts close at zero force: no contact force at the closure node
                add_call(E["del_free"], args=(th(n - 1), th(n), th(n + 1), tq(n), dt(n - 1), dt(n)),
                         group="DEL hand", label=f"node {n}")
            else:
                add_call(E["del_contact"], args=(th(n - 1), th(n), th(n + 1), tq(n), dt(n - 1), dt(n),
                                                 lm(n), rho, rho_o, o_obj, qo(n)),
                         group="DEL hand", label=f"node {n}")
        add_call(E["final"], args=(th(N - 1), th(N), tq(N), dtm, lm(N), rho, rho_o, o_obj, qo(N)),
                 group="final momentum hand", label=f"node {N}")

        # --- object: fixed until closure (eq. 4.43). The contacts close at zero force (lam_k = 0):
        # the digits arrive at the object without an impact and their forces grow from zero, while
        # the support carries the object over the first S manipulation steps (q_k..q_k+S fixed).
        # From node k+S on it moves under gravity and the contact forces only, starting at rest.
        # (With the contact impulse at node k, the digits struck the object: the hand's velocity
        # reversed in one step, and the object turned by the step bound in its first step.)
        S = self.support
        for n in range(k + S, N):
            prog.add_constraint(F["obj_del"](qo(n - 1), qo(n), qo(n + 1), dtm, qs[n], lm(n), rho, rho_o, o_obj, mass),
                                group="DEL object", label=f"node {n}")
        prog.add_constraint(F["obj_final"](qo(N - 1), qo(N), dtm, qs[N], lm(N), rho, rho_o, o_obj, mass),
                            group="final momentum object", label=f"node {N}")
        for n in range(k + S + 1, N + 1):
            prog.add_constraint(internal_constraints(qo(n)), group="object internal", label=f"node {n}")

        # --- the load moves from the support to the digits while the support holds the object, as
        # a smooth transfer: its reaction R_n = -(sum of the contact forces) + m g goes from the whole
        # weight at node k (and before) to zero at node k+S (the object's own equation holds there)
        # and after, each component of R_n+1 - 2 R_n + R_n-1 within +-6 W / S^2 (an S-shaped transfer
        # needs 4 W / S^2).
        # Without it the digits took half the weight in the step of lift-off, and the forearm's
        # torque stepped with it (oscillation 0.34-0.41 of its range, tip pinch J2).
        # Per component (the bounds: _pose_numbers): linear rows, which IPOPT takes in its stride
        # (as one norm row per node, J0 took 360 iterations, not 81).
        weight_vec = -mass * ca.DM(model.gravity)
        reaction = ([weight_vec] + [-(sum(lm(n)[self.rows * c:self.rows * c + 3] for c in range(nc)))
                                    + weight_vec for n in range(k, k + S)] + [ca.DM.zeros(3)] * 2)
        for j in range(1, S + 2):
            prog.add_constraint(reaction[j + 1] - 2 * reaction[j] + reaction[j - 1], group="load transfer",
                                label=f"node {k + j - 1}")

        # --- contacts: closed from node k on; forces push and stay in the friction cones
        self._closure_constraints(prog, qs[k], q_ini, rho, rho_o, th(k))
        normal_forces = []
        for n in range(k + 1, N + 1):
            add_call(E["contact"], args=(th(n), qo(n), rho, rho_o, o_obj), group="contact", label=f"node {n}")
            fn, cone, tors = F["forces"](qo(n), lm(n), rho_o, mu, gamma)
            normal_forces.append(fn)
            prog.add_constraint(fn, -np.inf, 0.0, group="normal force", label=f"node {n}")
            prog.add_constraint(cone, 0.0, np.inf, group="friction cone", label=f"node {n}")
            if self.rows == 4:
                prog.add_constraint(tors, 0.0, np.inf, group="torsional friction", label=f"node {n}")
            # the digits neither enter the object nor tilt into it about their contact points
            # (the closure node's rows are in _closure_constraints)
            add_call(E["clearance"], self.clearance_lower, np.inf, args=(th(n), qo(n)), group="digit clearance",
                     label=f"node {n}")
            add_call(E["alignment"], args=(th(n), qo(n), rho, rho_o), group="contact alignment", label=f"node {n}")
        if self.rows == 4:
            q_k = qs[k]
            for c in range(nc):
                _, _, qb = self._digit(q_k, c, rho[c, :].T)
                n_obj = self.obj.contact_frame(q_ini, rho_o[c, :].T, self.faces[c])[:, 0]
                o_world = ca.DM(self.obj_rotation) @ o_obj[c, :].T
                prog.add_constraint(o_world - ca.cross(qb[9:12], n_obj), group="soft contact frame",
                                    label=f"contact {c}")

        # --- reaching: no penetration of the contact points (gap >= 0) nor of the phalanges
        # (digit clearance >= 0), finger coupling
        for n in range(1, k):
            add_call(E["gap"], 0.0, np.inf, args=(th(n), rho), group="gap", label=f"node {n}")
            # every row clear by _CLEARANCE_DEPTH; the contact digits by 0 over the landing steps,
            # where their contact points come within landing_step of the object
            landing = n >= k - sc.landing_steps
            touch = self.clearance_lower + _CONTACT_DEPTH  # on the contact bodies' rows (lower < 0)
            lower = np.where(self.clearance_lower < 0, touch if landing else touch + _CLEARANCE_DEPTH,
                             self.clearance_lower)
            add_call(E["clearance"], lower, np.inf, args=(th(n), q_ini), group="digit clearance", label=f"node {n}")
        # from node 1: node 0 is the prescribed start posture (coupled by _start_posture), and a
        # row on fixed variables only is a zero row of the Jacobian IPOPT sees, which makes its
        # KKT matrices singular (tip_pinch_soft J0: the smallest singular value, 1.6e-13)
        event_ramps(self, prog, theta, qo)
        # the digits land on the object: over the last landing_steps reaching steps each contact
        # point moves at most j * landing_step in the j-th step before closure (a deceleration of
        # at most landing_step per step^2 onto the object, instead of a stop within one step while
        # the support holds the object); in units of landing_step, so that the solver's tolerance
        # is small against the bound
        for j in range(1, min(sc.landing_steps, k) + 1):
            add_call(E["landing"], -np.inf, float(j) ** 2, args=(th(k - j), th(k - j + 1), rho, sc.landing_step),
                     group="landing", label=f"step {k - j}")
        for n in (n for n in range(1, k) if n not in self.synergy_nodes):  # (the synergies couple theirs)
            for pip, dip, ratio in self._coupled_pairs():
                prog.add_constraint(theta[n, dip] - ratio * theta[n, pip], group="finger coupling",
                                    label=f"node {n}")
        task_constraints(self, prog, qo(N), par["turn"])

        # --- resolved motion: at most max_step_rotation per time step, for every joint and the
        # object. In the midpoint rule on directors a step that turns a body by alpha carries
        # the momentum sin(alpha) / h, like a step of pi - alpha: large steps are aliases the
        # optimiser can use (joint steps of 53-160 deg at the thesis' grid without this bound).
        step = np.radians(sc.max_step_rotation)
        for n in range(N):
            prog.add_constraint(theta[n + 1, :].T - theta[n, :].T, -step, step, group="joint step",
                                label=f"step {n}")
        for n in range(k + S, N):  # trace(R_n^T R_n+1) = 1 + 2 cos(alpha)
            a, b = qo(n), qo(n + 1)
            prog.add_constraint(ca.dot(a[3:12], b[3:12]) - (1.0 + 2.0 * np.cos(step)), 0.0, np.inf,
                                group="object step", label=f"step {n}")

        # and at most max_step_acceleration change of those rotations from one step to the next
        # (for the object: the rotation between its consecutive body-frame steps,
        # trace((R_n-1^T R_n)^T R_n^T R_n+1) = 1 + 2 cos(beta))
        # (the motion starts and ends at rest: the first and the last step count as changes)
        accel = np.radians(sc.max_step_acceleration)
        for n in range(N + 1):
            change = (theta[min(n + 1, N), :] - theta[n, :] - (theta[n, :] - theta[max(n - 1, 0), :])).T
            prog.add_constraint(change, -accel, accel, group="joint acceleration", label=f"node {n}")
        # and the joints' acceleration changes by at most max_step_jerk per step (third differences,
        # the rest before and after counted): a cubic spline through the nodes, which is what the
        # audit's inverse dynamics reads, follows a motion whose jerk steps; it cannot follow an
        # acceleration that reverses within one step (the thumb at closure, RNEA 11-13 % off)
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

        # --- the objectives (J0-J4, eq. 4.46-4.50, and any registered ones), weighted by parameters
        terms = objectives.Terms(theta=theta, tau=tau, dt=dt, nk=k, N=N, contact_centroid=F["centroid"](qs[k], rho),
                                 object_start=q_ini, normal_forces=normal_forces, arm=self.arm,
                                 forearm=self.forearm, lower=self.lower, upper=self.upper)
        names = self.objective_names
        exprs = {name: objectives.get(name).expression(terms) for name in names}
        prog.add_cost(weights[0] * exprs[names[0]], names[0])
        # smoothing (a small term in every objective; the thesis' objectives leave the motion
        # between the nodes free): the torque rate of every joint relative to its torque scale,
        # and the contact forces' rate relative to the object's weight (spin moments: weight x
        # torsional friction), so that the forces rise while the support holds the object
        # instead of at once. Each part is scaled by its value at the start (``solve``).
        scale = par["torque scale"].T
        rate_tau = 0
        for n in range(N):
            rate_tau += 0.5 * ca.sumsqr((tau[n + 1, :] - tau[n, :]) / scale) / dt(n)
        # the torques' second differences (their grid-scale curvature, which the audit's torque
        # oscillation measures) weigh ``curvature_weight`` times the rate, and the start torque is drawn to
        # gravity's at the start posture (the hand held still before t = 0; with damping a start
        # torque off it sets the joints moving within I / D, faster than any step). The second
        # differences stay within each phase: at the closure node the contact forces start to
        # load the digits, so the torques turn there (a kink a hand makes), and the steps change
        # length there (T_k / N_k to T_m / N_m, where a torque of constant slope has a second
        # difference). Across it, refinement sharpened that kink at a growing cost (f^2 weight,
        # steps 1 / f): the lateral pinch's J3 rose by 6.9 % and 6.4 % from 30 to 60 to 120
        # nodes; within the phases by 4.6 % and 4.1 %.
        for n in (*range(1, k), *range(k + 1, N)):
            rate_tau += sc.curvature_weight * 0.5 * ca.sumsqr((tau[n + 1, :] - 2 * tau[n, :] + tau[n - 1, :]) / scale) / dt(n)
        g_start = pin.computeGeneralizedGravity(model.pin_model, model.pin_model.createData(), self.theta_start)
        rate_tau += sc.start_weight * 0.5 * ca.sumsqr((tau[0, :] - g_start.reshape(1, -1)) / scale) / dt(0)
        weight = mass * float(np.linalg.norm(model.gravity))
        lam_scale = ca.repmat(ca.horzcat(*([weight] * 3 + [weight * gamma] * (self.rows - 3))), 1, nc)
        rate_lam = 0
        for j in range(nm):
            rate_lam += 0.5 * ca.sumsqr((lam[j + 1, :] - lam[j, :]) / lam_scale) / dtm
        prog.add_cost(self.smoothing[0] * rate_tau + self.smoothing[1] * rate_lam, "smoothing")
        for i, name in enumerate(names[1:], start=1):
            prog.add_cost(weights[i] * exprs[name], name)
        x_all, p_all = prog.decision_symbols(), prog.parameter_symbols()
        self.objective_function = ca.Function("objectives", [x_all, p_all],
                                              [ca.vertcat(*(exprs[name] for name in names[1:]))])
        self.smoothing_function = ca.Function("smoothing", [x_all, p_all], [ca.vertcat(rate_tau, rate_lam)])
        self._pose_numbers()

    def _potential_gradient(self) -> np.ndarray:
        """Gradient of the gravity potential in director coordinates (constant)."""
        grad = np.zeros(self.model.nq)
        for b in self.model.bodies:
            grad[12 * b.index:12 * b.index + 3] = -b.mass * self.model.gravity
        return grad

    # ------------------------------------------------------------------ the numbers a study varies
    def _numbers(self) -> dict[str, np.ndarray]:
        """The scenario's numbers that enter the program's expressions, by name: parameters
        of the program (``numbers``), so that one built problem, and one set of compiled
        kernels, serves every value of them (``update``; the kernels' digests do not change).
        The object's mass scales its unit-mass mechanics and the load transfer; the torque
        scale (``_torque_scale``) follows the torque bounds and the task."""
        sc = self.scenario
        return {"friction": np.array([sc.friction]), "torsional friction": np.array([sc.torsional_friction]),
                "object mass": np.array([self.obj.mass]), "torque scale": np.asarray(self.torque_scale, float),
                "turn": turn_target(self)}

    def _pose_numbers(self) -> None:
        """Set the parameters ``numbers`` and the bounds that follow the scenario's numbers:
        torques (``torque_bounds``), phase durations (``duration_bounds``, the guess
        ``duration_initial``), the final object position (``[task]``: lift, move), the object
        on its support (nodes k+1..k+S) and the load transfer (the object's weight)."""
        prog, sc, N, nm = self.program, self.scenario, self.N, self.nm
        prog.set_parameter(self.numbers, np.concatenate(list(self._numbers().values())))
        tmax = np.tile(self.torque_bounds, (N + 1, 1))
        prog.set_bounds(self.vars["tau"], -tmax, tmax)
        prog.set_bounds(self.vars["T"], sc.duration_bounds[0], sc.duration_bounds[1])
        prog.set_initial_guess(self.vars["T"], sc.duration_initial)
        qo_lo, qo_hi = np.full((nm, 12), -3.0), np.full((nm, 12), 3.0)
        lo_final, hi_final = final_object_bounds(self)
        if np.any(np.asarray(lo_final) > np.asarray(hi_final)) or np.any(np.abs(lo_final) > 3.0):
            raise ValueError(f"scenario {sc.name}: the [task] asks for a final object position outside +-3 m")
        qo_lo[-1, :3], qo_hi[-1, :3] = lo_final, hi_final
        qo_lo[:self.support] = qo_hi[:self.support] = self.q_obj_start  # nodes k+1..k+S: on its support
        prog.set_bounds(self.vars["q_obj"], qo_lo, qo_hi)
        bound = 6.0 * self.obj.mass * np.linalg.norm(self.model.gravity) / self.support**2  # 6 W / S^2
        prog.set_constraint_bounds("load transfer", -bound, bound)

    def update(self, scenario: Scenario) -> None:
        """Pose this built problem for ``scenario``, which differs from the built one in
        the numbers a study varies only (``Scenario.structure``: friction, torsional friction,
        object mass, torque bounds, duration bounds, lift, move and turn targets): the same
        problem as ``GraspProblem(scenario)`` without building or compiling it again."""
        if scenario.structure != self.scenario.structure:
            differ = sorted(set(scenario.structure_items()) ^ set(self.scenario.structure_items()))
            raise ValueError(f"update: scenario {scenario.source or scenario.name} differs from the built "
                             f"{self.scenario.source or self.scenario.name} in more than its numbers: "
                             f"{sorted({key for key, _ in differ})}")
        self.scenario = scenario
        self.obj = object_from_spec(scenario.object)
        self.torque_bounds = joint_torque_bounds(scenario, self.description, self.joint_names)
        self.torque_scale = self._torque_scale()
        self._pose_numbers()

    # ------------------------------------------------------------------ initial guess
    def _synergy_mask(self) -> np.ndarray:
        """(N+1, nu) bool: the joint angles the synergy amplitudes set (the fingers at the
        synergy nodes); all False without synergies."""
        mask = np.zeros((self.N + 1, self.model.nu), bool)
        if self.synergy_basis is not None:
            mask[np.ix_(self.synergy_nodes, ~self.arm)] = True
        return mask

    def _joint_angles(self, prog, lower: np.ndarray, upper: np.ndarray):
        """The joint angles ``theta`` (N+1, nu) of the program: a variable block, or with
        synergies the free entries (block "theta", the others in node order) and, at the synergy
        nodes, ``theta_start + B_z z_n`` of the amplitudes (block "synergy amplitudes", one row
        per synergy node), their joint limits as constraints. The program then has
        ``(nu - 6 - n_z)`` fewer variables per synergy node (the wrist's 6 stay)."""
        mask = self._synergy_mask()
        if not mask.any():
            return prog.new_variables("theta", (self.N + 1, self.model.nu), lower, upper)
        free = prog.new_variables("theta", (int((~mask).sum()),), lower[~mask], upper[~mask])
        n_z = self.synergy_basis.shape[1]
        z = prog.new_variables("synergy amplitudes", (len(self.synergy_nodes), n_z))
        fingers = np.where(~self.arm)[0]
        basis = ca.DM(self.synergy_basis[fingers])
        theta = ca.SX(self.N + 1, self.model.nu)
        at = 0
        for n in range(self.N + 1):
            for j in range(self.model.nu):
                if not mask[n, j]:
                    theta[n, j] = free[at]
                    at += 1
        for i, n in enumerate(self.synergy_nodes):
            row = ca.DM(self.theta_start[fingers]) + basis @ z[i, :].T
            for c, j in enumerate(fingers):
                theta[n, j] = row[c]
            prog.add_constraint(row, lower[n, fingers], upper[n, fingers], group="joint limits (synergies)",
                                label=f"node {n}")
        return theta

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The program's flat vector of named values (a guess or a solution; missing names from
        the program's stored guess). With synergies, full joint angles ``theta`` (N+1, nu) are
        split into the free entries and the amplitudes that fit the synergy nodes' finger angles
        best (least squares; exactly, for angles of the synergy subspace)."""
        mask = self._synergy_mask()
        if not mask.any() or "theta" not in values or np.shape(values["theta"]) != mask.shape:
            return self.program.pack(values)
        theta = np.asarray(values["theta"], float)
        fingers = np.where(~self.arm)[0]
        amplitudes = np.linalg.lstsq(self.synergy_basis[fingers],
                                     (theta[self.synergy_nodes][:, fingers] - self.theta_start[fingers]).T, rcond=None)[0]
        return self.program.pack({**values, "theta": theta[~mask], "synergy amplitudes": amplitudes.T})

    def full_values(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The solution's named values with ``theta`` as the full (N+1, nu) joint angles (with
        synergies: the free entries and the synergy nodes' ``theta_start + B_z z_n``)."""
        mask = self._synergy_mask()
        if not mask.any():
            return dict(values)
        theta = np.empty(mask.shape)
        theta[~mask] = np.ravel(values["theta"])
        fingers = np.where(~self.arm)[0]
        z = np.asarray(values["synergy amplitudes"], float).reshape(len(self.synergy_nodes), -1)
        theta[np.ix_(self.synergy_nodes, fingers)] = self.theta_start[fingers] + z @ self.synergy_basis[fingers].T
        return {**values, "theta": theta}

    def default_initial_guess(self) -> dict[str, np.ndarray]:
        """The kinematic guess the solves start from (:func:`dmocc.initial_guess.kinematic_guess`)."""
        return kinematic_guess(self)

    # ------------------------------------------------------------------ solving
    def solve(self, objective: str = "J0", initial_guess=None, solver: str = "ipopt",
              options: dict | None = None, verbose: bool = False, progress: bool = False, scaling=None):
        """Solve for ``objective`` (a name of ``objective_names``, J0-J4 and any objective
        registered when the problem was built, or a weight vector over them) from the default
        initial guess or a previous :class:`GraspSolution`.

        Each term of the cost is scaled by its value at the start, unless ``scaling`` is a
        solution of the same objective on another grid of this scenario (``dmocc.refine``):
        then its weights are used, so that both grids minimise the same weighted sum
        (:meth:`_scaling_of`).

        With IPOPT the settings depend on the start (:mod:`dmocc.solve_strategy`: ``_FROM_GUESS``,
        ``_FROM_SOLUTION``), and
        a first attempt that fails within ``_FIRST_MAX_ITER`` (600) iterations is repeated once
        from the same start with the start's other settings (``_FROM_GUESS_RETRY``,
        ``_FROM_SOLUTION_RETRY``); the solution's iterations and time count both, its status
        names both. A successful solution of the same objective and scenario is restarted from
        its multipliers first (``_FROM_OPTIMUM``, at most 150 iterations). ``options`` go on
        top of these; a ``max_iter`` among them means a single attempt (the restart, if there
        is one). ``verbose`` prints IPOPT's log, ``progress`` a live status line per attempt on
        stderr (:meth:`MathematicalProgram.solve`).

        A solve sets the program's parameters ``weights`` and ``smoothing`` to this objective's
        scaled weights; they stay set until the next solve (the solution records them in
        ``multipliers``)."""
        return solve(self, objective, initial_guess, solver, options, verbose, progress, scaling)

    def evaluate_objectives(self, x: np.ndarray) -> dict[str, float]:
        """The objectives' values (unweighted; J0 is 1) at a flat variable vector."""
        vals = np.asarray(self.objective_function(x, self.program.parameter_values())).ravel()
        first, *rest = self.objective_names
        return {first: 1.0, **{name: float(v) for name, v in zip(rest, vals)}}

    def quality_at_closure(self, solution) -> dict[str, float]:
        """Grasp quality of a solution at the closure node (:func:`dmocc.closure_quality.quality_at_closure`)."""
        return quality_at_closure(self, solution)

    def normal_force_bound(self) -> float:
        """The least J3 (eq. 4.49) that any solution can have: a lower bound from the object's
        discrete momentum balance and the friction cones, whatever the trajectory and the
        phase durations.

        Summed over the nodes ``k+S..N`` where the object is free (``S`` support steps), its DEL
        equations telescope (it is at rest between ``k+S-1`` and ``k+S`` and at ``N``) to
        ``sum_n c_n F_n = -m g (N_m - S + 1/2)``, where ``F_n`` is the total contact force on the
        object at node ``n`` and ``c_n`` the impulse weights (1 up to ``N - 1``, 1/2 at ``N``).
        Each contact force in its cone is at most ``sqrt(1 + mu^2) |f_n|`` long, so ``sum_c
        f_nc^2 >= |F_n|^2 / (n_c (1 + mu^2))``, and by Cauchy-Schwarz ``sum_n |F_n|^2 >= (m g
        (N_m - S + 1/2))^2 / sum_n c_n^2`` with ``sum_n c_n^2 = N_m - S + 1/4``. Hence ``J3 >=
        (m g (N_m - S + 1/2))^2 / (2 n_c (1 + mu^2) (N_m - S + 1/4))``: the normal forces of the
        lightest possible lift, all contacts on their cones and the weight shared evenly over
        contacts and nodes (the forces while the support holds the object only add to J3)."""
        weight = self.obj.mass * float(np.linalg.norm(self.model.gravity))
        mu = self.scenario.friction
        free = self.nm - self.support  # N_m - 1 in the derivation above with one support step
        return (weight * (free + 0.5)) ** 2 / (2.0 * self.nc * (1.0 + mu**2) * (free + 0.25))

    def problem_size(self) -> dict:
        """Variables, equality and inequality constraints (as in thesis table 5.1)."""
        lbg = np.concatenate(self.program._lbg)
        ubg = np.concatenate(self.program._ubg)
        eq = int(np.sum(lbg == ubg))
        return {"variables": self.program.num_vars, "equalities": eq,
                "inequalities": int(self.program.num_constraints - eq), "N_k": self.nk, "N_m": self.nm,
                "n_c": self.nc}


def _elastic_slack(prog, n: int, label: str):
    """``n`` slacks >= 0 added to a program's rows with an exact l1 penalty (1e5 per metre,
    far above the closure posture's comfort cost of order 0.1)."""
    slack = prog.new_variables(f"slack {label}", (n,), 0.0, np.inf, 1e-3)
    prog.add_cost(1e5 * ca.sum1(slack), f"slack {label}")
    return slack


def _per_contact_sumsqr(v, nc: int):
    """``|v_c|^2`` of each contact's 3-vector in ``v`` (3 nc rows)."""
    return ca.vertcat(*[ca.sumsqr(v[3 * c:3 * c + 3]) for c in range(nc)])


def _step_change(a, b, c):
    """``trace((R_a^T R_b)^T (R_b^T R_c))`` of three object configurations (directors as the
    rotations' columns): ``1 + 2 cos`` of the angle between the two body-frame steps."""
    da = [a[3 + 3 * i:6 + 3 * i] for i in range(3)]
    db = [b[3 + 3 * i:6 + 3 * i] for i in range(3)]
    dc = [c[3 + 3 * i:6 + 3 * i] for i in range(3)]
    return sum(ca.dot(da[i], db[j]) * ca.dot(db[i], dc[j]) for i in range(3) for j in range(3))
