"""The feasibility polish (dmocc.polish): analytic projections, and IPOPT's acceptable stop."""

import casadi as ca
import numpy as np

from dmocc.polish import project
from dmocc.program import MathematicalProgram


def _circle_problem():
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 0)
    g = ca.vertcat(ca.sumsqr(x) - 1.0, x[1])  # on the unit circle, x[1] >= 0.5
    return ca.Function("jac_g", [x, p], [g, ca.jacobian(g, x)])


def test_projection_onto_a_circle_converges_quadratically_to_the_nearest_point():
    jac_g = _circle_problem()
    x0 = np.array([0.6, 0.8]) * (1 + 1e-5)  # 2e-5 off the circle, inequality inactive
    out = project(x0, np.zeros(0), jac_g, -np.inf * np.ones(2), np.inf * np.ones(2),
                  np.array([0.0, 0.5]), np.array([0.0, np.inf]))
    assert out.violation < 1e-14
    assert out.steps <= 3
    # the least-norm step from a point on the ray is along the ray: the nearest point
    assert np.allclose(out.x, [0.6, 0.8], atol=1e-12)


def test_a_stalled_projection_stops_once_below_enough():
    """A row whose Newton steps cannot lower its violation (here: a Jacobian of the wrong
    sign, as rounding does at 1e-10 on the grasping OCP): below ``enough`` the first step
    that fails ends the projection with the start; without it the damped retries run to
    ``max_steps``."""
    x = ca.SX.sym("x", 1)
    wrong = ca.Function("jac_g", [x, ca.SX.sym("p", 0)], [x - 1.0, ca.DM([[-1.0]])])
    calls = []

    def jac_g(x, p):
        calls.append(1)
        return wrong(x, p)

    args = (np.zeros(0), jac_g, -np.inf * np.ones(1), np.inf * np.ones(1), np.zeros(1), np.zeros(1))
    start = np.array([1.0 + 5e-10])
    stalled = project(start, *args, tol=1e-11, enough=1e-9)
    assert stalled.steps == 0 and stalled.x[0] == start[0] and abs(stalled.violation - 5e-10) < 1e-15
    assert len(calls) == 3  # the start (as given and clipped) and one trial
    calls.clear()
    assert project(start, *args, tol=1e-11).x[0] == start[0]
    assert len(calls) == 2 + 12


def test_projection_holds_a_violated_inequality_and_a_variable_bound():
    jac_g = _circle_problem()
    # x[1] = 0.49 violates x[1] >= 0.5; x[0] is beyond its upper bound 0.85 and clipped
    out = project(np.array([0.87, 0.49]), np.zeros(0), jac_g, np.array([-1.0, -1.0]), np.array([0.85, 1.0]),
                  np.array([0.0, 0.5]), np.array([0.0, np.inf]))
    assert out.violation < 1e-12
    assert out.x[0] <= 0.85 and out.x[1] >= 0.5 - 1e-12
    assert abs(out.x @ out.x - 1.0) < 1e-12


def test_an_acceptable_ipopt_stop_is_polished_to_the_tolerance():
    prog = MathematicalProgram("circle")
    x = prog.new_variables("x", (2,), lb=-2, ub=2)
    prog.add_constraint(ca.sumsqr(x) - 1.0, group="circle")
    prog.add_cost(ca.sumsqr(x - ca.DM([2.0, 0.0])))
    prog.set_initial_guess(x, [0.1, 1.5])
    # an unreachable tolerance: IPOPT stops at the first acceptable iterate (violation up to 1e-3)
    res = prog.solve(options={"tol": 1e-30, "acceptable_tol": 1e-2, "acceptable_constr_viol_tol": 1e-3,
                              "acceptable_dual_inf_tol": 1e-2, "acceptable_obj_change_tol": 1e20,
                              "acceptable_iter": 1})
    assert res.status.startswith("Solved_To_Acceptable_Level, polished")
    assert res.success
    assert res.max_violation < 1e-9
    assert np.allclose(res.value(x), [1.0, 0.0], atol=1e-2)
