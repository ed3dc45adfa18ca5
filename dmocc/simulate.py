"""Forward dynamics with the variational integrator (thesis 4.3, eq. 4.31-4.33).

``simulate(model, theta0, v0, dt, n_steps, tau)`` marches the DEL equations of
any hand from :func:`hand_models.load_hand`: at each step it solves the
reduced DEL residual (eq. 4.31) for the increment ``u_n+1`` by Newton's method
with the exact Jacobian (CasADi), and ``q_n+1 = Fd(u_n+1, q_n)``. The first
step starts from the prescribed velocity through the discrete Legendre
transform ``p_0 = M P(q_0) nu_0``.

With ``obj``, ``q_obj0`` and ``contacts`` the hand holds an object: the
object's DEL (eq. 4.32, internal constraints solved at every node) and the
closed-loop form (eq. 4.33) with contact multipliers are solved together, so the
object moves with the hand and the multipliers give the contact forces.

With ``damping`` the joints are damped as in the grasping OCP (the discrete force of
:func:`dmocc.lagrangian.damping_velocity`); without it the DEL is the conservative one (energy
and momentum are conserved to round-off, ``tests/test_integrator.py``), whatever the URDF's
``<dynamics damping>``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from dmocc.contacts import Contact, contact_constraints
from dmocc.lagrangian import (damping_velocity, hand_mechanics, internal_constraints, momentum_maps, object_mechanics,
                              rigid_body_null_space)
from dmocc.results import Violation, array_value, largest, read_result, violation_records, write_result


class StepConvergenceError(RuntimeError):
    """Newton's method did not converge at step ``step``; ``trajectory`` holds the steps before it."""

    def __init__(self, step: int, residual: float, trajectory: "Trajectory"):
        super().__init__(f"DEL step {step} did not converge: residual {residual:.3e} after Newton's method; "
                         f"the {step} steps before it are kept in .trajectory (try a smaller dt)")
        self.step, self.residual, self.trajectory = step, residual, trajectory


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated motion (the result protocol of ``dmocc.results``); arrays are time-first.

    ``t`` (N+1); ``q`` director configurations (N+1, nq); ``theta`` Pinocchio
    configurations (N+1, nq_pin); ``nu`` generalised velocities from the
    discrete Legendre transform (N+1, nu); ``tau`` torques per interval (N, nu);
    ``kinetic``, ``potential``, ``energy`` (N+1, J, hand plus object);
    ``linear_momentum``, ``angular_momentum`` (N+1, 3, about the origin, from
    the discrete momenta); ``residual`` (the DEL residual's norm after Newton's method) and
    ``newton_iterations`` per step (N); ``q_obj`` (N+1, 12) and ``lam`` (N, n_lambda:
    multipliers of the contact constraints at nodes 0..N-1) when an object is held.
    A trajectory exists only for steps that converged (else ``StepConvergenceError``), so
    ``success`` is always true; ``iterations`` counts Newton iterations over all steps.
    """

    dt: float
    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    nu: np.ndarray
    tau: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    linear_momentum: np.ndarray
    angular_momentum: np.ndarray
    residual: np.ndarray
    newton_iterations: np.ndarray
    q_obj: np.ndarray | None = None
    lam: np.ndarray | None = None
    contacts: tuple[Contact, ...] = field(default_factory=tuple)
    solve_time: float = 0.0

    ARRAYS = ("t", "q", "theta", "nu", "tau", "kinetic", "potential", "linear_momentum", "angular_momentum",
              "residual", "newton_iterations", "q_obj", "lam")
    success = True

    @property
    def status(self) -> str:
        return f"simulated {self.n_steps} steps of {self.dt:g} s"

    @property
    def iterations(self) -> int:
        return int(np.sum(self.newton_iterations))

    def violations(self) -> list[Violation]:
        """The DEL residual's largest norm over the steps (one group)."""
        if not self.n_steps:
            return []
        n = int(np.argmax(self.residual))
        return [Violation("DEL residual", float(self.residual[n]), f"step {n}", n, self.n_steps)]

    @property
    def max_violation(self) -> float:
        return largest(self.violations())

    @property
    def energy(self) -> np.ndarray:
        return self.kinetic + self.potential

    @property
    def n_steps(self) -> int:
        return len(self.t) - 1

    def value(self, name: str) -> np.ndarray:
        """One of the arrays (``ARRAYS``, or ``energy``) by name."""
        arrays = {k: getattr(self, k) for k in (*self.ARRAYS, "energy") if getattr(self, k) is not None}
        return array_value(arrays, name, "the trajectory")

    def contact_forces(self) -> list[np.ndarray]:
        """Per contact, the force the digit exerts on the object (N, 3) in the world frame
        (hard and soft: the first three multipliers; PwoF: not available here)."""
        out, k = [], 0
        for c in self.contacts:
            if c.kind in ("hard", "soft"):
                out.append(self.lam[:, k:k + 3])
            k += c.rows
        return out

    def save(self, directory: str | Path) -> Path:
        """Write the trajectory to ``directory`` (``dmocc.results.write_result``): the arrays,
        and the contacts as records."""
        meta = {"dt": self.dt, "success": True, "status": self.status, "iterations": self.iterations,
                "solve_time": self.solve_time, "violations": violation_records(self.violations()),
                "contacts": [asdict(c) for c in self.contacts]}
        return write_result(directory, _FORMAT, meta, {k: getattr(self, k) for k in self.ARRAYS
                                                       if getattr(self, k) is not None})

    @classmethod
    def load(cls, directory: str | Path) -> "Trajectory":
        meta, arrays = read_result(directory, _FORMAT, ("dt", "contacts", "solve_time"))
        contacts = tuple(Contact(**{k: tuple(v) if isinstance(v, list) else v for k, v in c.items()})
                         for c in meta["contacts"])
        return cls(float(meta["dt"]), **{k: arrays.get(k) for k in cls.ARRAYS}, contacts=contacts,
                   solve_time=float(meta["solve_time"]))


_FORMAT = "dmocc-trajectory/1"


def _as_tau(tau, n_steps: int, nu: int):
    if tau is None:
        return lambda n, t, theta: np.zeros(nu)
    if callable(tau):
        return lambda n, t, theta: np.asarray(tau(t, theta), float).reshape(nu)
    arr = np.asarray(tau, float)
    if arr.shape == (nu,):
        return lambda n, t, theta: arr
    if arr.shape == (n_steps, nu):
        return lambda n, t, theta: arr[n]
    raise ValueError(f"tau must be None, a callable, shape ({nu},) or ({n_steps}, {nu}); got {arr.shape}")


class _Stepper:
    """The CasADi residual/Jacobian functions of one time step, built once.

    The unknowns are ``x = (u, dq_obj, lam)``: the hand increment, the object's
    configuration increment and the contact multipliers; residuals are written in
    increments (see :mod:`dmocc.lagrangian`)."""

    def __init__(self, model, dt, obj, contacts, force_split, gravity, damping):
        self.model, self.obj, self.contacts = model, obj, tuple(contacts)
        self.hand = hand_mechanics(model, force_split, gravity)
        nq, nu = model.nq, model.nu
        self.n_lam = sum(c.rows for c in self.contacts)
        self.has_obj = obj is not None
        dq_prev, q = ca.SX.sym("dq_prev", nq), ca.SX.sym("q", nq)
        tau_prev, tau = ca.SX.sym("tau_prev", nu), ca.SX.sym("tau", nu)
        nu0 = ca.SX.sym("nu0", nu)
        u = ca.SX.sym("u", nu)
        dq_next = model.Fd_increment(u, q)
        h = ca.DM(dt)
        parts_x = [u]
        u_prev = ca.SX.sym("u_prev", nu)  # the previous joint increment (for the damping)
        D = ca.DM(np.zeros(nu) if damping is None else np.asarray(damping, float))
        zero = ca.DM.zeros(nu)
        r_reg = [self.hand.del_residual_increments(dq_prev, q, dq_next, tau_prev, tau, h, h)
                 - h * D * damping_velocity(-u_prev, zero, u, h, h)]
        # the first half step from the velocity nu0 (the increment before it: nu0 dt)
        r_ini = [self.hand.initial_momentum_residual_increments(q, dq_next, nu0, tau, h)
                 - h / 2 * D * damping_velocity(-h * nu0, zero, u, h, h)]
        dqo_prev, qo, dqo = ca.SX.sym("dqo_prev", 12), ca.SX.sym("qo", 12), ca.SX.sym("dqo", 12)
        nuo0 = ca.SX.sym("nuo0", 6)
        lam = ca.SX.sym("lam", self.n_lam)
        none = ca.SX(0, 1)
        if self.has_obj:
            self.objm = object_mechanics(obj, model.gravity if gravity is None else gravity)
            parts_x.append(dqo)
            r_reg.append(self.objm.del_residual_increments(dqo_prev, qo, dqo, none, none, h, h))
            r_ini.append(self.objm.initial_momentum_residual_increments(qo, dqo, nuo0, none, h))
            r_reg.append(internal_constraints(qo + dqo))
            r_ini.append(internal_constraints(qo + dqo))
            if self.n_lam:
                gc = contact_constraints(model, obj, self.contacts)
                self.g_C = gc
                gq_expr = ca.jacobian(gc(q, qo), q)
                go_expr = ca.jacobian(gc(q, qo), qo)
                hand_force = model.P(q).T @ (gq_expr.T @ lam)
                obj_force = self.objm.P(qo).T @ (go_expr.T @ lam)
                r_reg[0] = r_reg[0] - h * hand_force
                r_reg[1] = r_reg[1] - h * obj_force
                r_ini[0] = r_ini[0] - h / 2 * hand_force
                r_ini[1] = r_ini[1] - h / 2 * obj_force
                parts_x.append(lam)
                r_reg.append(gc(q + dq_next, qo + dqo))
                r_ini.append(gc(q + dq_next, qo + dqo))
                self.Gq = ca.Function("Gq", [q, qo], [gq_expr])
                self.Go = ca.Function("Go", [q, qo], [go_expr])
        x = ca.vertcat(*parts_x)
        rr, ri = ca.vertcat(*r_reg), ca.vertcat(*r_ini)
        self.step = ca.Function("step", [x, dq_prev, q, dqo_prev, qo, tau_prev, tau, u_prev],
                                [rr, ca.jacobian(rr, x), dq_next])
        self.first = ca.Function("first", [x, q, nu0, qo, nuo0, tau],
                                 [ri, ca.jacobian(ri, x), dq_next])
        self.nx = x.shape[0]
        self.maps = momentum_maps(model.nb)
        self.maps_obj = momentum_maps(1)

    def split(self, x):
        nu = self.model.nu
        u = x[:nu]
        dqo = x[nu:nu + 12] if self.has_obj else None
        lam = x[nu + 12:] if self.has_obj else np.zeros(0)
        return u, dqo, lam


def _newton(fun, x0, args, tol, max_iter):
    """Newton's method with the exact Jacobian. Converged when the step is below ``tol``
    (relative to ``1 + |x|``), or when the residual has stopped decreasing (its
    round-off floor) while the step is below ``1e-9`` relative."""
    x = x0.copy()
    prev = None
    for it in range(1, max_iter + 1):
        r, jac, _ = fun(x, *args)
        r = np.asarray(r).ravel()
        norm = float(np.max(np.abs(r)))
        dx = np.linalg.solve(np.asarray(jac), -r)
        small = float(np.max(np.abs(dx))) / (1.0 + float(np.max(np.abs(x))))
        stalled = prev is not None and norm >= 0.5 * prev and small <= 1e-9
        if small > 1e-6:  # far from the solution: backtrack while the residual grows
            step = 1.0
            for _ in range(12):
                trial = np.max(np.abs(np.asarray(fun(x + step * dx, *args)[0])))
                if np.isfinite(trial) and trial < norm:
                    break
                step /= 2
            dx = step * dx
        x = x + dx
        if small <= tol or stalled:
            r, _, q_next = fun(x, *args)
            return x, float(np.max(np.abs(np.asarray(r)))), it, np.asarray(q_next).ravel(), True
        prev = norm
    r, _, dq_next = fun(x, *args)
    return x, float(np.max(np.abs(np.asarray(r)))), max_iter, np.asarray(dq_next).ravel(), False


def _object_twist(stepper, q, nu, qo) -> np.ndarray:
    """Object twist that keeps the contacts closed: G_O P_O nu_O = -G_q P nu."""

    go = np.asarray(stepper.Go(q, qo)) @ np.asarray(rigid_body_null_space(ca.DM(qo)))
    rhs = -np.asarray(stepper.Gq(q, qo)) @ (np.asarray(stepper.model.P(q)) @ nu)
    return np.linalg.lstsq(go, rhs, rcond=None)[0]


@dataclass(frozen=True)
class HeldObject:
    """An object the hand holds from the start: ``body`` (:mod:`hand_models.objects`), its
    director configuration ``q0`` (12), its contacts (:class:`dmocc.contacts.Contact`) and its
    start twist ``v0 = (v_com, omega)`` (default: the one that keeps the contacts closed)."""

    body: object
    q0: np.ndarray
    contacts: tuple = ()
    v0: np.ndarray | None = None


@dataclass(frozen=True)
class PreviousNode:
    """The node before ``theta0``, to start from two nodes instead of a velocity: its
    Pinocchio configuration, the torque of the interval from it to ``theta0`` and the held
    object's configuration there (default: the object's start, at rest)."""

    theta: np.ndarray
    tau: np.ndarray | None = None
    q_obj: np.ndarray | None = None


def simulate(model, theta0, v0, dt: float, n_steps: int, tau=None, *, held: HeldObject | None = None,
             previous: PreviousNode | None = None, damping=None, gravity=None, force_split: str = "symmetric",
             u_guess=None, tol: float = 1e-13, max_iter: int = 25, progress: bool = False) -> Trajectory:
    """Simulate ``n_steps`` steps of size ``dt`` (s) from Pinocchio configuration ``theta0``
    and velocity ``v0``.

    Args:
        tau: joint torques (N m): None (zero), a constant vector, an array
            ``(n_steps, nu)`` (one per interval), or ``tau(t, theta)`` evaluated at
            the start of each interval.
        held: an object held by the hand (:class:`HeldObject`).
        previous: start from two nodes instead of a velocity (:class:`PreviousNode`): the
            first step is then an ordinary DEL step (e.g. to continue an optimal control
            solution from a node in its middle); ``v0`` is ignored.
        force_split: "symmetric" or "left" (see :mod:`dmocc.lagrangian`).
        gravity: gravity vector (default the model's).
        tol: Newton tolerance on the relative step size.
        progress: print a progress line to stderr every few seconds.
        damping: passive joint damping per joint (N m s/rad), e.g. ``GraspProblem.damping`` or
            ``model.pin_model.damping`` (the URDF's); default none.
        u_guess: optional ``(n_steps, nu)`` increments to start Newton's method from at
            each step (default: the previous step's increment); with an object, rows may
            also carry the object increment (12) and the contact multipliers after ``u``. With large steps the
            DEL equations can have several solutions; this selects the one near a
            known trajectory (e.g. to re-simulate an optimal control solution).

    Raises:
        StepConvergenceError: a step did not converge; the trajectory so far is attached.
    """
    theta0 = np.asarray(theta0, float)
    nu_dim = model.nu
    obj, q_obj0, v_obj0, contacts = (held.body, held.q0, held.v0, held.contacts) if held else (None, None, None, ())
    theta_prev, tau_prev, q_obj_prev = (previous.theta, previous.tau, previous.q_obj) if previous else (None,) * 3
    two_node = theta_prev is not None
    if two_node:
        v0 = (model.velocity_from_pinocchio(theta0, pin_difference(model, theta_prev, theta0)) / dt)
    v0 = np.asarray(v0, float)
    if v0.shape != (nu_dim,):
        raise ValueError(f"v0 must have {nu_dim} entries (Pinocchio's velocity), got shape {v0.shape}")
    if not np.all(np.isfinite(theta0)) or not np.all(np.isfinite(v0)):
        raise ValueError("theta0 and v0 must be finite (NaN or inf found)")
    stepper = _Stepper(model, dt, obj, contacts, force_split, gravity, damping)
    tau_of = _as_tau(tau, n_steps, nu_dim)
    grav = model.gravity if gravity is None else np.asarray(gravity, float)

    q = np.empty((n_steps + 1, model.nq))
    theta = np.empty((n_steps + 1, theta0.size))
    nus = np.zeros((n_steps + 1, nu_dim))
    taus = np.zeros((n_steps, nu_dim))
    res = np.zeros(n_steps)
    its = np.zeros(n_steps, int)
    q[0], theta[0] = model.director_q(theta0), theta0
    nus[0] = model.velocity_from_pinocchio(theta0, v0)
    qo = np.zeros((n_steps + 1, 12)) if obj is not None else None
    lam = np.zeros((n_steps, stepper.n_lam)) if obj is not None else None
    nuo0 = np.zeros(6)
    if obj is not None:
        qo[0] = np.asarray(q_obj0, float)
        if stepper.n_lam:
            g0 = np.asarray(stepper.g_C(q[0], qo[0])).ravel()
            if np.max(np.abs(g0)) > 1e-9:
                k = int(np.argmax(np.abs(g0)))
                raise ValueError(f"contact constraint row {k} is violated by {g0[k]:.3e} at the start: "
                                 "the contacts must be closed in the initial configuration")
            nuo0 = _object_twist(stepper, q[0], nus[0], qo[0]) if v_obj0 is None else np.asarray(v_obj0, float)
        elif v_obj0 is not None:
            nuo0 = np.asarray(v_obj0, float)

    x = np.zeros(stepper.nx)
    x[:nu_dim] = dt * nus[0]
    dq = np.zeros((n_steps + 1, model.nq))  # dq[n] = q[n] - q[n-1]
    dqo = np.zeros((n_steps + 1, 12))
    zero12 = np.zeros(12)
    if two_node:
        dq[0] = q[0] - model.director_q(np.asarray(theta_prev, float))
        x[:nu_dim] = pin_difference(model, theta_prev, theta0)
        if obj is not None:
            dqo[0] = qo[0] - np.asarray(q_obj_prev if q_obj_prev is not None else qo[0], float)
            x[nu_dim:nu_dim + 12] = dqo[0]
        tau_before = np.zeros(nu_dim) if tau_prev is None else np.asarray(tau_prev, float)
    u_prev = x[:nu_dim].copy()  # the increment before the first step
    t_start = last_print = time.monotonic()
    done = 0
    try:
        for n in range(n_steps):
            taus[n] = tau_of(n, n * dt, theta[n])
            qo_n = qo[n] if obj is not None else zero12
            if u_guess is not None:
                row = np.asarray(u_guess, float)[n]
                x[:row.size] = row
            if n == 0 and not two_node:
                args = (q[0], nus[0], qo_n, nuo0, taus[0])
                x, r, it, dq_next, ok = _newton(stepper.first, x, args, tol, max_iter)
            else:
                before = taus[n - 1] if n > 0 else tau_before
                args = (dq[n], q[n], dqo[n], qo_n, before, taus[n], u_prev)
                x, r, it, dq_next, ok = _newton(stepper.step, x, args, tol, max_iter)
            res[n], its[n] = r, it
            if not ok or not np.all(np.isfinite(x)):
                raise _Stop(n, r)
            u, dqo_next, lam_n = stepper.split(x)
            u_prev = np.asarray(u, float).copy()
            dq[n + 1] = dq_next
            q[n + 1] = q[n] + dq_next
            theta[n + 1] = model.integrate(theta[n], u)
            if obj is not None:
                dqo[n + 1] = dqo_next
                qo[n + 1] = qo[n] + dqo_next
                lam[n] = lam_n
            done = n + 1
            if progress and time.monotonic() - last_print > 2.0:
                last_print = time.monotonic()
                print(f"  simulate: step {n + 1}/{n_steps}, t = {(n + 1) * dt:.4f} s", file=sys.stderr)
    except _Stop as stop:
        traj = _finish(stepper, model, dt, q, dq, dqo, theta, nus, taus, res, its, qo, lam, done, grav,
                       time.monotonic() - t_start)
        raise StepConvergenceError(stop.step, stop.residual, traj) from None
    return _finish(stepper, model, dt, q, dq, dqo, theta, nus, taus, res, its, qo, lam, done, grav,
                   time.monotonic() - t_start)


def pin_difference(model, theta_a, theta_b) -> np.ndarray:
    """Pinocchio's ``difference`` (tangent vector from ``theta_a`` to ``theta_b``)."""
    import pinocchio as pin

    return pin.difference(model.pin_model, np.asarray(theta_a, float), np.asarray(theta_b, float))


class _Stop(Exception):
    def __init__(self, step, residual):
        self.step, self.residual = step, residual


def _finish(stepper, model, dt, q, dq, dqo, theta, nus, taus, res, its, qo, lam, done, grav, elapsed) -> Trajectory:
    """Velocities, energies and momenta of the first ``done`` steps."""
    n = done
    q, theta, nus, taus = q[:n + 1], theta[:n + 1], nus[:n + 1].copy(), taus[:n]
    qo = qo[:n + 1] if qo is not None else None
    lam = lam[:n] if lam is not None else None
    kin, pot = np.zeros(n + 1), np.zeros(n + 1)
    lin, ang = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    M = model.M
    masses = np.array([b.mass for b in model.bodies])
    obj = stepper.obj

    nuo = np.zeros(6)
    for k in range(n + 1):
        P = np.asarray(model.P(q[k]))
        if k == 0:
            p = M @ (P @ nus[0])
        else:
            p = np.asarray(stepper.hand.momentum_increments(dq[k], q[k], taus[k - 1], dt)).ravel()
            if lam is not None and stepper.n_lam:
                lk = lam[min(k, n - 1)]
                p -= dt / 2 * np.asarray(stepper.Gq(q[k], qo[k])).T @ lk
            nus[k] = np.linalg.solve(P.T @ M @ P, P.T @ p)
        kin[k] = 0.5 * nus[k] @ (P.T @ M @ P) @ nus[k]
        phis = q[k].reshape(-1, 12)[:, :3]
        pot[k] = -float(masses @ (phis @ grav))
        l_k, a_k = stepper.maps(q[k], p)
        lin[k], ang[k] = np.asarray(l_k).ravel(), np.asarray(a_k).ravel()
        if obj is not None:
            Po = np.asarray(rigid_body_null_space(ca.DM(qo[k])))
            if k == 0:
                nuo = _object_twist(stepper, q[0], nus[0], qo[0]) if stepper.n_lam else nuo
                po = obj.M @ (Po @ nuo)
            else:
                po = np.asarray(stepper.objm.momentum_increments(dqo[k], qo[k], np.zeros(0), dt)).ravel()
                if stepper.n_lam:
                    po -= dt / 2 * np.asarray(stepper.Go(q[k], qo[k])).T @ lam[min(k, n - 1)]
                nuo = np.linalg.solve(Po.T @ obj.M @ Po, Po.T @ po)
            kin[k] += 0.5 * nuo @ (Po.T @ obj.M @ Po) @ nuo
            pot[k] -= obj.mass * float(qo[k][:3] @ grav)
            l_o, a_o = stepper.maps_obj(qo[k], po)
            lin[k] += np.asarray(l_o).ravel()
            ang[k] += np.asarray(a_o).ravel()
    return Trajectory(dt, dt * np.arange(n + 1), q, theta, nus, taus, kin, pot, lin, ang, res[:n], its[:n],
                      qo, lam, stepper.contacts, elapsed)
