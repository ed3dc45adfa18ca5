"""Every result a user gets follows one protocol (``dmocc.results``, issue 29): success,
status, iterations, solve time, violations worst first, ``value(name)``, and a save that
loads back to the same numbers."""

import numpy as np
import pytest

from dmocc.program import MathematicalProgram, MathematicalProgramResult
from dmocc.results import Result, ResultFileError
from dmocc.simulate import Trajectory, simulate
from dmocc.solution import GraspSolution


def _program_result():
    import casadi as ca

    prog = MathematicalProgram("protocol")
    x = prog.new_variables("x", (2,), lb=-5, ub=5)
    prog.add_constraint(x[0] + x[1], 2.0, 2.0, group="sum")
    prog.add_constraint(x[0] - x[1], -np.inf, 0.5, group="difference")
    prog.add_cost(ca.sumsqr(x - 3.0), "distance")
    return prog.solve(), x


def _trajectory(models):
    model = models("two_finger")
    return simulate(model, model.theta_ref, np.zeros(model.nu), 1e-3, 20)


def _check_protocol(result, arrays: list[str], tmp_path):
    assert isinstance(result, Result)
    assert isinstance(result.success, bool) and isinstance(result.status, str) and result.status
    assert isinstance(result.iterations, int) and result.solve_time >= 0.0
    amounts = [v.amount for v in result.violations()]
    assert amounts == sorted(amounts, reverse=True)
    assert result.max_violation == max(amounts, default=0.0)
    with pytest.raises(KeyError, match="no array 'not_an_array'|unknown variable 'not_an_array'"):
        result.value("not_an_array")
    back = type(result).load(result.save(tmp_path / type(result).__name__))
    for name in ("success", "status", "iterations", "solve_time"):
        assert getattr(back, name) == getattr(result, name), name
    assert back.violations() == result.violations()
    for name in arrays:
        np.testing.assert_array_equal(back.value(name), result.value(name), err_msg=name)
    return back


def test_a_program_result_follows_the_protocol_and_evaluates_expressions(tmp_path):
    result, x = _program_result()
    assert result.success and result.value(x[0] + x[1]) == pytest.approx(2.0)
    back = _check_protocol(result, ["x"], tmp_path)
    np.testing.assert_array_equal(back.x, result.x)
    assert back.cost_terms == result.cost_terms
    with pytest.raises(KeyError, match="by name only"):  # a loaded result has no program
        back.value(x[0])


def test_a_grasp_solution_follows_the_protocol(tip_pinch_j0, tmp_path):
    _, sol = tip_pinch_j0
    assert sol.violations()[0].group and sol.max_violation <= 1e-8
    back = _check_protocol(sol, ["theta", "tau", "lam", "t", "q_obj"], tmp_path)
    assert back.objectives == sol.objectives


def test_a_closure_follows_the_protocol_and_warm_starts_after_loading(tmp_path):
    from synergies.closure import ClosureProblem

    r = ClosureProblem("tripod", nodes=3).solve("synergy", 15, "J1+J2")
    assert r.success and r.closed
    back = _check_protocol(r, ["thetas", "q", "rho", "contact_points", "z1", "radius"], tmp_path)
    assert back.closed == r.closed and back.J1 == r.J1
    problem = ClosureProblem("tripod", nodes=3)
    for kinematics in ("synergy", "hybrid"):  # the start a sweep's next solve takes from it
        np.testing.assert_array_equal(problem._warm_start(back, kinematics), problem._warm_start(r, kinematics))


def test_a_trajectory_follows_the_protocol(models, tmp_path):
    traj = _trajectory(models)
    assert traj.success and traj.iterations == int(traj.newton_iterations.sum()) > 0
    assert traj.violations()[0].group == "DEL residual" and traj.max_violation < 1e-9
    back = _check_protocol(traj, ["theta", "q", "energy", "residual"], tmp_path)
    assert back.dt == traj.dt and back.q_obj is None


def test_a_result_of_another_kind_or_cut_short_names_the_file(tip_pinch_j0, tmp_path):
    _, sol = tip_pinch_j0
    path = sol.save(tmp_path / "grasp")
    with pytest.raises(ResultFileError, match=r"grasp/metadata.json: a 'dmocc-grasp-solution/1' result, not"):
        Trajectory.load(path)
    with pytest.raises(ResultFileError, match="not a 'dmocc-program-result/1' one"):
        MathematicalProgramResult.load(path)
    (path / "arrays.npz").unlink()
    with pytest.raises(ResultFileError, match=r"grasp/arrays.npz: missing"):
        GraspSolution.load(path)
