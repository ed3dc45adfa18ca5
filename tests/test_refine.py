"""Mesh refinement (issue 22): the finer level poses the same continuous problem, and the
interpolated coarse solution is a start on the finer grid that keeps the coarse values at the
coarse nodes."""

import numpy as np
import pytest

from dmocc.refine import compare, interpolate, refined


def test_a_refined_scenario_keeps_the_rates_of_its_per_step_bounds(tip_pinch_j0):
    """Twice the nodes: a velocity bound per step halves, an acceleration bound quarters, the
    jerk bound and the j^2 event ramps (a jerk) an eighth; the support, landing and ramps
    last as long (twice the steps); the smoothing's curvature weighs 4 times, its start term half."""
    problem, _ = tip_pinch_j0
    sc = problem.scenario
    fine = refined(sc, 2)
    assert (fine.nodes_reaching, fine.nodes_manipulation) == (2 * sc.nodes_reaching, 2 * sc.nodes_manipulation)
    for key, power in (("max_step_rotation", 1), ("max_step_acceleration", 2), ("max_step_jerk", 3),
                       ("landing_step", 2), ("ramp_step", 3), ("lift_off_step", 3)):
        assert getattr(fine, key) == pytest.approx(getattr(sc, key) / 2**power), key
    for key in ("support_steps", "landing_steps", "ramp_steps"):
        assert getattr(fine, key) == 2 * getattr(sc, key), key
    # the smoothing's per-step weights: sum (d2 tau)^2 / h and (tau_0 - G)^2 / h as the same integrals
    assert (fine.curvature_weight, fine.start_weight) == (4 * sc.curvature_weight, sc.start_weight / 2)


def test_the_interpolated_solution_fits_the_finer_grid_and_keeps_the_coarse_nodes(tip_pinch_j0):
    """Packed into the 2N program without a mismatch; at the coarse nodes the joints and
    torques are the coarse ones, so ``compare`` of the solution with itself measures zero."""
    problem, sol = tip_pinch_j0
    fine = refined(problem.scenario, 2).problem()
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


def test_the_event_ramps_bound_each_step_by_the_speed_bounds_integral(tip_pinch_j0):
    """The j-th step after the start may turn a joint by the integral over the step of the
    speed bound ramp_step t^2 / h^3 (scipy's quad, the reference), not by its value at the
    step's end (j^2 ramp_step): the same continuous bound at every grid."""
    from scipy.integrate import quad

    problem, _ = tip_pinch_j0
    prog, sc = problem.program, problem.scenario
    ramp = np.radians(sc.ramp_step)
    rows = [(c, ub) for c, ub in zip(prog._constraints, prog._ubg) if c.group == "rest at the start"]
    assert [c.label for c, _ in rows] == [f"step {j}" for j in range(sc.ramp_steps)]
    for j, (_, ub) in enumerate(rows, start=1):
        integral = quad(lambda t: ramp * t**2, j - 1, j)[0]  # in steps: h = 1
        np.testing.assert_allclose(ub, integral, rtol=1e-12)
        assert ub[0] < j * j * ramp
