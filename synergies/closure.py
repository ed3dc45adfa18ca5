"""Grasp closure with synergy-driven, independent-joint and hybrid kinematics
(thesis 6.2-6.5, eq. 6.1-6.9).

The full hand moves through ``N`` nodes from a start posture: the fingers at Santello's
mean posture ``qm`` (SynGrasp's convention, flexion positive, as the full hand's),
clipped into the joint limits, the thumb at the full hand's reference posture (qm's
thumb angles are in SynGrasp's thumb convention, outside this thumb's limits), the
wrist at the origin. The synergies are directions about the mean posture (Santello's
principal components), so they are applied from there (``start="mean"``; the thesis
does not say where it starts, ``start="reference"`` starts from the hand's reference
posture, the open flat hand):
``q_n = Fd(u_n, q_{n-1})`` (eq. 6.1), with increments

    synergy       u_n = B_w w_n + B_z z_n                       (eq. 6.2-6.3)
    independent   u_n = B_w w_n + E v_n       (every finger joint; DIP = 2/3 PIP, [LK95])
    hybrid        synergy for n <= N - 2, independent for the last two nodes (eq. 6.9)

``w_n`` the six increments of the free wrist, ``z_n`` synergy amplitudes (the first
``n_z`` columns of S; the others are fixed at zero), ``v_n`` finger joint increments.
``z_n`` and ``v_n`` are variables of one program whose bounds select the kinematics, so
a sweep over ``n_z`` builds it once; the wrist enters through its accumulated pose
(below), not through the ``w_n`` one by one.

Transcription (lifted): ``Fd(du, q(theta)) = q(theta (+) du)`` holds exactly, so the
posture at node n is one update from the start by the accumulated increment,
``q_n = Fd(u_1 + ... + u_n, q_0)``, rather than a chain of n nested updates. The finger
joint angles relative to the start, ``theta_n = theta_{n-1} + B_z z_n + E v_n``, are
variables at every node (linear "posture chain" rows; the joint limits are their
bounds), and so is the wrist pose relative to the start (translation of its centre of
mass and rotation vector, i.e. the composition of the ``w_k``) at the two nodes where
the hand meets the object, N - 2 and N; nothing constrains the wrist at the other
nodes, which are interpolated for display. The same problem as the nested chain, with a
sparse Hessian: 22x fewer seconds per IPOPT iteration (docs/chapter6_report.md).
Further unknowns: the contact points ``rho_i`` on the digit cylinders (eq. 3.31, palmar
half, within the length) and the object radius (within +-20 % of its nominal value); on a
cylinder the contact points stay within 90 % of its length.

At the last node, five points on the axis of every digit cylinder keep the digit
and object radii apart (less 0.5 mm), so that no digit passes through the object;
not for "J1" alone, which the thesis solves without them (and shows penetrating).
Objectives at the last node: gap closure ``J1 = sum |g_i|^2`` (eq. 6.4, m^2), ``g_i``
the vector from the object surface to contact point i, and tangential contact
``J2 = sum (1 + cos a_i)^2`` (eq. 6.5), ``a_i`` the angle between the digit's outward
surface normal and the direction from the object's centre (axis) to the point, zero
when the digit touches the surface tangentially from outside. The hybrid problem
minimises J2 with the gaps as equality constraints and the gaps at node N - 2 below
1 mm (thesis 6.4). Solved by IPOPT (``dmocc.program.MathematicalProgram``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from dmocc.program import MathematicalProgram
from dmocc.results import (GroupViolations, Violation, array_value, read_result, violation_records,
                           violations_from_records, write_result)
from hand_models import load_hand
from hand_models.contact_geometry import CylinderSurface, digit_point
from synergies.santello import ROW_JOINTS, SynergyMap, santello_mean_posture

START_POSTURES = ("mean", "reference")  # Santello's mean posture, or the hand's reference (flat) posture
_PALMAR = -1.0  # the digits' d2 points dorsally: the palmar half has rho_2 <= 0
LENGTH = 0.01   # m: J1 is minimised in cm^2 so that its scale matches J2's


@dataclass(frozen=True)
class ClosureGrasp:
    """An object placed in front of the hand at its reference posture and the digits that
    touch it. ``shape`` "cylinder" (axis ``axis``) or "sphere"; lengths in m."""

    name: str
    shape: str
    radius: float
    centre: tuple[float, float, float] | None = None  # None: the centroid of the contact digits at the start
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    half_length: float = 0.0
    contacts: tuple[str, ...] = ("thumb_distal", "index_distal", "middle_distal")
    kind: str = ""  # what the grasp is called, e.g. "tripod grasp"

    @property
    def description(self) -> str:
        what = "cylinder (axis across the fingers)" if self.shape == "cylinder" else "sphere"
        return f"{self.kind} of a {2e3 * self.radius:.0f} mm {what}"

    def resized(self, radius: float) -> "ClosureGrasp":
        """The same grasp of an object of nominal ``radius`` (m)."""
        if not radius > 0:
            raise ValueError(f"grasp {self.name}: radius must be positive, got {radius}")
        return replace(self, radius=float(radius))


# Thesis 6.3: the prismatic 2-finger grasp of a cylinder and the tripod grasp of a sphere
# [FRS+16], three contacts on the thumb, index and middle distal phalanges. The thesis
# gives no dimensions; these are assumed: a 30 mm cylinder across the fingers and a 60 mm
# ball, both centred at the centroid of the three distal phalanges in the start posture.
# The ball's size decides what the experiment shows: a 40 mm ball closes from Santello's
# mean posture with any number of synergies, down to one (the fingers of the mean
# posture already nearly enclose it); the thesis' hybrid closes its tripod "for a
# slightly larger radius" than the synergy model reaches, i.e. its ball lay at the edge
# of what few synergies can close, and 60 mm is such a ball for this hand (radius free
# within 24-36 mm; two synergies stop at 24 mm). `dmocc synergies tripod --radius 0.02`
# runs the 40 mm ball.
GRASPS = {
    "prismatic2": ClosureGrasp("prismatic2", "cylinder", 0.015, None, (0.0, 1.0, 0.0), 0.06,
                               kind="prismatic 2-finger grasp"),
    "tripod": ClosureGrasp("tripod", "sphere", 0.03, None, kind="tripod grasp"),
}
KINEMATICS = ("synergy", "independent", "hybrid")


@dataclass
class ClosureResult(GroupViolations):
    """A solved closure (the result protocol of ``dmocc.results``): objective values (J1 in
    m^2), success, the postures and contacts."""

    grasp: str
    kinematics: str
    n_z: int
    objective: str
    success: bool
    status: str
    iterations: int
    solve_time: float
    J1: float
    J2: float
    radius: float
    thetas: np.ndarray            # (N + 1, nq) Pinocchio configurations, for the viewer
    q: np.ndarray                 # (N + 1, nq_director)
    rho: np.ndarray               # (n_c, 3)
    contact_points: np.ndarray    # (n_c, 3) world
    group_violations: list[Violation]
    info: dict = field(default_factory=dict)

    CLOSED_J1 = 1e-10  # m^2: a gap of 10 micrometres at most (thesis: about 1e-12)
    ARRAYS = ("thetas", "q", "rho", "contact_points")

    @property
    def closed(self) -> bool:
        """The grasp closed: J1 below 1e-10 m^2 (which is what the gap-closure rows of the
        hybrid problem say too) with every other constraint satisfied to 1e-6 (clearance
        rows in cm: 10 nm; posture chain in rad; the joint limits are bounds, which IPOPT
        keeps)."""
        others = [v.amount for v in self.group_violations if v.group != "gap closure"]
        return self.J1 < self.CLOSED_J1 and max(others, default=0.0) < 1e-6

    def value(self, name: str) -> np.ndarray:
        """``thetas``, ``q``, ``rho``, ``contact_points`` or one of the closure program's
        variables (``z1``, ``fingers3``, ``radius``, ...) by name."""
        arrays = {**self.info.get("values", {}), **{k: getattr(self, k) for k in self.ARRAYS}}
        return array_value(arrays, name, f"the {self.kinematics} closure of {self.grasp} (n_z = {self.n_z})")

    def save(self, directory: str | Path) -> Path:
        """Write the result to ``directory`` (``dmocc.results.write_result``)."""
        meta = {k: getattr(self, k) for k in ("grasp", "kinematics", "n_z", "objective", "success", "status",
                                              "iterations", "solve_time", "J1", "J2", "radius")}
        meta["violations"] = violation_records(self.violations())
        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        arrays.update({f"var/{k}": np.asarray(v) for k, v in self.info.get("values", {}).items()})
        return write_result(directory, _FORMAT, meta, arrays)

    @classmethod
    def load(cls, directory: str | Path) -> "ClosureResult":
        keys = ("grasp", "kinematics", "n_z", "objective", "success", "status", "iterations", "solve_time", "J1",
                "J2", "radius")
        meta, arrays = read_result(directory, _FORMAT, (*keys, "violations"))
        values = {k[4:]: v for k, v in arrays.items() if k.startswith("var/")}
        return cls(*(meta[k] for k in keys), *(arrays[k] for k in cls.ARRAYS),
                   violations_from_records(meta["violations"]), {"values": values})


_FORMAT = "dmocc-closure-result/1"


class ClosureProblem:
    """The closure program of one grasp on the full hand (built once; see module doc)."""

    def __init__(self, grasp: str | ClosureGrasp, nodes: int = 10, hand: str = "full_hand", start: str = "mean"):
        if start not in START_POSTURES:
            raise ValueError(f"start must be one of {START_POSTURES}, not {start!r}")
        self.start = start
        self.grasp = GRASPS[grasp] if isinstance(grasp, str) else grasp
        if self.grasp.shape not in ("cylinder", "sphere"):
            raise ValueError(f"grasp {self.grasp.name}: shape must be 'cylinder' or 'sphere'")
        if nodes < 3:
            raise ValueError("the hybrid kinematics need at least 3 nodes")
        model = load_hand(hand)
        self.model, self.N = model, nodes
        self.map = SynergyMap(model, 15)
        self.bodies = [model.body(b) for b in self.grasp.contacts]
        if any(b.cylinder is None for b in self.bodies):
            raise ValueError(f"contact bodies {self.grasp.contacts} must be digit cylinders")
        nu, nf = model.nu, len(self.map.finger_dofs)
        E = np.zeros((nu, nf))
        E[self.map.finger_dofs, np.arange(nf)] = 1.0
        prog = MathematicalProgram(f"closure_{self.grasp.name}")
        N = nodes
        # per-node increments (eq. 6.1-6.3): synergy amplitudes z_n, independent finger increments v_n
        self.z = [prog.new_variables(f"z{n}", (15,), -3.0, 3.0) for n in range(1, N + 1)]
        self.v = [prog.new_variables(f"v{n}", (nf,), -2.0, 2.0) for n in range(1, N + 1)]
        # lifted: the finger joint angles relative to the start at every node (joint limits as
        # their bounds), and the wrist pose relative to the start (translation of its centre of
        # mass, rotation vector) at the two nodes where the hand meets the object, N - 2 and N:
        # the composition of the wrist's per-node increments, which nothing else constrains
        self.key_nodes = (N - 2, N)
        self.wrist = {n: prog.new_variables(f"wrist{n}", (6,), -np.array([0.5] * 3 + [np.pi] * 3),
                                            np.array([0.5] * 3 + [np.pi] * 3)) for n in self.key_nodes}
        self.fingers = [prog.new_variables(f"fingers{n}", (nf,)) for n in range(1, N + 1)]
        nc = len(self.bodies)
        self.rho = prog.new_variables("rho", (nc, 3))
        r0 = self.grasp.radius
        self.radius = prog.new_variables("radius", (1,), 0.8 * r0, 1.2 * r0, r0)
        self.p_j1 = prog.new_parameters("weight_J1", (1,), 1.0)
        self.p_j2 = prog.new_parameters("weight_J2", (1,), 1.0)
        self.p_gap = prog.new_parameters("gap_constraints", (1,), 0.0)
        self.p_couple = prog.new_parameters("ip_coupling", (1,), 0.0)

        self.theta0 = self._start_posture()
        q0 = model.director_q(self.theta0)
        self.q0 = q0
        if self.grasp.centre is None:
            centre = np.mean([q0[12 * b.index:12 * b.index + 3] for b in self.bodies], axis=0)
            self.grasp = replace(self.grasp, centre=tuple(centre))
        lo, hi = self._finger_limits()
        self.E = E
        self.Bf = self.map.B_z[self.map.finger_dofs]  # synergy increments of the finger joints
        pip = [self._finger_index(f"{d}_pip") for d in ("index", "middle", "ring", "little")]
        dip = [self._finger_index(f"{d}_dip") for d in ("index", "middle", "ring", "little")]
        previous = ca.SX.zeros(nf)
        for n in range(N):
            theta_f = self.fingers[n]
            prog.set_bounds(theta_f, lo, hi)  # joint limits at every node
            prog.add_constraint(theta_f - previous - self.Bf @ self.z[n] - self.v[n], group="posture chain",
                                label=f"node {n + 1}")
            prog.add_constraint(self.p_couple * (theta_f[dip] - 2.0 / 3.0 * theta_f[pip]), group="DIP-PIP coupling",
                                label=f"node {n + 1}")
            previous = theta_f
        # Fd(du, q(theta)) = q(theta (+) du) exactly, so the posture at node n is one update
        # from the start by the accumulated increment: q_n = Fd(u_1 + ... + u_n, q_0)
        self.q_nodes = {n: model.Fd(self.map.B_w @ self.wrist[n] + E @ self.fingers[n - 1], ca.DM(q0))
                        for n in self.key_nodes}
        self.surfaces = [CylinderSurface(*b.cylinder) for b in self.bodies]
        for c, b in enumerate(self.bodies):
            h = self.surfaces[c].half_length
            rc = self.rho[c, :].T
            prog.add_constraint(self.surfaces[c].surface_row(rc), group="digit surface", label=b.link)
            prog.add_constraint(ca.vertcat(rc[2], _PALMAR * rc[1]), [-0.9 * h, 0.0], [0.9 * h, np.inf],
                                group="digit surface limits", label=b.link)
        self.p_clear = prog.new_parameters("digit_clearance", (1,), 1.0)
        prog.add_constraint(self.p_clear * self._clearance(self.q_nodes[N]) / LENGTH, 0.0, np.inf,
                            group="digit clearance", label=f"node {nodes}")
        J1, J2, gaps = self._objectives(self.q_nodes[N])
        if self.grasp.shape == "cylinder":  # the contact points on the lateral surface, within 90 % of its length
            axial = ca.vertcat(*[ca.dot(self._point(self.q_nodes[N], c)[0] - np.asarray(self.grasp.centre, float),
                                        np.asarray(self.grasp.axis, float) / np.linalg.norm(self.grasp.axis))
                                 for c in range(nc)])
            h = 0.9 * self.grasp.half_length / LENGTH
            prog.add_constraint(axial / LENGTH, -h, h, group="object surface limits", label=f"node {nodes}")
        _, _, gaps_before = self._objectives(self.q_nodes[N - 2])
        prog.add_cost(self.p_j1 * J1 / LENGTH**2, name="J1")
        prog.add_cost(self.p_j2 * J2, name="J2")
        prog.add_constraint(self.p_gap * ca.vertcat(*gaps) / LENGTH, group="gap closure", label=f"node {nodes}")
        prog.add_constraint(self.p_gap * (ca.vertcat(*[ca.sumsqr(g) for g in gaps_before]) - (1e-3) ** 2) / LENGTH**2,
                            -np.inf, 0.0, group="gap at the end of the synergy phase", label=f"node {nodes - 2}")
        self.program = prog
        points = ca.horzcat(*[self._point(self.q_nodes[N], c)[0] for c in range(nc)]).T
        self._post = ca.Function("post", [prog.decision_symbols(), prog.parameter_symbols()],
                                 [ca.vertcat(J1, J2), points, self.q_nodes[N]])
        self.nc, self.nf = nc, nf

    # -------------------------------------------------------------- geometry
    def _finger_index(self, name: str) -> int:
        names = [n for j in self.model.moving_joints for n in j.urdf_joints if n != "wrist_free"]
        return names.index(name)

    def _start_posture(self) -> np.ndarray:
        pm = self.model.pin_model
        theta = self.model.theta_ref.copy()
        if self.start == "reference":
            return theta
        qm = dict(zip(ROW_JOINTS, santello_mean_posture()))
        for j in self.model.moving_joints:
            for pj, name in zip(j.pin_joints, j.urdf_joints):
                if name in qm and not name.startswith("thumb"):
                    iq = pm.idx_qs[pj]
                    lo, hi = pm.lowerPositionLimit[iq], pm.upperPositionLimit[iq]
                    theta[iq] = np.clip(qm[name], lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
        return theta

    def _finger_limits(self) -> tuple[np.ndarray, np.ndarray]:
        pm = self.model.pin_model
        ref = self.theta0
        lo, hi = [], []
        for j in self.model.moving_joints:
            if j.kind == "free":
                continue
            for pj in j.pin_joints:
                iq = pm.idx_qs[pj]
                lo.append(pm.lowerPositionLimit[iq] - ref[iq])
                hi.append(pm.upperPositionLimit[iq] - ref[iq])
        return np.array(lo), np.array(hi)

    def _point(self, q, c: int):
        b = self.bodies[c]
        qb = q[12 * b.index:12 * b.index + 12]
        return digit_point(qb, self.rho[c, :].T), qb

    def _clearance(self, q):
        """Distance from the object of five points (ends, middle, quarters) on the axis of every
        digit cylinder, minus the object and digit radii, with a 0.5 mm allowance: >= 0 keeps
        the digits out of the object to 0.5 mm at the points; between two points a quarter
        length ``l/4`` apart the axis can come closer by at most
        ``rho - sqrt(rho^2 - (l/8)^2)``, ``rho`` the sum of the radii (0.11 mm for the index's
        20 mm distal phalanx of radius 7.5 mm on a 20 mm sphere, 0.46 mm with three points,
        where coal measured a digit 1.1 mm inside from the open hand)."""
        centre = np.asarray(self.grasp.centre, float)
        axis = np.asarray(self.grasp.axis, float) / np.linalg.norm(self.grasp.axis)
        rows = []
        for b in self.model.bodies:
            if b.cylinder is None:
                continue
            r, h = b.cylinder
            qb = q[12 * b.index:12 * b.index + 12]
            for s in (-1.0, -0.5, 0.0, 0.5, 1.0):
                d = qb[0:3] + s * h * qb[9:12] - centre
                if self.grasp.shape == "cylinder":
                    d = d - ca.dot(d, axis) * axis
                rows.append(ca.sqrt(ca.sumsqr(d) + 1e-18) - self.radius - r + 5e-4)
        return ca.vertcat(*rows)

    def _objectives(self, q):
        centre = np.asarray(self.grasp.centre, float)
        axis = np.asarray(self.grasp.axis, float) / np.linalg.norm(self.grasp.axis)
        J1, J2, gaps = 0, 0, []
        for c in range(len(self.bodies)):
            x, qb = self._point(q, c)
            d = x - centre
            if self.grasp.shape == "cylinder":
                d = d - ca.dot(d, axis) * axis  # from the axis, radially
            dist = ca.sqrt(ca.sumsqr(d) + 1e-18)
            g = d * (1 - self.radius / dist)  # surface point to contact point
            n = self.surfaces[c].normal(qb, self.rho[c, :].T)  # the digit cylinder's outward unit normal
            cos = ca.dot(d, n) / dist
            J1 = J1 + ca.sumsqr(g)
            J2 = J2 + (1 + cos) ** 2
            gaps.append(g)
        return J1, J2, gaps

    # -------------------------------------------------------------- solving
    def _set_kinematics(self, kinematics: str, n_z: int) -> None:
        N = self.N
        for n in range(N):
            hybrid_tail = kinematics == "hybrid" and n >= N - 2
            synergy = kinematics == "synergy" or (kinematics == "hybrid" and not hybrid_tail)
            zb = np.where(np.arange(15) < n_z, 3.0, 0.0) if synergy else np.zeros(15)
            self.program.set_bounds(self.z[n], -zb, zb)
            vb = 2.0 if not synergy else 0.0
            self.program.set_bounds(self.v[n], -vb * np.ones(self.nf), vb * np.ones(self.nf))

    def solve(self, kinematics: str = "synergy", n_z: int = 15, objective: str = "J1+J2",
              initial_guess: ClosureResult | None = None, options: dict | None = None) -> ClosureResult:
        """Minimise ``objective`` ("J1+J2", "J1" or, for the hybrid kinematics, "J2" with the
        gaps as constraints) with ``kinematics`` ("synergy", "independent", "hybrid")."""
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, not {kinematics!r}")
        if objective not in ("J1+J2", "J1", "J2"):
            raise ValueError(f"objective must be 'J1+J2', 'J1' or 'J2', not {objective!r}")
        if not 1 <= n_z <= 15:
            raise ValueError(f"n_z must be between 1 and 15, got {n_z}")
        prog = self.program
        self._set_kinematics(kinematics, n_z)
        prog.set_parameter(self.p_j1, 0.0 if objective == "J2" else 1.0)
        prog.set_parameter(self.p_j2, 0.0 if objective == "J1" else 1.0)
        prog.set_parameter(self.p_gap, 1.0 if objective == "J2" else 0.0)
        prog.set_parameter(self.p_couple, 0.0 if kinematics == "synergy" else 1.0)
        prog.set_parameter(self.p_clear, 0.0 if objective == "J1" else 1.0)
        self._guess(initial_guess)
        # J -> 0 has a continuum of minimisers (a degenerate optimum): IPOPT's optimality
        # error stalls while J1 is already far below 1e-10 m^2, so the iterations are capped
        # and closure is judged by the values (ClosureResult.closed)
        opts = {"tol": 1e-10, "acceptable_tol": 1e-8, "max_iter": 300, "constr_viol_tol": 1e-10}
        opts.update(options or {})
        x0 = None if initial_guess is None else self._warm_start(initial_guess, kinematics)
        result = prog.solve(options=opts, initial_guess=x0)
        return self._result(result, kinematics, n_z, objective)

    def _warm_start(self, previous: ClosureResult, kinematics: str) -> np.ndarray:
        """The flat start vector of ``previous``; for the hybrid kinematics, the synergy
        increments of the last two nodes become the same finger increments ``v`` (so the
        start posture sequence is unchanged)."""
        values = {k: np.array(v, float) for k, v in previous.info["values"].items()}
        if kinematics == "hybrid":
            for n in (self.N - 2, self.N - 1):
                values[f"v{n + 1}"] = values[f"v{n + 1}"] + self.Bf @ values[f"z{n + 1}"]
                values[f"z{n + 1}"] = np.zeros(15)
        return self.program.pack(values)

    def _guess(self, previous: ClosureResult | None) -> None:
        prog = self.program
        for n in range(self.N):
            prog.set_initial_guess(self.z[n], np.zeros(15))
            prog.set_initial_guess(self.v[n], np.zeros(self.nf))
            prog.set_initial_guess(self.fingers[n], np.zeros(self.nf))
        for n in self.key_nodes:
            prog.set_initial_guess(self.wrist[n], np.zeros(6))
        rho0 = np.array([[0.0, -b.cylinder[0], 0.3 * b.cylinder[1]] for b in self.bodies])
        prog.set_initial_guess(self.rho, rho0)
        prog.set_initial_guess(self.radius, [self.grasp.radius])

    def increments(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Accumulated increments ``u_1 + ... + u_n`` (N + 1, nu) of a solution, so that
        ``q_n = Fd(U_n, q_0)``: the fingers' from the per-node increments, the wrist's as solved
        at nodes N - 2 and N and, between them (where nothing constrains it), interpolated
        linearly in its exponential coordinates for display."""
        N, model = self.N, self.model
        U = np.zeros((N + 1, model.nu))
        w_a, w_b = (np.asarray(values[f"wrist{n}"], float).ravel() for n in self.key_nodes)
        for n in range(1, N + 1):
            theta_f = np.ravel(values[f"fingers{n}"])
            wrist = w_a * n / (N - 2) if n <= N - 2 else w_a + (w_b - w_a) * (n - N + 2) / 2
            U[n] = self.map.B_w @ wrist + self.E @ theta_f
        return U

    def _result(self, result, kinematics, n_z, objective) -> ClosureResult:
        J, pts, q_last = (np.asarray(a) for a in self._post(result.x, self.program.parameter_values()))
        U = self.increments(result.values)
        thetas = np.array([self.model.integrate(self.theta0, u) for u in U])
        qs = np.array([self.model.director_q(t) for t in thetas])
        return ClosureResult(self.grasp.name, kinematics, n_z, objective, bool(result.success), result.status,
                             result.iterations, result.solve_time, float(J.ravel()[0]), float(J.ravel()[1]),
                             float(result.values["radius"][0]), thetas, qs,
                             np.asarray(result.values["rho"]).reshape(self.nc, 3), pts, result.violations(),
                             {"x": np.asarray(result.x).ravel(), "values": result.values,
                              "q_final_nlp": q_last.ravel()})

    def problem_size(self, kinematics: str, n_z: int = 15) -> int:
        """Size of the reduced unknown vector X_red of thesis table 6.3 (posture increments
        only): (6 + 21) N, (6 + n_z) N, (6 + n_z)(N - 2) + (6 + 21) 2 for our full hand."""
        N, nf = self.N, self.nf
        return {"independent": (6 + nf) * N, "synergy": (6 + n_z) * N,
                "hybrid": (6 + n_z) * (N - 2) + (6 + nf) * 2}[kinematics]
