"""Contact constraints between hand digits and an object (thesis 3.1.1-3.1.4, 4.2).

A :class:`Contact` ties a material point of a hand body (coefficients
``rho_digit`` in the body's directors) to the object:

``pwof``  (eq. 3.11, as a signed distance): the digit point stays on the object
          surface, free to slide: ``g = gap(q_O, x_digit) = 0`` (1 row).
``hard``  (eq. 3.15): the digit point and the object point ``rho_object``
          coincide: ``x_digit - x_object = 0`` (3 rows).
``soft``  (eq. 3.19): hard, plus no relative rotation about the normal:
          ``t_digit . o_object = 0`` with ``t`` fixed in the digit and ``o`` in
          the object (4 rows).

Contact multipliers ``lam`` enter the DEL equations as ``-dt G_C^T lam``
(eq. 4.33). With that sign, for hard and soft contacts ``lam[:3]`` is the
force the digit exerts on the object (world frame, N), and ``lam[3]`` of a
soft contact is the torsional moment about the normal (N m, up to the scale
of ``t x o``); for PwoF ``lam`` is the normal force magnitude along the
object's outward normal (negative when pushing).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hand_models.contact_geometry import digit_point
from hand_models.objects import default_face
from hand_models.rotations import director_rotation

CONTACT_MODELS = {"pwof": 1, "hard": 3, "soft": 4}


@dataclass(frozen=True)
class Contact:
    """One contact between hand body ``body`` and the object."""

    body: str
    kind: str
    rho_digit: tuple[float, float, float]
    rho_object: tuple[float, float, float]
    face: str | None = None
    t_digit: tuple[float, float, float] | None = None
    o_object: tuple[float, float, float] | None = None

    def __post_init__(self):
        if self.kind not in CONTACT_MODELS:
            raise ValueError(f"contact model {self.kind!r} is not one of {sorted(CONTACT_MODELS)}")
        if self.kind == "soft" and (self.t_digit is None or self.o_object is None):
            raise ValueError("a soft contact needs t_digit and o_object")

    @property
    def rows(self) -> int:
        """Number of constraint rows (and multipliers): 1, 3 or 4."""
        return CONTACT_MODELS[self.kind]


def make_contact(model, obj, q: np.ndarray, q_obj: np.ndarray, body: str, rho_digit, kind: str,
                 face: str | None = None) -> Contact:
    """A contact at the digit point ``rho_digit`` of ``body`` in the current configuration:
    the object point is the coincident one (eq. 3.18); for a soft contact the tangent
    pair is the object's contact frame at that point (``face`` selects a box face)."""
    q_body = np.asarray(q)[model.body_slice(body)]
    x = digit_point(q_body, np.asarray(rho_digit, float))
    rho_obj = obj.coefficients(np.asarray(q_obj, float), x)
    face = face if face is not None else default_face(obj)
    t_dig = o_obj = None
    if kind == "soft":
        frame = obj.contact_frame(np.asarray(q_obj, float), rho_obj, face)
        d_body = director_rotation(q_body)
        d_obj = director_rotation(q_obj)
        t_dig = tuple(d_body.T @ frame[:, 1])
        o_obj = tuple(d_obj.T @ frame[:, 2])
    return Contact(body, kind, tuple(map(float, rho_digit)), tuple(map(float, rho_obj)), face, t_dig, o_obj)


def coincidence_rows(x_digit, obj, q_obj, rho_object):
    """The hard contact's rows (eq. 3.15): the digit point ``x_digit`` (world) minus the object
    point of coefficients ``rho_object`` in configuration ``q_obj``."""
    return x_digit - obj.point(q_obj, rho_object)


def director_vector(q_body, coefficients):
    """The vector ``c1 d1 + c2 d2 + c3 d3`` fixed in a body (its directors ``d_i`` in
    ``q_body[3:12]``): the soft contact's tangents ``t`` and ``o`` of eq. 3.19."""
    return coefficients[0] * q_body[3:6] + coefficients[1] * q_body[6:9] + coefficients[2] * q_body[9:12]


def contact_constraints(model, obj, contacts) -> ca.Function:
    """``g_C(q, q_O)`` stacked over ``contacts`` (eq. 3.21), a CasADi function."""
    q, qo = ca.SX.sym("q", model.nq), ca.SX.sym("q_obj", 12)
    rows = []
    for c in contacts:
        qb = q[model.body_slice(c.body)]
        x = digit_point(qb, ca.DM(c.rho_digit))
        if c.kind == "pwof":
            rows.append(obj.gap(qo, x, c.face))
            continue
        rows.append(coincidence_rows(x, obj, qo, ca.DM(c.rho_object)))
        if c.kind == "soft":
            rows.append(ca.dot(director_vector(qb, c.t_digit), director_vector(qo, c.o_object)))
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    return ca.Function("g_C", [q, qo], [g], ["q", "q_obj"], ["g_C"])
