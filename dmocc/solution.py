"""Solutions of the grasping OCP: a result a user can reopen.

``GraspSolution.save(dir)`` writes ``metadata.json`` (scenario, objective,
success, solver status, iterations, solve time, objective values J1-J4, phase
durations, the largest violation per constraint group, versions) and
``arrays.npz`` (every unknown by name, plus the time grid, director
configurations, contact forces and rotations per step, and the solver's
multipliers). ``GraspSolution.load(dir)`` restores it for plots, viewers and
warm starts. A failed solve is saved the same way, with
``success = false`` and its violations.
"""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dmocc.ocp.node_terms import SPIN_ARM
from dmocc.results import (GroupViolations, Violation, array_value, read_result, violation_records,
                           violations_from_records, write_result)
from hand_models.rotations import director_rotation, log_so3


def _versions() -> dict:
    import casadi
    import pinocchio

    return {"python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "pinocchio": pinocchio.__version__}


@dataclass
class GraspSolution(GroupViolations):
    """One solve of a grasp scenario (the result protocol of ``dmocc.results``).
    ``variables`` holds the unknowns by name, ``derived`` the time grid, configurations,
    contact forces and rotations per step computed from them."""

    scenario: str
    scenario_digest: str
    objective: str
    success: bool
    status: str
    solver: str
    iterations: int
    solve_time: float
    objectives: dict[str, float]
    group_violations: list[Violation]
    variables: dict[str, np.ndarray]
    derived: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    # the solver's multipliers (lam_x, lam_g) and the objective weights they belong to
    # (weights as given, scaled as solved): a later solve of the same objective starts from them
    multipliers: dict[str, np.ndarray] = field(default_factory=dict)
    # the physical audit (dmocc.audit.AuditReport) when one was run; its figures are in info
    audit: object = field(default=None, repr=False, compare=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_result(cls, problem, objective, result, multipliers: dict | None = None) -> "GraspSolution":
        """The solution of ``result``; ``multipliers`` (``lam_x``, ``lam_g`` and the objective
        weights they belong to, as given and as scaled for the solver) are kept for restarts."""
        values = {name: np.asarray(v) for name, v in problem.full_values(result.values).items()}
        sol = cls(
            scenario=problem.scenario.name,
            scenario_digest=problem.scenario.digest,
            objective=objective if isinstance(objective, str) else "weighted",
            success=bool(result.success),
            status=result.status,
            solver=result.solver,
            iterations=result.iterations,
            solve_time=result.solve_time,
            objectives=problem.evaluate_objectives(result.x),
            group_violations=result.violations(),
            variables=values,
        )
        sol.derived = derive(problem, values)
        if multipliers and np.asarray(multipliers["lam_x"]).size:
            sol.multipliers = {k: np.asarray(v, float) for k, v in multipliers.items()}
        sol.info = {"hand": problem.scenario.hand, "hand_source": problem.hand_source,
                    "timings": dict(getattr(result, "timings", {})),
                    "torque_bounds": problem.torque_bounds, "joint_damping": problem.damping,
                    "torques": problem.torques,
                    "support_steps": problem.support,
                    "contact_model": problem.scenario.contact_model,
                    "N_k": problem.nk, "N_m": problem.nm, "n_c": problem.nc,
                    "contacts": [c.body for c in problem.scenario.contacts],
                    "object": dict(problem.scenario.object), "faces": list(problem.geometry.faces),
                    "friction": problem.scenario.friction,
                    "torsional_friction": problem.scenario.torsional_friction,
                    "spin_arm": SPIN_ARM,  # m: lam[3] of a soft contact times this is its spin moment
                    "edge_margins": list(problem.geometry.edge_margins),
                    "joint_names": problem.joint_names, "problem_size": problem.problem_size(),
                    "build_time": problem.build_time, "versions": _versions()}
        return sol

    # ------------------------------------------------------------------ properties
    @property
    def durations(self) -> tuple[float, float]:
        """Reaching and manipulation phase durations T_k, T_m (s)."""
        t = self.variables["T"]
        return float(t[0]), float(t[1])

    def value(self, name: str) -> np.ndarray:
        """An unknown (``theta``, ``tau``, ``lam``, ...) or a derived array (``t``, ``q_obj``,
        ``contact_force``, ``normal_force``, ...) by name."""
        return array_value({**self.derived, **self.variables}, name, f"the solution of {self.scenario} / {self.objective}")

    def summary(self) -> str:
        tk, tm = self.durations
        worst = self.violations()[0] if self.group_violations else None
        lines = [f"{self.scenario} / {self.objective}: {'success' if self.success else 'FAILED'} ({self.status}), "
                 f"{self.iterations} iterations, {self.solve_time:.2f} s",
                 f"  T_k = {tk:.4f} s, T_m = {tm:.4f} s; " +
                 ", ".join(f"{k} = {v:.4g}" for k, v in self.objectives.items() if k != "J0"),
                 f"  largest violation: {worst if worst else 'none'}"]
        obj_step, joint_step = self.largest_step_rotations()
        lines.append(f"  largest rotation per time step: object {np.degrees(obj_step):.0f} deg, joint "
                     f"{np.degrees(joint_step):.0f} deg" +
                     (" (beyond 90 deg the nodes do not resolve the motion: dmocc.solution.ALIASING_ROTATION)"
                      if max(obj_step, joint_step) > ALIASING_ROTATION else ""))
        return "\n".join(lines)

    def largest_step_rotations(self) -> tuple[float, float]:
        """The largest rotation of the object and the largest joint angle change in one time
        step (rad; :func:`step_rotations`, from the derived arrays or, in files written before
        they were, from the trajectory)."""
        d = self.derived
        if "object_step_rotation" in d:
            obj_step, joint_step = d["object_step_rotation"], d["joint_step_rotation"]
        else:
            obj_step, joint_step = step_rotations(d["q_obj"], self.variables["theta"])
        return float(np.max(obj_step)), float(np.max(joint_step))

    # ------------------------------------------------------------------ files
    def save(self, directory: str | Path) -> Path:
        """Write the solution to ``directory`` (created; ``dmocc.results.write_result``)."""
        meta = {k: getattr(self, k) for k in ("scenario", "scenario_digest", "objective", "success", "status",
                                              "solver", "iterations", "solve_time", "objectives", "info")}
        meta["violations"] = violation_records(self.violations())
        meta["durations"] = list(self.durations)
        arrays = {f"var/{k}": v for k, v in self.variables.items()}
        arrays.update({f"derived/{k}": v for k, v in self.derived.items()})
        arrays.update({f"multipliers/{k}": v for k, v in self.multipliers.items()})
        return write_result(directory, FORMAT, meta, arrays)

    @classmethod
    def load(cls, directory: str | Path) -> "GraspSolution":
        keys = ("scenario", "scenario_digest", "objective", "success", "status", "solver", "iterations",
                "solve_time", "objectives", "violations")
        meta, arrays = read_result(directory, FORMAT, keys)

        def part(prefix):
            return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}

        return cls(*(meta[k] for k in keys[:-1]), violations_from_records(meta["violations"]), part("var/"),
                   part("derived/"), meta.get("info", {}), part("multipliers/"))


FORMAT = "dmocc-grasp-solution/1"


def writable_directory(directory: str | Path) -> Path:
    """``directory``, created if needed, after checking that files can be written in it:
    called before a solve, so that a bad ``--out`` fails at once and not after the work."""
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise PermissionError(f"--out {out}: cannot write there ({err.strerror or err})") from None
    return out


# A step that turns a body by alpha carries the discrete momentum of sin(alpha) / h in the
# midpoint rule on directors (tests/test_integrator.py, the same as a step of pi - alpha): beyond
# pi/2 the nodes no longer resolve the motion between them, and the step is an alias.
ALIASING_ROTATION = np.pi / 2


def step_rotations(q_obj: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per time step: the object's rotation angle (rad, from its director configurations,
    one row per node) and each joint's angle change (rad, one row per node)."""
    rot = [director_rotation(q) for q in q_obj]
    obj = np.array([np.linalg.norm(log_so3(a.T @ b)) for a, b in zip(rot, rot[1:])])
    return obj, np.abs(np.diff(theta, axis=0))


def derive(problem, values: dict) -> dict[str, np.ndarray]:
    """Time grid, director configurations, object trajectory, contact forces and the
    rotations per time step (:func:`step_rotations`)."""
    nk, nm = problem.nk, problem.nm
    tk, tm = values["T"]
    t = np.concatenate([np.linspace(0, tk, nk + 1), tk + np.linspace(0, tm, nm + 1)[1:]])
    theta = values["theta"]
    q = np.array([problem.model.director_q(th) for th in theta])
    q_obj = np.vstack([np.tile(problem.q_obj_start, (nk + 1, 1)), values["q_obj"]])
    lam = values["lam"]
    rows = problem.rows
    forces = np.zeros((nm + 1, problem.nc, 3))
    normal = np.zeros((nm + 1, problem.nc))
    for j in range(nm + 1):
        for c in range(problem.nc):
            f = lam[j, rows * c:rows * c + 3]
            n_obj = problem.obj.contact_frame(q_obj[nk + j], values["rho_obj"][c], problem.geometry.faces[c])[:, 0]
            forces[j, c] = f
            normal[j, c] = f @ n_obj
    obj_step, joint_step = step_rotations(q_obj, theta)
    return {"t": t, "q": q, "q_obj": q_obj, "contact_force": forces, "normal_force": normal,
            "t_contact": t[nk:], "object_step_rotation": obj_step, "joint_step_rotation": joint_step}
