"""The grasping OCP with a reach driven by synergies (issue 25, dmocc.synergy_ocp): postural,
its joint angles at the synergy nodes are the start posture plus the first n_z of Santello's
synergies; synergistic actuation, the fingers' torques there are B_z sigma of n_z synergy
torques; both with fewer variables; guesses and solutions pass through exactly."""

import numpy as np
import pytest

from dmocc.ocp.joint_variables import TORQUE_BOUNDS_GROUP, actuated_joints, synergy_mask, torque_mask
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load, with_values
from dmocc.schema import SchemaError
from synergies.santello import santello_matrix


@pytest.fixture(scope="module")
def tripod():
    return load("tripod_sphere")


@pytest.fixture(scope="module")
def independent(tripod):
    return GraspProblem(tripod)


@pytest.fixture(scope="module")
def hybrid(tripod):
    return GraspProblem(with_values(tripod, {"synergies.n_z": 5, "synergies.hybrid": 4}))


def test_the_synergy_nodes_lose_the_fingers_variables_but_the_amplitudes(independent, hybrid):
    """n_z = 5, hybrid 4: the reach's nodes 1..26 set their 21 finger angles from 5 amplitudes
    (the wrist's six stay); their joint limits become constraints; the manipulation and the
    last four reaching nodes are as in the independent OCP."""
    nodes = hybrid.synergy_nodes
    assert nodes == list(range(1, hybrid.nk - 4 + 1))
    assert independent.program.num_vars - hybrid.program.num_vars == len(nodes) * (21 - 5)
    assert hybrid.program.group_sizes()["joint limits (synergies)"] == len(nodes) * 21
    # the thumb's MCP abduction is no row of Santello's matrix: it stays where it starts
    assert not hybrid.synergy_basis[hybrid.arm].any()  # the wrist's mount moves independently
    j = hybrid.joint_index("thumb_mcp_abduction")
    assert not hybrid.synergy_basis[j].any()
    np.testing.assert_allclose(hybrid.synergy_basis[hybrid.joint_index("index_pip")],
                               santello_matrix()[6, :5])


def test_joint_angles_of_the_synergy_subspace_pass_through_exactly(hybrid):
    """pack then full_values: angles whose synergy nodes follow theta_start + B_z z come back
    to round-off, the wrist and the other nodes as given; other angles are projected (least
    squares) at the synergy nodes only."""
    rng = np.random.default_rng(1)
    guess = hybrid.default_initial_guess()
    theta = guess["theta"].copy()
    fingers = ~hybrid.arm
    z = rng.normal(scale=0.2, size=(len(hybrid.synergy_nodes), 5))
    theta[np.ix_(hybrid.synergy_nodes, np.where(fingers)[0])] = hybrid.theta_start[fingers] + z @ hybrid.synergy_basis[fingers].T
    back = hybrid.full_values(hybrid.program.unpack(hybrid.pack({**guess, "theta": theta})))["theta"]
    np.testing.assert_allclose(back, theta, atol=1e-12)
    off = guess["theta"].copy()
    off[hybrid.synergy_nodes[3], fingers] += 0.05  # not in the subspace
    back = hybrid.full_values(hybrid.program.unpack(hybrid.pack({**guess, "theta": off})))["theta"]
    free = ~synergy_mask(hybrid)
    np.testing.assert_array_equal(back[free], off[free])
    assert np.abs(back - off).max() > 1e-3


@pytest.fixture(scope="module")
def actuated(tripod):
    """Synergistic actuation with free joint angles: n_z = 5, hybrid 4."""
    return GraspProblem(with_values(tripod, {"synergies.n_z": 5, "synergies.hybrid": 4,
                                             "synergies.kinematics": "independent", "synergies.actuation": "synergies"}))


def test_synergy_torques_replace_the_fingers_torques_at_the_actuation_nodes(independent, actuated):
    """Nodes 0..26 drive the 19 finger joints the synergies move by 5 synergy torques:
    (19 - 5) fewer variables per node, the torque bounds of those 19 as rows; the thumb's MCP
    abduction (no row of Santello's matrix) and the middle finger's (a row of zeros: SynGrasp's
    reference of abduction), the wrist and the last four reaching nodes keep theirs; the joint
    angles stay free."""
    nodes = actuated.actuation_nodes
    assert nodes == list(range(0, actuated.nk - 4 + 1)) and actuated.synergy_nodes == []
    joints = actuated_joints(actuated)
    assert len(joints) == 19
    assert {actuated.joint_index("thumb_mcp_abduction"), actuated.joint_index("middle_mcp_abduction")} & set(joints) == set()
    assert not np.intersect1d(joints, np.where(actuated.arm)[0]).size
    assert independent.program.num_vars - actuated.program.num_vars == len(nodes) * (19 - 5)
    assert actuated.program.group_sizes()[TORQUE_BOUNDS_GROUP] == len(nodes) * 19
    assert not synergy_mask(actuated).any()
    # the bounds of the rows are the joints' torque bounds, and follow an update of them
    lb, ub = actuated.program.constraint_bounds(TORQUE_BOUNDS_GROUP)
    np.testing.assert_array_equal(ub, np.tile(actuated.torque_bounds[joints], len(nodes)))
    np.testing.assert_array_equal(lb, -ub)


def test_torques_of_the_synergy_subspace_pass_through_exactly(actuated):
    """pack then full_values: torques tau_hold + B_z sigma at the actuation nodes (tau_hold:
    gravity's at the start posture) come back to round-off; torques off that subspace are
    projected there only, and the full torques at every actuation node are tau_hold plus a
    torque in the span of B_z."""
    rng = np.random.default_rng(2)
    guess = actuated.default_initial_guess()
    joints, mask = actuated_joints(actuated), torque_mask(actuated)
    tau = guess["tau"].copy()
    sigma = rng.normal(scale=0.05, size=(len(actuated.actuation_nodes), 5))
    tau[np.ix_(actuated.actuation_nodes, joints)] = actuated.holding_torque[joints] + sigma @ actuated.synergy_basis[joints].T
    back = actuated.full_values(actuated.program.unpack(actuated.pack({**guess, "tau": tau})))
    np.testing.assert_allclose(back["tau"], tau, atol=1e-12)
    np.testing.assert_array_equal(back["theta"], guess["theta"])  # the joint angles are free
    back = actuated.full_values(actuated.program.unpack(actuated.pack(guess)))["tau"]
    np.testing.assert_array_equal(back[~mask], guess["tau"][~mask])
    basis = actuated.synergy_basis[joints]
    active = (back[actuated.actuation_nodes][:, joints] - actuated.holding_torque[joints]).T
    residual = active - basis @ np.linalg.lstsq(basis, active, rcond=None)[0]
    assert np.abs(residual).max() < 1e-12
    assert np.abs(back[mask] - guess["tau"][mask]).max() > 1e-4  # gravity's torques are not all in it


@pytest.mark.parametrize("values, match", [({"synergies.n_z": 0}, "n_z"), ({"synergies.n_z": 16}, "n_z"),
                                           ({"synergies.n_z": 3, "synergies.hybrid": 30}, "hybrid = 30"),
                                           ({"synergies.nz": 3}, "did you mean"),
                                           ({"synergies.n_z": 3, "synergies.kinematics": "independent"},
                                            "nothing follows the synergies"),
                                           ({"synergies.n_z": 3, "synergies.actuation": "tendons"}, "actuation")])
def test_bad_synergy_keys_are_named(tripod, values, match):
    with pytest.raises(SchemaError, match=match):
        with_values(tripod, values)


def test_a_hand_without_santellos_joints_is_refused():
    with pytest.raises(ValueError, match="Santello rows"):
        GraspProblem(with_values(load("tip_pinch_hard"), {"synergies.n_z": 3}))


@pytest.mark.parametrize("args, match", [(["--n-z", "15,0"], "--n-z '15,0'"), (["--n-z", "five"], "invalid literal"),
                                         (["--hybrid", "30"], "--hybrid 30"),
                                         (["--kinematics", "independent"], "--kinematics independent needs --actuation")])
def test_bad_sweep_arguments_are_named(args, match, capsys):
    from dmocc.cli import main

    assert main(["synergy-ocp", "tripod_sphere", *args]) == 2
    assert match in capsys.readouterr().err


def test_the_sweep_table_gives_each_row_over_the_independent_ocp():
    from dmocc.synergy_ocp import SweepRow, table

    rows = [SweepRow("independent", None, None, 4000, 2500, 12000, True, 200, 100.0, {"J1": 1e-5, "J2": 0.1, "J3": 3.0},
                     "passes", True, "Solve_Succeeded"),
            SweepRow("n_z = 5", 5, 0, 3500, 2400, 12600, False, 500, 300.0, {"J1": 2e-4, "J2": 4.0, "J3": 120.0},
                     "FAILS: replay", False, "Maximum_Iterations_Exceeded")]
    lines = table(rows, "J2").splitlines()
    assert lines[2].startswith("| independent | 4000 (1.000) |") and "| 100.0 (1.00) |" in lines[2]
    assert lines[3].startswith("| n_z = 5 | 3500 (0.875) |") and "| 300.0 (3.00) |" in lines[3] and lines[3].endswith("| no |")


def test_the_fingers_leave_the_synergy_subspace_from_rest(hybrid):
    """The hybrid switch is an event (dmocc.ocp.task_terms): in the j-th step after the last
    synergy node the fingers' step out of the subspace is at most j^2 ramp_step, while a step
    within it is free; one row per complement direction and ramp step."""
    sc, s = hybrid.scenario, hybrid.synergy_nodes[-1]
    group = "rest at the synergy switch"
    assert hybrid.program.group_sizes()[group] == sc.ramp_steps * (21 - 5)
    fingers = np.where(~hybrid.arm)[0]
    B = hybrid.synergy_basis[fingers]
    r = np.random.default_rng(2).normal(size=len(fingers))
    out = r - B @ np.linalg.lstsq(B, r, rcond=None)[0]  # out of the subspace
    within = B @ np.ones(5)
    bound = np.radians(sc.ramp_step)  # the first step's

    def violation(direction, amount):
        guess = hybrid.default_initial_guess()
        theta = np.tile(hybrid.theta_start, (hybrid.N + 1, 1))
        theta[s + 1:, fingers] += amount * direction / np.linalg.norm(direction)
        result = hybrid.program.evaluate(hybrid.pack({**guess, "theta": theta}))
        return next(v.amount for v in result.group_violations if v.group == group)

    assert violation(out, 0.5 * bound) == 0.0
    assert violation(out, 10.0 * bound) > bound  # a component of at least 10 / 4 bound
    assert violation(within, 100.0 * bound) < 1e-12


def test_a_resumed_sweep_keeps_a_row_whose_J0_failed(monkeypatch, tmp_path):
    """Run again on its folder with the same ``max_iter``, the sweep takes a row whose J0
    failed (so its objective was never solved) as it was, with its recorded time and
    iterations, instead of solving it again (n_z = 2 on the tripod: 400-570 iterations to
    IPOPT's infeasibility verdict); with another ``max_iter``, or saved for another scenario,
    it is solved again."""
    from types import SimpleNamespace

    import dmocc.synergy_ocp as sweep_module

    (tmp_path / "n_z_2").mkdir()
    (tmp_path / "n_z_2" / "metadata.json").write_text("{}")
    saved = SimpleNamespace(scenario_digest="this", objective="J0", success=False, status="Infeasible_Problem_Detected",
                            info={"sweep_time": 505.1, "sweep_iterations": 569, "sweep_max_iter": 800},
                            solve_time=505.1, iterations=569)
    monkeypatch.setattr(sweep_module.GraspSolution, "load", lambda path: saved)
    monkeypatch.setattr(sweep_module, "audit", lambda sol, model=None: SimpleNamespace(verdict=lambda: "FAILS"))
    solves = []
    problem = SimpleNamespace(scenario=SimpleNamespace(digest="this"), model=None,
                              solve=lambda *args, **kwargs: solves.append(args) or pytest.fail("solved again"))
    sol, seconds, iterations = sweep_module._solve(problem, "J2", None, lambda line: None, "n_z = 2", 800, tmp_path)
    assert sol is saved and (seconds, iterations) == (505.1, 569) and not solves
    with pytest.raises(pytest.fail.Exception, match="solved again"):  # more iterations this time
        sweep_module._solve(problem, "J2", None, lambda line: None, "n_z = 2", 3000, tmp_path)
    problem.scenario.digest = "another"
    with pytest.raises(pytest.fail.Exception, match="solved again"):
        sweep_module._solve(problem, "J2", None, lambda line: None, "n_z = 2", 800, tmp_path)
