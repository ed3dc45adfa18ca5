"""Mesh refinement: the same grasp at N, 2N, 4N ... nodes per phase (issue 22).

``refine(scenario, objective, levels)`` solves the scenario's OCP at its default grid
(J0 from the kinematic guess, then ``objective`` from J0, as a study does), then at twice
and four times the nodes per phase, each level warm-started from the coarser solution
interpolated onto the finer grid (:func:`interpolate`). The bounds that are per step are
rescaled so that every level poses the same continuous problem, for ``f = 2^level``: the
rotation per step (a velocity bound) by ``1 / f``, its change (an acceleration bound) by
``1 / f^2``, the jerk bound by ``1 / f^3``, the landing bound (a deceleration) by ``1 / f^2``
over ``f`` times the steps, the event ramps over ``f`` times the steps of the same smooth
speed bound (``ramp_substeps``; ``dmocc.grasp._ramp``), the support steps by ``f``, and the smoothing's weights per step
(its curvature part by ``f^2``, its start part by ``1 / f``). Every level minimises the weighted sum
level 0 minimised: its objective and smoothing terms keep level 0's scaling (otherwise scaled
by their values at each level's start, they weighed the smoothing against J2 up to twice as
much from one level to the next, ``GraspProblem.solve(scaling=)``).

J3 (eq. 4.49) is a sum over the manipulation nodes, not an integral: it grows with the node
count, so levels compare it per node (J3 / (N_m + 1)); J1 and J4 are taken at the closure node
and J2 is an integral, so they compare as they are.

Between consecutive levels it reports the relative change of the objective values and of
the phase durations, and the joint trajectories' and torques' differences at the coarse
level's nodes (which are nodes of the finer one): RMS and largest joint-angle difference,
and the largest torque difference over the joint's torque range.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dmocc.scenario import Scenario, with_values


@dataclass
class LevelChange:
    """How a level's solution differs from the next coarser one's."""

    objective: str  # the objective both levels minimise
    objectives: dict  # name -> relative change of J_i(X) (J3 per node)
    durations: tuple[float, float]  # relative change of T_k, T_m
    joint_rms: float  # rad, over all joints and the coarse nodes
    joint_max: float  # rad
    torque_max: float  # largest |tau_fine - tau_coarse| over the joint's torque range

    def converged(self, objective_tol: float = 0.05, joint_rms_tol: float = np.radians(2.0)) -> bool:
        """Issue 22's criterion: the minimised objective and the durations within 5 %, the joints
        within 2 deg RMS (the other objectives are reported: an objective nobody minimises, J2
        of a J3 solution say, need not converge)."""
        changes = [abs(self.objectives[self.objective])] + [abs(v) for v in self.durations]
        return max(changes) < objective_tol and self.joint_rms < joint_rms_tol


def refined(scenario: Scenario, factor: int) -> Scenario:
    """``scenario`` with ``factor`` times the nodes per phase and its per-step bounds
    rescaled to the same velocities, accelerations and support time."""
    return with_values(scenario, {
        "nodes_reaching": scenario.nodes_reaching * factor,
        "nodes_manipulation": scenario.nodes_manipulation * factor,
        "max_step_rotation": scenario.max_step_rotation / factor,
        "max_step_acceleration": scenario.max_step_acceleration / factor**2,
        "max_step_jerk": scenario.max_step_jerk / factor**3,
        "support_steps": scenario.support_steps * factor,
        "landing_step": scenario.landing_step / factor**2,
        "landing_steps": scenario.landing_steps * factor,
        # the event ramps: the same speed bound, integrated over steps 1 / f as long
        "ramp_steps": scenario.ramp_steps * factor,
        "ramp_substeps": scenario.ramp_substeps * factor,
        "ramp_step": scenario.ramp_step,
        "lift_off_step": scenario.lift_off_step,
        # the smoothing's curvature, sum (d2 tau)^2 / h ~ h^2 int tau''^2, and the start term,
        # (tau_0 - G)^2 / h: the same continuous terms
        "curvature_weight": scenario.curvature_weight * factor**2,
        "start_weight": scenario.start_weight / factor,
    })


def _phase_times(nk: int, nm: int, T: np.ndarray) -> np.ndarray:
    return np.concatenate([np.linspace(0.0, T[0], nk + 1), T[0] + np.linspace(0.0, T[1], nm + 1)[1:]])


def interpolate(solution, problem) -> dict[str, np.ndarray]:
    """The variables of ``solution`` on the grid of ``problem`` (same phase durations):
    joint angles, torques and contact multipliers linear in time within each phase, the
    object's centre linear and its rotation by Slerp, the contact points unchanged."""
    v = solution.variables
    T = np.asarray(v["T"], float)
    nk_c, nm_c = int(solution.info["N_k"]), int(solution.info["N_m"])
    t_c = _phase_times(nk_c, nm_c, T)
    t_f = _phase_times(problem.nk, problem.nm, T)

    def per_phase(values: np.ndarray, coarse: np.ndarray, fine: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(fine, coarse, values[:, j]) for j in range(values.shape[1])], axis=1)

    out = {name: np.array(value, float) for name, value in v.items()}
    for name in ("theta", "tau"):
        out[name] = per_phase(np.asarray(v[name], float), t_c, t_f)
    # manipulation nodes k..N: multipliers; object at k+1..N (its start is fixed before)
    t_cm, t_fm = t_c[nk_c:], t_f[problem.nk:]
    out["lam"] = per_phase(np.asarray(v["lam"], float), t_cm, t_fm)
    q_c = np.asarray(solution.derived["q_obj"], float)[nk_c:]
    rots = Rotation.from_matrix(np.stack([q[3:12].reshape(3, 3).T for q in q_c]))
    from scipy.spatial.transform import Slerp

    R = Slerp(t_cm, rots)(np.clip(t_fm, t_cm[0], t_cm[-1])).as_matrix()
    centre = per_phase(q_c[:, :3], t_cm, t_fm)
    q_f = np.concatenate([centre, np.stack([r.T.ravel() for r in R])], axis=1)
    out["q_obj"] = q_f[1:]
    return out


def compare(coarse, fine) -> LevelChange:
    """The differences of ``fine`` from ``coarse`` at the coarse nodes."""
    step = int(fine.info["N_k"]) // int(coarse.info["N_k"])
    th_c, th_f = np.asarray(coarse.variables["theta"], float), np.asarray(fine.variables["theta"], float)[::step]
    tau_c, tau_f = np.asarray(coarse.variables["tau"], float), np.asarray(fine.variables["tau"], float)[::step]
    scale = np.maximum(np.ptp(tau_c, axis=0), 0.01 * np.asarray(coarse.info["torque_bounds"], float))
    def per_node(solution, name):  # J3 sums over the manipulation nodes (eq. 4.49)
        value = solution.objectives[name]
        return value / (int(solution.info["N_m"]) + 1) if name == "J3" else value

    rel = {name: (per_node(fine, name) - per_node(coarse, name)) / max(abs(per_node(coarse, name)), 1e-12)
           for name in coarse.objectives}
    dur = tuple((f - c) / c for c, f in zip(coarse.durations, fine.durations))
    diff = th_f - th_c
    return LevelChange(objective=fine.objective, objectives=rel, durations=dur, joint_rms=float(np.sqrt(np.mean(diff**2))),
                       joint_max=float(np.abs(diff).max()), torque_max=float((np.abs(tau_f - tau_c) / scale).max()))


def refine(scenario: Scenario, objective: str = "J2", levels: int = 3, out: str | Path | None = None,
           log=print) -> tuple[list, list[LevelChange]]:
    """Solve ``objective`` at ``levels`` grids (N, 2N, 4N, ...): the solutions and the
    changes between consecutive levels (see the module docstring). With ``out``, each
    level's solution is saved in ``out/level_<L>`` and the report in ``refine.md`` and
    ``refine.json``."""
    from dmocc.audit import audit

    solutions, changes, t0 = [], [], time.perf_counter()
    for level in range(levels):
        factor = 2**level
        sc = refined(scenario, factor)
        log(f"[level {level}] N_k = {sc.nodes_reaching}, N_m = {sc.nodes_manipulation}: building ...")
        problem = sc.problem()
        if level == 0:
            start = problem.solve("J0")
            log(f"[level 0] J0: {start.status}, {start.iterations} iterations ({time.perf_counter() - t0:.0f} s)")
            guess = start if objective != "J0" else None
        else:
            guess = interpolate(solutions[-1], problem)
        # every level minimises the level-0 weighted sum (the terms scaled as level 0 was)
        sol = problem.solve(objective, initial_guess=guess, scaling=solutions[0] if solutions else None)
        sol.audit = audit(sol, problem.model)
        sol.info["audit"] = sol.audit.to_dict()
        log(f"[level {level}] {objective}: {sol.status}, {sol.iterations} iterations, {sol.solve_time:.1f} s; "
            f"audit {sol.audit.verdict()} ({time.perf_counter() - t0:.0f} s elapsed)")
        if out is not None:
            sol.save(Path(out) / f"level_{level}")
        if solutions:
            changes.append(compare(solutions[-1], sol))
        solutions.append(sol)
    if out is not None:
        write_report(scenario, objective, solutions, changes, Path(out))
    return solutions, changes


def report(scenario: Scenario, objective: str, solutions: list, changes: list[LevelChange]) -> str:
    """The refinement study as Markdown."""
    lines = [f"# Mesh refinement: {scenario.name}, {objective}", "",
             "| level | N_k + N_m | success | iterations | solve (s) | " + objective + " | T_k (s) | T_m (s) | audit |",
             "|---|---|---|---|---|---|---|---|---|"]
    for level, s in enumerate(solutions):
        lines.append(f"| {level} | {s.info['N_k']} + {s.info['N_m']} | {s.success} | {s.iterations} | "
                     f"{s.solve_time:.1f} | {s.objectives[objective]:.5g} | {s.durations[0]:.4f} | "
                     f"{s.durations[1]:.4f} | {s.audit.verdict()} |")
    lines += ["", "Changes from the next coarser level (at its nodes):", "",
              "| levels | " + objective + " | T_k | T_m | joints RMS (deg) | joints max (deg) | torques max "
              "(of range) | converged (< 5 %, < 2 deg RMS) |", "|---|---|---|---|---|---|---|---|"]
    for level, c in enumerate(changes, start=1):
        lines.append(f"| {level - 1} -> {level} | {100 * c.objectives[objective]:+.2f} % | "
                     f"{100 * c.durations[0]:+.2f} % | {100 * c.durations[1]:+.2f} % | "
                     f"{np.degrees(c.joint_rms):.2f} | {np.degrees(c.joint_max):.2f} | {c.torque_max:.3f} | "
                     f"{'yes' if c.converged() else 'no'} |")
    return "\n".join(lines) + "\n"


def write_report(scenario: Scenario, objective: str, solutions: list, changes: list[LevelChange], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "refine.md").write_text(report(scenario, objective, solutions, changes))
    (out / "refine.json").write_text(json.dumps({
        "scenario": scenario.name, "objective": objective,
        "levels": [{"N_k": s.info["N_k"], "N_m": s.info["N_m"], "success": s.success, "iterations": s.iterations,
                    "solve_time": s.solve_time, "objectives": s.objectives, "durations": s.durations,
                    "audit": s.audit.verdict()} for s in solutions],
        "changes": [{**asdict(c), "converged": c.converged()} for c in changes]}, indent=2, default=float))
