"""The contact checks of the audit (dmocc.contact_audit) on the OCP's own solutions, one
hard, one soft and one box scenario (issue 23): no geometry of the hand inside the object at
any node or between nodes, forces in their cones about both surfaces' normals, contact
points off the edges, a soft contact's spin axis on the normal. Each check is also shown to
fail when the solution is moved to violate it."""

import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dmocc.audit import CONTACT_CHECKS, LIMITS, audit


def _contact_failures(report) -> list[str]:
    return [name for name in report.failed if name in CONTACT_CHECKS]


@pytest.mark.parametrize("name", ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch"])
def test_the_contacts_of_a_solution_hold_physically(name, solved_j0):
    problem, sol = solved_j0(name)
    assert sol.success
    report = audit(sol, problem.model)
    assert not _contact_failures(report), report.summary()
    assert report.check("penetration").value <= LIMITS["penetration"]
    if name == "tip_pinch_soft":  # the spin row's axis stays on the normal: measured 0.0 deg
        assert report.check("soft contact axis").value < np.radians(0.1)


def test_an_object_moved_into_the_digits_fails_the_penetration_check(solved_j0):
    problem, sol = solved_j0("tip_pinch_hard")
    moved = copy.deepcopy(sol)
    # 3 mm towards the index finger's contact point at the last node: the pen enters the digits
    x_index = np.asarray(problem.functions["points"](problem.model.director_q(sol.variables["theta"][-1]),
                                                     sol.variables["rho"])).ravel()[:3]
    shift = x_index - moved.derived["q_obj"][-1, :3]
    moved.derived["q_obj"][-6:, :3] += 3e-3 * shift / np.linalg.norm(shift)
    report = audit(moved, problem.model)
    assert {"penetration", "contact patch penetration"} & set(report.failed), report.summary()


def test_a_tilted_soft_contact_frame_fails_the_axis_check(solved_j0):
    problem, sol = solved_j0("tip_pinch_soft")
    tilted = copy.deepcopy(sol)
    tilted.variables["o_obj"] = Rotation.from_rotvec([0.1, 0.0, 0.0]).apply(tilted.variables["o_obj"])
    report = audit(tilted, problem.model)
    assert "soft contact axis" in report.failed


def test_a_contact_slid_to_the_edge_fails_the_edge_margin(solved_j0):
    problem, sol = solved_j0("lateral_pinch")
    slid = copy.deepcopy(sol)
    # move the key along its width so that the first contact sits 1 mm from the face's edge
    k = problem.nk
    R = slid.derived["q_obj"][k, 3:].reshape(3, 3).T
    x = np.asarray(problem.functions["points"](problem.model.director_q(sol.variables["theta"][k]),
                                               sol.variables["rho"])).ravel()[:3]
    local = R.T @ (x - slid.derived["q_obj"][k, :3])
    half = problem.obj.half_extents[0]
    slid.derived["q_obj"][:, :3] += R[:, 0] * (local[0] - np.sign(local[0]) * (half - 1e-3))
    report = audit(slid, problem.model)
    assert "edge margin" in report.failed


def test_soft_contact_quality_uses_the_textbook_soft_finger(solved_j0):
    """Q1 of a soft grasp from the grasp matrix whose spin columns are about the contact
    normals: G equals the textbook soft-finger G (quality.grasp_matrix_from_contacts, the
    moment about the normal) to 1e-12, and Q1 is its isotropy."""
    from quality import grasp_matrix, grasp_matrix_from_contacts, isotropy_index

    problem, sol = solved_j0("tip_pinch_soft")
    v, qo = sol.variables, problem.q_obj_start
    points = np.array([problem.obj.point(qo, v["rho_obj"][c]) for c in range(problem.nc)])
    normals = -np.array([problem.obj.contact_frame(qo, v["rho_obj"][c], problem.geometry.faces[c])[:, 0]
                         for c in range(problem.nc)])
    normals /= np.linalg.norm(normals, axis=1)[:, None]  # unit to the solver's tolerance only (7e-9 off)
    textbook = grasp_matrix_from_contacts(points, normals, qo[:3], "soft")
    # written out by hand: per contact the force columns [I; [p - c]x] and the spin column
    # [0; n] (the moment about the normal, SynGrasp's soft finger), in the contact frame's
    # order used by quality (force columns, then the spin)
    by_hand = []
    for p, n in zip(points, normals):
        r = p - qo[:3]
        skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        by_hand.append(np.hstack([np.vstack([np.eye(3), skew]), np.concatenate([np.zeros(3), n])[:, None]]))
    by_hand = np.hstack(by_hand)
    np.testing.assert_allclose(textbook, by_hand, rtol=0, atol=1e-12)
    assert problem.quality_at_closure(sol)["Q1"] == pytest.approx(isotropy_index(by_hand), rel=1e-12)
    # the contact rows' own G differs from it in the spin columns only (their axis is d3 x o)
    import casadi as ca
    from dmocc.lagrangian import rigid_body_null_space

    q_k, _ = problem.functions["phi"](v["theta"][problem.nk])
    _, go = problem.functions["contact_jacobians"](q_k, qo, v["rho"], v["rho_obj"], v["o_obj"])
    rows_g = grasp_matrix(np.asarray(go), np.asarray(rigid_body_null_space(ca.DM(qo))))
    forces = [i for i in range(rows_g.shape[1]) if i % 4 != 3]
    np.testing.assert_allclose(rows_g[:, forces], textbook[:, forces], atol=1e-12)
