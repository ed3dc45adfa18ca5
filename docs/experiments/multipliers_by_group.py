"""The largest constraint multipliers per group after a given number of J2 iterations from a
study task's saved J0 solution (issue 26; results in
docs/2026-12-24-kkt-fatrop-and-background-builds.md).

    python docs/experiments/multipliers_by_group.py STUDY_OUT/tasks/0160-power_cylinder-J0 200
"""

import json
import sys
from pathlib import Path

import numpy as np

from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load, with_values
from dmocc.solution import GraspSolution

task = Path(sys.argv[1])
spec = json.loads((task / "task.json").read_text())
problem = GraspProblem(with_values(load(spec["base"]), spec["params"]))
j0 = GraspSolution.load(task / "solution")
for iterations in map(int, sys.argv[2:]):
    result = problem.solve("J2", initial_guess=j0, options={"max_iter": iterations})
    lam = np.abs(np.asarray(result.multipliers["lam_g"], float))
    largest: dict[str, tuple[float, str]] = {}
    for c in problem.program._constraints:
        v = lam[c.offset:c.offset + c.size]
        if v.size and v.max() > largest.get(c.group, (0.0, ""))[0]:
            largest[c.group] = (float(v.max()), c.label)
    print(f"after {result.iterations} iterations ({result.status}):")
    for group, (value, label) in sorted(largest.items(), key=lambda kv: -kv[1][0])[:8]:
        print(f"  {group}: {value:.3g} at {label}")
