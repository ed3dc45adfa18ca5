"""Grasped objects as rigid bodies in director coordinates (thesis section 3.4).

An object has the configuration ``q_O = (phi, d1, d2, d3)`` (12 numbers), the
internal constraints of eq. 2.2, a constant 12 x 12 mass matrix, and a contact
surface on which a point is given by its coefficients ``rho`` in the object's
director frame (``x = phi + rho_1 d1 + rho_2 d2 + rho_3 d3``):

=========  ==============================  ====================  ==================
shape      surface (equality)              limits (``h <= 0``)   contact frame
=========  ==============================  ====================  ==================
Box        ``s rho_k - half_k = 0`` on     eq. 3.34: the other   ``n = s d_k``,
           face ``(k, s)`` (eq. 3.33)      two coefficients in   ``t = d_(k+1)``,
                                           the face              ``o = n x t``
Cylinder   ``rho_1^2 + rho_2^2 - r^2``     eq. 3.36:             eq. 3.37
           (eq. 3.35)                      ``|rho_3| <= l``
Sphere     ``|rho|^2 - r^2``               none                  ``n = rho / r``,
                                                                 ``t ~ d3 x n``
=========  ==============================  ====================  ==================

Box faces are named by their outward normal: ``front`` (+d1), ``back``
(-d1), ``right`` (+d2), ``left`` (-d2), ``top`` (+d3) and ``bottom`` (-d3).
(Thesis table 3.1 writes ``n = d3`` for "bottom"; here names follow the
outward normal with d3 up.)

``gap(q_O, x)`` is the signed distance of a world point ``x`` to the surface
(positive outside): exact for a sphere, for the curved surface of a cylinder
while ``|rho_3| <= l``, and for a box face while the point projects into the
face. Every method works on NumPy arrays and on CasADi symbols.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

BOX_FACES = {"front": (0, 1.0), "back": (0, -1.0), "right": (1, 1.0), "left": (1, -1.0),
             "top": (2, 1.0), "bottom": (2, -1.0)}


def _lib(*xs):
    return ca if any(isinstance(x, (ca.SX, ca.MX, ca.DM)) for x in xs) else np


def _split(q_obj):
    """``(phi, d1, d2, d3)`` of an object configuration."""
    return q_obj[0:3], q_obj[3:6], q_obj[6:9], q_obj[9:12]


def _stack(lib, *cols):
    return ca.horzcat(*cols) if lib is ca else np.column_stack(cols)


def _cross(lib, a, b):
    return ca.cross(a, b) if lib is ca else np.cross(a, b)


_SHARPNESS = 2000.0  # 1/m: the smooth maximum of clearance() is within log(n)/2000 m (< 1 mm) of the max


def _smooth_max(values, lib):
    """log-sum-exp maximum (at least the maximum, at most log(n)/_SHARPNESS above it)."""
    if lib is ca:
        v = ca.vertcat(*values)
        top = ca.mmax(v)
        return top + ca.log(ca.sum1(ca.exp(_SHARPNESS * (v - top)))) / _SHARPNESS
    v = np.array([float(x) for x in values])
    top = v.max()
    return top + np.log(np.sum(np.exp(_SHARPNESS * (v - top)))) / _SHARPNESS


class RigidObject:
    """Common part of the object shapes: mass matrix, configuration, world points."""

    mass: float

    def clearance(self, q_obj, x):
        """A smooth measure of how far ``x`` is outside the whole solid (m): positive
        outside, negative inside, zero on the surface up to less than 1 mm (a log-sum-exp
        maximum of the distances to the bounding surfaces). Used to keep points out of the
        object while the hand approaches it."""
        raise NotImplementedError

    @property
    def euler(self) -> np.ndarray:
        """Diagonal of the Euler tensor in the director frame (kg m^2)."""
        raise NotImplementedError

    @property
    def M(self) -> np.ndarray:
        """Constant 12 x 12 mass matrix ``diag(m I, E11 I, E22 I, E33 I)``."""
        return np.diag(np.repeat([self.mass, *self.euler], 3))

    @staticmethod
    def director_q(position, rotation=None) -> np.ndarray:
        """Configuration of the object with centre ``position`` and orientation ``rotation``
        (columns are the directors)."""
        r = np.eye(3) if rotation is None else np.asarray(rotation, float)
        return np.concatenate([np.asarray(position, float), r[:, 0], r[:, 1], r[:, 2]])

    @staticmethod
    def point(q_obj, rho):
        """World position ``phi + sum_I rho_I d_I`` of the material point ``rho``."""
        phi, d1, d2, d3 = _split(q_obj)
        return phi + rho[0] * d1 + rho[1] * d2 + rho[2] * d3

    @staticmethod
    def coefficients(q_obj, x):
        """Coefficients ``rho_I = d_I . (x - phi)`` of a world point."""
        phi, d1, d2, d3 = _split(q_obj)
        r = x - phi
        lib = _lib(q_obj, x)
        dot = ca.dot if lib is ca else np.dot
        out = [dot(d1, r), dot(d2, r), dot(d3, r)]
        return ca.vertcat(*out) if lib is ca else np.array(out)

    def potential(self, q_obj, gravity=(0.0, 0.0, -9.81)):
        """Gravity potential ``-m gravity . phi``."""
        phi = q_obj[0:3]
        return -self.mass * (gravity[0] * phi[0] + gravity[1] * phi[1] + gravity[2] * phi[2])


@dataclass(frozen=True)
class Box(RigidObject):
    """A box with half extents ``(l, b, h)`` along ``d1, d2, d3`` (m) and ``mass`` (kg)."""

    half_extents: tuple[float, float, float]
    mass: float

    @classmethod
    def from_density(cls, half_extents, density: float) -> "Box":
        return cls(tuple(map(float, half_extents)), density * 8 * float(np.prod(half_extents)))

    @property
    def euler(self) -> np.ndarray:
        return self.mass * np.asarray(self.half_extents) ** 2 / 3.0

    def _face(self, face: str):
        try:
            return BOX_FACES[face]
        except KeyError:
            raise ValueError(f"box face {face!r} is not one of {sorted(BOX_FACES)}") from None

    def surface_constraint(self, rho, face: str):
        """Eq. 3.33: the point lies in the plane of ``face``."""
        k, s = self._face(face)
        return s * rho[k] - self.half_extents[k]

    def surface_limits(self, rho, face: str, margin: float = 0.0):
        """Eq. 3.34: the point lies within ``face`` (``h <= 0``), at least ``margin`` (m)
        from its edges."""
        k, _ = self._face(face)
        rows = []
        for j in range(3):
            if j != k:
                inner = self.half_extents[j] - margin
                rows += [rho[j] - inner, -inner - rho[j]]
        return ca.vertcat(*rows) if _lib(rho) is ca else np.array(rows)

    def contact_frame(self, q_obj, rho, face: str):
        """``[n t o]`` at a point of ``face``: outward normal and two tangents."""
        k, s = self._face(face)
        d = _split(q_obj)[1:]
        lib = _lib(q_obj)
        n, t = s * d[k], d[(k + 1) % 3]
        return _stack(lib, n, t, _cross(lib, n, t))

    def gap(self, q_obj, x, face: str):
        """Signed distance of ``x`` to the plane of ``face`` (positive outside)."""
        k, s = self._face(face)
        rho = self.coefficients(q_obj, x)
        return s * rho[k] - self.half_extents[k]

    def clearance(self, q_obj, x):
        rho = self.coefficients(q_obj, x)
        terms = []
        for k in range(3):
            terms += [rho[k] - self.half_extents[k], -rho[k] - self.half_extents[k]]
        return _smooth_max(terms, _lib(q_obj, x))

    def coal_geometry(self):
        import coal

        return coal.Box(*(2 * np.asarray(self.half_extents)))


@dataclass(frozen=True)
class Cylinder(RigidObject):
    """A cylinder of ``radius`` and ``half_length`` along ``d3`` (m) and ``mass`` (kg)."""

    radius: float
    half_length: float
    mass: float

    @classmethod
    def from_density(cls, radius: float, half_length: float, density: float) -> "Cylinder":
        return cls(float(radius), float(half_length), density * np.pi * radius**2 * 2 * half_length)

    @property
    def euler(self) -> np.ndarray:
        return self.mass * np.array([self.radius**2 / 4, self.radius**2 / 4, self.half_length**2 / 3])

    def surface_constraint(self, rho, face: str = "side"):
        """Eq. 3.35: the point lies on the curved surface."""
        return rho[0] ** 2 + rho[1] ** 2 - self.radius**2

    def surface_limits(self, rho, face: str = "side", margin: float = 0.0):
        """Eq. 3.36: the point lies within the length (``h <= 0``), at least ``margin`` (m)
        from the rims of the end faces."""
        inner = self.half_length - margin
        rows = [rho[2] - inner, -inner - rho[2]]
        return ca.vertcat(*rows) if _lib(rho) is ca else np.array(rows)

    def contact_frame(self, q_obj, rho, face: str = "side"):
        """Eq. 3.37: ``n = (rho_1 d1 + rho_2 d2) / r``, ``t = d3``, ``o = n x t``."""
        _, d1, d2, d3 = _split(q_obj)
        lib = _lib(q_obj, rho)
        n = (rho[0] * d1 + rho[1] * d2) / self.radius
        return _stack(lib, n, d3, _cross(lib, n, d3))

    def gap(self, q_obj, x, face: str = "side"):
        """Signed distance of ``x`` to the curved surface (exact while ``|rho_3| <= l``)."""
        rho = self.coefficients(q_obj, x)
        sqrt = ca.sqrt if _lib(q_obj, x) is ca else np.sqrt
        return sqrt(rho[0] ** 2 + rho[1] ** 2) - self.radius

    def clearance(self, q_obj, x):
        lib = _lib(q_obj, x)
        rho = self.coefficients(q_obj, x)
        sqrt = ca.sqrt if lib is ca else np.sqrt
        radial = sqrt(rho[0] ** 2 + rho[1] ** 2 + 1e-12) - self.radius
        return _smooth_max([radial, rho[2] - self.half_length, -rho[2] - self.half_length], lib)

    def coal_geometry(self):
        import coal

        return coal.Cylinder(self.radius, 2 * self.half_length)


@dataclass(frozen=True)
class Sphere(RigidObject):
    """A sphere of ``radius`` (m) and ``mass`` (kg)."""

    radius: float
    mass: float

    @classmethod
    def from_density(cls, radius: float, density: float) -> "Sphere":
        return cls(float(radius), density * 4 / 3 * np.pi * radius**3)

    @property
    def euler(self) -> np.ndarray:
        return np.full(3, self.mass * self.radius**2 / 5)

    def surface_constraint(self, rho, face: str = "surface"):
        """The point lies on the sphere: ``|rho|^2 - r^2 = 0``."""
        return rho[0] ** 2 + rho[1] ** 2 + rho[2] ** 2 - self.radius**2

    def surface_limits(self, rho, face: str = "surface", margin: float = 0.0):
        """No limits on a sphere (an empty vector): it has no edges."""
        return ca.SX(0, 1) if _lib(rho) is ca else np.zeros(0)

    def contact_frame(self, q_obj, rho, face: str = "surface"):
        """``n = rho / r`` in the world, ``t`` along ``d3 x n`` (undefined at the poles
        ``rho || d3``), ``o = n x t``."""
        _, d1, d2, d3 = _split(q_obj)
        lib = _lib(q_obj, rho)
        n = (rho[0] * d1 + rho[1] * d2 + rho[2] * d3) / self.radius
        t = _cross(lib, d3, n)
        t = t / (ca.norm_2(t) if lib is ca else np.linalg.norm(t))
        return _stack(lib, n, t, _cross(lib, n, t))

    def gap(self, q_obj, x, face: str = "surface"):
        """Signed distance of ``x`` to the sphere."""
        r = x - q_obj[0:3]
        norm = ca.norm_2(r) if _lib(q_obj, x) is ca else np.linalg.norm(r)
        return norm - self.radius

    def clearance(self, q_obj, x):
        return self.gap(q_obj, x)

    def coal_geometry(self):
        import coal

        return coal.Sphere(self.radius)


def default_face(obj) -> str:
    """The face name used when a contact names none: "right" (+d2) of a box, the
    curved "side" of a cylinder, the "surface" of a sphere."""
    if isinstance(obj, Box):
        return "right"
    return "side" if isinstance(obj, Cylinder) else "surface"
