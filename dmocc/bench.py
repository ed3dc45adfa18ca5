"""Benchmarks (figures printed, never asserted): ``dmocc bench integrator|grasp|thumb``.

integrator
    The two-finger hand under gravity, released from a random posture, for
    10 000 steps of 1 ms: energy error of the variational integrator and of an
    explicit fourth-order Runge-Kutta integration of Pinocchio's ABA with the
    same step, printed and plotted; and the steps per second of ``simulate``.
    Then the full hand with a free wrist, no gravity and no torques, from a random
    velocity: the deviation of linear and angular momentum from their initial values
    for both integrators (the DEL conserves them to round-off, discrete Noether theorem;
    RK4 drifts), printed and plotted.

derivatives
    The tip pinch's solver built three ways in one run: the node functions inlined
    into one SX graph, kept as calls (kernels on CasADi's virtual machine), and kept as
    calls with compiled kernels (when a C compiler exists; compiled now if not cached).
    Seconds to form the derivatives, milliseconds per evaluation of the Hessian of the
    Lagrangian and of the constraint Jacobian at the default guess, and J0 from it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from dmocc.extras import require


def _write_report(out_dir: str | Path | None, name: str, report: dict) -> None:
    """``OUT_DIR/NAME_benchmark.json`` when an output directory is given."""
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}_benchmark.json").write_text(json.dumps(report, indent=2))


def _rk4(m, theta0, v0, dt, n_steps, observe):
    """Explicit RK4 of Pinocchio's ABA (no torques) on model ``m``; ``observe(data, q, v)``
    at every step, stacked. Returns the observations and the wall time."""
    data = m.createData()
    zero = np.zeros(m.nv)

    def acc(q, v):
        return pin.aba(m, data, q, v, zero)

    q, v = theta0.copy(), v0.copy()
    out = [observe(data, q, v)]
    t0 = time.perf_counter()
    for _ in range(n_steps):
        k1q, k1v = v, acc(q, v)
        k2q, k2v = v + dt / 2 * k1v, acc(pin.integrate(m, q, dt / 2 * k1q), v + dt / 2 * k1v)
        k3q, k3v = v + dt / 2 * k2v, acc(pin.integrate(m, q, dt / 2 * k2q), v + dt / 2 * k2v)
        k4q, k4v = v + dt * k3v, acc(pin.integrate(m, q, dt * k3q), v + dt * k3v)
        q = pin.integrate(m, q, dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q))
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out.append(observe(data, q, v))
    return np.array(out), time.perf_counter() - t0


def _rk4_energy(model, theta0, v0, dt, n_steps):
    m = model.pin_model

    def energy(data, q, v):
        return pin.computeKineticEnergy(m, data, q, v) + pin.computePotentialEnergy(m, data, q)

    return _rk4(m, theta0, v0, dt, n_steps, energy)


def _rk4_momenta(model, theta0, v0, dt, n_steps):
    """RK4 without gravity; linear and angular momentum about the origin (centroidal
    momentum moved from the centre of mass) at every step, (n + 1, 2, 3)."""
    m = model.pin_model.copy()
    m.gravity.linear[:] = 0.0

    def momenta(data, q, v):
        hg = pin.computeCentroidalMomentum(m, data, q, v)
        c = pin.centerOfMass(m, data, q)
        return np.array([hg.linear, hg.angular + np.cross(c, hg.linear)])

    out, _ = _rk4(m, theta0, v0, dt, n_steps, momenta)
    return out[:, 0], out[:, 1]


def _momentum_run(n_steps: int, dt: float, seed: int) -> tuple[dict, dict]:
    """Free-floating full hand, no gravity: momentum deviation of DEL and RK4."""
    from dmocc.simulate import simulate
    from hand_models import load_hand

    model = load_hand("full_hand")
    rng = np.random.default_rng(seed)
    theta0, v0 = model.random_theta(rng), rng.standard_normal(model.nu)
    print(f"full hand, free wrist, no gravity: {n_steps} steps of {dt * 1e3:g} ms ...", flush=True)
    traj = simulate(model, theta0, v0, dt, n_steps, gravity=(0.0, 0.0, 0.0), progress=True)
    rk_lin, rk_ang = _rk4_momenta(model, theta0, v0, dt, n_steps)
    series = {"t": traj.t,
              "del": (traj.linear_momentum - traj.linear_momentum[0],
                      traj.angular_momentum - traj.angular_momentum[0]),
              "rk4": (rk_lin - rk_lin[0], rk_ang - rk_ang[0])}
    report = {"momentum_model": model.name, "momentum_steps": n_steps,
              "initial_linear_momentum_norm": float(np.linalg.norm(traj.linear_momentum[0])),
              "initial_angular_momentum_norm": float(np.linalg.norm(traj.angular_momentum[0]))}
    for name in ("del", "rk4"):
        lin, ang = series[name]
        report[f"{name}_linear_momentum_deviation_max"] = float(np.max(np.linalg.norm(lin, axis=1)))
        report[f"{name}_angular_momentum_deviation_max"] = float(np.max(np.linalg.norm(ang, axis=1)))
    return report, series


def _momentum_figure(series: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, k, name, unit in ((axes[0], 0, "linear momentum", "kg m/s"),
                              (axes[1], 1, "angular momentum about the origin", "kg m$^2$/s")):
        for key, label in (("del", "variational (midpoint DEL)"), ("rk4", "explicit RK4 (Pinocchio ABA)")):
            dev = np.linalg.norm(series[key][k], axis=1)
            ax.semilogy(series["t"], np.maximum(dev, 1e-18), label=label)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(f"|deviation from initial| ({unit})")
        ax.set_title(name)
        ax.legend()
    fig.suptitle("full hand, free wrist, no gravity or torques")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def integrator(out_dir: str | Path | None = None, n_steps: int = 10_000, dt: float = 1e-3, seed: int = 5,
               momentum_steps: int = 3_000) -> dict:
    """Energy and momentum behaviour and speed of the DEL integrator against RK4 (Pinocchio ABA)."""
    from dmocc.simulate import simulate
    from hand_models import load_hand

    model = load_hand("two_finger")
    theta0 = model.random_theta(np.random.default_rng(seed))
    v0 = np.zeros(model.nu)
    print(f"two-finger hand, {n_steps} steps of {dt * 1e3:g} ms under gravity ...", flush=True)
    traj = simulate(model, theta0, v0, dt, n_steps, progress=True)
    rk_energy, rk_time = _rk4_energy(model, theta0, v0, dt, n_steps)
    e_del = traj.energy - traj.energy[0]
    e_rk = rk_energy - rk_energy[0]
    tenth = n_steps // 10
    report = {
        "model": model.name, "dt": dt, "steps": n_steps,
        "del_steps_per_second": n_steps / traj.solve_time,
        "del_newton_iterations_mean": float(traj.newton_iterations.mean()),
        "rk4_steps_per_second": n_steps / rk_time,
        "del_energy_error_max": float(np.max(np.abs(e_del))),
        "del_energy_drift_last_minus_first_tenth": float(e_del[-tenth:].mean() - e_del[:tenth].mean()),
        "rk4_energy_error_max": float(np.max(np.abs(e_rk))),
        "rk4_energy_drift_last_minus_first_tenth": float(e_rk[-tenth:].mean() - e_rk[:tenth].mean()),
    }
    momentum_report, series = _momentum_run(momentum_steps, dt, seed)
    report.update(momentum_report)
    for key, value in report.items():
        print(f"  {key:42s} {value}")
    if out_dir is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(traj.t, e_del, label="variational (midpoint DEL)")
        ax.plot(traj.t, e_rk, label="explicit RK4 (Pinocchio ABA)")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("energy error E(t) - E(0) (J)")
        ax.set_title(f"two-finger hand under gravity, dt = {dt * 1e3:g} ms")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "integrator_energy.png", dpi=120)
        plt.close(fig)
        _momentum_figure(series, out / "integrator_momentum.png")
        (out / "integrator_benchmark.json").write_text(json.dumps(report, indent=2))
        print(f"wrote {out / 'integrator_energy.png'}, {out / 'integrator_momentum.png'} and "
              f"{out / 'integrator_benchmark.json'}")
    return report


def _time_split(sol) -> dict:
    """Per IPOPT iteration (ms): the function evaluations (CasADi's ``t_wall_nlp_*``) and the
    rest of the solve time (the KKT factorisations and solves, IPOPT's own work, the polish)."""
    t = sol.info.get("timings", {})
    evaluations = sum(v for k, v in t.items() if k.startswith("nlp_"))
    its = max(sol.iterations, 1)
    return {"evaluations_ms_per_it": 1e3 * evaluations / its,
            "rest_ms_per_it": 1e3 * max(sol.solve_time - evaluations, 0.0) / its}


def grasp(scenarios=None, repeats: int = 1, sqp: bool = True, out_dir: str | Path | None = None) -> dict:
    """Solve time per scenario and objective (IPOPT; J1-J4 warm-started from J0), median over
    ``repeats``, and the IPOPT/SQP ratio of the time per iteration on each scenario's J0 problem. With
    ``dmocc --compile bench grasp`` the kernels (constraints and derivatives) are compiled (and cached) first."""
    from dmocc.audit import audit
    from dmocc.compiled import compiler
    from dmocc.ocp.objectives import THESIS
    from dmocc.ocp.problem import GraspProblem
    from dmocc.scenario import available, load

    where = "compiled with " + compiler() if compiler() else "CasADi virtual machine"
    print(f"  kernels (constraints and derivatives): {where}")

    scenarios = scenarios or available()
    report: dict = {"scenarios": {}}
    t_all = time.perf_counter()
    for name in scenarios:
        t0 = time.perf_counter()
        problem = GraspProblem(load(name))
        build = problem.build_time
        entry = {"problem_build_s": build, "size": problem.problem_size(), "ipopt": {}}
        base = None
        for objective in THESIS:
            times, sol = [], None
            for _ in range(repeats):
                sol = problem.solve(objective, initial_guess=None if objective == "J0" else base)
                times.append(sol.solve_time)
            if objective == "J0":
                base = sol
            split = _time_split(sol)
            checked = audit(sol, problem.model)  # a speed-up counts only on a physically valid solution
            entry["ipopt"][objective] = {"median_s": float(np.median(times)), "iterations": sol.iterations,
                                         "success": sol.success, "audit": checked.verdict(), **split}
            per_it = 1e3 * np.median(times) / max(sol.iterations, 1)
            print(f"  {name:16s} {objective} ipopt {np.median(times):7.2f} s  {sol.iterations:5d} it  "
                  f"{per_it:5.1f} ms/it (evaluations {split['evaluations_ms_per_it']:5.1f}, linear algebra and "
                  f"IPOPT {split['rest_ms_per_it']:5.1f})  {'ok' if sol.success else 'FAILED'}, audit "
                  f"{checked.verdict()}", flush=True)
        entry["solver_build_s"] = sum(problem.solver_build_time.values())
        print(f"  {name:16s} problem built in {build:.1f} s, solver (derivatives) in {entry['solver_build_s']:.1f} s",
              flush=True)
        if sqp:
            # The SQP does not converge on the grasping OCP: its QPs are indefinite (sqpmethod
            # reports it from the second iteration), and ProxQP's solves of them grow from 0.25 s
            # to minutes (tip pinch J0: 4 iterations in 6 s, 5 in 122 s, 6 in 207 s; palmar pinch
            # 4 in 270 s, its violation growing to 1e7). Two iterations bound the benchmark; the
            # ratio compares the time per iteration, and the violation after them is printed.
            sol = problem.solve("J0", solver="sqp", options={"max_iter": 2})
            ipopt = entry["ipopt"]["J0"]
            per_it_ipopt = ipopt["median_s"] / max(ipopt["iterations"], 1)
            per_it_sqp = sol.solve_time / max(sol.iterations, 1)
            ratio = per_it_ipopt / per_it_sqp if per_it_sqp > 0 else float("nan")
            entry["sqp_J0"] = {"time_s": sol.solve_time, "iterations": sol.iterations, "success": sol.success,
                               "status": sol.status, "max_violation": sol.max_violation}
            entry["ipopt_over_sqp_J0_per_iteration"] = ratio
            print(f"  {name:16s} J0 sqp   {sol.solve_time:7.2f} s  {sol.iterations:5d} it  {sol.status}, "
                  f"violation {sol.max_violation:.1e}; time per iteration ipopt/sqp = {ratio:.3f}", flush=True)
        entry["total_s"] = time.perf_counter() - t0
        report["scenarios"][name] = entry
    report["total_s"] = time.perf_counter() - t_all
    medians = [e["median_s"] for entry in report["scenarios"].values() for e in entry["ipopt"].values()]
    report["solves_under_5_s"] = sum(t < 5.0 for t in medians)
    report["sum_of_solve_times_s"] = float(sum(medians))
    print(f"  all scenarios: {report['total_s']:.1f} s (including problem and solver construction); "
          f"{report['solves_under_5_s']} of {len(medians)} solves under 5 s; "
          f"solve times sum to {report['sum_of_solve_times_s']:.1f} s")
    _write_report(out_dir, "grasp", report)
    return report


def baseline_commit(revision: str) -> tuple[Path, str]:
    """The repository this code runs from and the commit ``revision`` names in it (a tag, a
    branch, a hash); a clear error where either is missing."""
    repo = Path(__file__).resolve().parents[1]
    try:
        top = subprocess.run(["git", "-C", str(repo), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        raise ValueError(f"--baseline needs a git checkout of dmocc: {repo} is not one") from None
    found = subprocess.run(["git", "-C", top, "rev-parse", "--verify", "--quiet", f"{revision}^{{commit}}"],
                           capture_output=True, text=True)
    if found.returncode != 0:
        raise ValueError(f"--baseline {revision!r}: not a commit of the repository at {top}")
    return Path(top), found.stdout.strip()


def ratios(current: dict, baseline: dict) -> dict:
    """Per scenario and objective of two ``bench grasp`` reports: this code's median solve time
    over the baseline's, and both iteration counts (``None`` where the baseline lacks it)."""
    out = {}
    for name, entry in current["scenarios"].items():
        base = baseline.get("scenarios", {}).get(name, {}).get("ipopt", {})
        out[name] = {}
        for objective, e in entry["ipopt"].items():
            b = base.get(objective)
            out[name][objective] = {
                "time_ratio": e["median_s"] / b["median_s"] if b and b["median_s"] > 0 else None,
                "iterations": e["iterations"], "baseline_iterations": b["iterations"] if b else None,
                "audit": e.get("audit"), "baseline_audit": b.get("audit") if b else None}
    return out


def grasp_against(revision: str, scenarios=None, repeats: int = 1, out_dir: str | Path | None = None) -> dict:
    """``bench grasp`` on this code and on the code of git ``revision`` (a previous release), in
    one run on this machine: per scenario the baseline's solves (a ``git worktree`` of the
    revision, in a subprocess) and then this code's, in turn, so that both meet the same load;
    the ratio of the median solve times (this / baseline) and both iteration counts per
    objective. ``--compile`` applies to both (``DMOCC_COMPILE`` is inherited)."""
    import tempfile

    from dmocc.scenario import available

    repo, commit = baseline_commit(revision)
    scenarios = scenarios or available()
    report: dict = {"baseline": {"revision": revision, "commit": commit}, "scenarios": {}, "baseline_scenarios": {},
                    "ratios": {}}
    with tempfile.TemporaryDirectory(prefix="dmocc-baseline-") as tmp:
        code = Path(tmp) / "code"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(code), commit], check=True,
                       capture_output=True)
        try:
            for name in scenarios:
                print(f"  [baseline {revision} = {commit[:10]}] {name}", flush=True)
                figures = Path(tmp) / f"baseline_{name}"
                env = {**os.environ, "PYTHONPATH": str(code)}
                cmd = [sys.executable, "-m", "dmocc", "bench", "grasp", "--scenario", name, "--no-sqp",
                       "--repeats", str(repeats), "--out", str(figures)]
                with subprocess.Popen(cmd, cwd=code, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True) as proc:
                    for line in proc.stdout:
                        print(f"  [baseline] {line.rstrip()}", flush=True)
                if proc.returncode != 0:
                    raise RuntimeError(f"the baseline's bench grasp of {name} at {revision} exited {proc.returncode}")
                baseline = json.loads((figures / "grasp_benchmark.json").read_text())
                print(f"  [this code] {name}", flush=True)
                current = grasp([name], repeats=repeats, sqp=False)
                report["scenarios"][name] = current["scenarios"][name]
                report["baseline_scenarios"][name] = baseline["scenarios"].get(name)
                report["ratios"].update(ratios(current, baseline))
                for objective, r in report["ratios"][name].items():
                    ratio = "n/a" if r["time_ratio"] is None else f"{r['time_ratio']:.2f}"
                    print(f"  {name:16s} {objective} this / baseline solve time {ratio}  iterations "
                          f"{r['iterations']} / {r['baseline_iterations']}  audit {r['audit']} / "
                          f"{r['baseline_audit'] or 'not reported'}", flush=True)
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(code)], capture_output=True)
    times = [r["time_ratio"] for entry in report["ratios"].values() for r in entry.values() if r["time_ratio"]]
    if times:
        report["median_time_ratio"] = float(np.median(times))
        print(f"  median over the solves: this / baseline = {report['median_time_ratio']:.2f}")
    _write_report(out_dir, "grasp_baseline", report)
    return report


def thumb(workers: int = 2, out_dir: str | Path | None = None) -> dict:
    """The five thumb models of thesis table 2.2 (base, variant_1..4), maximum and grasp RoM,
    13^5 postures each: wall time of the clouds and their alpha-shape volumes (without the
    study's containment check and extra volumes) on ``workers`` processes, and,
    for the base model's maximum RoM, the alpha-shape volume of the thinned cloud against
    the full one (the price of the default 1 mm thinning)."""
    from dmocc import thumb_workspace as tw
    from hand_models import load_hand
    from hand_models.alpha_shape import alpha_shape
    from hand_models.workspace import rom_grid, tip_cloud

    models = ("base", "variant_1", "variant_2", "variant_3", "variant_4")
    settings = tw.WorkspaceSettings(extras=False)  # clouds and volumes only (the study adds its checks)
    print(f"thumb workspace: {len(models)} models x 2 RoMs x {settings.divisions ** 5} postures, "
          f"{workers} workers", flush=True)
    t0 = time.perf_counter()
    results = tw.compute(models, settings, workers, progress=lambda s: print("  " + s, flush=True))
    wall = time.perf_counter() - t0
    print(f"  all {2 * len(models)} clouds and alpha shapes: {wall:.1f} s wall time", flush=True)
    model = load_hand("thumb_base")
    cloud = tip_cloud(model, rom_grid(tw.rom_limits(model, "maximum"), settings.divisions), "thumb_tip")
    t1 = time.perf_counter()
    full = alpha_shape(cloud, settings.alpha).volume
    t_full = time.perf_counter() - t1
    thinned = results["base"]["maximum"]["volume"]
    print(f"  base, maximum RoM: full cloud {full * 1e6:.2f} cm^3 in {t_full:.1f} s, thinned to "
          f"{settings.resolution * 1e3:g} mm {thinned * 1e6:.2f} cm^3 ({100 * (thinned / full - 1):+.2f} %)")
    report = {"wall_s": wall, "workers": workers, "full_volume_cm3": full * 1e6, "thinned_volume_cm3": thinned * 1e6,
              "full_alpha_shape_s": t_full,
              "tasks": {f"{m}_{rom}": r[rom]["seconds"] for m, r in results.items() for rom in r}}
    _write_report(out_dir, "thumb", report)
    return report


def runner(out_dir: str | Path | None = None, n_tasks: int = 10) -> dict:
    """A 10-task study (thumb Monte-Carlo draws, 9^5 postures each) with 1 and 2 local
    workers and on a 2-worker Dask ``LocalCluster``: the speed-up of 2 workers over 1 and
    the per-task overhead of the Dask path over the local pool (cluster start-up apart)."""
    import tempfile

    LocalCluster = require("distributed", "dmocc bench runner").LocalCluster

    from dmocc.runner import STUDY_DIR, run_study_file

    text = (STUDY_DIR / "thumb_monte_carlo.toml").read_text().replace("n = 24", f"n = {n_tasks}")
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp) / "bench.toml"
        study.write_text(text)
        for label, kwargs in (("pool_1", {"workers": 1}), ("pool_2", {"workers": 2})):
            t0 = time.perf_counter()
            run_study_file(study, Path(tmp) / label, echo=lambda s: None, **kwargs)
            times[label] = time.perf_counter() - t0
            print(f"  {label}: {times[label]:.1f} s for {n_tasks} tasks", flush=True)
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            times["dask_startup"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            run_study_file(study, Path(tmp) / "dask", scheduler=cluster.scheduler_address, echo=lambda s: None)
            times["dask_2"] = time.perf_counter() - t1
        print(f"  dask_2: {times['dask_2']:.1f} s (cluster start-up {times['dask_startup']:.1f} s)", flush=True)
    report = {**times, "n_tasks": n_tasks, "speedup_2_over_1": times["pool_1"] / times["pool_2"],
              "dask_overhead_per_task_s": (times["dask_2"] - times["pool_2"]) / n_tasks}
    print(f"  speed-up of 2 workers over 1: {report['speedup_2_over_1']:.2f}x; Dask path overhead per task "
          f"{report['dask_overhead_per_task_s'] * 1e3:+.0f} ms against the local pool")
    _write_report(out_dir, "runner", report)
    return report


def study(scenario: str = "tip_pinch_hard", draws: int = 8, objectives: tuple[str, ...] = ("J0",), workers: int = 1,
          seed: int = 28, out_dir: str | Path | None = None) -> dict:
    """A seeded study as ``dmocc run-study`` runs it: ``draws`` random draws of the friction
    (0.5-0.9), object mass (x0.5-2 of the scenario's) and lift (1-3 cm) of one scenario, on
    ``workers`` local processes. Per task its solve time, and what a case costs beyond its
    solves (building, solver construction, saving: wall time minus solve time); the problems
    built; with ``dmocc --compile`` the kernels compiled (new libraries in the cache)."""
    import tempfile

    from dmocc.compiled import cache_dir, compiler
    from dmocc.runner import run_study_file
    from dmocc.scenario import load

    mass = float(load(scenario).object["mass"])
    text = (f'name = "bench_study"\nkind = "grasp"\nseed = {seed}\nscenarios = {json.dumps([scenario])}\n'
            f"objectives = {json.dumps(list(objectives))}\n[random]\nn = {draws}\nfriction = [0.5, 0.9]\n"
            f'"object.mass" = [{0.5 * mass!r}, {2.0 * mass!r}]\n"task.lift" = [0.01, 0.03]\n')
    libraries = set(cache_dir().glob("*.so")) if compiler() else set()
    print(f"  {scenario}: {draws} draws x {', '.join(objectives)}, {workers} worker(s), kernels "
          f"{'compiled with ' + compiler() if compiler() else 'on the CasADi virtual machine'}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        study_file = Path(tmp) / "bench_study.toml"
        study_file.write_text(text)
        t0 = time.perf_counter()
        rows = run_study_file(study_file, Path(tmp) / "out", workers=workers,
                         echo=lambda line: print("  " + line, flush=True))  # the runner's progress, ETA
        wall = time.perf_counter() - t0
    compiled = len(set(cache_dir().glob("*.so")) - libraries) if compiler() else 0
    by_case: dict = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    cases = []
    for index, tasks in sorted(by_case.items()):
        solve = sum(t["solve_time"] for t in tasks)
        beyond = sum(t["wall_time"] + t.get("build_time", 0.0) for t in tasks) - solve
        cases.append({"case": index, "solve_s": solve, "beyond_solves_s": beyond,
                      "built": any(t.get("build_time", 0.0) > 0 for t in tasks),
                      "iterations": [t["iterations"] for t in tasks], "success": [t["success"] for t in tasks]})
        print(f"  case {index}: solves {solve:6.1f} s ({'+'.join(str(i) for i in cases[-1]['iterations'])} it), "
              f"beyond them {beyond:6.2f} s{' (built here)' if cases[-1]['built'] else ''}"
              f"{'' if all(cases[-1]['success']) else ', a solve FAILED'}", flush=True)
    reused = [c["beyond_solves_s"] for c in cases if not c["built"]]
    report = {"scenario": scenario, "draws": draws, "objectives": list(objectives), "workers": workers,
              "wall_s": wall, "kernels_compiled": compiled, "problems_built": sum(c["built"] for c in cases),
              "cases": cases, "median_beyond_solves_reused_s": float(np.median(reused)) if reused else None}
    print(f"  {wall:.0f} s in all; {report['problems_built']} problem(s) built, {compiled} kernel(s) compiled; "
          f"beyond the solves a case on a built problem takes "
          f"{'%.2f s (median)' % report['median_beyond_solves_reused_s'] if reused else 'n/a'}", flush=True)
    _write_report(out_dir, "study", report)
    return report


def synergies(out_dir: str | Path | None = None, nodes: int = 10) -> dict:
    """One sweep (15 solves, n_z = 15 ... 1, J1 + J2) per grasp, timed, including building
    the closure program once per grasp."""
    from synergies import ClosureProblem

    report = {}
    for grasp in ("prismatic2", "tripod"):
        t0 = time.perf_counter()
        problem = ClosureProblem(grasp, nodes)
        solves = [problem.solve("synergy", n_z, "J1+J2") for n_z in range(15, 0, -1)]
        wall = time.perf_counter() - t0
        ipopt, iterations = sum(r.solve_time for r in solves), sum(r.iterations for r in solves)
        report[grasp] = {"wall_s": wall, "solve_s": [r.solve_time for r in solves],
                         "iterations": [r.iterations for r in solves], "ms_per_iteration": 1e3 * ipopt / iterations,
                         "J1": [r.J1 for r in solves], "success": [r.success for r in solves]}
        print(f"  {grasp}: 15 solves in {wall:.1f} s (IPOPT {ipopt:.1f} s, {iterations} iterations, "
              f"{1e3 * ipopt / iterations:.1f} ms each); "
              f"closed (J1 < 1e-10 m^2) for n_z = {[15 - k for k, r in enumerate(solves) if r.J1 < 1e-10]}",
              flush=True)
    _write_report(out_dir, "synergies", report)
    return report


def derivatives(scenario: str = "tip_pinch_hard", evaluations: int = 20, out_dir: str | Path | None = None) -> dict:
    """See the module docstring; prints a table and returns the figures."""
    import os
    import shutil

    from dmocc.ocp.problem import GraspProblem
    from dmocc.scenario import load

    variants = [("inlined SX graph", False, "0"), ("kept calls, virtual machine", True, "0")]
    if shutil.which("cc") or shutil.which("gcc"):
        variants.append(("kept calls, compiled kernels", True, "1"))
    report: dict = {"scenario": scenario, "variants": {}}
    before = os.environ.get("DMOCC_COMPILE")
    try:
        for label, keep, compile_flag in variants:
            os.environ["DMOCC_COMPILE"] = compile_flag
            problem = GraspProblem(load(scenario), keep_calls=keep)
            prog = problem.program
            build = prog.prepare("ipopt")
            x0 = problem.pack(problem.default_initial_guess())
            p = prog.parameter_values()
            solver = prog._solver("ipopt", {}, False)
            hess, jac = solver.get_function("nlp_hess_l"), solver.get_function("nlp_jac_g")
            lam = np.random.default_rng(0).normal(size=prog.num_constraints)
            timings = []
            for fn, fn_args in ((hess, (x0, p, 1.0, lam)), (jac, (x0, p))):
                fn(*fn_args)
                t0 = time.perf_counter()
                for _ in range(evaluations):
                    fn(*fn_args)
                timings.append(1e3 * (time.perf_counter() - t0) / evaluations)
            sol = problem.solve("J0")
            entry = {"derivatives_s": build, "hess_lag_ms": timings[0], "jac_g_ms": timings[1],
                     "J0_s": sol.solve_time, "J0_iterations": sol.iterations, "J0_success": sol.success}
            report["variants"][label] = entry
            print(f"  {label:30s} derivatives {build:6.1f} s  hess_lag {timings[0]:6.2f} ms  jac_g {timings[1]:6.2f} ms"
                  f"  J0 {sol.solve_time:6.2f} s ({sol.iterations} it, {'ok' if sol.success else 'FAILED'})",
                  flush=True)
    finally:
        if before is None:
            os.environ.pop("DMOCC_COMPILE", None)
        else:
            os.environ["DMOCC_COMPILE"] = before
    base = report["variants"]["inlined SX graph"]
    for label, entry in report["variants"].items():
        print(f"  {label:30s} build x{base['derivatives_s'] / entry['derivatives_s']:.1f} faster, "
              f"hess_lag x{base['hess_lag_ms'] / entry['hess_lag_ms']:.1f}, jac_g x{base['jac_g_ms'] / entry['jac_g_ms']:.1f}")
    _write_report(out_dir, "derivatives", report)
    return report
