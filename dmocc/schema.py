"""Typed schemas of the scenario and study files, checked before anything is built.

A scenario file (``dmocc/scenarios/*.toml``) and a study file (``dmocc/studies/*.toml``)
are validated with pydantic models that forbid unknown keys, check types (a number is a
TOML number, not a string or a boolean), finiteness, physical ranges (masses and sizes
> 0, friction >= 0, node counts >= 2, ordered bounds) and the rules that tie keys together
(a box has ``half_extents``, a contact's lower corner is below its upper one, a soft contact
has torsional friction). Every failure is a :class:`SchemaError` (a ``ValueError``) whose
lines name the file, the key and the value, and for an unknown key the closest valid one::

    scenario my_pinch.toml: unknown key 'task.lfit' (did you mean 'task.lift'?)
    scenario my_pinch.toml: object.mass = -0.01: must be > 0

``validate_scenario(raw, source)`` and ``validate_study(raw, source)`` check parsed TOML;
``dmocc validate FILE`` runs them on a file without solving. A study's ``[grid]`` and
``[random]`` keys are checked against the scenario schema with each of their values (the
bounds of a draw) applied to each base scenario, before any task runs. The hand
parameter files have theirs in :mod:`hand_models.schema`, whose messages these share.

Units as in the files: SI, angles in degrees where the key says so (``*_angle``, ``turn``,
``max_step_*``, ``start`` and ``arm_posture``).
"""

from __future__ import annotations

import contextlib
from typing import Annotated, Literal, Union

from pydantic import Field, ValidationError, model_validator

from dmocc.ocp.objectives import THESIS
from hand_models.objects import BOX_FACES
from hand_models.schema import (Finite, HandDescriptionFile, HandParameters, Name, NonNegative, Positive, SchemaError,
                                Table as _Table, ThumbModelsFile, Vector3, reference, schema_errors)

Angle = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=180)]  # deg
NodeCount = Annotated[int, Field(strict=True, ge=2)]
OBJECTIVE_NAMES = THESIS  # study files name the thesis' objectives (dmocc.ocp.objectives)


def _nonzero(v: list[float] | None, key: str) -> None:
    if v is not None and not any(abs(x) > 0 for x in v):
        raise ValueError(f"{key} must not be the zero vector")


class TorqueBounds(_Table):
    """``[torque_bounds]``: N m per joint role of the hand description (``forearm`` for its
    base and arm joints, ``wrist``, ``thumb``, ``fingers``); a role not given keeps the
    description's bound (default: the URDF's ``effort``)."""

    forearm: Positive | None = None
    wrist: Positive | None = None
    thumb: Positive | None = None
    fingers: Positive | None = None


class ObjectSpec(_Table):
    """``[object]``: shape, size (m), mass (kg), placement and orientation (directors)."""

    shape: Literal["box", "cylinder", "sphere"]
    mass: Positive
    half_extents: Annotated[list[Positive], Field(min_length=3, max_length=3)] | None = None
    radius: Positive | None = None
    half_length: Positive | None = None
    position: Union[Literal["auto"], Vector3] = "auto"
    d1: Vector3 | None = None
    d3: Vector3 | None = None

    @model_validator(mode="after")
    def _size_of_the_shape(self):
        needs = {"box": {"half_extents"}, "cylinder": {"radius", "half_length"}, "sphere": {"radius"}}[self.shape]
        sizes = {"half_extents", "radius", "half_length"}
        given = {k for k in sizes if getattr(self, k) is not None}
        if needs - given:
            raise ValueError(f"a {self.shape} needs {', '.join(sorted(needs - given))}")
        if given - needs:
            raise ValueError(f"a {self.shape} has no {', '.join(sorted(given - needs))}")
        _nonzero(self.d1, "d1")
        _nonzero(self.d3, "d3")
        return self


class ContactSpecModel(_Table):
    """``[[contacts]]``: the digit body, its allowed area (director coefficients, eq. 3.32),
    the object face, the digit's role (eq. 4.39) and, on a link that touches with a box (a
    palm), the box's face in its own frame."""

    body: Name
    rho_lower: Vector3
    rho_upper: Vector3
    face: str | None = None
    role: Literal["thumb", "finger"] | None = None
    digit_face: Literal["+x", "-x", "+y", "-y", "+z", "-z"] | None = None  # a box link's face (the palm)

    @model_validator(mode="after")
    def _ordered(self):
        bad = [i for i in range(3) if self.rho_lower[i] > self.rho_upper[i]]
        if bad:
            raise ValueError(f"rho_lower {self.rho_lower} exceeds rho_upper {self.rho_upper} in component(s) {bad}")
        return self


class TaskSpec(_Table):
    """``[task]``: what the manipulation does and the path constraints of thesis 4.4.2."""

    lift: NonNegative | None = None  # m above the start
    move: Vector3 | None = None  # m, displacement of the object's centre
    move_tolerance: Positive | None = None  # m
    turn: Finite | None = None  # deg about turn_axis
    turn_axis: Vector3 | None = None
    turn_director: Literal[1, 2, 3] | None = None
    turn_tolerance: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=180)] | None = None
    normal_angle: Angle | None = None  # deg, eq. 4.39
    tangential_angle: Angle | None = None  # deg, eq. 4.40
    contact_height: Positive | None = None  # m, eq. 4.41
    arm_posture: dict[str, Finite] | None = None  # deg per joint at closure
    approach: Vector3 | None = None  # m: a free root starts this far from its closure position (reach to grasp)

    @model_validator(mode="after")
    def _turn_needs_an_axis(self):
        if self.turn is not None and self.turn_axis is None:
            raise ValueError("turn needs turn_axis")
        _nonzero(self.turn_axis, "turn_axis")
        return self


class SynergiesSpec(_Table):
    """``[synergies]``: the reach driven by the first ``n_z`` of Santello's synergies (thesis
    ch. 6): with ``kinematics = "synergies"`` the fingers' joint angles follow them from the
    start posture (postural synergies, eq. 6.2-6.3); with ``actuation = "synergies"`` the
    fingers' torques are ``tau_hold + B_z sigma`` of ``n_z`` synergy torques about the torques
    that hold the start posture (synergistic actuation, [GBPM11]); the last ``hybrid`` reaching nodes before closure are independent (eq. 6.9)."""

    n_z: Annotated[int, Field(strict=True, ge=1, le=15)]
    hybrid: Annotated[int, Field(strict=True, ge=0)] = 0
    kinematics: Literal["synergies", "independent"] = "synergies"
    actuation: Literal["independent", "synergies"] = "independent"

    @model_validator(mode="after")
    def _something_follows_the_synergies(self):
        if self.kinematics == "independent" and self.actuation == "independent":
            raise ValueError("kinematics and actuation are both 'independent': then nothing follows the synergies "
                             "(leave [synergies] out for the independent OCP)")
        return self


class ScenarioFile(_Table):
    """One grasping task (``dmocc/scenarios/*.toml``)."""

    name: Name | None = None
    description: str = ""
    hand: Name
    contact_model: Literal["hard", "soft"]
    friction: NonNegative
    torsional_friction: NonNegative = 0.0
    nodes_reaching: NodeCount
    nodes_manipulation: NodeCount
    thesis_nodes: Annotated[list[NodeCount], Field(min_length=2, max_length=2)] | None = None
    duration_bounds: Annotated[list[Positive], Field(min_length=2, max_length=2)] = [0.01, 0.5]
    duration_initial: Positive = 0.1
    torque_bounds: TorqueBounds = TorqueBounds()
    object: ObjectSpec
    contacts: Annotated[list[ContactSpecModel], Field(min_length=1)]
    start: dict[str, Finite] = {}
    task: TaskSpec = TaskSpec()
    max_step_rotation: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=180)] | None = None
    max_step_acceleration: Positive | None = None
    max_step_jerk: Positive | None = None
    support_steps: Annotated[int, Field(strict=True, ge=1)] | None = None
    landing_step: Positive | None = None
    landing_steps: Annotated[int, Field(strict=True, ge=1)] | None = None
    ramp_steps: Annotated[int, Field(strict=True, ge=0)] | None = None
    ramp_step: Positive | None = None
    ramp_substeps: Annotated[int, Field(strict=True, ge=1)] | None = None
    lift_off_step: Positive | None = None
    curvature_weight: NonNegative | None = None
    start_weight: NonNegative | None = None
    joint_damping: Annotated[bool, Field(strict=True)] | None = None
    edge_margin: NonNegative | None = None
    synergies: SynergiesSpec | None = None

    @model_validator(mode="after")
    def _consistent(self):
        lo, hi = self.duration_bounds
        if lo > hi:
            raise ValueError(f"duration_bounds {self.duration_bounds} are reversed (low > high)")
        if not lo <= self.duration_initial <= hi:
            raise ValueError(f"duration_initial {self.duration_initial} lies outside duration_bounds "
                             f"{self.duration_bounds}")
        if self.synergies is not None and self.synergies.hybrid >= self.nodes_reaching:
            raise ValueError(f"synergies.hybrid = {self.synergies.hybrid}: must be below nodes_reaching = "
                             f"{self.nodes_reaching} (the synergy nodes are the reach's first nodes)")
        if self.contact_model == "soft" and self.torsional_friction <= 0:
            raise ValueError("soft contacts need torsional_friction > 0 (m: the largest moment about the "
                             "normal per newton of normal force)")

        faces = set(BOX_FACES) if self.object.shape == "box" else {self._curved_face()}
        for i, c in enumerate(self.contacts):
            if c.face is not None and c.face not in faces:
                raise ValueError(f"contacts[{i}].face {c.face!r} is not a face of a {self.object.shape} "
                                 f"(one of {sorted(faces)})")
        return self

    def _curved_face(self) -> str:
        return "side" if self.object.shape == "cylinder" else "surface"


class StudyFile(_Table):
    """A study (``dmocc/studies/*.toml``, :mod:`dmocc.runner`)."""

    name: Name | None = None
    kind: Literal["grasp", "thumb_workspace"] = "grasp"
    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    scenarios: Annotated[list[Name], Field(min_length=1)] | None = None
    scenario: Name | None = None
    objectives: Annotated[list[Literal[OBJECTIVE_NAMES]], Field(min_length=1)] | None = None
    grid: dict[str, Annotated[list, Field(min_length=1)]] = {}
    random: dict[str, Union[Annotated[int, Field(strict=True, ge=0)],
                            Annotated[list[Finite], Field(min_length=2, max_length=2)]]] = {}
    solver: dict[str, Union[str, int, float]] = {}
    model: Name | None = None
    divisions: Annotated[int, Field(strict=True, ge=1)] | None = None
    alpha_mm: Positive | None = None
    resolution_mm: Positive | None = None

    @model_validator(mode="after")
    def _draws(self):
        for key, value in self.random.items():
            if key == "n":
                if not isinstance(value, int):
                    raise ValueError(f"random.n must be a whole number of draws, not {value!r}")
            elif not isinstance(value, list) or value[0] > value[1]:
                raise ValueError(f"random.{key} must be [low, high] with low <= high, not {value!r}")
        if self.kind == "grasp" and any(k is not None for k in (self.model, self.divisions, self.alpha_mm,
                                                                 self.resolution_mm)):
            raise ValueError("model, divisions, alpha_mm and resolution_mm belong to kind = \"thumb_workspace\"")
        if self.kind == "thumb_workspace" and any(k is not None for k in (self.scenarios, self.scenario,
                                                                           self.objectives)):
            raise ValueError("scenarios, scenario and objectives belong to kind = \"grasp\"")
        return self


# ---------------------------------------------------------------------------- entry points
def validate_scenario(raw: dict, source: str) -> ScenarioFile:
    """The scenario file's content, checked (raises :class:`SchemaError`)."""
    try:
        return ScenarioFile.model_validate(raw)
    except ValidationError as err:
        raise schema_errors("scenario", source, err, ScenarioFile) from None


def validate_study(raw: dict, source: str) -> StudyFile:
    """The study file's content, checked (raises :class:`SchemaError`). Its grid values and
    draw bounds on each base scenario are checked where the study is loaded
    (:func:`dmocc.runner.load_study`)."""
    try:
        study = StudyFile.model_validate(raw)
    except ValidationError as err:
        raise schema_errors("study", source, err, StudyFile) from None
    if study.solver:
        _check_ipopt_options(study.solver, f"study {source}: [solver]")
    return study


def _check_ipopt_options(options: dict, where: str) -> None:
    """IPOPT's own verdict on the options: a one-variable problem solved with them (IPOPT
    stops with ``Invalid_Option`` on a name or value it does not know)."""
    import casadi as ca

    x = ca.SX.sym("x")
    for name, value in options.items():
        opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", name: value}}
        try:
            solver = ca.nlpsol("check", "ipopt", {"x": x, "f": x**2}, opts)
            with _silenced():
                solver(x0=1.0)
            status = solver.stats()["return_status"]
        except RuntimeError:
            status = "Invalid_Option"
        if status == "Invalid_Option":
            raise SchemaError(f"{where}: IPOPT rejects the option {name} = {value!r}, an unknown name or a wrong value (its options: "
                              f"https://coin-or.github.io/Ipopt/OPTIONS.html)")


@contextlib.contextmanager
def _silenced():
    """IPOPT's own complaint about an option goes to the C-level stdout: hide it."""
    import os
    import sys

    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def file_reference() -> str:
    """The reference of every input file kind (``docs/file_reference.md``, ``dmocc validate
    --reference``), generated from the schemas."""
    head = ["# Input files: the keys, their types, ranges and defaults", "",
            "Generated from the schemas that check the files (`dmocc validate --reference`; "
            "`dmocc/schema.py`, `hand_models/schema.py`). Units: SI, angles in degrees; the comments "
            "of the bundled files (`dmocc/scenarios`, `dmocc/studies`, `hand_models/params`) give each "
            "value's source. A `-` default: optional (for the per-step bounds of a scenario, "
            "`dmocc/scenario.py` has the project's default).", "", ""]
    return "\n".join(head) + reference([("Scenario files", ScenarioFile), ("Study files", StudyFile),
                                        ("Hand parameter files", HandParameters),
                                        ("The thumb models file", ThumbModelsFile),
                                        ("Hand descriptions", HandDescriptionFile)])
