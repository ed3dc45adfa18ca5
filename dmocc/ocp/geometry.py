"""The contact geometry of a grasp (thesis 3.1, 4.2.3): where each contact lies on its digit
and on the object, and the rows that follow from it in the OCP: the contact constraints (eq.
3.15, 3.19) without dependent rows, the digits' alignment with the object's normals, the
phalanges' clearance from the object, the contact points' variables and their areas.

One :class:`GraspGeometry` per problem (``GraspProblem.geometry``), from the hand model, the
object, the scenario's contacts and the hand description's digits; its methods build CasADi
expressions of director configurations ``q`` (the hand) and ``qo`` (the object).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.linalg import null_space, qr

from dmocc.contacts import coincidence_rows, director_vector
from dmocc.lagrangian import rigid_body_null_space
from hand_models.contact_geometry import (BOX_COVER_BULGE, BOX_COVER_BULGE_AWAY, clearance_spheres, contact_surface,
                                          digit_point, sphere_centre)
from hand_models.objects import Box, Cylinder, default_face

CLEARANCE_DEPTH = 0.5e-3  # m: deepest entry of an object edge between the clearance points of a phalanx
CONTACT_DEPTH = 0.5e-3  # m: how far a contact digit's clearance rows may go below zero (its axis is one radius off)


@dataclass(frozen=True)
class LockedHold:
    """A hold whose contacts lock the grasp (``GraspGeometry.locked_hold``): the joints
    (indices of the joint angles) they lock, and the body in whose frame the object's pose
    is locked."""

    body: str
    joints: list[int]


class GraspGeometry:
    """The contacts of a scenario on a hand and an object.

    ``surfaces``: each contact's surface on its digit (a link's collision cylinder, sphere or
    box face, ``hand_models.contact_geometry.contact_surface``); ``faces``: each contact's face
    of the object; ``edge_margins``: how far each contact point keeps from its face's edges;
    ``rows``: 3 (hard contacts) or 4 (soft)."""

    def __init__(self, model, obj, scenario, description):
        self.model, self.obj, self.description = model, obj, description
        self.contacts = scenario.contacts
        self.label = scenario.source or scenario.name
        self.nc = len(self.contacts)
        self.rows = 3 if scenario.contact_model == "hard" else 4
        try:  # each contact's surface on the digit: a link's collision cylinder or sphere
            self.surfaces = [contact_surface(model, c.body, c.digit_face) for c in self.contacts]
        except (KeyError, ValueError) as err:
            raise ValueError(f"scenario {self.label}: {err.args[0]}") from None
        for c, surface in zip(self.contacts, self.surfaces):
            if surface.kind != "cylinder" and [d.body for d in self.contacts].count(c.body) > 1:
                raise ValueError(f"scenario {self.label}: two contacts on the {surface.kind} of {c.body!r}; "
                                 "a second contact on one body needs a digit cylinder (its line of contact)")
            if surface.kind != "cylinder" and scenario.contact_model == "soft":
                raise ValueError(f"scenario {self.label}: the soft contact model needs a digit cylinder "
                                 f"(its spin axis is the cylinder's d3), and {c.body!r} touches with a {surface.kind}")
        self.faces = [c.face or default_face(obj) for c in self.contacts]
        self.edge_margins = self._edge_margins(scenario.edge_margin)

    def digit(self, q, c: int, rho):
        """World contact point and digit normal (eq. 4.38) of contact ``c``."""
        body = self.model.body(self.contacts[c].body)
        qb = q[12 * body.index:12 * body.index + 12]
        return digit_point(qb, rho), self.surfaces[c].normal(qb, rho), qb

    def contact_rows(self, q, qo, rho, rho_o, o_obj, held: bool = False, object_frame: bool = False):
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
        contact's alignment rows (``alignment_rows``) keep the digit's line of contact, and
        the second point, in the face. The contact forces are unchanged (three multipliers
        per contact in the DEL equations, from the full rows).

        ``object_frame=True`` gives the position rows as ``e`` in the object's frame (``d_i .
        e``): an overconstrained grasp keeps only some of the held rows
        (``independent_held_rows``), chosen at the closure posture, and world components
        chosen there become dependent when the grasp turns (all rows kept, the frame makes no
        difference to the feasible set, and the world's is used). The power grasp's 23 rows
        of 30, in world components, had a smallest singular value of 8e-7 at its 58th node,
        against 1.5e-4 at closure, and J2 crawled with multipliers of 1e7
        (docs/2026-12-24-power-grasp-held-rows.md)."""
        shared = self.shared_bodies() if held else {}
        rows = []
        for c in range(self.nc):
            x, _, qb = self.digit(q, c, rho[c, :].T)
            e = coincidence_rows(x, self.obj, qo, rho_o[c, :].T)
            if c in shared:
                d = x - self.digit(q, shared[c], rho[shared[c], :].T)[0]
                n = self.obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])[:, 0]
                if not isinstance(self.obj, Box):
                    rows.append(ca.dot(n, e))
                # (on a flat face the first contact's alignment rows keep the digit's line of
                # contact in the face, and the second point with it: its row along n is implied)
                rows.append(ca.dot(ca.cross(n, d), e) / ca.norm_2(d))
                continue
            rows.append(ca.vertcat(*(ca.dot(qo[3 * i:3 * i + 3], e) for i in (1, 2, 3))) if object_frame else e)
            if self.rows == 4:
                # (eq. 3.19 with t = d3, the digit cylinder's axis, and o fixed in the object)
                rows.append(ca.dot(qb[9:12], director_vector(qo, o_obj[c, :])))
        return ca.vertcat(*rows)

    def alignment_rows(self, q, qo, rho, rho_o):
        """``n_digit . t = n_digit . o = 0`` for the object's contact tangents ``t, o``: the
        digit's surface normal (eq. 4.38) along the object's normal at the contact point.
        Rigid surfaces that touch without entering each other share their normal; the
        thesis' tangential angle (eq. 4.40, >= 150 deg) at the closure node only let the
        digits pivot about their contact points into the object (up to 11.5 mm). Held from
        the closure node to the end, as a path constraint (no force: the hand's torques keep
        the digits from rolling). It also keeps a soft contact's constrained axis ``d3 x o``
        (eq. 3.19) exactly on the normal, since ``d3`` is normal to the digit's. A second
        contact on one body follows (both points on one face and one digit generatrix)."""
        shared = self.shared_bodies()
        rows = []
        for c in range(self.nc):
            if c in shared:
                continue
            _, n, _ = self.digit(q, c, rho[c, :].T)
            frame = self.obj.contact_frame(qo, rho_o[c, :].T, self.faces[c])
            rows += [ca.dot(n, frame[:, 1]), ca.dot(n, frame[:, 2])]
        return ca.vertcat(*rows)

    def independent_held_rows(self, closure: dict, q_obj_start: np.ndarray) -> tuple[list[int], list[int]]:
        """The rows of ``contact_rows(held=True, object_frame=True)`` and of ``alignment_rows`` that the
        manipulation nodes keep: a largest independent set of them (a QR with column pivoting
        of their Jacobian's transpose, in the hand's joint angles and the object's six motions,
        at the closure posture). A planar hand, such as a parallel gripper whose joint axes are
        all normal to one plane, holding an object across that plane has a row among them that
        follows from the others at every posture in the plane: 10 rows of rank 9 for the test
        gripper's pinch of a ball (``tests/test_unseen_gripper.py``). Kept in, the constraint
        Jacobian is rank-deficient at every manipulation node, the multipliers are not
        determined, and IPOPT crawled at violations of 1e-6 with a dual infeasibility of 3e4.
        The two-finger and tripod grasps' rows have full rank
        (``test_contacts_after_closure_have_no_redundant_rows``) and are all kept; the power
        grasp's 30 have rank 23 (each middle phalanx holds five rows on three joints), and
        it is held by ``locked_hold`` instead. Soft contacts are not reduced (their spin rows
        depend on the object-fixed tangent, a variable without a value at the closure
        posture)."""
        _, _, held, aligned, jacobian = self._held_at_closure(closure, q_obj_start)
        n_held, n_aligned = held.shape[0], aligned.shape[0]
        if self.rows == 4:
            return list(range(n_held)), list(range(n_aligned))
        jac = jacobian(ca.vertcat(held, aligned))
        _, r, pivots = qr(jac.T, mode="economic", pivoting=True)
        diag = np.abs(np.diag(r))
        rank = int(np.sum(diag > 1e-8 * max(diag.max(initial=0.0), 1e-300)))
        keep = sorted(int(i) for i in pivots[:rank])
        return [i for i in keep if i < n_held], [i - n_held for i in keep if i >= n_held]

    def held_clearance_rows(self, closure: dict, q_obj_start: np.ndarray) -> list[int]:
        """The rows of ``clearance_rows`` that the manipulation nodes keep: those that the held
        rows (``independent_held_rows``) let change. A row whose gradient at the closure
        posture lies in the held rows' (its derivative along their null space, in the joint
        angles and the object's six motions, below 1e-8 of its gradient) measures a link that
        the hold fixes to the object: the power grasp's proximal phalanges, whose joints the
        contacts lock. Such a row keeps its closure value at every later node, where the
        closure node's row bounds it; at the bound (a phalanx resting on the object) it is an
        inequality with no interior at every node, and the power grasp's J2 ended in IPOPT's
        restoration phase with the dual infeasibility stuck at 0.1-0.6 while the barrier went
        to 1e-11 (docs/2026-12-24-power-grasp-held-rows.md). Soft contacts: all rows kept
        (``independent_held_rows`` keeps theirs)."""
        q, qo, held, aligned, jacobian = self._held_at_closure(closure, q_obj_start)
        clear = jacobian(self.clearance_rows(q, qo)[0])
        if self.rows == 4:
            return list(range(clear.shape[0]))
        keep_contact, keep_alignment = self.independent_held_rows(closure, q_obj_start)
        free = null_space(jacobian(ca.vertcat(held[keep_contact], aligned[keep_alignment])))
        along = np.linalg.norm(clear @ free, axis=1)
        return [i for i, (a, g) in enumerate(zip(along, np.linalg.norm(clear, axis=1))) if a > 1e-8 * g]

    def locked_hold(self, closure: dict, q_obj_start: np.ndarray) -> LockedHold | None:
        """The hold as locked joints and a locked pose, when the contacts lock the grasp: the
        held rows are dependent (``independent_held_rows`` leaves some out), and every joint
        between the contact bodies' deepest common ancestor ``body`` and the contact bodies
        is fixed by them (no motion along the null space of the held rows' Jacobian at the
        closure posture), their count plus the six of the object's pose relative to ``body``
        being the rows' rank. Then the contact and alignment rows after the closure are
        functions of those joints and that pose alone, with a Jacobian of full rank in them,
        and ``locked_hold_rows`` (the joints and the pose unchanged from node to node) are
        regular rows for the same motions at every posture. The power grasp: 17 joints (each
        finger's MCP and PIP, the thumb's five) and the cylinder's pose in the palm, 23 rows,
        the rank of its 30. A largest independent subset of the 30, chosen at the guess's
        closure posture, was dependent to 1e-8 where the optimiser moved the closure (joint
        angles 75 degrees and contact points 2 cm away; the best subset there, 1.8e-3), and
        J2's first attempt ended in IPOPT's restoration (docs/2026-12-24-power-grasp-held-rows.md).
        ``None`` for any other hold (soft contacts, independent rows, free joints on the paths)."""
        keep_contact, keep_alignment = self.independent_held_rows(closure, q_obj_start)
        _, _, held, aligned, jacobian = self._held_at_closure(closure, q_obj_start)
        rank = len(keep_contact) + len(keep_alignment)
        if self.rows == 4 or rank == held.shape[0] + aligned.shape[0]:
            return None
        pm = self.model.pin_model
        chains = []
        for c in self.contacts:
            chain, j = [], self.model.body(c.body).pin_joint
            while j > 0:
                chain.append(j)
                j = pm.parents[j]
            chains.append(chain[::-1])  # root first
        common = 0
        while all(len(ch) > common and ch[common] == chains[0][common] for ch in chains):
            common += 1
        if common == 0:
            return None
        root = chains[0][common - 1]
        path = sorted({j for ch in chains for j in ch[common:]})
        if any(pm.joints[j].nq != 1 for j in path):  # (joint angles are theta entries: one per joint)
            return None
        joints = [pm.joints[j].idx_q for j in path]  # (theta is Pinocchio's configuration, as in Phi)
        free = null_space(jacobian(ca.vertcat(held[keep_contact], aligned[keep_alignment])))
        moved = np.linalg.norm(free[joints], axis=1) if joints else np.zeros(0)
        body = next((b for b in self.model.bodies if b.pin_joint == root), None)
        if body is None or np.any(moved > 1e-8) or len(joints) + 6 != rank:
            return None
        return LockedHold(body=body.name, joints=joints)

    def locked_hold_rows(self, hold: LockedHold, theta_prev, theta, q_prev, q, qo_prev, qo):
        """The rows of a locked hold (``locked_hold``) between two manipulation nodes: the
        locked joint angles unchanged, and the object's pose in the frame of ``hold.body``
        (its directors) unchanged: the position ``R_b^T (x_O - x_b)`` (3 rows, m) and the
        relative rotation ``M = R_rel,prev^T R_rel`` (``R_rel = R_b^T R_O``) at the identity,
        the vee of ``(M - M^T) / 2`` (3 rows, the sine of the rotation between the nodes,
        regular there)."""
        b = self.model.body(hold.body).index

        def pose(qh, qob):
            qb = qh[12 * b:12 * b + 12]
            rb = ca.horzcat(qb[3:6], qb[6:9], qb[9:12])
            ro = ca.horzcat(qob[3:6], qob[6:9], qob[9:12])
            return rb.T @ (qob[0:3] - qb[0:3]), rb.T @ ro

        (x0, r0), (x1, r1) = pose(q_prev, qo_prev), pose(q, qo)
        m = r0.T @ r1
        turn = ca.vertcat(m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]) / 2
        joints = hold.joints
        return ca.vertcat(theta[joints] - theta_prev[joints], x1 - x0, turn)

    def _held_at_closure(self, closure: dict, q_obj_start: np.ndarray):
        """The configurations ``q`` (the hand's, of its joint angles ``theta``) and ``qo`` (the
        object's, of its six motions ``xi`` about its start), the held rows (in the object's
        frame) and the alignment rows in them, and a function giving an expression's Jacobian
        in ``theta`` and ``xi`` at the closure posture."""
        c = closure
        theta, xi = ca.SX.sym("theta", self.model.nu), ca.SX.sym("xi", 6)
        qo = q_obj_start + rigid_body_null_space(ca.DM(q_obj_start)) @ xi
        q, rho, rho_o = self.model.Phi(theta), ca.DM(c["rho"]), ca.DM(c["rho_obj"])
        o_obj = ca.DM(self.nc, 3) if self.rows == 4 else ca.DM(self.nc, 0)
        held = self.contact_rows(q, qo, rho, rho_o, o_obj, held=True, object_frame=True)
        aligned = self.alignment_rows(q, qo, rho, rho_o)

        def jacobian(rows):
            f = ca.Function("j", [theta, xi], [ca.jacobian(rows, ca.vertcat(theta, xi))])
            return np.asarray(f(c["theta"], np.zeros(6)))
        return q, qo, held, aligned, jacobian

    def clearance_rows(self, q, qo) -> tuple:
        """The digits' collision geometry kept out of the object (rows >= lower): spheres
        covering each primitive of every digit link (``clearance_spheres``: points on each
        phalanx axis at the phalanx radius, spaced so that an edge of the object between two
        of them enters by at most ``CLEARANCE_DEPTH``) keep their radius from the solid
        (``clearance``, a smooth signed distance); the rows keep that much more, so nothing
        enters between them either. From the closure on, a contact digit's surface touches
        the object at its contact point, so the rows of a contact link (the link whose
        surface touches) may then go ``CONTACT_DEPTH`` below zero (the returned lower bounds;
        while the hand reaches, ``dmocc.ocp.transcription`` raises theirs), and those of a box
        face that touches (a palm) that much below ``-BOX_COVER_BULGE``, the value where the
        object lies on the face. The other links of a contact body keep ``CLEARANCE_DEPTH``: a
        gripper's distal cylinder, fixed to its fingertip sphere, entered the ball by 0.03 mm
        with the allowance of the body."""
        contact_links = {c.body for c in self.contacts}
        # a box surface that touches (a palm's face) has spheres reaching BOX_COVER_BULGE beyond it
        box_links = {c.body for c, s in zip(self.contacts, self.surfaces) if s.kind == "box"}
        rows, lower = [], []
        for b, link in self.digit_links():
            qb = q[12 * b.index:12 * b.index + 12]
            bulge = BOX_COVER_BULGE if link in contact_links else BOX_COVER_BULGE_AWAY
            touch = -bulge if link in box_links else 0.0  # the rows' value where the object touches
            for centre, radius in clearance_spheres(self.model, link, CLEARANCE_DEPTH, bulge):
                rows.append(self.obj.clearance(qo, sphere_centre(qb, centre)) - radius)
                lower.append(touch - CONTACT_DEPTH if link in contact_links else CLEARANCE_DEPTH)
        return ca.vertcat(*rows), np.array(lower)

    def digit_links(self) -> list:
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

    def _edge_margins(self, edge_margin: float) -> list[float]:
        """Per contact: how far its point on the object keeps from the face's edges (m)."""
        out = []
        for c, spec in enumerate(self.contacts):
            margin = edge_margin
            if isinstance(self.obj, Box):
                k, _ = self.obj._face(self.faces[c])
                narrowest = min(h for j, h in enumerate(self.obj.half_extents) if j != k)
            elif isinstance(self.obj, Cylinder):
                narrowest = self.obj.half_length
            else:
                narrowest = np.inf
            if margin < 0 or margin >= narrowest:
                raise ValueError(f"scenario {self.label}: edge_margin {margin:g} m "
                                 f"leaves no room on face {self.faces[c]!r} of contacts[{c}] (half width "
                                 f"{narrowest:g} m)")
            out.append(float(margin))
        return out

    def shared_bodies(self) -> dict[int, int]:
        """Contacts on a digit body that an earlier contact is on already: ``{c: first}``."""
        first, shared = {}, {}
        for c, spec in enumerate(self.contacts):
            if spec.body in first:
                shared[c] = first[spec.body]
            else:
                first[spec.body] = c
        return shared

    def off_centre(self, rho_o):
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

    def contact_point_variables(self, prog):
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
        lo = np.array([c.rho_lower for c in self.contacts], float)
        hi = np.array([c.rho_upper for c in self.contacts], float)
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
                    raise ValueError(f"scenario {self.label}: contacts[{c}]'s area "
                                     f"[{lo[c]}, {hi[c]}] misses face {self.contacts[c].digit_face} of "
                                     f"{self.contacts[c].body!r} ({surface.lower} to {surface.upper})")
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
