"""The ``dmocc`` command line.

    dmocc check-hand two_finger --out results/two_finger
    dmocc generate-urdf hand_models/params/two_finger_95th.toml -o my_hand.urdf
    dmocc bench integrator --out results/bench

Run ``dmocc COMMAND --help`` for each command's options.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from dmocc.extras import MissingExtra
from dmocc.ocp.objectives import THESIS
from dmocc.solution import writable_directory


def _check_hand(args: argparse.Namespace) -> int:
    from dmocc.checks import check_hand
    from hand_models import HandModelError, load_hand

    if args.samples < 1:
        print(f"dmocc: --samples must be at least 1 (nothing is checked with {args.samples})", file=sys.stderr)
        return 2
    try:
        model = load_hand(args.hand, floating_base=args.floating_base)
    except (HandModelError, FileNotFoundError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    print(model.summary())
    print(f"checking against Pinocchio on {args.samples} random configurations within the joint limits ...")
    report = check_hand(model, n_samples=args.samples, seed=args.seed)
    for key, value in report["worst"].items():
        flag = "ok" if value <= report["tolerances"][key] else "FAILED"
        print(f"  {key:22s} worst {value:9.2e}  (tolerance {report['tolerances'][key]:.0e})  {flag}")
    print(f"  P has full column rank {model.nu}: {report['P_full_rank']}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "hand_check.json").write_text(json.dumps(report, indent=2))
        (out / "hand_summary.txt").write_text(model.summary() + "\n")
        print(f"wrote {out / 'hand_check.json'} and {out / 'hand_summary.txt'}")
    print("PASSED" if report["passed"] else "FAILED")
    return 0 if report["passed"] else 1


def _generate_urdf(args: argparse.Namespace) -> int:
    from hand_models.generate import generate_description, generate_urdf, write_bundled

    if args.params is None:
        for path in write_bundled():
            print(f"wrote {path}")
        return 0
    try:
        text = generate_urdf(args.params)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    if args.output:
        out = Path(args.output)
        out.write_text(text)
        description = out.with_name(out.stem + ".hand.toml")
        description.write_text(generate_description(args.params, out.name))
        print(f"wrote {out} and its hand description {description}")
    else:
        sys.stdout.write(text)
    return 0


def _report(args: argparse.Namespace) -> int:
    from dmocc.report import write_report

    try:
        size = write_report(args.source, args.output, animations=not args.no_animations,
                            echo=lambda m: print(m, file=sys.stderr, flush=True))
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}: {size / 1e6:.1f} MB, opens from file:// without network")
    return 0


def _validate(args: argparse.Namespace) -> int:
    import tomllib

    from dmocc.runner import load_study
    from dmocc.scenario import load

    from hand_models.generate import read_parameters

    if args.reference:
        from dmocc.schema import file_reference

        sys.stdout.write(file_reference())
        return 0
    if not args.files:
        print("dmocc validate: give files to check, or --reference", file=sys.stderr)
        return 2
    bad = 0
    for name in args.files:
        try:
            path = Path(name)
            kind = "scenario"
            if path.name.endswith(".hand.toml"):
                kind = "hand description"
            elif path.suffix:
                with open(path, "rb") as f:
                    raw = tomllib.load(f)
                if isinstance(raw.get("hand"), dict) or {"common", "models"} & set(raw):
                    kind = "hand parameters"
                elif not ({"hand", "contacts"} & set(raw)):
                    kind = "study"
            if kind == "hand description":
                from hand_models.description import read_description

                d = read_description(path)
                print(f"{name}: a valid hand description ({d.hand}: digits {', '.join(d.digits)}; "
                      f"{len(d.surfaces)} contact surfaces; {len(d.roles)} joints in "
                      f"{len(set(d.roles.values()))} roles)")
            elif kind == "hand parameters":
                raw = read_parameters(path)
                what = (f"{len(raw['models'])} thumb models" if "models" in raw else
                        f"{raw['hand'].get('name', path.stem)}: {raw['hand']['base']} base, digits "
                        f"{', '.join(raw['hand']['digits'])}")
                print(f"{name}: valid hand parameters ({what})")
            elif kind == "study":
                study = load_study(path)
                print(f"{name}: a valid study ({study.kind}, {len(study.cases)} cases, {study.n_tasks} tasks)")
            else:
                sc = load(name)
                print(f"{name}: a valid scenario ({sc.name}: {sc.hand} hand, {sc.contact_model} contacts, "
                      f"N_k = {sc.nodes_reaching}, N_m = {sc.nodes_manipulation})")
        except (OSError, ValueError, tomllib.TOMLDecodeError) as err:
            bad += 1
            print(f"dmocc: {err}", file=sys.stderr)
    return 2 if bad else 0


def _solve(args: argparse.Namespace) -> int:
    from dmocc.ocp.problem import GraspProblem
    from dmocc.scenario import load
    from dmocc.solution import GraspSolution

    if args.max_iter is not None and args.max_iter < 1:
        print(f"dmocc: --max-iter must be at least 1, got {args.max_iter}", file=sys.stderr)
        return 2
    try:
        scenario = load(args.scenario).with_grid(args.grid)
        if args.hand:
            scenario = scenario.with_hand(args.hand)
        writable_directory(args.out)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    print(f"building the optimal control problem of {scenario.name} ...", file=sys.stderr, flush=True)
    try:
        problem = GraspProblem(scenario)
    except (OSError, ValueError) as err:  # e.g. a URDF without its hand description
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    print(f"built in {problem.build_time:.1f} s: {problem.problem_size()}", file=sys.stderr)
    from dmocc.program import GuessMismatch

    print(f"solving {args.objective} with {args.solver} ...", file=sys.stderr, flush=True)
    options = None if args.max_iter is None else {"max_iter": args.max_iter}
    try:
        guess = GraspSolution.load(args.guess) if args.guess else None
        solution = problem.solve(args.objective, initial_guess=guess, solver=args.solver, options=options,
                                 verbose=args.verbose, progress=not (args.quiet or args.verbose))
    except (OSError, GuessMismatch) as err:
        print(f"dmocc: --guess {args.guess}: {err}", file=sys.stderr)
        return 2
    from dmocc.audit import audit

    solution.info["quality"] = problem.quality_at_closure(solution)
    solution.audit = audit(solution, problem.model)
    solution.info["audit"] = solution.audit.to_dict()
    out = solution.save(args.out)
    print(solution.summary())
    print(solution.audit.summary())
    print(f"wrote {out}")
    if not solution.success:
        worst = solution.violations()
        where = (f"worst constraint group {worst[0].group!r} violated by {worst[0].amount:.2e} at {worst[0].label}"
                 if worst else "no constraint group recorded")
        print(f"dmocc: solve failed ({solution.status}); {where}", file=sys.stderr)
        return 1
    return 0


def _study(args: argparse.Namespace) -> int:
    from dmocc.plots import study_figures
    from dmocc.scenario import load
    from dmocc.study import run_study

    try:
        scenario = load(args.scenario).with_grid(args.grid)
        writable_directory(args.out)
        tables = run_study(scenario, args.out, solver=args.solver, verbose=args.verbose,
                           figures=study_figures, progress=not (args.quiet or args.verbose))
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    failed = [j for j, s in tables["status"].items() if not s["success"]]
    print(_study_summary(Path(args.out), tables))
    if failed:
        print(f"dmocc: objectives {failed} failed to solve", file=sys.stderr)
        return 1
    return 0


def _study_summary(out: Path, tables: dict) -> str:
    """A few lines at the end of a study: each objective's outcome and audit verdict, where
    the results are and how to look at them (the whole report is in study.md)."""
    lines = [f"{tables['scenario']}: {len(tables['status'])} objectives solved in {tables['total_time']:.0f} s"]
    for j, s in tables["status"].items():
        try:
            audit = json.loads((out / j / "metadata.json").read_text())["info"]["audit"]
            verdict = "audit passes" if audit["passed"] else f"audit fails: {', '.join(audit['failed'])}"
        except (OSError, KeyError, ValueError):
            verdict = "no audit"
        lines.append(f"  {j}: {'success' if s['success'] else 'FAILED'}, {s['iterations']} iterations, "
                     f"{s['solve_time']:.1f} s; {verdict}")
    lines += [f"report (tables, audit, comparison with the thesis): {out / 'study.md'}; CSV tables and figures "
              f"(PNG, SVG) beside it",
              f"look at a motion: dmocc view {out / 'J2'}   (or dmocc export-html {out / 'J2'} -o grasp.html)"]
    return "\n".join(lines)


def _audit(args: argparse.Namespace) -> int:
    import time

    from dmocc.audit import audit, audit_table, solution_directories, write_audit
    from dmocc.solution import GraspSolution

    root = Path(args.path)
    labelled, t0 = [], time.perf_counter()
    try:
        directories = solution_directories(root)
        for i, d in enumerate(directories):
            label = str(d.relative_to(root)) if d != root else d.name
            report = audit(GraspSolution.load(d))
            labelled.append((label, report))
            elapsed = time.perf_counter() - t0
            eta = elapsed / (i + 1) * (len(directories) - i - 1)
            print(f"[{i + 1}/{len(directories)}] {label}: {report.verdict()} "
                  f"({elapsed:.0f} s elapsed, ETA {eta:.0f} s)", file=sys.stderr, flush=True)
            print(report.summary())
    except (FileNotFoundError, KeyError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    try:
        written = write_audit(labelled, root)  # before the table, which a closed pipe may cut short
    except OSError as err:
        print(f"dmocc: could not write the audit file in {root}: {err}", file=sys.stderr)
        return 2
    print()
    print(audit_table(labelled))
    print(f"wrote {written}")
    failing = [label for label, r in labelled if not r.passed]
    if failing:
        print(f"dmocc: {len(failing)} of {len(labelled)} solutions fail the audit: {', '.join(failing)}",
              file=sys.stderr)
        return 1
    return 0


def _refine(args: argparse.Namespace) -> int:
    from dmocc.refine import refine, report
    from dmocc.scenario import load

    if args.levels < 2:
        print(f"dmocc: --levels must be at least 2 (a coarse and a finer grid), got {args.levels}", file=sys.stderr)
        return 2
    try:
        scenario = load(args.scenario)
        if args.out:
            writable_directory(args.out)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    solutions, changes = refine(scenario, args.objective, args.levels, args.out,
                                log=lambda line: print(line, file=sys.stderr, flush=True))
    print(report(scenario, args.objective, solutions, changes))
    if args.out:
        print(f"wrote {Path(args.out) / 'refine.md'}, refine.json and level_*/")
    if not all(s.success for s in solutions):
        print("dmocc: a level failed to solve", file=sys.stderr)
        return 1
    return 0 if changes[-1].converged() else 1


def _synergy_ocp(args: argparse.Namespace) -> int:
    from dmocc.scenario import load
    from dmocc.synergy_ocp import sweep, table

    try:
        counts = [int(c) for c in args.n_z.split(",")]
        if not counts or any(not 1 <= c <= 15 for c in counts):
            raise ValueError(f"--n-z {args.n_z!r}: give synergy counts from 1 to 15, e.g. 15,10,5,3,2")
        scenario = load(args.scenario)
        if args.hybrid is not None and not 1 <= args.hybrid < scenario.nodes_reaching:
            raise ValueError(f"--hybrid {args.hybrid}: give 1 to nodes_reaching - 1 = {scenario.nodes_reaching - 1} "
                             "reaching nodes before closure with independent fingers")
        if args.kinematics == args.actuation == "independent":
            raise ValueError("--kinematics independent needs --actuation synergies: otherwise nothing follows the "
                             "synergies")
        if args.out:
            writable_directory(args.out)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    rows = sweep(scenario, counts, args.hybrid, args.objective, args.out,
                 log=lambda line: print(line, file=sys.stderr, flush=True), max_iter=args.max_iter,
                 kinematics=args.kinematics, actuation=args.actuation)
    print(table(rows, args.objective))
    if args.out:
        print(f"wrote {Path(args.out) / 'synergy_ocp.md'}, synergy_ocp.json, synergy_ocp.png and one folder per solve")
    return 0 if rows[0].success else 1


def _thumb_workspace(args: argparse.Namespace) -> int:
    from dmocc import thumb_workspace as tw

    settings = tw.WorkspaceSettings(divisions=args.divisions, alpha=args.alpha * 1e-3,
                                    resolution=None if args.resolution == 0 else args.resolution * 1e-3)
    try:
        tw.run(args.out, tuple(args.model) if args.model else tw.THUMB_MODELS, settings, workers=args.workers)
    except ValueError as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    print((Path(args.out) / "table_2_2.md").read_text())
    return 0


def _motion(args: argparse.Namespace):
    from dmocc.viewer import motion_from_solution, motion_from_trajectory
    from hand_models import load_hand

    if args.urdf:
        data = np.load(args.source)
        if "theta" not in data or "t" not in data:
            raise ValueError(f"{args.source}: a trajectory file needs arrays 't' and 'theta'")
        return motion_from_trajectory(load_hand(args.urdf), data["t"], data["theta"], title=Path(args.source).stem)
    return motion_from_solution(args.source)


def _view(args: argparse.Namespace) -> int:
    from dmocc.viewer import view

    try:
        motion = _motion(args)
    except (OSError, ValueError, KeyError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    view(motion, duration=args.duration)
    return 0


def _export_html(args: argparse.Namespace) -> int:
    from dmocc.viewer import export_html

    try:
        motion = _motion(args)
    except (OSError, ValueError, KeyError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    size = export_html(motion, args.output, duration=args.duration)
    print(f"wrote {args.output}: {size / 1e6:.2f} MB, opens from file:// without network")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from dmocc.plots import plot_directory

    try:
        written = plot_directory(args.source, args.joints.split(",") if args.joints else None)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0


def _synergies(args: argparse.Namespace) -> int:
    from synergies import run_sweep

    n_z = [int(v) for v in args.n_z.split(",")] if args.n_z else list(range(15, 0, -1))
    if any(not 1 <= v <= 15 for v in n_z):
        print("dmocc: --n-z values must be between 1 and 15", file=sys.stderr)
        return 2
    if args.radius is not None and not args.radius > 0:
        print(f"dmocc: --radius must be a positive length in m, got {args.radius}", file=sys.stderr)
        return 2
    swept = run_sweep(args.grasp, args.out, nodes=args.nodes, n_z_values=n_z, reference=not args.no_reference,
                      hybrid=not args.no_hybrid, start=args.start, radius=args.radius)
    out = Path(args.out)
    if not args.no_html:
        from dmocc.viewer import export_html, motion_from_trajectory
        from synergies.sweep import ANIMATED

        for label, name in ANIMATED.items():
            if label in swept["results"]:
                thetas = swept["results"][label].thetas
                motion = motion_from_trajectory(swept["model"], np.arange(len(thetas), dtype=float), thetas,
                                                title=f"{args.grasp} {label}")
                export_html(motion, out / f"{name}.html")
    print(f"wrote {out / 'sweep.md'} (the tables), sweep.csv and sweep.json"
          + ("" if args.no_html else "; the closing motions: " + ", ".join(str(p) for p in sorted(out.glob("*.html")))))
    return 0


def _run_study(args: argparse.Namespace) -> int:
    from dmocc.runner import STUDY_DIR, StudyInUse, load_study, run_study_file

    path = Path(args.study)
    if not path.suffix:
        path = STUDY_DIR / f"{args.study}.toml"
    try:
        study = load_study(path)
        writable_directory(args.out)
    except (OSError, ValueError) as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    try:
        rows = run_study_file(study, args.out, workers=args.workers, scheduler=args.scheduler,
                         retry_failed=args.retry_failed)
    except StudyInUse as err:
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dmocc: interrupted; the finished tasks are kept in {args.out}, the ones in flight were removed: "
              f"the same command resumes the study", file=sys.stderr)
        return 130
    failed = [r["task"] for r in rows if not r["success"]]
    print(f"catalogue: {Path(args.out) / 'catalogue.csv'} ({len(rows)} tasks, {len(failed)} failed)")
    if rows:
        print((Path(args.out) / "summary.md").read_text(), end="")
    return 1 if failed else 0


def _bench(args: argparse.Namespace) -> int:
    from dmocc import bench

    if args.which == "integrator":
        bench.integrator(args.out)
    elif args.which == "thumb":
        bench.thumb(workers=args.workers, out_dir=args.out)
    elif args.which == "runner":
        bench.runner(out_dir=args.out)
    elif args.which == "synergies":
        bench.synergies(out_dir=args.out)
    elif args.which == "derivatives":
        bench.derivatives(out_dir=args.out)
    elif args.which == "study":
        bench.study((args.scenario or ["tip_pinch_hard"])[0], draws=args.draws, objectives=tuple(args.objective or ["J0"]),
                    workers=args.workers, out_dir=args.out)
    elif args.baseline:
        try:
            bench.baseline_commit(args.baseline)
        except ValueError as err:
            print(f"dmocc: {err}", file=sys.stderr)
            return 2
        bench.grasp_against(args.baseline, args.scenario or None, repeats=args.repeats, out_dir=args.out)
    else:
        bench.grasp(args.scenario or None, repeats=args.repeats, sqp=not args.no_sqp, out_dir=args.out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dmocc",
        description="Optimal-control simulation of human hand grasping (DMOCC in director coordinates).",
    )
    parser.add_argument("--compile", action="store_true",
                        help="compile the OCP's kernels (its constraints and their first and second derivatives) "
                             "with the C compiler, for this machine's processor "
                             "(-march=native where the compiler takes it; minutes, once per machine "
                             "and scenario structure; cached in ~/.cache/dmocc or $DMOCC_CACHE); the same as "
                             "DMOCC_COMPILE=1. The solves do not wait: they start on CasADi's virtual machine and move "
                             "to quick (-O0) and then optimised libraries as these are built in the background "
                             "(at the lowest priority, one batch at a time per machine; "
                             "DMOCC_COMPILE_WAIT=1: build the optimised ones first)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check-hand", help="load a hand and verify its director model against Pinocchio",
                       description="Load a bundled hand (two_finger, two_finger_95th, full_hand, allegro) or a URDF, "
                                   "print its bodies and joints, and check Fd, constraints, P, Bt and energies "
                                   "against Pinocchio on random configurations.")
    p.add_argument("hand", help="bundled hand name or URDF path")
    p.add_argument("--samples", type=int, default=20, help="random configurations (default 20)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--floating-base", action="store_true", help="add a free root joint to a fixed-base URDF")
    p.add_argument("--out", help="directory for hand_check.json and hand_summary.txt")
    p.set_defaults(func=_check_hand)

    p = sub.add_parser("generate-urdf", help="write a hand URDF from a parameter file",
                       description="Generate a hand URDF from a hand parameter file (hand_models/params/*.toml), "
                                   "and with -o its hand description beside it (NAME.hand.toml: digits, contact "
                                   "surfaces, joint roles, couplings; hand_models.description). Without a file, "
                                   "rewrite the bundled URDFs and descriptions.")
    p.add_argument("params", nargs="?", help="hand parameter file (.toml)")
    p.add_argument("-o", "--output", help="URDF file to write, its description beside it (default: the URDF on "
                                          "standard output)")
    p.set_defaults(func=_generate_urdf)

    from dmocc.scenario import available

    p = sub.add_parser("solve", help="solve one grasp scenario for one objective",
                       description="Solve the hybrid two-phase grasping OCP of a scenario (bundled: "
                                   f"{', '.join(available())}; or a scenario .toml) for objective J0-J4 and write "
                                   "the solution directory (metadata.json + arrays.npz). Exits 1 if the solve fails "
                                   "(the failed result and its per-group violations are still written).")
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--objective", default="J0", choices=THESIS,
                   help="J0 unity (feasibility), J1 contact centroid, J2 torque rate, J3 normal forces, J4 comfort")
    p.add_argument("--out", required=True, help="solution directory to write")
    p.add_argument("--guess", help="a solution directory to start from (default: the scenario's kinematic guess); "
                                   "a solution of the same objective also gives its multipliers, and a still "
                                   "optimal one stops at once")
    p.add_argument("--hand", help="override the scenario's hand (bundled name or URDF path; a URDF needs its hand "
                                  "description NAME.hand.toml beside it, which dmocc generate-urdf -o writes)")
    p.add_argument("--grid", default="resolved", choices=["resolved", "thesis"],
                   help="node counts: the scenario's resolved default (30 + 30, damped joints), or thesis "
                        "table 5.1's (5-7 + 12-15) with the thesis' undamped hand, for comparison with the "
                        "thesis; dmocc audit says which motions resolve")
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "sqp"], help="NLP solver (default ipopt)")
    _output_flags(p)
    p.add_argument("--max-iter", type=int, metavar="N",
                   help="stop the solver after N iterations, in one attempt; a solve stopped there counts as "
                        "failed (default: IPOPT 1000 from the default guess and 600 from a --guess, then "
                        "once more from the same start with other settings up to 3000, after at most 150 "
                        "from the multipliers of a --guess of the same objective; "
                        "SQP 500)")
    p.set_defaults(func=_solve)

    p = sub.add_parser("validate", help="check scenario, study and hand parameter files without solving",
                       description="Check each file against its schema (dmocc.schema, hand_models.schema): "
                                   "unknown keys (with the closest valid one), types, finite numbers, physical "
                                   "ranges, ordered bounds; for a study also each grid value and draw bound on "
                                   "each of its scenarios, and its [solver] options with IPOPT. Scenario, study "
                                   "and hand parameter files (hand_models/params/*.toml) are told apart by their "
                                   "keys, hand descriptions (*.hand.toml, beside a URDF) by their name and "
                                   "checked against their URDF. Exit 2 if any file fails.")
    p.add_argument("files", nargs="*", help="scenario, study or hand parameter .toml files, or bundled scenario names")
    p.add_argument("--reference", action="store_true",
                   help="print the reference of every file kind (keys, types, ranges, defaults; "
                        "docs/file_reference.md) instead")
    p.set_defaults(func=_validate)

    p = sub.add_parser("study", help="solve J0..J4 for a scenario and write the thesis' tables and figures",
                       description="J0 for feasibility, then J1-J4 warm-started from it; writes each solution, "
                                   "study.md and CSV tables (objective cross table, phase durations, Q1/Q2) and "
                                   "the chapter 5 figures.")
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "sqp"])
    _output_flags(p)
    p.add_argument("--grid", default="resolved", choices=["resolved", "thesis"],
                   help="node counts: the scenario's resolved default, or thesis table 5.1's")
    p.set_defaults(func=_study)

    p = sub.add_parser("audit", help="check solutions as physics, with references the OCP does not use",
                       description="Audit a solution directory, or every solution below a study directory: "
                                   "rotation per time step (joints, object), Pinocchio's RNEA against the applied "
                                   "torques (with the contact forces), an open-loop replay of the reach with "
                                   "Pinocchio's ABA and scipy's DOP853, the grid-scale oscillation of the "
                                   "torques, the object's Newton-Euler balance by finite differences; and the "
                                   "contacts: coal's penetration of every collision geometry of the hand at every "
                                   "node and three instants between nodes, the friction cones about the object's "
                                   "and the digit's normals, the contacts' distance from their face's edges, a "
                                   "soft contact's spin axis and torsional friction. Prints a verdict per "
                                   "solution and a table, writes audit.json in PATH; exits 1 if any solution "
                                   "fails. Limits (issues 22 and 23): steps 10 deg, inverse dynamics median 2 % "
                                   "and largest 10 % of a joint's torque range (at least 1 % of its bound), replay "
                                   "3 deg at closure, oscillation 10 %, object residuals 1e-3 of its weight (and "
                                   "weight x smallest half-extent); penetration 0 mm (0.01 mm numerical), 1 mm "
                                   "within 5 mm of a contact point; cone ratios 1; edge margin; spin axis 2 deg.")
    p.add_argument("path", help="a solution directory (metadata.json) or a study directory")
    p.set_defaults(func=_audit)

    p = sub.add_parser("refine", help="mesh refinement: one objective at N, 2N, 4N nodes per phase",
                       description="Solve a scenario for one objective on its default grid (J0 from the kinematic "
                                   "guess, then the objective from J0), then with 2, 4, ... times the nodes per "
                                   "phase, each level from the coarser solution interpolated onto its grid (for J1, "
                                   "J3 and J4 moved onto the level's constraints by Newton projection first). The "
                                   "per-step bounds are rescaled so that every level poses the same continuous "
                                   "problem (rotation per step / f, its change / f^2, support steps x f, the event ramps' "
                                   "speed bound and the smoothing's per-step weights), and every "
                                   "level minimises level 0's weighted sum (its terms scaled as level 0's). Prints "
                                   "each level's objective, durations and audit verdict, and the changes between "
                                   "levels (objective and durations in %, joints RMS and largest in deg, torques "
                                   "over their range); exits 1 unless the last refinement changes the objective "
                                   "and durations by < 5 % and the joints by < 2 deg RMS (issue 22). Where a finer level "
                                   "finds a lower optimum, the coarser levels are solved again from it (the report's "
                                   "start column says so); run again on the same --out, it resumes from the levels saved "
                                   "there. The finest level (4N = 120 + 120 nodes at the default grid) took from under a "
                                   "minute to 30 minutes in the eight bundled J2 and J3 runs, on a 2-core machine shared "
                                   "with other solves.")
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--objective", default="J2", choices=THESIS, help="default J2")
    p.add_argument("--levels", type=int, default=3, help="grids N, 2N, ... (default 3: N, 2N, 4N)")
    p.add_argument("--out", help="directory for level_<L>/ solutions, refine.md and refine.json")
    p.set_defaults(func=_refine)

    p = sub.add_parser("synergy-ocp", help="the grasping OCP with a reach driven by n_z synergies, swept",
                       description="Solve a full-hand scenario (e.g. tripod_sphere, power_cylinder) with independent "
                                   "joints, then with the fingers' joint angles at the reaching nodes following the "
                                   "first n_z of Santello's synergies from the start posture (thesis eq. 6.2-6.3; the "
                                   "wrist and the torques independent, the manipulation free), or with "
                                   "--actuation synergies their torques tau_hold + B_z sigma of n_z synergy torques "
                                   "about the torques that hold the start posture (with "
                                   "--kinematics independent: joint angles free), for each n_z given, "
                                   "each warm-started from the previous solve; with --hybrid K also the hybrid form "
                                   "(eq. 6.9: independent fingers for the last K reaching nodes). Each solve is J0, "
                                   "then --objective from it. Prints a table of problem size, iterations, time (and "
                                   "their ratios to the independent OCP), J1-J3, success, audit verdict and force "
                                   "closure at the closure node; with --out also each solution, synergy_ocp.md/.json "
                                   "and a figure of the objective and the time against n_z.")
    p.add_argument("scenario", help="scenario name or .toml file (a hand with Santello's joints: full_hand)")
    p.add_argument("--n-z", default="15,10,5,3,2", help="synergy counts, comma-separated (default 15,10,5,3,2)")
    p.add_argument("--hybrid", type=int, help="also the hybrid form, with this many independent reaching nodes")
    p.add_argument("--objective", default="J2", choices=THESIS, help="default J2")
    p.add_argument("--out", help="directory for the solutions, the table and the figure; run again on it, the "
                                 "solves saved there are kept (a failed one only if it had the same --max-iter)")
    p.add_argument("--kinematics", default="synergies", choices=("synergies", "independent"),
                   help="the fingers' joint angles at the synergy nodes: postural synergies (default) or free")
    p.add_argument("--actuation", default="independent", choices=("independent", "synergies"),
                   help="the fingers' torques at the synergy nodes: independent (default) or synergy torques")
    p.add_argument("--max-iter", type=int, help="iterations of each synergy OCP solve (one attempt; default: the "
                                                "solver's attempts, up to thousands of iterations where the "
                                                "synergies cannot close the grasp)")
    p.set_defaults(func=_synergy_ocp)

    p = sub.add_parser("thumb-workspace", help="thumb-tip workspace volumes of the thumb models (thesis table 2.2)",
                       description="For each thumb model (base, variant_1..4, universal; urdf/thumb_*.urdf) and each "
                                   "RoM of thesis table 2.1, move the thumb through divisions^5 postures, compute the "
                                   "alpha-shape volume of the tip cloud, check that the grasp cloud lies inside the "
                                   "maximum shape and measure the metacarpal's internal rotation; writes table_2_2.md/"
                                   ".csv, report.md, alpha_shapes.npz and figures 2.7 and 2.8.")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--model", action="append", help="only this thumb model (repeatable)")
    p.add_argument("--divisions", type=int, default=13, help="values per DoF (default 13, as the thesis)")
    p.add_argument("--alpha", type=float, default=5.0, help="alpha radius in mm (default 5: the thesis' 0.5 cm)")
    p.add_argument("--resolution", type=float, default=1.25,
                   help="thin clouds to one point per cube of this side in mm before the tetrahedralisation "
                        "(default 1.25 = alpha/4: -0.5 %% in volume, 3x faster; 0 keeps every point)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: one per core)")
    p.set_defaults(func=_thumb_workspace)

    for name, func, text in (("view", _view, "serve a motion in a meshcat viewer on 127.0.0.1 until Ctrl-C"),
                             ("export-html", _export_html, "write a motion as one self-contained HTML animation")):
        p = sub.add_parser(name, help=text,
                           description=f"{text[0].upper()}{text[1:]}. SOURCE is a solution directory (dmocc solve / "
                                       "study), or with --urdf a .npz trajectory with arrays 't' (s) and 'theta' "
                                       "(Pinocchio configurations, one row per time), e.g. from dmocc.simulate. The "
                                       "hand, the object, contact points, force arrows (3 cm = largest force) and "
                                       "friction cones are drawn, with the phase, node and time in a label.")
        p.add_argument("source", help="solution directory, or trajectory .npz with --urdf")
        p.add_argument("--urdf", help="hand (bundled name or URDF path) for a trajectory file")
        p.add_argument("--duration", type=float, default=6.0, help="playback length in seconds (default 6)")
        if name == "export-html":
            p.add_argument("-o", "--output", required=True, help="HTML file to write")
        p.set_defaults(func=func)

    p = sub.add_parser("plot", help="write the figures of a solution or study directory (PNG and SVG)",
                       description="Figures with matplotlib: for a solution, joint torques (every joint, or "
                                   "--joints), contact forces, contact points and a snapshot of the postures; for a "
                                   "study directory, the same per objective side by side plus the Q1/Q2 bars "
                                   "(thesis fig. 5.18).")
    p.add_argument("source", help="solution or study directory")
    p.add_argument("--joints", metavar="NAMES", help="comma-separated joints whose torques to draw (default: all)")
    p.set_defaults(func=_plot)

    p = sub.add_parser("report", help="a study or solution as one self-contained HTML page",
                       description="One HTML file with the objective, duration and quality tables, the physical "
                                   "audit of every solution, the figures and each solution's 3-D animation (the "
                                   "meshcat export), navigable per objective; everything inline, so it opens "
                                   "from disk with no network (about 3 MB per animation).")
    p.add_argument("source", help="study directory (dmocc study) or solution directory")
    p.add_argument("-o", "--output", required=True, help="HTML file to write")
    p.add_argument("--no-animations", action="store_true", help="tables, audit and figures only (small file)")
    p.set_defaults(func=_report)

    p = sub.add_parser("synergies", help="synergy sweep of a grasp closure (thesis tables 6.1-6.3)",
                       description="Close a grasp with the full hand driven by the first n_z Santello synergies "
                                   "(n_z = 15 ... 1), minimising J1 + J2 and J1 alone; the independent-joint model as "
                                   "reference; hybrid kinematics with 2 synergies (eq. 6.9). Writes sweep.md/.csv/.json "
                                   "(objective values, coal penetration check, problem sizes), postures.png and HTML "
                                   "animations.")
    p.add_argument("grasp", choices=["prismatic2", "tripod"], help="prismatic 2-finger (cylinder) or tripod (sphere)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--nodes", type=int, default=10, help="time nodes N (default 10, as the thesis)")
    p.add_argument("--n-z", help="comma-separated synergy counts (default 15,14,...,1)")
    p.add_argument("--no-html", action="store_true", help="skip the HTML animations")
    p.add_argument("--no-reference", action="store_true", help="skip the independent-joint reference solves")
    p.add_argument("--no-hybrid", action="store_true", help="skip the hybrid kinematics (n_z = 2)")
    p.add_argument("--start", choices=["mean", "reference"], default="mean",
                   help="start posture: Santello's mean posture (default; the synergies are directions about it) "
                        "or the hand's open reference posture")
    p.add_argument("--radius", type=float, metavar="M",
                   help="nominal object radius in m (default 0.015 for the cylinder, 0.03 for the sphere)")
    p.set_defaults(func=_synergies)

    p = sub.add_parser("run-study", help="run or resume a study file: many solves on a process pool or Dask",
                       description="Expand a study file (bundled: dmocc/studies/*.toml, e.g. tip_pinch_friction, "
                                   "thumb_monte_carlo) into tasks and run them on a local process pool or an existing "
                                   "Dask cluster. Each task's result directory is written atomically; running the "
                                   "same command again skips finished tasks. Writes catalogue.csv/.parquet/.png, "
                                   "study.json (seed, parameters, versions), progress.log and solves.log.")
    p.add_argument("study", help="study file (.toml) or bundled study name")
    p.add_argument("--out", required=True, help="study directory (created or resumed)")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
    p.add_argument("--scheduler", help="address of a Dask scheduler, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--retry-failed", action="store_true", help="run failed tasks again")
    p.set_defaults(func=_run_study)

    p = sub.add_parser("bench", help="run a benchmark and print its figures",
                       description="Benchmarks print speed and accuracy figures (never pass/fail). "
                                   "integrator: DEL vs RK4 energy error and steps per second on the two-finger hand, and "
                                   "momentum conservation on the free-floating full hand (figures with --out); "
                                   "grasp: solve time per scenario and objective with each solution's audit verdict, "
                                   "and IPOPT against two SQP "
                                   "iterations on J0 (time per iteration; the SQP does not converge on the OCP), and with "
                                   "--baseline REV the same solves on an earlier revision's code in the same run, as "
                                   "ratios; "
                                   "thumb: the five thumb models of table 2.2, both RoMs, 13^5 points each, and the "
                                   "volume change due to thinning the clouds; runner: speed-up of 2 workers over 1 "
                                   "on a 10-task study, and the per-task overhead of the Dask path; synergies: one "
                                   "sweep (n_z = 15 ... 1, J1 + J2) per grasp, time printed; derivatives: the tip pinch's "
                                   "solver with its node functions inlined, kept as calls, and compiled: build seconds, "
                                   "Hessian and Jacobian milliseconds, J0; study: a seeded study of random draws of "
                                   "friction, mass and lift of one scenario, run as run-study runs it: each case's solve "
                                   "time and what it costs beyond its solves, the problems built and (with --compile) "
                                   "the kernels compiled.")
    p.add_argument("which", choices=["integrator", "grasp", "thumb", "runner", "synergies", "derivatives", "study"],
                   help="which benchmark")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="thumb, study: processes")
    p.add_argument("--out", help="directory for the plot and the JSON figures")
    p.add_argument("--scenario", action="append", help="grasp: only this scenario (repeatable); study: the scenario "
                                                        "(default tip_pinch_hard)")
    p.add_argument("--repeats", type=int, default=1, help="grasp: solves per objective for the median")
    p.add_argument("--no-sqp", action="store_true", help="grasp: skip the SQP (ProxQP) comparison")
    p.add_argument("--baseline", metavar="REV",
                   help="grasp: also run the benchmark on the code of git revision REV (a previous release: a tag, "
                        "branch or commit of this checkout, in a temporary worktree), scenario by scenario in turn "
                        "with this code's, and print this code's solve times over the baseline's and both "
                        "iteration counts (no SQP comparison)")
    p.add_argument("--draws", type=int, default=8, help="study: random draws (cases)")
    p.add_argument("--objective", action="append", choices=THESIS,
                   help="study: objectives per case (repeatable; default J0)")
    p.set_defaults(func=_bench)
    return parser


def _output_flags(p: argparse.ArgumentParser) -> None:
    """The one convention of the solving commands: a live status line per solve by default
    (iteration, objective, violation, seconds), ``--quiet`` for none, ``--verbose`` for the
    solver's own log instead."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--quiet", action="store_true", help="no solver output (default: one live status line "
                                                            "per solve: iteration, objective, violation, time)")
    group.add_argument("--verbose", action="store_true", help="the solver's own iteration log instead of the "
                                                              "status line")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.compile:
        os.environ["DMOCC_COMPILE"] = "1"  # read where the kernels are built, also by the runner's workers
    try:
        return args.func(args)
    except MissingExtra as err:  # an optional part that is not installed: say which extra installs it
        print(f"dmocc: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the output piped into a reader that stopped (``| head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a command killed by it


if __name__ == "__main__":
    sys.exit(main())
