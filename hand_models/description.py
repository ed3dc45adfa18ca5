"""Hand descriptions: what a grasp needs to know of a hand beyond its URDF.

A hand description is a small TOML file beside the URDF (``<urdf stem>.hand.toml``), in
the spirit of an SRDF::

    hand = "two_finger_hand"         # the URDF's robot name
    urdf = "two_finger_hand.urdf"    # the URDF beside this file, or a name load_hand knows
    [[digits]]                      # from the palm outwards
    name = "index"
    links = ["index_proximal", "index_middle", "index_distal"]
    [[surfaces]]                    # contact surfaces: the link's URDF collision primitive
    link = "index_distal"
    kind = "cylinder"
    [[groups]]                      # joints by role; torque bound and damping default: URDF effort, damping
    role = "finger"
    joints = ["index_mcp_flexion", "index_mcp_abduction", "index_pip", "index_dip"]
    [[couplings]]                   # joint = ratio * follows (thesis eq. 4.44: DIP = 2/3 PIP)
    joint = "index_dip"
    follows = "index_pip"
    ratio = 0.6666666666666666
    [postures]                      # rad; not named: rest 0 (within the limits), comfortable mid-range
    rest = {}
    comfortable = {}

The file's keys are checked by :mod:`hand_models.schema`; :func:`load_description` then
checks it against the loaded hand: every link and joint it names exists, each digit is a
chain of the kinematic tree, each surface's kind is the kind of a collision primitive of
its link, every moving joint has exactly one role, and the postures are within the joint
limits. Each failure names the file and the culprit. :mod:`hand_models.generate` writes
the description of every generated hand; the Allegro hand of example-robot-data has its
own in ``hand_models/data/allegro_right_hand.hand.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from hand_models.model import HandModel
from hand_models.schema import HandDescriptionFile, SchemaError, read_toml, validate_hand_description

DATA_DIR = Path(__file__).parent / "data"
_PRIMITIVES = {"Cylinder": "cylinder", "Sphere": "sphere", "Capsule": "capsule", "Box": "box"}


@dataclass(frozen=True)
class HandDescription:
    """A checked hand description. Joint lists hold Pinocchio joint names (the URDF's)."""

    hand: str
    source: Path
    digits: dict[str, tuple[str, ...]]      # digit -> links from the palm outwards
    surfaces: dict[str, str]                # link -> surface kind
    roles: dict[str, str]                   # joint -> role
    torque_bounds: dict[str, float]         # joint -> N m (the group's, else the URDF effort)
    damping: dict[str, float]               # joint -> N m s/rad (the group's, else the URDF's)
    couplings: tuple[tuple[str, str, float], ...]  # (joint, follows, ratio)
    rest: dict[str, float]                  # joint -> rad, every moving joint
    comfortable: dict[str, float]           # joint -> rad, every moving joint

    def joints(self, *roles: str) -> list[str]:
        """The joints with any of ``roles``, in the hand's joint order."""
        return [j for j, r in self.roles.items() if r in roles]


def description_path(model: HandModel) -> Path:
    """Where the description of ``model`` lives: beside its URDF, or for the Allegro hand of
    example-robot-data (whose folder is not ours) in ``hand_models/data``."""
    urdf = Path(model.source)
    beside = urdf.with_name(urdf.stem + ".hand.toml")
    if beside.is_file() or "example-robot-data" not in urdf.parts:
        return beside
    return DATA_DIR / (urdf.stem + ".hand.toml")


def load_description(model: HandModel, path: str | Path | None = None) -> HandDescription:
    """Read and check the description of ``model`` (default: :func:`description_path`)."""
    path = Path(path) if path is not None else description_path(model)
    if not path.is_file():
        raise FileNotFoundError(f"no hand description for {model.name} at {path}; write one (hand_models/"
                                "description.py) or generate it with the URDF (dmocc generate-urdf)")
    raw = read_toml(path, "hand description")
    spec = validate_hand_description(raw, str(path))
    if spec.hand != model.name:
        raise SchemaError(f"hand description {path}: hand = {spec.hand!r}, but the URDF's robot is {model.name!r}")
    return _checked(spec, model, path)


def read_description(path: str | Path) -> HandDescription:
    """Read a description and check it against its own ``urdf`` (a file beside it, or a name
    :func:`hand_models.load_hand` knows, e.g. ``"allegro"``)."""
    from hand_models.loading import load_hand

    path = Path(path)
    raw = read_toml(path, "hand description")
    urdf = raw.get("urdf", "")
    beside = path.parent / str(urdf)
    model = load_hand(beside if beside.is_file() else urdf)
    return load_description(model, path)


def _checked(spec: HandDescriptionFile, model: HandModel, path: Path) -> HandDescription:
    m = model.pin_model
    problems = []

    def fail(text: str) -> None:
        problems.append(f"hand description {path}: {text}")

    links = {f.name: i for i, f in enumerate(m.frames) if f.type == pin.FrameType.BODY}
    for digit in spec.digits:
        for link in digit.links:
            if link not in links:
                fail(f"digit {digit.name!r}: link {link!r} is not in {Path(model.source).name} "
                     f"(links: {', '.join(sorted(links))})")
        known = [link for link in digit.links if link in links]
        for inner, outer in zip(known, known[1:]):
            if inner not in _ancestors(m, links[outer]):
                fail(f"digit {digit.name!r} is not a chain: {outer!r} does not hang from {inner!r}")
    shapes: dict[str, set[str]] = {}
    for obj in model.pin_geometry.geometryObjects:
        kind = _PRIMITIVES.get(type(obj.geometry).__name__, type(obj.geometry).__name__)
        shapes.setdefault(m.frames[obj.parentFrame].name, set()).add(kind)
    for surface in spec.surfaces:
        if surface.link not in links:
            fail(f"surface on link {surface.link!r}: no such link")
        elif surface.kind not in shapes.get(surface.link, set()):
            has = ", ".join(sorted(shapes[surface.link])) if surface.link in shapes else "no collision geometry"
            fail(f"surface on link {surface.link!r} is a {surface.kind}, but the link has {has}")
    moving = [m.names[j] for j in range(1, m.njoints) if m.joints[j].nv > 0]
    roles, bounds, damping = {}, {}, {}
    # a free root held by a mount (load_hand(mounted=True)) is named once, for its six joints
    mounts = {j.name: j.urdf_joints for j in model.joints if j.kind == "free" and len(j.urdf_joints) == 6}
    for group in spec.groups:
        for joint in [member for name in group.joints for member in mounts.get(name, (name,))]:
            if joint not in moving:
                fail(f"group {group.role!r}: joint {joint!r} is not a moving joint of {Path(model.source).name}")
                continue
            roles[joint] = group.role
            j = m.getJointId(joint)
            bounds[joint] = (group.torque_bound if group.torque_bound is not None
                             else float(m.effortLimit[m.joints[j].idx_v]))
            damping[joint] = (group.damping if group.damping is not None
                              else float(m.damping[m.joints[j].idx_v]))
    missing = [j for j in moving if j not in roles]
    if missing:
        fail(f"joints without a role (groups): {', '.join(missing)}")
    for c in spec.couplings:
        for joint in (c.joint, c.follows):
            if joint not in moving:
                fail(f"coupling {c.joint} = {c.ratio} {c.follows}: joint {joint!r} is not a moving joint")
    postures = {}
    for name, given in (("rest", spec.postures.rest), ("comfortable", spec.postures.comfortable)):
        values = {}
        for joint in moving:
            j = m.joints[m.getJointId(joint)]
            if j.nq != 1:
                continue
            lo, hi = m.lowerPositionLimit[j.idx_q], m.upperPositionLimit[j.idx_q]
            if joint not in given:  # rest: 0 within the limits; comfortable: mid-range
                values[joint] = float(np.clip(0.0, lo, hi)) if name == "rest" else float(0.5 * (lo + hi))
                continue
            value = given[joint]
            if not lo - 1e-12 <= value <= hi + 1e-12:
                fail(f"postures.{name}.{joint} = {value}: outside the joint's limits [{lo:.4g}, {hi:.4g}] rad")
            values[joint] = float(np.clip(value, lo, hi))
        for joint in given:
            if joint not in values:
                fail(f"postures.{name}.{joint}: not a one-DoF moving joint")
        postures[name] = values
    if problems:
        raise SchemaError("\n".join(problems))
    order = {j: i for i, j in enumerate(moving)}
    return HandDescription(
        hand=spec.hand, source=path,
        digits={d.name: tuple(d.links) for d in spec.digits},
        surfaces={s.link: s.kind for s in spec.surfaces},
        roles=dict(sorted(roles.items(), key=lambda kv: order[kv[0]])),
        torque_bounds=dict(sorted(bounds.items(), key=lambda kv: order[kv[0]])),
        damping=dict(sorted(damping.items(), key=lambda kv: order[kv[0]])),
        couplings=tuple((c.joint, c.follows, c.ratio) for c in spec.couplings),
        rest=postures["rest"], comfortable=postures["comfortable"])


def _ancestors(m: pin.Model, frame: int) -> set[str]:
    """Names of the body frames above ``frame`` in the kinematic tree (each frame's
    ``parentFrame`` is the one before it: a joint's frame, then the body it hangs from)."""
    names, current = set(), m.frames[frame].parentFrame
    while current > 0:
        if m.frames[current].type == pin.FrameType.BODY:
            names.add(m.frames[current].name)
        current = m.frames[current].parentFrame
    return names
