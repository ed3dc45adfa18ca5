"""A small Drake-style mathematical program on CasADi.

    prog = MathematicalProgram()
    x = prog.new_variables("x", (3,), lb=-1, ub=1)
    w = prog.new_parameters("w", (1,), value=1.0)
    prog.add_constraint(x[0] + x[1], lb=0, ub=0, group="balance")
    prog.add_cost(w * ca.sumsqr(x - 0.5), name="tracking")
    prog.set_initial_guess(x, [0.1, 0.2, 0.3])
    result = prog.solve(solver="ipopt")
    result.success, result.value(x), result.cost, result.violations()

Variables and parameters are CasADi ``SX`` matrices of the requested shape
(time-first, e.g. ``(N, nu)``), so expressions compose as usual: exact sparse
first and second derivatives of one SX graph. A constraint repeated at many
nodes can instead be given as a ``casadi.Function`` and its arguments,
``prog.add_constraint(f, args=(x[n - 1], x[n], x[n + 1], h))``: the program keeps
the calls and forms the function's derivatives once (:mod:`dmocc.derivatives`),
which is what makes the grasping OCP's Hessian cheap to build.
Constraints belong to named groups and carry a label (e.g. the time node), so
a result reports the largest violation per group and where it occurs.
Parameters can be changed between solves (``set_parameter``) without
rebuilding the solver, which is how a study switches objectives.

Solvers: ``"ipopt"`` (bundled with CasADi, MUMPS) and ``"sqp"`` (CasADi's
``sqpmethod`` with ProxQP, the open counterpart of fmincon's SQP). IPOPT stops
when the constraints hold to 1e-9 (absolute, the units of each constraint) and
the scaled optimality error is below 1e-6 (the thesis used fmincon with 1e-8
and 1e-4), or earlier, once the objective has stalled at a point whose errors are
below 1e-5; either way the point is then polished onto the constraints by Newton
projection (:mod:`dmocc.polish`), and the solve succeeds only if every constraint
and bound holds to 1e-9.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from dmocc.derivatives import structured_derivatives
from dmocc.polish import Polish, project
from dmocc.results import (GroupViolations, Violation, read_result, violation_records, violations_from_records,
                           write_result)

CONSTR_VIOL_TOL = 1e-9  # largest violation of any constraint or bound at a successful solve (its units)
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# CasADi forms the Lagrangian's gradient by differentiating g, for the parameters' multipliers,
# which nothing here uses; the compiled kernels that assemble g have no derivatives of their own
_NO_LAGRANGIAN_GRADIENT = {"calc_lam_p": False, "no_nlp_grad": True}
# IPOPT from given multipliers: keep the start (and its multipliers) where they are. With its
# default pushes (1e-3) a solution moves off its active constraints. The 20 chapter 5 study
# solutions, each re-solved from itself (GraspProblem.solve): 16 stop at iteration 0, the other
# four in 50-70 (248 iterations in all); from the primal point alone 4236 (lateral J4: 1721).
# With the present formulation: 13 at iteration 0, 433 iterations for the 20 (GraspProblem).
WARM_START = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
              "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
              "warm_start_mult_bound_push": 1e-9}


@dataclass
class _Block:
    name: str
    sym: ca.SX
    offset: int
    size: int
    lb: np.ndarray
    ub: np.ndarray
    x0: np.ndarray


@dataclass
class _Constraint:
    group: str
    label: str
    offset: int
    size: int
    call: tuple | None = None  # (function, its arguments) for a kept call


class _IterationStatus(ca.Callback):
    """IPOPT's ``iteration_callback``: when armed with a label, one status line per solve on
    stderr (iteration, objective, largest violation of the constraint bounds, seconds).
    CasADi calls it after every iteration with the nlpsol outputs ``x, f, g, lam_*``."""

    def __init__(self, name: str, nx: int, ng: int, npar: int):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": npar, "f": 1}
        self.label, self._tty = None, sys.stderr.isatty()
        self.construct(f"{_fn_name(name)}_status", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        return ca.Sparsity.scalar() if name == "f" else ca.Sparsity.dense(self._sizes[name], 1)

    def arm(self, label: str | None, lbg: np.ndarray, ubg: np.ndarray) -> None:
        self.label, self._lbg, self._ubg, self._printed = label, lbg, ubg, None
        self._iteration, self._t0, self._shown, self._line = 0, time.perf_counter(), -np.inf, ""

    def eval(self, arg):
        if self.label is None:
            return [0]
        now = time.perf_counter()
        g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = float(np.max(np.maximum(np.maximum(self._lbg - g, g - self._ubg), 0.0), initial=0.0))
        f = float(arg[ca.nlpsol_out().index("f")])
        self._line = (f"{self.label}: iteration {self._iteration:4d}  objective {f:11.4e}  "
                      f"violation {viol:8.1e}  {now - self._t0:6.1f} s")
        if now - self._shown >= (0.2 if self._tty else 5.0):
            self._show()
            self._shown = now
        self._iteration += 1
        return [0]

    def _show(self) -> None:
        print(("\r" + self._line) if self._tty else self._line, end="" if self._tty else "\n",
              file=sys.stderr, flush=True)
        self._printed = self._line

    def finish(self) -> None:
        """The last iteration's line (and a line end on a terminal)."""
        if self.label is not None and self._line:
            if self._line != self._printed:
                self._show()
            if self._tty:
                print(file=sys.stderr, flush=True)
        self.label = None


@dataclass(eq=False)
class MathematicalProgramResult(GroupViolations):
    """What a solve returns (the result protocol of ``dmocc.results``); it refers back to its
    program only to evaluate expressions (``value``), which a loaded result cannot."""

    success: bool
    status: str
    solver: str
    cost: float
    iterations: int
    solve_time: float
    x: np.ndarray
    lam_g: np.ndarray
    values: dict[str, np.ndarray]
    cost_terms: dict[str, float]
    group_violations: list[Violation] = field(default_factory=list)
    lam_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timings: dict[str, float] = field(default_factory=dict)  # s: the solver's wall times (``t_wall_*``)
    converged: bool = False  # IPOPT reported convergence (``success`` also needs the polish to reach the tolerance)
    # (expression) -> its value at x and the program's parameters (``MathematicalProgram.evaluate``)
    evaluator: Callable | None = field(default=None, repr=False, compare=False)

    def value(self, var) -> np.ndarray:
        """The solution of a variable (its name or the block ``new_variables`` returned), in
        its shape, or the value of any expression of the program's variables and parameters
        (``result.value(x[0] + 2 * x[1])``, as Drake's ``GetSolution`` and CasADi's
        ``Opti.value`` take expressions)."""
        name = var if isinstance(var, str) else getattr(var, "_dmocc_name", None)
        if name is not None and name in self.values:
            return self.values[name]
        if isinstance(var, (ca.SX, ca.MX)):
            if self.evaluator is None:
                raise KeyError("a loaded result evaluates variables by name only; for an expression, "
                               "program.evaluate(result.x).value(expression)")
            return self.evaluator(var)
        raise KeyError(f"unknown variable {var!r}; variables: {sorted(self.values)}")

    def cost_breakdown(self) -> dict[str, float]:
        return dict(self.cost_terms)

    def save(self, directory: str | Path) -> Path:
        """Write the result to ``directory`` (``dmocc.results.write_result``): the variables by
        name, ``x`` and the multipliers in ``arrays.npz``."""
        meta = {"success": self.success, "status": self.status, "solver": self.solver, "cost": self.cost,
                "iterations": self.iterations, "solve_time": self.solve_time, "cost_terms": self.cost_terms,
                "violations": violation_records(self.violations()), "timings": self.timings,
                "converged": self.converged}
        arrays = {"x": self.x, "lam_g": self.lam_g, "lam_x": self.lam_x,
                  **{f"var/{k}": v for k, v in self.values.items()}}
        return write_result(directory, _FORMAT, meta, arrays)

    @classmethod
    def load(cls, directory: str | Path) -> "MathematicalProgramResult":
        meta, arrays = read_result(directory, _FORMAT, ("success", "status", "solver", "cost", "iterations",
                                                        "solve_time", "cost_terms", "violations"))
        return cls(bool(meta["success"]), meta["status"], meta["solver"], float(meta["cost"]),
                   int(meta["iterations"]), float(meta["solve_time"]), arrays["x"], arrays["lam_g"],
                   {k[4:]: v for k, v in arrays.items() if k.startswith("var/")}, dict(meta["cost_terms"]),
                   violations_from_records(meta["violations"]), arrays["lam_x"], dict(meta.get("timings", {})),
                   bool(meta.get("converged", False)))


_FORMAT = "dmocc-program-result/1"


class MathematicalProgram:
    """Variables, parameters, constraints in named groups, and named costs."""

    def __init__(self, name: str = "program", symbolic: str = "SX"):
        if symbolic not in ("SX", "MX"):
            raise ValueError("symbolic must be 'SX' (one expression graph) or 'MX' (calls of functions)")
        self.name = name
        self._sx = ca.SX if symbolic == "SX" else ca.MX
        self._vars: list[_Block] = []
        self._params: list[_Block] = []
        self._g: list[ca.SX] = []
        self._lbg: list[np.ndarray] = []
        self._ubg: list[np.ndarray] = []
        self._constraints: list[_Constraint] = []
        self._costs: dict[str, ca.SX] = {}
        self._nx = self._np = self._ng = 0
        self._solvers: dict = {}
        self._status: _IterationStatus | None = None  # IPOPT's live status line, shared by its solvers

    # ------------------------------------------------------------------ building
    def _new(self, kind: list, name: str, shape, lb, ub, value, counter: str) -> ca.SX:
        if any(b.name == name for b in self._vars + self._params):
            raise ValueError(f"a variable or parameter named {name!r} exists already")
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        rows, cols = (shape[0], 1) if len(shape) == 1 else shape
        sym = self._sx.sym(name, rows, cols)
        size = rows * cols
        offset = getattr(self, counter)
        block = _Block(name, sym, offset, size, _broadcast(lb, shape, size), _broadcast(ub, shape, size),
                       _broadcast(value, shape, size))
        kind.append(block)
        setattr(self, counter, offset + size)
        self._solvers.clear()
        sym._dmocc_name = name
        return sym

    def new_variables(self, name: str, shape, lb=-np.inf, ub=np.inf, initial=0.0) -> ca.SX:
        """Decision variables of ``shape`` (an int or a tuple) with bounds and an initial guess."""
        return self._new(self._vars, name, shape, lb, ub, initial, "_nx")

    def new_parameters(self, name: str, shape, value=0.0) -> ca.SX:
        """Parameters: fixed in a solve, changeable between solves without rebuilding."""
        return self._new(self._params, name, shape, 0, 0, value, "_np")

    def add_constraint(self, expr, lb=0.0, ub=0.0, group: str = "constraints", label: str = "",
                       args: tuple | list | None = None) -> None:
        """``lb <= expr <= ub`` elementwise, in constraint group ``group``.

        ``expr`` may also be a ``casadi.Function`` with one output, called on ``args``
        (expressions affine in the variables, e.g. slices of them): the constraint is
        then ``lb <= expr(*args) <= ub`` and the program keeps the call, so the
        function's first and second derivatives are formed once for all its calls
        (see :mod:`dmocc.derivatives`) instead of once per call in one large graph.
        """
        call = None
        if isinstance(expr, ca.Function):
            if args is None or expr.n_out() != 1 or len(args) != expr.n_in():
                raise ValueError(f"constraint function {expr.name()!r} needs one output and {expr.n_in()} arguments")
            args = [self._sx(a) if not isinstance(a, (ca.SX, ca.MX)) else a for a in args]
            call = (expr, args)
            expr = expr(*args)
        elif args is not None:
            raise ValueError("args are for a constraint given as a casadi.Function")
        expr = ca.vec(self._sx(expr) if not isinstance(expr, (ca.SX, ca.MX)) else expr)
        size = expr.shape[0]
        if size == 0:
            return
        self._g.append(expr)
        self._lbg.append(np.broadcast_to(np.asarray(lb, float).reshape(-1) if np.ndim(lb) else lb, (size,)).astype(float))
        self._ubg.append(np.broadcast_to(np.asarray(ub, float).reshape(-1) if np.ndim(ub) else ub, (size,)).astype(float))
        self._constraints.append(_Constraint(group, label, self._ng, size, call))
        self._ng += size
        self._solvers.clear()

    def add_cost(self, expr, name: str = "cost") -> None:
        """Add a scalar cost term; terms with the same name are summed."""
        expr = self._sx(expr) if not isinstance(expr, (ca.SX, ca.MX)) else expr
        if expr.numel() != 1:
            raise ValueError(f"cost {name!r} must be scalar, got shape {expr.shape}")
        self._costs[name] = self._costs.get(name, 0) + expr
        self._solvers.clear()

    def _block(self, var, blocks) -> _Block:
        name = var if isinstance(var, str) else getattr(var, "_dmocc_name", None)
        for b in blocks:
            if b.name == name:
                return b
        raise KeyError(f"{var!r} is not a variable or parameter of this program")

    def set_initial_guess(self, var, value) -> None:
        b = self._block(var, self._vars)
        b.x0 = _broadcast(value, b.sym.shape, b.size)

    def set_bounds(self, var, lb=None, ub=None) -> None:
        b = self._block(var, self._vars)
        if lb is not None:
            b.lb = _broadcast(lb, b.sym.shape, b.size)
        if ub is not None:
            b.ub = _broadcast(ub, b.sym.shape, b.size)

    def set_constraint_bounds(self, group: str, lb=0.0, ub=0.0) -> None:
        """New bounds for every constraint of ``group`` (bounds are inputs of a solve: the
        built solver stays)."""
        rows = [i for i, c in enumerate(self._constraints) if c.group == group]
        if not rows:
            raise KeyError(f"no constraint group {group!r}; groups: {sorted(self.group_sizes())}")
        for i in rows:
            size = self._constraints[i].size
            self._lbg[i] = np.broadcast_to(np.asarray(lb, float), (size,)).astype(float)
            self._ubg[i] = np.broadcast_to(np.asarray(ub, float), (size,)).astype(float)

    def set_parameter(self, par, value) -> None:
        b = self._block(par, self._params)
        b.x0 = _broadcast(value, b.sym.shape, b.size)

    @property
    def num_vars(self) -> int:
        return self._nx

    @property
    def num_constraints(self) -> int:
        return self._ng

    def constraint_bounds(self, group: str) -> tuple[np.ndarray, np.ndarray]:
        """The lower and upper bounds of every constraint of ``group``, in the order added."""
        rows = [i for i, c in enumerate(self._constraints) if c.group == group]
        if not rows:
            raise KeyError(f"no constraint group {group!r}; groups: {sorted(self.group_sizes())}")
        return (np.concatenate([self._lbg[i] for i in rows]), np.concatenate([self._ubg[i] for i in rows]))

    def group_sizes(self) -> dict[str, int]:
        sizes: dict[str, int] = {}
        for c in self._constraints:
            sizes[c.group] = sizes.get(c.group, 0) + c.size
        return sizes

    def __str__(self) -> str:
        lines = [f"MathematicalProgram {self.name!r}: {self._nx} variables, {self._ng} constraints, "
                 f"{self._np} parameters"]
        lines += [f"  variable {b.name}: {tuple(b.sym.shape)}" for b in self._vars]
        lines += [f"  constraints {g}: {n}" for g, n in self.group_sizes().items()]
        lines += [f"  cost {name}" for name in self._costs]
        return "\n".join(lines)

    # ------------------------------------------------------------------ solving
    def _vec(self, blocks, attr) -> np.ndarray:
        return np.concatenate([getattr(b, attr) for b in blocks]) if blocks else np.zeros(0)

    def _syms(self, blocks):
        return ca.vertcat(*[ca.vec(b.sym) for b in blocks]) if blocks else self._sx(0, 1)

    def _functions(self):
        if "functions" not in self._solvers:
            x, p = self._syms(self._vars), self._syms(self._params)
            g = ca.vertcat(*self._g) if self._g else self._sx(0, 1)
            f = sum(self._costs.values(), self._sx(0))
            terms = ca.vertcat(*self._costs.values()) if self._costs else self._sx(0, 1)
            self._solvers["functions"] = (x, p, f, g, ca.Function("terms", [x, p], [terms]),
                                          ca.Function("g", [x, p], [g]))
        return self._solvers["functions"]

    def _derivative_options(self, plugin: str = "ipopt") -> dict:
        """The derivatives assembled from the kept calls, as options of the nlpsol ``plugin``
        (``ipopt`` or ``sqpmethod``; none: CasADi's own)."""
        if self._sx is ca.MX or not any(c.call for c in self._constraints):
            return {}  # an MX graph keeps its calls itself
        if "derivatives" not in self._solvers:
            x, p, f, _, _, _ = self._functions()
            self._solvers["derivatives"] = structured_derivatives(self.name, x, p, f, self._g, self._constraints)
        return self._solvers["derivatives"][plugin]

    def _nlp(self) -> dict:
        """The problem as ``ca.nlpsol`` takes it: the one SX graph, or, with kept calls, the
        constraints assembled from the calls' kernels (compiled with the derivatives)."""
        x, p, f, g, _, _ = self._functions()
        if not self._derivative_options():
            return {"x": x, "p": p, "f": f, "g": g}
        X, P = ca.MX.sym("x", x.shape[0]), ca.MX.sym("p", p.shape[0])
        f_fn, g_fn = ca.Function("f", [x, p], [f]), self._solvers["derivatives"]["g"]
        return {"x": X, "p": P, "f": f_fn(X, P), "g": g_fn(X, P)}

    def _solver(self, solver: str, options: dict, verbose: bool):
        kernels = self._solvers.get("derivatives", {}).get("kernels")
        if kernels is not None and kernels.ready():
            # better libraries compiled in the background since the solvers were built (on the
            # virtual machine or the quick libraries): the derivatives and solvers again, on them
            for name in [k for k in self._solvers if k != "functions"]:
                del self._solvers[name]
        key = (solver, repr(sorted(options.items())), verbose)
        if key not in self._solvers:
            _one_blas_thread()
            nlp = self._nlp()
            if solver == "ipopt":
                if self._status is None:
                    self._status = _IterationStatus(self.name, self.num_vars, self.num_constraints, self._np)
                opts = {"ipopt.print_level": 5 if verbose else 0, "print_time": False, **_NO_LAGRANGIAN_GRADIENT,
                        "ipopt.sb": "yes", "ipopt.tol": 1e-6, "ipopt.constr_viol_tol": CONSTR_VIOL_TOL,
                        "ipopt.max_iter": 3000, "ipopt.mu_strategy": "adaptive",
                        # stop once the objective has stalled at a near-KKT point (10 iterations,
                        # errors below 1e-5, objective change below 1e-8): the constraints are then
                        # polished by Newton projection (dmocc.polish), which IPOPT's steps along
                        # flat objective valleys would take hundreds of iterations to do
                        "ipopt.acceptable_tol": 1e-5, "ipopt.acceptable_constr_viol_tol": 1e-5,
                        "ipopt.acceptable_dual_inf_tol": 1e-5, "ipopt.acceptable_compl_inf_tol": 1e-6,
                        "ipopt.acceptable_obj_change_tol": 1e-8, "ipopt.acceptable_iter": 10,
                        # approximate minimum degree ordering for MUMPS: on the grasping OCP's banded KKT
                        # systems (lateral pinch J2, 60 iterations) IPOPT's linear solves took 2.4-3.0 s
                        # against 4.1-4.7 s with MUMPS' automatic choice (METIS: 2.6 s)
                        "ipopt.mumps_pivot_order": 0, "iteration_callback": self._status}
                opts.update({k if k.startswith(("ipopt.", "print_time", "expand")) else f"ipopt.{k}": v
                             for k, v in options.items()})
                opts.update(self._derivative_options())
                self._solvers[key] = ca.nlpsol(_fn_name(self.name), "ipopt", nlp, opts)
            elif solver == "sqp":
                opts = {"qpsol": "proxqp", "print_time": False, **_NO_LAGRANGIAN_GRADIENT, "print_header": verbose,
                        "print_iteration": verbose, "print_status": verbose, "max_iter": 500,
                        "tol_pr": 1e-10, "tol_du": 1e-8, "error_on_fail": False,
                        "qpsol_options": {"error_on_fail": False, "print_problem": False,
                                          "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 10000}}}
                opts.update(options)
                opts.update(self._derivative_options("sqpmethod"))
                self._solvers[key] = ca.nlpsol(_fn_name(self.name), "sqpmethod", nlp, opts)
            else:
                raise ValueError(f"solver must be 'ipopt' or 'sqp', not {solver!r}")
        return self._solvers[key]

    def prepare(self, solver: str = "ipopt", options: dict | None = None, verbose: bool = False,
                from_duals: bool = False) -> float:
        """Build (and cache) the solver with its exact derivatives, as ``solve`` will use it
        (``from_duals``: with ``initial_duals``); returns the seconds it took."""
        t0 = time.perf_counter()
        self._solver(solver, _with_warm_start(solver, options, from_duals), verbose)
        return time.perf_counter() - t0

    def solve(self, solver: str = "ipopt", options: dict | None = None, initial_guess: np.ndarray | None = None,
              verbose: bool = False, initial_duals: tuple[np.ndarray, np.ndarray] | None = None,
              progress: str | None = None) -> MathematicalProgramResult:
        """Solve from the stored initial guess (or the flat vector ``initial_guess``).

        ``verbose`` prints the solver's own log; ``progress`` (a label, IPOPT only) a live
        status line on stderr instead: iteration, objective, largest constraint violation and
        the time so far (rewritten in place on a terminal, a line every 5 s otherwise).

        ``initial_duals = (lam_x, lam_g)``, the bound and constraint multipliers of an earlier
        result (``result.lam_x, result.lam_g``), start the solver from them too; IPOPT then
        keeps the start where it is (``WARM_START``) instead of pushing it into its bounds
        and estimating new multipliers. From the solution of the same problem it
        stops at once."""
        options = _with_warm_start(solver, options, initial_duals is not None)
        extra = {}
        if initial_duals is not None:
            lam_x, lam_g = (np.asarray(v, float).ravel() for v in initial_duals)
            if lam_x.size != self.num_vars or lam_g.size != self.num_constraints:
                raise ValueError(f"initial_duals have {lam_x.size} bound and {lam_g.size} constraint multipliers; "
                                 f"{self.name} has {self.num_vars} variables and {self.num_constraints} constraints")
            if not (np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_g))):
                raise ValueError("initial_duals have NaN or inf")
            extra = {"lam_x0": lam_x, "lam_g0": lam_g}
        s = self._solver(solver, options, verbose)
        x0 = self._vec(self._vars, "x0") if initial_guess is None else np.asarray(initial_guess, float)
        p = self._vec(self._params, "x0")
        lbx, ubx, lbg, ubg = self._bounds()
        if not np.all(np.isfinite(x0)):
            bad = [b.name for b in self._vars if not np.all(np.isfinite(b.x0))]
            raise ValueError(f"the initial guess has NaN or inf in {bad}")
        t0 = time.perf_counter()
        if self._status is not None:
            self._status.arm(progress if solver == "ipopt" and not verbose else None, lbg, ubg)
        try:
            out = s(x0=np.clip(x0, lbx, ubx), p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **extra)
        finally:
            if self._status is not None:
                self._status.finish()
        elapsed = time.perf_counter() - t0
        stats = s.stats()
        x = np.asarray(out["x"]).ravel()
        status = str(stats.get("return_status", ""))
        success = bool(stats.get("success", False))
        converged = solver == "ipopt" and status in _CONVERGED
        if converged:
            opts = options
            tol = float(opts.get("constr_viol_tol", opts.get("ipopt.constr_viol_tol", CONSTR_VIOL_TOL)))
            # polished to 1e-11 where Newton steps get there (re-simulations of the optimal torques
            # amplify the residuals left), accepted at ``tol``, and no longer tried once below it
            polished = project(x, p, self._jac_g(), lbx, ubx, lbg, ubg, tol=min(tol, 1e-11), enough=tol)
            if polished.steps:
                x = polished.x
                status += f", polished in {polished.steps} Newton step{'s' * (polished.steps > 1)}"
            success = polished.violation <= tol  # constraints and bounds
            if not success:
                status += f"; feasibility polish left a violation of {polished.violation:.1e}"
            elapsed = time.perf_counter() - t0
        result = self.evaluate(x, p, solver=solver, success=success, status=status,
                               iterations=int(stats.get("iter_count", -1)), solve_time=elapsed,
                               lam_g=np.asarray(out["lam_g"]).ravel())
        result.lam_x = np.asarray(out["lam_x"]).ravel()
        # where the time went: the solver's own split (function evaluations ``nlp_*``, total)
        result.timings = {k[len("t_wall_"):]: float(v) for k, v in stats.items() if k.startswith("t_wall_")}
        result.converged = converged
        return result

    def _bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lbx, ubx, lbg, ubg)``: the variables' and the constraints' bounds."""
        lbg = np.concatenate(self._lbg) if self._lbg else np.zeros(0)
        ubg = np.concatenate(self._ubg) if self._ubg else np.zeros(0)
        return self._vec(self._vars, "lb"), self._vec(self._vars, "ub"), lbg, ubg

    def project(self, x: np.ndarray, max_steps: int = 16, tol: float = CONSTR_VIOL_TOL) -> Polish:
        """``x`` (clipped into the variables' bounds) moved towards the constraints by the
        least-norm Newton projection of :func:`dmocc.polish.project`, at the present parameter
        values: the start of a solve that should stay near ``x`` (a coarser grid's solution
        interpolated, ``dmocc.refine``). The result holds the point and its largest violation,
        which may stay above ``tol`` after ``max_steps``."""
        lbx, ubx, lbg, ubg = self._bounds()
        x = np.clip(np.asarray(x, float), lbx, ubx)
        return project(x, self._vec(self._params, "x0"), self._jac_g(), lbx, ubx, lbg, ubg, tol=tol,
                       max_steps=max_steps)

    def _jac_g(self) -> ca.Function:
        """``(x, p) -> (g, dg/dx)``: the assembled Jacobian of kept calls, else CasADi's."""
        if "jac_g" not in self._solvers:
            fn = self._derivative_options().get("jac_g")
            if fn is None:
                x, p, _, g, _, _ = self._functions()
                fn = ca.Function("jac_g", [x, p], [g, ca.jacobian(g, x)])
            self._solvers["jac_g"] = fn
        return self._solvers["jac_g"]

    def evaluate(self, x: np.ndarray, p: np.ndarray | None = None, *, solver: str = "", success: bool = True,
                 status: str = "evaluated", iterations: int = 0, solve_time: float = 0.0,
                 lam_g: np.ndarray | None = None) -> MathematicalProgramResult:
        """A result for the point ``x`` (used after a solve, or to score a given point)."""
        _, _, _, _, terms_fn, g_fn = self._functions()
        p = self._vec(self._params, "x0") if p is None else p
        x = np.asarray(x, float)
        g = np.asarray(g_fn(x, p)).ravel()
        _, _, lbg, ubg = self._bounds()
        viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        viol[~np.isfinite(g)] = np.inf
        groups: dict[str, Violation] = {}
        for c in self._constraints:
            v = viol[c.offset:c.offset + c.size]
            k = int(np.argmax(v))
            prev = groups.get(c.group)
            count = (prev.count if prev else 0) + c.size
            if prev is None or v[k] > prev.amount:
                groups[c.group] = Violation(c.group, float(v[k]), c.label, k, count)
            else:
                groups[c.group] = Violation(prev.group, prev.amount, prev.label, prev.row, count)
        for b in self._vars:
            xb = x[b.offset:b.offset + b.size]
            v = np.maximum(np.maximum(b.lb - xb, xb - b.ub), 0.0)
            if b.size:
                k = int(np.argmax(v))
                groups[f"bounds {b.name}"] = Violation(f"bounds {b.name}", float(v[k]), b.name, k, b.size)
        values = self.unpack(x)
        terms = np.asarray(terms_fn(x, p)).ravel()
        cost_terms = {name: float(t) for name, t in zip(self._costs, terms)}
        symbols, parameters = self._syms(self._vars), self._syms(self._params)

        def evaluator(expr) -> np.ndarray:
            out = np.asarray(ca.Function("value", [symbols, parameters], [expr])(x, p), float)
            return out.item() if out.size == 1 else out.reshape(expr.shape) if expr.shape[1] > 1 else out.ravel()

        return MathematicalProgramResult(success, status, solver, float(sum(cost_terms.values())), iterations,
                                         solve_time, x, np.zeros(0) if lam_g is None else lam_g, values,
                                         cost_terms, list(groups.values()), evaluator=evaluator)

    def initial_guess_vector(self) -> np.ndarray:
        return self._vec(self._vars, "x0")

    def decision_symbols(self) -> ca.SX:
        """All variables as one column, in the order of ``MathematicalProgramResult.x``."""
        return self._syms(self._vars)

    def parameter_symbols(self) -> ca.SX:
        return self._syms(self._params)

    def parameter_values(self) -> np.ndarray:
        return self._vec(self._params, "x0")

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The values of a flat vector by variable name, in their shapes (``pack``'s inverse)."""
        return {b.name: _reshape(np.asarray(x, float)[b.offset:b.offset + b.size], b.sym.shape) for b in self._vars}

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """A flat vector from values by variable name (missing ones from the stored guess)."""
        x = self.initial_guess_vector()
        for b in self._vars:
            if b.name in values:
                try:
                    x[b.offset:b.offset + b.size] = _broadcast(values[b.name], b.sym.shape, b.size)
                except ValueError as err:
                    raise GuessMismatch(f"variable {b.name!r}: {err}") from None
        return x


def _with_warm_start(solver: str, options: dict | None, from_duals: bool) -> dict:
    """The solver options, with IPOPT's ``WARM_START`` under them when it starts from duals."""
    options = dict(options or {})
    return {**WARM_START, **options} if from_duals and solver == "ipopt" else options


def _one_blas_thread() -> None:
    """Set CasADi's bundled OpenBLAS (MUMPS' BLAS) to one thread, unless the user set
    ``OPENBLAS_NUM_THREADS``. The KKT systems of the grasping OCP (about 1500 rows) gain
    little from a second thread on a quiet machine (lateral pinch J4, 202 iterations: 4.3 s
    on one thread, 4.7 s on two), and lose 3x when the other core is busy (tip pinch J3,
    78 iterations beside ``yes > /dev/null``: 1.6 s against 4.9 s), as in a study run two at
    a time. On one thread, two runs of the four chapter 5 studies repeated every iteration
    count."""
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return
    lib = Path(ca.__file__).parent / "libcasadi-tp-openblas.so.0"
    if lib.exists():
        ctypes.CDLL(str(lib)).openblas_set_num_threads(1)


def _fn_name(name: str) -> str:
    """A CasADi-valid function name from a program name."""
    import re

    cleaned = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", name)).strip("_")
    return cleaned if cleaned[:1].isalpha() else f"prog_{cleaned}"


class GuessMismatch(ValueError):
    """An initial guess whose values do not fit the program's variables."""


def _broadcast(value, shape, size) -> np.ndarray:
    arr = np.asarray(value, float)
    if arr.size == 1:
        return np.full(size, float(arr.reshape(-1)[0]))
    rows, cols = (shape[0], 1) if len(shape) == 1 else shape
    if arr.size != size:
        raise ValueError(f"a value of shape {arr.shape} does not fit its shape {tuple(shape)}")
    return arr.reshape(rows, cols).ravel(order="F")  # CasADi is column-major


def _reshape(flat: np.ndarray, shape) -> np.ndarray:
    rows, cols = shape
    out = flat.reshape(cols, rows).T
    return out[:, 0].copy() if cols == 1 else out.copy()

