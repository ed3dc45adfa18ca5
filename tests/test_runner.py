"""Studies at scale: the same study on a Dask cluster and on the local pool, resuming a
killed or interrupted study, a folder one run at a time, and the thumb Monte-Carlo through
the same runner."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

from dmocc.runner import STUDY_DIR, load_study, run_study_file

# The runner's mechanics (kill and resume, Dask against the pool) on cheap thumb-workspace
# tasks in the default run; the same on OCP solves (the tip pinch, 2 friction coefficients x
# J0 and a warm-started J1) in the slow set.
GRASP_STUDY = """
name = "friction_sweep"
kind = "grasp"
seed = 0
scenarios = ["tip_pinch_hard"]
objectives = ["J0", "J1"]
[grid]
friction = [0.7, 0.9]
"""
THUMB_STUDY = """
name = "thumb_grid"
kind = "thumb_workspace"
seed = 0
model = "base"
divisions = 6
[grid]
"thumb_axes.ip_angle_to_pp" = [78.0, 83.0, 88.0]
"thumb_axes.cmc_common_normal_at_hl182" = [0.006, 0.0103]
"""
KINDS = {"grasp": (GRASP_STUDY, [f"{i:04d}-tip_pinch_hard-{o}" for i in range(2) for o in ("J0", "J1")]),
         "thumb": (THUMB_STUDY, [f"{i:04d}-base" for i in range(6)])}
KIND_PARAMS = ["thumb", pytest.param("grasp", marks=pytest.mark.slow)]
# six thumb tasks of about 13 s (1 s at 6 divisions), about 40 s on two workers, so that a
# Ctrl-C finds them in flight even when the second run's start is slow
THUMB_LONG = THUMB_STUDY.replace("divisions = 6", "divisions = 10")
INTERRUPTED = {"grasp": KINDS["grasp"], "thumb": (THUMB_LONG, [f"{i:04d}-base" for i in range(6)])}


def _catalogue(path):
    with open(path / "catalogue.csv") as f:
        return {row["task"]: row for row in csv.DictReader(f)}


@pytest.fixture(scope="module", params=KIND_PARAMS)
def resumed(request, tmp_path_factory):
    """Write the study file, run it with one local worker in a subprocess, kill it once its
    first two tasks are written, and run the same command again."""
    text, tasks = KINDS[request.param]
    study_file = tmp_path_factory.mktemp("study") / "study.toml"
    study_file.write_text(text)
    out = tmp_path_factory.mktemp("resumed")
    cmd = [sys.executable, "-m", "dmocc.cli", "run-study", str(study_file), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and not (out / "tasks" / tasks[1] / "task.json").exists():
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = sorted(p.name for p in (out / "tasks").iterdir() if (p / "task.json").exists())
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    return request.param, study_file, out, before


def test_killed_study_resumes_without_redoing_finished_tasks(resumed):
    kind, _, out, before = resumed
    tasks = KINDS[kind][1]
    assert set(tasks[:2]) <= set(before)
    assert len(before) < len(tasks)
    solves = Counter(line.split()[0] for line in (out / "solves.log").read_text().splitlines())
    assert set(solves) == set(tasks)
    assert max(solves.values()) == 1, solves  # nothing was solved twice
    assert not list((out / "tasks").glob(".tmp-*"))
    log = (out / "progress.log").read_text()
    assert f"{len(tasks)} tasks, {len(before)} already done" in log and "ETA" in log


def test_dask_cluster_and_local_pool_give_the_same_catalogue(resumed, tmp_path):
    from distributed import LocalCluster

    kind, study_file, out_pool, _ = resumed
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run_study_file(study_file, tmp_path, scheduler=cluster.scheduler_address, echo=lambda s: None)
    pool, dask = _catalogue(out_pool), _catalogue(tmp_path)
    tasks = KINDS[kind][1]
    assert sorted(pool) == sorted(dask) == sorted(tasks)
    keys = ("J1", "J2", "J3", "J4", "T_k", "T_m") if kind == "grasp" else ("volume_max_cm3", "volume_grasp_cm3")
    for task, row in pool.items():
        assert row["success"] == dask[task]["success"] == "True"
        for key in keys:
            assert float(row[key]) == pytest.approx(float(dask[task][key]), rel=1e-6, abs=1e-10), (task, key)
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "catalogue.parquet")
    meta = json.loads((tmp_path / "study.json").read_text())
    assert meta["seed"] == 0 and "casadi" in meta["versions"]
    assert (tmp_path / "catalogue.png").stat().st_size > 0
    summary = (tmp_path / "summary.md").read_text()
    if kind == "grasp":
        for task, row in pool.items():
            assert row["warm_start"] == ("True" if task.endswith("J1") else "False")
        # each case has its own mu
        assert sorted(float(r["param.friction"]) for r in pool.values()) == [0.7, 0.7, 0.9, 0.9]
        assert table.num_rows == 4 and "param.friction" in table.column_names and len(meta["cases"]) == 2
        assert "| J0: successes | 2 of 2 |" in summary and "| J1: solve time (s) |" in summary
        base = next(iter(pool.values()))["base"]
        assert "4 of 4 tasks done." in summary and f"| {base} | 2 of 2 (100 %) | 2 of 2 (100 %) |" in summary
        assert "## Failures: 0" in summary and "## Slowest solves" in summary
    else:
        assert table.num_rows == 6 and "param.thumb_axes.ip_angle_to_pp" in table.column_names
        assert len(meta["cases"]) == 6
        assert len({round(float(r["volume_max_cm3"]), 6) for r in pool.values()}) == 6  # the anatomy matters
        assert "alpha-shape volume, maximum" in summary


@pytest.fixture(scope="module", params=KIND_PARAMS)
def interrupted(request, tmp_path_factory):
    """Run the study on two workers in its own process group, try a second run on the same
    folder while tasks are in flight, send the group SIGINT (a Ctrl-C at the terminal), then
    run the same command again."""
    text, tasks = INTERRUPTED[request.param]
    study_file = tmp_path_factory.mktemp("study") / "study.toml"
    study_file.write_text(text)
    out = tmp_path_factory.mktemp("interrupted")
    cmd = [sys.executable, "-m", "dmocc.cli", "run-study", str(study_file), "--out", str(out), "--workers", "2"]
    # SIGINT as at a terminal even when the tests run in a background job (whose children
    # inherit an ignored SIGINT, which Python then keeps)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "study.json").exists():  # the run holds the folder
        time.sleep(0.05)
    time.sleep(1.0)  # its workers are into their first tasks (13 s each, or OCP solves)
    t0 = time.time()
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    second_time = time.time() - t0
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    stop_time = time.time() - t0
    after = {p.name: (p / "task.json").is_file() for p in (out / "tasks").iterdir()}
    resumed_run = subprocess.run(cmd, capture_output=True, text=True)
    assert resumed_run.returncode == 0, resumed_run.stderr
    return dict(kind=request.param, study=study_file, out=out, second=second, second_time=second_time,
                total=len(tasks),
                code=proc.returncode, stderr=stderr, stop_time=stop_time, after=after)


def test_ctrl_c_stops_a_study_within_seconds_and_leaves_no_partial_task(interrupted):
    r = interrupted
    assert len(r["after"]) < r["total"], f"the study ended before the Ctrl-C (second run: {r['second_time']:.1f} s)"
    assert r["code"] == 130 and r["stop_time"] < 10, (r["code"], r["stop_time"])
    assert "Traceback" not in r["stderr"] and "the same command resumes the study" in r["stderr"]
    assert all(r["after"].values()), r["after"]  # every task folder left behind is complete


def test_a_second_run_on_the_same_folder_exits_at_once(interrupted):
    r = interrupted
    assert r["second"].returncode == 2 and r["second_time"] < 30
    assert f"study folder {r['out']} is in use by process" in r["second"].stderr


def test_a_resumed_interrupted_study_equals_an_uninterrupted_one(interrupted, tmp_path):
    kind = interrupted["kind"]
    run_study_file(interrupted["study"], tmp_path, workers=2, echo=lambda s: None)  # uninterrupted
    again, ref = _catalogue(interrupted["out"]), _catalogue(tmp_path)
    assert sorted(again) == sorted(ref) == sorted(INTERRUPTED[kind][1])
    keys = ("J1", "J2", "J3", "J4", "T_k", "T_m") if kind == "grasp" else ("volume_max_cm3", "volume_grasp_cm3")
    for task, row in ref.items():
        assert again[task]["success"] == row["success"] == "True"
        if kind == "grasp":  # the interrupted J0 was not saved as failed, so its J1 started warm again
            assert again[task]["warm_start"] == row["warm_start"]
        for key in keys:
            assert float(again[task][key]) == pytest.approx(float(row[key]), rel=1e-6, abs=1e-10), (task, key)


def test_random_draws_are_seeded_and_thumb_monte_carlo_runs_through_the_runner(tmp_path):
    a, b = load_study(STUDY_DIR / "thumb_monte_carlo.toml"), load_study(STUDY_DIR / "thumb_monte_carlo.toml")
    assert [c.params for c in a.cases] == [c.params for c in b.cases] and len(a.cases) == 24
    lo, hi = 75.0, 97.0
    draws = [c.params["thumb_axes.cmc_aa_angle_to_mc1"] for c in a.cases]
    assert lo <= min(draws) and max(draws) <= hi and np.std(draws) > 3
    small = tmp_path / "mc.toml"
    small.write_text((STUDY_DIR / "thumb_monte_carlo.toml").read_text()
                     .replace("n = 24", "n = 4").replace("divisions = 9", "divisions = 6"))
    rows = run_study_file(small, tmp_path / "out", workers=2, echo=lambda s: None)
    assert len(rows) == 4 and all(r["success"] for r in rows)
    vols = [r["volume_max_cm3"] for r in rows]
    assert len(set(vols)) == 4 and all(100 < v < 600 for v in vols)  # the anatomy changes the workspace
    assert (tmp_path / "out" / "tasks" / rows[0]["task"] / "thumb.urdf").is_file()
    assert (tmp_path / "out" / "catalogue.png").stat().st_size > 0
    summary = (tmp_path / "out" / "summary.md").read_text()
    mean_line = next(line for line in summary.splitlines() if line.startswith("| alpha-shape volume, maximum"))
    assert float(mean_line.split("|")[2]) == pytest.approx(np.mean(vols), rel=1e-3)


def test_bad_study_files_are_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "grasp"\nobjectives = ["J9"]\n')
    with pytest.raises(ValueError, match=r"objectives\[0\] = 'J9': must be 'J0'"):
        load_study(bad)
    bad.write_text('kind = "fly"\n')
    with pytest.raises(ValueError, match=r"kind = 'fly': must be 'grasp' or 'thumb_workspace'"):
        load_study(bad)
    bad.write_text('kind = "grasp"\n[random]\nn = 2\nfriction = [0.9, 0.1]\n')
    with pytest.raises(ValueError, match=r"random.friction must be \[low, high\]"):
        load_study(bad)


def test_progress_names_the_running_tasks(tmp_path, monkeypatch):
    """While no task finishes, a line every HEARTBEAT seconds names the tasks in flight with
    their time so far; nothing is left in running/ at the end."""
    from dmocc import runner

    monkeypatch.setattr(runner, "HEARTBEAT", 0.5)
    study_file = tmp_path / "study.toml"
    study_file.write_text(THUMB_LONG.replace("[78.0, 83.0, 88.0]", "[78.0]").replace("[0.006, 0.0103]", "[0.006]"))
    lines = []
    run_study_file(study_file, tmp_path / "out", workers=1, echo=lines.append)
    beats = [line for line in lines if "running 0000-base (" in line]
    assert beats, lines
    assert "done 0/1" in beats[-1] and beats[-1].rstrip().endswith(" s)")
    assert "done 1/1" in lines[-1] and "running none" in lines[-1]
    assert not list((tmp_path / "out" / "running").glob("*"))


def test_a_grasp_summary_gives_rates_per_scenario_and_lists_every_failure_and_retry(tmp_path):
    """summary.md of a grasp study (issue 26): success rate per base scenario and objective,
    the tasks that needed the retry fallback and every failure with its parameters and
    status; a partial run says how many tasks are still to come."""
    from dmocc.runner import summary

    study_file = tmp_path / "study.toml"
    study_file.write_text(GRASP_STUDY)
    study = load_study(study_file)

    def row(task, objective, success, status, mu):
        return {"task": task, "base": "tip_pinch_hard", "objective": objective, "success": success,
                "status": status, "iterations": 700, "wall_time": 90.0, "solve_time": 89.0, "max_violation": 3e-3,
                "param.friction": mu, "J1": 1e-6, "J2": 0.1, "J3": 0.2, "J4": 0.3}

    rows = [row("0000-tip_pinch_hard-J0", "J0", True, "Solve_Succeeded", 0.7),
            row("0000-tip_pinch_hard-J1", "J1", True, "Maximum_Iterations_Exceeded; retried: Solve_Succeeded", 0.7),
            row("0001-tip_pinch_hard-J0", "J0", False, "Maximum_Iterations_Exceeded; retried: Restoration_Failed",
                0.9)]
    md = summary(study, rows)
    assert "3 of 4 tasks done (the rest not run yet)." in md
    assert "| tip_pinch_hard | 1 of 2 (50 %) | 1 of 1 (100 %) |" in md
    assert "## Retry fallback: 2 tasks" in md and "## Failures: 1" in md
    failure = md.split("## Failures: 1")[1]
    assert "`0001-tip_pinch_hard-J0` (friction = 0.9): Maximum_Iterations_Exceeded; retried: Restoration_Failed" \
        in failure and "max violation 0.003" in failure


def test_sigterm_to_the_run_alone_stops_it_and_its_workers(tmp_path):
    """``kill PID`` on the run's process (not its group): the run stops as at a Ctrl-C, within
    10 s, no partial task folder left, and its pool workers end with it (they are its only
    children; before, one computed on for 45 minutes, orphaned)."""
    study_file = tmp_path / "study.toml"
    study_file.write_text(THUMB_LONG)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dmocc.cli", "run-study", str(study_file), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "study.json").exists():
        time.sleep(0.05)
    time.sleep(1.5)  # the workers are into their first tasks
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert time.time() - t0 < 10 and proc.returncode == 130, (proc.returncode, stderr)
    assert "Traceback" not in stderr and "the same command resumes the study" in stderr, stderr
    assert all((p / "task.json").is_file() for p in (out / "tasks").iterdir())
    def running() -> list[str]:  # the run's process group, without the exited ones not yet reaped
        ps = subprocess.run(["ps", "-o", "stat=,cmd=", "-g", str(proc.pid)], capture_output=True, text=True).stdout
        return [line for line in ps.splitlines() if line.strip() and not line.strip().startswith("Z")]

    deadline = time.time() + 10
    while running() and time.time() < deadline:
        time.sleep(0.2)
    assert not running(), running()
