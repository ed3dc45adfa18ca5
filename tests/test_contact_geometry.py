"""Objects and digit surfaces: gap functions against coal, frames, mass properties (issue 2)."""

import casadi as ca
import coal
import numpy as np
import pytest

from hand_models import Box, Cylinder, Sphere, digit_point, digit_surface_constraint, digit_surface_limits
from hand_models.rotations import exp_so3

OBJECTS = {
    "box": (Box((0.03, 0.02, 0.04), 0.1), "right"),
    "cylinder": (Cylinder(0.015, 0.05, 0.08), "side"),
    "sphere": (Sphere(0.025, 0.06), "surface"),
}


def _transform(rot, pos):
    return coal.Transform3s(rot, pos)


def _digit_pose_near(obj, face, q_obj, rng, radius, half_length):
    """A digit cylinder hovering 1-10 mm outside the surface, roughly tangent to it."""
    phi_o, d = q_obj[:3], q_obj[3:].reshape(3, 3).T
    if isinstance(obj, Box):
        k, s = {"right": (1, 1.0)}[face]
        normal = s * d[:, k]
        anchor = phi_o + normal * obj.half_extents[k] + d @ (rng.uniform(-0.4, 0.4, 3) * np.asarray(obj.half_extents)) * (np.arange(3) != k)
    elif isinstance(obj, Cylinder):
        a = rng.uniform(0, 2 * np.pi)
        normal = np.cos(a) * d[:, 0] + np.sin(a) * d[:, 1]
        anchor = phi_o + obj.radius * normal + rng.uniform(-0.3, 0.3) * obj.half_length * d[:, 2]
    else:
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        anchor = phi_o + obj.radius * normal
    gap = rng.uniform(0.001, 0.01)
    # digit axis tangent to the surface, tilted a little
    tangent = np.cross(normal, rng.normal(size=3))
    tangent /= np.linalg.norm(tangent)
    axis = tangent + 0.2 * rng.uniform(-1, 1) * normal
    axis /= np.linalg.norm(axis)
    x = np.cross(axis, normal)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(axis, x), axis])
    centre = anchor + (gap + radius) * normal
    return np.concatenate([centre, rot[:, 0], rot[:, 1], rot[:, 2]]), rot, centre


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_gap_at_the_nearest_digit_point_equals_coal_distance(kind, rng):
    """The CasADi gap evaluated at the digit's nearest point equals coal's distance, and no
    sampled point of the digit surface has a smaller gap (the gap is a distance)."""
    obj, face = OBJECTS[kind]
    radius, half = 0.008, 0.012
    x_sym = ca.SX.sym("x", 3)
    qo_sym = ca.SX.sym("qo", 12)
    gap_fn = ca.Function("gap", [qo_sym, x_sym], [obj.gap(qo_sym, x_sym, face)])
    digit = coal.Cylinder(radius, 2 * half)
    for _ in range(10):
        q_obj = Box.director_q(rng.uniform(-0.1, 0.1, 3), exp_so3(rng.normal(size=3)))
        q_dig, rot, centre = _digit_pose_near(obj, face, q_obj, rng, radius, half)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_nearest_points = True
        req.gjk_tolerance = 1e-12  # default 1e-6 is coarser than the comparison
        dist = coal.distance(obj.coal_geometry(), _transform(q_obj[3:].reshape(3, 3).T, q_obj[:3]),
                             digit, _transform(rot, centre), req, res)
        nearest = res.getNearestPoint2()
        rho = rot.T @ (nearest - centre)
        # coal's nearest point lies on the digit's curved surface or rim (to GJK precision, < 1 um)
        assert abs(digit_surface_constraint(rho, radius)) / (2 * radius) < 1e-6
        x = digit_point(q_dig, rho)
        assert float(gap_fn(q_obj, x)) == pytest.approx(dist, abs=1e-7)
        # independent check: sampled points of the digit surface are never closer
        a = rng.uniform(0, 2 * np.pi, 400)
        z = rng.uniform(-half, half, 400)
        pts = centre[:, None] + rot @ np.vstack([radius * np.cos(a), radius * np.sin(a), z])
        sampled = float(np.min(np.asarray(gap_fn.map(pts.shape[1])(q_obj, pts))))
        assert sampled >= dist - 1e-7


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_contact_frame_is_orthonormal_and_normal_is_the_gap_gradient(kind, rng):
    obj, face = OBJECTS[kind]
    q_obj = Box.director_q(rng.uniform(-0.1, 0.1, 3), exp_so3(rng.normal(size=3)))
    x_sym = ca.SX.sym("x", 3)
    grad = ca.Function("grad", [x_sym], [ca.gradient(obj.gap(ca.DM(q_obj), x_sym, face), x_sym)])
    for _ in range(5):
        if isinstance(obj, Box):
            rho = rng.uniform(-1, 1, 3) * np.asarray(obj.half_extents)
            rho[1] = obj.half_extents[1]
        elif isinstance(obj, Cylinder):
            a = rng.uniform(0, 2 * np.pi)
            rho = np.array([obj.radius * np.cos(a), obj.radius * np.sin(a), rng.uniform(-1, 1) * obj.half_length])
        else:
            rho = rng.normal(size=3)
            rho *= obj.radius / np.linalg.norm(rho)
        assert abs(obj.surface_constraint(rho, face)) < 1e-15
        assert np.all(obj.surface_limits(rho, face) <= 1e-15)
        frame = obj.contact_frame(q_obj, rho, face)
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
        assert np.linalg.det(frame) == pytest.approx(1.0)
        x = obj.point(q_obj, rho)
        np.testing.assert_allclose(np.asarray(grad(x)).ravel(), frame[:, 0], atol=1e-12)
        np.testing.assert_allclose(obj.coefficients(q_obj, x), rho, atol=1e-14)


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_object_mass_matrix_matches_numerical_integration(kind):
    """Euler tensor diag(int x_I^2 dm) by midpoint quadrature on a grid over the solid."""
    obj, _ = OBJECTS[kind]
    n = 120
    ext = {"box": np.asarray(obj.half_extents) if kind == "box" else None,
           "cylinder": np.array([obj.radius, obj.radius, obj.half_length]) if kind == "cylinder" else None,
           "sphere": np.full(3, obj.radius) if kind == "sphere" else None}[kind]
    axes = [(np.arange(n) + 0.5) / n * 2 * e - e for e in ext]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    if kind == "box":
        inside = np.ones_like(x, bool)
    elif kind == "cylinder":
        inside = x**2 + y**2 <= obj.radius**2
    else:
        inside = x**2 + y**2 + z**2 <= obj.radius**2
    dm = obj.mass / inside.sum()
    euler = np.array([(c[inside] ** 2).sum() * dm for c in (x, y, z)])
    np.testing.assert_allclose(obj.euler, euler, rtol=2e-3)
    np.testing.assert_allclose(np.diag(obj.M), np.repeat([obj.mass, *obj.euler], 3))


def test_digit_surface_limits_and_constraint_are_casadi_differentiable():
    rho = ca.SX.sym("rho", 3)
    h = digit_surface_limits(rho, [-1, -1, -0.01], [1, 0.0, 0.01])
    g = digit_surface_constraint(rho, 0.008)
    jac = ca.Function("j", [rho], [ca.jacobian(ca.vertcat(g, h), rho)])
    J = np.asarray(jac([0.008, 0.0, 0.0]))
    np.testing.assert_allclose(J[0], [0.016, 0.0, 0.0])
    np.testing.assert_allclose(J[1:4], np.eye(3))
    np.testing.assert_allclose(digit_surface_limits(np.array([0.0, 0.5, 0.0]), [-1, -1, -0.01], [1, 0.0, 0.01]),
                               [-1, 0.5, -0.01, -1, -1.5, -0.01])
