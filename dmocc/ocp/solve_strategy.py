"""How the grasping OCP is solved: IPOPT's settings by start, the attempts, and the scaling
of the objective terms (``GraspProblem.solve`` is :func:`solve`).

A solve from the default guess (J0) or from a solution (J1-J4 warm-started from J0) runs a
first attempt with the settings of that start and, if it fails within ``_FIRST_MAX_ITER_FROM_GUESS`` (from the guess) or
``_FIRST_MAX_ITER`` iterations, a retry from the same start with the start's other settings; a successful
solution of the same objective is first restarted from its multipliers. Each objective
term is scaled by its value at the start, or by the weights of a solution on another grid
(``scaling``, :mod:`dmocc.refine`).
"""

from __future__ import annotations

import sys

import numpy as np

from dmocc.ocp import objectives
from dmocc.program import GuessMismatch
from dmocc.solution import GraspSolution

# Weight of each of the two smoothing terms (the torque rate of every joint over its torque
# scale, the contact forces' rate over the object's weight; each scaled by its value at the
# start) in every objective. Without them J0, J1, J3 and J4 leave the torques free between what
# the nodes need: the tip pinch at N_k = N_m = 20 had torques off the motion's inverse dynamics
# by up to 97 % of their range (J0) and a replayed reach 470 deg off at closure; with the torque
# rate over the bounds at 1e-2 the median error fell to 0.05 % and the replay at half the reach
# to 1-2 deg (1e-3: the same medians, twice the replay errors). Over the bounds (20 N m for the
# forearm, 1 N m for a thumb joint that works with 0.02 N m) the light joints' torques were
# hardly smoothed: they jumped at closure (RNEA 30-60 % off there); over the spread of their
# gravity torques over the joint ranges 12 %, but the forearm (a 5 N m spread, 0.3 N m used in
# a pinch) then spiked at closure in J2 (RNEA 28 %); hence the torques' range along the guess.
# At 1e-2 the forearm, which J2 leaves out, still decelerated in two steps at the closure node
# and kinked at lift-off in the box grasps (palmar J2: RNEA 17 % of its range off at closure,
# oscillation 0.16); at 1e-1 (with six support steps) 6 % and 0.095.
SMOOTHING = 1e-1


# IPOPT settings by start, measured on the four chapter 5 studies (docs/chapter5_report.md).
# From a kinematic guess (J0, feasibility): the monotone barrier from mu = 1e-2 (44-105
# iterations on the four J0s); the adaptive rule is the retry (before the node-0 coupling row
# went, it solved the soft tip pinch's J0 in 52 iterations where the monotone one crawled past
# 600; as the first attempt its tip pinch X0 sat near the duration bounds, 0.962 s of 1 s, and
# J2 from there did not lengthen the motion). From a solution (J1-J4 warm-started from J0):
# the adaptive rule, with the start pushed at most 1e-6 into its bounds (IPOPT's default 1e-2
# throws a feasible start 8e-2 off its constraints; the adaptive rule sets its own barrier
# parameter: mu_init 1e-4, 1e-3 and IPOPT's 0.1 gave the same 1701 iterations); the retry is the
# monotone barrier from mu = 1e-4. As the first attempt that one solved all 16 warm starts (at
# most 795 iterations) but took 90 s for the 16 against 134 s, and 6 of them over 5 s against
# 3; as the retry it solves the lateral pinch's J4 in 512 iterations, where the adaptive rule
# crawls past 3000 (and IPOPT's default settings, the retry before, took 2788). Since the
# contact-point bounds that touch the digit cylinders went (``GraspGeometry.contact_point_variables``), the
# adaptive first attempt solves all 16 warm starts, at most 400 iterations (lateral J4; 1869
# for the four studies with their J0s); the monotone barrier from mu = 1e-3 as the first
# attempt took 2381 (lateral J4 193, the tip pinches' J4s 425 and 468 against 46 and 83).
_FROM_GUESS = {"mu_strategy": "monotone", "mu_init": 1e-2}
_FROM_GUESS_RETRY = {"mu_strategy": "adaptive"}
# From a solution IPOPT also stops after 3 (not 10) acceptable iterations in a row (errors below
# 1e-5, objective change below 1e-8; dmocc.program): the four studies took 1701 iterations
# against 1869 with the same objective values to three digits (palmar J1 +0.03%); after 1
# the lateral pinch's J2 and J3 ended 2% above their optima.
# The constraint multipliers take the step that least increases the dual infeasibility
# ("safer-min-dual-infeas"), not the primal step (IPOPT's default), so that they follow the
# new objective's optimum instead of lagging behind the primal iterates: the 16 warm starts
# took 1061 iterations against 1511 (the four studies 1251 against 1701; the lateral pinch's
# J4 128 against 321, the palmar pinch's J2 194 against 243 and J3 115 against 170), every
# objective value the same to four digits or lower (the soft tip pinch's J2 0.157 against
# 0.423, the lateral pinch's J2 8.4e-6 against 1.5e-5). "full" took the lateral J4 to 1030
# iterations, and "primal-and-full" the palmar J2 to 294; on the J0s (from the kinematic
# guess) this rule took 37-313 iterations against 24-80.
_FROM_SOLUTION = {"bound_push": 1e-6, "bound_frac": 1e-6, "acceptable_iter": 3,
                  "alpha_for_y": "safer-min-dual-infeas"}
# the retry as measured above: the primal step for the multipliers
_FROM_SOLUTION_RETRY = {**_FROM_SOLUTION, "alpha_for_y": "primal", "mu_strategy": "monotone", "mu_init": 1e-4}
# iterations of the first attempt: the monotone J0 solves that succeeded took 44-224 (17
# studies), the warm-started ones at most 423 (lateral J2; since the bounds went, 400 for
# lateral J4); beyond that IPOPT was crawling. From the guess 1000: the Allegro pinch's J0
# (30 + 30 nodes, damped, 12 k inequalities) converged in 624 iterations in one attempt, where
# the retry from the start after 600 crawled at violations of 1e-2 (2026-12-23)
_FIRST_MAX_ITER = 600
_FIRST_MAX_ITER_FROM_GUESS = 1000
# From a solution of the same objective, with its multipliers (dmocc.program.WARM_START): the
# monotone barrier from mu = 1e-7, at most 150 iterations before the attempts above. The 20
# study solutions re-solved from themselves: 16 stop at iteration 0, four (stopped by IPOPT at
# its acceptable level) take 50-70; from mu = 1e-9 two of those four ran to their cap. Since
# the contact-point bounds went: 13 at iteration 0, six in 32-69, and the soft tip pinch's J1
# (9e-22 at its optimum) fails the restart and takes 15 more (433 for the 20).
_FROM_OPTIMUM = {"mu_strategy": "monotone", "mu_init": 1e-7}
_FROM_OPTIMUM_MAX_ITER = 150


def solve(problem, objective: str = "J0", initial_guess=None, solver: str = "ipopt", options: dict | None = None,
          verbose: bool = False, progress: bool = False, scaling=None):
    """``problem.solve(...)`` (:meth:`dmocc.ocp.problem.GraspProblem.solve`, which documents it)."""

    given = objectives.weights(objective, problem.objective_names)
    if initial_guess is None:
        values = problem.default_initial_guess()
    elif isinstance(initial_guess, dict):
        values = initial_guess
    else:
        values = initial_guess.variables
    try:
        x0 = problem.pack(values)
    except GuessMismatch as err:
        origin = ""
        if hasattr(initial_guess, "scenario"):
            info = initial_guess.info
            origin = f" from scenario {initial_guess.scenario} (N_k = {info.get('N_k')}, N_m = {info.get('N_m')})"
        raise GuessMismatch(f"the initial guess{origin} does not fit scenario {problem.scenario.name} "
                            f"(N_k = {problem.nk}, N_m = {problem.nm}): {err}") from None
    # Scale each objective term by its value at the initial guess, so that the solver sees
    # a cost of order one whatever its units (J1 ~ 1e-6 m^2, J3 ~ 1e4 N^2); reported
    # objective values are unscaled. The smoothing terms are scaled the same way, so their
    # weight relative to the objective (and so the minimiser) depends on the start: a study
    # starts J1-J4 from J0's solution. A solution of the same objective keeps the scaling
    # it was solved with: at its own optimum a term can be nearly zero (J1 = 9e-22 at the
    # soft tip pinch's X1), and scaling by that value (1e12) left IPOPT unable to converge
    # again in 3600 iterations. ``scaling`` takes the weights of another grid's solution.
    duals = multipliers_for(problem, given, initial_guess) if solver == "ipopt" else None
    if duals is not None:
        w, smoothing = duals[2], duals[3]
    elif scaling is not None:
        w, smoothing = scaling_of(problem, given, scaling)
    else:
        w = given.copy()
        at_guess = problem.evaluate_objectives(x0)
        for i, name in enumerate(problem.objective_names[1:], start=1):
            if w[i] != 0:
                w[i] /= max(at_guess[name], 1e-12)
        smoothing = SMOOTHING / np.maximum(np.ravel(np.asarray(problem.smoothing_function(x0, problem.program.parameter_values()),
                                                               float)), 1e-12)
    problem.program.set_parameter(problem.weights, w)
    problem.program.set_parameter(problem.smoothing, smoothing)
    user = dict(options or {})
    attempts = [(user, None)]  # (options, initial multipliers)
    if solver == "ipopt":
        first, second, cap = ((_FROM_GUESS, _FROM_GUESS_RETRY, _FIRST_MAX_ITER_FROM_GUESS) if initial_guess is None
                              else (_FROM_SOLUTION, _FROM_SOLUTION_RETRY, _FIRST_MAX_ITER))
        attempts = [({**first, "max_iter": cap, **user}, None), ({**second, **user}, None)]
        if duals is not None:
            restart = {**_FROM_OPTIMUM, "max_iter": _FROM_OPTIMUM_MAX_ITER, **user}
            attempts.insert(0, (restart, duals[:2]))
        if "max_iter" in user:  # a cap the user asked for is a cap: one attempt
            attempts = attempts[:1]
    attempts = [(opts, start_duals, x0) for opts, start_duals in attempts]  # each from x0
    iterations, seconds, statuses, timings = 0, 0.0, [], {}
    a = 0
    while a < len(attempts):
        opts, start_duals, x_start = attempts[a]
        key = (solver, repr(sorted(opts.items())), verbose, start_duals is None)
        if key not in problem.solver_build_time:
            problem.solver_build_time[key] = problem.program.prepare(solver, opts, verbose, start_duals is not None)
        label = f"{problem.scenario.name} {objective}" + (f" (attempt {a + 1})" if a else "")
        result = problem.program.solve(solver=solver, options=opts, initial_guess=x_start, verbose=verbose,
                                    initial_duals=start_duals, progress=label if progress else None)
        iterations, seconds = iterations + result.iterations, seconds + result.solve_time
        for name, value in result.timings.items():
            timings[name] = timings.get(name, 0.0) + value
        statuses.append(result.status if start_duals is None else f"{result.status} (from its multipliers)")
        if result.success:
            break
        if result.converged and "max_iter" not in user and x_start is x0:
            # IPOPT converged and the Newton polish stopped just short of the tolerance
            # (1.0e-9 against 1e-9, the palmar pinch's J1): continue from that optimum and
            # its multipliers before a retry from the start, which (the tip pinch's J3 at
            # 120 + 120 nodes) found another local optimum, 50 deg of joint motion away
            restart = {**_FROM_OPTIMUM, "max_iter": _FROM_OPTIMUM_MAX_ITER}
            attempts.insert(a + 1, (restart, (result.lam_x, result.lam_g), result.x))
        if (verbose or progress) and a + 1 < len(attempts):
            where = "its optimum" if attempts[a + 1][2] is not x0 else "the same start"
            print(f"{objective}: {result.status} after {result.iterations} iterations; "
                  f"retrying from {where} with IPOPT's {_describe(attempts[a + 1][0])}",
                  file=sys.stderr if progress else sys.stdout, flush=True)
        a += 1
    result.iterations, result.solve_time, result.timings = iterations, seconds, timings
    result.status = "; retried: ".join(statuses)
    return GraspSolution.from_result(problem, objective, result, multipliers={
        "lam_x": result.lam_x, "lam_g": result.lam_g, "weights": given, "scaled_weights": w,
        "smoothing": np.asarray(smoothing, float)})


def _describe(options: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in options.items()) or "default settings"



def scaling_of(problem, given: np.ndarray, solution) -> tuple[np.ndarray, np.ndarray]:
    """The term weights and smoothing weights ``solution`` was solved with, for this grid:
    J2 and the smoothing are integrals over time and J1 and J4 closure values, so their
    weights carry over; J3 sums over the manipulation nodes (eq. 4.49), so its weight is
    divided by the ratio of the node counts."""
    mult = getattr(solution, "multipliers", None) or {}
    if getattr(solution, "scenario", None) != problem.scenario.name:
        raise ValueError(f"scaling: the solution is of scenario {getattr(solution, 'scenario', None)!r}, "
                         f"not {problem.scenario.name!r}")
    if not {"weights", "scaled_weights", "smoothing"} <= set(mult):
        raise ValueError(f"scaling: the solution of {getattr(solution, 'scenario', '?')} / "
                         f"{getattr(solution, 'objective', '?')} carries no weights (saved without multipliers?)")
    if np.shape(mult["weights"]) != given.shape or not np.allclose(mult["weights"], given, rtol=1e-12, atol=0.0):
        raise ValueError(f"scaling: the solution minimised the weights {np.ravel(mult['weights']).tolist()} "
                         f"over {', '.join(problem.objective_names)}, not {np.ravel(given).tolist()}")
    w = np.array(mult["scaled_weights"], float)
    for i, per_node in enumerate(problem.per_node):  # sums over the manipulation nodes
        if per_node:
            w[i] *= (int(solution.info["N_m"]) + 1) / (problem.nm + 1)
    return w, np.ravel(np.asarray(mult["smoothing"], float)).copy()


def multipliers_for(problem, given: np.ndarray, start) -> tuple | None:
    """``(lam_x, lam_g, scaled weights, smoothing weights)`` of ``start`` when it is a successful solution of
    the objective ``given`` for this scenario (same digest and program size), else None."""
    mult = getattr(start, "multipliers", None) or {}
    if not (getattr(start, "success", False) and {"lam_x", "lam_g", "weights", "scaled_weights", "smoothing"} <= set(mult)):
        return None
    if getattr(start, "scenario_digest", None) != problem.scenario.digest:
        return None
    if mult["lam_x"].size != problem.program.num_vars or mult["lam_g"].size != problem.program.num_constraints:
        return None
    if np.shape(mult["weights"]) != given.shape or not np.allclose(mult["weights"], given, rtol=1e-12, atol=0.0) \
            or np.size(mult["smoothing"]) != 2:
        return None
    return (mult["lam_x"], mult["lam_g"], np.asarray(mult["scaled_weights"], float),
            np.ravel(np.asarray(mult["smoothing"], float)))
