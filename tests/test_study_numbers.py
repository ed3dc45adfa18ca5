"""One built and one compiled problem for all the cases of a study (issue 28): the numbers a
study varies (friction, torsional friction, object mass, torque and duration bounds, task
targets) are parameters and bounds of the program, so a case that changes them only is
posed on the built problem (``GraspProblem.update``) and its kernels keep their digests."""

from collections import OrderedDict
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from dmocc.runner import load_study, run_case
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load, with_values

CHANGES = {"friction": 0.9, "object.mass": 0.02, "task.lift": 0.03, "torque_bounds.thumb": 0.8,
           "duration_bounds": [0.05, 0.6], "duration_initial": 0.2}


def _posed(prog, x):
    """Everything a solve takes from the program: cost and constraints at ``x``, bounds,
    parameters and the stored guess."""
    xs, ps, f, g, _, _ = prog._functions()
    fv, gv = ca.Function("fg", [xs, ps], [f, g])(x, prog.parameter_values())
    return {"f": np.asarray(fv).ravel(), "g": np.asarray(gv).ravel(), "p": prog.parameter_values(),
            "lbx": prog._vec(prog._vars, "lb"), "ubx": prog._vec(prog._vars, "ub"), "x0": prog.initial_guess_vector(),
            "lbg": np.concatenate(prog._lbg), "ubg": np.concatenate(prog._ubg)}


@pytest.mark.parametrize("name, extra", [("tip_pinch_soft", {"torsional_friction": 0.004}),
                                         ("lateral_pinch", {"task.turn": 15.0, "task.turn_tolerance": 3.0})])
def test_an_updated_problem_poses_what_a_fresh_build_for_the_new_numbers_poses(name, extra):
    """The soft contact's torsional friction and the lateral pinch's turn are parameters too."""
    sc = load(name)
    new = with_values(sc, {**CHANGES, **extra})
    assert new.structure == sc.structure and new.digest != sc.digest
    built, fresh = GraspProblem(sc), GraspProblem(new)
    x = fresh.program.pack(fresh.default_initial_guess())
    x = x + 1e-3 * np.random.default_rng(3).standard_normal(x.size)
    before, want = _posed(built.program, x), _posed(fresh.program, x)
    changed = [key for key in want if not np.array_equal(before[key], want[key])]
    assert {"g", "p", "lbx", "ubx", "lbg", "ubg"} <= set(changed)
    built.update(new)
    got = _posed(built.program, x)
    for key in want:  # to the last digit
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    np.testing.assert_array_equal(built.torque_scale, fresh.torque_scale)
    assert built.evaluate_objectives(x) == fresh.evaluate_objectives(x)
    assert built.normal_force_bound() == fresh.normal_force_bound()
    assert built.scenario.digest == new.digest


def test_update_refuses_a_scenario_of_another_structure_naming_the_keys():
    sc = load("tip_pinch_hard")
    problem = GraspProblem(sc)
    with pytest.raises(ValueError, match=r"in more than its numbers: \['nodes_reaching'\]"):
        problem.update(with_values(sc, {"nodes_reaching": 31}))


def test_a_study_builds_and_compiles_its_problem_once(tmp_path, monkeypatch):
    """Three random draws of friction, mass and lift, run as a worker runs them: the first
    case builds the problem and compiles its kernels, the others are posed on it, and a
    fresh build for another draw (another worker process) finds every kernel compiled. A
    stand-in compiler counts the compilations (its 'library' is the serialised kernel)."""
    compiled = []

    def compile_kernel(cc, f, path, *flags_and_source):
        compiled.append(f.name())
        path.write_text(f.serialize())

    monkeypatch.setenv("DMOCC_COMPILE", "1")
    monkeypatch.setenv("DMOCC_COMPILE_WAIT", "1")  # compiled before solving: counted at each case's end
    monkeypatch.setenv("DMOCC_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr("dmocc.compiled.compiler", lambda: "stand-in")
    monkeypatch.setattr("dmocc.compiled._compiler_identity", lambda cc: "stand-in 1.0")
    monkeypatch.setattr("dmocc.compiled._flags", lambda cc: ())
    monkeypatch.setattr("dmocc.compiled._compile", compile_kernel)
    monkeypatch.setattr("dmocc.compiled.ca.external", lambda name, path: ca.Function.deserialize(Path(path).read_text()))
    monkeypatch.setattr("dmocc.runner._BUILT", OrderedDict())  # no problem built before
    study_file = tmp_path / "draws.toml"
    study_file.write_text('name = "draws"\nkind = "grasp"\nseed = 4\nscenarios = ["tip_pinch_hard"]\n'
                          'objectives = ["J0"]\n[solver]\nmax_iter = 2\n[random]\nn = 3\nfriction = [0.4, 1.0]\n'
                          '"object.mass" = [0.005, 0.05]\n"task.lift" = [0.01, 0.04]\n')
    study = load_study(study_file)
    out = tmp_path / "out"
    (out / "tasks").mkdir(parents=True)
    records, counts = [], []
    for case in study.cases:
        records += run_case("grasp", case, str(out), study.solver, study.settings)
        counts.append(len(compiled))
    assert counts[0] > 0 and counts == [counts[0]] * 3, counts
    assert records[0]["build_time"] > 0 and [r["build_time"] for r in records[1:]] == [0.0, 0.0]
    assert len({r["params"]["friction"] for r in records}) == 3
    other = GraspProblem(with_values(load("tip_pinch_hard"), {"friction": 0.55, "object.mass": 0.03, "task.lift": 0.025}))
    other.program.prepare("ipopt")
    assert len(compiled) == counts[0]
