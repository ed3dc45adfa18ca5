"""A hand the project has never seen (issue 24): a two-fingered gripper on a lift, written
here as a URDF with spheres at its fingertips and its hand description, pinches and lifts a
ball. The OCP needs nothing but the two files (and the scenario)."""

import numpy as np
import pytest

from dmocc.ocp.initial_guess import manipulation_arm_motion
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load

CYLINDER = """
  <link name="{name}">
    <inertial><origin xyz="0 0 {half}"/><mass value="{mass}"/>
      <inertia ixx="{i_across}" iyy="{i_across}" izz="{i_axial}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {half}"/><geometry><cylinder radius="{radius}" length="{length}"/></geometry></collision>
  </link>"""
TIP = """
  <link name="{name}">
    <inertial><mass value="0.004"/><inertia ixx="1e-7" iyy="1e-7" izz="1e-7" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.01"/></geometry></collision>
  </link>"""


def _cylinder(name: str, length: float, radius: float, mass: float) -> str:
    i_across = mass * (3 * radius**2 + length**2) / 12
    return CYLINDER.format(name=name, half=length / 2, mass=mass, radius=radius, length=length,
                           i_across=f"{i_across:.6g}", i_axial=f"{mass * radius**2 / 2:.6g}")


def gripper_urdf() -> str:
    """A carriage on a vertical lift (prismatic) with two fingers hanging down, each of a
    proximal and a distal cylinder (revolute about y) and a fingertip sphere (fixed). Its
    joints are damped (assumed: 0.05 N m s/rad, MS-Human-700's finger class, and 1.5 N s/m
    on the lift); undamped, the J0 crawled at violations of 1e-5 past 1000 iterations."""
    links = ['<link name="world"/>',
             """
  <link name="carriage">
    <inertial><mass value="0.3"/><inertia ixx="3e-4" iyy="3e-4" izz="3e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.12 0.03 0.02"/></geometry></collision>
  </link>"""]
    joints = ["""
  <joint name="lift" type="prismatic"><parent link="world"/><child link="carriage"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-0.05" upper="0.1" effort="40" velocity="1"/>
    <dynamics damping="1.5"/></joint>"""]
    for side, x, axis in (("left", -0.045, "0 1 0"), ("right", 0.045, "0 -1 0")):
        links += [_cylinder(f"{side}_proximal", 0.05, 0.007, 0.03), _cylinder(f"{side}_distal", 0.04, 0.005, 0.02),
                  TIP.format(name=f"{side}_tip")]
        joints += [f"""
  <joint name="{side}_base" type="revolute"><parent link="carriage"/><child link="{side}_proximal"/>
    <origin xyz="{x} 0 -0.01" rpy="3.141592653589793 0 0"/><axis xyz="{axis}"/>
    <limit lower="-0.3" upper="1.2" effort="2" velocity="5"/><dynamics damping="0.05"/></joint>""", f"""
  <joint name="{side}_middle" type="revolute"><parent link="{side}_proximal"/><child link="{side}_distal"/>
    <origin xyz="0 0 0.05"/><axis xyz="{axis}"/><limit lower="-0.3" upper="1.2" effort="2" velocity="5"/>
    <dynamics damping="0.05"/></joint>""",
                   f"""
  <joint name="{side}_tip_mount" type="fixed"><parent link="{side}_distal"/><child link="{side}_tip"/>
    <origin xyz="0 0 0.045"/></joint>"""]
    return '<?xml version="1.0"?>\n<robot name="test_gripper">' + "".join(links + joints) + "\n</robot>\n"


DESCRIPTION = """
hand = "test_gripper"
urdf = "test_gripper.urdf"
[[digits]]
name = "left"
links = ["left_proximal", "left_distal", "left_tip"]
[[digits]]
name = "right"
links = ["right_proximal", "right_distal", "right_tip"]
[[surfaces]]
link = "left_tip"
kind = "sphere"
[[surfaces]]
link = "right_tip"
kind = "sphere"
[[groups]]
role = "base"
joints = ["lift"]
[[groups]]
role = "finger"
joints = ["left_base", "left_middle", "right_base", "right_middle"]
"""
SCENARIO = """
name = "gripper_pinch"
description = "the test gripper pinches a 40 mm ball between its fingertip spheres and lifts it"
hand = "test_gripper.urdf"
contact_model = "hard"
friction = 0.8
nodes_reaching = 30
nodes_manipulation = 30
duration_bounds = [0.01, 0.5]
duration_initial = 0.1
[object]
shape = "sphere"
radius = 0.02
mass = 0.03
position = "auto"
d1 = [1.0, 0.0, 0.0]
d3 = [0.0, 0.0, 1.0]
[[contacts]]
body = "left_tip"
rho_lower = [-1.0, -1.0, -1.0]
rho_upper = [1.0, 1.0, 1.0]
[[contacts]]
body = "right_tip"
rho_lower = [-1.0, -1.0, -1.0]
rho_upper = [1.0, 1.0, 1.0]
role = "thumb"
[task]
lift = 0.02
normal_angle = 140.0
tangential_angle = 150.0
"""


@pytest.fixture(scope="module")
def gripper_scenario(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gripper")
    (folder / "test_gripper.urdf").write_text(gripper_urdf())
    (folder / "test_gripper.hand.toml").write_text(DESCRIPTION)
    (folder / "gripper_pinch.toml").write_text(SCENARIO)
    return folder / "gripper_pinch.toml"


@pytest.fixture(scope="module")
def gripper_problem(gripper_scenario):
    return GraspProblem(load(gripper_scenario))


def test_an_unseen_gripper_builds_from_its_two_files(gripper_problem):
    """Its lift is the base (the arm of the reach and the lift), its fingertips spheres, and
    the kinematic closure puts the contact points on them, opposite across the ball."""
    p = gripper_problem
    assert p.joint_names == ["lift", "left_base", "left_middle", "right_base", "right_middle"]
    assert list(p.arm) == [True, False, False, False, False]
    assert [s.kind for s in p.geometry.surfaces] == ["sphere", "sphere"] and p.contact_roles == ["finger", "thumb"]
    q = p.model.director_q(p.closure["theta"])
    normals = [np.asarray(p.geometry.digit(q, c, p.closure["rho"][c])[1], float).ravel() for c in range(2)]
    assert normals[0] @ normals[1] < np.cos(np.radians(140.0)) + 1e-9
    assert manipulation_arm_motion(p)[0] > 0  # the guess lifts the carriage


def test_the_planar_grippers_redundant_contact_row_is_left_out(gripper_problem):
    """Both fingers move in one plane, so of the ten rows that hold the ball after closure
    (three per contact point, two aligning each normal) one follows from the others: their
    Jacobian in the joint angles and the ball's six motions has rank 9 at the closure posture
    (numpy's SVD, the reference). The manipulation nodes keep nine rows, of full rank."""
    import casadi as ca

    from dmocc.lagrangian import rigid_body_null_space

    p = gripper_problem
    c = p.closure
    theta, xi = ca.SX.sym("theta", p.model.nu), ca.SX.sym("xi", 6)
    qo = p.q_obj_start + rigid_body_null_space(ca.DM(p.q_obj_start)) @ xi
    q, rho, rho_o = p.model.Phi(theta), ca.DM(c["rho"]), ca.DM(c["rho_obj"])
    g = p.geometry
    rows = ca.vertcat(g.contact_rows(q, qo, rho, rho_o, ca.DM(2, 0), held=True, object_frame=True),
                     g.alignment_rows(q, qo, rho, rho_o))
    keep_contact, keep_alignment = p.geometry.independent_held_rows(p.closure, p.q_obj_start)
    kept = rows[keep_contact + [6 + i for i in keep_alignment]]
    for r, (n_rows, rank) in ((rows, (10, 9)), (kept, (9, 9))):
        jac = np.asarray(ca.Function("j", [theta, xi], [ca.jacobian(r, ca.vertcat(theta, xi))])(c["theta"], np.zeros(6)))
        sv = np.linalg.svd(jac, compute_uv=False)
        assert (jac.shape[0], int(np.sum(sv > 1e-8 * sv[0]))) == (n_rows, rank)


@pytest.mark.slow
def test_an_unseen_gripper_pinches_and_lifts_a_ball(gripper_problem):
    """J0 from the default guess (measured 2026-12-23: its first attempt stops at 1000
    iterations at violations of 1e-5, the retry solves it, 1250 iterations in all) lifts the
    ball by 2 cm and passes the audit."""
    from dmocc.audit import audit

    sol = gripper_problem.solve("J0")
    assert sol.success and sol.max_violation <= 1e-8, sol.summary()
    assert sol.derived["q_obj"][-1, 2] >= sol.derived["q_obj"][0, 2] + 0.02 - 1e-9
    report = audit(sol, gripper_problem.model)  # the whole audit: it replays, nothing enters the ball
    assert report.passed, report.summary()
