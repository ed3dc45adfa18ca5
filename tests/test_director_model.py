"""The director model against Pinocchio: kinematics, constraints, energies (issue 2 acceptance)."""

import numpy as np
import pinocchio as pin
import pytest

from conftest import MODEL_NAMES

N_SAMPLES = 8


def _samples(model, rng):
    for _ in range(N_SAMPLES):
        theta = model.random_theta(rng)
        yield theta, model.director_q(theta)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_nodal_reparameterisation_is_exact(models, rng, name):
    """Fd(du, q(theta)) == q(theta (+) du): the increment is the joint-angle increment."""
    model = models(name)
    for theta, q in _samples(model, rng):
        du = 0.3 * rng.standard_normal(model.nu)
        q_next = np.asarray(model.Fd(du, q)).ravel()
        np.testing.assert_allclose(q_next, model.director_q(model.integrate(theta, du)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["two_finger", "allegro"])
def test_fixed_base_increment_is_plain_addition(models, rng, name):
    """For a fixed base with revolute joints, u has Pinocchio's meaning: theta + du."""
    model = models(name)
    theta = model.random_theta(rng)
    du = 0.2 * rng.standard_normal(model.nu)
    q_next = np.asarray(model.Fd(du, model.director_q(theta))).ravel()
    np.testing.assert_allclose(q_next, model.director_q(theta + du), atol=1e-12)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_constraints_hold_and_P_spans_their_null_space(models, rng, name):
    model = models(name)
    assert model.nq - model.m == model.nu
    for _, q in _samples(model, rng):
        assert np.max(np.abs(np.asarray(model.g(q)))) < 1e-12
        G, P = np.asarray(model.G(q)), np.asarray(model.P(q))
        assert G.shape == (model.m, model.nq) and P.shape == (model.nq, model.nu)
        assert np.max(np.abs(G @ P)) < 1e-12
        assert np.linalg.matrix_rank(P) == model.nu
        assert np.linalg.matrix_rank(G) == model.m  # constraints independent: null space is exactly range(P)
        np.testing.assert_allclose(P.T @ np.asarray(model.Bt(q)), np.eye(model.nu), atol=1e-12)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_null_space_matrix_is_the_velocity_map(models, rng, name):
    """P nu equals the central finite difference of Pinocchio-based director configurations."""
    model = models(name)
    theta = model.random_theta(rng)
    P = np.asarray(model.P(model.director_q(theta)))
    h = 1e-6
    for k in rng.choice(model.nu, size=min(model.nu, 6), replace=False):
        e = np.zeros(model.nu)
        e[k] = h
        fd = (model.director_q(model.integrate(theta, e)) - model.director_q(model.integrate(theta, -e))) / (2 * h)
        np.testing.assert_allclose(P[:, k], fd, atol=1e-8)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_energies_match_pinocchio(models, rng, name):
    """1/2 (P nu)^T M (P nu) == 1/2 v^T CRBA(theta) v and V(q) == Pinocchio's potential energy."""
    model = models(name)
    data = model.pin_model.createData()
    for theta, q in _samples(model, rng):
        v = rng.standard_normal(model.nu)
        qdot = np.asarray(model.P(q)) @ model.velocity_from_pinocchio(theta, v)
        ke = 0.5 * qdot @ model.M @ qdot
        ke_pin = 0.5 * v @ pin.crba(model.pin_model, data, theta) @ v
        assert abs(ke - ke_pin) <= 1e-10 * ke_pin
        assert float(model.V(q)) == pytest.approx(pin.computePotentialEnergy(model.pin_model, data, theta),
                                                  rel=1e-12, abs=1e-12)


def test_two_finger_counts(models):
    """Thesis chapter 3: 13 DoF; with the index metacarpal merged into the wrist, 8 bodies,
    l = 96, m = 83 (the thesis' 9 bodies give l = 108, m = 95)."""
    model = models("two_finger")
    assert (model.nb, model.nq, model.m, model.nu) == (8, 96, 83, 13)
    kinds = {j.name: j.kind for j in model.moving_joints}
    assert kinds == {
        "forearm": "cardan", "wrist": "cardan", "index_mcp": "cardan", "index_pip": "revolute",
        "index_dip": "revolute", "thumb_cmc": "nino", "thumb_mcp": "nino", "thumb_ip": "revolute",
    }
    assert model.m - 6 * model.nb == 4 + 4 + 4 + 5 + 5 + 4 + 4 + 5


def test_full_hand_counts(models):
    model = models("full_hand")
    assert model.floating_base and model.nu == 27 and model.nb == 16
    assert model.moving_joints[0].kind == "free"


def test_the_mounted_full_hand_is_the_free_hand_held_by_six_joints(models, rng):
    """load_hand(mounted=True): the free wrist becomes three translations and three rotations
    (nq = nv = 27, Pinocchio's own joints); the director model is the free hand's (the same
    bodies, constraints and mass matrix), and a mount configuration and the free-flyer
    configuration of the same palm pose give the same director configuration."""
    free, mounted = models("full_hand"), models("full_hand_mounted")
    assert mounted.floating_base and mounted.moving_joints[0].kind == "free"
    assert (mounted.nb, mounted.nq, mounted.m, mounted.nu) == (free.nb, free.nq, free.m, free.nu)
    assert mounted.pin_model.nq == mounted.pin_model.nv == 27
    assert mounted.moving_joints[0].urdf_joints == tuple(f"wrist_free_{s}" for s in ("x", "y", "z", "rz", "ry", "rx"))
    np.testing.assert_array_equal(mounted.M, free.M)
    theta = mounted.random_theta(rng)
    data = mounted.pin_model.createData()
    pin.forwardKinematics(mounted.pin_model, data, theta)
    palm = data.oMi[mounted.bodies[0].pin_joint]
    theta_free = pin.neutral(free.pin_model)
    theta_free[:7] = pin.SE3ToXYZQUAT(free.pin_model.jointPlacements[1].inverse() * palm)
    names = [mounted.pin_model.names[j] for j in range(7, mounted.pin_model.njoints)]
    for name, value in zip(names, theta[6:]):
        theta_free[free.pin_model.joints[free.pin_model.getJointId(name)].idx_q] = value
    np.testing.assert_allclose(mounted.director_q(theta), free.director_q(theta_free), atol=1e-14)


def test_nino_constraints_survive_repeated_updates(models, rng):
    """Eq. 2.6 stays satisfied along a long chain of Fd updates (no drift off the manifold)."""
    model = models("two_finger")
    q = model.director_q(model.theta_ref)
    for _ in range(200):
        q = np.asarray(model.Fd(0.05 * rng.standard_normal(model.nu), q)).ravel()
    g = np.asarray(model.g(q)).ravel()
    assert np.max(np.abs(g)) < 1e-12
    # the rows of the two nino joints in particular
    offset = 6 * model.nb
    for joint in model.moving_joints:
        rows = slice(offset, offset + joint.n_constraints)
        if joint.kind == "nino":
            assert np.max(np.abs(g[rows])) < 1e-12
        offset += joint.n_constraints


def test_thumb_axes_are_neither_intersecting_nor_orthogonal(models):
    model = models("two_finger")
    for name in ("thumb_cmc", "thumb_mcp"):
        joint = model.joint(name)
        n1, n2 = joint.axes
        distance = np.linalg.norm(joint.points[1] - joint.points[0])
        assert distance > 1e-3, f"{name} axes intersect"
        assert abs(n1 @ n2) > 0.05, f"{name} axes are orthogonal"
    cmc = model.joint("thumb_cmc")
    # Hollister as encoded in AMMR: 101.7 deg between the CMC axes, common normal 10.3 mm at HL = 0.182 m
    assert np.degrees(np.arccos(cmc.axes[0] @ cmc.axes[1])) == pytest.approx(101.7, abs=1e-6)
    assert np.linalg.norm(cmc.points[1] - cmc.points[0]) == pytest.approx(0.0103 * 0.188 / 0.182, rel=1e-9)


def test_cardan_angles_recover_the_joint_angles(models, rng):
    """Eq. 4.36 on the finger: MCP (flexion about x, then abduction about y) gives (a, b, 0),
    PIP gives (a, 0, 0)."""
    model = models("two_finger")
    theta = model.random_theta(rng)
    angles = np.asarray(model.joint_angles(model.director_q(theta))).reshape(-1, 3)
    order = [j.name for j in model.moving_joints if j.kind != "free"]
    mcp, pip = model.joint("index_mcp"), model.joint("index_pip")
    np.testing.assert_allclose(angles[order.index("index_mcp")], [*theta[mcp.dofs], 0.0], atol=1e-12)
    np.testing.assert_allclose(angles[order.index("index_pip")], [theta[pip.dofs][0], 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("name", ["two_finger", "full_hand"])
def test_mass_properties_are_those_of_the_collision_solids(models, name):
    """Each digit's mass and Euler tensor equal those of a uniform cylinder of the URDF's collision
    geometry at 1100 kg/m^3 (computed here from radius and length, independently of the URDF inertia)."""
    model = models(name)
    digits = [b for b in model.bodies if b.cylinder is not None and "forearm" not in b.link]
    assert len(digits) == {"two_finger": 6, "full_hand": 15}[name]
    for body in digits:
        r, half = body.cylinder
        mass = 1100.0 * np.pi * r**2 * 2 * half
        assert body.mass == pytest.approx(mass, rel=1e-8)
        np.testing.assert_allclose(body.euler, mass * np.array([r**2 / 4, r**2 / 4, half**2 / 3]), rtol=1e-7)


def test_theta_from_director_q_inverts_director_q(models, rng):
    model = models("two_finger")
    theta = model.random_theta(rng)
    np.testing.assert_allclose(model.theta_from_director_q(model.director_q(theta)), theta, atol=1e-10)


@pytest.mark.parametrize("gap", [2e-3, -1e-3])
def test_signed_distances_to_a_sphere_beside_a_phalanx(models, rng, gap):
    """A sphere of radius R centred at D = r + R + gap beside a phalanx cylinder of radius r
    (off its axis, at mid-length) is ``gap`` away from it, negative inside (analytic)."""
    import coal

    model = models("two_finger")
    theta = pin.randomConfiguration(model.pin_model)
    data, gdata = model.pin_model.createData(), model.pin_geometry.createData()
    pin.updateGeometryPlacements(model.pin_model, data, model.pin_geometry, gdata, theta)
    i = model.pin_geometry.getGeometryId("index_middle_0")
    r, radius = model.pin_geometry.geometryObjects[i].geometry.radius, 0.01
    direction = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])  # across the cylinder axis (z)
    centre = gdata.oMg[i].act((r + radius + gap) * direction)
    out = model.signed_distances(theta, coal.Sphere(radius), np.eye(3), centre)
    assert out["index_middle_0"] == pytest.approx(gap, abs=1e-6)
    assert set(out) == {go.name for go in model.pin_geometry.geometryObjects}
    only = model.signed_distances(theta, coal.Sphere(radius), np.eye(3), centre, kind=coal.Box)
    assert set(only) == {"palm_0"}
