"""Grasp matrix and the thesis' indices on cases derived by hand."""

import numpy as np
import pytest

from quality import grasp_matrix_from_contacts, isotropy_index, uniformity_index


def test_two_antipodal_hard_contacts_leave_one_free_rotation():
    """Contacts at (+-r, 0, 0) about the origin: G has rank 5 (the spin about x is free);
    singular values sqrt(2) (three forces), sqrt(2) r (moments about y and z), 0.
    Q1 uses the smallest non-zero one: r."""
    r = 0.01
    G = grasp_matrix_from_contacts(np.array([[r, 0, 0], [-r, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]]),
                                   np.zeros(3))
    s = np.linalg.svd(G, compute_uv=False)
    np.testing.assert_allclose(s, [np.sqrt(2)] * 3 + [np.sqrt(2) * r] * 2 + [0.0], atol=1e-12)
    assert isotropy_index(G) == pytest.approx(r)


def test_soft_contacts_remove_the_free_rotation():
    r = 0.01
    G = grasp_matrix_from_contacts(np.array([[r, 0, 0], [-r, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]]),
                                   np.zeros(3), model="soft")
    s = np.linalg.svd(G, compute_uv=False)
    assert s[-1] > 0.1 * r  # the moment about the normal is transmitted


def test_indices_reject_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        isotropy_index(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="at least one contact"):
        grasp_matrix_from_contacts(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
    assert uniformity_index(np.diag([2.0, 1.0])) == pytest.approx(0.5)


def test_two_points_on_one_rigid_link_give_a_rank_deficient_hand_jacobian(rng):
    """Four joints moving one planar link (twist = B qdot, B 3 x 4) touched at two points:
    the point velocities are A twist (A 4 x 3), so H = A B has rank 3 and a zero singular
    value; Q2 uses the non-zero ones, sigma_3 / sigma_1."""
    B = rng.standard_normal((3, 4))
    points = np.array([[0.02, 0.01], [0.05, -0.01]])
    A = np.vstack([np.array([[1.0, 0.0, -p[1]], [0.0, 1.0, p[0]]]) for p in points])  # (vx, vy, w) -> v_p
    H = A @ B
    s = np.linalg.svd(H, compute_uv=False)
    assert s[3] < 1e-12 * s[0]
    assert uniformity_index(H) == pytest.approx(s[2] / s[0])
