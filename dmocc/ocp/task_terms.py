"""Terms of the grasping OCP that come from the task: the hand at rest at its events (the
event ramps), the final object bounds of a lift or a move, and the final turn of the object
(thesis eq. 4.42, 4.45). Free functions of a ``GraspProblem`` that add to its program."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hand_models.rotations import rotation_about


def ramp(j: int, substeps: int) -> float:
    """The bound of the j-th step from an event, in ramp steps: the integral over the step of
    the speed bound ``t^2 + t + 1/6`` (``t`` in default steps, ``substeps`` steps per default
    step), ``F(j / m) - F((j - 1) / m)`` with ``F(t) = t (t + 1) (2 t + 1) / 6``. On the default
    grid that is ``j^2`` exactly (``F(j)`` is the sum of the first ``j`` squares); on a finer
    one (``dmocc.refine``) the same bound on speed."""
    def F(t: float) -> float:
        return t * (t + 1.0) * (2.0 * t + 1.0) / 6.0

    return F(j / substeps) - F((j - 1) / substeps)


def event_ramps(problem, prog, theta, qo) -> None:
    """The hand at rest at its events, with a continuous acceleration: over the
    ``ramp_steps`` steps after the start and after the lift-off, and before the closure and
    before the end, every joint turns by at most ``j^2 ramp_step`` in the j-th step from the
    event, and at the lift-off the object's centre moves by at most ``j^2 lift_off_step``:
    the integrals over the steps of a speed bound that grows smoothly from the event
    (``ramp``), so that a grid ``ramp_substeps`` times finer (``dmocc.refine``) poses the
    same bound. (Holding each step's bound over the finer grid's steps instead, a staircase
    of speed bounds, made the finer grids decelerate at its steps: the lateral pinch's J2
    rose by 10 % and 5 % from 30 to 60 to 120 nodes.)

    A hand reaching to grasp slows down onto the object and starts a lift from rest; on the
    grid the same bounds keep the velocity kinks out of the events: the damped digits that
    arrived at 0.2-0.4 rad/s and stopped within the closure step, the forearm that stopped
    there and started within one step at the lift-off, and the joints still moving at the
    last step, were 0.13-0.21 of a torque range off the RNEA of a spline through the nodes
    (palmar and lateral pinch, 30 + 30 nodes)."""
    sc, k, N, S = problem.scenario, problem.nk, problem.N, problem.support
    L = sc.ramp_steps
    if L == 0:
        return
    ramp_step = np.radians(sc.ramp_step)
    # (first step, direction): after the start, before the closure, after the lift-off, before the end
    events = (("start", 0, 1), ("closure", k - 1, -1), ("lift-off", k + S, 1), ("end", N - 1, -1))
    for name, first, direction in events:
        for j in range(1, L + 1):
            n = first + direction * (j - 1)
            bound = ramp(j, sc.ramp_substeps) * ramp_step
            prog.add_constraint(theta[n + 1, :].T - theta[n, :].T, -bound, bound, group=f"rest at the {name}",
                                label=f"step {n}")
    if problem.synergy_nodes and problem.synergy_nodes[-1] < k:
        _synergy_switch_ramp(problem, prog, theta, problem.synergy_nodes[-1], ramp_step)
    for j in range(1, L + 1):
        n = k + S + j - 1
        # in units of lift_off_step: in metres the bound, 2.5e-9 m^2 in the first step, is the
        # solver's tolerance, and the object moved 18-33 % more than the ramp allows
        prog.add_constraint(ca.sumsqr((qo(n + 1)[0:3] - qo(n)[0:3]) / sc.lift_off_step), -np.inf,
                            ramp(j, sc.ramp_substeps) ** 2, group="lift-off", label=f"step {n}")


def _synergy_switch_ramp(problem, prog, theta, switch: int, ramp_step: float) -> None:
    """The hybrid reach's switch (thesis eq. 6.9) as an event: the fingers leave the synergy
    subspace from rest, their step out of it (its components on an orthonormal basis of the
    subspace's complement in the fingers' joint space) at most ``j^2 ramp_step`` in the j-th
    step after the last synergy node. Without it the fingers' jerk out of the subspace jumped
    from 0.03 to 0.28 deg per step^3 (the bound, 0.30) at the switch, and the wrist's torque
    turned there: torque oscillation 0.17 and RNEA 0.16 of its range (tripod_sphere, n_z = 5,
    10 hybrid nodes, J2)."""
    sc, k = problem.scenario, problem.nk
    fingers = np.where(~problem.arm)[0]
    u, sv, _ = np.linalg.svd(problem.synergy_basis[fingers], full_matrices=True)
    complement = ca.DM(u[:, int(np.sum(sv > 1e-9 * sv.max())):].T)
    for j in range(1, sc.ramp_steps + 1):
        n = switch + j - 1
        if n + 1 > k:
            break
        bound = ramp(j, sc.ramp_substeps) * ramp_step
        prog.add_constraint(complement @ (theta[n + 1, list(fingers)].T - theta[n, list(fingers)].T), -bound, bound,
                            group="rest at the synergy switch", label=f"step {n}")


def final_object_bounds(problem) -> tuple[list[float], list[float]]:
    """Bounds on the final object configuration (position rows 0-2) from the task."""
    task = problem.scenario.task
    start = problem.q_obj_start[:3]
    lo, hi = [-3.0] * 3, [3.0] * 3
    if "lift" in task:
        lo[2] = start[2] + float(task["lift"])
    if "move" in task:
        target = start + np.asarray(task["move"], float)
        tol = float(task.get("move_tolerance", 0.005))
        lo, hi = list(target - tol), list(target + tol)
    return lo, hi


def task_constraints(problem, prog, qo_final, turn) -> None:
    """Object manipulation constraints (eq. 4.42/4.45): a final turn of the object, its
    director within the tolerance of the turned one (``turn``: that director and the
    cosine of the tolerance, parameters: ``turn_target``)."""
    if "turn" in problem.scenario.task:
        k = int(problem.scenario.task.get("turn_director", 1)) - 1
        prog.add_constraint(ca.dot(qo_final[3 + 3 * k:6 + 3 * k], turn[0:3]) - turn[3],
                            0.0, np.inf, group="object manipulation", label="final turn")


def turn_target(problem) -> np.ndarray:
    """The task's turned director (``turn_director`` of the object's start orientation
    turned by ``turn`` about ``turn_axis``) and the cosine of ``turn_tolerance``; zeros
    without a turn."""
    task = problem.scenario.task
    if "turn" not in task:
        return np.zeros(4)
    axis = np.asarray(task["turn_axis"], float)
    target = rotation_about(axis / np.linalg.norm(axis), np.radians(task["turn"])) @ problem.obj_rotation
    k = int(task.get("turn_director", 1)) - 1
    return np.append(target[:, k], np.cos(np.radians(task.get("turn_tolerance", 5))))
