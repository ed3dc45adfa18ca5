"""The kinematic grasp posture at the closure event and the start posture it implies (thesis
4.4: the closure constraints at node ``k``, eq. 3.9-3.11, 3.31-3.36, 4.39-4.41, 4.44).

``closure_posture(problem)`` solves a small NLP for joint angles and contact points that
satisfy the closure constraints with comfortable fingers; the OCP starts from it (its start
posture opens the digits of that posture) and poses the same ``closure_constraints`` at node
``k``. Free functions of a :class:`dmocc.ocp.problem.GraspProblem`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from dmocc.contacts import coincidence_rows
from dmocc.ocp.geometry import CLEARANCE_DEPTH
from dmocc.program import MathematicalProgram
from hand_models.objects import Box


def closure_posture(problem) -> dict:
    """A kinematic grasp posture: joint angles, contact points (and the object position
    when the scenario says ``position = "auto"``) satisfying the closure constraints,
    with the finger joints as comfortable as possible (a small NLP). Solved twice: with
    the contact constraints alone, then from there with the digits' alignment and
    clearance at the closure and at the start posture (the start opens the digits of
    this posture, so it must clear the object too). The clearance rows enter first with
    slacks at an exact (l1) penalty, which finds a clear posture where one starting
    inside the object would stall (the palmar pinch), then without them."""
    posture = _solve_closure(problem, None, "contacts")
    for stage in ("alignment", "elastic", "clearance"):
        posture = _solve_closure(problem, posture, stage)
    return posture


def _solve_closure(problem, start: dict | None, stage: str) -> dict:
    sc, model, geo = problem.scenario, problem.model, problem.geometry
    full = start is not None
    prog = MathematicalProgram("closure posture")
    span = problem.upper - problem.lower
    scale = span.copy()  # of the comfort term: a mount's limits are no range of motion, but the
    if problem.model.floating_base:  # hand's size and a radian scale its translations and turns
        scale[problem.model.joints[0].dofs] = [0.1, 0.1, 0.1, 1.0, 1.0, 1.0]
    mid = (problem.upper + problem.lower) / 2
    ref = mid.copy()
    for name, deg in sc.task.get("arm_posture", {}).items():
        ref[problem.joint_index(name)] = np.radians(deg)
    theta = prog.new_variables("theta", (model.nu,), problem.lower + 0.02 * span, problem.upper - 0.02 * span, ref)
    auto = isinstance(sc.object.get("position"), str)
    pos = prog.new_variables("position", (3,), -1.0, 1.0, 0.0) if auto else ca.DM(sc.object["position"])
    rho, rho_o = geo.contact_point_variables(prog)
    q = problem.model.Phi(theta)
    qo = ca.vertcat(pos, ca.vec(ca.DM(problem.obj_rotation)))
    closure_constraints(problem, prog, q, qo, rho, rho_o, theta, geometry=stage)
    if stage in ("elastic", "clearance"):
        rows, _ = geo.clearance_rows(problem.model.Phi(start_from(problem, theta)), qo)
        if stage == "elastic":
            rows = rows + elastic_slack(prog, rows.shape[0], "start")
        prog.add_constraint(rows, CLEARANCE_DEPTH, np.inf, group="digit clearance", label="start posture")
    weights = np.where(problem.arm, 0.3, 1.0)
    prog.add_cost(0.5 * ca.sumsqr(weights * (theta - ref) / scale), "comfort")
    prog.add_cost(0.5 * ca.sumsqr(geo.off_centre(rho_o)), "contacts off their faces' centres")
    if full:
        prog.set_initial_guess(theta, start["theta"])
        prog.set_initial_guess(rho, start["rho"])
        prog.set_initial_guess(rho_o, start["rho_obj"])
        if auto:
            prog.set_initial_guess(pos, start["object_position"])
    elif auto:
        # a first guess for the object: between the contact areas of the reference posture
        q_mid = np.asarray(problem.model.Phi(ca.DM(ref))).ravel()
        centre = np.mean([np.asarray(geo.digit(q_mid, c, np.zeros(3))[0]).ravel() for c in range(problem.nc)],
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


def closure_constraints(problem, prog, q, qo, rho, rho_o, theta, geometry: str = "clearance"):
    """Constraints at the closure node: contact points coincide and lie on both
    surfaces (3.9-3.11, 3.31-3.36), normal and tangential angles (4.39, 4.40),
    contact height (4.41), finger coupling (4.44); ``geometry``: "contacts" (these
    only), "alignment" (and the digits aligned with the object's normals), "elastic"
    (and the digits' clearance with slacks) or "clearance" (and the digits clear of
    the object)."""
    sc, obj, geo = problem.scenario, problem.obj, problem.geometry
    task = sc.task
    normals = []
    shared = geo.shared_bodies() if geometry != "contacts" and isinstance(obj, Box) else {}
    for c in range(problem.nc):
        x, n, _ = geo.digit(q, c, rho[c, :].T)
        prog.add_constraint(coincidence_rows(x, obj, qo, rho_o[c, :].T), group="contact closure", label=f"contact {c}")
        if c in shared:
            # a second contact of a digit on a flat face, the digit aligned with the face at the
            # first: both lie on the digit's line of contact with the face. (On the cylinder and
            # on the face plane instead, the two surfaces would meet tangentially there, and
            # their rows' gradients would be parallel.)
            prog.add_constraint(rho[c, 0:2] - rho[shared[c], 0:2], group="digit surface",
                                label=f"contact {c} on the line of contact {shared[c]}")
        else:
            prog.add_constraint(geo.surfaces[c].surface_row(rho[c, :]), group="digit surface",
                                label=f"contact {c}")
            prog.add_constraint(obj.surface_constraint(rho_o[c, :].T, geo.faces[c]), group="object surface",
                                label=f"contact {c}")
        prog.add_constraint(obj.surface_limits(rho_o[c, :].T, geo.faces[c], geo.edge_margins[c]), -np.inf, 0.0,
                            group="object surface limits", label=f"contact {c}")
        n_obj = obj.contact_frame(qo, rho_o[c, :].T, geo.faces[c])[:, 0]
        if "tangential_angle" in task:
            prog.add_constraint(ca.dot(n, n_obj) - np.cos(np.radians(task["tangential_angle"])), -np.inf, 0.0,
                                group="tangential angle", label=f"contact {c}")
        normals.append(n)
    if geometry != "contacts":
        prog.add_constraint(geo.alignment_rows(q, qo, rho, rho_o), group="contact alignment", label="closure")
    if geometry in ("elastic", "clearance"):
        rows, lower = geo.clearance_rows(q, qo)
        if geometry == "elastic":
            rows = rows + elastic_slack(prog, rows.shape[0], "closure")
        prog.add_constraint(rows, lower, np.inf, group="digit clearance", label="closure")
    if "normal_angle" in task:
        thumbs = [c for c, role in enumerate(problem.contact_roles) if role == "thumb"]
        fingers = [c for c, role in enumerate(problem.contact_roles) if role != "thumb"]
        for t in thumbs:
            for f in fingers:
                prog.add_constraint(ca.dot(normals[t], normals[f]) - np.cos(np.radians(task["normal_angle"])),
                                    -np.inf, 0.0, group="normal angle", label=f"contacts {t}-{f}")
    if "contact_height" in task and problem.scenario.object["shape"] == "cylinder":
        for i in range(problem.nc):
            for j in range(i + 1, problem.nc):
                prog.add_constraint((rho_o[i, 2] - rho_o[j, 2]) ** 2 - task["contact_height"] ** 2, -np.inf, 0.0,
                                    group="contact height", label=f"contacts {i}-{j}")
    for pip, dip, ratio in problem.coupled_pairs():
        prog.add_constraint(theta[dip] - ratio * theta[pip], group="finger coupling", label="closure")


def start_posture(problem) -> np.ndarray:
    """The initial posture: the closure posture with the digits opened."""
    return np.asarray(start_from(problem, ca.DM(problem.closure["theta"])), float).ravel()


def start_from(problem, theta):
    """The start posture of a closure posture ``theta`` (numbers or SX): its arm joints,
    the digits opened to the scenario's ``[start]`` angles (default: the hand
    description's rest posture), the couplings (DIP = 2/3 PIP, eq. 4.44)."""
    rest = problem.description.rest
    values = [theta[i] if problem.arm[i] else rest[name] for i, name in enumerate(problem.joint_names)]
    if "approach" in problem.scenario.task:  # a mount's translations (world axes): a reach to the grasp
        first = problem.model.joints[0].dofs.start
        for axis, offset in enumerate(problem.scenario.task["approach"]):
            values[first + axis] = values[first + axis] + float(offset)
    for name, deg in problem.scenario.start.items():
        values[problem.joint_index(name)] = float(np.radians(deg))
    for pip, dip, ratio in problem.coupled_pairs():
        values[dip] = ratio * values[pip]
    return ca.vertcat(*values)


def elastic_slack(prog, n: int, label: str):
    """``n`` slacks >= 0 added to a program's rows with an exact l1 penalty (1e5 per metre,
    far above the closure posture's comfort cost of order 0.1)."""
    slack = prog.new_variables(f"slack {label}", (n,), 0.0, np.inf, 1e-3)
    prog.add_cost(1e5 * ca.sum1(slack), f"slack {label}")
    return slack
