"""Contact points and surfaces on the digits (thesis section 3.3, eq. 3.31-3.32, 4.38).

A point of a body has coefficients ``rho`` in the body's director frame,
``x = phi + rho_1 d1 + rho_2 d2 + rho_3 d3``. A digit touches an object with the
surface of a link's collision primitive, in the same coefficients:

- :class:`CylinderSurface`: the thesis' phalanx, a cylinder of radius ``r`` and half
  length ``l`` along ``d3`` through the centre of mass (``Body.cylinder``, the
  generated hands): ``rho_1^2 + rho_2^2 = r^2`` (eq. 3.31), normal
  ``(rho_1 d1 + rho_2 d2) / r`` (eq. 4.38).
- :class:`SphereSurface`: a fingertip sphere of radius ``r`` centred at ``c`` (a robot
  hand's tip link, fixed to the distal body): ``|rho - c|^2 = r^2``, normal
  ``D (rho - c) / r``.
- :class:`BoxFaceSurface`: a face of a link's collision box (the palm), the plane
  ``n . (rho - c) = a`` within the face, normal ``D n``.

:func:`contact_surface` reads the surface of a link from the hand's collision geometry;
:func:`clearance_spheres` covers every collision primitive of a link with spheres (in the
same coefficients) whose clearance from an object keeps the primitive out of it. Functions
work on NumPy arrays and CasADi symbols.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

# m: a box link is covered by spheres whose union reaches this far beyond its broad faces
# (``clearance_spheres``; the contact bodies, and 5 mm for the rest of the hand, which keeps
# away from the object: 6 spheres instead of 30 on the Allegro phalanx link_2.0)
BOX_COVER_BULGE = 1e-3
BOX_COVER_BULGE_AWAY = 5e-3


def digit_point(q_body, rho):
    """World position of the material point ``rho`` of a body with configuration ``q_body`` (12)."""
    return q_body[0:3] + rho[0] * q_body[3:6] + rho[1] * q_body[6:9] + rho[2] * q_body[9:12]


def digit_surface_constraint(rho, radius: float):
    """Eq. 3.31: ``rho_1^2 + rho_2^2 - r^2 = 0`` puts the point on the digit cylinder."""
    return rho[0] ** 2 + rho[1] ** 2 - radius**2


def digit_surface_limits(rho, lower, upper):
    """Eq. 3.32 as ``h <= 0``: ``[rho - upper; lower - rho]`` keeps the point in the
    area ``lower <= rho <= upper`` of the digit (e.g. ``rho_3`` within the length,
    ``rho_2 <= 0`` for the palmar side of a finger whose d2 points dorsally)."""
    if isinstance(rho, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(rho - ca.DM(upper), ca.DM(lower) - rho)
    rho = np.asarray(rho, float)
    return np.concatenate([rho - np.asarray(upper, float), np.asarray(lower, float) - rho])


@dataclass(frozen=True)
class CylinderSurface:
    """The phalanx cylinder along ``d3`` through the centre of mass (eq. 3.31, 4.38)."""

    radius: float
    half_length: float
    kind = "cylinder"

    def surface_row(self, rho):
        """``= 0`` on the surface (eq. 3.31)."""
        return digit_surface_constraint(rho, self.radius)

    def normal(self, q_body, rho):
        """The outward unit normal at the surface point ``rho`` (world; eq. 4.38)."""
        return (rho[0] * q_body[3:6] + rho[1] * q_body[6:9]) / self.radius

    def point_towards(self, target: np.ndarray) -> np.ndarray:
        """The surface point nearest the point ``target`` (director coefficients; the pulp,
        ``-d2``, if ``target`` is on the axis)."""
        radial = np.asarray(target[:2], float)
        radial = radial if np.linalg.norm(radial) > 1e-9 else np.array([0.0, -1.0])
        return np.array([*(self.radius * radial / np.linalg.norm(radial)), target[2]])


@dataclass(frozen=True)
class SphereSurface:
    """A sphere of ``radius`` centred at ``centre`` (director coefficients of its body)."""

    centre: tuple[float, float, float]
    radius: float
    kind = "sphere"

    def surface_row(self, rho):
        """``= 0`` on the surface: ``|rho - c|^2 - r^2``."""
        c = self.centre
        return (rho[0] - c[0]) ** 2 + (rho[1] - c[1]) ** 2 + (rho[2] - c[2]) ** 2 - self.radius**2

    def normal(self, q_body, rho):
        """The outward unit normal at the surface point ``rho`` (world): ``D (rho - c) / r``."""
        c = self.centre
        return ((rho[0] - c[0]) * q_body[3:6] + (rho[1] - c[1]) * q_body[6:9]
                + (rho[2] - c[2]) * q_body[9:12]) / self.radius

    def point_towards(self, target: np.ndarray) -> np.ndarray:
        """The surface point nearest the point ``target`` (director coefficients; towards
        ``-d2`` if ``target`` is the centre)."""
        d = np.asarray(target, float) - np.asarray(self.centre)
        d = d if np.linalg.norm(d) > 1e-9 else np.array([0.0, -1.0, 0.0])
        return np.asarray(self.centre) + self.radius * d / np.linalg.norm(d)


@dataclass(frozen=True)
class BoxFaceSurface:
    """The face of a collision box whose outward normal is ``axis`` (director coefficients):
    the plane ``axis . (rho - centre) = half_extent``, within ``lower <= rho <= upper`` (the
    box's extent; the box is aligned with the body's directors)."""

    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    half_extent: float
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    kind = "box"

    def surface_row(self, rho):
        """``= 0`` on the face's plane."""
        n, c = self.axis, self.centre
        return sum(n[i] * (rho[i] - c[i]) for i in range(3) if n[i]) - self.half_extent

    def normal(self, q_body, rho):
        """The face's outward unit normal (world), the same at every point of it."""
        n = self.axis
        return n[0] * q_body[3:6] + n[1] * q_body[6:9] + n[2] * q_body[9:12]

    def point_towards(self, target: np.ndarray) -> np.ndarray:
        """The point of the face nearest the point ``target`` (director coefficients)."""
        n, c = np.asarray(self.axis), np.asarray(self.centre)
        t = np.asarray(target, float)
        return np.clip(t - (n @ (t - c) - self.half_extent) * n, self.lower, self.upper)


BOX_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _box_face(model, link: str, go, face: str | None) -> BoxFaceSurface:
    """The face ``face`` (of :data:`BOX_FACES`, in the box's own frame, the URDF collision
    origin's) of the collision box ``go`` of ``link``."""
    if face not in BOX_FACES:
        raise ValueError(f"hand {model.name!r}: link {link!r} touches with a box; the contact needs digit_face, "
                         f"one of {', '.join(BOX_FACES)} (the face in the box's own frame), got {face!r}")
    body = model.body(link)
    rotation = body.principal_axes.T @ go.placement.rotation  # box axes in director coefficients
    if np.max(np.abs(np.abs(rotation) - np.round(np.abs(rotation)))) > 1e-9:
        raise ValueError(f"hand {model.name!r}: the collision box of {link!r} is not aligned with the body's "
                         "principal axes of inertia, which a box contact surface needs")
    centre = _in_directors(body, go.placement.translation)
    k, sign = "xyz".index(face[1]), 1.0 if face[0] == "+" else -1.0
    half = np.asarray(go.geometry.halfSide, float)
    reach = np.abs(rotation) @ half  # the box's half extents along the directors
    return BoxFaceSurface(tuple(float(v) for v in centre), tuple(float(v) for v in sign * rotation[:, k]),
                          float(half[k]), tuple(float(v) for v in centre - reach), tuple(float(v) for v in centre + reach))


def _link_geometries(model, link: str) -> list:
    """The collision geometry objects attached to URDF link ``link``."""
    frames = model.pin_model.frames
    return [go for go in model.pin_geometry.geometryObjects if frames[go.parentFrame].name == link]


def _in_directors(body, translation: np.ndarray) -> np.ndarray:
    """Director coefficients of a point given in the body's joint frame."""
    return body.principal_axes.T @ (np.asarray(translation, float) - body.com)


def contact_surface(model, link: str, face: str | None = None) -> CylinderSurface | SphereSurface | BoxFaceSurface:
    """The surface with which link ``link`` touches objects: its one collision primitive, a
    cylinder along the body's ``d3`` through its centre of mass, a sphere, or the face
    ``face`` of a box (:data:`BOX_FACES`). The error names the link and what it has."""
    import coal

    body = model.body(link)
    objs = _link_geometries(model, link)
    if len(objs) == 1 and isinstance(objs[0].geometry, coal.Box):
        return _box_face(model, link, objs[0], face)
    if face is not None:
        raise ValueError(f"hand {model.name!r}: digit_face {face!r} is for a box, and link {link!r} has "
                         + ", ".join(type(go.geometry).__name__ for go in objs))
    if len(objs) == 1 and isinstance(objs[0].geometry, coal.Sphere):
        centre = _in_directors(body, objs[0].placement.translation)
        return SphereSurface(tuple(float(v) for v in centre), float(objs[0].geometry.radius))
    if len(objs) == 1 and body.link == link and body.cylinder is not None:
        return CylinderSurface(*body.cylinder)
    kinds = [type(go.geometry).__name__ for go in objs] or ["no collision geometry"]
    raise ValueError(f"hand {model.name!r}: link {link!r} has no contact surface: a contact needs one collision "
                     "cylinder along the body's d3 through its centre of mass, one sphere or one box; it has "
                     + ", ".join(kinds))


def clearance_spheres(model, link: str, depth: float, bulge: float = BOX_COVER_BULGE) -> list[tuple[np.ndarray, float]]:
    """Spheres (director coefficients of the centre, radius) that cover the collision
    primitives of ``link``: an object clear of every sphere is clear of the link.

    A cylinder or capsule: spheres of its radius on its axis, spaced so that an edge of the
    object between two of them enters the primitive by at most ``depth`` (the phalanx rows
    of the thesis' clearance); for the cylinder along ``d3`` through the centre of mass the
    centres are exactly ``(0, 0, s)``. A sphere: itself. A box: spheres of radius
    ``a + bulge`` on its mid-plane (normal to its thinnest side, half-thickness ``a``), on a
    grid of spacing ``s <= sqrt(2) sqrt((a + bulge)^2 - a^2)`` inset by ``s / 2`` from the
    edges, so that every point of the box lies in one. The union reaches ``bulge`` beyond the
    box's two broad faces and ``a + bulge - s / 2`` beyond the narrow ones (a conservative
    clearance there)."""
    import coal

    body = model.body(link)
    out = []
    for go in _link_geometries(model, link):
        shape, placement = go.geometry, go.placement
        if isinstance(shape, (coal.Cylinder, coal.Capsule)):
            radius, half = float(shape.radius), float(shape.halfLength)
            spacing = 2.0 * np.sqrt(2.0 * radius * depth - depth**2)
            steps = np.linspace(-1.0, 1.0, int(np.ceil(2.0 * half / spacing)) + 1)
            if body.link == link and body.cylinder is not None:
                out += [(np.array([0.0, 0.0, s * half]), radius) for s in steps]
            else:
                centre = _in_directors(body, placement.translation)
                axis = body.principal_axes.T @ placement.rotation[:, 2]
                out += [(centre + s * half * axis, radius) for s in steps]
        elif isinstance(shape, coal.Sphere):
            out.append((_in_directors(body, placement.translation), float(shape.radius)))
        elif isinstance(shape, coal.Box):
            half = np.asarray(shape.halfSide, float)
            thin = int(np.argmin(half))
            a = half[thin]
            radius = a + bulge
            spacing = np.sqrt(2.0) * np.sqrt(radius**2 - a**2)  # a square cell's corner is within the sphere
            inset = spacing / 2  # the outer centres this far inside the box's edges still cover its corners
            axes = [j for j in range(3) if j != thin]
            grids = [np.linspace(-(half[j] - inset), half[j] - inset, int(np.ceil(2.0 * (half[j] - inset) / spacing)) + 1)
                     if half[j] > inset else np.zeros(1) for j in axes]
            for u in grids[0]:
                for v in grids[1]:
                    local = np.zeros(3)
                    local[axes[0]], local[axes[1]] = u, v
                    out.append((_in_directors(body, placement.translation + placement.rotation @ local), radius))
        else:
            raise ValueError(f"hand {model.name!r}: link {link!r} has a {type(shape).__name__} collision geometry; "
                             "the clearance rows cover cylinders, capsules, spheres and boxes")
    return out


def sphere_centre(q_body, coefficients: np.ndarray):
    """World position of a clearance sphere's centre (``digit_point`` without zero terms,
    so that the cylinder's rows are ``phi + s d3``)."""
    x = q_body[0:3]
    for i, c in enumerate(coefficients):
        if c != 0.0:
            x = x + float(c) * q_body[3 + 3 * i:6 + 3 * i]
    return x
