"""Every bundled scenario loads, builds and is feasible; the full studies are marked slow."""

import numpy as np
import pytest

from dmocc.audit import audit
from dmocc.ocp.objectives import THESIS as OBJECTIVES
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import available, load

THESIS = ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch", "palmar_pinch"]
SCENARIOS = THESIS + ["allegro_pinch", "allegro_tripod", "tripod_sphere", "power_cylinder", "prismatic2_cylinder"]


def test_bundled_scenarios_are_the_thesis_four_the_allegro_grasps_and_the_full_hands():
    assert sorted(available()) == sorted(SCENARIOS)


def test_the_tripod_reaches_with_the_whole_hand_held_by_its_mount():
    """The five-digit hand's free wrist is the OCP's first six joint coordinates (its mount,
    role "base", damped as an arm); the reach starts from the closure posture's wrist raised
    by the scenario's approach, with the digits at rest; three contacts on distal pulps."""
    problem = GraspProblem(load("tripod_sphere"))
    assert problem.joint_names[:6] == [f"wrist_free_{s}" for s in ("x", "y", "z", "rz", "ry", "rx")]
    assert problem.arm[:6].all() and not problem.arm[6:].any()
    assert (problem.damping[:6] > 0).all()
    np.testing.assert_allclose(problem.theta_start[:3] - problem.closure["theta"][:3], [0.0, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(problem.theta_start[3:6], problem.closure["theta"][3:6], atol=1e-12)
    assert [s.kind for s in problem.geometry.surfaces] == ["cylinder"] * 3 and problem.n_lam == 9


def test_the_power_grasp_touches_with_the_palms_face():
    """The palm's collision box touches with its palmar face (-y): the kinematic closure puts
    that contact point on the face's plane, within the face, its normal against the
    cylinder's side (the object's normal there, opposite); six contacts, 18 force rows."""
    problem = GraspProblem(load("power_cylinder"))
    palm = problem.geometry.surfaces[0]
    assert palm.kind == "box" and problem.n_lam == 18
    rho = problem.closure["rho"][0]
    assert abs(float(palm.surface_row(rho))) < 1e-9
    assert np.all(rho >= np.asarray(palm.lower) - 1e-12) and np.all(rho <= np.asarray(palm.upper) + 1e-12)
    q = problem.model.director_q(problem.closure["theta"])
    x, n, _ = problem.geometry.digit(q, 0, rho)
    n_obj = problem.obj.contact_frame(problem.q_obj_start, problem.closure["rho_obj"][0], problem.geometry.faces[0])[:, 0]
    assert float(np.asarray(n, float).ravel() @ np.asarray(n_obj, float).ravel()) < -1 + 1e-8


def test_the_allegro_pinch_touches_with_its_fingertip_spheres():
    """The robot hand's problem: contacts on the fingertip links fixed to the distal bodies,
    sphere surfaces from the URDF's collision geometry, and a kinematic closure posture with
    the contact points on the spheres and the digit normals against the object's faces."""
    problem = GraspProblem(load("allegro_pinch"))
    assert [s.kind for s in problem.geometry.surfaces] == ["sphere", "sphere"]
    assert [s.radius for s in problem.geometry.surfaces] == [0.012, 0.012]
    assert problem.contact_roles == ["finger", "thumb"]  # link_15.0 is moved by a joint of the thumb group
    rho = problem.closure["rho"]
    for c, surface in enumerate(problem.geometry.surfaces):
        assert abs(np.linalg.norm(rho[c] - np.asarray(surface.centre)) - surface.radius) < 1e-8
    q = problem.model.director_q(problem.closure["theta"])
    normals = [np.asarray(problem.geometry.digit(q, c, rho[c])[1], float).ravel() for c in range(2)]
    assert normals[0] @ [0, 0, 1.0] < -0.86 and normals[1] @ [0, 0, 1.0] > 0.86  # onto the top, the bottom face


@pytest.mark.parametrize("name", ["tip_pinch_hard"] + [pytest.param(n, marks=pytest.mark.slow) for n in SCENARIOS[1:]])
def test_scenario_is_feasible_from_its_default_guess(name, request):
    """J0 from the scenario's default guess; the tip pinch in the default run, the others in
    the slow set (where the thesis' full studies run too)."""
    if name == "tip_pinch_hard":  # solved once per session
        problem, sol = request.getfixturevalue("tip_pinch_j0")
    else:
        problem = GraspProblem(load(name))
        sol = problem.solve("J0")
    assert sol.success, sol.summary()
    assert sol.max_violation <= 1e-8, sol.violations()[:1]
    assert np.all(sol.derived["normal_force"][1:] < 0)  # zero at closure, then pushing
    report = audit(sol, problem.model)  # no geometry of the hand in the object, at any node or between
    assert report.check("penetration").passed and report.check("contact patch penetration").passed, report.summary()


def test_a_larger_hand_solves_the_same_task():
    """The tip pinch with the 95th-percentile two-finger hand (its own parameter file)."""
    scenario = load("tip_pinch_hard").with_hand("two_finger_95th")
    problem = GraspProblem(scenario)
    assert problem.model.name == "two_finger_hand_95th"
    sol = problem.solve("J0")
    assert sol.success and sol.max_violation <= 1e-8, sol.summary()


def test_scenario_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(load("tip_pinch_hard").source).read().replace('contact_model = "hard"',
                                                                     'contact_model = "sticky"'))
    with pytest.raises(ValueError, match="contact_model"):
        load(bad)
    with pytest.raises(FileNotFoundError, match="bundled scenarios"):
        load("no_such_grasp")
    soft = tmp_path / "soft.toml"
    text = open(load("tip_pinch_soft").source).read()
    soft.write_text("\n".join(line for line in text.splitlines() if not line.startswith("torsional_friction")))
    with pytest.raises(ValueError, match="torsional_friction > 0"):
        load(soft)


@pytest.mark.slow
@pytest.mark.parametrize("name", THESIS)
def test_study_solves_every_objective_and_each_improves_its_own(name, tmp_path):
    from dmocc.plots import study_figures
    from dmocc.study import run_study

    tables = run_study(name, tmp_path, figures=study_figures)
    for objective in OBJECTIVES:
        status = tables["status"][objective]
        assert status["success"] and status["max_violation"] <= 1e-8, (objective, status)
    cross = tables["objectives"]
    for i in ("J1", "J2", "J3", "J4"):
        assert cross[i][i] < cross[i]["J0"], (i, cross[i])
    # J3 comes near the least J3 of any lift of the object (GraspProblem.normal_force_bound),
    # which it cannot beat. Measured at 30 + 30 nodes (docs/chapter5_report.md): the tip and
    # palmar pinches 3.3-3.5x the bound, the lateral pinch 6.3x. The bound leaves out what only
    # the lateral pinch has, a 20 deg turn of the key (the moment of the forces) and a third
    # contact on the same phalanx; which of them makes the difference was not separated. The
    # lateral pinch's limit is therefore wider, the others' stays at 5x.
    j3, bound = cross["J3"], tables["j3_bound"]
    factor = {"lateral_pinch": 8.0}.get(name, 5.0)
    assert bound <= j3["J3"] < factor * bound, (j3, bound)
    assert (tmp_path / "study.md").is_file() and (tmp_path / "torques.png").stat().st_size > 0
    from dmocc.solution import GraspSolution

    for objective in OBJECTIVES:
        report = audit(GraspSolution.load(tmp_path / objective))
        assert report.check("penetration").passed and report.check("contact patch penetration").passed, \
            (objective, report.summary())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["allegro_pinch", "allegro_tripod", "tripod_sphere", "power_cylinder"])
def test_the_new_grasps_solve_pass_the_audit_and_export(name, tmp_path):
    """The robot hand's and the five-digit hand's grasps (issue 24): J0 from the default
    guess, then J2 warm-started, every constraint group to 1e-8; both motions pass the whole
    audit; the multi-digit grasps (three fingertip spheres or three distal pulps around a
    ball, the palm and five digits around a cylinder) resist every wrench at the closure node
    (quality.force_closure, an LP; a pinch between two point contacts cannot); J2 exports to
    a self-contained HTML page."""
    from dmocc.viewer import export_html, motion_from_solution

    problem = GraspProblem(load(name))
    j0 = problem.solve("J0")
    assert j0.success and j0.max_violation <= 1e-8, j0.summary()
    j2 = problem.solve("J2", initial_guess=j0)
    assert j2.success and j2.max_violation <= 1e-8, j2.summary()
    for sol in (j0, j2):
        report = audit(sol, problem.model)
        assert report.passed, report.summary()
        if name != "allegro_pinch":
            quality = problem.quality_at_closure(sol)
            assert quality["force_closure"] == 1.0 and quality["epsilon_L1"] > 0.0, quality
    size = export_html(motion_from_solution(j2), tmp_path / "j2.html")
    assert size > 1e5 and (tmp_path / "j2.html").stat().st_size == size
