"""Grasp studies (thesis chapter 5): J0 for feasibility, then J1-J4 warm-started from it.

``run_study(scenario, out_dir)`` solves the five objectives of one scenario with
one built problem, saves each solution (``J0/`` ... ``J4/``), and writes the
thesis' tables for the grasp -- the cross table ``J_ij = J_i(X_j)`` (tables
5.2/5.5/5.8/5.11), the phase durations (5.3/5.6/5.9/5.12) and the grasp quality
Q1, Q2 (5.4/5.7/5.10/5.13) -- as Markdown and CSV; with ``figures=dmocc.plots.study_figures`` the chapter 5 figures.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Callable

from dmocc.ocp import objectives
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import Scenario, load
from dmocc.audit import audit, audit_table


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run_study(scenario: str | Scenario, out_dir: str | Path, solver: str = "ipopt", verbose: bool = False,
              figures: Callable | None = None, progress: bool = False) -> dict:
    """Solve J0..J4 for ``scenario`` and write solutions and tables to ``out_dir``, and the
    figures that ``figures(solutions, out_dir)`` writes (``dmocc.plots.study_figures``:
    torques, contact forces and points, quality; ``dmocc study`` passes it). ``verbose``:
    IPOPT's log; ``progress``: a live status line per solve."""
    sc = load(scenario) if isinstance(scenario, (str, Path)) else scenario
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _log(f"[{sc.name}] building the optimal control problem ...")
    problem = GraspProblem(sc)
    _log(f"[{sc.name}] built in {problem.build_time:.1f} s: {problem.problem_size()}")
    solutions = {}
    for objective in objectives.THESIS:
        guess = None if objective == "J0" else solutions["J0"]
        _log(f"[{sc.name}] solving {objective} ({objectives.get(objective).description}) ...")
        sol = problem.solve(objective, initial_guess=guess, solver=solver, verbose=verbose, progress=progress)
        sol.info["quality"] = problem.quality_at_closure(sol)
        sol.audit = audit(sol, problem.model)
        sol.info["audit"] = sol.audit.to_dict()
        sol.save(out / objective)
        _log("  " + sol.summary().replace("\n", "\n  "))
        _log(f"  physical audit: {sol.audit.verdict()}")
        solutions[objective] = sol
        if objective == "J0" and not sol.success:
            _log(f"[{sc.name}] J0 (feasibility) failed; the other objectives start from the default guess")
            solutions["J0"] = sol
    tables = write_tables(sc, problem, solutions, out)
    tables["solver_build_time"] = sum(problem.solver_build_time.values())
    if figures is not None:
        for path in figures(solutions, out):
            _log(f"  wrote {path}")
    tables["total_time"] = time.perf_counter() - t0
    (out / "study.json").write_text(json.dumps(tables, indent=2))
    _log(f"[{sc.name}] study done in {tables['total_time']:.1f} s; tables in {out / 'study.md'}")
    return tables


_WHY = (
    "The numbers cannot match the thesis to the digit: the thesis does not give its hand "
    "dimensions, object sizes and masses, start and target poses, torque bounds or the exact "
    "contact areas (here: a 50th-percentile hand from AMMR's scaling of the Buchholz ratios, the "
    "scenario file's assumed object and task, assumed torque bounds of 1-20 N m), and its solver "
    "(fmincon SQP) stops at other local minima. The thesis' phases are also much shorter "
    "(0.01-0.1 s) than ours (0.3-0.5 s) with the same bounds: our J0 starts from a kinematic guess "
    "at the initial 0.1 s and IPOPT lengthens them; J2 and J3 favour long phases (slower motion, "
    "smaller forces), which both studies show. J3 and J4 are sums over nodes and joints, so their "
    "magnitudes depend on the object mass, the grasp forces of the feasible guess and the joint "
    "ranges. Q1 is set by the contact geometry (object radius, lever arms in metres), which is why "
    "it is of the thesis' order and nearly constant across objectives in both."
)


def _thesis_comparison(name: str, cross, durations, quality, objs, j3_bound: float) -> list[str]:
    import tomllib

    path = Path(__file__).parent / "data" / "thesis_chapter5.toml"
    with open(path, "rb") as f:
        ref = tomllib.load(f).get(name)
    if ref is None or len(objs) != 5:
        return []
    md = ["", "## Comparison with the thesis", "",
          "| quantity | source | X0 | X1 | X2 | X3 | X4 |", "|---|---|---|---|---|---|---|"]
    for key in ("J1", "J2", "J3", "J4"):
        md.append(f"| {key} | thesis | " + " | ".join(f"{v:.3g}" for v in ref[key]) + " |")
        md.append(f"| {key} | here | " + " | ".join(f"{cross[key][j]:.3g}" for j in objs) + " |")
    for key, idx in (("T_k", 0), ("T_m", 1)):
        md.append(f"| {key} (s) | thesis | " + " | ".join(f"{v:.4f}" for v in ref[key]) + " |")
        md.append(f"| {key} (s) | here | " + " | ".join(f"{durations[j][idx]:.4f}" for j in objs) + " |")
    for key in ("Q1", "Q2"):
        md.append(f"| {key} | thesis | " + " | ".join(f"{v:.4f}" for v in ref[key]) + " |")
        md.append(f"| {key} | here | " + " | ".join(f"{quality[j].get(key, float('nan')):.4f}" for j in objs) + " |")
    ours_own = all(cross[i][i] < cross[i]["J0"] for i in ("J1", "J2", "J3", "J4"))
    thesis_own = all(ref[i][int(i[1])] < ref[i][0] for i in ("J1", "J2", "J3", "J4"))
    j3_ours = cross["J3"]["J0"] / max(cross["J3"]["J3"], 1e-300)
    j3_thesis = ref["J3"][0] / ref["J3"][3]
    longer = durations["J2"][0] + durations["J2"][1] > durations["J0"][0] + durations["J0"][1]
    md += ["", "In kind:", "",
           f"- each objective is lowest at its own solution (J_ii < J_i0): here {ours_own}, thesis {thesis_own};",
           f"- J3 lowers the normal forces by a factor {j3_ours:.3g} here, {j3_thesis:.3g} in the thesis; "
           f"J3(X3) = {cross['J3']['J3']:.3g} N^2 is {cross['J3']['J3'] / j3_bound:.3g} times the least that any "
           f"lift of this object allows ({j3_bound:.3g} N^2: its weight shared evenly over contacts and nodes, "
           f"every force on its cone; `GraspProblem.normal_force_bound`): no solution lowers J3(X0) by more "
           f"than {cross['J3']['J0'] / j3_bound:.3g} times;",
           f"- J2 lowers the torque changes ({cross['J2']['J0']:.3g} -> {cross['J2']['J2']:.3g}) and "
           f"{'lengthens' if longer else 'does not lengthen'} the motion "
           f"(T_k + T_m = {sum(durations['J0']):.3f} s -> {sum(durations['J2']):.3f} s).",
           "", "Why the values differ: " + _WHY]
    return md


QUALITY_ROWS = ("Q1", "Q2", "sigma_min_G", "epsilon_L1", "force_closure")


def write_tables(sc: Scenario, problem, solutions: dict, out: Path) -> dict:
    objs = [o for o in objectives.names() if o in solutions]
    cross = {i: {j: solutions[j].objectives[i] for j in objs} for i in ("J1", "J2", "J3", "J4")}
    durations = {j: solutions[j].durations for j in objs}
    quality = {j: solutions[j].info.get("quality", {}) for j in objs}
    status = {j: {"success": solutions[j].success, "status": solutions[j].status,
                  "iterations": solutions[j].iterations, "solve_time": solutions[j].solve_time,
                  "max_violation": solutions[j].max_violation} for j in objs}
    cols = [f"X{j[1]}" for j in objs]
    md = [f"# Study: {sc.name}", "", sc.description, "",
          f"Hand `{sc.hand}`, {sc.contact_model} contacts, mu = {sc.friction}, N_k = {problem.nk}, "
          f"N_m = {problem.nm}; problem size {problem.problem_size()}; problem built in {problem.build_time:.1f} s, "
          f"solver with exact derivatives in {sum(problem.solver_build_time.values()):.1f} s.", "",
          "## Objective values J_ij = J_i(X_j) (cf. thesis tables 5.2/5.5/5.8/5.11)", "",
          "| objective \\ solution | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for i in ("J1", "J2", "J3", "J4"):
        md.append(f"| {i} | " + " | ".join(f"{cross[i][j]:.3g}" for j in objs) + " |")
    md += ["", "## Phase durations in s (cf. tables 5.3/5.6/5.9/5.12)", "",
           "| phase \\ solution | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols),
           "| reaching T_k | " + " | ".join(f"{durations[j][0]:.4f}" for j in objs) + " |",
           "| manipulation T_m | " + " | ".join(f"{durations[j][1]:.4f}" for j in objs) + " |",
           "", "## Grasp quality at closure (cf. tables 5.4/5.7/5.10/5.13)", "",
           "| quality \\ solution | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for qname in QUALITY_ROWS:
        md.append(f"| {qname} | " + " | ".join(f"{quality[j].get(qname, float('nan')):.4g}" for j in objs) + " |")
    md += ["", "Q1, Q2: thesis eq. 3.29-3.30; sigma_min_G: smallest singular value of G (moment rows in m); "
           "epsilon_L1: Ferrari-Canny epsilon of the L1 grasp wrench space (8-edge cones, moments over the "
           "largest contact distance); force_closure: 1 if the contacts resist every wrench (LP). "
           "Two hard contacts leave the spin about their line free: sigma_min_G = epsilon_L1 = 0 there."]
    audited = [(f"X{j[1]}", solutions[j].audit) for j in objs if solutions[j].audit is not None]
    if audited:
        failing = [label for label, r in audited if not r.passed]
        md += ["", "## Physical audit (`dmocc audit`)", "", audit_table(audited), "",
               "Checked with references the OCP does not use (dmocc.audit): the largest joint and object "
               "rotation per time step (deg); Pinocchio's RNEA on a cubic spline through the nodes against "
               "the applied torques (with the contact forces' Jacobian-transpose terms), median and largest "
               "error over the larger of each joint's torque range in the phase and 1 % of its bound, "
               "reaching and manipulation; the reaching phase replayed open loop (Pinocchio's ABA, scipy's "
               "DOP853), largest joint error at the closure node (deg); the grid-scale oscillation of the "
               "torques; the object's Newton and Euler residuals by finite differences while it is free, "
               "over its weight and weight x smallest half-extent; and the contacts (dmocc.contact_audit): "
               "the deepest entry of any collision geometry of the hand into the object (coal) at every node "
               "of both phases and three instants between consecutive nodes, away from the contact patches "
               "(5 mm around a contact point) and within them; the contact forces' friction cones about the "
               "object's and the digit's own normals; the contact points' distance from their face's edges "
               "beyond the edge margin; a soft contact's spin axis against the normal and its torsional "
               "friction. Bold: beyond the limit. "
               + (f"Failing: {', '.join(failing)}." if failing else "Every solution passes.")]
    md += ["", "## Solver", "", "| solution | success | status | iterations | solve time (s) | max violation |",
           "|---|---|---|---|---|---|"]
    for j in objs:
        s = status[j]
        md.append(f"| X{j[1]} | {s['success']} | {s['status']} | {s['iterations']} | {s['solve_time']:.2f} | "
                  f"{s['max_violation']:.1e} |")
    md += _thesis_comparison(sc.name, cross, durations, quality, objs, problem.normal_force_bound())
    (out / "study.md").write_text("\n".join(md) + "\n")
    with open(out / "objectives.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["objective"] + cols)
        for i in ("J1", "J2", "J3", "J4"):
            w.writerow([i] + [repr(cross[i][j]) for j in objs])
    with open(out / "durations.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["phase"] + cols)
        w.writerow(["T_k"] + [repr(durations[j][0]) for j in objs])
        w.writerow(["T_m"] + [repr(durations[j][1]) for j in objs])
    with open(out / "quality.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["quality"] + cols)
        for qname in QUALITY_ROWS:
            w.writerow([qname] + [repr(quality[j].get(qname)) for j in objs])
    return {"scenario": sc.name, "objectives": cross, "durations": durations, "quality": quality, "status": status,
            "problem_size": problem.problem_size(), "build_time": problem.build_time,
            "j3_bound": problem.normal_force_bound()}
