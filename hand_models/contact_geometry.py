"""Contact points on the digits (thesis section 3.3, eq. 3.31-3.32).

A digit is a body whose collision geometry is a cylinder of radius ``r`` and
half length ``l`` along its third director, centred at its centre of mass
(``Body.cylinder``). A point on it has coefficients ``rho`` in the body's
director frame, ``x = phi + rho_1 d1 + rho_2 d2 + rho_3 d3``. Functions work
on NumPy arrays and CasADi symbols.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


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
