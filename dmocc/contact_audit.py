"""The contact checks of the physical audit (:mod:`dmocc.audit`), from the geometry alone.

Each check recomputes what it needs from Pinocchio's link placements, coal and the
object's shape, not from the OCP's contact rows:

=========================  ================================================================
check                      what it measures (limit in ``dmocc.audit.LIMITS``)
=========================  ================================================================
penetration                the deepest entry of any collision geometry of the hand into the
                           object (coal's signed distance, m), at every node and three
                           instants between consecutive nodes (joint angles on the audit's
                           spline, the object's on :class:`ObjectPath`: a clamped cubic spline
                           and scipy's RotationSpline); a contact digit's geometry is excepted where
                           coal's deepest point lies within ``PATCH_RADIUS`` of its contact
                           point (that is the next check)
contact patch penetration  the same for the contact digits near their contact points
friction cone              the largest ``|f_t| / (mu f_n)`` of the contact forces about the
(object normal)            object's own outward normal at the digit's contact point (from
                           the shape: the nearest face of a box, the radial direction of a
                           cylinder or sphere); infinite where a force pulls
friction cone              the same about the digit surface's normal at the contact point
(digit normal)             (Pinocchio's placement of the phalanx cylinder)
edge distance              the contact points' distance from the edges of their face (box)
                           or from the rims of a cylinder's side, less the scenario's edge
                           margin (m; negative: inside the margin)
soft contact axis          soft contacts: the angle between the axis the spin row (eq. 3.19)
                           constrains, ``d3 x o``, and the object normal (rad)
torsional friction         soft contacts: ``|m_n| / (gamma f_n)`` of the spin moment about
                           the object normal
=========================  ================================================================
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from dmocc.scenario import object_from_spec
from hand_models.rotations import director_rotation

PATCH_RADIUS = 5e-3  # m: around a contact point, a contact digit may enter by the patch limit
INSTANTS_BETWEEN = 3  # interpolated instants between consecutive nodes for the penetration checks


def contact_points(m, data, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per contact: its world point on the digit, the digit surface's outward normal there
    and the digit's axis d3. The normal is that of the contact link's collision primitive
    as Pinocchio places it (a cylinder's radial direction about its axis, a sphere's from its
    centre, a box's face normal), not the OCP's surface rows."""
    import coal

    pm, geom = m.model.pin_model, m.model.pin_geometry
    pin.forwardKinematics(pm, data, theta)
    gdata = geom.createData()
    pin.updateGeometryPlacements(pm, data, geom, gdata)
    out = []
    for c, body in enumerate(m.bodies):
        oMi = data.oMi[body.pin_joint]
        axes = oMi.rotation @ body.principal_axes
        point = oMi.rotation @ body.com + oMi.translation + axes @ m.rho[c]
        i = next(i for i, go in enumerate(geom.geometryObjects) if pm.frames[go.parentFrame].name == m.links[c])
        placed = gdata.oMg[i]
        normal = point - placed.translation
        shape = geom.geometryObjects[i].geometry
        if isinstance(shape, (coal.Cylinder, coal.Capsule)):
            axis = placed.rotation[:, 2]
            normal = normal - (normal @ axis) * axis
        elif isinstance(shape, coal.Box):  # the face the point is on: its largest relative coordinate
            local = placed.rotation.T @ normal
            k = int(np.argmax(np.abs(local) / np.asarray(shape.halfSide)))
            normal = placed.rotation[:, k] * np.sign(local[k])
        out.append((point, normal / np.linalg.norm(normal), axes[:, 2]))
    return out


def object_normal(spec: dict, q_obj: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """The object's outward unit normal at (or nearest to) the world point ``x`` and the
    point's distance from the edges of that face (m; ``inf`` on a sphere), from the shape."""
    R, p = director_rotation(q_obj), q_obj[:3]
    y = R.T @ (x - p)
    if spec["shape"] == "sphere":
        return R @ (y / np.linalg.norm(y)), np.inf
    if spec["shape"] == "cylinder":
        radial = np.array([y[0], y[1], 0.0])
        return R @ (radial / np.linalg.norm(radial)), float(spec["half_length"]) - abs(y[2])
    half = np.asarray(spec["half_extents"], float)
    k = int(np.argmax(np.abs(y) - half))  # the face whose plane the point is nearest outside of
    n = np.zeros(3)
    n[k] = np.sign(y[k])
    edge = min(half[j] - abs(y[j]) for j in range(3) if j != k)
    return R @ n, float(edge)


def _cone_ratio(force: np.ndarray, inward: np.ndarray, mu: float) -> float:
    """``|f_t| / (mu f_n)`` of a force about the unit direction it should push along."""
    fn = float(force @ inward)
    if fn <= 0.0:
        return np.inf
    return float(np.linalg.norm(force - fn * inward)) / (mu * fn)


class ObjectPath:
    """The object's pose between the nodes, as smooth as the hand's: at rest on its support
    up to node ``k + S - 1`` (the last one the support holds), then its centre on a cubic spline
    clamped at rest at both ends (it leaves its support at rest and ends at rest, like the
    hand's spline) and its rotation on scipy's ``RotationSpline``. Interpolated linearly while
    the hand followed its spline, a lifted object separated from a digit lying flat on it by
    ``a h^2 / 8`` between nodes (0.01-0.05 mm in the box grasps)."""

    def __init__(self, m):
        self.start = min(m.nk + m.support - 1, len(m.t) - 2)
        t, q = m.t[self.start:], m.q_obj[self.start:]
        self.t0, self.rest = t[0], q[0]
        self.centre = CubicSpline(t, q[:, :3], axis=0, bc_type="clamped")
        self.rotation = RotationSpline(t, Rotation.from_matrix(np.stack([director_rotation(a) for a in q])))

    def __call__(self, t: float) -> np.ndarray:
        if t <= self.t0:
            return self.rest
        R = self.rotation([t]).as_matrix()[0]
        return np.concatenate([self.centre(t), R.T.ravel()])


def penetration(m, spline) -> dict:
    """The deepest entries into the object (m, positive inside): away from the contact
    patches and within them, with where they happen."""
    shape = _coal_shape(m.object_spec)
    data = m.model.pin_model.createData()
    # the contacts on each contact body; a collision geometry of any link of that body (the
    # body's own, a fingertip fixed to it) near one of them enters within its contact patch
    frames = m.model.pin_model.frames
    contact_links = {}
    for go in m.model.pin_geometry.geometryObjects:
        on_body = [c for c, body in enumerate(m.bodies) if body.pin_joint == go.parentJoint]
        if on_body:
            contact_links[frames[go.parentFrame].name] = on_body
    path = ObjectPath(m)
    times = [m.t[0]]
    for a, b in zip(m.t[:-1], m.t[1:]):
        times += list(a + (b - a) * np.arange(1, INSTANTS_BETWEEN + 2) / (INSTANTS_BETWEEN + 1))
    worst = {"penetration": (0.0, "nothing enters"), "contact patch penetration": (0.0, "nothing enters")}
    for t in times:
        theta = spline(t)
        q_obj = path(t)
        points = contact_points(m, data, theta)
        for c in m.model.collision_distances(theta, shape, director_rotation(q_obj), q_obj[:3]):
            depth = -c.distance
            if depth <= 0.0:
                continue
            key = "penetration"
            if c.link in contact_links:
                near = min(np.linalg.norm(c.point - points[i][0]) for i in contact_links[c.link])
                if near <= PATCH_RADIUS:
                    key = "contact patch penetration"
            if depth > worst[key][0]:
                worst[key] = (depth, f"{c.name} at t = {t:.4f} s")
    return worst


def _coal_shape(spec: dict):
    return object_from_spec(spec).coal_geometry()


def contact_checks(m) -> dict:
    """Cones about both normals, edge distances, and the soft contacts' axis and torsional
    friction, at every manipulation node from the first with a contact force."""
    data = m.model.pin_model.createData()
    worst = {"friction cone (object normal)": (0.0, ""), "friction cone (digit normal)": (0.0, ""),
             "edge distance": (np.inf, ""), "soft contact axis": (0.0, ""), "torsional friction": (0.0, "")}

    def record(name, value, where, larger=True):
        if (value > worst[name][0]) if larger else (value < worst[name][0]):
            worst[name] = (value, where)

    for n in range(m.nk, len(m.t)):
        j = n - m.nk
        points = contact_points(m, data, m.theta[n])
        for c, (x, n_digit, d3) in enumerate(points):
            n_obj, edge = object_normal(m.object_spec, m.q_obj[n], x)
            where = f"contact {c} ({m.bodies[c].link}), node {n}"
            record("edge distance", edge - m.edge_margins[c], where, larger=False)
            f = m.force[j, c]
            if np.linalg.norm(f) == 0.0:  # the closure node: the contacts close at zero force
                continue
            record("friction cone (object normal)", _cone_ratio(f, -n_obj, m.friction), where)
            record("friction cone (digit normal)", _cone_ratio(f, n_digit, m.friction), where)
            if m.soft:
                axis = np.cross(d3, director_rotation(m.q_obj[n]) @ m.o_obj[c])
                angle = float(np.arccos(min(1.0, abs(axis @ n_obj) / np.linalg.norm(axis))))
                record("soft contact axis", angle, where)
                fn = float(-f @ n_obj)
                moment = m.spin[j, c] * axis
                m_n = abs(float(moment @ n_obj))
                record("torsional friction", np.inf if fn <= 0 else m_n / (m.torsional_friction * fn), where)
    return worst
