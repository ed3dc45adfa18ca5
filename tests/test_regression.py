"""The grasping OCP keeps giving the solutions it gave (issue 24's safety net for restructuring
it): J0 from the default guess and J2 warm-started from it, against
``tests/data/regression_chapter5.json``. The default run compares the J0 solutions the session
solves anyway to 1e-4 relative (a changed formulation moves them by far more; another machine's
arithmetic may move a 300-iteration solve's last digits); the slow set re-solves all four
scenarios and asks for 1e-6 and the same iterations on the machine that wrote the file."""

import json
from pathlib import Path

import pytest

from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load

REFERENCE = json.loads((Path(__file__).parent / "data" / "regression_chapter5.json").read_text())["solutions"]


def _same(solution, key: str, rel: float) -> None:
    ref = REFERENCE[key]
    for name, value in ref["objectives"].items():
        assert solution.objectives[name] == pytest.approx(value, rel=rel, abs=1e-12), (key, name)
    assert solution.durations == pytest.approx(ref["durations"], rel=rel), key


@pytest.mark.parametrize("scenario", ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch"])
def test_j0_is_the_solution_it_was(solved_j0, scenario):
    _, solution = solved_j0(scenario)
    assert solution.success
    _same(solution, f"{scenario}/J0", rel=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch", "palmar_pinch"])
def test_j0_and_j2_are_the_solutions_they_were(scenario):
    problem = GraspProblem(load(scenario))
    j0 = problem.solve("J0")
    j2 = problem.solve("J2", initial_guess=j0)
    for objective, solution in (("J0", j0), ("J2", j2)):
        key = f"{scenario}/{objective}"
        assert solution.success, key
        _same(solution, key, rel=1e-6)
        assert solution.iterations == REFERENCE[key]["iterations"], key
