"""The Drake-style mathematical program: variables, groups, parameters, both solvers."""

import casadi as ca
import numpy as np
import pytest

from dmocc.program import MathematicalProgram


def _projection_program(symbolic="SX"):
    prog = MathematicalProgram("projection", symbolic=symbolic)
    x = prog.new_variables("x", (3,), lb=-2, ub=2)
    w = prog.new_parameters("w", (1,), value=1.0)
    prog.add_constraint(x[0] + x[1], lb=1.0, ub=1.0, group="plane", label="row a")
    prog.add_constraint(x[2], lb=-np.inf, ub=0.25, group="cap", label="row b")
    prog.add_cost(w * ca.sumsqr(x - ca.DM([1.0, 2.0, 0.5])), name="distance")
    return prog, x, w


@pytest.mark.parametrize("solver, symbolic", [("ipopt", "SX"), ("sqp", "SX"), ("ipopt", "MX")])
def test_solution_of_an_analytic_projection(solver, symbolic):
    """Projection of (1, 2, 0.5) onto x0 + x1 = 1, x2 <= 0.25, |x| <= 2: (0, 1, 0.25)."""
    prog, x, _ = _projection_program(symbolic)
    result = prog.solve(solver=solver)
    assert result.success
    np.testing.assert_allclose(result.value(x), [0.0, 1.0, 0.25], atol=1e-6)
    assert result.cost == pytest.approx(1.0 + 1.0 + 0.0625, abs=1e-6)
    assert result.max_violation < 1e-8
    assert result.cost_breakdown() == {"distance": pytest.approx(result.cost)}


def test_multipliers_are_the_analytic_ones_and_restart_the_solve():
    """At the projection (0, 1, 0.25), 2 (x - a) + lam_plane (1, 1, 0) + lam_cap (0, 0, 1) = 0:
    lam_plane = 2, lam_cap = 0.5 (CasADi's sign, f + lam^T g), no bound active. Given back as
    initial duals, IPOPT stops at iteration 0; without them it iterates."""
    prog, x, _ = _projection_program()
    result = prog.solve()
    np.testing.assert_allclose(result.lam_g, [2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(result.lam_x, 0.0, atol=1e-6)
    again = prog.solve(initial_guess=result.x, initial_duals=(result.lam_x, result.lam_g))
    assert again.success and again.iterations == 0
    np.testing.assert_allclose(again.x, result.x, atol=1e-12)
    assert prog.solve(initial_guess=result.x).iterations > 0
    with pytest.raises(ValueError, match="3 variables and 2 constraints"):
        prog.solve(initial_duals=(np.zeros(3), np.zeros(5)))


def test_violations_name_group_and_label():
    prog, x, _ = _projection_program()
    result = prog.evaluate(prog.pack({"x": [0.5, 0.7, 0.9]}))
    worst = result.violations()[0]
    assert worst.group == "cap" and worst.label == "row b" and worst.amount == pytest.approx(0.65)
    plane = next(v for v in result.violations() if v.group == "plane")
    assert plane.amount == pytest.approx(0.2)


def test_parameters_change_the_answer_without_rebuilding():
    prog = MathematicalProgram()
    x = prog.new_variables("x", (1,))
    target = prog.new_parameters("target", (1,), value=1.0)
    prog.add_cost(ca.sumsqr(x - target))
    assert prog.solve().value(x)[0] == pytest.approx(1.0)
    prog.set_parameter(target, 3.0)
    assert prog.solve().value(x)[0] == pytest.approx(3.0)


def test_matrix_variables_keep_their_shape_and_order():
    prog = MathematicalProgram()
    y = prog.new_variables("y", (2, 3))
    target = np.arange(6.0).reshape(2, 3)
    prog.add_cost(ca.sumsqr(y - ca.DM(target)))
    np.testing.assert_allclose(prog.solve().value("y"), target, atol=1e-8)


def test_bad_use_is_reported():
    prog = MathematicalProgram()
    prog.new_variables("x", (2,))
    with pytest.raises(ValueError, match="exists already"):
        prog.new_variables("x", (1,))
    with pytest.raises(ValueError, match="scalar"):
        prog.add_cost(ca.SX.sym("v", 2))
    prog.set_initial_guess("x", [np.nan, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        prog.solve()
    with pytest.raises(ValueError, match="solver must be"):
        MathematicalProgram().solve(solver="snopt")


def test_the_solvers_run_casadis_blas_on_one_thread():
    import ctypes
    import os
    from pathlib import Path

    lib = Path(ca.__file__).parent / "libcasadi-tp-openblas.so.0"
    if "OPENBLAS_NUM_THREADS" in os.environ or not lib.exists():
        pytest.skip("the user chose the BLAS threads, or CasADi has no bundled OpenBLAS here")
    blas = ctypes.CDLL(str(lib))
    blas.openblas_set_num_threads(2)
    prog, _, _ = _projection_program()
    prog.prepare("ipopt")
    assert blas.openblas_get_num_threads() == 1


def test_the_status_line_reports_each_solve_and_changes_nothing(capsys):
    """With ``progress``, IPOPT's iterations become status lines on stderr (off a terminal:
    the first, one every 5 s, the last), ending with its final iteration, objective and a
    violation below the tolerance; the result is the same as without, and ``verbose`` or no
    label prints no status line."""
    prog, x, _ = _projection_program()
    quiet = prog.solve()
    assert capsys.readouterr().err == ""
    shown = prog.solve(progress="projection")
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("projection: iteration    0")
    last = lines[-1].split()
    assert last[:3] == ["projection:", "iteration", str(shown.iterations)]
    assert float(last[4]) == pytest.approx(shown.cost, rel=1e-4) and float(last[6]) < 1e-8
    np.testing.assert_array_equal(shown.value(x), quiet.value(x))
    assert shown.iterations == quiet.iterations
    prog.solve(progress="projection", verbose=True)
    assert "projection: iteration" not in capsys.readouterr().err


def test_a_result_gives_the_value_of_an_expression():
    """``result.value`` takes a variable block, its name, one of its entries or any expression
    of the variables and parameters (as Drake's GetSolution and CasADi's Opti.value), at the
    solution: the minimiser of (x0 - p)^2 + (x1 + 1)^2 is (p, -1)."""
    prog = MathematicalProgram("expressions")
    x = prog.new_variables("x", (2,), -5.0, 5.0, 0.0)
    p = prog.new_parameters("p", (1,), 3.0)
    prog.add_cost((x[0] - p[0]) ** 2 + (x[1] + 1) ** 2)
    result = prog.solve()
    assert result.value("x") == pytest.approx([3.0, -1.0]) and result.value(x) == pytest.approx([3.0, -1.0])
    assert result.value(x[0]) == pytest.approx(3.0)
    assert result.value(x[0] + 2 * x[1]) == pytest.approx(1.0)
    assert result.value(p[0] * x) == pytest.approx([9.0, -3.0])
    with pytest.raises(KeyError, match="unknown variable 'y'"):
        result.value("y")
