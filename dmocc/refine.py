"""Mesh refinement: the same grasp at N, 2N, 4N ... nodes per phase (issue 22).

``refine(scenario, objective, levels)`` solves the scenario's OCP at its default grid
(J0 from the kinematic guess, then ``objective`` from J0, as a study does), then at twice
and four times the nodes per phase, each level warm-started from the coarser solution
interpolated onto the finer grid (:func:`interpolate`). The bounds that are per step are
rescaled so that every level poses the same continuous problem, for ``f = 2^level``: the
rotation per step (a velocity bound) by ``1 / f``, its change (an acceleration bound) by
``1 / f^2``, the jerk bound by ``1 / f^3``, the landing bound (a deceleration) by ``1 / f^2``
over ``f`` times the steps, the event ramps over ``f`` times the steps of the same smooth
speed bound (``ramp_substeps``; ``dmocc.ocp.task_terms.ramp``), the support steps by ``f``, and the smoothing's weights per step
(its curvature part by ``f^2``, its start part by ``1 / f``). Every level minimises the weighted sum
level 0 minimised: its objective and smoothing terms keep level 0's scaling (otherwise scaled
by their values at each level's start, they weighed the smoothing against J2 up to twice as
much from one level to the next, ``GraspProblem.solve(scaling=)``).

J3 (eq. 4.49) is a sum over the manipulation nodes, not an integral: it grows with the node
count, so levels compare it per node (J3 / (N_m + 1)); J1 and J4 are taken at the closure node
and J2 is an integral, so they compare as they are.

A finer grid can find another local optimum than the coarser one's warm start leads to (the
tip pinch's J3 at 120 + 120 nodes: 17 % lower, 15 deg of joint motion away). Levels on
different branches of the objective say nothing about the discretisation, so where a finer
level's objective is lower than its coarser one's and the two have not converged, the
coarser level is solved again from the finer solution restricted to its grid (the same
:func:`interpolate`), from the finest level down; the lower of the two coarse solutions is
kept, and the report names the levels that were solved again.

An interpolated start can also lead nowhere: the soft tip pinch's J3 at 120 + 120 nodes left
its start (7e-3 off its constraints) for violations of 1e-2 to 1.5 and had not finished after
100 minutes, while from that level's J2 solution it took 88 iterations. So a level of an
objective other than J0 and J2 starts from the interpolant moved onto its constraints first
(up to :data:`PROJECTION_STEPS` steps of the least-norm Newton projection,
``MathematicalProgram.project``: the lateral pinch's J3 interpolant at 120 + 120 nodes, 2.0e-2
off its constraints, came within 3.9e-4 of them; J3 from there took 153 iterations, on the coarse
level's branch, where from the interpolant itself IPOPT had cycled for 400 iterations and the
path below found another optimum, 4.8 deg RMS away). That first attempt has
:data:`FIRST_ATTEMPT_ITER` iterations and
:data:`FIRST_ATTEMPT_WALL` seconds; if it fails, the level solves
J2 at the coarser level from its solution, J2 here from that interpolated (the path of ``dmocc
refine --objective J2``, which converged in every bundled scenario; J2 at 120 nodes from the J3
interpolant spent 240 s in one iteration) and the objective from it (its report names the
start "via J2").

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
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from dmocc.audit import audit
from dmocc.ocp import objectives
from dmocc.ocp.problem import GraspProblem
from dmocc.results import ResultFileError
from dmocc.scenario import Scenario, with_values
from dmocc.solution import GraspSolution
from hand_models.rotations import director_rotation

# iterations and wall time (s) of a level's first attempt from the interpolated start before the
# start via J2 at that level (the levels that converged from their interpolants took 28-337
# iterations; the soft tip pinch's J3 at 120 + 120 nodes spent 370 s in its 24th iteration)
FIRST_ATTEMPT_ITER = 400
FIRST_ATTEMPT_WALL = 1200.0
# Newton projection steps of that start (each one factorisation of the constraints' Jacobian;
# 16 took the lateral pinch's J3 interpolant at 120 + 120 nodes from 2.0e-2 to 4.0e-4 in 62 s)
PROJECTION_STEPS = 16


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
    """The variables of ``solution`` on the grid of ``problem`` (same phase durations), onto
    a finer grid or a coarser one: joint angles, torques and contact multipliers by cubic
    splines within each phase, the object's centre by a cubic spline and its rotation by a
    rotation spline (scipy's ``RotationSpline``), the contact points unchanged.

    Cubic, not linear: on twice the nodes a linear interpolant puts all of a coarse step's
    change of velocity at the coarse node, which leaves the DEL rows' inertial terms off
    there (the lateral pinch's J2 start at 120 + 120 nodes: 0.36 against 0.010 with the
    splines); from the linear start that solve wandered for over 45 minutes."""
    v = solution.variables
    T = np.asarray(v["T"], float)
    nk_c, nm_c = int(solution.info["N_k"]), int(solution.info["N_m"])
    t_c = _phase_times(nk_c, nm_c, T)
    t_f = _phase_times(problem.nk, problem.nm, T)
    reach_c, reach_f = slice(0, nk_c + 1), slice(0, problem.nk + 1)
    manip_c, manip_f = slice(nk_c, None), slice(problem.nk, None)

    def spline(values: np.ndarray, coarse: np.ndarray, fine: np.ndarray) -> np.ndarray:
        return CubicSpline(coarse, values, axis=0)(np.clip(fine, coarse[0], coarse[-1]))

    def per_phase(values: np.ndarray) -> np.ndarray:  # the closure node ends one phase, starts the next
        reaching = spline(values[reach_c], t_c[reach_c], t_f[reach_f])
        return np.concatenate([reaching, spline(values[manip_c], t_c[manip_c], t_f[manip_f])[1:]])

    out = {name: np.array(value, float) for name, value in v.items()}
    for name in ("theta", "tau"):
        out[name] = per_phase(np.asarray(v[name], float))
    # manipulation nodes k..N: multipliers; object at k+1..N (its start is fixed before)
    t_cm, t_fm = t_c[manip_c], np.clip(t_f[manip_f], t_c[nk_c], t_c[-1])
    out["lam"] = spline(np.asarray(v["lam"], float), t_cm, t_fm)
    q_c = np.asarray(solution.derived["q_obj"], float)[nk_c:]
    rots = Rotation.from_matrix(np.stack([director_rotation(q) for q in q_c]))
    R = RotationSpline(t_cm, rots)(t_fm).as_matrix()
    centre = spline(q_c[:, :3], t_cm, t_fm)
    q_f = np.concatenate([centre, np.stack([r.T.ravel() for r in R])], axis=1)
    out["q_obj"] = q_f[1:]
    return out


def _per_node(solution, name: str) -> float:
    """An objective value comparable between grids: J3 sums over the manipulation nodes
    (eq. 4.49), so per node; the others as they are."""
    value = solution.objectives[name]
    return value / (int(solution.info["N_m"]) + 1) if objectives.get(name).per_node else value


def compare(coarse, fine) -> LevelChange:
    """The differences of ``fine`` from ``coarse`` at the coarse nodes."""
    step = int(fine.info["N_k"]) // int(coarse.info["N_k"])
    th_c, th_f = np.asarray(coarse.variables["theta"], float), np.asarray(fine.variables["theta"], float)[::step]
    tau_c, tau_f = np.asarray(coarse.variables["tau"], float), np.asarray(fine.variables["tau"], float)[::step]
    scale = np.maximum(np.ptp(tau_c, axis=0), 0.01 * np.asarray(coarse.info["torque_bounds"], float))
    rel = {name: (_per_node(fine, name) - _per_node(coarse, name)) / max(abs(_per_node(coarse, name)), 1e-12)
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
    ``refine.json``; run again on the same ``out``, it takes the levels saved there (of the
    same scenario and objective) as they are and solves only the rest."""
    solutions, problems, t0 = [], [], time.perf_counter()
    for level in range(levels):
        sc = refined(scenario, 2**level)
        log(f"[level {level}] N_k = {sc.nodes_reaching}, N_m = {sc.nodes_manipulation}: building ...")
        problem = GraspProblem(sc)
        saved = _saved_level(out, level, problem, objective, log)
        if saved is not None:  # an interrupted run resumed: the level as it was solved
            problems.append(problem)
            solutions.append(saved)
            continue
        if level == 0:
            start = problem.solve("J0")
            log(f"[level 0] J0: {start.status}, {start.iterations} iterations ({time.perf_counter() - t0:.0f} s)")
            guess = start if objective != "J0" else None
        else:
            guess = interpolate(solutions[-1], problem)
        # every level minimises the level-0 weighted sum (the terms scaled as level 0 was)
        via = level > 0 and objective not in ("J0", "J2")
        if via:
            guess = _projected(problem, guess, level, log)
        sol = _solve_level(problem, objective, guess, solutions[0] if solutions else None,
                           (f"level {level - 1}, interpolated" + " and projected" * via) if level else "J0's solution",
                           {"max_iter": FIRST_ATTEMPT_ITER, "max_wall_time": FIRST_ATTEMPT_WALL} if via else None)
        if via and not sol.success:
            log(f"[level {level}] {objective} from the projected interpolant: {sol.status} after {sol.iterations} "
                f"iterations; solving J2 at level {level - 1} from its {objective}, J2 here from that interpolated, "
                f"then {objective} from J2's solution ...")
            coarse = problems[-1].solve("J2", initial_guess=solutions[-1], progress=True)
            j2 = problem.solve("J2", initial_guess=interpolate(coarse, problem), progress=True)
            log(f"[level {level}] J2: {coarse.iterations} iterations at level {level - 1}, {j2.status}, "
                f"{j2.iterations} iterations here")
            first = sol
            # J2's values, not the solution: IPOPT then takes a guess's settings (dmocc.ocp.solve_strategy);
            # with a solution's, the soft tip pinch's J3 left this start for violations of 9e-2
            sol = _solve_level(problem, objective, j2.variables, solutions[0],
                               f"level {level - 1}, via J2 at levels {level - 1} and {level}")
            sol.iterations += first.iterations + coarse.iterations + j2.iterations
            sol.solve_time += first.solve_time + coarse.solve_time + j2.solve_time
        if out is not None:
            sol.save(Path(out) / f"level_{level}")
        log(f"[level {level}] {objective}: {sol.status}, {sol.iterations} iterations, {sol.solve_time:.1f} s; "
            f"audit {sol.audit.verdict()} ({time.perf_counter() - t0:.0f} s elapsed)")
        problems.append(problem)
        solutions.append(sol)
    weights = solutions[0]
    for level in range(levels - 2, -1, -1):  # coarser levels on the finer levels' branch
        here, finer = solutions[level], solutions[level + 1]
        if not finer.success or compare(here, finer).converged() or _per_node(finer, objective) >= _per_node(here, objective):
            continue
        log(f"[level {level}] level {level + 1} found a lower {objective} ({_per_node(finer, objective):.5g} against "
            f"{_per_node(here, objective):.5g}{' per node' if objectives.get(objective).per_node else ''}): solving again from it ...")
        again = _solve_level(problems[level], objective, interpolate(finer, problems[level]), weights,
                             f"level {level + 1}, restricted")
        lower = again.success and _per_node(again, objective) < _per_node(here, objective)
        log(f"[level {level}] {objective} from level {level + 1}: {again.status}, {again.iterations} iterations, "
            f"{_per_node(again, objective):.5g}: {'kept' if lower else 'not lower, the first solution kept'} "
            f"({time.perf_counter() - t0:.0f} s elapsed)")
        if lower:
            solutions[level] = again
            if out is not None:
                again.save(Path(out) / f"level_{level}")
    changes = [compare(c, f) for c, f in zip(solutions, solutions[1:])]
    if out is not None:
        write_report(scenario, objective, solutions, changes, Path(out))
    return solutions, changes


def _saved_level(out, level: int, problem, objective: str, log):
    """The solution a previous run saved in ``out/level_<level>``, if it is a successful
    solution of ``objective`` for this level's problem (same scenario digest), audited again;
    else None."""

    path = Path(out) / f"level_{level}" if out is not None else None
    if path is None or not (path / "metadata.json").is_file():
        return None
    try:
        sol = GraspSolution.load(path)
    except ResultFileError as err:
        log(f"[level {level}] {err}: solving it again")
        return None
    if sol.scenario_digest != problem.scenario.digest or sol.objective != objective or not sol.success:
        log(f"[level {level}] {path} holds another problem's or a failed solution: solving it again")
        return None
    sol.audit = audit(sol, problem.model)
    log(f"[level {level}] {objective} from {path} (a previous run): {sol.iterations} iterations; "
        f"audit {sol.audit.verdict()}")
    return sol


def _projected(problem, values: dict, level: int, log) -> dict:
    """``values`` moved towards ``problem``'s constraints (``MathematicalProgram.project``)."""
    program = problem.program
    x = problem.pack(values)
    t0 = time.perf_counter()
    polish = program.project(x, max_steps=PROJECTION_STEPS)
    before = program.evaluate(x).max_violation
    log(f"[level {level}] the interpolant projected onto the constraints: violation {before:.1e} -> "
        f"{polish.violation:.1e} in {polish.steps} Newton steps ({time.perf_counter() - t0:.0f} s)")
    return program.unpack(polish.x)


def _solve_level(problem, objective: str, guess, weights, origin: str, options: dict | None = None):
    """One level's solve from ``guess`` (``origin``: where it came from), audited."""

    sol = problem.solve(objective, initial_guess=guess, scaling=weights, progress=True, options=options)
    sol.audit = audit(sol, problem.model)
    sol.info["audit"] = sol.audit.to_dict()
    sol.info["refine_start"] = origin
    return sol


def report(scenario: Scenario, objective: str, solutions: list, changes: list[LevelChange]) -> str:
    """The refinement study as Markdown."""
    lines = [f"# Mesh refinement: {scenario.name}, {objective}", "",
             "| level | N_k + N_m | start | success | iterations | solve (s) | " + objective + " | T_k (s) | T_m (s) | audit |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for level, s in enumerate(solutions):
        lines.append(f"| {level} | {s.info['N_k']} + {s.info['N_m']} | {s.info.get('refine_start', '')} | "
                     f"{s.success} | {s.iterations} | "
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
                    "start": s.info.get("refine_start"), "solve_time": s.solve_time, "objectives": s.objectives,
                    "durations": s.durations,
                    "audit": s.audit.verdict()} for s in solutions],
        "changes": [{**asdict(c), "converged": c.converged()} for c in changes]}, indent=2, default=float))
