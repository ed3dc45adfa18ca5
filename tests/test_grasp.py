"""The grasping OCP on the tip pinch (issue 4 acceptance, the parts that run in the default suite)."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from dmocc.cli import main
from dmocc.lagrangian import hand_mechanics
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load
from dmocc.simulate import HeldObject, PreviousNode, simulate
from dmocc.solution import GraspSolution
from dmocc.ocp.solve_strategy import multipliers_for


@pytest.fixture(scope="module")
def tip_pinch(tip_pinch_j0):
    return tip_pinch_j0


def test_node_residual_is_the_thesis_del_equation(rng):
    """The OCP's DEL residual (P = dPhi/dtheta, forces through P^T Bt = I) equals the
    integrator's eq. 4.31 with P(q) and Bt(q) on the same configurations."""
    problem = GraspProblem(load("tip_pinch_hard"))
    model = problem.model
    mech = hand_mechanics(model)
    thetas = [model.random_theta(rng) for _ in range(3)]
    qs = [model.director_q(t) for t in thetas]
    _, P = problem.functions["phi"](thetas[1])
    tau = rng.standard_normal(model.nu)
    h_p, h = 0.004, 0.007
    ocp = np.asarray(problem.functions["del_free"](qs[0], qs[1], qs[2], P, tau, h_p, h)).ravel()
    # node torques with the trapezoidal forces are the symmetric split of the same torque on both sides
    ref = np.asarray(mech.del_residual(qs[0], qs[1], qs[2], tau, tau, h_p, h)).ravel() / ((h_p + h) / 2)
    np.testing.assert_allclose(ocp, ref, rtol=1e-9, atol=1e-12)


def test_feasibility_solve_satisfies_every_group(tip_pinch):
    problem, sol = tip_pinch
    assert sol.success, sol.summary()
    assert sol.max_violation <= 1e-8, sol.violations()[:1]


def test_solution_is_physical(tip_pinch):
    problem, sol = tip_pinch
    v, d = sol.variables, sol.derived
    lower, upper = problem.lower, problem.upper
    assert np.all(v["theta"] >= lower - 1e-9) and np.all(v["theta"] <= upper + 1e-9)
    assert np.all(d["normal_force"][1:] < 0)  # every contact pushes on the object
    assert np.all(d["contact_force"][0] == 0)  # and closes at zero force
    normal = d["normal_force"]
    tangential = np.sqrt(np.maximum(np.sum(d["contact_force"] ** 2, axis=2) - normal**2, 0.0))
    assert np.all(tangential <= problem.scenario.friction * -normal + 1e-9)  # Coulomb cones (eq. 3.17)
    # the object was lifted as the task asks and ends at rest
    lift = d["q_obj"][-1, 2] - d["q_obj"][0, 2]
    assert lift >= problem.scenario.task["lift"] - 1e-9


def test_contact_impulse_carries_the_object_and_j3_respects_its_bound(tip_pinch):
    """Rest to rest, the contact impulse on the object equals the gravity impulse it must
    balance while it is free (from node k + S, when its support lets go after S steps, to the
    end): m g (T_m - S h + h/2) upwards (trapezoidal weights, half at the end); the normal
    forces then cannot be lighter than ``normal_force_bound`` allows. While the support holds
    the object, its reaction moves to the digits gradually (the load transfer rows)."""
    problem, sol = tip_pinch
    d, nm, S = sol.derived, problem.nm, problem.support
    h = sol.durations[1] / nm
    c = np.ones(nm + 1)
    c[:S], c[-1] = 0.0, 0.5
    impulse = np.einsum("n,nci->i", c, d["contact_force"]) * h
    weight = problem.obj.mass * problem.model.gravity
    np.testing.assert_allclose(impulse, -weight * (sol.durations[1] - (S - 0.5) * h), atol=1e-9)
    # the support's reaction, nodes k-1..k+S+1: the weight before closure, zero from lift-off
    support = np.vstack([-weight, -d["contact_force"][:S].sum(axis=1) - weight, np.zeros((2, 3))])
    second = np.abs(np.diff(support, 2, axis=0))
    assert np.all(second <= 6 * np.linalg.norm(weight) / S**2 + 1e-9), second
    bound = problem.normal_force_bound()
    # J3 normalises the object normal, which is a unit vector to the solver's 1e-9 only
    assert 0.5 * np.sum(d["normal_force"] ** 2) == pytest.approx(sol.objectives["J3"], rel=1e-7)
    assert bound <= sol.objectives["J3"]


def test_reaching_is_reproduced_by_forward_simulation(tip_pinch):
    """Re-simulating the optimal reaching torques with dmocc.simulate, one step at a time from
    the optimal state (the first step from rest), gives the next optimal joint angles, with
    the problem's joint damping. The DEL step equations can have more than one solution, so
    Newton's method starts from the optimal increment perturbed by 1 % and must converge back
    to it."""
    problem, sol = tip_pinch
    v = sol.variables
    k, theta, tau = problem.nk, v["theta"], v["tau"]
    dt = v["T"][0] / k
    increments = np.diff(theta[:k + 1], axis=0)
    rng = np.random.default_rng(0)
    for n in range(k):
        guess = increments[n:n + 1] * (1 + 0.01 * rng.standard_normal((1, problem.model.nu)))
        # node torques: node n sees the torque tau_n on both half steps (the symmetric split of it)
        if n == 0:
            traj = simulate(problem.model, theta[0], np.zeros(problem.model.nu), dt, 1, tau[0:1], u_guess=guess,
                            damping=problem.damping)
        else:
            traj = simulate(problem.model, theta[n], None, dt, 1, tau[n:n + 1],
                            previous=PreviousNode(theta[n - 1], tau[n]), u_guess=guess, damping=problem.damping)
        # the OCP meets its DEL residuals (N m) to 1e-9: on the distal phalanges (inertia about
        # 1e-7 kg m^2, dt 0.07 s) at worst dt^2 1e-9 / I, about 1e-5 rad; measured below 1e-9
        np.testing.assert_allclose(traj.theta[-1], theta[n + 1], atol=1e-7, err_msg=f"step {n}")


def test_manipulation_is_reproduced_by_forward_simulation(tip_pinch):
    """From the node where the object leaves its support, simulating the optimal torques with
    the object held by the optimal contacts reproduces the optimal hand and object trajectories
    over the next three steps. (Over the whole phase it does not: the optimum meets its DEL residuals to 1e-9 only, and
    the open-loop motion of the light phalanges amplifies that until Newton's method at one
    step lands elsewhere; the optimal trajectory itself satisfies every step equation of
    `simulate`, which the residual check below shows.)"""
    from dmocc.contacts import Contact

    problem, sol = tip_pinch
    v, k, N = sol.variables, problem.nk, problem.N
    dt = v["T"][1] / problem.nm
    contacts = [Contact(spec.body, "hard", tuple(v["rho"][c]), tuple(v["rho_obj"][c]))
                for c, spec in enumerate(problem.scenario.contacts)]
    q_obj = sol.derived["q_obj"]
    # Newton starts at each step from the optimal unknowns perturbed by 1 %: long steps (~20 ms)
    # admit several DEL solutions, and the test is that the optimal one is a solution
    free = k + problem.support  # the object's own equation holds from here
    guess = np.hstack([np.diff(v["theta"][free:], axis=0), np.diff(q_obj[free:], axis=0),
                       v["lam"][free - k + 1:]])
    guess *= 1 + 0.01 * np.random.default_rng(1).standard_normal(guess.shape)
    steps = 3  # one step at a time from the optimal nodes (node torques: tau_n on both half steps)
    for j in range(steps):
        n = free + j
        traj = simulate(problem.model, v["theta"][n], None, dt, 1, v["tau"][n:n + 1],
                        held=HeldObject(problem.obj, q_obj[n], contacts),
                        previous=PreviousNode(v["theta"][n - 1], v["tau"][n], q_obj[n - 1]), u_guess=guess[j:j + 1],
                        damping=problem.damping)
        np.testing.assert_allclose(traj.theta[-1], v["theta"][n + 1], atol=1e-5)
        np.testing.assert_allclose(traj.q_obj[-1], q_obj[n + 1], atol=1e-6)
    # every manipulation node of the optimum solves simulate's step equations
    from dmocc.simulate import _Stepper

    stepper = _Stepper(problem.model, dt, problem.obj, contacts, "symmetric", None, problem.damping)
    q = sol.derived["q"]
    for n in range(free, N):
        x = np.concatenate([v["theta"][n + 1] - v["theta"][n], q_obj[n + 1] - q_obj[n], v["lam"][n - k]])
        r, _, _ = stepper.step(x, q[n] - q[n - 1], q[n], q_obj[n] - q_obj[n - 1], q_obj[n], v["tau"][n], v["tau"][n],
                               v["theta"][n] - v["theta"][n - 1])
        assert np.max(np.abs(np.asarray(r))) < 1e-9


def test_solution_round_trips_through_its_directory(tip_pinch, tmp_path):
    _, sol = tip_pinch
    sol.save(tmp_path / "J0")
    back = GraspSolution.load(tmp_path / "J0")
    assert back.success == sol.success and back.objectives == pytest.approx(sol.objectives)
    for name, value in sol.variables.items():
        np.testing.assert_array_equal(back.variables[name], value)
    assert back.durations == sol.durations


def test_a_solution_restarts_from_its_multipliers(tip_pinch, tmp_path):
    """Re-solved from itself (through its directory), a solution stops within a few
    iterations at the same optimum: its multipliers (and its objective and smoothing scalings)
    are saved with it and given back to IPOPT. A start without them takes longer, and a
    solution of another objective is only a primal start."""
    problem, sol0 = tip_pinch
    sol0.save(tmp_path / "J0")
    back = GraspSolution.load(tmp_path / "J0")
    for name in ("lam_x", "lam_g", "weights", "scaled_weights", "smoothing"):
        np.testing.assert_array_equal(back.multipliers[name], sol0.multipliers[name])
    again = problem.solve("J0", initial_guess=back)
    # J0 with the smoothing term is a true minimum: the restart from the polished point takes a
    # few iterations and ends where it started: the same smoothed cost to IPOPT's tolerance
    # (within 1e-5 relative; another local optimum differs by percents)
    assert again.success and again.iterations <= 10 and "(from its multipliers)" in again.status
    weights = sol0.multipliers["smoothing"]  # the two smoothing terms' weights (torques, contact forces)
    rate = [float(weights @ problem.smoothing_function(problem.program.pack(s.variables),
                                                       problem.program.parameter_values()).full().ravel())
            for s in (sol0, again)]
    assert rate[1] == pytest.approx(rate[0], rel=1e-5)
    # measured (damped, 30 + 30 nodes): the object within 2.6e-5 m, the torques within 7.3e-5 N m
    # (the forearm's pronation in the manipulation, of a 20 N m bound), the contact multipliers
    # within 4.3e-5 N (of a 0.1 N weight: the smoothed cost is nearly flat along the internal
    # forces), the joint angles within 4.9e-5 rad (while the torques' curvature was smoothed
    # across the closure node too: 2.1e-6 m, 1.1e-5 N m, 5.7e-5 N and 1.8e-4 rad): the light
    # distal phalanges' angles barely change the smoothed cost (with the smoothing at 1e-2, a step
    # of 2e-3 rad at node 1 moved their torques by 7e-6 N m), so IPOPT's one step slides along them
    tolerance = {"theta": 1e-3, "tau": 1.5e-4, "q_obj": 5e-5, "lam": 1e-4}
    for name, value in sol0.variables.items():
        np.testing.assert_allclose(again.variables[name], value, rtol=0, atol=tolerance.get(name, 1e-5))
    capped = problem.solve("J0", initial_guess=back, options={"max_iter": 3})  # a user cap: the restart only
    assert "(from its multipliers)" in capped.status and "retried" not in capped.status
    back.multipliers = {}
    cold = problem.solve("J0", initial_guess=back, options={"max_iter": 50})
    assert cold.iterations > again.iterations
    assert multipliers_for(problem, np.eye(5)[3], sol0) is None  # J3 from a J0 solution
    assert multipliers_for(problem, np.eye(5)[0], dataclasses.replace(sol0, scenario_digest="other")) is None
    assert multipliers_for(problem, np.eye(5)[0], sol0) is not None


def test_warm_started_objective_improves_on_the_feasible_guess(tip_pinch):
    problem, sol0 = tip_pinch
    sol4 = problem.solve("J4", initial_guess=sol0)
    assert sol4.success and sol4.max_violation <= 1e-8
    assert sol4.objectives["J4"] < sol0.objectives["J4"]


@pytest.mark.parametrize("max_iter", [10, pytest.param(None, marks=pytest.mark.slow)])
def test_an_infeasible_task_fails_loudly_and_writes_its_result(tmp_path, capsys, max_iter):
    """A lift of 0.8 m is beyond the arm's reach: exit 1, one-line reason, result written,
    whether the solver is stopped early (the default run) or left to give up on its own."""
    text = load("tip_pinch_hard").source
    scenario = tmp_path / "impossible.toml"
    scenario.write_text(open(text).read().replace("lift = 0.02 ", "lift = 0.8 "))
    cap = [] if max_iter is None else ["--max-iter", str(max_iter)]
    code = main(["solve", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--objective", "J0", *cap])
    assert code == 1
    err = capsys.readouterr().err
    assert "solve failed" in err and "violated by" in err
    back = GraspSolution.load(tmp_path / "out")
    assert back.success is False and back.max_violation > 1e-3
    if max_iter is not None:
        assert back.iterations == max_iter


def test_quality_at_closure_agrees_with_the_textbook_grasp_matrix(tip_pinch):
    """Q1 from the director-coordinate grasp matrix (eq. 3.28) equals Q1 of the textbook grasp
    matrix built from the solution's contact points on the object about its centre; two hard
    pulp contacts leave the spin about their line free, so epsilon is 0 and the grasp is not
    force closure, which the study table reports."""
    from quality import grasp_matrix_from_contacts, isotropy_index

    problem, sol = tip_pinch
    q = problem.quality_at_closure(sol)
    qo = problem.q_obj_start
    rho_o = sol.variables["rho_obj"].reshape(problem.nc, 3)
    points = np.array([problem.obj.point(qo, r) for r in rho_o])
    G = grasp_matrix_from_contacts(points, np.tile([1.0, 0, 0], (problem.nc, 1)), qo[:3])
    assert q["Q1"] == pytest.approx(isotropy_index(G), rel=1e-6)
    assert 0 < q["Q2"] <= 1
    assert q["epsilon_L1"] == 0.0 and q["force_closure"] == 0.0 and q["sigma_min_G"] < 1e-9


@pytest.mark.parametrize("name, shared", [("lateral_pinch", 1), ("palmar_pinch", 2)])
def test_contacts_after_closure_have_no_redundant_rows(name, shared):
    """Two contacts on one phalanx: at the closure posture the full contact rows (three per
    contact) are rank-deficient by one per shared phalanx in the hand's joint angles and the
    object's six motions, and they vanish; the rows kept after closure, with the alignment
    rows held with them, vanish there too and have full rank (independent reference: the
    rank of the full rows). Both scenarios' objects are boxes: there the first contact's
    alignment rows keep the second point in the face, so its row along the normal goes too."""
    import casadi as ca

    from dmocc.lagrangian import rigid_body_null_space

    problem = GraspProblem(load(name))
    c = problem.closure
    theta, xi = ca.SX.sym("theta", problem.model.nu), ca.SX.sym("xi", 6)
    qo = problem.q_obj_start + rigid_body_null_space(ca.DM(problem.q_obj_start)) @ xi
    rho, rho_o = ca.DM(c["rho"]), ca.DM(c["rho_obj"])
    q = problem.model.Phi(theta)
    full = problem.geometry.contact_rows(q, qo, rho, rho_o, ca.DM(problem.nc, 0))
    held = problem.geometry.contact_rows(q, qo, rho, rho_o, ca.DM(problem.nc, 0), held=True)
    aligned = problem.geometry.alignment_rows(q, qo, rho, rho_o)
    assert held.shape[0] == 3 * problem.nc - 2 * shared
    assert aligned.shape[0] == 2 * (problem.nc - shared)
    at = dict(theta=c["theta"], xi=np.zeros(6))
    for rows in (full, ca.vertcat(held, aligned)):
        f = ca.Function("f", [theta, xi], [rows, ca.jacobian(rows, ca.vertcat(theta, xi))])
        value, jac = (np.asarray(a) for a in f(at["theta"], at["xi"]))
        assert np.max(np.abs(value)) < 1e-8
        rank = np.linalg.matrix_rank(jac, tol=1e-8 * np.abs(jac).max())
        if rows is full:
            assert (jac.shape[0], rank) == (3 * problem.nc, 3 * problem.nc - shared)
        else:
            assert rank == jac.shape[0]


def test_the_power_grasps_kept_rows_do_not_depend_on_how_the_grasp_is_turned():
    """The power grasp's six contacts hold the cylinder with 30 rows of rank 23 at the closure
    posture (numpy's SVD, the reference): each middle phalanx has five rows on three joints.
    The 23 rows kept are chosen there, in the object's frame, so that they are the same
    functions after any rigid motion of the hand and the object together: at a random
    configuration (not a feasible one), turned and moved rigidly, they take the same values.
    In world components they do not, and at the 58th node of a J0 solution the world rows
    chosen at closure were dependent to 8e-7 (docs/2026-12-24-power-grasp-held-rows.md)."""
    import casadi as ca
    from scipy.spatial.transform import Rotation

    from dmocc.lagrangian import rigid_body_null_space

    problem = GraspProblem(load("power_cylinder"))
    g, c = problem.geometry, problem.closure
    theta, xi = ca.SX.sym("theta", problem.model.nu), ca.SX.sym("xi", 6)
    qo0 = problem.q_obj_start + rigid_body_null_space(ca.DM(problem.q_obj_start)) @ xi
    rho, rho_o, none = ca.DM(c["rho"]), ca.DM(c["rho_obj"]), ca.DM(problem.nc, 0)
    rows = ca.vertcat(g.contact_rows(problem.model.Phi(theta), qo0, rho, rho_o, none, held=True, object_frame=True),
                      g.alignment_rows(problem.model.Phi(theta), qo0, rho, rho_o))
    jac = np.asarray(ca.Function("j", [theta, xi], [ca.jacobian(rows, ca.vertcat(theta, xi))])(c["theta"], np.zeros(6)))
    sv = np.linalg.svd(jac, compute_uv=False)
    assert (jac.shape[0], int(np.sum(sv > 1e-8 * sv[0]))) == (30, 23)
    keep_contact, keep_alignment = g.independent_held_rows(c, problem.q_obj_start)
    assert len(keep_contact) + len(keep_alignment) == 23

    q, qo = ca.SX.sym("q", problem.model.nq), ca.SX.sym("qo", 12)
    for frame, invariant in ((True, True), (False, False)):
        held = g.contact_rows(q, qo, rho, rho_o, none, held=True, object_frame=frame)[keep_contact]
        kept = ca.Function("kept", [q, qo], [ca.vertcat(held, g.alignment_rows(q, qo, rho, rho_o)[keep_alignment])])
        rng = np.random.default_rng(3)
        R, shift = Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3) * 0.1
        q_hand = np.asarray(problem.model.director_q(c["theta"])) + rng.normal(size=problem.model.nq) * 1e-2
        q_obj = problem.q_obj_start + rng.normal(size=12) * 1e-2

        def moved(qb):  # position, then three directors, of every body
            parts = qb.reshape(-1, 4, 3)
            return np.concatenate([parts[:, :1] @ R.T + shift, parts[:, 1:] @ R.T], axis=1).ravel()

        before = np.asarray(kept(q_hand, q_obj)).ravel()
        after = np.asarray(kept(moved(q_hand), moved(q_obj))).ravel()
        assert np.allclose(before, after, atol=1e-12) == invariant


def test_the_power_grasps_contacts_lock_its_fingers_and_the_cylinder_in_the_palm():
    """The power grasp's contacts lock every joint between the palm and the contact phalanges
    (each finger's MCP flexion and abduction and PIP, the thumb's five): 17 joints plus the
    cylinder's six in the palm, the rank 23 of the 30 held rows. The locked hold's rows
    vanish between two nodes that differ by a rigid motion of hand and object (the mount's
    six joints and the cylinder moved with it) and a DIP, not when a locked joint moves,
    and they have full rank at postures far from the closure (random joint angles and a
    random turn of the cylinder: numpy's SVD). The two-finger and tripod grasps' rows are
    independent: no locked hold."""
    import casadi as ca
    from scipy.spatial.transform import Rotation

    for name in ("tip_pinch_hard", "lateral_pinch", "tripod_sphere"):
        p = GraspProblem(load(name))
        assert p.locked_hold is None
    problem = GraspProblem(load("power_cylinder"))
    hold, names = problem.locked_hold, problem.joint_names
    assert hold.body == "palm"
    assert sorted(names[j] for j in hold.joints) == sorted(
        [f"{f}_{j}" for f in ("index", "middle", "ring", "little") for j in ("mcp_flexion", "mcp_abduction", "pip")]
        + [f"thumb_{j}" for j in ("cmc_flexion", "cmc_abduction", "mcp_flexion", "mcp_abduction", "ip")])
    model, g = problem.model, problem.geometry
    th0, th1 = ca.SX.sym("th0", model.nu), ca.SX.sym("th1", model.nu)
    qo0, qo1 = ca.SX.sym("qo0", 12), ca.SX.sym("qo1", 12)
    rows = ca.Function("rows", [th0, th1, qo0, qo1],
                       [g.locked_hold_rows(hold, th0, th1, model.Phi(th0), model.Phi(th1), qo0, qo1)])
    assert rows.size1_out(0) == 23
    rng = np.random.default_rng(5)
    theta = np.asarray(problem.closure["theta"], float)
    mount = [names.index(f"wrist_free_{a}") for a in ("x", "y", "z", "rx", "ry", "rz")]
    moved = theta.copy()
    moved[mount] += rng.normal(size=6) * 0.1
    moved[names.index("ring_dip")] += 0.3
    # the cylinder carried with the palm: its pose in the palm's frame kept
    palm = model.body("palm").index
    q0, q1 = np.asarray(model.director_q(theta)), np.asarray(model.director_q(moved))
    r0, r1 = (q[12 * palm + 3:12 * palm + 12].reshape(3, 3).T for q in (q0, q1))
    x0, x1 = q0[12 * palm:12 * palm + 3], q1[12 * palm:12 * palm + 3]
    o0 = problem.q_obj_start
    ro0 = o0[3:12].reshape(3, 3).T
    ro1 = r1 @ r0.T @ ro0
    o1 = np.concatenate([x1 + r1 @ r0.T @ (o0[:3] - x0), ro1.T.ravel()])
    assert np.abs(np.asarray(rows(theta, moved, o0, o1))).max() < 1e-12
    locked = moved.copy()
    locked[names.index("index_pip")] += 0.01
    assert np.abs(np.asarray(rows(theta, locked, o0, o1))).max() > 1e-3
    jac = ca.Function("locked_jacobian", [th0, th1, qo0, qo1], [ca.jacobian(rows(th0, th1, qo0, qo1), ca.vertcat(th1, qo1))])
    lo, hi = problem.lower, problem.upper
    for _ in range(3):
        t = rng.uniform(np.maximum(lo, -2.0), np.minimum(hi, 2.0))
        o = np.concatenate([rng.normal(size=3) * 0.05, Rotation.random(random_state=rng).as_matrix().T.ravel()])
        j = np.asarray(jac(t, t, o, o))
        # in the joint angles and the object's six motions (translation, rotation about its centre)
        rot = o[3:12].reshape(3, 3).T
        w = np.zeros((12, 6))
        w[:3, :3] = np.eye(3)
        for i in range(3):
            w[3 + 3 * i:6 + 3 * i, 3:] = -np.array([[0, -rot[2, i], rot[1, i]], [rot[2, i], 0, -rot[0, i]],
                                                   [-rot[1, i], rot[0, i], 0]])
        sv = np.linalg.svd(np.hstack([j[:, :model.nu], j[:, model.nu:] @ w]), compute_uv=False)
        assert sv[-1] > 1e-3 * sv[0]


def test_the_power_grasp_keeps_only_the_clearance_rows_its_hold_lets_change():
    """The power grasp's contacts lock every joint but the four fingers' DIPs (whose distal
    phalanges carry no contact): after the closure only the clearance rows that a DIP moves
    can change, and those are the rows the manipulation nodes keep. Reference: central
    differences of the rows in each DIP angle at the closure posture. The rows left out,
    such as the proximal phalanges' resting on the cylinder, had no interior at the bound
    at every node, and J2 ended in IPOPT's restoration phase."""
    import casadi as ca

    problem = GraspProblem(load("power_cylinder"))
    theta = ca.SX.sym("theta", problem.model.nu)
    rows = ca.Function("rows", [theta], [problem.geometry.clearance_rows(problem.model.Phi(theta),
                                                                         ca.DM(problem.q_obj_start))[0]])
    th0, h = np.asarray(problem.closure["theta"], float), 1e-6
    moved = np.zeros(len(problem.clearance_lower), bool)
    for finger in ("index", "middle", "ring", "little"):
        step = np.zeros_like(th0)
        step[problem.joint_names.index(f"{finger}_dip")] = h
        moved |= np.abs(np.asarray(rows(th0 + step) - rows(th0 - step)).ravel() / (2 * h)) > 1e-6
    assert 0 < moved.sum() < len(moved)
    assert problem.held_clearance == list(np.flatnonzero(moved))


@pytest.mark.parametrize("name", ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch", "palmar_pinch"])
def test_no_contact_point_bound_touches_the_digit_cylinder(name, tip_pinch):
    """A bound rho_y >= -r on a point of the circle rho_x^2 + rho_y^2 = r^2 touches it at the
    pulp's centre, where its gradient is parallel to the digit surface row's: the active
    rows are dependent there, and the barrier kept the hard tip pinch's contact points 3 mm
    off the pulp. Every finite radial bound must cut the cylinder (|bound| < r); the ones
    left out are implied by it: the J0 solution's points lie in the scenario's area."""
    problem = tip_pinch[0] if name == "tip_pinch_hard" else GraspProblem(load(name))
    prog = problem.program
    block = next(b for b in prog._vars if b.name == "rho")
    lb, ub = (bounds.reshape(3, problem.nc).T for bounds in (block.lb, block.ub))  # column-major
    for c, spec in enumerate(problem.scenario.contacts):
        r = problem.model.body(spec.body).cylinder[0]
        for bound in np.concatenate([lb[c, :2], ub[c, :2]]):
            assert not np.isfinite(bound) or abs(bound) < r * (1 - 1e-6), (spec.body, bound, r)
        assert np.isfinite(lb[c, 2]) and np.isfinite(ub[c, 2])  # the axial extent stays
    if name == "tip_pinch_hard":
        rho = tip_pinch[1].variables["rho"]
        lower = np.array([c.rho_lower for c in problem.scenario.contacts])
        upper = np.array([c.rho_upper for c in problem.scenario.contacts])
        assert np.all(rho >= lower - 1e-9) and np.all(rho <= upper + 1e-9), rho


@pytest.mark.parametrize("name", ["tip_pinch_hard", "tip_pinch_soft", "lateral_pinch", "palmar_pinch"])
def test_every_constraint_row_acts_on_a_free_variable(name, tip_pinch):
    """IPOPT removes the variables fixed by their bounds (the start posture): a row on those
    alone would be a zero row of its Jacobian and make every KKT matrix singular (a finger
    coupling row at node 0 did: the smallest singular value of the soft tip pinch's active
    Jacobian was 1.6e-13). Checked on the Jacobian's values at each scenario's guess and at
    the hard tip pinch's J0 solution."""
    problem = tip_pinch[0] if name == "tip_pinch_hard" else GraspProblem(load(name))
    prog = problem.program
    free = prog._vec(prog._vars, "lb") < prog._vec(prog._vars, "ub")
    starts = [prog.pack(problem.default_initial_guess())]
    if name == "tip_pinch_hard":
        starts.append(prog.pack(tip_pinch[1].variables))
    for x in starts:
        _, jac = prog._jac_g()(x, prog.parameter_values())
        jac = np.abs(np.asarray(ca.DM(jac)))[:, free]
        labels = [f"{c.group} {c.label}" for c in prog._constraints for _ in range(c.size)]
        empty = [labels[i] for i in np.where(jac.max(axis=1) == 0)[0]]
        assert not empty, empty


def test_a_failed_first_attempt_is_retried_once_with_the_other_settings(tip_pinch, monkeypatch):
    """GraspProblem.solve: J0 from the kinematic guess first with the monotone barrier, capped
    at 600 iterations; on failure once more with the adaptive rule, and the result counts
    both attempts. From a solution: first the adaptive rule with the multipliers' own step
    rule, then the monotone barrier from mu = 1e-4 with IPOPT's primal step for them. A cap
    the user sets is not retried."""
    problem, sol0 = tip_pinch
    real, calls = problem.program.solve, []

    def two_iterations(solver="ipopt", options=None, initial_guess=None, verbose=False, initial_duals=None,
                       progress=None):
        calls.append(dict(options))
        result = real(solver=solver, options={**options, "max_iter": 2}, initial_guess=initial_guess,
                      initial_duals=initial_duals)
        result.success = len(calls) > 1  # the first attempt "fails"
        return result

    monkeypatch.setattr(problem.program, "solve", two_iterations)
    sol = problem.solve("J0")
    assert [c.get("mu_strategy") for c in calls] == ["monotone", "adaptive"]
    assert calls[0]["max_iter"] == 1000 and "max_iter" not in calls[1]  # from the default guess
    assert sol.success and sol.iterations == 4 and "; retried: " in sol.status
    calls.clear()
    sol = problem.solve("J3", initial_guess=sol0)
    assert [(c.get("mu_strategy"), c.get("mu_init")) for c in calls] == [(None, None), ("monotone", 1e-4)]
    assert [c["alpha_for_y"] for c in calls] == ["safer-min-dual-infeas", "primal"]
    assert calls[0]["max_iter"] == 600 and calls[1]["bound_push"] == 1e-6 and "max_iter" not in calls[1]
    assert sol.iterations == 4 and "; retried: " in sol.status
    calls.clear()
    assert not problem.solve("J0", options={"max_iter": 7}).success
    assert len(calls) == 1 and calls[0]["max_iter"] == 7


def test_a_polish_that_stops_short_continues_from_the_optimum_before_the_retry(tip_pinch, monkeypatch):
    """When IPOPT converged but the Newton polish left a violation just above the tolerance,
    the next attempt starts from that point and its multipliers (the restart options), not
    from the start: a retry from the start found another local optimum (the tip pinch's J3
    at 120 + 120 nodes, 50 deg of joint motion away)."""
    problem, sol0 = tip_pinch
    real, calls = problem.program.solve, []

    def short_polish(solver="ipopt", options=None, initial_guess=None, verbose=False, initial_duals=None,
                     progress=None):
        result = real(solver=solver, options={**options, "max_iter": 2}, initial_guess=initial_guess,
                      initial_duals=initial_duals)
        calls.append((dict(options), initial_guess, initial_duals, result))
        if len(calls) == 1:
            result.success, result.converged = False, True  # IPOPT converged, the polish stopped short
            result.status = "Solve_Succeeded; feasibility polish left a violation of 1.0e-09"
        else:
            result.success = True
        return result

    monkeypatch.setattr(problem.program, "solve", short_polish)
    sol = problem.solve("J2", initial_guess=sol0)
    assert len(calls) == 2 and sol.success and "(from its multipliers)" in sol.status
    options, x_start, duals, _ = calls[1]
    first = calls[0][3]
    assert options["mu_init"] == 1e-7 and options["mu_strategy"] == "monotone"
    np.testing.assert_array_equal(x_start, first.x)
    np.testing.assert_array_equal(duals[0], first.lam_x)
    np.testing.assert_array_equal(duals[1], first.lam_g)


def test_attempts_after_a_restart_keep_the_scaling_of_the_solution(tip_pinch, monkeypatch):
    """From a solution of the same objective every attempt (the restart from its
    multipliers, then the usual two) solves the problem with the weights the solution was
    found with, not with 1 / J at the solution: J1 = 9e-22 at the soft tip pinch's X1 made
    that 1e12, and IPOPT did not converge again in 3600 iterations."""
    problem, sol0 = tip_pinch
    scaled = np.array([0.0, 0.0, 0.0, 7.0, 0.0])
    start = dataclasses.replace(sol0, objective="J3", multipliers={
        **sol0.multipliers, "weights": np.eye(5)[3], "scaled_weights": scaled})
    real, weights = problem.program.solve, []

    def failing(solver="ipopt", options=None, initial_guess=None, verbose=False, initial_duals=None, progress=None):
        weights.append(problem.program.parameter_values().copy())
        result = real(solver=solver, options={**options, "max_iter": 1}, initial_guess=initial_guess,
                      initial_duals=initial_duals)
        result.success = False
        return result

    monkeypatch.setattr(problem.program, "solve", failing)
    sol = problem.solve("J3", initial_guess=start)
    assert not sol.success and len(weights) == 3
    for w in weights:  # the objective weights, then the smoothing weight the solution kept
        np.testing.assert_array_equal(w[:5], scaled)
        np.testing.assert_array_equal(w[5:7], sol0.multipliers["smoothing"])


def test_a_solve_on_another_grid_keeps_the_scaling_of_its_solution(tip_pinch):
    """dmocc.refine: every level minimises level 0's weighted sum. With ``scaling=`` a
    solution on another grid, the objective weights and the smoothing weights are that
    solution's, J3's divided by the ratio of the manipulation node counts (J3 sums over the
    nodes, eq. 4.49); a solution of another objective or scenario is refused, naming both."""
    problem, sol0 = tip_pinch
    coarse = dataclasses.replace(sol0, objective="J3", info={**sol0.info, "N_m": 14}, multipliers={
        **sol0.multipliers, "weights": np.eye(5)[3], "scaled_weights": np.array([0.0, 0.0, 0.0, 7.0, 0.0]),
        "smoothing": np.array([2.0, 3.0])})
    problem.solve("J3", initial_guess=sol0, scaling=coarse, options={"max_iter": 1})
    w = problem.program.parameter_values()
    np.testing.assert_allclose(w[:5], [0.0, 0.0, 0.0, 7.0 * 15 / (problem.nm + 1), 0.0], rtol=1e-15)
    np.testing.assert_array_equal(w[5:7], [2.0, 3.0])
    with pytest.raises(ValueError, match=r"scaling: the solution minimised the weights \[1\.0, 0\.0, 0\.0, 0\.0, 0\.0\]"):
        problem.solve("J3", initial_guess=sol0, scaling=sol0, options={"max_iter": 1})
    with pytest.raises(ValueError, match=r"scaling: the solution is of scenario 'palmar_pinch', not 'tip_pinch_hard'"):
        problem.solve("J3", initial_guess=sol0, scaling=dataclasses.replace(coarse, scenario="palmar_pinch"),
                      options={"max_iter": 1})


def test_the_object_and_the_digits_keep_their_ramps_in_metres(tip_pinch):
    """The lift-off and landing rows are posed in units of their steps, so that the solver's
    tolerance (1e-9) is relative to the bound, not 2.5e-9 m^2 against a bound of 2.5e-9 m^2:
    in the solution the object's centre moves at most j^2 lift_off_step in the j-th step after
    the lift-off, and each contact point at most j landing_step in the j-th step before the
    closure, both to 1e-6 of the bound (measured in metres from the trajectory)."""
    from dmocc.ocp.task_terms import ramp

    problem, sol = tip_pinch
    sc, k, S = problem.scenario, problem.nk, problem.support
    x = sol.derived["q_obj"][:, :3]
    for j in range(1, sc.ramp_steps + 1):
        n = k + S + j - 1
        assert np.linalg.norm(x[n + 1] - x[n]) <= ramp(j, sc.ramp_substeps) * sc.lift_off_step * (1 + 1e-6), j
    points = problem.functions["points"]
    rho = sol.variables["rho"]
    for j in range(1, sc.landing_steps + 1):
        q_a, q_b = (problem.model.director_q(sol.variables["theta"][n]) for n in (k - j, k - j + 1))
        step = np.asarray(points(q_b, rho) - points(q_a, rho), float).reshape(-1, 3)
        assert np.all(np.linalg.norm(step, axis=1) <= j * sc.landing_step * (1 + 1e-6)), (j, step)


def test_the_friction_cone_row_keeps_its_slope_where_a_contact_unloads(tip_pinch, rng):
    """Eq. 3.17 as posed: the row is >= 0 exactly for forces that push with |f_t| <= mu (-f_n)
    (up to the 1 mN margin), and its gradient in the force has a norm between mu and
    sqrt(1 + mu^2) also where the force vanishes or pulls (the squared cone's vanishes
    there): Newton steps can push a contact that unloads, a power grasp's palm at lift-off,
    back into its cone."""
    from dmocc.ocp.node_terms import CONE_EPS

    problem, sol = tip_pinch
    k, rows, mu = problem.nk, problem.rows, problem.scenario.friction
    qo, rho_o = sol.derived["q_obj"][k + 1], sol.variables["rho_obj"]
    lam = ca.SX.sym("lam", rows * problem.nc)
    forces = problem.functions["forces"]
    fn_cone = ca.Function("fn_cone", [lam], forces(qo, lam, rho_o, mu, problem.scenario.torsional_friction)[:2])
    grad = ca.Function("grad", [lam], [ca.jacobian(fn_cone(lam)[1][0], lam)[0, :3]])
    n = problem.obj.contact_frame(qo, rho_o[0], problem.geometry.faces[0])[:, 0]
    t = np.cross(n, rng.standard_normal(3))
    t /= np.linalg.norm(t)
    for f_n, f_t in ((0.0, 0.0), (1e-6, 0.0), (-1e-4, 1e-5), (-0.3, 0.1), (-0.3, 0.3)):
        v = np.zeros(rows * problem.nc)
        v[:3] = f_n * n + f_t * t
        fn, cone = (np.asarray(a, float).ravel() for a in fn_cone(v))
        assert fn[0] == pytest.approx(f_n, rel=1e-9, abs=1e-15)
        assert (cone[0] >= 0) == (f_n < 0 and np.hypot(f_t, CONE_EPS) <= mu * -f_n), (f_n, f_t)
        slope = np.linalg.norm(np.asarray(grad(v), float))
        assert mu <= slope * (1 + 1e-12) <= np.hypot(1, mu) * (1 + 1e-12), (f_n, f_t, slope)
