"""Generate hand URDFs from parameter files.

A hand is described by a parameter file (``hand_models/params/*.toml``: hand
length and breadth, density, digit radii, thumb placement) and the anatomical
tables of ``hand_models/data/anatomy.toml`` (Buchholz segment ratios and joint
positions, Hollister thumb axes, ranges of motion). This module turns them into
a URDF in which

* every bone is a link whose frame origin lies on its proximal joint axis, with
  the local z axis along the bone, x the flexion axis direction and y dorsal;
  its collision geometry is a cylinder (digits) or a box (palm) and its inertia
  that of the uniform solid of the parameter file's density;
* a two-axis joint (cardan or nino, thesis eq. 2.6-2.7) is two revolute joints
  joined by a massless link whose frame sits on the first axis;
* joint limits come from the range-of-motion tables.

Run ``python -m hand_models.generate`` to rewrite the bundled URDFs in
``urdf/``; ``generate_urdf(params_path)`` returns the text for any parameter
file, so a hand variant is one parameter file away.

World frame of the generated hands at the neutral posture: x distal (along the
forearm and the fingers), y radial (towards the thumb of a right hand), z
dorsal, so the palm faces -z.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hand_models.rotations import rotation_about, rotation_taking_z_to, rpy_from_matrix
from hand_models.schema import read_toml, validate_hand_parameters, validate_thumb_models
from hand_models.urdf import URDF_DIR

PARAMS_DIR = Path(__file__).parent / "params"
ANATOMY_FILE = Path(__file__).parent / "data" / "anatomy.toml"

THUMB_MODELS_FILE = PARAMS_DIR / "thumb_models.toml"
THUMB_MODELS = ("base", "variant_1", "variant_2", "variant_3", "variant_4", "universal")

# Bundled hands: URDF file name -> parameter file (and model name for the thumb models file).
BUNDLED: dict[str, str] = {
    "two_finger_hand.urdf": "two_finger_50th.toml",
    "two_finger_hand_95th.urdf": "two_finger_95th.toml",
    "two_finger_hand_05th.urdf": "two_finger_05th.toml",
    "full_hand.urdf": "full_hand_50th.toml",
    **{f"thumb_{m}.urdf": f"thumb_models.toml#{m}" for m in THUMB_MODELS},
}

_X, _Y, _Z = np.eye(3)
# Frame of a finger bone at the neutral posture: x radial (flexion axis), y dorsal, z distal.
_FINGER_FRAME = np.column_stack([_Y, _Z, _X])


@dataclass
class _Link:
    name: str
    rotation: np.ndarray  # world orientation of the link frame at the neutral posture
    origin: np.ndarray  # world position of the link frame origin
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in the link frame
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # about the COM, link frame
    collision: list = field(default_factory=list)  # (urdf geometry xml, rotation, position) in link frame


@dataclass
class _Joint:
    name: str
    kind: str  # "revolute", "fixed" or "floating"
    parent: str
    child: str
    axis: np.ndarray | None = None  # in the child link frame
    limits: tuple[float, float] | None = None  # rad


class _HandBuilder:
    """Collects links and joints in world coordinates at the neutral posture."""

    def __init__(self, density: float):
        self.density = density
        self.links: dict[str, _Link] = {}
        self.joints: list[_Joint] = []

    def add_link(self, name: str, rotation: np.ndarray, origin: np.ndarray) -> _Link:
        link = _Link(name, np.asarray(rotation, float), np.asarray(origin, float))
        self.links[name] = link
        return link

    def add_cylinder(self, link: _Link, start: np.ndarray, end: np.ndarray, radius: float) -> None:
        """Give ``link`` a uniform cylinder from world point ``start`` to ``end``."""
        axis = end - start
        length = float(np.linalg.norm(axis))
        mid_local = link.rotation.T @ ((start + end) / 2 - link.origin)
        axis_local = link.rotation.T @ axis / length
        rot = rotation_taking_z_to(axis_local)
        mass = self.density * np.pi * radius**2 * length
        inertia_principal = np.diag(
            [mass * (3 * radius**2 + length**2) / 12] * 2 + [mass * radius**2 / 2]
        )
        link.mass = mass
        link.com = mid_local
        link.inertia = rot @ inertia_principal @ rot.T
        link.collision.append((f'<cylinder radius="{radius:.6g}" length="{length:.6g}"/>', rot, mid_local))

    def add_box(self, link: _Link, centre: np.ndarray, size: np.ndarray) -> None:
        """Give ``link`` a uniform box centred at world point ``centre``, edges along the link axes."""
        size = np.asarray(size, float)
        mass = self.density * float(np.prod(size))
        link.mass = mass
        link.com = link.rotation.T @ (centre - link.origin)
        sx, sy, sz = size
        link.inertia = mass / 12 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
        link.collision.append(
            (f'<box size="{sx:.6g} {sy:.6g} {sz:.6g}"/>', np.eye(3), link.com)
        )

    def revolute(self, name: str, parent: str, child: str, axis_world, limits_deg) -> None:
        axis_local = self.links[child].rotation.T @ _unit(axis_world)
        self.joints.append(
            _Joint(name, "revolute", parent, child, axis_local, tuple(np.radians(limits_deg)))
        )

    def two_axis(self, names, parent, child, point1, axis1, axis2, limits_deg) -> None:
        """Two revolute joints through a massless link: axis1 (through point1) fixed in
        ``parent``, axis2 (through the child frame origin) fixed in ``child``."""
        mid = f"{child}_{names[0]}_link"
        self.add_link(mid, self.links[child].rotation, point1)
        self.revolute(names[0], parent, mid, axis1, limits_deg[0])
        self.revolute(names[1], mid, child, axis2, limits_deg[1])

    def fixed(self, name: str, parent: str, child: str) -> None:
        self.joints.append(_Joint(name, "fixed", parent, child))

    def floating(self, name: str, parent: str, child: str) -> None:
        self.joints.append(_Joint(name, "floating", parent, child))

    def urdf(self, robot_name: str, comment: str, damping: dict[str, float] | None = None) -> str:
        """The URDF text; ``damping`` (N m s/rad by joint role, :func:`joint_role`) is
        written as each revolute joint's ``<dynamics damping>``."""
        out = ['<?xml version="1.0"?>', f"<!-- {comment} -->", f'<robot name="{robot_name}">']
        for link in self.links.values():
            out.append(f'  <link name="{link.name}">')
            if link.mass > 0:
                i = link.inertia
                out += [
                    "    <inertial>",
                    f'      <origin xyz="{_fmt(link.com)}" rpy="0 0 0"/>',
                    f'      <mass value="{link.mass:.9g}"/>',
                    f'      <inertia ixx="{i[0,0]:.9g}" ixy="{i[0,1]:.9g}" ixz="{i[0,2]:.9g}" '
                    f'iyy="{i[1,1]:.9g}" iyz="{i[1,2]:.9g}" izz="{i[2,2]:.9g}"/>',
                    "    </inertial>",
                ]
            for geometry, rot, pos in link.collision:
                origin = f'<origin xyz="{_fmt(pos)}" rpy="{_fmt(rpy_from_matrix(rot))}"/>'
                for tag in ("visual", "collision"):
                    out += [f"    <{tag}>", f"      {origin}", f"      <geometry>{geometry}</geometry>", f"    </{tag}>"]
            out.append("  </link>")
        for joint in self.joints:
            p, c = self.links[joint.parent], self.links[joint.child]
            rot = p.rotation.T @ c.rotation
            pos = p.rotation.T @ (c.origin - p.origin)
            out.append(f'  <joint name="{joint.name}" type="{joint.kind}">')
            out.append(f'    <parent link="{joint.parent}"/>')
            out.append(f'    <child link="{joint.child}"/>')
            out.append(f'    <origin xyz="{_fmt(pos)}" rpy="{_fmt(rpy_from_matrix(rot))}"/>')
            if joint.kind == "revolute":
                lo, hi = joint.limits
                out.append(f'    <axis xyz="{_fmt(joint.axis)}"/>')
                out.append(f'    <limit lower="{lo:.9g}" upper="{hi:.9g}" effort="50" velocity="10"/>')
                if damping:
                    out.append(f'    <dynamics damping="{damping[joint_role(joint)]:.9g}" friction="0"/>')
            out.append("  </joint>")
        out.append("</robot>")
        return "\n".join(out) + "\n"


def joint_role(joint: _Joint) -> str:
    """The role of a generated joint (the generator's names): a free wrist is the base,
    ``forearm_*`` the arm, ``wrist_*`` the wrist, ``thumb_*`` the thumb, the rest fingers."""
    if joint.kind == "floating":
        return "base"
    for prefix, role in (("forearm", "arm"), ("wrist", "wrist"), ("thumb", "thumb")):
        if joint.name.startswith(prefix):
            return role
    return "finger"


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _fmt(v) -> str:
    """Coordinates to 12 digits, with round-off below 1e-12 (m, rad) written as 0, so that
    the file does not change with the numpy/BLAS build that computed it."""
    return " ".join(f"{float(x) if abs(x) >= 1e-12 else 0.0:.12g}" for x in v)


def _common_normal_point(point1, axis1, axis2, distance, towards) -> np.ndarray:
    """The point at ``distance`` from ``point1`` along the common normal of the two
    axis directions, on the side of ``towards``."""
    normal = _unit(np.cross(axis1, axis2))
    if normal @ towards < 0:
        normal = -normal
    return point1 + distance * normal


def _load(params_path: Path) -> tuple[dict, dict]:
    """Parameters of ``params_path`` (``file.toml`` or ``thumb_models.toml#NAME``) and the anatomy."""
    path, _, model = str(params_path).partition("#")
    params = read_parameters(path)
    with open(ANATOMY_FILE, "rb") as f:
        anatomy = tomllib.load(f)
    if model:
        params = _thumb_model_params(params, model, path)
    return params, anatomy


def read_parameters(path: str | Path) -> dict:
    """The content of a hand parameter file or of the thumb models file, checked against its
    schema (:mod:`hand_models.schema`; raises its ``SchemaError`` naming the file, key and value)."""
    raw = read_toml(path, "hand parameters")
    if "models" in raw or "common" in raw:
        validate_thumb_models(raw, str(path))
    else:
        validate_hand_parameters(raw, str(path))
    return raw


def _thumb_model_params(raw: dict, model: str, source: str) -> dict:
    """Merge ``[common]`` with ``[models.MODEL]`` of a thumb models file into hand parameters."""
    models = raw.get("models", {})
    if model not in models:
        raise ValueError(f"{source}: no thumb model {model!r}; models: {sorted(models)}")
    entry = models[model]
    params = {key: dict(value) for key, value in raw["common"].items()}
    params["hand"]["name"] = f"thumb_{model}"
    params["thumb"].update(entry.get("thumb", {}))
    params["thumb_axes"] = dict(entry.get("thumb_axes", {}))
    params["description"] = entry.get("description", "")
    return params


def thumb_model_params(model: str) -> dict:
    """Hand parameters of one model of ``params/thumb_models.toml`` (``THUMB_MODELS``)."""
    return _load(Path(f"{THUMB_MODELS_FILE}#{model}"))[0]


def build_hand(params_path: str | Path) -> _HandBuilder:
    """Build the links and joints of the hand described by a parameter file
    (``file.toml``, or ``thumb_models.toml#NAME`` for one thumb model)."""
    params, anatomy = _load(Path(params_path))
    return _build(params, anatomy, str(params_path))


def urdf_from_params(params: dict) -> str:
    """URDF text of a hand given as a parameter dictionary (the content of a parameter file,
    e.g. ``thumb_model_params("base")`` with changed ``thumb_axes``: a Monte-Carlo variant)."""
    validate_hand_parameters(params, f"{params.get('hand', {}).get('name', 'parameters')} (a parameter dictionary)")
    with open(ANATOMY_FILE, "rb") as f:
        anatomy = tomllib.load(f)
    builder = _build(params, anatomy, params["hand"].get("name", "parameters"))
    return builder.urdf(params["hand"]["name"], "Generated by hand_models.generate from a parameter dictionary.",
                        anatomy["joint_damping"])


def _build(params: dict, anatomy: dict, params_path: str) -> _HandBuilder:
    hand = params["hand"]
    hl, hb = hand["hand_length"], hand["hand_breadth"]
    rom = anatomy["rom"]
    b = _HandBuilder(hand["density"])
    wrist = np.zeros(3)

    if hand["base"] == "forearm":
        fa = params["forearm"]
        elbow = np.array([-fa["length"], 0.0, 0.0])
        b.add_link("world", np.eye(3), elbow)
        forearm = b.add_link("forearm", _FINGER_FRAME, elbow)
        b.add_cylinder(forearm, elbow, wrist, fa["radius"])
        # Elbow flexion about the world y axis (fixed in the ground), then forearm
        # pronation about the forearm's long axis (fixed in the forearm).
        b.two_axis(("forearm_flexion", "forearm_pronation"), "world", "forearm", elbow, _Y, _X,
                   (fa["flexion_limits"], fa["pronation_limits"]))
        palm_parent = "forearm"
    elif hand["base"] == "floating":
        b.add_link("world", np.eye(3), wrist)
        palm_parent = None
    elif hand["base"] == "fixed":
        palm_parent = "fixed"
    else:
        raise ValueError(f"{params_path}: [hand] base must be 'forearm', 'floating' or 'fixed', "
                         f"not {hand['base']!r}")

    palm_cfg = params["palm"]
    palm = b.add_link("palm", _FINGER_FRAME, wrist)
    palm_len = palm_cfg["length_ratio"] * hl
    b.add_box(palm, np.array([palm_len / 2, 0.0, 0.0]), [hb, palm_cfg["thickness"], palm_len])
    if palm_parent is None:
        b.floating("wrist_free", "world", "palm")
    elif palm_parent != "fixed":
        # Wrist flexion about y (fixed in the forearm), then deviation about the palm's dorsal axis.
        b.two_axis(("wrist_flexion", "wrist_deviation"), palm_parent, "palm", wrist, _Y, _Z,
                   (rom["wrist"]["fe"], rom["wrist"]["deviation"]))

    radii = params["digit_radii"]
    for digit in hand["digits"]:
        if digit == "thumb":
            _add_thumb(b, params, anatomy, radii["thumb"])
        else:
            _add_finger(b, digit, hl, hb, anatomy, radii[digit])
    return b


def _add_finger(b: _HandBuilder, digit: str, hl: float, hb: float, anatomy: dict, radii) -> None:
    """MCP cardan (flexion about x fixed in the palm, abduction about the dorsal axis
    fixed in the proximal phalanx), PIP and DIP revolute about x."""
    ratios = anatomy["segment_ratios"][digit]
    along, across = anatomy["joint_positions"][f"{digit}_mcp"]
    rom = anatomy["rom"]["fingers"]
    mcp = np.array([along * hl, across * hb, 0.0])
    points = [mcp]
    for r in ratios[1:]:
        points.append(points[-1] + r * hl * _X)
    names = ["proximal", "middle", "distal"]
    links = []
    for k, name in enumerate(names):
        link = b.add_link(f"{digit}_{name}", _FINGER_FRAME, points[k])
        b.add_cylinder(link, points[k], points[k + 1], radii[k])
        links.append(link.name)
    b.two_axis((f"{digit}_mcp_flexion", f"{digit}_mcp_abduction"), "palm", links[0], mcp, _Y, _Z,
               (rom["mcp_fe"], rom["mcp_aa"]))
    b.revolute(f"{digit}_pip", links[0], links[1], _Y, rom["pip"])
    b.revolute(f"{digit}_dip", links[1], links[2], _Y, rom["dip"])
    tip = b.add_link(f"{digit}_tip", _FINGER_FRAME, points[3])
    b.fixed(f"{digit}_tip_joint", links[2], tip.name)


def _add_thumb(b: _HandBuilder, params: dict, anatomy: dict, radii) -> None:
    """Thumb of three bones: nino CMC and MCP (thesis eq. 2.6-2.7) and a skewed IP."""
    hand, th = params["hand"], params["thumb"]
    ax = {**anatomy["thumb_axes"], **params.get("thumb_axes", {})}
    hl, hb = hand["hand_length"], hand["hand_breadth"]
    rom = anatomy["rom"]["maximum"]
    lengths = [r * hl for r in anatomy["segment_ratios"]["thumb"][1:]]
    rot = (rotation_about(_Z, np.radians(th["radial_yaw"]))
           @ rotation_about(_Y, np.radians(th["palmar_pitch"]))
           @ rotation_about(_X, np.radians(th["pronation"]))
           @ _FINGER_FRAME)
    ex, ey, ez = rot.T  # thumb frame axes in world: flexion, dorsal, bone

    along, across = anatomy["joint_positions"]["thumb_cmc"]
    cmc = np.array([along * hl, across * hb, -th["cmc_palmar_offset"]])
    # CMC: F/E axis fixed in the trapezium (palm), A/A axis fixed in the metacarpal.
    b_aa = np.cos(np.radians(ax["cmc_fe_aa_angle"])) / np.sin(np.radians(ax["cmc_aa_angle_to_mc1"]))
    n_cmc_fe = _unit(np.sqrt(1 - b_aa**2) * ex + b_aa * ey)
    a = np.radians(ax["cmc_aa_angle_to_mc1"])
    n_cmc_aa = _unit(np.cos(a) * ez + np.sin(a) * ey)
    dist = ax["cmc_common_normal_at_hl182"] * hl / 0.182
    p_aa = _common_normal_point(cmc, n_cmc_fe, n_cmc_aa, dist, th.get("cmc_normal_sign", 1.0) * ez)
    mc_base = p_aa - ax["cmc_aa_location_along_mc1"] * lengths[0] * ez
    mc_end = mc_base + lengths[0] * ez
    mc = b.add_link("thumb_metacarpal", rot, p_aa)
    b.add_cylinder(mc, mc_base, mc_end, radii[0])
    b.two_axis(("thumb_cmc_flexion", "thumb_cmc_abduction"), "palm", mc.name, cmc, n_cmc_fe, n_cmc_aa,
               (rom["thumb_cmc_fe"], rom["thumb_cmc_aa"]))

    # MCP: F/E axis fixed in the metacarpal, A/A axis fixed in the proximal phalanx.
    p_fe = mc_end - ax["mcp_fe_location_from_mc1_end"] * lengths[0] * ez
    a = np.radians(ax["mcp_fe_angle_to_mc1"])
    n_mcp_fe = _unit(np.sin(a) * ex + np.cos(a) * ez)
    a, t = np.radians(ax["mcp_aa_angle_to_pp"]), np.radians(ax["mcp_aa_twist"])
    n_mcp_aa = _unit(rotation_about(ez, t) @ (np.cos(a) * ez + np.sin(a) * ey))
    offset = ax["mcp_aa_offset"] * lengths[0] * (1.0 if th["mcp_aa_distal"] else -1.0)
    p_mcp_aa = _common_normal_point(p_fe, n_mcp_fe, n_mcp_aa, offset, ez)
    pp_end = mc_end + lengths[1] * ez
    pp = b.add_link("thumb_proximal", rot, p_mcp_aa)
    b.add_cylinder(pp, mc_end, pp_end, radii[1])
    b.two_axis(("thumb_mcp_flexion", "thumb_mcp_abduction"), mc.name, pp.name, p_fe, n_mcp_fe, n_mcp_aa,
               (rom["thumb_mcp_fe"], rom["thumb_mcp_aa"]))

    # IP: one revolute axis at ip_angle_to_pp to the proximal phalanx.
    p_ip = mc_end + ax["ip_location_along_pp"] * lengths[1] * ez
    a = np.radians(ax["ip_angle_to_pp"])
    n_ip = _unit(np.sin(a) * ex + np.cos(a) * ez)
    dp_end = pp_end + lengths[2] * ez
    dp = b.add_link("thumb_distal", rot, p_ip)
    b.add_cylinder(dp, pp_end, dp_end, radii[2])
    b.revolute("thumb_ip", pp.name, dp.name, n_ip, rom["thumb_ip"])
    tip = b.add_link("thumb_tip", rot, dp_end)
    b.fixed("thumb_tip_joint", dp.name, tip.name)


def generate_urdf(params_path: str | Path) -> str:
    """URDF text of the hand described by ``params_path`` (a ``.toml`` parameter file, or
    ``thumb_models.toml#NAME``)."""
    params_path = Path(params_path)
    params, anatomy = _load(params_path)
    builder = build_hand(params_path)
    comment = (f"Generated by hand_models.generate from {params_path.name}; "
               "edit the parameter file, not this file.")
    if params.get("description"):
        comment += f" Model: {params['description']}."
    return builder.urdf(params["hand"]["name"], comment, anatomy["joint_damping"])


def generate_description(params_path: str | Path, urdf_name: str) -> str:
    """The hand description (:mod:`hand_models.description`) of the hand of ``params_path``,
    for its URDF saved as ``urdf_name``: the digits' bones, a contact surface on every bone
    with collision geometry, the joints by role (the generator's names: ``forearm_*`` arm,
    ``wrist_*`` wrist, a free wrist the base, ``thumb_*`` thumb, the rest finger), DIP = 2/3
    PIP on the fingers (thesis eq. 4.44); torque bounds from the URDF's ``effort``."""
    params_path = Path(params_path)
    params, _ = _load(params_path)
    b = build_hand(params_path)
    name = params["hand"]["name"]
    out = [f"# Hand description of {urdf_name} (hand_models.description), generated with it by",
           f"# hand_models.generate from {params_path.name}; edit the parameter file, not this file.",
           f'hand = "{name}"', f'urdf = "{urdf_name}"', ""]
    for digit in params["hand"]["digits"]:
        bones = [n for n, link in b.links.items() if n.startswith(f"{digit}_") and link.collision]
        out += ["[[digits]]", f'name = "{digit}"', "links = [" + ", ".join(f'"{n}"' for n in bones) + "]", ""]
    for n, link in b.links.items():
        if link.collision:
            kind = link.collision[0][0].split()[0].lstrip("<")
            out += ["[[surfaces]]", f'link = "{n}"', f'kind = "{kind}"', ""]
    roles: dict[str, list[str]] = {}
    for j in b.joints:
        if j.kind != "fixed":
            roles.setdefault(joint_role(j), []).append(j.name)
    for role, joints in roles.items():
        out += ["[[groups]]", f'role = "{role}"', "joints = [" + ", ".join(f'"{n}"' for n in joints) + "]", ""]
    for digit in params["hand"]["digits"]:
        if digit != "thumb":
            out += ["[[couplings]]", f'joint = "{digit}_dip"', f'follows = "{digit}_pip"', f"ratio = {2.0 / 3.0!r}", ""]
    return "\n".join(out)


def write_bundled(out_dir: Path = URDF_DIR) -> list[Path]:
    """Rewrite the bundled URDFs of ``urdf/`` and their hand descriptions from their parameter files."""
    written = []
    for urdf_name, params_name in BUNDLED.items():
        path = Path(out_dir) / urdf_name
        path.write_text(generate_urdf(PARAMS_DIR / params_name))
        description = path.with_name(path.stem + ".hand.toml")
        description.write_text(generate_description(PARAMS_DIR / params_name, urdf_name))
        written += [path, description]
    return written


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 1:
        sys.stdout.write(generate_urdf(sys.argv[1]))
    else:
        for written in write_bundled():
            print(f"wrote {written}")
