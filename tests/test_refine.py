"""Mesh refinement (issue 22): the finer level poses the same continuous problem, and the
interpolated coarse solution is a start on the finer grid that keeps the coarse values at the
coarse nodes."""

import numpy as np
import pytest

from dmocc.ocp.problem import GraspProblem
from dmocc.refine import compare, interpolate, refined


def test_a_refined_scenario_keeps_the_rates_of_its_per_step_bounds(tip_pinch_j0):
    """Twice the nodes: a velocity bound per step halves, an acceleration bound quarters, the
    jerk bound an eighth; the event ramps keep their step (in default steps: ramp_substeps); the
    support, landing and ramps last as long (twice the steps); the smoothing's curvature weighs 4
    times, its start term half."""
    problem, _ = tip_pinch_j0
    sc = problem.scenario
    fine = refined(sc, 2)
    assert (fine.nodes_reaching, fine.nodes_manipulation) == (2 * sc.nodes_reaching, 2 * sc.nodes_manipulation)
    for key, power in (("max_step_rotation", 1), ("max_step_acceleration", 2), ("max_step_jerk", 3),
                       ("landing_step", 2), ("ramp_step", 0), ("lift_off_step", 0)):
        assert getattr(fine, key) == pytest.approx(getattr(sc, key) / 2**power), key
    for key in ("support_steps", "landing_steps", "ramp_steps", "ramp_substeps"):
        assert getattr(fine, key) == 2 * getattr(sc, key), key
    # the smoothing's per-step weights: sum (d2 tau)^2 / h and (tau_0 - G)^2 / h as the same integrals
    assert (fine.curvature_weight, fine.start_weight) == (4 * sc.curvature_weight, sc.start_weight / 2)


@pytest.fixture(scope="module")
def fine_tip_pinch(tip_pinch_j0):
    return GraspProblem(refined(tip_pinch_j0[0].scenario, 2))


def test_the_interpolated_solution_fits_the_finer_grid_and_keeps_the_coarse_nodes(tip_pinch_j0, fine_tip_pinch):
    """Packed into the 2N program without a mismatch; at the coarse nodes the joints and
    torques are the coarse ones, so ``compare`` of the solution with itself measures zero."""
    problem, sol = tip_pinch_j0
    fine = fine_tip_pinch
    values = interpolate(sol, fine)
    x = fine.program.pack(values)
    assert x.shape == (fine.program.num_vars,)
    for name in ("theta", "tau"):
        np.testing.assert_allclose(values[name][::2], sol.variables[name], atol=1e-12)
    np.testing.assert_allclose(values["lam"][::2], sol.variables["lam"], atol=1e-12)
    # the object's rotation by Slerp: a rotation matrix at every fine node
    R = np.asarray(values["q_obj"], float)[:, 3:12].reshape(-1, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    same = compare(sol, sol)
    assert same.joint_rms == 0.0 and same.torque_max == 0.0 and all(v == 0.0 for v in same.objectives.values())



def test_the_projected_interpolant_is_nearer_the_finer_grids_constraints_and_its_coarse_nodes(tip_pinch_j0,
                                                                                                 fine_tip_pinch):
    """The refinement's start for J1, J3, J4 (``dmocc.refine._projected``): the J0 solution
    interpolated onto 2N nodes and moved by the least-norm Newton projection. Its largest
    violation of the 2N program's constraints and bounds drops tenfold or more, and the joints
    at the coarse nodes stay within 0.5 deg of the coarse solution's."""
    from dmocc.refine import _projected

    problem, sol = tip_pinch_j0
    fine = fine_tip_pinch
    values = interpolate(sol, fine)
    before = fine.program.evaluate(fine.pack(values)).max_violation
    lines = []
    projected = _projected(fine, values, 1, lines.append)
    after = fine.program.evaluate(fine.pack(projected)).max_violation
    assert before > 1e-6 and after < before / 10, (before, after)
    theta = np.asarray(fine.full_values(projected)["theta"], float)[::2]
    assert np.degrees(np.abs(theta - sol.variables["theta"]).max()) < 0.5
    assert "projected onto the constraints" in lines[0]


def _ramp_bounds(problem, event: str) -> list[float]:
    prog = problem.program
    return [float(ub[0]) for c, ub in zip(prog._constraints, prog._ubg) if c.group == f"rest at the {event}"]


def test_the_finer_grid_poses_the_default_grids_ramps(tip_pinch_j0, fine_tip_pinch):
    """The event ramps bound the j-th step by j^2 ramp_step on the default grid: the integrals
    over its steps of the speed bound t^2 + t + 1/6 (t in steps; scipy's quad, the reference).
    Twice the nodes integrate the same bound over steps half as long, so each pair of fine
    steps may move what the coarse step may (a staircase of the coarse speed bounds instead made
    the fine grids decelerate at its steps)."""
    from scipy.integrate import quad

    coarse, fine = tip_pinch_j0[0], fine_tip_pinch
    ramp = np.radians(coarse.scenario.ramp_step)
    for event in ("start", "closure", "lift-off", "end"):
        b_c, b_f = _ramp_bounds(coarse, event), _ramp_bounds(fine, event)
        assert len(b_f) == 2 * len(b_c) == 2 * coarse.scenario.ramp_steps
        assert b_c == [j * j * ramp for j in range(1, len(b_c) + 1)]  # exactly, as before refinement existed
        speed = [quad(lambda t: ramp * (t * t + t + 1.0 / 6.0), (i - 1) / 2, i / 2)[0] for i in range(1, len(b_f) + 1)]
        np.testing.assert_allclose(b_f, speed, rtol=1e-12)
        np.testing.assert_allclose(np.add.reduceat(b_f, range(0, len(b_f), 2)), b_c, rtol=1e-12)


class _Solution:
    """A stand-in solution: ``value`` is its objective (J2), ``theta`` its joint angles."""

    def __init__(self, level: int, value: float, origin: str, theta: float = 0.0):
        n = 3 * 2**level
        self.objective, self.objectives, self.success = "J2", {"J2": value}, True
        self.status, self.iterations, self.solve_time = "Solve_Succeeded", 1, 0.0
        self.info = {"N_k": n, "N_m": n, "torque_bounds": [1.0], "refine_start": origin}
        self.durations = (0.5, 0.5)
        self.variables = {"theta": np.full((2 * n + 1, 1), theta), "tau": np.zeros((2 * n + 1, 1))}


def _stand_in_levels(monkeypatch, refine_module, problem_class) -> type:
    """``refine`` on stand-in levels: level L's scenario has 3 * 2^L nodes per phase and poses
    ``problem_class(L)``; every audit passes."""

    class Scenario:
        def __init__(self, level):
            self.nodes_reaching = self.nodes_manipulation = 3 * 2**level
            self.level = level

    monkeypatch.setattr(refine_module, "refined", lambda sc, factor: Scenario(factor.bit_length() - 1))
    monkeypatch.setattr(refine_module, "GraspProblem", lambda scenario: problem_class(scenario.level))
    monkeypatch.setattr("dmocc.refine.audit", lambda sol, model=None: type("R", (), {
        "verdict": lambda self: "passes", "to_dict": lambda self: {}})())
    return Scenario


def test_a_coarser_level_is_solved_again_on_the_branch_a_finer_level_found(monkeypatch):
    """Level 2 finds an optimum 20 % lower (and 10 deg away) than the one levels 0 and 1 were
    warm-started into: level 1 is solved again from level 2 restricted to its grid, and kept
    because it is lower; then level 0 from the new level 1, kept only if lower (here it is
    not: the first level-0 solution stays). Level 2's own start is level 1 interpolated."""
    import dmocc.refine as refine_module

    first = {0: 1.0, 1: 1.0, 2: 0.8}  # J2 of each level's first solve
    again = {1: (0.81, 0.17), 0: (1.2, 0.17)}  # (J2, theta) of a level solved from the finer one
    calls = []

    class Problem:
        def __init__(self, level):
            self.level = level

        def solve(self, objective, initial_guess=None, scaling=None, progress=False, options=None):
            if objective == "J0":
                return _Solution(0, 9.0, "")
            restricted = isinstance(initial_guess, dict) and initial_guess.get("from") == self.level + 1
            calls.append((self.level, "restricted" if restricted else "first"))
            if restricted:
                value, theta = again[self.level]
                return _Solution(self.level, value, "", theta)
            return _Solution(self.level, first[self.level], "", 0.0 if self.level < 2 else 0.17)

    Scenario = _stand_in_levels(monkeypatch, refine_module, Problem)
    monkeypatch.setattr(refine_module, "interpolate", lambda sol, problem: {"from": int(np.log2(sol.info["N_k"] // 3))})
    monkeypatch.setattr(Problem, "model", None, raising=False)
    solutions, changes = refine_module.refine(Scenario(0), "J2", levels=3, log=lambda line: None)
    assert calls == [(0, "first"), (1, "first"), (2, "first"), (1, "restricted"), (0, "restricted")]
    assert [s.objectives["J2"] for s in solutions] == [1.0, 0.81, 0.8]
    assert [s.info["refine_start"] for s in solutions] == ["J0's solution", "level 2, restricted",
                                                           "level 1, interpolated"]
    assert not changes[0].converged() and changes[1].converged()  # 0 -> 1 still differs by 19 %


def test_a_level_that_leads_nowhere_from_its_interpolant_starts_via_J2(monkeypatch):
    """J3 at level 1 fails within its first attempt's iterations from the interpolated start,
    projected onto the level's constraints (FIRST_ATTEMPT_ITER and FIRST_ATTEMPT_WALL, IPOPT
    options): J2 at level 0 from its J3, J2 at
    level 1 from that interpolated, then J3 from that J2 with level 0's weights; the report
    names the start, and the level's iterations count all four solves."""
    import dmocc.refine as refine_module

    calls = []

    class Problem:
        model = None

        def __init__(self, level):
            self.level = level

        def solve(self, objective, initial_guess=None, scaling=None, progress=False, options=None):
            origin = getattr(initial_guess, "objective", None) or (initial_guess or {}).get("from", "interpolated")
            calls.append((self.level, objective, options, origin))
            sol = _Solution(self.level, 1.0, "")
            # J3 is a sum over the manipulation nodes: the same per node at both levels
            sol.objective, sol.objectives = objective, {"J2": 1.0, "J3": float(3 * 2**self.level + 1)}
            sol.variables = {**sol.variables, "from": objective}  # a solve from these values names them
            if self.level == 1 and objective == "J3" and options is not None:
                sol.success, sol.status, sol.iterations = False, "Maximum_Iterations_Exceeded", options["max_iter"]
            return sol

    Scenario = _stand_in_levels(monkeypatch, refine_module, Problem)
    monkeypatch.setattr(refine_module, "interpolate", lambda sol, problem: {"from": "interpolated"})
    monkeypatch.setattr(refine_module, "_projected", lambda problem, values, level, log: {**values, "from": "projected"})
    solutions, _ = refine_module.refine(Scenario(0), "J3", levels=2, log=lambda line: None)
    limit = {"max_iter": refine_module.FIRST_ATTEMPT_ITER, "max_wall_time": refine_module.FIRST_ATTEMPT_WALL}
    assert calls == [(0, "J0", None, "interpolated"), (0, "J3", None, "J0"), (1, "J3", limit, "projected"),
                     (0, "J2", None, "J3"), (1, "J2", None, "interpolated"), (1, "J3", None, "J2")]
    assert solutions[1].success and solutions[1].info["refine_start"] == "level 0, via J2 at levels 0 and 1"
    assert solutions[1].iterations == refine_module.FIRST_ATTEMPT_ITER + 3


def test_a_resumed_refinement_takes_a_saved_level_only_if_it_is_that_levels_solution(tip_pinch_j0, fine_tip_pinch,
                                                                                     tmp_path):
    """``refine`` run again on its ``out`` folder: a saved successful solution of the level's
    problem and objective is taken as it is (and audited again); another objective, another
    grid's problem or a cut file is solved again, and the log says why."""
    from dmocc.refine import _saved_level

    problem, sol = tip_pinch_j0
    sol.save(tmp_path / "level_0")
    lines = []
    again = _saved_level(tmp_path, 0, problem, "J0", lines.append)
    assert again is not None and again.audit.passed
    np.testing.assert_array_equal(again.variables["theta"], sol.variables["theta"])
    assert _saved_level(tmp_path, 0, problem, "J2", lines.append) is None
    assert _saved_level(tmp_path, 1, problem, "J0", lines.append) is None  # nothing saved there
    sol.save(tmp_path / "level_1")  # the coarse solution where the finer grid's belongs
    assert _saved_level(tmp_path, 1, fine_tip_pinch, "J0", lines.append) is None
    (tmp_path / "level_0" / "arrays.npz").write_bytes(b"cut short")
    assert _saved_level(tmp_path, 0, problem, "J0", lines.append) is None
    assert ["holds another problem's or a failed solution" in line for line in lines[1:3]] == [True, True]
    assert "unreadable" in lines[3]
