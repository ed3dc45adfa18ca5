"""Grasp wrench space, force closure, grasp force optimisation and the companion indices,
against cases derived by hand and an independent brute-force evaluation."""

import numpy as np
import pytest
from scipy.optimize import minimize

from quality import (cone_edges, distance_to_singular_configuration, epsilon_of, ferrari_canny, force_closure,
                     force_closure_of, grasp_matrix_from_contacts, gws_volume, hand_object_jacobian,
                     isotropy_index, manipulability_ellipsoid_volume, min_singular_value, optimal_contact_forces,
                     primitive_wrenches, uniformity_index, uniformity_of_transformation)

CIRCLE = 2 * np.pi * np.arange(3) / 3
THREE_ON_CIRCLE = np.c_[np.cos(CIRCLE), np.sin(CIRCLE), np.zeros(3)]
TETRAHEDRON = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)


def brute_force_epsilon(points, normals, centre, mu, edges=8, norm="L1", length_scale=None, n=60000, seed=0):
    """Independent evaluation: the distance from the origin to the boundary of a convex set
    containing it is the minimum over unit directions u of its support function h(u). For the
    L1 space h(u) = max over all edge wrenches of u.w; for Linf, the sum over contacts of the
    max over that contact's edges. The edge wrenches are rebuilt here from the cone geometry
    with the package's documented orientation (first edge towards the centre, or towards the
    next contact where the normal passes through the centre). h is minimised over many random directions, then refined
    by Nelder-Mead from the best ones."""
    rng = np.random.default_rng(seed)
    L = length_scale or np.max(np.linalg.norm(points - centre, axis=1))
    per_contact = []
    for i, (x, nrm) in enumerate(zip(points, normals)):
        nrm = nrm / np.linalg.norm(nrm)
        t1 = (np.eye(3) - np.outer(nrm, nrm)) @ (centre - x)
        if np.linalg.norm(t1) < 1e-9 * np.linalg.norm(centre - x):
            t1 = (np.eye(3) - np.outer(nrm, nrm)) @ (points[(i + 1) % len(points)] - x)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nrm, t1)
        ws = []
        for a in 2 * np.pi * np.arange(edges) / edges:
            f = nrm + mu * (np.cos(a) * t1 + np.sin(a) * t2)
            ws.append(np.concatenate([f, np.cross(x - centre, f) / L]))
        per_contact.append(np.array(ws))
    allw = np.vstack(per_contact)

    def h(u):
        u = u / np.linalg.norm(u)
        if norm == "L1":
            return np.max(allw @ u)
        return sum(np.max(w @ u) for w in per_contact)

    u = rng.standard_normal((n, 6))
    u /= np.linalg.norm(u, axis=1)[:, None]
    vals = np.max(u @ allw.T, axis=1) if norm == "L1" else sum(np.max(u @ w.T, axis=1) for w in per_contact)
    best = np.argsort(vals)[:20]
    return min(minimize(h, u[i], method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12,
                                                                  "maxiter": 20000}).fun for i in best)


def test_brute_force_epsilon_of_a_cube_around_the_origin():
    """Check of the reference itself: the cross-polytope +-e_i (6-D) is at distance 1/sqrt(6) from
    its facets; ``epsilon_of`` and the support-function minimum agree with that."""
    w = np.hstack([np.eye(6), -np.eye(6)])
    assert epsilon_of(w) == pytest.approx(1 / np.sqrt(6), rel=1e-9)
    u = np.ones(6) / np.sqrt(6)
    assert np.max(w.T @ u) == pytest.approx(1 / np.sqrt(6))


def test_three_hard_contacts_on_a_unit_circle():
    """Contacts p_i on the unit circle at 120 deg, sum p_i = 0 and sum p_i p_i^T = 3/2 diag(1, 1, 0):
    G G^T = diag(3 I, 3 I - sum p p^T) = diag(3, 3, 3, 1.5, 1.5, 3), so sigma = sqrt(3) (x4),
    sqrt(1.5) (x2); Q1 = sqrt(1.5 / 3) = 1/sqrt(2), sigma_min = sqrt(1.5). The grasp is force
    closure with friction; epsilon agrees with the brute-force reference within 1 %."""
    P, N = THREE_ON_CIRCLE, -THREE_ON_CIRCLE
    G = grasp_matrix_from_contacts(P, N, np.zeros(3))
    np.testing.assert_allclose(np.linalg.svd(G, compute_uv=False), [np.sqrt(3)] * 4 + [np.sqrt(1.5)] * 2,
                               rtol=1e-12)
    assert isotropy_index(G) == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    assert min_singular_value(G) == pytest.approx(np.sqrt(1.5), rel=1e-12)
    assert force_closure(P, N, np.zeros(3), mu=0.5)
    for norm in ("L1", "Linf"):
        eps = ferrari_canny(P, N, np.zeros(3), mu=0.5, norm=norm)
        ref = brute_force_epsilon(P, N, np.zeros(3), 0.5, norm=norm)
        assert eps > 0
        assert eps == pytest.approx(ref, rel=0.01), norm


def test_regular_tetrahedron():
    """Unit contact vectors at the vertices of a regular tetrahedron: sum p = 0, sum p p^T = 4/3 I,
    so G G^T = diag(4 I, 4 I - 4/3 I): sigma = 2 (x3) and sqrt(8/3) (x3), Q1 = sqrt(2/3).
    Without friction the four normals pass through the centre: no moment, not force closure,
    epsilon 0. With friction it is force closure and epsilon matches the brute force."""
    P, N = TETRAHEDRON, -TETRAHEDRON
    G = grasp_matrix_from_contacts(P, N, np.zeros(3))
    np.testing.assert_allclose(np.linalg.svd(G, compute_uv=False), [2.0] * 3 + [np.sqrt(8 / 3)] * 3, rtol=1e-12)
    assert isotropy_index(G) == pytest.approx(np.sqrt(2 / 3), rel=1e-12)
    assert not force_closure(P, N, np.zeros(3), model="pwof")
    assert ferrari_canny(P, N, np.zeros(3), model="pwof") == 0.0
    assert force_closure(P, N, np.zeros(3), mu=0.4)
    for norm in ("L1", "Linf"):
        eps = ferrari_canny(P, N, np.zeros(3), mu=0.4, norm=norm)
        assert eps == pytest.approx(brute_force_epsilon(P, N, np.zeros(3), 0.4, norm=norm), rel=0.01), norm
    assert gws_volume(P, N, np.zeros(3), mu=0.4) > 0


def test_two_antipodal_hard_contacts_are_not_force_closure():
    """Two hard contacts leave the spin about their line free (sigma_6 = 0, Q1 from sigma_5):
    epsilon is zero for both norms, the LP says no, the GWS is flat (volume 0). Soft contacts
    transmit the spin moment and close the grasp."""
    r = 0.02
    P = np.array([[r, 0, 0], [-r, 0, 0]])
    N = -P / r
    assert ferrari_canny(P, N, np.zeros(3), mu=0.7) == 0.0
    assert ferrari_canny(P, N, np.zeros(3), mu=0.7, norm="Linf") == 0.0
    assert not force_closure(P, N, np.zeros(3), mu=0.7)
    assert gws_volume(P, N, np.zeros(3), mu=0.7) == 0.0
    assert force_closure(P, N, np.zeros(3), model="soft", mu=0.7, torsional_friction=0.005)
    assert ferrari_canny(P, N, np.zeros(3), model="soft", mu=0.7, torsional_friction=0.005) > 0


def test_planar_box_with_four_frictionless_contacts_is_form_closure():
    """A box in the plane (wrench (f_x, f_y, m_z)) touched without friction at (-a, c) and (a, -c)
    on its sides (pushing +x, -x) and at (c, -b), (-c, b) on bottom and top (+y, -y), a pinwheel:
    the wrenches (1, 0, -c), (-1, 0, -c), (0, 1, c), (0, -1, c) have rank 3 and sum to zero, so
    they positively span R^3 (form closure). Their hull is a tetrahedron whose faces are all at
    distance c / sqrt(1 + 4 c^2) from the origin (face through the first three: normal
    (0, 4c, -2), offset 2c). Moving the top contact to (+c, b) makes every moment -c or +c with
    the same sign pattern as the forces: no positive combination cancels, no closure."""
    a, b, c = 0.03, 0.02, 0.01
    planar = [0, 1, 5]
    N = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    P = np.array([[-a, c, 0], [a, -c, 0], [c, -b, 0], [-c, b, 0]])
    W = grasp_matrix_from_contacts(P, N, np.zeros(3), model="pwof")[planar]
    np.testing.assert_allclose(W, [[1, -1, 0, 0], [0, 0, 1, -1], [-c, -c, c, c]], atol=1e-15)
    assert force_closure_of(W)
    assert epsilon_of(W) == pytest.approx(c / np.sqrt(1 + 4 * c**2), rel=1e-9)
    P_bad = P.copy()
    P_bad[3, 0] = c
    W_bad = grasp_matrix_from_contacts(P_bad, N, np.zeros(3), model="pwof")[planar]
    assert not force_closure_of(W_bad)
    assert epsilon_of(W_bad) == 0.0


def _random_grasp(rng, n_c):
    """Points on a sphere of radius 2 cm with inward normals tilted randomly off the radius."""
    d = rng.standard_normal((n_c, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    normals = -d + 0.3 * rng.standard_normal((n_c, 3))
    return 0.02 * d, normals / np.linalg.norm(normals, axis=1)[:, None]


def test_force_closure_lp_agrees_with_epsilon_on_random_grasps(rng):
    outcomes = []
    for trial in range(30):
        n_c = 2 + trial % 3
        P, N = _random_grasp(rng, n_c)
        mu = rng.uniform(0.1, 0.9)
        fc = force_closure(P, N, np.zeros(3), mu=mu, edges=6)
        eps = ferrari_canny(P, N, np.zeros(3), mu=mu, edges=6)
        assert fc == (eps > 1e-9), (trial, eps)
        outcomes.append(fc)
    assert any(outcomes) and not all(outcomes)


def _rotation(rng):
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_indices_are_invariant_to_where_the_grasp_is(rng):
    """Random contacts, random hand Jacobian; the whole grasp (points, normals, centre, contact
    velocities) moved by a random rigid motion: every index stays the same."""
    for _ in range(5):
        P, N = _random_grasp(rng, 3)
        c = rng.uniform(-0.01, 0.01, 3)
        H = rng.standard_normal((9, 7))
        R, t = _rotation(rng), rng.uniform(-1, 1, 3)
        P2, N2, c2 = P @ R.T + t, N @ R.T, R @ c + t
        H2 = np.kron(np.eye(3), R) @ H  # contact velocities expressed in the moved frame
        G, G2 = (grasp_matrix_from_contacts(p, n, cc) for p, n, cc in ((P, N, c), (P2, N2, c2)))
        pairs = [(isotropy_index(G), isotropy_index(G2)), (min_singular_value(G), min_singular_value(G2)),
                 (uniformity_index(H), uniformity_index(H2)),
                 (distance_to_singular_configuration(G, H), distance_to_singular_configuration(G2, H2)),
                 (manipulability_ellipsoid_volume(G, H), manipulability_ellipsoid_volume(G2, H2)),
                 (uniformity_of_transformation(G, H), uniformity_of_transformation(G2, H2))]
        for norm in ("L1", "Linf"):
            pairs.append((ferrari_canny(P, N, c, mu=0.6, edges=6, norm=norm),
                          ferrari_canny(P2, N2, c2, mu=0.6, edges=6, norm=norm)))
        pairs.append((gws_volume(P, N, c, mu=0.6, edges=6), gws_volume(P2, N2, c2, mu=0.6, edges=6)))
        for a, b in pairs:
            assert a == pytest.approx(b, rel=1e-7, abs=1e-12)
        assert force_closure(P, N, c, mu=0.6) == force_closure(P2, N2, c2, mu=0.6)


def test_hand_object_jacobian_maps_joint_rates_to_the_object_twist(rng):
    """Rigid contact: G^T nu_O = H qdot. With H built as G^T A for a random A (joint rates that
    only move the object), H_O must return A."""
    P, N = _random_grasp(rng, 3)
    G = grasp_matrix_from_contacts(P, N, np.zeros(3))
    A = rng.standard_normal((6, 8))
    np.testing.assert_allclose(hand_object_jacobian(G, G.T @ A), A, atol=1e-10)
    s = np.linalg.svd(A, compute_uv=False)
    assert manipulability_ellipsoid_volume(G, G.T @ A) == pytest.approx(np.prod(s), rel=1e-9)
    assert uniformity_of_transformation(G, G.T @ A) == pytest.approx(s[0] / s[-1], rel=1e-9)
    G2 = grasp_matrix_from_contacts(P[:2], N[:2], np.zeros(3))  # two hard contacts: free spin
    with pytest.raises(ValueError, match="singular"):
        hand_object_jacobian(G2, rng.standard_normal((6, 4)))


def test_smallest_forces_holding_a_weight_between_two_antipodal_contacts():
    """Contacts at (+-r, 0, 0) pushing inwards, weight W along -z. Each contact carries W/2
    upwards; the smallest squeeze that keeps that inside the cone is f_n = W / (2 mu) (the
    vertical is an edge of both linearised cones here). Frictionless contacts cannot hold the
    weight, and nothing holds a spin about the contact line: both reported infeasible."""
    r, W, mu = 0.02, 0.5, 0.7
    P = np.array([[r, 0, 0], [-r, 0, 0]])
    N = -P / r
    res = optimal_contact_forces(P, N, np.zeros(3), [0, 0, -W, 0, 0, 0], mu=mu)
    assert res.feasible
    np.testing.assert_allclose(res.forces, [[-W / (2 * mu), 0, W / 2], [W / (2 * mu), 0, W / 2]], atol=1e-7)
    G = grasp_matrix_from_contacts(P, N, np.zeros(3))
    np.testing.assert_allclose(G @ res.forces.ravel(), [0, 0, W, 0, 0, 0], atol=1e-8)
    assert not optimal_contact_forces(P, N, np.zeros(3), [0, 0, -W, 0, 0, 0], model="pwof").feasible
    assert not optimal_contact_forces(P, N, np.zeros(3), [0, 0, 0, 0.01, 0, 0], mu=mu).feasible


def test_optimal_forces_stay_in_the_exact_cones(rng):
    P, N = THREE_ON_CIRCLE * 0.03, -THREE_ON_CIRCLE
    w = np.concatenate([rng.standard_normal(3), 0.01 * rng.standard_normal(3)])
    res = optimal_contact_forces(P, N, np.zeros(3), w, mu=0.8)
    assert res.feasible
    for f, n in zip(res.forces, N):
        fn = f @ n
        assert fn >= -1e-9
        assert np.linalg.norm(f - fn * n) <= 0.8 * fn + 1e-9
    G = grasp_matrix_from_contacts(P, N, np.zeros(3))
    np.testing.assert_allclose(G @ res.forces.ravel(), -w, atol=1e-7)


def test_soft_contact_torsion_is_bounded_by_gamma_times_the_normal_force():
    r = 0.02
    P = np.array([[r, 0, 0], [-r, 0, 0]])
    N = -P / r
    spin = 0.004
    res = optimal_contact_forces(P, N, np.zeros(3), [0, 0, 0, -spin, 0, 0], model="soft", mu=0.5,
                                 torsional_friction=0.01)
    assert res.feasible
    fn = np.einsum("ij,ij->i", res.forces, N)
    assert np.all(np.abs(res.torsion) <= 0.01 * fn + 1e-9)
    # torsions about the inward normals -x and +x both add up to the spin about +x
    assert (-res.torsion[0] + res.torsion[1]) == pytest.approx(spin, rel=1e-6)


def test_cone_edges_lie_on_the_cone():
    n = np.array([0.3, -0.2, 0.9])
    e = cone_edges(n, 0.6, 7)
    un = n / np.linalg.norm(n)
    np.testing.assert_allclose(e @ un, 1.0)
    np.testing.assert_allclose(np.linalg.norm(e - np.outer(e @ un, un), axis=1), 0.6)
    w, owner = primitive_wrenches(THREE_ON_CIRCLE, -THREE_ON_CIRCLE, np.zeros(3), model="soft", edges=5,
                                  torsional_friction=0.01)
    assert w.shape == (6, 30) and list(np.bincount(owner)) == [10, 10, 10]


@pytest.mark.parametrize("kwargs, match", [
    (dict(points=np.zeros((0, 3)), normals=np.zeros((0, 3))), "at least one contact"),
    (dict(points=np.zeros((2, 2)), normals=np.zeros((2, 2))), r"\(n_c, 3\)"),
    (dict(points=np.full((1, 3), np.nan), normals=np.ones((1, 3))), "points contains NaN"),
    (dict(points=np.ones((1, 3)), normals=np.ones((1, 3)), mu=-0.1), "mu must be >= 0"),
    (dict(points=np.ones((1, 3)), normals=np.zeros((1, 3))), "normal of contact 0 is zero"),
    (dict(points=np.ones((1, 3)), normals=np.ones((1, 3)), model="sticky"), "contact model"),
    (dict(points=np.ones((1, 3)), normals=np.ones((1, 3)), edges=2), "at least 3 edges"),
])
def test_wrench_space_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ferrari_canny(centre=np.zeros(3), **kwargs)
    with pytest.raises(ValueError, match=match):
        force_closure(centre=np.zeros(3), **kwargs)


def test_force_closure_lp_without_a_null_vector_summing_to_one_is_not_closure():
    """W = [1 1 0; 0 0 1] has full rank and only null vectors summing to 0: the LP is
    infeasible, and indeed (1, 0), (1, 0), (0, 1) do not positively span the plane."""
    from quality.wrench_space import force_closure_of

    assert not force_closure_of(np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    assert force_closure_of(np.array([[1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]]))
