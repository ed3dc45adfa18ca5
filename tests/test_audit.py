"""The physical audit (dmocc.audit) on motions whose physics is known.

The resolved motion is built from Pinocchio alone: a rest-to-rest quintic reach of the
two-finger hand whose node torques are RNEA's, then a hold in which two digit bodies carry a cylinder at
rest (contact forces sharing its weight from the node after closure on, zero at closure as in
the OCP; the hand's torques RNEA's plus the contacts' Jacobian-transpose terms). The motion's
checks (issue 22's) must pass it and fail the same motion with a checkerboard added to its
torques, sampled too coarsely, or with contact forces that nothing balances, naming the check
each time. (The synthetic object is not where the digits touch it, so its contact checks
fail; those are tested on the OCP's solutions in test_contact_audit.py.)
"""

import numpy as np
import pinocchio as pin
from dmocc.audit import DYNAMICS_CHECKS, LIMITS, audit, solution_directories
from dmocc.cli import main
from dmocc.solution import GraspSolution
from hand_models import load_hand

T_REACH, T_HOLD = 0.4, 0.2
BODIES = ("index_distal", "thumb_distal")


def _quintic(t, T):
    x = np.clip(t / T, 0.0, 1.0)
    return (10 * x**3 - 15 * x**4 + 6 * x**5, (30 * x**2 - 60 * x**3 + 30 * x**4) / T,
            (60 * x - 180 * x**2 + 120 * x**3) / T**2)


def _resolved_motion(nk: int = 40, nm: int = 10, damped: bool = False, hand: str = "two_finger") -> GraspSolution:
    """``damped``: the hand's joint damping (its URDF's) acts, and the torques carry ``D v``;
    ``hand``: "full_hand" is held by its mount (its wrist moves 0.1 m and turns up to 36 deg)."""
    model = load_hand(hand, mounted=True)
    pm = model.pin_model
    damping = pm.damping.copy() if damped else np.zeros(pm.nv)
    data = pm.createData()
    lo, hi = pm.lowerPositionLimit, pm.upperPositionLimit
    start, end = np.clip(np.zeros(pm.nq), lo, hi), lo + 0.6 * (hi - lo)
    t = np.concatenate([np.linspace(0, T_REACH, nk + 1), T_REACH + np.linspace(0, T_HOLD, nm + 1)[1:]])
    theta, tau = [], []
    for tn in t:
        s, ds, dds = _quintic(tn, T_REACH)
        th, v, a = start + s * (end - start), ds * (end - start), dds * (end - start)
        theta.append(th)
        tau.append(pin.rnea(pm, data, th, v, a) + damping * v)
    theta, tau = np.array(theta), np.array(tau)
    # the object: a cylinder whose centre is midway between the two contact points, on the digit
    # surfaces along each body's d1
    rho = np.array([[model.body(b).cylinder[0], 0.0, 0.0] for b in BODIES])
    pin.forwardKinematics(pm, data, end)
    points = []
    for b, r in zip(BODIES, rho):
        body = model.body(b)
        oMi = data.oMi[body.pin_joint]
        points.append(oMi.rotation @ (body.com + body.principal_axes @ r) + oMi.translation)
    mass = 0.01
    centre = 0.5 * (points[0] + points[1])
    q_obj = np.tile(np.concatenate([centre, np.eye(3).ravel()]), (nk + nm + 1, 1))
    forces = np.zeros((nm + 1, 2, 3))
    forces[1:, :] = -0.5 * mass * model.gravity  # zero at closure, where the support still holds it
    for j, n in enumerate(range(nk, nk + nm + 1)):  # the hand also carries the forces' reaction
        pin.computeJointJacobians(pm, data, theta[n])
        for c, b in enumerate(BODIES):
            body = model.body(b)
            oMi = data.oMi[body.pin_joint]
            jac = pin.getJointJacobian(pm, data, body.pin_joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            r = oMi.rotation @ (body.com + body.principal_axes @ rho[c])
            j_point = jac[:3] - np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) @ jac[3:]
            tau[n] += j_point.T @ forces[j, c]
    info = {"hand_source": hand, "N_k": nk, "N_m": nm, "n_c": 2, "contact_model": "hard",
            "contacts": list(BODIES), "torques": "nodal", "torque_bounds": np.ones(pm.nv).tolist(),
            "object": {"shape": "cylinder", "radius": 0.004, "half_length": 0.06, "mass": mass},
            "friction": 0.7, "edge_margins": [0.002, 0.002], "joint_damping": damping.tolist()}
    variables = {"theta": theta, "tau": tau, "T": np.array([T_REACH, T_HOLD]),
                 "lam": forces.reshape(nm + 1, 6), "rho": rho}
    derived = {"t": t, "q_obj": q_obj, "contact_force": forces}
    return GraspSolution("synthetic", "", "J0", True, "", "", 0, 0.0, {}, [], variables, derived, info)


def _motion_failures(report) -> list[str]:
    return [name for name in report.failed if name in DYNAMICS_CHECKS]


def test_a_resolved_motion_passes():
    report = audit(_resolved_motion())
    assert not _motion_failures(report), report.summary()
    # and with margin on the checks that the discretisation, not the construction, sets
    assert report.check("inverse dynamics max").value < 0.3 * LIMITS["inverse dynamics max"]
    assert report.check("replay").value < 0.5 * LIMITS["replay"]
    assert report.check("object translation").value < 1e-9


def test_a_resolved_motion_of_a_mounted_hand_passes_and_its_translations_are_replayed():
    """The five-digit hand on its mount (load_hand(mounted=True)), damped as the OCP damps it
    (the mount: the arm's passive damping, hand_models.loading.MOUNT): the mount's translations
    are checked by the replay in metres, its rotations and the fingers' joints in degrees."""
    report = audit(_resolved_motion(hand="full_hand", damped=True))
    assert not _motion_failures(report), report.summary()
    assert 0.0 < report.check("replay translation").value < 0.5 * LIMITS["replay translation"]
    assert report.check("replay translation").where.startswith("wrist_free_")
    assert report.check("joint step").where.split(",")[0] not in ("wrist_free_x", "wrist_free_y", "wrist_free_z")


def test_a_damped_motion_passes_and_fails_without_its_damping():
    """The hand's joint damping acts in the RNEA and the replay; 30 reaching nodes put a quarter
    and a half of the reach between nodes (where the replay once restarted from its target)."""
    sol = _resolved_motion(nk=30, damped=True)
    report = audit(sol)
    assert not _motion_failures(report), report.summary()
    assert report.check("replay").value < 0.1 * LIMITS["replay"]  # 0.035 deg
    sol.info["joint_damping"] = [0.0] * len(sol.info["joint_damping"])  # torques with D v, audited without it
    assert {"inverse dynamics max", "replay"} <= set(audit(sol).failed)


def test_a_checkerboard_in_the_torques_fails_and_is_named():
    """tau_n + (-1)^n c: invisible to a DEL with interval torques and the symmetric split,
    felt by a hand (here 5 % of the finger torque bound on every joint)."""
    sol = _resolved_motion()
    sol.variables["tau"] = sol.variables["tau"] + 0.05 * (-1.0) ** np.arange(len(sol.variables["tau"]))[:, None]
    report = audit(sol)
    assert not report.passed
    assert {"torque oscillation", "inverse dynamics max", "replay"} <= set(report.failed)
    assert "joint step" not in report.failed


def test_a_coarse_grid_fails_on_its_steps():
    report = audit(_resolved_motion(nk=5))
    assert "joint step" in report.failed
    assert "inverse dynamics max" in report.failed


def test_forces_that_nothing_balances_fail_the_object_balance():
    sol = _resolved_motion()
    sol.derived["contact_force"][1:, 0, 2] = 0.01
    report = audit(sol)
    # 10 mN up on one digit that neither the object's motion nor the hand's torques account for
    assert {"object translation", "object rotation", "inverse dynamics max"} <= set(report.failed)
    assert "joint step" not in report.failed and "replay" not in report.failed


def test_audit_command_reads_a_directory_and_names_the_failures(tmp_path, capsys):
    _resolved_motion().save(tmp_path / "good")
    _resolved_motion(nk=5).save(tmp_path / "coarse")
    assert main(["audit", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert "coarse" in err and "FAIL joint step" in out
    good = out.split("synthetic / J0")[2]  # the summaries in directory order: coarse, good
    assert "ok   joint step" in good and "FAIL joint step" not in good
    assert (tmp_path / "audit.json").is_file()
    assert [d.name for d in solution_directories(tmp_path)] == ["coarse", "good"]


def test_audit_of_a_missing_directory_names_it(tmp_path, capsys):
    assert main(["audit", str(tmp_path / "nothing")]) == 2
    assert "nothing" in capsys.readouterr().err


def test_the_tip_pinch_solution_is_audited(tip_pinch_j0):
    """The OCP's own solution at the default grid: the parts of the audit that the default
    formulation meets on the tip pinch's J0 (the rest, at the closure node, is issue 22's)."""
    _, sol = tip_pinch_j0
    report = audit(sol)
    for name in ("joint step", "object step", "inverse dynamics median", "torque oscillation",
                 "object translation"):
        assert report.check(name).passed, report.summary()
