"""Grasp scenarios: one data file per task (thesis chapter 5).

A scenario file (``dmocc/scenarios/*.toml``) holds every number of a grasping
problem with a one-line reason for each value the thesis does not give: the
hand model, the object (shape, size, mass, where it is), the contacts (which
digit, which area of it, which object face), the time grid, bounds, friction,
the path constraints of thesis 4.4.2 and the task (lift, turn, move).
``load(name_or_path)`` returns a :class:`Scenario`; ``GraspProblem(scenario)``
builds the optimal control problem (:class:`dmocc.ocp.problem.GraspProblem`).
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dmocc.schema import SchemaError, validate_scenario
from hand_models.objects import Box, Cylinder, Sphere
from hand_models.schema import read_toml

SCENARIO_DIR = Path(__file__).parent / "scenarios"
# The per-step bounds below are for the default grid, 30 + 30 nodes: steps of 16.7 ms at the
# thesis' longest phases (0.5 s). On 2026-12-18 the grid had 20 + 20 nodes (25 ms) and the
# bounds were 9 deg, 3 deg, 1 deg, 6 support steps, 0.5 mm over 3 landing steps: the same
# velocities, accelerations, jerks and times (``THESIS_GRID_STEPS`` keeps them for the thesis
# grid). With the hand's joint damping the 20-node grid could not resolve the damping torques
# (audit RNEA max 0.13-0.21 of a torque range; 0.07-0.09 at 30 + 30, docs/2026-12-18-physical-audit.md).
#
# deg: the largest rotation of a joint or the object in one time step unless a scenario says
# otherwise (``max_step_rotation``); dmocc.audit's limit is 10 deg
MAX_STEP_ROTATION = 6.0
# deg per step: the largest change of a joint's (or the object's) rotation per step from one
# step to the next (``max_step_acceleration``): a velocity change is spread over several steps,
# so the grid resolves the accelerations too (at the closure node without it, the digits'
# joints went from -1 to +9 deg per step in one step)
MAX_STEP_ACCELERATION = 3.0 * (2.0 / 3.0) ** 2
# deg per step: the largest change of a joint's acceleration per step (``max_step_jerk``,
# third differences)
MAX_STEP_JERK = 1.0 * (2.0 / 3.0) ** 3
# manipulation steps the object stays on its support while the contact forces build up
# (``support_steps``): 9 steps, 0.15 s at the default grid's longest steps. Grip and load forces
# rise before the object lifts off (the loading phase of a precision grip, Johansson & Westling,
# Exp Brain Res 56, 1984); with one step the forces jumped from zero to the lift in two steps,
# and the thumb's acceleration with them (RNEA 30 % off at the closure node); with 0.1 s the
# forearm's torque still kinked at lift-off in the box grasps (oscillation 0.10-0.16 of its range)
SUPPORT_STEPS = 9
# m per step: how far a contact point may move in the last reaching step (twice that in the
# one before, and so on over ``landing_steps``: ``landing_step``). The contacts close at zero
# force and the support holds the object still, so a contact point that arrived at speed
# stopped within one step: the thumb's joints then decelerated in one step (RNEA 12 % off at the
# closure node). 0.22 mm at the default 16.7 ms steps: 1.3 cm/s onto the object (assumed)
LANDING_STEP = 0.5e-3 * (2.0 / 3.0) ** 2
LANDING_STEPS = 4
# The hand at rest at its events (``dmocc.ocp.task_terms.event_ramps``): over RAMP_STEPS
# steps after the start and the lift-off and before the closure and the end, the j-th step from
# the event turns every joint by at most j^2 RAMP_STEP deg (0.32 deg, 0.33 rad/s, in the fourth)
# and moves the object by at most j^2 LIFT_OFF_STEP m at the lift-off (0.8 mm, 5 cm/s, in the
# fourth); assumed, the smallest that removed the velocity kinks at the events (RNEA max
# 0.13-0.21 of a torque range there without them). The j^2 are the integrals over the steps of
# a speed bound that grows smoothly from the event (``dmocc.ocp.task_terms.ramp``); ``ramp_substeps``
# (default 1) integrates it over that many steps per default step (``dmocc refine``). Measured
# against it (2026-12-19): with a speed bound growing as t^2 from rest (each step 1/3, 7/3, 19/3,
# 37/3 times ramp_step) the start's torque was 0.100-0.109 of a thumb or wrist torque range off
# the RNEA at t = h / 2 in 1-3 of the 20 chapter-5 solves (ramp_step 0.02 and 0.06 deg; 0.082 at
# most with these ramps)
RAMP_STEPS = 4
RAMP_STEP = 0.02
LIFT_OFF_STEP = 0.05e-3
# Two parts of the torque smoothing (``dmocc.ocp.transcription``), weights per step, measured with joint
# damping at 30 + 30 nodes (the palmar pinch's J0 and J2): the torques' second differences
# weighted CURVATURE_WEIGHT times their rate (without: torque oscillation 0.12-0.13 of the
# forearm's range, RNEA max 0.13; weight 10: 0.09 and 0.09; 100: 0.07 and 0.07), and the start
# torque's distance from gravity's weighted START_WEIGHT times one step of the rate (weight 1:
# RNEA errors of 0.37-0.77 of a range at t = h/2 in the tip pinch; as a hard equality IPOPT
# stalled). Per step, they tend to zero and to a constraint on finer grids: ``dmocc refine``
# rescales them (f^2 and 1 / f) so that every level poses the same continuous problem
CURVATURE_WEIGHT = 100.0
START_WEIGHT = 100.0
# the thesis grid (``--grid thesis``) is the thesis' formulation for comparison with its tables:
# the per-step bounds of the 20-node grid under which it was measured (2026-12-17), no event
# ramps and the thesis' undamped hand. The tip pinch's J0 there ends locally infeasible
# (3514 iterations without the damping, 1953 with it; at commit e88abd3, before the damping, too)
THESIS_GRID_STEPS = {"max_step_rotation": 9.0, "max_step_acceleration": 3.0, "max_step_jerk": 1.0,
                     "support_steps": 6, "landing_step": 0.5e-3, "landing_steps": 3, "ramp_steps": 0,
                     "joint_damping": False}
# m: contact points on a box face or a cylinder's side keep this far from its edges
# (``edge_margin``), so that the face's normal is the contact's and a digit's pad does not hang
# over an edge (assumed). 3 mm left no posture of the palmar pinch whose middle phalanx (1 mm
# thicker than the distal one) clears the 24 mm cube
EDGE_MARGIN = 0.002


# the keys (dotted, as in a study's [grid] and [random] tables) whose values a built problem
# takes as parameters or bounds: changing them poses the same program (GraspProblem.update)
STUDY_NUMBERS = ("description", "friction", "torsional_friction", "object.mass", "torque_bounds.",
                 "duration_bounds", "duration_initial", "task.lift", "task.move", "task.move_tolerance",
                 "task.turn", "task.turn_axis", "task.turn_tolerance")


@dataclass(frozen=True)
class ContactSpec:
    """A contact: hand body, the allowed area on the digit (director coefficients,
    ``lower <= rho <= upper``, eq. 3.32) and the object face."""

    body: str
    rho_lower: tuple[float, float, float]
    rho_upper: tuple[float, float, float]
    face: str | None = None
    role: str | None = None  # "thumb" or "finger" (eq. 4.39); None: "thumb" on the hand's thumb digit
    digit_face: str | None = None  # the face of a box link that touches (a palm), in the box's frame


@dataclass(frozen=True)
class Scenario:
    """Every parameter of one grasping task. ``source`` is the file it came from."""

    name: str
    description: str
    hand: str
    contact_model: str
    friction: float
    torsional_friction: float
    nodes_reaching: int
    nodes_manipulation: int
    duration_bounds: tuple[float, float]
    duration_initial: float
    object: dict
    contacts: tuple[ContactSpec, ...]
    start: dict
    task: dict
    torque_bounds: dict
    max_step_rotation: float = MAX_STEP_ROTATION
    max_step_acceleration: float = MAX_STEP_ACCELERATION
    max_step_jerk: float = MAX_STEP_JERK
    support_steps: int = SUPPORT_STEPS
    landing_step: float = LANDING_STEP
    landing_steps: int = LANDING_STEPS  # reaching steps before closure over which the contact points decelerate
    ramp_steps: int = RAMP_STEPS
    ramp_step: float = RAMP_STEP
    ramp_substeps: int = 1
    lift_off_step: float = LIFT_OFF_STEP
    curvature_weight: float = CURVATURE_WEIGHT
    start_weight: float = START_WEIGHT
    joint_damping: bool = True  # the hand description's passive joint damping; False: none (the thesis' hand)
    edge_margin: float = EDGE_MARGIN
    thesis_nodes: tuple[int, int] | None = None
    synergies: dict | None = None  # {"n_z", "hybrid", "kinematics", "actuation"}: the reach driven by synergies
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def digest(self) -> str:
        """A short hash of the scenario's content (recorded with every result)."""
        return hashlib.sha256(repr(sorted(_flatten(self.raw))).encode()).hexdigest()[:12]

    def structure_items(self) -> list[tuple[str, str]]:
        """The scenario's flattened keys and values, with the numbers a built problem takes
        as parameters or bounds (``STUDY_NUMBERS``) left out by value (their presence stays):
        scenarios with the same items are posed by one built problem
        (``GraspProblem.update``)."""
        def number(key: str) -> bool:
            return key in STUDY_NUMBERS or any(key.startswith(p) for p in STUDY_NUMBERS if p.endswith("."))

        return sorted((key, "<number>" if number(key) else value) for key, value in _flatten(self.raw))

    @property
    def structure(self) -> str:
        """A short hash of ``structure_items``: equal for the cases of a study that vary
        only friction, masses, torque and duration bounds and task targets."""
        return hashlib.sha256(repr(self.structure_items()).encode()).hexdigest()[:12]

    def with_grid(self, grid: str) -> "Scenario":
        """The same task on the scenario's default grid (``"resolved"``) or with the node
        counts of thesis table 5.1 (``"thesis"``, the file's ``thesis_nodes``)."""
        if grid == "resolved":
            return self
        if grid != "thesis":
            raise ValueError(f"grid must be 'resolved' or 'thesis', not {grid!r}")
        if self.thesis_nodes is None:
            raise ValueError(f"scenario {self.source or self.name}: no 'thesis_nodes' for --grid thesis")
        n_k, n_m = self.thesis_nodes
        return with_values(self, {**THESIS_GRID_STEPS, "nodes_reaching": n_k, "nodes_manipulation": n_m})

    def with_hand(self, hand: str) -> "Scenario":
        """The same task with another hand model: a bundled name, or a URDF path relative to
        the current folder (a path inside a scenario file is relative to that file)."""
        path = Path(hand)
        if path.suffix:
            if not path.is_file():
                raise FileNotFoundError(f"hand {hand!r}: no such URDF file (looked at {path.resolve()})")
            hand = str(path.resolve())
        return with_values(self, {"hand": hand})


def _flatten(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for i, item in enumerate(v):
                yield from _flatten(item, f"{prefix}{k}[{i}].")
        else:
            yield f"{prefix}{k}", repr(v)


def available() -> list[str]:
    """Names of the bundled scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load(name_or_path: str | Path) -> Scenario:
    """Load a bundled scenario by name (``tip_pinch_hard``, ...) or a scenario file (a path,
    relative to the current folder); the file is checked against :mod:`dmocc.schema`."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no scenario {str(name_or_path)!r}; bundled scenarios: {available()}")
    return _from_dict(read_toml(path, "scenario"), str(path))


def with_values(scenario: Scenario, values: dict) -> Scenario:
    """``scenario`` with some keys changed (dotted for tables: ``{"task.lift": 0.03}``), checked
    again; the source stays the scenario's file."""
    raw = copy.deepcopy(scenario.raw)
    for dotted, value in values.items():
        keys = dotted.split(".")
        node = raw
        for k in keys[:-1]:
            if not isinstance(node.get(k, {}), dict):
                raise SchemaError(f"scenario {scenario.source}: {dotted}: '{k}' is not a table")
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return _from_dict(raw, scenario.source)


def _from_dict(raw: dict, source: str) -> Scenario:
    v = validate_scenario(raw, source)
    contacts = tuple(ContactSpec(c.body, tuple(c.rho_lower), tuple(c.rho_upper), c.face,
                                 c.role, c.digit_face)
                     for c in v.contacts)

    def given(key, default):
        value = getattr(v, key)
        return default if value is None else value

    support, landing = given("support_steps", SUPPORT_STEPS), given("landing_steps", LANDING_STEPS)
    ramps = given("ramp_steps", RAMP_STEPS)

    def default(key):
        return "" if getattr(v, key) is not None else " (the default)"

    if support > v.nodes_manipulation - 2:
        raise SchemaError(f"scenario {source}: support_steps = {support}{default('support_steps')}"
                          f": must be at most nodes_manipulation - 2 = {v.nodes_manipulation - 2}")
    if landing >= v.nodes_reaching:
        raise SchemaError(f"scenario {source}: landing_steps = {landing}{default('landing_steps')}"
                          f": must be below nodes_reaching = {v.nodes_reaching}")
    if 2 * ramps > v.nodes_reaching or support + 2 * ramps > v.nodes_manipulation:
        raise SchemaError(f"scenario {source}: ramp_steps = {ramps}{default('ramp_steps')}: the ramps after the "
                          f"start and before the closure need 2 x {ramps} <= nodes_reaching = {v.nodes_reaching}, and "
                          f"the support, the ramps after the lift-off and before the end support_steps + 2 x "
                          f"{ramps} <= nodes_manipulation = {v.nodes_manipulation}")
    return Scenario(
        name=v.name or Path(source).stem,
        description=v.description,
        hand=v.hand,
        contact_model=v.contact_model,
        friction=float(v.friction),
        torsional_friction=float(v.torsional_friction),
        nodes_reaching=v.nodes_reaching,
        nodes_manipulation=v.nodes_manipulation,
        duration_bounds=tuple(v.duration_bounds),
        duration_initial=float(v.duration_initial),
        object=dict(raw["object"]),
        contacts=contacts,
        start=dict(v.start),
        task=dict(raw.get("task", {})),
        torque_bounds=v.torque_bounds.model_dump(),
        max_step_rotation=float(given("max_step_rotation", MAX_STEP_ROTATION)),
        max_step_acceleration=float(given("max_step_acceleration", MAX_STEP_ACCELERATION)),
        max_step_jerk=float(given("max_step_jerk", MAX_STEP_JERK)),
        support_steps=support,
        landing_step=float(given("landing_step", LANDING_STEP)),
        landing_steps=landing,
        ramp_steps=ramps,
        ramp_step=float(given("ramp_step", RAMP_STEP)),
        ramp_substeps=given("ramp_substeps", 1),
        lift_off_step=float(given("lift_off_step", LIFT_OFF_STEP)),
        curvature_weight=float(given("curvature_weight", CURVATURE_WEIGHT)),
        start_weight=float(given("start_weight", START_WEIGHT)),
        joint_damping=bool(given("joint_damping", True)),
        edge_margin=float(given("edge_margin", EDGE_MARGIN)),
        thesis_nodes=tuple(v.thesis_nodes) if v.thesis_nodes else None,
        synergies=v.synergies.model_dump() if v.synergies is not None else None,
        source=source,
        raw=raw,
    )


def object_from_spec(spec: dict):
    """The :mod:`hand_models.objects` object of a scenario's ``[object]`` table."""

    shape = spec["shape"]
    if shape == "box":
        return Box(tuple(spec["half_extents"]), float(spec["mass"]))
    if shape == "cylinder":
        return Cylinder(float(spec["radius"]), float(spec["half_length"]), float(spec["mass"]))
    return Sphere(float(spec["radius"]), float(spec["mass"]))


def orientation_from_spec(spec: dict) -> np.ndarray:
    """Object orientation (directors as columns) from ``d1`` and ``d3`` in the file."""
    d3 = np.asarray(spec.get("d3", [0.0, 0.0, 1.0]), float)
    d1 = np.asarray(spec.get("d1", [1.0, 0.0, 0.0]), float)
    d3 /= np.linalg.norm(d3)
    d1 = d1 - (d1 @ d3) * d3
    d1 /= np.linalg.norm(d1)
    return np.column_stack([d1, np.cross(d3, d1), d3])
