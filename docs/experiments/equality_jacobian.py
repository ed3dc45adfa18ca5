"""Smallest singular values of the equality-constraint Jacobian IPOPT factorises (fixed
variables removed) at a study task's saved solution, unscaled and with the rows normalised,
and the constraint rows that make up the weakest directions (issue 26; results in
docs/2026-12-24-kkt-fatrop-and-background-builds.md).

    python docs/experiments/equality_jacobian.py STUDY_OUT/tasks/0160-power_cylinder-J0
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
prog = problem.program
x = problem.pack(GraspSolution.load(task / "solution").variables)
_, J = prog._jac_g()(x, prog.parameter_values())
J = np.asarray(J.full())
lbg, ubg = np.concatenate(prog._lbg), np.concatenate(prog._ubg)
lbx, ubx = prog._vec(prog._vars, "lb"), prog._vec(prog._vars, "ub")
eq, free = np.where(lbg == ubg)[0], np.where(lbx != ubx)[0]
rows = [(c.group, c.label, i) for c in prog._constraints for i in range(c.size)]
A = J[np.ix_(eq, free)]
print(f"{task.name}: equality Jacobian {A.shape[0]} x {A.shape[1]}")
for name, M in (("unscaled", A), ("rows normalised", A / np.linalg.norm(A, axis=1)[:, None])):
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    print(f"  {name}: largest {s[0]:.3e}, smallest " + " ".join(f"{v:.2e}" for v in s[-6:]))
    for j in (1, 2):
        weakest = np.argsort(-np.abs(U[:, -j]))[:int(__import__("os").environ.get("TOPK", 6))]
        print("    " + ", ".join(f"{rows[eq[i]][0]} ({rows[eq[i]][1]}, row {rows[eq[i]][2]}) {U[i, -j]:+.2f}"
                                 for i in weakest))
