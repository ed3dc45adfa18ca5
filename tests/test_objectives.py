"""The objective registry (dmocc.ocp.objectives): the thesis' five in the weight order, and a user
objective that is one function and its registration, solved for like the thesis' ones."""

import casadi as ca
import numpy as np
import pytest

from dmocc.ocp import objectives
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load


def test_the_thesis_objectives_are_registered_in_the_weight_order():
    assert objectives.names()[:5] == objectives.THESIS == ("J0", "J1", "J2", "J3", "J4")
    assert [objectives.get(n).per_node for n in objectives.THESIS] == [False, False, False, True, False]
    np.testing.assert_array_equal(objectives.weights("J2"), [0, 0, 1, 0, 0])
    with pytest.raises(ValueError, match="objective must be one of .*'J9'"):
        objectives.weights("J9")
    with pytest.raises(ValueError, match="needs 5 weights"):
        objectives.weights([1.0, 0.0])
    with pytest.raises(ValueError, match="registered already"):
        objectives.register("J2", "again")(lambda t: ca.SX(0))
    with pytest.raises(ValueError, match="cannot be removed"):
        objectives.unregister("J1")


def test_a_registered_objective_is_built_into_the_problem_and_solved_for(solved_j0):
    """J5, half the squared joint torques at the closure node, registered before the build: the
    problem weighs six objectives, evaluates J5 as numpy does, and solving J5 from J0's
    solution lowers it below both J0's and J2's (solved from the same start), with every
    constraint held."""
    j0 = solved_j0("tip_pinch_hard")[1]

    @objectives.register("J5", "squared torques at closure (N^2 m^2)")
    def closure_torques(t):
        return 0.5 * ca.sumsqr(t.tau[t.nk, :])

    try:
        problem = GraspProblem(load("tip_pinch_hard"))
    finally:
        objectives.unregister("J5")
    assert problem.objective_names == objectives.THESIS + ("J5",)
    k = problem.nk

    def j5(solution):
        return 0.5 * float(np.sum(np.asarray(solution.variables["tau"])[k] ** 2))

    assert problem.evaluate_objectives(problem.program.pack(j0.variables))["J5"] == pytest.approx(j5(j0), rel=1e-12)
    solution = problem.solve("J5", initial_guess=j0)
    assert solution.success, solution.status
    assert solution.objectives["J5"] == pytest.approx(j5(solution), rel=1e-12)
    # Most of that torque holds the hand against gravity in the closure posture, so no solve
    # lowers it much (2026-12-24, df7bca4: 2.89 at J0's solution, 2.81-2.90 at J1-J4's, 2.73 at
    # J5's); minimising J5 must beat both the start and a solve for another objective.
    j2 = problem.solve("J2", initial_guess=j0)
    assert j2.success, j2.status
    assert j5(solution) < min(j5(j0), j5(j2)) - 1e-3
    assert "J5" not in objectives.names()  # a problem built now weighs the thesis' five
