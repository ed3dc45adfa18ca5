"""Load a URDF hand with Pinocchio and coal and re-express it in director coordinates.

``load_hand(name_or_path)`` accepts a bundled name (``"two_finger"``,
``"two_finger_95th"``, ``"two_finger_05th"``, ``"full_hand"``), ``"allegro"`` (the Allegro right hand
of the ``example-robot-data`` package, if installed) or the path of any URDF.

Structure rules (each violation raises :class:`HandModelError` naming the
culprit):

* URDF joint types ``revolute``, ``continuous``, ``prismatic``, ``fixed`` and
  ``floating`` (a free root only) are supported; ``fixed`` links are merged
  into their parent body by Pinocchio.
* Every moving link has mass and a physical inertia, except a massless link
  between exactly two revolute joints, which forms a two-axis joint:
  ``cardan`` (axes intersecting and orthogonal), ``oblique_cardan``
  (intersecting), or ``nino`` (non-intersecting, non-parallel; thesis eq. 2.6).
* The URDF is a tree (URDF cannot express closed loops; a link with two
  parents is reported).

``load_hand(..., mounted=True)`` expresses a free root by six one-DoF joints instead of
Pinocchio's free-flyer (:func:`mounted_urdf`): translations along the world axes, then
rotations about the body's z, y and x axes from the floating joint's reference orientation.
The hand is then held by a "mount" whose coordinates are plain numbers, ``nq = nv``,
so an optimal control problem can take them as its joint angles and Pinocchio's RNEA and ABA
apply to them unchanged; the generalised forces of the mount are the world forces on the
root link's frame origin (N) and the torques about the three rotation axes (N m). The
director model is the same: the root is a free body (12 coordinates, no joint rows).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from hand_models import director
from hand_models.model import Body, HandModel, Joint
from hand_models.urdf import URDF_DIR

BUNDLED = {
    "two_finger": "two_finger_hand.urdf",
    "two_finger_95th": "two_finger_hand_95th.urdf",
    "two_finger_05th": "two_finger_hand_05th.urdf",
    "full_hand": "full_hand.urdf",
    **{f"thumb_{m}": f"thumb_{m}.urdf" for m in ("base", "variant_1", "variant_2", "variant_3", "variant_4",
                                                  "universal")},
}
SUPPORTED_URDF_JOINTS = ("revolute", "continuous", "prismatic", "fixed", "floating")
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
             "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")  # Pinocchio's
_MASS_TOL = 1e-12
_GEOM_TOL = 1e-9
# The mount of a free root (``mounted=True``): suffix, URDF joint type, axis, limit, effort,
# damping. The limits keep the middle rotation away from the gimbal lock at +-90 deg; the
# efforts (N, N m) are an arm's order of magnitude and are not meant to bind (a hand weighs
# 4-5 N). The damping is the arm's passive damping (hand_models/data/anatomy.toml, arm class of
# ms_human_700: 0.3 N m s/rad) for the rotations, and for the translations that class over a
# forearm's length squared, 0.3 / 0.3^2 = 3.3 N s/m (an elbow's damping felt at the wrist).
# Undamped, the held hand is a free body that an open-loop replay of its torques leaves.
_ARM_DAMPING, _FOREARM = 0.3, 0.3
MOUNT = tuple((suffix, "prismatic", axis, 0.5, 100.0, _ARM_DAMPING / _FOREARM**2)
              for suffix, axis in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))) + \
    (("rz", "revolute", "0 0 1", np.pi, 20.0, _ARM_DAMPING), ("ry", "revolute", "0 1 0", 1.4, 20.0, _ARM_DAMPING),
     ("rx", "revolute", "1 0 0", np.pi, 20.0, _ARM_DAMPING))


class HandModelError(ValueError):
    """A URDF that cannot be expressed as a director-coordinate hand."""


def example_robot_data_dir() -> Path | None:
    """The ``share`` folder of the ``example-robot-data`` package, if installed."""
    share = Path(pin.__file__).resolve().parents[4] / "share"
    return share if (share / "example-robot-data").is_dir() else None


def resolve_urdf(name_or_path: str | Path) -> tuple[Path, list[str]]:
    """The URDF path and package directories for a bundled name or a path."""
    key = str(name_or_path)
    if key in BUNDLED:
        return URDF_DIR / BUNDLED[key], [str(URDF_DIR)]
    if key in ("allegro", "allegro_right", "allegro_left"):
        share = example_robot_data_dir()
        if share is None:
            raise HandModelError("'allegro' needs the example-robot-data package: pip install example-robot-data")
        side = "left" if key.endswith("left") else "right"
        return share / f"example-robot-data/robots/allegro_hand_description/urdf/allegro_{side}_hand.urdf", [str(share)]
    path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no URDF at {str(path)!r}; give a file path or one of the bundled hands {sorted(BUNDLED)} or 'allegro'"
        )
    dirs = [str(path.parent)]
    share = example_robot_data_dir()
    if share is not None:
        dirs.append(str(share))
    return path, dirs


def _check_urdf_xml(path: Path) -> None:
    """Reject what Pinocchio would silently accept or report obscurely."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise HandModelError(f"{path}: not valid XML ({err})") from err
    parents: dict[str, str] = {}
    links = {link.get("name") for link in root.iter("link")}
    for joint in root.iter("joint"):
        name, kind = joint.get("name"), joint.get("type")
        if kind not in SUPPORTED_URDF_JOINTS:
            raise HandModelError(
                f"{path}: joint {name!r} has type {kind!r}; supported types are {', '.join(SUPPORTED_URDF_JOINTS)}"
            )
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            raise HandModelError(f"{path}: joint {name!r} needs a <parent> and a <child> link")
        p, c = parent.get("link"), child.get("link")
        for link in (p, c):
            if link not in links:
                raise HandModelError(f"{path}: joint {name!r} refers to the undefined link {link!r}")
        if c in parents:
            raise HandModelError(
                f"{path}: link {c!r} is the child of joints {parents[c]!r} and {name!r}: "
                "closed kinematic loops are not supported"
            )
        parents[c] = name


def mounted_urdf(path: Path) -> str | None:
    """The URDF text of ``path`` with its floating root joint replaced by the six one-DoF
    joints of :data:`MOUNT` (through five massless links), or ``None`` if it has none. The
    floating joint's ``origin`` goes to the first translation (its position) and to the first
    rotation (its orientation); the new joints are named ``<floating joint>_<suffix>``."""
    tree = ET.parse(path)
    root = tree.getroot()
    floating = [j for j in root.iter("joint") if j.get("type") == "floating"]
    if not floating:
        return None
    joint = floating[0]
    name, parent, child = joint.get("name"), joint.find("parent").get("link"), joint.find("child").get("link")
    origin = joint.find("origin")
    xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
    rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
    root.remove(joint)
    links = [parent] + [f"{name}_{mount[0]}_link" for mount in MOUNT[:-1]] + [child]
    for i, (suffix, kind, axis, limit, effort, damping) in enumerate(MOUNT):
        if i < len(MOUNT) - 1:
            ET.SubElement(root, "link", name=links[i + 1])
        new = ET.SubElement(root, "joint", name=f"{name}_{suffix}", type=kind)
        ET.SubElement(new, "parent", link=links[i])
        ET.SubElement(new, "child", link=links[i + 1])
        ET.SubElement(new, "origin", xyz=xyz if i == 0 else "0 0 0", rpy=rpy if i == 3 else "0 0 0")
        ET.SubElement(new, "axis", xyz=axis)
        ET.SubElement(new, "limit", lower=repr(-limit), upper=repr(limit), effort=repr(effort), velocity="10")
        ET.SubElement(new, "dynamics", damping=repr(damping), friction="0")
    return ET.tostring(root, encoding="unicode")


def load_hand(name_or_path: str | Path, *, floating_base: bool = False, mounted: bool = False) -> HandModel:
    """Load a hand and build its director-coordinate model.

    Args:
        name_or_path: a bundled hand name or the path of a URDF.
        floating_base: add a free root joint to a URDF whose root link is fixed.
        mounted: express a floating root joint by six one-DoF joints (:func:`mounted_urdf`);
            no effect on a hand without one.

    Returns:
        The frozen :class:`HandModel`.

    Raises:
        FileNotFoundError: no such file.
        HandModelError: the URDF has an unsupported joint, a massless moving
            link, an unphysical inertia or a closed loop; the message names it.
    """
    path, package_dirs = resolve_urdf(name_or_path)
    _check_urdf_xml(path)
    if floating_base and mounted:
        raise ValueError("load_hand: give floating_base or mounted, not both")
    text = mounted_urdf(path) if mounted else None
    try:
        if text is not None:
            model = pin.buildModelFromXML(text)
            geometry = pin.buildGeomFromUrdfString(model, text, pin.COLLISION, package_dirs=package_dirs)
        elif floating_base:
            model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromUrdf(str(path))
        if text is None:
            geometry = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION, package_dirs=package_dirs)
    except (RuntimeError, ValueError) as err:
        raise HandModelError(f"{path}: Pinocchio could not read the URDF: {err}") from err
    return _build(model, geometry, path)


def _link_names(model: pin.Model) -> dict[int, str]:
    """URDF link moved by each Pinocchio joint (its first BODY frame)."""
    names: dict[int, str] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint not in names:
            names[frame.parentJoint] = frame.name
    return names


def _axis(model: pin.Model, data: pin.Data, j: int) -> np.ndarray:
    """World direction of a one-degree-of-freedom joint at the reference posture."""
    s = np.asarray(data.joints[j].S).reshape(6, -1)[:, 0]
    local = s[3:] if model.joints[j].shortname() in _REVOLUTE else s[:3]
    return data.oMi[j].rotation @ (local / np.linalg.norm(local))


def _principal_axes(inertia: np.ndarray, link: str) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of ``inertia`` (columns, a rotation) matched to the link axes,
    and the principal moments."""
    w, v = np.linalg.eigh(inertia)
    scale = max(float(np.max(np.abs(w))), 1e-300)
    clusters: list[list[int]] = []
    for i in range(3):
        if clusters and abs(w[i] - w[clusters[-1][0]]) <= 1e-9 * scale:
            clusters[-1].append(i)
        else:
            clusters.append([i])
    # Assign link axes to eigenvalue clusters to maximise alignment.
    best, best_score = None, -1.0
    for perm in ([0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]):
        # perm[k]: eigen-slot taken by link axis k
        score = 0.0
        for k in range(3):
            cl = next(c for c in clusters if perm[k] in c)
            score += float(np.sum(v[k, cl] ** 2))
        if score > best_score + 1e-12:
            best, best_score = perm, score
    axes = np.zeros((3, 3))
    for cl in clusters:
        link_axes = [k for k in range(3) if best[k] in cl]
        basis = v[:, cl]
        target = np.eye(3)[:, link_axes]
        proj = basis @ (basis.T @ target)
        u, s, vt = np.linalg.svd(proj, full_matrices=False)
        if np.min(s) < 1e-6:
            block = basis[:, : len(link_axes)]
        else:
            block = u @ vt
        axes[:, link_axes] = block
    for k in range(3):  # point each director along its link axis
        if axes[k, k] < 0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        k = int(np.argmin(np.abs(np.diag(axes))))
        axes[:, k] = -axes[:, k]
    moments = np.diag(axes.T @ inertia @ axes).copy()
    tr = moments.sum()
    if np.min(moments) < -1e-12 * tr or np.any(2 * moments > tr * (1 + 1e-9)):
        raise HandModelError(
            f"link {link!r}: inertia with principal moments {moments} is not physical "
            "(each moment must be non-negative and at most the sum of the other two)"
        )
    return axes, moments


def _cylinder_surface(geometry: pin.GeometryModel, joint: int, com: np.ndarray,
                      axes: np.ndarray) -> tuple[float, float] | None:
    """``(radius, half_length)`` if the body's collision geometry is one cylinder along
    the third director, centred at the centre of mass."""
    import coal

    objs = [g for g in geometry.geometryObjects if g.parentJoint == joint]
    if len(objs) != 1 or not isinstance(objs[0].geometry, coal.Cylinder):
        return None
    g = objs[0]
    axis = g.placement.rotation[:, 2]
    if abs(abs(axis @ axes[:, 2]) - 1.0) > 1e-9 or np.linalg.norm(g.placement.translation - com) > 1e-9:
        return None
    return float(g.geometry.radius), float(g.geometry.halfLength)


def _line_feet(p1, n1, p2, n2) -> tuple[np.ndarray, np.ndarray]:
    """Feet of the common normal of the lines (p1, n1) and (p2, n2) (not parallel)."""
    w = p1 - p2
    a, b, c = n1 @ n1, n1 @ n2, n2 @ n2
    d, e = n1 @ w, n2 @ w
    den = a * c - b * b
    s = (b * e - c * d) / den
    t = (a * e - b * d) / den
    return p1 + s * n1, p2 + t * n2


def _group_name(names: tuple[str, ...]) -> str:
    """Name of a two-axis joint: the common prefix of its URDF joints (``thumb_cmc``)."""
    prefix = os.path.commonprefix(list(names)).rstrip("_")
    return prefix if prefix else "+".join(names)


def _mount_chain(model: pin.Model, children: dict[int, list[int]], massless, kind_of, path: Path) -> tuple[int, ...]:
    """The massless joints of a mount (:data:`MOUNT`): a chain of one-DoF joints from the
    root through massless links to the first body, six joints in all, whose motions span
    every rigid motion of that body. Empty if the root has no chain of two or more massless
    links (a single one is a cardan or nino joint's middle link)."""
    chain, j = [], next(iter(children[0]), None)
    while j is not None and massless(j) and len(children[0 if not chain else chain[-1]]) == 1 and len(children[j]) == 1:
        chain.append(j)
        j = children[j][0]
    if len(chain) < 2:
        return ()
    names = [model.names[i] for i in chain]
    if j is None or massless(j) or len(chain) != 5 or any(kind_of(i) not in ("revolute", "prismatic") for i in [*chain, j]):
        raise HandModelError(f"{path}: the massless links moved by joints {names} form no mount; a mount is "
                             "five massless links between six one-DoF joints from the root to a body with mass")
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    jac = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL)[:, [model.joints[i].idx_v for i in [*chain, j]]]
    if np.linalg.matrix_rank(jac, 1e-9) < 6:
        raise HandModelError(f"{path}: the mount joints {[*names, model.names[j]]} do not move their body freely "
                             "(their axes are dependent)")
    return tuple(chain)


def _build(model: pin.Model, geometry: pin.GeometryModel, path: Path) -> HandModel:
    data = model.createData()
    theta_ref = pin.neutral(model)
    pin.forwardKinematics(model, data, theta_ref)
    links = _link_names(model)
    ground = links.get(0, "universe")
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        children[model.parents[j]].append(j)

    def kind_of(j: int) -> str:
        name = model.joints[j].shortname()
        if name in _REVOLUTE:
            return "revolute"
        if name in PRISMATIC:
            return "prismatic"
        if name == "JointModelFreeFlyer":
            return "free"
        raise HandModelError(f"{path}: joint {model.names[j]!r} ({name}) is not supported")

    def massless(j: int) -> bool:
        return model.inertias[j].mass <= _MASS_TOL

    # Classify every Pinocchio joint: body joints, massless intermediates and a mount.
    mount = _mount_chain(model, children, massless, kind_of, path)
    intermediate: set[int] = set()
    body_joints: list[int] = []
    for j in range(1, model.njoints):
        if not massless(j):
            body_joints.append(j)
            continue
        if j in mount:
            continue
        kids = children[j]
        parent_ok = model.parents[j] == 0 or not massless(model.parents[j])
        if (kind_of(j) == "revolute" and len(kids) == 1 and kind_of(kids[0]) == "revolute"
                and not massless(kids[0]) and parent_ok):
            intermediate.add(j)
            continue
        raise HandModelError(
            f"{path}: link {links.get(j, model.names[j])!r} moved by joint {model.names[j]!r} has no mass. "
            "A moving link needs an <inertial> with positive mass; the only massless moving link allowed "
            "is one between exactly two revolute joints (a cardan or nino joint)."
        )

    bodies: list[Body] = []
    body_of_joint: dict[int, int] = {}
    q_ref = []
    for index, j in enumerate(body_joints):
        inertia = model.inertias[j]
        axes, moments = _principal_axes(np.asarray(inertia.inertia), links[j])
        euler = tuple(float(0.5 * moments.sum() - moments[k]) for k in range(3))
        com = np.asarray(inertia.lever).copy()
        bodies.append(Body(index, links[j], j, float(inertia.mass), euler, axes, com,
                           _cylinder_surface(geometry, j, com, axes)))
        body_of_joint[j] = index
        oMi = data.oMi[j]
        q_ref.append((oMi.rotation @ com + oMi.translation, oMi.rotation @ axes))

    joints: list[Joint] = []
    floating = False
    for b in bodies:
        j = b.pin_joint
        parent_j = model.parents[j]
        chain = (parent_j, j) if parent_j in intermediate else (j,)
        if parent_j in mount:
            chain = (*mount, j)
        top = model.parents[chain[0]]
        if top != 0 and top not in body_of_joint:
            raise HandModelError(f"{path}: joint {model.names[j]!r} hangs below a massless link")
        parent_name = ground if top == 0 else bodies[body_of_joint[top]].link
        kinds = [kind_of(i) for i in chain]
        iv = model.joints[chain[0]].idx_v
        nv = sum(model.joints[i].nv for i in chain)
        urdf_names = tuple(model.names[i] for i in chain)
        if len(chain) == 6:  # a mount: the root is a free body, its six coordinates Pinocchio's
            floating = True
            name = os.path.commonprefix(list(urdf_names)).rstrip("_") or urdf_names[0]
            joints.append(Joint(name, "free", parent_name, b.link, chain, urdf_names, slice(iv, iv + nv)))
            continue
        if kinds == ["free"]:
            if top != 0:
                raise HandModelError(f"{path}: free joint {model.names[j]!r} is only supported at the root")
            floating = True
            joints.append(Joint(model.names[j], "free", parent_name, b.link, chain, urdf_names, slice(iv, iv + nv)))
            continue
        if len(chain) == 1:
            axis = _axis(model, data, j)
            point = data.oMi[j].translation.copy()
            kind = kinds[0]
            joints.append(Joint(model.names[j], kind, parent_name, b.link, chain, urdf_names, slice(iv, iv + nv),
                                (axis,), (point,), 5))
            continue
        n1, n2 = _axis(model, data, chain[0]), _axis(model, data, chain[1])
        p1, p2 = data.oMi[chain[0]].translation.copy(), data.oMi[chain[1]].translation.copy()
        cross = np.linalg.norm(np.cross(n1, n2))
        if cross < 1e-6:
            raise HandModelError(
                f"{path}: joints {urdf_names[0]!r} and {urdf_names[1]!r} through a massless link have parallel "
                "axes; such a pair is not a cardan or nino joint (give the middle link mass)"
            )
        f1, f2 = _line_feet(p1, n1, p2, n2)
        scale = max(1.0, float(np.linalg.norm(p2 - p1)))
        if np.linalg.norm(f2 - f1) < _GEOM_TOL * scale:
            kind = "cardan" if abs(n1 @ n2) < 1e-9 else "oblique_cardan"
            f2 = f1
        else:
            kind = "nino"
        joints.append(Joint(_group_name(urdf_names), kind, parent_name, b.link, chain,
                            urdf_names, slice(iv, iv + nv), (n1, n2), (f1, f2), 4))
    # Merged fixed joints, for the record.
    for frame in model.frames:
        if frame.type == pin.FrameType.FIXED_JOINT and frame.name != "universe":
            parent = links.get(frame.parentJoint, ground)
            joints.append(Joint(frame.name, "fixed", parent, parent))

    q0 = np.concatenate([np.concatenate([phi, d[:, 0], d[:, 1], d[:, 2]]) for phi, d in q_ref]) \
        if q_ref else np.zeros(0)
    if not bodies:
        raise HandModelError(f"{path}: the URDF has no moving body")
    functions = director.build_functions(bodies, joints, q0, ground, np.asarray(model.gravity.linear))
    functions["Phi"] = director.configuration_function(model, bodies)
    m = 6 * len(bodies) + sum(jt.n_constraints for jt in joints)
    masses = np.concatenate([np.repeat([b.mass, *b.euler], 3) for b in bodies])
    return HandModel(
        name=model.name,
        source=str(path),
        pin_model=model,
        pin_geometry=geometry,
        bodies=tuple(bodies),
        joints=tuple(joints),
        ground=ground,
        nu=model.nv,
        m=m,
        floating_base=floating,
        M=np.diag(masses),
        gravity=np.asarray(model.gravity.linear).copy(),
        theta_ref=theta_ref,
        **functions,
    )
