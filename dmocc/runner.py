"""Studies at scale: many independent solves from one study file, on a local process
pool or an existing Dask cluster, resumable, with a catalogue.

A study file (TOML) names the kind of task, the base case and what varies::

    name = "tip_pinch_friction"
    kind = "grasp"                      # or "thumb_workspace"
    seed = 1                            # for [random] draws
    scenarios = ["tip_pinch_hard"]      # grasp: bundled names or scenario files
    objectives = ["J0", "J3"]           # grasp: J1-J4 are warm-started from J0 of the same case
    [grid]                              # full factorial over scenario keys (dotted: "task.lift")
    friction = [0.5, 0.7, 0.9]
    [random]                            # n draws, each key uniform in [low, high]
    n = 0
    [solver]                            # IPOPT options for every solve
    max_iter = 3000

For ``kind = "thumb_workspace"`` the case is a thumb model of
``hand_models/params/thumb_models.toml`` (``model = "base"``) whose keys
(``thumb_axes.*``, ``thumb.*``) the grid and the draws change, and the task computes
the alpha-shape volumes of its maximum and grasp RoM (``divisions``, ``alpha_mm``).

Every task (one case x one objective) writes ``tasks/<id>/`` atomically: it is built
under a temporary name and renamed when complete, so an interrupted study loses only
the tasks in flight. Running the same command again skips finished tasks (failed ones
too, unless ``retry_failed``). Each completed solve appends a line to ``solves.log``.
A run holds ``.lock`` in the folder (a second run on it stops at once, :class:`StudyInUse`).
Ctrl-C stops a run within seconds: the workers (which ignore the terminal's SIGINT) are
terminated, the tasks in flight are removed, neither done nor failed, and
``KeyboardInterrupt`` reaches the caller; the same command resumes the study,
and its catalogue is the one an uninterrupted run writes.
``catalogue.csv`` and ``catalogue.parquet`` hold one row per task; ``study.json``
records the study, the seed, the drawn parameters and the package versions. Local
workers are spawned with one BLAS thread each, as Dask's workers are, so both paths
give the same numbers.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import multiprocessing
import json
import os
import platform
import shutil
import signal
import threading
import time
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from dmocc.extras import available, require
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load, with_values
from dmocc.schema import SchemaError, validate_study
from dmocc.solution import GraspSolution
from dmocc.thumb_workspace import rom_limits
from hand_models import load_hand
from hand_models.alpha_shape import alpha_shape
from hand_models.generate import thumb_model_params, urdf_from_params
from hand_models.schema import read_toml
from hand_models.workspace import rom_grid, tip_cloud

STUDY_DIR = Path(__file__).parent / "studies"


@dataclass(frozen=True)
class Case:
    """One point of the study: base (scenario or thumb model), parameter values, and the
    objectives solved for it (grasp) in order, J0 first."""

    index: int
    base: str
    params: dict
    objectives: tuple[str, ...] = ()

    def task_ids(self, kind: str) -> list[str]:
        stem = f"{self.index:04d}-{Path(self.base).stem}"
        return [f"{stem}-{o}" for o in self.objectives] if kind == "grasp" else [stem]


@dataclass(frozen=True)
class Study:
    name: str
    kind: str
    seed: int
    cases: tuple[Case, ...]
    solver: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)

    @property
    def n_tasks(self) -> int:
        return sum(len(c.task_ids(self.kind)) for c in self.cases)


def _check_on_scenarios(study, source: str) -> None:
    """Each grid value and the bounds of each random key of a grasp study, applied to each
    base scenario (raises :class:`dmocc.schema.SchemaError` naming the study, key, value and
    scenario)."""
    bases = study.scenarios or [study.scenario or "tip_pinch_hard"]
    trials = [(f"grid.{k}", k, v) for k, values in study.grid.items() for v in values]
    trials += [(f"random.{k}", k, v) for k, bounds in study.random.items() if k != "n" for v in bounds]
    for base in bases:
        try:
            scenario = load(base)
        except (FileNotFoundError, ValueError) as err:
            raise SchemaError(f"study {source}: scenarios: {err}") from None
        for where, key, value in trials:
            try:
                with_values(scenario, {key: value})
            except ValueError as err:
                inner = [line.split(": ", 1)[1] for line in str(err).splitlines()]
                raise SchemaError("\n".join(f"study {source}: {where} = {value!r} on scenario {base}: {line}"
                                            for line in inner)) from None


def load_study(path: str | Path) -> Study:
    """Read a study file, check it (:func:`dmocc.schema.validate_study`: its keys, and each
    grid value and draw bound on each base scenario) and expand its grid and random draws
    into cases."""
    path = Path(path)
    raw = read_toml(path, "study")
    study = validate_study(raw, str(path))
    if study.kind == "grasp":
        _check_on_scenarios(study, str(path))
    kind = raw.get("kind", "grasp")
    seed = int(raw.get("seed", 0))
    grid = raw.get("grid", {})
    rand = dict(raw.get("random", {}))
    n_draws = int(rand.pop("n", 0))
    points = [dict(zip(grid, values)) for values in itertools.product(*grid.values())] or [{}]
    if n_draws:
        rng = np.random.default_rng(seed)
        draws = [{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in rand.items()} for _ in range(n_draws)]
        points = [{**p, **d} for p in points for d in draws]
    if kind == "grasp":
        bases = raw.get("scenarios") or [raw.get("scenario", "tip_pinch_hard")]
        objectives = tuple(raw.get("objectives", ["J0"]))
        objectives = tuple(["J0"] + [o for o in objectives if o != "J0"]) if "J0" in objectives else objectives
        settings = {}
    else:
        bases = [raw.get("model", "base")]
        objectives = ()
        settings = {"divisions": int(raw.get("divisions", 13)), "alpha_mm": float(raw.get("alpha_mm", 5.0)),
                    "resolution_mm": float(raw.get("resolution_mm", 1.25))}
    cases = tuple(Case(i, b, p, objectives) for i, (b, p) in enumerate(itertools.product(bases, points)))
    return Study(raw.get("name", path.stem), kind, seed, cases, dict(raw.get("solver", {})), settings, raw)


def _versions() -> dict:
    import casadi
    import pinocchio

    from importlib.metadata import PackageNotFoundError, version

    try:
        ours = version("dmocc-hand")
    except PackageNotFoundError:
        ours = "source"
    return {"python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "pinocchio": pinocchio.__version__, "dmocc-hand": ours}


def _set(raw: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = raw
    for k in keys[:-1]:
        node[k] = dict(node.get(k, {}))
        node = node[k]
    node[keys[-1]] = value


def _write_atomically(final: Path, fill: Callable[[Path], None]) -> None:
    tmp = final.parent / f".tmp-{final.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    fill(tmp)
    os.replace(tmp, final)


def _log_solve(out: Path, task_id: str, seconds: float) -> None:
    with open(out / "solves.log", "a") as f:  # one short line per write: atomic with O_APPEND
        f.write(f"{task_id} {seconds:.3f}\n")


def run_case(kind: str, case: Case, out: str, solver: dict, settings: dict, retry_failed: bool = False) -> list[dict]:
    """Run the unfinished tasks of one case (in a worker process); returns their records."""
    out = Path(out)
    return (_grasp_case if kind == "grasp" else _thumb_case)(case, out, solver, settings, retry_failed)


def _done(task_dir: Path, retry_failed: bool) -> dict | None:
    rec = task_dir / "task.json"
    if not rec.is_file():
        return None
    record = json.loads(rec.read_text())
    if not record["success"] and retry_failed:
        shutil.rmtree(task_dir)
        return None
    return record


# Built grasp problems by scenario structure, kept in each worker process from case to case: a
# case that differs from a built one in the numbers a study varies only (dmocc.scenario's
# STUDY_NUMBERS) is posed on it (GraspProblem.update), without building or compiling again.
# One per bundled scenario of a study (the cases run interleaved by scenario).
_BUILT: OrderedDict = OrderedDict()
KEEP_BUILT = 4


def built_problem(scenario) -> tuple[object, float]:
    """The grasp problem of ``scenario``, built or (same structure) updated; and the seconds
    its building took here (0 for an update)."""
    problem = _BUILT.pop(scenario.structure, None)
    if problem is None:
        problem = GraspProblem(scenario)
        seconds = problem.build_time
    else:
        problem.update(scenario)
        seconds = 0.0
    _BUILT[scenario.structure] = problem
    while len(_BUILT) > KEEP_BUILT:
        _BUILT.popitem(last=False)
    return problem, seconds


def _grasp_case(case: Case, out: Path, solver: dict, settings: dict, retry_failed: bool) -> list[dict]:
    scenario = with_values(load(case.base), case.params)
    records, problem, j0 = [], None, None
    for task_id, objective in zip(case.task_ids("grasp"), case.objectives):
        task_dir = out / "tasks" / task_id
        record = _done(task_dir, retry_failed)
        if record is None:
            with _running(out, task_id):
                build = 0.0
                if problem is None:
                    problem, build = built_problem(scenario)
                t0 = time.perf_counter()
                guess = j0 if (objective != "J0" and j0 is not None and j0.success) else None
                sol = problem.solve(objective, initial_guess=guess, options=solver or None)
                sol.info["quality"] = problem.quality_at_closure(sol)
            elapsed = time.perf_counter() - t0
            record = {"task": task_id, "kind": "grasp", "case": case.index, "base": case.base, "params": case.params,
                      "objective": objective, "success": bool(sol.success), "status": sol.status,
                      "iterations": sol.iterations, "solve_time": sol.solve_time, "wall_time": elapsed,
                      "build_time": build,
                      "warm_start": guess is not None, "max_violation": sol.max_violation,
                      **{f"J{i}": sol.objectives[f"J{i}"] for i in range(1, 5)},
                      "T_k": sol.durations[0], "T_m": sol.durations[1],
                      **{k: float(v) for k, v in sol.info["quality"].items()}}

            def fill(tmp, sol=sol, record=record):
                sol.save(tmp / "solution")
                (tmp / "task.json").write_text(json.dumps(record, indent=1, default=float))

            _write_atomically(task_dir, fill)
            _log_solve(out, task_id, elapsed)
        if objective == "J0":
            j0 = GraspSolution.load(task_dir / "solution") if record["success"] else None
        records.append(record)
    return records


def _thumb_case(case: Case, out: Path, solver: dict, settings: dict, retry_failed: bool) -> list[dict]:
    (task_id,) = case.task_ids("thumb_workspace")
    task_dir = out / "tasks" / task_id
    record = _done(task_dir, retry_failed)
    if record is not None:
        return [record]
    with _running(out, task_id):
        return _thumb_task(case, out, settings, task_id, task_dir)


def _thumb_task(case: Case, out: Path, settings: dict, task_id: str, task_dir: Path) -> list[dict]:
    import tempfile


    t0 = time.perf_counter()
    params = thumb_model_params(case.base)
    for key, value in case.params.items():
        _set(params, key, value)
    params["hand"]["name"] = f"thumb_{task_id}"
    urdf = urdf_from_params(params)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "thumb.urdf"
        path.write_text(urdf)
        model = load_hand(path)
    alpha, res = settings["alpha_mm"] * 1e-3, settings["resolution_mm"] * 1e-3 or None
    volumes = {}
    for rom in ("maximum", "grasp"):
        cloud = tip_cloud(model, rom_grid(rom_limits(model, rom), settings["divisions"]), "thumb_tip")
        volumes[rom] = alpha_shape(cloud, alpha, res).volume * 1e6
    elapsed = time.perf_counter() - t0
    record = {"task": task_id, "kind": "thumb_workspace", "case": case.index, "base": case.base,
              "params": case.params, "success": True, "status": "computed", "wall_time": elapsed,
              "volume_max_cm3": volumes["maximum"], "volume_grasp_cm3": volumes["grasp"],
              "reduction_percent": 100 * (1 - volumes["grasp"] / volumes["maximum"])}

    def fill(tmp):
        (tmp / "thumb.urdf").write_text(urdf)
        (tmp / "task.json").write_text(json.dumps(record, indent=1))

    _write_atomically(task_dir, fill)
    _log_solve(out, task_id, elapsed)
    return [record]


@contextlib.contextmanager
def _running(out: Path, task_id: str):
    """``out/running/<task>`` while a worker computes the task (the parent names them)."""
    marker = out / "running" / task_id
    marker.parent.mkdir(exist_ok=True)
    marker.write_text(f"{time.time()}\n")
    try:
        yield
    finally:
        marker.unlink(missing_ok=True)


class _Progress:
    """Tasks done / running / failed with an ETA, to the terminal and ``progress.log``."""

    def __init__(self, out: Path, total: int, already: int, workers: int, echo: Callable[[str], None]):
        self.total, self.done, self.failed, self.out = total, already, 0, out
        self.workers, self.t0, self.new = workers, time.perf_counter(), 0
        self.log = open(out / "progress.log", "a")
        self.echo = echo
        self.say(f"{total} tasks, {already} already done, {workers} workers")

    def say(self, text: str) -> None:
        line = f"{time.strftime('%H:%M:%S')} {text}"
        self.echo(line)
        self.log.write(line + "\n")
        self.log.flush()

    def update(self, records: list[dict]) -> None:
        """Count the newly finished ``records`` of a case."""
        self.done += len(records)
        self.failed += sum(not r["success"] for r in records)
        self.new += len(records)
        elapsed = time.perf_counter() - self.t0
        left = self.total - self.done
        eta = elapsed / self.new * left if self.new else float("nan")
        self.say(f"done {self.done}/{self.total}, failed {self.failed}, elapsed {elapsed:.0f} s, "
                 f"ETA {eta:.0f} s; {self.running()}")

    def running(self) -> str:
        """The tasks the workers are on, with how long each has run."""
        now, items = time.time(), []
        for marker in sorted((self.out / "running").glob("*")):
            try:
                items.append(f"{marker.name} ({now - float(marker.read_text()):.0f} s)")
            except (OSError, ValueError):  # finished while being read
                continue
        return "running " + (", ".join(items) if items else "none")

    def heartbeat(self) -> None:
        """A line while no task finishes: what runs, for how long."""
        self.say(f"done {self.done}/{self.total}, failed {self.failed}, elapsed "
                 f"{time.perf_counter() - self.t0:.0f} s; {self.running()}")

    def close(self) -> None:
        self.log.close()


def run_study_file(study: Study | str | Path, out: str | Path, workers: int | None = None, scheduler: str | None = None,
              retry_failed: bool = False, echo: Callable[[str], None] = print) -> list[dict]:
    """Run (or resume) a study into ``out`` on a local process pool of ``workers`` processes,
    or on the Dask cluster at ``scheduler`` (``tcp://host:port``). Returns the catalogue rows."""
    if not isinstance(study, Study):
        study = load_study(study)
    out = Path(out)
    (out / "tasks").mkdir(parents=True, exist_ok=True)
    with _locked(out), _sigterm_as_interrupt():
        return _run_locked(study, out, workers, scheduler, retry_failed, echo)


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM stops a run as Ctrl-C does (workers terminated, tasks in flight removed). Sent
    to the run's process alone, it left the pool's worker computing on, orphaned (45 minutes
    of a solve, 2026-12-23). Only the main thread can take signals; elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_locked(study: Study, out: Path, workers: int | None, scheduler: str | None, retry_failed: bool,
                echo: Callable[[str], None]) -> list[dict]:
    for stale in (out / "tasks").glob(".tmp-*"):  # tasks that were in flight when a run was stopped
        shutil.rmtree(stale, ignore_errors=True)
    shutil.rmtree(out / "running", ignore_errors=True)
    meta = {"name": study.name, "kind": study.kind, "seed": study.seed, "study": study.source,
            "cases": [{"index": c.index, "base": c.base, "params": c.params, "tasks": c.task_ids(study.kind)}
                      for c in study.cases], "versions": _versions()}
    (out / "study.json").write_text(json.dumps(meta, indent=1))
    finished = {t for c in study.cases for t in c.task_ids(study.kind)
                if _finished(out / "tasks" / t, retry_failed)}
    todo = _interleaved([c for c in study.cases if any(t not in finished for t in c.task_ids(study.kind))])
    workers = workers or os.cpu_count() or 1
    progress = _Progress(out, study.n_tasks, len(finished), workers, echo)
    args = (study.kind, str(out), study.solver, study.settings, retry_failed)
    try:
        if scheduler:
            _run_dask(todo, args, scheduler, progress, finished)
        elif todo:
            _run_pool(todo, args, workers, progress, finished)
    except KeyboardInterrupt:
        for stale in (out / "tasks").glob(".tmp-*"):  # the tasks in flight: neither done nor failed
            shutil.rmtree(stale, ignore_errors=True)
        shutil.rmtree(out / "running", ignore_errors=True)
        raise
    finally:
        progress.close()
    return write_catalogue(study, out)


HEARTBEAT = 30.0  # s between progress lines while no task finishes


def _interleaved(cases: list[Case]) -> list[Case]:
    """The cases in the order they run: one of each base scenario in turn (their draws and grid
    points in order), so that a run stopped early has covered every scenario alike."""
    by_base: dict[str, list[Case]] = {}
    for case in cases:
        by_base.setdefault(case.base, []).append(case)
    queues = list(by_base.values())
    return [q[i] for i in range(max(map(len, queues), default=0)) for q in queues if i < len(q)]


class StudyInUse(RuntimeError):
    """Another run holds the study folder."""


@contextlib.contextmanager
def _locked(out: Path):
    """Hold ``out/.lock`` (an advisory lock: the system drops it when the process ends, however
    it ends) for the run, so that two runs never share a folder."""
    import fcntl

    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            raise StudyInUse(f"study folder {out} is in use by {holder}; wait for that run or use another "
                             f"--out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"process {os.getpid()} on {platform.node()} since {time.strftime('%Y-%m-%d %H:%M:%S')}"
                      .encode(), 0)
        yield
    finally:
        os.close(fd)


def _worker_start() -> None:
    """Pool workers ignore SIGINT: a Ctrl-C at the terminal (sent to the whole process group)
    would otherwise stop a worker's solve through CasADi's interrupt check, and the task be
    saved as failed; the parent stops them instead."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_pool(todo: list[Case], args: tuple, workers: int, progress: _Progress, finished: set) -> None:
    from concurrent.futures import FIRST_COMPLETED, wait

    with _single_threaded():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_start)
        try:
            pending = {pool.submit(run_case, args[0], c, *args[1:]) for c in todo}
            while pending:
                done, pending = wait(pending, timeout=HEARTBEAT, return_when=FIRST_COMPLETED)
                for fut in done:
                    progress.update([r for r in fut.result() if r["task"] not in finished])
                if not done:
                    progress.heartbeat()
        except KeyboardInterrupt:
            processes = list((pool._processes or {}).values())  # the executor has no public kill
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in processes:
                proc.terminate()
            for proc in processes:
                proc.join(timeout=5)
            raise
        pool.shutdown(wait=True)


# One BLAS/OpenMP thread per worker, as Dask's nanny sets for its workers: no
# oversubscription, and the same floating-point sums (so the same numbers) on both paths.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded():
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _finished(task_dir: Path, retry_failed: bool) -> bool:
    rec = task_dir / "task.json"
    return rec.is_file() and (not retry_failed or json.loads(rec.read_text())["success"])


def _run_dask(todo: list[Case], args: tuple, scheduler: str, progress: _Progress, finished: set) -> None:
    distributed = require("distributed", "run-study --scheduler")
    Client, as_completed = distributed.Client, distributed.as_completed

    with Client(scheduler, timeout=30) as client:
        progress.say(f"Dask scheduler {scheduler}: {len(client.scheduler_info()['workers'])} workers")
        futures = [client.submit(run_case, args[0], c, *args[1:], pure=False, key=f"case-{c.index}") for c in todo]
        try:
            for fut in as_completed(futures):
                progress.update([r for r in fut.result() if r["task"] not in finished])
        except KeyboardInterrupt:
            client.cancel(futures)
            raise


def write_catalogue(study: Study, out: Path) -> list[dict]:
    """``catalogue.csv`` and ``catalogue.parquet`` (one row per task, parameters flattened
    into columns ``param.<key>``) and ``catalogue.png``, from the task records on disk."""
    rows = []
    for case in study.cases:
        for task_id in case.task_ids(study.kind):
            rec_file = out / "tasks" / task_id / "task.json"
            if not rec_file.is_file():
                continue
            rec = json.loads(rec_file.read_text())
            row = {k: v for k, v in rec.items() if k != "params"}
            row.update({f"param.{k}": v for k, v in rec["params"].items()})
            row["result"] = str(Path("tasks") / task_id)
            rows.append(row)
    if not rows:
        return rows
    columns = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "catalogue.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    if available("pyarrow"):  # the 'parquet' extra
        pa, pq = require("pyarrow", "catalogue.parquet"), require("pyarrow.parquet", "catalogue.parquet")
        table = pa.table({c: [r.get(c) for r in rows] for c in columns})
        pq.write_table(table, out / "catalogue.parquet")
    _plot(study, rows, out)
    (out / "summary.md").write_text(summary(study, rows))
    return rows


def _value_key(objective: str) -> str:
    """The catalogue column that measures a task's objective (J0, feasibility, shows J1)."""
    return "J1" if objective == "J0" else objective


def _stats(values) -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return "- | - | - | - | - | -"
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    sd = v.std(ddof=1) if len(v) > 1 else 0.0
    return f"{v.mean():.4g} | {sd:.3g} | {v.min():.4g} | {p5:.4g} / {p50:.4g} / {p95:.4g} | {v.max():.4g} | {len(v)}"


def summary(study: Study, rows: list[dict]) -> str:
    """The study's distributions as Markdown: for a thumb-workspace study the volumes
    (mean, standard deviation, range, 5/50/95th percentiles) and each drawn parameter's
    correlation with them; for a grasp study, per objective, successes, objective values
    and solve times."""
    ok = [r for r in rows if r["success"]]
    head = "| quantity | mean | sd | min | p5 / p50 / p95 | max | n |\n|---|---|---|---|---|---|---|"
    md = [f"# {study.name}: summary of {len(rows)} tasks ({len(rows) - len(ok)} failed)", "",
          f"Seed {study.seed}; catalogue in catalogue.csv / catalogue.parquet, histogram or scatter in catalogue.png.", ""]
    if study.kind == "thumb_workspace":
        md += [head]
        for key, label in (("volume_max_cm3", "alpha-shape volume, maximum RoM (cm^3)"),
                           ("volume_grasp_cm3", "alpha-shape volume, grasp RoM (cm^3)"),
                           ("reduction_percent", "reduction (%)")):
            md.append(f"| {label} | {_stats(r[key] for r in ok)} |")
        params = sorted({k for r in ok for k in r if k.startswith("param.")})
        if len(ok) > 2 and params:
            md += ["", "Pearson correlation of each drawn parameter with the volumes:", "",
                   "| parameter | range drawn | r with V max | r with V grasp |", "|---|---|---|---|"]
            for k in params:
                x = np.array([r[k] for r in ok], float)
                cells = []
                for key in ("volume_max_cm3", "volume_grasp_cm3"):
                    y = np.array([r[key] for r in ok], float)
                    cells.append(f"{np.corrcoef(x, y)[0, 1]:+.2f}" if x.std() > 0 and y.std() > 0 else "-")
                md.append(f"| {k.removeprefix('param.')} | {x.min():.4g} - {x.max():.4g} | {cells[0]} | {cells[1]} |")
    else:
        md += [head.replace("quantity", "objective: quantity")]
        for obj in sorted({r["objective"] for r in rows}):
            sub = [r for r in rows if r["objective"] == obj]
            good = [r for r in sub if r["success"]]
            value_key = _value_key(obj)
            md.append(f"| {obj}: successes | {len(good)} of {len(sub)} | | | | | |")
            md.append(f"| {obj}: {value_key} | {_stats(r[value_key] for r in good)} |")
            md.append(f"| {obj}: solve time (s) | {_stats(r['solve_time'] for r in sub)} |")
        md += _grasp_outcomes(study, rows)
    return "\n".join(md) + "\n"


def _params_text(row: dict) -> str:
    """A catalogue row's drawn or gridded parameters (its ``param.*`` columns)."""
    return ", ".join(f"{k.removeprefix('param.')} = {v:.4g}" if isinstance(v, float) else f"{k.removeprefix('param.')} = {v}"
                     for k, v in row.items() if k.startswith("param."))


def _grasp_outcomes(study: Study, rows: list[dict]) -> list[str]:
    """Success rates per base scenario and objective, the tasks that needed the retry
    fallback (``GraspProblem.solve``), every failure with its status, and the slowest solves."""
    planned = sum(len(case.task_ids(study.kind)) for case in study.cases)
    objectives = sorted({r["objective"] for r in rows})
    md = ["", "## Success rate per scenario", "",
          f"{len(rows)} of {planned} tasks done" + ("." if len(rows) == planned else " (the rest not run yet)."), "",
          "| scenario | " + " | ".join(objectives) + " |", "|---|" + "---|" * len(objectives)]
    for base in dict.fromkeys(r["base"] for r in rows):
        cells = []
        for obj in objectives:
            sub = [r for r in rows if r["base"] == base and r["objective"] == obj]
            good = sum(r["success"] for r in sub)
            cells.append(f"{good} of {len(sub)} ({100 * good / len(sub):.0f} %)" if sub else "-")
        md.append(f"| {base} | " + " | ".join(cells) + " |")
    total = [f"{sum(r['success'] for r in rows if r['objective'] == o)} of "
             f"{sum(r['objective'] == o for r in rows)}" for o in objectives]
    md.append("| all | " + " | ".join(total) + " |")
    retried = [r for r in rows if "retried" in str(r["status"])]
    md += ["", f"## Retry fallback: {len(retried)} tasks", "",
           "A first IPOPT attempt that fails within 600 iterations is repeated from the same start with the "
           "start's other settings (`GraspProblem.solve`); these tasks needed it:", ""]
    md += [f"- `{r['task']}` ({_params_text(r)}): {r['status']}, {r['iterations']} iterations, "
           f"{r['wall_time']:.0f} s" for r in retried] or ["- none"]
    failed = [r for r in rows if not r["success"]]
    md += ["", f"## Failures: {len(failed)}", ""]
    md += [f"- `{r['task']}` ({_params_text(r)}): {r['status']} after {r['iterations']} iterations, "
           f"max violation {r['max_violation']:.2g}" for r in failed] or ["- none"]
    slowest = sorted(rows, key=lambda r: -r["wall_time"])[:5]
    md += ["", "## Slowest solves", "", "| task | parameters | iterations | wall time (s) | status |",
           "|---|---|---|---|---|"]
    md += [f"| `{r['task']}` | {_params_text(r)} | {r['iterations']} | {r['wall_time']:.0f} | {r['status']} |"
           for r in slowest]
    return md


def _plot(study: Study, rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = sorted({k for r in rows for k in r if k.startswith("param.")})
    if study.kind == "thumb_workspace":
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
        for ax, key, label in ((axes[0], "volume_max_cm3", "maximum RoM"), (axes[1], "volume_grasp_cm3", "grasp RoM")):
            ax.hist([r[key] for r in rows], bins=max(5, len(rows) // 4), color="tab:blue")
            ax.set_xlabel(f"alpha-shape volume, {label} (cm^3)")
            ax.set_ylabel("thumb models")
        fig.suptitle(f"{study.name}: workspace volumes of {len(rows)} thumb variants")
    else:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        x_key = params[0] if params else None
        for obj in sorted({r["objective"] for r in rows}):
            sub = [r for r in rows if r["objective"] == obj]
            x = [r[x_key] if x_key else r["case"] for r in sub]
            value_key = _value_key(obj)
            axes[0].plot(x, [r[value_key] for r in sub], "o", label=f"{obj}: {value_key}")
            axes[1].plot(x, [r["solve_time"] for r in sub], "o", label=obj)
        for ax, ylabel in ((axes[0], "objective value"), (axes[1], "solve time (s)")):
            ax.set_xlabel(x_key.removeprefix("param.") if x_key else "case")
            ax.set_ylabel(ylabel)
            ax.set_yscale("log")
            ax.legend()
        fig.suptitle(f"{study.name}: {len(rows)} tasks")
    fig.tight_layout()
    fig.savefig(out / "catalogue.png", dpi=120)
    plt.close(fig)
