"""Synergy-driven dynamic grasps (thesis 6.6 and 7, issue 25): the grasping OCP of a full-hand
scenario with its reach driven by ``n_z`` postural synergies, swept over ``n_z``.

The thesis' synergy chapter closes grasps kinematically; its outlook expects the synergies to
reduce the optimal control problem "considerably". Here the fingers' joint angles at the
synergy nodes are ``theta_start + B_z z_n`` (eq. 6.2-6.3 summed over the steps; ``B_z`` the
first ``n_z`` columns of Santello's matrix, :class:`synergies.santello.SynergyMap`), the wrist
(the mount) and the torques stay independent, and the manipulation phase moves every joint;
``hybrid = K`` frees the fingers for the last ``K`` reaching nodes before closure (eq. 6.9).
The joint angles the amplitudes set are not variables of the program (``dmocc.ocp.joint_variables``).
With ``actuation = "synergies"`` the fingers' torques at those nodes are ``tau_hold + B_z sigma_n``
of ``n_z`` synergy torques instead (with ``kinematics = "independent"`` the joint angles free).

``sweep(scenario, [15, 10, 5, 3, 2], hybrid=K, objective=...)`` solves the independent OCP
(J0 from the kinematic guess, then ``objective`` from it), then the synergy OCP for each
``n_z`` in the order given, each warm-started from the previous solution (its joint angles
projected onto the synergy subspace by least squares), and with ``hybrid`` the hybrid form too.
Each row: problem size, iterations, time, J1-J3, success, audit verdict and force closure at
the closure node.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from dmocc.audit import audit
from dmocc.ocp.problem import GraspProblem
from dmocc.results import ResultFileError
from dmocc.scenario import Scenario, with_values
from dmocc.solution import GraspSolution


@dataclass
class SweepRow:
    """One solve of the sweep."""

    label: str  # "independent", "n_z = 5", "n_z = 5, hybrid 4", "n_z = 5, free angles, synergy torques"
    n_z: int | None
    hybrid: int | None
    variables: int
    equalities: int
    inequalities: int
    success: bool
    iterations: int
    solve_time: float  # s, the objective's solve (J0 first for the independent OCP: both)
    objectives: dict  # J1-J4 at the solution
    audit: str
    force_closure: bool
    status: str


def _row(label: str, n_z, hybrid, problem, solution, solve_time: float, iterations: int) -> SweepRow:
    size = problem.problem_size()
    quality = solution.info.get("quality") or problem.quality_at_closure(solution)
    return SweepRow(label, n_z, hybrid, size["variables"], size["equalities"], size["inequalities"],
                    bool(solution.success), iterations, solve_time,
                    {k: float(v) for k, v in solution.objectives.items() if k != "J0"},
                    solution.audit.verdict() if solution.audit is not None else "not audited",
                    bool(quality.get("force_closure", 0.0) > 0.5), solution.status)


def _solve(problem, objective: str, guess, log, label: str, max_iter: int | None = None, out=None):
    """J0 (from ``guess``) then ``objective`` from J0's solution, audited; the last solution,
    its time and iterations over both solves. ``max_iter``: one attempt of at most that many
    iterations per solve. A solution of this problem and objective saved in ``out/<label>``
    by an earlier run is taken as it is (its time and iterations as recorded), and so is a
    saved J0 that failed (the row's outcome: its objective was never solved); a saved failure
    only if it had the same ``max_iter`` (run again with more iterations, it is solved again)."""

    path = _path(out, label)
    if path is not None and (path / "metadata.json").is_file():
        try:
            saved = GraspSolution.load(path)
        except ResultFileError:
            saved = None
        row = saved is not None and (saved.objective == objective or (saved.objective == "J0" and not saved.success))
        same_cap = row and (saved.success or saved.info.get("sweep_max_iter", "unknown") == max_iter)
        if row and same_cap and saved.scenario_digest == problem.scenario.digest:
            saved.audit = audit(saved, problem.model)
            time_, its = saved.info.get("sweep_time", saved.solve_time), saved.info.get("sweep_iterations", saved.iterations)
            solved = objective if saved.objective == objective else f"J0 (so no {objective})"
            log(f"[{label}] {solved} from {path} (an earlier run): {saved.status}; audit {saved.audit.verdict()}")
            return saved, time_, its
    options = {"max_iter": max_iter} if max_iter else None
    first = problem.solve("J0", initial_guess=guess, progress=True, options=options)
    sol, time_, its = first, first.solve_time, first.iterations
    if objective != "J0" and first.success:
        sol = problem.solve(objective, initial_guess=first, progress=True, options=options)
        time_, its = time_ + sol.solve_time, its + sol.iterations
    sol.info["sweep_time"], sol.info["sweep_iterations"], sol.info["sweep_max_iter"] = time_, its, max_iter
    sol.audit = audit(sol, problem.model)
    sol.info["audit"] = sol.audit.to_dict()
    solved = objective if sol is not first or objective == "J0" else "J0 (so no " + objective + ")"
    log(f"[{label}] {solved}: {sol.status}, {its} iterations, {time_:.1f} s; audit {sol.audit.verdict()}")
    return sol, time_, its


def sweep(scenario: Scenario, counts: list[int], hybrid: int | None = None, objective: str = "J2",
          out: str | Path | None = None, log=print, max_iter: int | None = None, kinematics: str = "synergies",
          actuation: str = "independent") -> list[SweepRow]:
    """The independent OCP and the synergy OCP for each of ``counts`` (see the module
    docstring); with ``out``, each solution in ``out/<label>/`` and the table in
    ``synergy_ocp.md`` and ``synergy_ocp.json``, and the figures; run again on the same
    ``out``, the solves saved there are taken as they are. ``max_iter`` bounds each solve of
    the synergy OCPs (one attempt; a grasp the synergies cannot close makes IPOPT crawl).
    ``kinematics`` and ``actuation`` (``[synergies]`` of the scenario schema): what follows the
    synergies, the fingers' joint angles (postural) and/or their torques (synergistic)."""
    rows, t0 = [], time.perf_counter()
    base = with_values(scenario, {"synergies": None}) if scenario.synergies else scenario
    log(f"[independent] building {base.name} ...")
    problem = GraspProblem(base)
    sol, solve_time, its = _solve(problem, objective, None, log, "independent", out=out)
    rows.append(_row("independent", None, None, problem, sol, solve_time, its))
    _save(sol, out, "independent")
    guesses = {None: sol, hybrid: sol}
    for n_z in counts:
        for k in ([0] if hybrid is None else [0, hybrid]):
            label = (f"n_z = {n_z}" + (", free angles" if kinematics == "independent" else "")
                     + (", synergy torques" if actuation == "synergies" else "") + (f", hybrid {k}" if k else ""))
            variant = with_values(base, {"synergies.n_z": int(n_z), "synergies.hybrid": int(k),
                                         "synergies.kinematics": kinematics, "synergies.actuation": actuation})
            log(f"[{label}] building ({time.perf_counter() - t0:.0f} s elapsed) ...")
            problem = GraspProblem(variant)
            previous = guesses.get(k) if guesses.get(k) is not None and guesses[k].success else guesses[None]
            sol, solve_time, its = _solve(problem, objective, previous, log, label, max_iter, out)
            rows.append(_row(label, int(n_z), int(k), problem, sol, solve_time, its))
            _save(sol, out, label)
            if sol.success:
                guesses[k] = sol
    if out is not None:
        write(rows, scenario, objective, Path(out))
    return rows


def _path(out, label: str) -> Path | None:
    return Path(out) / label.replace(" = ", "_").replace(", ", "_").replace(" ", "_") if out is not None else None


def _save(solution, out, label: str) -> None:
    if out is not None:
        solution.save(_path(out, label))


def table(rows: list[SweepRow], objective: str) -> str:
    """The sweep as a Markdown table, with each row's size and time over the independent OCP's."""
    ref = rows[0]
    lines = ["| OCP | variables (ratio) | equalities | inequalities | success | iterations | time (s, ratio) | "
             "J1 (closure) | J2 | J3 | audit | force closure |", "|" + "---|" * 12]
    for r in rows:
        o = r.objectives
        lines.append(f"| {r.label} | {r.variables} ({r.variables / ref.variables:.3f}) | {r.equalities} | "
                     f"{r.inequalities} | {r.success} | {r.iterations} | {r.solve_time:.1f} "
                     f"({r.solve_time / max(ref.solve_time, 1e-9):.2f}) | {o.get('J1', float('nan')):.4g} | "
                     f"{o.get('J2', float('nan')):.4g} | {o.get('J3', float('nan')):.4g} | {r.audit} | "
                     f"{'yes' if r.force_closure else 'no'} |")
    return "\n".join(lines)


def write(rows: list[SweepRow], scenario: Scenario, objective: str, out: Path) -> None:
    """``synergy_ocp.md``, ``synergy_ocp.json`` and the figures (``synergy_ocp.png``/``.svg``)."""
    out.mkdir(parents=True, exist_ok=True)
    head = (f"# Synergy-driven OCP of {scenario.name}, objective {objective}\n\n"
            "Each solve: J0 from the previous row's solution (the first from the kinematic guess), then "
            f"{objective} from J0's; time and iterations over both.\n\n")
    (out / "synergy_ocp.md").write_text(head + table(rows, objective) + "\n")
    (out / "synergy_ocp.json").write_text(json.dumps({"scenario": scenario.name, "objective": objective,
                                                      "rows": [asdict(r) for r in rows]}, indent=2))
    figure(rows, objective, out)


def figure(rows: list[SweepRow], objective: str, out: Path) -> None:
    """The objective and the solve time against ``n_z`` (pure and hybrid), the independent OCP
    as a line; failed solves as open markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = rows[0]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, unit in ((axes[0], objective, ""), (axes[1], "time", " (s)")):
        value = (lambda r: r.solve_time) if key == "time" else (lambda r: r.objectives.get(key, float("nan")))
        ax.axhline(value(ref), color="grey", linestyle="--", label="independent joints")
        for hybrid, marker in ((0, "o"), (None, "s")):
            sel = [r for r in rows[1:] if (r.hybrid == 0) == (hybrid == 0)]
            if not sel:
                continue
            label = "synergies" if hybrid == 0 else f"hybrid ({sel[0].hybrid} nodes)"
            ax.plot([r.n_z for r in sel], [value(r) for r in sel], marker=marker, label=label)
            failed = [r for r in sel if not r.success]
            ax.plot([r.n_z for r in failed], [value(r) for r in failed], marker, mfc="white", color="red")
        ax.set_xlabel("synergies n_z")
        ax.set_ylabel(f"{key}{unit}")
        ax.invert_xaxis()
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(out / f"synergy_ocp.{ext}", dpi=120)
    plt.close(fig)
