"""The grasping optimal control problem of a scenario (thesis 4.4, fig. 4.2), assembled from
the parts of :mod:`dmocc.ocp`.

Time grid: nodes ``0..N`` with ``N = N_k + N_m``; reaching intervals ``0..N_k-1`` of
length ``T_k / N_k`` and manipulation intervals of length ``T_m / N_m``; the
contacts close at node ``k = N_k``. Unknowns:

=========  ===============  ===================================================
name       shape            meaning
=========  ===============  ===================================================
theta      (N+1, nu)        joint angles (the hand configuration is
                            ``q_n = Phi(theta_n)``, which equals
                            ``Fd(theta_n - theta_ref, q_ref)``, so the increments
                            are ``u_n+1 = theta_n+1 - theta_n``)
tau        (N+1, nu)        joint torques at the nodes (N m), linear between them
T          (2,)             phase durations ``T_k, T_m`` (s)
q_obj      (N_m, 12)        object configurations at nodes ``k+1..N``
                            (nodes ``0..k`` are fixed by eq. 4.43, and nodes
                            ``k+1..k+S`` too: the support holds it for the
                            ``S = support_steps`` in which the forces build up)
lam        (N_m+1, n_lam)   contact multipliers at nodes ``k..N`` (zero at ``k``:
                            the contacts close at zero force)
rho        (n_c, 3)         contact points on the digits
rho_obj    (n_c, 3)         contact points on the object (eq. 3.18 holds through
                            the closure constraint at node ``k``)
o_obj      (n_c, 3)         soft contacts only: the object-fixed tangent of eq. 3.19
=========  ===============  ===================================================

Beyond the thesis, so that a solution is a motion a hand could make (``dmocc.audit``
checks each from outside the OCP): the joints are damped (the hand description's passive
joint damping, a discrete force in the DEL rows); the hand is at rest at its start, closure,
lift-off and end, reaching and leaving each within ``j^2 ramp_step`` in the j-th step from it
(``dmocc.ocp.task_terms.event_ramps``); every joint and the object turn by at most
``max_step_rotation`` per step and change that by at most ``max_step_acceleration`` from
one step to the next, and that change by at most ``max_step_jerk`` (from rest and into rest); the contacts close at zero force and the
object's support holds it for ``support_steps`` while the forces build up; from the closure
on, each contact digit's normal stays on the object's (``contact alignment``) and every
phalanx stays out of the object (``digit clearance``, at every node, at the closure and at
the start posture); contact points keep ``edge_margin`` from their face's edges; small
smoothing terms on the torque and contact-force rates in every objective.

Lifting the joint angles (instead of eliminating the configurations by the
recursion ``q_n+1 = Fd(u_n+1, q_n)``) keeps the KKT system sparse; the DEL
residuals are the thesis' equations unchanged, divided by the time step so that
they are forces (N, N m) and the tolerance of 1e-9 (``dmocc.program``) means something physical. The
hand's DEL rows, the contact rows and the reaching clearances are node functions
of the joint angles (``dmocc.ocp.node_terms``), kept as calls (``MathematicalProgram.add_constraint(f,
args=...)``): their Hessians are formed once per function, not once per node
(tip pinch: 8.7 s instead of 41.3 s to form them, ``dmocc bench derivatives``), and can be compiled
(``dmocc --compile``).

The objectives J0-J4 (eq. 4.46-4.50) are all in the program, weighted by
parameters, so one built solver serves every objective of a study.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from dmocc.lagrangian import object_mechanics
from dmocc.ocp import joint_variables
from dmocc.ocp.closure import closure_posture, start_posture
from dmocc.ocp.closure_quality import quality_at_closure
from dmocc.ocp.geometry import GraspGeometry
from dmocc.ocp.initial_guess import kinematic_guess
from dmocc.ocp.solve_strategy import solve
from dmocc.ocp.task_terms import final_object_bounds, turn_target
from dmocc.ocp.transcription import transcribe
from dmocc.scenario import Scenario, object_from_spec, orientation_from_spec
from hand_models import load_hand
from hand_models.description import load_description
from hand_models.loading import BUNDLED
from synergies.santello import SynergyMap

# the scenario's [torque_bounds] key of each joint role of the hand description
_BOUND_KEYS = {"base": "forearm", "arm": "forearm", "wrist": "wrist", "thumb": "thumb", "finger": "fingers"}


def joint_torque_bounds(scenario: Scenario, description, joint_names: list[str]) -> np.ndarray:
    """Per joint (N m): the scenario's ``[torque_bounds]`` of the joint's role in the hand
    description, else the description's bound (default the URDF's ``effort``)."""
    out = []
    for name in joint_names:
        given = scenario.torque_bounds.get(_BOUND_KEYS[description.roles[name]])
        out.append(float(given) if given is not None else float(description.torque_bounds[name]))
    return np.array(out)


def hand_source(scenario: Scenario) -> str:
    if scenario.hand in BUNDLED or scenario.hand.startswith("allegro"):
        return scenario.hand
    path = Path(scenario.hand)
    if not path.is_absolute() and scenario.source:
        path = Path(scenario.source).parent / path
    return str(path)


class GraspProblem:
    """The optimal control problem of a scenario, built once (see the module docstring).

    ``solve(objective, initial_guess)`` returns a :class:`dmocc.solution.GraspSolution`
    (it sets the objective's weights, parameters of the program); ``update(scenario)``
    poses the problem for another scenario of the same structure (other friction, masses,
    bounds or task targets) without building it again. ``keep_calls=False`` inlines the
    node functions into one SX graph (the same problem; its derivatives take longer to form).
    """

    def __init__(self, scenario: Scenario, keep_calls: bool = True):
        t0 = time.perf_counter()
        self.keep_calls = keep_calls
        self.scenario = sc = scenario
        self.hand_source = hand_source(sc)
        self.torques = "nodal"  # node values, linear in between (trapezoidal discrete forces)
        self.model = model = load_hand(self.hand_source, mounted=True)
        self.obj = object_from_spec(sc.object)
        self.nk, self.nm = sc.nodes_reaching, sc.nodes_manipulation
        self.N = self.nk + self.nm
        self.nc = len(sc.contacts)
        self.support = sc.support_steps  # 1 to nodes_manipulation - 2 (checked by dmocc.scenario)
        self.rows = 3 if sc.contact_model == "hard" else 4
        self.n_lam = self.rows * self.nc
        self.joint_names = [model.pin_model.names[j] for j in range(1, model.pin_model.njoints)
                            if model.pin_model.joints[j].nv == 1]
        if len(self.joint_names) != model.nu:
            raise ValueError(f"scenario {sc.name}: the grasping OCP needs a hand whose joints have one degree of "
                             "freedom each (a free root is held by a mount, load_hand(mounted=True))")
        if "approach" in sc.task and not model.floating_base:
            raise ValueError(f"scenario {sc.source or sc.name}: [task] approach moves a free root, and {sc.hand!r} "
                             "has a fixed base")
        # what the OCP knows of the hand beyond its URDF: joint roles, couplings, torque bounds
        self.description = load_description(model)
        roles = self.description.roles
        # a contact's role (eq. 4.39) unless the scenario gives it: "thumb" on a body that a
        # joint of the description's thumb group moves
        moved_by = {b.index: model.pin_model.names[b.pin_joint] for b in model.bodies}
        self.contact_roles = [c.role or ("thumb" if roles.get(moved_by[model.body(c.body).index]) == "thumb"
                                         else "finger") for c in sc.contacts]
        self.torque_bounds = joint_torque_bounds(sc, self.description, self.joint_names)
        self.lower = model.pin_model.lowerPositionLimit.copy()
        self.upper = model.pin_model.upperPositionLimit.copy()
        self.arm = np.array([roles[n] in ("base", "arm", "wrist") for n in self.joint_names])
        self.forearm = np.array([roles[n] in ("arm", "base") for n in self.joint_names])  # J2 leaves them out
        # the object's mechanics per unit mass (its mass matrix and weight are linear in the
        # mass, a parameter of the program: ``numbers_by_name``)
        self.obj_mech = object_mechanics(object_from_spec({**sc.object, "mass": 1.0}), model.gravity)
        # where the contacts lie on the digits and the object, and the rows that follow from it
        self.geometry = GraspGeometry(model, self.obj, sc, self.description)
        self.obj_rotation = orientation_from_spec(sc.object)
        self.closure = closure_posture(self)
        self.q_obj_start = self.obj.director_q(self.closure["object_position"], self.obj_rotation)
        self.theta_start = start_posture(self)
        # the torques that hold the start posture against gravity (the hand held still before t = 0)
        self.holding_torque = pin.computeGeneralizedGravity(model.pin_model, model.pin_model.createData(),
                                                            self.theta_start)
        self.torque_scale = self.torque_scale_of_guess()
        self.damping = np.array([self.description.damping[n] if sc.joint_damping else 0.0 for n in self.joint_names])
        # a reach driven by synergies (thesis ch. 6, ``dmocc.ocp.joint_variables``): postural, at the
        # synergy nodes the fingers' joint angles are theta_start + B_z z_n (eq. 6.2-6.3, z_n the
        # amplitudes, summed increments); synergistic actuation, at the actuation nodes the
        # fingers' torques are tau_hold + B_z sigma_n; the last ``hybrid`` reaching nodes independent (eq. 6.9)
        self.synergy_basis, self.synergy_nodes, self.actuation_nodes = None, [], []
        if sc.synergies:
            syn = sc.synergies
            self.synergy_basis = SynergyMap(model, syn["n_z"]).B_z  # (its wrist rows are zero)
            last = self.nk - syn["hybrid"]
            if syn.get("kinematics", "synergies") == "synergies":
                self.synergy_nodes = list(range(1, last + 1))
            if syn.get("actuation", "independent") == "synergies":
                self.actuation_nodes = list(range(0, last + 1))
        transcribe(self)
        self.pose_numbers()
        self.build_time = time.perf_counter() - t0
        self.solver_build_time: dict[str, float] = {}

    def torque_scale_of_guess(self) -> np.ndarray:
        """Per joint: the range of its torque along the default initial guess (the static
        gravity torques of the kinematic grasp motion), at least 1 % of its torque bound
        (N m): the torques this task works with, the scale the audit judges them by."""
        tau = self.default_initial_guess()["tau"]
        return np.maximum(np.ptp(tau, axis=0), 0.01 * self.torque_bounds)

    # ------------------------------------------------------------------ helpers
    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)

    def coupled_pairs(self) -> list[tuple[int, int, float]]:
        """(followed, coupled, ratio) joint indices of the hand description's couplings,
        ``theta[coupled] = ratio theta[followed]`` (the fingers' DIP = 2/3 PIP, eq. 4.44)."""
        return [(self.joint_index(follows), self.joint_index(joint), ratio)
                for joint, follows, ratio in self.description.couplings]

    # ------------------------------------------------------------------ the numbers a study varies
    def numbers_by_name(self) -> dict[str, np.ndarray]:
        """The scenario's numbers that enter the program's expressions, by name: parameters
        of the program (``numbers``), so that one built problem, and one set of compiled
        kernels, serves every value of them (``update``; the kernels' digests do not change).
        The object's mass scales its unit-mass mechanics and the load transfer; the torque
        scale (``torque_scale_of_guess``) follows the torque bounds and the task."""
        sc = self.scenario
        return {"friction": np.array([sc.friction]), "torsional friction": np.array([sc.torsional_friction]),
                "object mass": np.array([self.obj.mass]), "torque scale": np.asarray(self.torque_scale, float),
                "turn": turn_target(self)}

    def pose_numbers(self) -> None:
        """Set the parameters ``numbers`` and the bounds that follow the scenario's numbers:
        torques (``torque_bounds``), phase durations (``duration_bounds``, the guess
        ``duration_initial``), the final object position (``[task]``: lift, move), the object
        on its support (nodes k+1..k+S) and the load transfer (the object's weight)."""
        prog, sc, nm = self.program, self.scenario, self.nm
        prog.set_parameter(self.numbers, np.concatenate(list(self.numbers_by_name().values())))
        joint_variables.set_torque_bounds(self, self.torque_bounds)
        prog.set_bounds(self.vars["T"], sc.duration_bounds[0], sc.duration_bounds[1])
        prog.set_initial_guess(self.vars["T"], sc.duration_initial)
        qo_lo, qo_hi = np.full((nm, 12), -3.0), np.full((nm, 12), 3.0)
        lo_final, hi_final = final_object_bounds(self)
        if np.any(np.asarray(lo_final) > np.asarray(hi_final)) or np.any(np.abs(lo_final) > 3.0):
            raise ValueError(f"scenario {sc.name}: the [task] asks for a final object position outside +-3 m")
        qo_lo[-1, :3], qo_hi[-1, :3] = lo_final, hi_final
        qo_lo[:self.support] = qo_hi[:self.support] = self.q_obj_start  # nodes k+1..k+S: on its support
        prog.set_bounds(self.vars["q_obj"], qo_lo, qo_hi)
        bound = 6.0 * self.obj.mass * np.linalg.norm(self.model.gravity) / self.support**2  # 6 W / S^2
        prog.set_constraint_bounds("load transfer", -bound, bound)

    def update(self, scenario: Scenario) -> None:
        """Pose this built problem for ``scenario``, which differs from the built one in
        the numbers a study varies only (``Scenario.structure``: friction, torsional friction,
        object mass, torque bounds, duration bounds, lift, move and turn targets): the same
        problem as ``GraspProblem(scenario)`` without building or compiling it again."""
        if scenario.structure != self.scenario.structure:
            differ = sorted(set(scenario.structure_items()) ^ set(self.scenario.structure_items()))
            raise ValueError(f"update: scenario {scenario.source or scenario.name} differs from the built "
                             f"{self.scenario.source or self.scenario.name} in more than its numbers: "
                             f"{sorted({key for key, _ in differ})}")
        self.scenario = scenario
        self.obj = self.geometry.obj = object_from_spec(scenario.object)
        self.torque_bounds = joint_torque_bounds(scenario, self.description, self.joint_names)
        self.torque_scale = self.torque_scale_of_guess()
        self.pose_numbers()

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The program's flat vector of named values (:func:`dmocc.ocp.joint_variables.pack`)."""
        return joint_variables.pack(self, values)

    def full_values(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The named values with full joint angles and torques (:func:`dmocc.ocp.joint_variables.full_values`)."""
        return joint_variables.full_values(self, values)

    def default_initial_guess(self) -> dict[str, np.ndarray]:
        """The kinematic guess the solves start from (:func:`dmocc.ocp.initial_guess.kinematic_guess`)."""
        return kinematic_guess(self)

    # ------------------------------------------------------------------ solving
    def solve(self, objective: str = "J0", initial_guess=None, solver: str = "ipopt",
              options: dict | None = None, verbose: bool = False, progress: bool = False, scaling=None):
        """Solve for ``objective`` (a name of ``objective_names``, J0-J4 and any objective
        registered when the problem was built, or a weight vector over them) from the default
        initial guess or a previous :class:`GraspSolution`.

        Each term of the cost is scaled by its value at the start, unless ``scaling`` is a
        solution of the same objective on another grid of this scenario (``dmocc.refine``):
        then its weights are used, so that both grids minimise the same weighted sum
        (:func:`dmocc.ocp.solve_strategy.scaling_of`).

        With IPOPT the settings depend on the start (:mod:`dmocc.ocp.solve_strategy`: ``_FROM_GUESS``,
        ``_FROM_SOLUTION``), and
        a first attempt that fails within 1000 iterations from the default guess or 600 from a
        solution (``_FIRST_MAX_ITER_FROM_GUESS``, ``_FIRST_MAX_ITER``) is repeated once
        from the same start with the start's other settings (``_FROM_GUESS_RETRY``,
        ``_FROM_SOLUTION_RETRY``); the solution's iterations and time count both, its status
        names both. A successful solution of the same objective and scenario is restarted from
        its multipliers first (``_FROM_OPTIMUM``, at most 150 iterations). ``options`` go on
        top of these; a ``max_iter`` among them means a single attempt (the restart, if there
        is one). ``verbose`` prints IPOPT's log, ``progress`` a live status line per attempt on
        stderr (:meth:`MathematicalProgram.solve`).

        A solve sets the program's parameters ``weights`` and ``smoothing`` to this objective's
        scaled weights; they stay set until the next solve (the solution records them in
        ``multipliers``)."""
        return solve(self, objective, initial_guess, solver, options, verbose, progress, scaling)

    def evaluate_objectives(self, x: np.ndarray) -> dict[str, float]:
        """The objectives' values (unweighted; J0 is 1) at a flat variable vector."""
        vals = np.asarray(self.objective_function(x, self.program.parameter_values())).ravel()
        first, *rest = self.objective_names
        return {first: 1.0, **{name: float(v) for name, v in zip(rest, vals)}}

    def quality_at_closure(self, solution) -> dict[str, float]:
        """Grasp quality of a solution at the closure node (:func:`dmocc.ocp.closure_quality.quality_at_closure`)."""
        return quality_at_closure(self, solution)

    def normal_force_bound(self) -> float:
        """The least J3 (eq. 4.49) that any solution can have: a lower bound from the object's
        discrete momentum balance and the friction cones, whatever the trajectory and the
        phase durations.

        Summed over the nodes ``k+S..N`` where the object is free (``S`` support steps), its DEL
        equations telescope (it is at rest between ``k+S-1`` and ``k+S`` and at ``N``) to
        ``sum_n c_n F_n = -m g (N_m - S + 1/2)``, where ``F_n`` is the total contact force on the
        object at node ``n`` and ``c_n`` the impulse weights (1 up to ``N - 1``, 1/2 at ``N``).
        Each contact force in its cone is at most ``sqrt(1 + mu^2) |f_n|`` long, so ``sum_c
        f_nc^2 >= |F_n|^2 / (n_c (1 + mu^2))``, and by Cauchy-Schwarz ``sum_n |F_n|^2 >= (m g
        (N_m - S + 1/2))^2 / sum_n c_n^2`` with ``sum_n c_n^2 = N_m - S + 1/4``. Hence ``J3 >=
        (m g (N_m - S + 1/2))^2 / (2 n_c (1 + mu^2) (N_m - S + 1/4))``: the normal forces of the
        lightest possible lift, all contacts on their cones and the weight shared evenly over
        contacts and nodes (the forces while the support holds the object only add to J3)."""
        weight = self.obj.mass * float(np.linalg.norm(self.model.gravity))
        mu = self.scenario.friction
        free = self.nm - self.support  # N_m - 1 in the derivation above with one support step
        return (weight * (free + 0.5)) ** 2 / (2.0 * self.nc * (1.0 + mu**2) * (free + 0.25))

    def problem_size(self) -> dict:
        """Variables, equality and inequality constraints (as in thesis table 5.1)."""
        lbg = np.concatenate(self.program._lbg)
        ubg = np.concatenate(self.program._ubg)
        eq = int(np.sum(lbg == ubg))
        return {"variables": self.program.num_vars, "equalities": eq,
                "inequalities": int(self.program.num_constraints - eq), "N_k": self.nk, "N_m": self.nm,
                "n_c": self.nc}
