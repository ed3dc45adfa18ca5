"""Digit contact surfaces and clearance covers from the collision geometry
(hand_models.contact_geometry), checked against coal and finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from hand_models import load_hand
from hand_models.contact_geometry import (CylinderSurface, SphereSurface, clearance_spheres, contact_surface,
                                          digit_point)


@pytest.fixture(scope="module")
def allegro():
    return load_hand("allegro")


def _placed(model, theta, link):
    """World placement (coal's view: Pinocchio's geometry placement) of the link's primitive."""
    pm, geom = model.pin_model, model.pin_geometry
    data, gdata = pm.createData(), geom.createData()
    pin.updateGeometryPlacements(pm, data, geom, gdata, theta)
    i = next(i for i, go in enumerate(geom.geometryObjects) if pm.frames[go.parentFrame].name == link)
    return geom.geometryObjects[i].geometry, gdata.oMg[i]


def test_a_fingertip_sphere_is_where_pinocchio_places_it(allegro):
    """The sphere of link_3.0_tip, in the directors of the distal body it is fixed to: its
    surface points are one radius from Pinocchio's placement of the sphere, and the normal is
    the unit direction from that centre, at a random posture."""
    surface = contact_surface(allegro, "link_3.0_tip")
    assert isinstance(surface, SphereSurface) and surface.radius == pytest.approx(0.012)
    rng = np.random.default_rng(3)
    pm = allegro.pin_model
    theta = pm.lowerPositionLimit + rng.random(pm.nq) * (pm.upperPositionLimit - pm.lowerPositionLimit)
    q = allegro.director_q(theta)
    qb = q[allegro.body_slice("link_3.0_tip")]
    shape, placed = _placed(allegro, theta, "link_3.0_tip")
    for _ in range(5):
        u = rng.normal(size=3)
        rho = np.asarray(surface.centre) + surface.radius * u / np.linalg.norm(u)
        assert surface.surface_row(rho) == pytest.approx(0.0, abs=1e-15)
        x = digit_point(qb, rho)
        assert np.linalg.norm(x - placed.translation) == pytest.approx(shape.radius, abs=1e-12)
        np.testing.assert_allclose(surface.normal(qb, rho), (x - placed.translation) / shape.radius, atol=1e-12)


def test_the_generated_phalanx_is_the_thesis_cylinder():
    model = load_hand("two_finger")
    surface = contact_surface(model, "index_distal")
    assert isinstance(surface, CylinderSurface)
    assert (surface.radius, surface.half_length) == model.body("index_distal").cylinder
    # the cylinder's clearance spheres sit on d3 exactly: the rows are phi + s d3
    assert all(c[0] == 0.0 and c[1] == 0.0 for c, _ in clearance_spheres(model, "index_distal", 0.5e-3))


def test_a_link_without_a_primitive_to_touch_with_is_named(allegro):
    with pytest.raises(ValueError, match="link 'link_3.0' touches with a box; the contact needs digit_face"):
        contact_surface(allegro, "link_3.0")
    with pytest.raises(ValueError, match="digit_face '-y' is for a box, and link 'link_3.0_tip' has Sphere"):
        contact_surface(allegro, "link_3.0_tip", "-y")
    with pytest.raises(KeyError, match="no body 'no_link'"):
        contact_surface(allegro, "no_link")


def test_the_palm_face_is_a_contact_plane():
    """The full hand's palm box, face -y (palmar): points on the plane of that face (coal: zero
    signed distance from the box where they are inside the face), the normal the box's -y axis
    as Pinocchio places it, and the nearest point of the face clipped to its edges."""
    import coal

    model = load_hand("full_hand", mounted=True)
    surface = contact_surface(model, "palm", "-y")
    assert surface.kind == "box" and surface.half_extent == pytest.approx(0.014)
    theta = model.random_theta(np.random.default_rng(3))
    qb = model.director_q(theta)[:12]
    data = model.pin_model.createData()
    pin.forwardKinematics(model.pin_model, data, theta)
    gdata = model.pin_geometry.createData()
    pin.updateGeometryPlacements(model.pin_model, data, model.pin_geometry, gdata)
    i = next(i for i, go in enumerate(model.pin_geometry.geometryObjects) if go.name.startswith("palm"))
    placed, box = gdata.oMg[i], model.pin_geometry.geometryObjects[i].geometry
    for target in ([0.01, -0.03, 0.02], [0.2, -0.05, 0.0]):
        rho = surface.point_towards(np.array(target))
        assert abs(float(surface.surface_row(rho))) < 1e-15
        x = np.asarray(digit_point(qb, rho), float)
        local = placed.inverse().act(x)
        assert local[1] == pytest.approx(-0.014, abs=1e-12)
        assert np.all(np.abs(local) <= np.asarray(box.halfSide) + 1e-12)
        np.testing.assert_allclose(np.asarray(surface.normal(qb, rho), float).ravel(), -placed.rotation[:, 1], atol=1e-12)
    assert isinstance(box, coal.Box)


@pytest.mark.parametrize("bulge", [1e-3, 5e-3])
def test_the_spheres_cover_a_box_link(allegro, bulge):
    """Every point of a phalanx box (sampled, corners included) lies in one of its clearance
    spheres, and they reach no further than documented beyond it: ``bulge`` beyond the broad
    faces, ``a + bulge - s / 2`` beyond the narrow ones (coal's signed distance of each
    centre from the box)."""
    import coal

    rng = np.random.default_rng(7)
    theta = pin.neutral(allegro.pin_model)
    q = allegro.director_q(theta)
    qb = q[allegro.body_slice("link_2.0")]
    spheres = clearance_spheres(allegro, "link_2.0", 0.5e-3, bulge)
    centres = np.array([digit_point(qb, c) for c, _ in spheres])
    radii = np.array([r for _, r in spheres])
    shape, placed = _placed(allegro, theta, "link_2.0")
    half = np.asarray(shape.halfSide)
    local = np.vstack([rng.uniform(-half, half, size=(2000, 3)),
                       [[sx * half[0], sy * half[1], sz * half[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]])
    world = local @ placed.rotation.T + placed.translation
    inside = (np.linalg.norm(world[:, None, :] - centres[None], axis=2) <= radii[None] + 1e-12).any(axis=1)
    assert inside.all(), f"{(~inside).sum()} box points outside every sphere"
    a, radius = half.min(), half.min() + bulge
    inset = np.sqrt(radius**2 - a**2) / np.sqrt(2.0)
    box_tf = coal.Transform3s(placed.rotation, placed.translation)
    for centre, r in zip(centres, radii):
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.enable_signed_distance = True
        d = coal.distance(shape, box_tf, coal.Sphere(1e-9), coal.Transform3s(np.eye(3), centre), req, res)
        assert r + d <= radius - inset + 1e-9  # the deepest-inside centre's sphere ends this far outside
