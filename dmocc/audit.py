"""The physical audit of a grasp solution, with references the OCP does not use.

A solution satisfies its own discrete equations to solver tolerance; the audit asks
whether it is also a motion a hand could make (issue 22). Each check uses a reference
outside the OCP's code:

=======================  ==================================================================
check                    what it measures (limit in :data:`LIMITS`)
=======================  ==================================================================
joint step               the largest joint angle change in one time step (rad; the rotations:
                         a mount's translations have no aliasing mode)
object step              the largest object rotation in one time step (rad, scipy's SO(3))
inverse dynamics median  Pinocchio's RNEA on a cubic spline through the nodes (clamped: rest
inverse dynamics max     to rest), at the nodes and the interval midpoints, plus the joint
                         damping ``D theta_dot`` of the spline, against the torques the
                         solution applies (with the contact forces'
                         Jacobian-transpose terms from Pinocchio's Jacobians in manipulation),
                         per joint normalised by the larger of its torque range in the phase
                         and 1 % of its torque bound: the median and the largest error
replay                   the reaching phase replayed open loop from rest: Pinocchio's ABA
                         with scipy's DOP853 (rtol 1e-10), the torques as the discretisation
                         applies them less the joint damping ``D theta_dot`` (the damping the
                         solution file records); the largest joint error at the closure node (rad;
                         25 % and 50 % of the phase are reported too); ``replay translation``:
                         the same for prismatic joints (a mount's, m)
torque oscillation       the grid-scale part of the torques: the largest
                         ``|tau_n - (tau_n-1 + tau_n+1)/2|`` within each phase over the joint's range
object translation       the object's Newton equation by finite differences of its centre,
                         from the node where it leaves its support (``support_steps`` after
                         closure) to the end (at rest: a half step), relative to its weight
object rotation          its Euler equation by finite differences on SO(3) (body angular
                         velocities from ``log(R_n^T R_n+1) / h``, inertia of the shape
                         written out here), relative to weight x its smallest half-extent
=======================  ==================================================================

``audit(solution)`` returns an :class:`AuditReport`; ``solution_directories(dir)`` lists a
solution directory or every solution below a study directory (``dmocc audit DIR``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from dmocc import contact_audit, scenario as scenarios
from dmocc.ocp.problem import hand_source, joint_torque_bounds
from hand_models import load_hand
from hand_models.description import load_description
from hand_models.loading import PRISMATIC
from hand_models.rotations import director_rotation, skew

# Limits of issue 22's acceptance (radians for the steps, fractions for the rest).
LIMITS = {
    "joint step": np.radians(10.0),
    "object step": np.radians(10.0),
    "inverse dynamics median": 0.02,
    "inverse dynamics max": 0.10,
    "replay": np.radians(3.0),
    "replay translation": 3e-3,  # m: a mount's; 3 deg of a wrist rotation move the fingertips 5 mm
    "torque oscillation": 0.10,
    "object translation": 1e-3,
    "object rotation": 1e-3,
    # issue 23's acceptance (dmocc.contact_audit): m, ratios, rad
    "penetration": 1e-5,  # 0 mm, with coal's and the solver's 0.01 mm as numerical zero
    "contact patch penetration": 1e-3,
    "friction cone (object normal)": 1.0,
    "friction cone (digit normal)": 1.0,
    "edge margin": 1e-6,  # m inside the scenario's edge margin (solver tolerance)
    "soft contact axis": np.radians(2.0),
    "torsional friction": 1.0,
}
# the motion's checks (issue 22) and the contacts' (issue 23, dmocc.contact_audit)
DYNAMICS_CHECKS = ("joint step", "object step", "inverse dynamics median", "inverse dynamics max", "replay",
                   "replay translation", "torque oscillation", "object translation", "object rotation")
CONTACT_CHECKS = tuple(name for name in LIMITS if name not in DYNAMICS_CHECKS)
_UNITS = {"joint step": "deg", "object step": "deg", "replay": "deg", "replay translation": "mm",
          "soft contact axis": "deg",
          "penetration": "mm", "contact patch penetration": "mm", "edge margin": "mm"}
_SCALE = {"deg": np.degrees, "mm": lambda v: 1e3 * v}
_TORQUE_FLOOR = 0.01  # fraction of the torque bound below which a joint's torque range is not resolved


@dataclass
class Check:
    """One audit check: its value against its limit, and where the value was reached."""

    name: str
    value: float
    limit: float
    where: str = ""

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.value) and self.value <= self.limit)

    def formatted(self) -> str:
        unit = _UNITS.get(self.name)
        if unit:
            scale = _SCALE[unit]
            return f"{scale(self.value):.2f} {unit} (<= {scale(self.limit):.2g})"
        return f"{self.value:.3g} (<= {self.limit:.3g})"


@dataclass
class AuditReport:
    """The audit of one solution: the checks, extra figures and the verdict."""

    scenario: str
    objective: str
    checks: list[Check]
    details: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if not c.passed]

    def verdict(self) -> str:
        return "passes" if self.passed else "FAILS: " + ", ".join(self.failed)

    def check(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "objective": self.objective, "passed": self.passed,
                "failed": self.failed, "limits": LIMITS,
                "checks": [{**asdict(c), "passed": c.passed} for c in self.checks], "details": self.details}

    def summary(self) -> str:
        lines = [f"{self.scenario} / {self.objective}: audit {self.verdict()}"]
        for c in self.checks:
            lines.append(f"  {'ok  ' if c.passed else 'FAIL'} {c.name:<24} {c.formatted():<28} {c.where}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------- context
@dataclass
class _Motion:
    """What the audit reads from a solution, in plain arrays."""

    model: object  # hand_models.HandModel (its Pinocchio model and bodies only)
    t: np.ndarray  # (N+1,) node times
    theta: np.ndarray  # (N+1, nu)
    tau: np.ndarray  # (N, nu) interval torques or (N+1, nu) node torques
    nodal: bool
    nk: int
    bound: np.ndarray  # (nu,) torque bounds
    q_obj: np.ndarray  # (N+1, 12)
    force: np.ndarray  # (N_m+1, n_c, 3) contact forces on the object, nodes k..N
    spin: np.ndarray  # (N_m+1, n_c) soft-contact multipliers (zeros for hard contacts)
    o_obj: np.ndarray  # (n_c, 3) soft contacts' object-fixed vector (eq. 3.19)
    rho: np.ndarray  # (n_c, 3) contact points on the digits, in the bodies' directors
    bodies: list  # contact bodies (hand_models Body)
    links: list  # the contacts' links (the body's own, or a fingertip link fixed to it)
    mass: float
    inertia: np.ndarray  # (3,) principal moments of the object about its directors
    size: float  # m: the object's smallest half-extent
    support: int  # manipulation steps the object stays on its support (1 in older files)
    object_spec: dict  # the scenario's [object] table
    friction: float
    torsional_friction: float
    edge_margins: np.ndarray  # (n_c,) m
    soft: bool
    damping: np.ndarray  # (nu,) N m s/rad, the passive joint damping the solution was solved with


def _object_inertia(spec: dict) -> tuple[np.ndarray, float]:
    """Principal moments of inertia (about d1, d2, d3) and the smallest half-extent of the
    scenario's object, from the textbook formulas of the solid shapes."""
    m = float(spec["mass"])
    if spec["shape"] == "cylinder":
        r, half = float(spec["radius"]), float(spec["half_length"])
        across = m * (3.0 * r**2 + (2.0 * half) ** 2) / 12.0
        return np.array([across, across, m * r**2 / 2.0]), min(r, half)
    if spec["shape"] == "sphere":
        r = float(spec["radius"])
        return np.full(3, 0.4 * m * r**2), r
    a, b, c = (float(x) for x in spec["half_extents"])
    return m / 3.0 * np.array([b**2 + c**2, a**2 + c**2, a**2 + b**2]), min(a, b, c)


def _hand_and_bounds(solution) -> tuple[str, np.ndarray]:
    """The hand and the joint torque bounds a solution was solved with. Files written before
    they were recorded (commit 44d1820 and earlier) get them from their bundled scenario."""
    info = solution.info
    if "hand_source" in info and "torque_bounds" in info:
        return info["hand_source"], np.asarray(info["torque_bounds"], float)

    try:
        sc = scenarios.load(solution.scenario)
    except FileNotFoundError as err:
        raise ValueError(f"solution of {solution.scenario!r} records neither its hand nor its torque bounds, and "
                         f"no bundled scenario has that name ({err})") from None

    hand = info.get("hand", hand_source(sc))
    return hand, joint_torque_bounds(sc, load_description(load_hand(hand, mounted=True)), info["joint_names"])


def _motion(solution, model=None) -> _Motion:
    info, v, d = solution.info, solution.variables, solution.derived
    source, bound = _hand_and_bounds(solution)
    model = model if model is not None else load_hand(source, mounted=True)
    nk = int(info["N_k"])
    inertia, size = _object_inertia(info["object"])
    rows = 3 if info["contact_model"] == "hard" else 4
    nc = int(info["n_c"])
    lam = np.asarray(v["lam"], float)
    # a soft contact's spin moment (N m): its multiplier times the arm it was solved with (before
    # the arm, 2026-12-24, the multiplier was the moment)
    spin = lam[:, 3::4] * float(info.get("spin_arm", 1.0)) if rows == 4 else np.zeros((lam.shape[0], nc))
    return _Motion(model=model, t=np.asarray(d["t"], float), theta=np.asarray(v["theta"], float),
                   tau=np.asarray(v["tau"], float), nodal=info.get("torques", "interval") == "nodal", nk=nk,
                   bound=bound, q_obj=np.asarray(d["q_obj"], float),
                   force=np.asarray(d["contact_force"], float), spin=spin,
                   o_obj=np.asarray(v.get("o_obj", np.zeros((nc, 3))), float), rho=np.asarray(v["rho"], float),
                   bodies=[model.body(b) for b in info["contacts"]], links=list(info["contacts"]), mass=float(info["object"]["mass"]),
                   inertia=inertia, size=size, support=int(info.get("support_steps", 1)),
                   object_spec=dict(info["object"]), friction=float(info["friction"]),
                   torsional_friction=float(info.get("torsional_friction", 0.0)),
                   edge_margins=np.asarray(info.get("edge_margins", np.zeros(nc)), float), soft=rows == 4,
                   # files written before the joint damping (2026-12-18 and earlier) were solved without it
                   damping=np.asarray(info.get("joint_damping", np.zeros(model.nu)), float))


# ---------------------------------------------------------------------------- torques
def node_torques(m: _Motion) -> np.ndarray:
    """The joint torque the discretisation applies at each node (N+1, nu): the node values
    for node torques; for interval torques the step-weighted mean of the two intervals a node
    closes and opens (the symmetric split, eq. 4.30), one interval at the ends."""
    if m.nodal:
        return m.tau
    h = np.diff(m.t)
    out = np.empty_like(m.theta)
    out[0], out[-1] = m.tau[0], m.tau[-1]
    out[1:-1] = (h[:-1, None] * m.tau[:-1] + h[1:, None] * m.tau[1:]) / (h[:-1] + h[1:])[:, None]
    return out


def midpoint_torques(m: _Motion) -> np.ndarray:
    """The joint torque in each interval's middle (N, nu): the interval torque, or the mean
    of the node torques for piecewise linear node torques."""
    return 0.5 * (m.tau[:-1] + m.tau[1:]) if m.nodal else m.tau


def _torque_at(m: _Motion, t: float) -> np.ndarray:
    """The torque applied at time ``t`` during the motion (held per interval, or linear)."""
    n = int(np.clip(np.searchsorted(m.t, t, side="right") - 1, 0, len(m.t) - 2))
    if not m.nodal:
        return m.tau[n]
    s = (t - m.t[n]) / (m.t[n + 1] - m.t[n])
    return (1.0 - s) * m.tau[n] + s * m.tau[n + 1]


def _contact_generalised_force(m: _Motion, data, theta: np.ndarray, node: int, weight: float = 1.0):
    """``J^T`` of the contact forces on the hand at a manipulation node (Pinocchio's joint
    Jacobians at the contact points; the soft contacts' moment about ``d3 x o``): the
    generalised force of the contacts on the hand, as joint torques."""
    model = m.model.pin_model
    pin.computeJointJacobians(model, data, theta)  # also the joint placements oMi
    j = node - m.nk
    q_obj = m.q_obj[node]
    total = np.zeros(model.nv)
    for c, body in enumerate(m.bodies):
        oMi = data.oMi[body.pin_joint]
        axes = oMi.rotation @ body.principal_axes
        point = oMi.rotation @ body.com + oMi.translation + axes @ m.rho[c]
        jac = pin.getJointJacobian(model, data, body.pin_joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        r = point - oMi.translation
        j_point = jac[:3] - skew(r) @ jac[3:]
        total -= j_point.T @ m.force[j, c]  # the digit feels the opposite of the force on the object
        if m.spin[j, c]:
            o_world = director_rotation(q_obj) @ m.o_obj[c]
            total -= jac[3:].T @ (np.cross(axes[:, 2], o_world) * m.spin[j, c])
    return weight * total


class _Spline:
    """The joint trajectory as one clamped cubic spline through all nodes (at rest at the
    start and at the end). The contacts close at zero force and the joint accelerations
    are bounded at every node, so the motion has no kink at the closure node; a spline per
    phase would extrapolate each phase's acceleration to it instead."""

    def __init__(self, m: _Motion):
        self.spline = CubicSpline(m.t, m.theta, axis=0, bc_type="clamped")

    def __call__(self, t: float, order: int = 0) -> np.ndarray:
        return self.spline(t, order)


def inverse_dynamics_errors(m: _Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised |RNEA - applied| per sample and joint, with the samples' times and
    phases (0 reaching, 1 manipulation). Samples: nodes 1..N-1 and the interval midpoints.

    At the closure node the contact force counts with ``(h_m / 2) / h_avg``: the trapezoidal
    rule takes it over the half step of manipulation (zero in solutions whose contacts close
    at zero force, ``dmocc.ocp.transcription``)."""
    model = m.model.pin_model
    data = model.createData()
    spline = _Spline(m)
    tau_nodes, tau_mid = node_torques(m), midpoint_torques(m)
    h = np.diff(m.t)
    samples = []  # (time, applied torque, phase, acceleration)
    for n in range(1, len(m.t) - 1):
        applied = tau_nodes[n].copy()
        acc = spline(m.t[n], 2)
        if n >= m.nk:
            weight = (h[n] / 2) / ((h[n - 1] + h[n]) / 2) if n == m.nk else 1.0
            applied += _contact_generalised_force(m, data, m.theta[n], n, weight)
        samples.append((m.t[n], applied, int(n > m.nk), acc))  # the closure node ends the reach
    for n in range(len(m.t) - 1):
        applied = tau_mid[n].copy()
        t = 0.5 * (m.t[n] + m.t[n + 1])
        if n >= m.nk:  # between two manipulation nodes: the mean of their contact forces
            theta = spline(t)
            applied += 0.5 * (_contact_generalised_force(m, data, theta, n) +
                              _contact_generalised_force(m, data, theta, n + 1))
        samples.append((t, applied, int(n >= m.nk), spline(t, 2)))
    t_s = np.array([s[0] for s in samples])
    phase = np.array([s[2] for s in samples])
    errors = np.empty((len(samples), model.nv))
    for i, (t, applied, _, acc) in enumerate(samples):
        rnea = pin.rnea(model, data, spline(t), spline(t, 1), acc) + m.damping * spline(t, 1)
        errors[i] = rnea - applied
    scale = np.empty_like(errors)
    for p in (0, 1):
        sel = phase == p
        if not np.any(sel):
            continue
        applied = np.array([s[1] for s in samples])[sel]
        scale[sel] = np.maximum(np.ptp(applied, axis=0), _TORQUE_FLOOR * m.bound)
    return np.abs(errors) / scale, t_s, phase


def torque_oscillation(m: _Motion) -> tuple[float, str]:
    """The largest grid-scale part of a joint's torque sequence, per phase:
    ``|tau_n - (tau_n-1 + tau_n+1) / 2|`` over the larger of the joint's torque range and 1 %
    of its bound (the torque sequence the hand feels: interval or node values)."""
    tau = m.tau
    worst, where = 0.0, ""
    scale = np.maximum(np.ptp(tau, axis=0), _TORQUE_FLOOR * m.bound)
    # within each phase, without the closure node (node or interval k), where the contact
    # forces set in and the torques may step once
    for lo, hi in ((0, m.nk), (m.nk + 1, len(tau))):
        seq = tau[lo:hi]
        if len(seq) < 3:
            continue
        osc = np.abs(seq[1:-1] - 0.5 * (seq[:-2] + seq[2:])) / scale
        i, j = np.unravel_index(np.argmax(osc), osc.shape)
        if osc[i, j] > worst:
            worst, where = float(osc[i, j]), f"{m.model.pin_model.names[int(j) + 1]}, sample {lo + int(i) + 1}"
    return worst, where


# ---------------------------------------------------------------------------- replay
def replay_reaching(m: _Motion, fractions=(0.25, 0.5, 1.0)) -> dict[float, np.ndarray]:
    """Joint errors (rad) of an open-loop replay of the reaching phase at fractions of it:
    Pinocchio's ABA integrated by scipy's DOP853 from the first node at rest, interval by
    interval (the torque is held or linear in each), joint limits and contacts off."""
    model = m.model.pin_model
    data = model.createData()
    nv = model.nv
    t_k = m.t[m.nk]
    spline = _Spline(m)
    damp = m.damping

    def rhs(t, x):
        return np.concatenate([x[nv:], pin.aba(model, data, x[:nv], x[nv:], _torque_at(m, t) - damp * x[nv:])])

    x = np.concatenate([m.theta[0], np.zeros(nv)])
    targets = sorted(f * t_k for f in fractions)
    states = {}
    for n in range(m.nk):
        a, b = m.t[n], m.t[n + 1]
        inside = [min(t, b) for t in targets if a < t <= b + 1e-12]
        # dense output at the targets; sol.y[:, -1] is then the state at the interval's end (with
        # t_eval it was the last target's, and a target inside an interval restarted the replay
        # from there: 4 deg at closure for a 30-node reach whose quarter falls between nodes)
        # (a rejected trial step of the light damped joints, whose time constants I / D are well
        # below a step, may overflow inside DOP853's error estimate: numpy's warning, not the result)
        with np.errstate(invalid="ignore", over="ignore"):
            sol = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=bool(inside))
        for t in inside:
            states[t] = sol.sol(t)[:nv]
        x = sol.y[:, -1]
    out = {}
    for f in fractions:
        t = f * t_k
        reference = m.theta[m.nk] if f == 1.0 else spline(t)
        out[f] = np.abs(states[min(states, key=lambda s: abs(s - t))] - reference)
    return out


# ---------------------------------------------------------------------------- object
def object_balance(m: _Motion, gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton and Euler residuals of the object by finite differences (N and N m) at the
    nodes where it is free: from ``k + support_steps`` (before that its support may carry
    it) to N, where it is at rest (a half step there); the contact
    forces and moments of the solution (soft contacts: the moment about ``d3 x o``),
    body-frame angular velocities from SO(3) logarithms, the shape's principal inertia."""
    k, N = m.nk + m.support, len(m.t) - 1
    x = m.q_obj[:, :3]
    R = [director_rotation(q) for q in m.q_obj]
    data = m.model.pin_model.createData()
    trans, rot = [], []
    for n in range(k, N + 1):
        j = n - m.nk
        f = m.force[j].sum(axis=0)
        moment = np.zeros(3)
        for c, (point, _, d3) in enumerate(contact_audit.contact_points(m, data, m.theta[n])):
            moment += np.cross(point - x[n], m.force[j, c])
            if m.spin[j, c]:
                moment += np.cross(d3, R[n] @ m.o_obj[c]) * m.spin[j, c]
        h_prev = m.t[n] - m.t[n - 1]
        h_next = m.t[n + 1] - m.t[n] if n < N else 0.0
        v_prev = (x[n] - x[n - 1]) / h_prev
        v_next = (x[n + 1] - x[n]) / h_next if n < N else np.zeros(3)
        w_prev = Rotation.from_matrix(R[n - 1].T @ R[n]).as_rotvec() / h_prev
        w_next = Rotation.from_matrix(R[n].T @ R[n + 1]).as_rotvec() / h_next if n < N else np.zeros(3)
        span = (h_prev + h_next) / 2
        trans.append(m.mass * (v_next - v_prev) / span - m.mass * gravity - f)
        w_mid = (w_prev + w_next) / 2 if n < N else np.zeros(3)
        euler = m.inertia * (w_next - w_prev) / span + np.cross(w_mid, m.inertia * w_mid)
        rot.append(euler - R[n].T @ moment)
    return np.array(trans), np.array(rot)


# ---------------------------------------------------------------------------- audit
def audit(solution, model=None) -> AuditReport:
    """Audit one :class:`dmocc.solution.GraspSolution` (see the module docstring); ``model``:
    its hand (:func:`hand_models.load_hand`) when the caller has it loaded already."""
    m = _motion(solution, model)
    names = [m.model.pin_model.names[j] for j in range(1, m.model.pin_model.njoints)]
    gravity = np.asarray(m.model.gravity, float)
    checks, details = [], {}


    translation = np.array([m.model.pin_model.joints[j].shortname() in PRISMATIC
                            for j in range(1, m.model.pin_model.njoints)])
    steps = np.where(translation, 0.0, np.abs(np.diff(m.theta, axis=0)))
    n, j = np.unravel_index(np.argmax(steps), steps.shape)
    checks.append(Check("joint step", float(steps[n, j]), LIMITS["joint step"], f"{names[j]}, step {n}"))
    obj_steps = np.array([Rotation.from_matrix(director_rotation(a).T @ director_rotation(b)).magnitude()
                          for a, b in zip(m.q_obj, m.q_obj[1:])])
    n = int(np.argmax(obj_steps))
    checks.append(Check("object step", float(obj_steps[n]), LIMITS["object step"], f"step {n}"))

    errors, t_s, phase = inverse_dynamics_errors(m)
    i, j = np.unravel_index(np.argmax(errors), errors.shape)
    checks.append(Check("inverse dynamics median", float(np.median(errors)), LIMITS["inverse dynamics median"],
                        "all joints and samples"))
    checks.append(Check("inverse dynamics max", float(errors[i, j]), LIMITS["inverse dynamics max"],
                        f"{names[j]}, t = {t_s[i]:.3f} s ({'manipulation' if phase[i] else 'reaching'})"))
    details["inverse dynamics median by phase"] = {
        p: float(np.median(errors[phase == k])) for k, p in ((0, "reaching"), (1, "manipulation"))
        if np.any(phase == k)}

    replay = replay_reaching(m)
    end = np.where(translation, 0.0, replay[1.0])
    j = int(np.argmax(end))
    checks.append(Check("replay", float(end[j]), LIMITS["replay"], f"{names[j]} at the closure node"))
    details["replay largest error (deg)"] = {f"{int(100 * f)} %": float(np.degrees(e[~translation].max()))
                                             for f, e in replay.items()}
    moved = np.where(translation, replay[1.0], 0.0)
    j = int(np.argmax(moved))
    checks.append(Check("replay translation", float(moved[j]), LIMITS["replay translation"],
                        f"{names[j]} at the closure node" if translation.any() else "no prismatic joints"))

    osc, where = torque_oscillation(m)
    checks.append(Check("torque oscillation", osc, LIMITS["torque oscillation"], where))

    trans, rot = object_balance(m, gravity)
    weight = m.mass * float(np.linalg.norm(gravity))
    t_res = np.linalg.norm(trans, axis=1) / weight
    r_res = np.linalg.norm(rot, axis=1) / (weight * m.size)
    checks.append(Check("object translation", float(t_res.max()), LIMITS["object translation"],
                        f"node {m.nk + m.support + int(np.argmax(t_res))}"))
    checks.append(Check("object rotation", float(r_res.max()), LIMITS["object rotation"],
                        f"node {m.nk + m.support + int(np.argmax(r_res))}"))
    for name, (depth, where) in contact_audit.penetration(m, _Spline(m)).items():
        checks.append(Check(name, depth, LIMITS[name], where))
    contacts = contact_audit.contact_checks(m)
    for name in ("friction cone (object normal)", "friction cone (digit normal)"):
        checks.append(Check(name, contacts[name][0], LIMITS[name], contacts[name][1]))
    edge, where = contacts["edge distance"]
    checks.append(Check("edge margin", max(0.0, -edge), LIMITS["edge margin"],
                        f"{where}: {1e3 * edge:+.2f} mm beyond the margin" if np.isfinite(edge) else "no edges"))
    for name in ("soft contact axis", "torsional friction"):
        checks.append(Check(name, contacts[name][0], LIMITS[name], contacts[name][1] if m.soft else "hard contacts"))
    return AuditReport(solution.scenario, solution.objective, checks, details)


def solution_directories(path: str | Path) -> list[Path]:
    """A solution directory itself, or every solution directory below a study directory."""
    path = Path(path)
    if (path / "metadata.json").is_file():
        return [path]
    found = sorted(p.parent for p in path.rglob("metadata.json"))
    if not found:
        raise FileNotFoundError(f"{path}: no saved grasp solution (metadata.json) in it or below it")
    return found


def audit_table(reports: list[tuple[str, AuditReport]]) -> str:
    """A Markdown table: one row per solution, one column per check, the verdict last."""
    names = list(LIMITS)
    head = "| solution | " + " | ".join(f"{n} (<= {_limit_text(n)})" for n in names) + " | verdict |"
    lines = [head, "|" + "---|" * (len(names) + 2)]
    for label, r in reports:
        cells = []
        for n in names:
            c = r.check(n)
            value = f"{_SCALE[_UNITS[n]](c.value):.{1 if _UNITS[n] == 'deg' else 2}f}" if n in _UNITS else f"{c.value:.2g}"
            cells.append(value if c.passed else f"**{value}**")
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {'passes' if r.passed else 'fails'} |")
    return "\n".join(lines)


def _limit_text(name: str) -> str:
    limit, unit = LIMITS[name], _UNITS.get(name)
    return f"{_SCALE[unit](limit):.2g} {unit}" if unit else f"{limit:g}"


def write_audit(reports: list[tuple[str, AuditReport]], out: Path) -> Path:
    """``audit.json`` (every check of every solution) in ``out``; returns the path."""
    path = Path(out) / "audit.json"
    path.write_text(json.dumps({label: r.to_dict() for label, r in reports}, indent=2, default=float))
    return path
