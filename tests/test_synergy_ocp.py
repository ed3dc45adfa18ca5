"""The grasping OCP with a reach driven by postural synergies (issue 25, dmocc.synergy_ocp):
its joint angles at the synergy nodes are the start posture plus the first n_z of Santello's
synergies, with fewer variables; guesses and solutions pass through it exactly."""

import numpy as np
import pytest

from dmocc.ocp.joint_angles import synergy_mask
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


@pytest.mark.parametrize("values, match", [({"synergies.n_z": 0}, "n_z"), ({"synergies.n_z": 16}, "n_z"),
                                           ({"synergies.n_z": 3, "synergies.hybrid": 30}, "hybrid = 30"),
                                           ({"synergies.nz": 3}, "did you mean")])
def test_bad_synergy_keys_are_named(tripod, values, match):
    with pytest.raises(SchemaError, match=match):
        with_values(tripod, values)


def test_a_hand_without_santellos_joints_is_refused():
    with pytest.raises(ValueError, match="Santello rows"):
        GraspProblem(with_values(load("tip_pinch_hard"), {"synergies.n_z": 3}))


@pytest.mark.parametrize("args, match", [(["--n-z", "15,0"], "--n-z '15,0'"), (["--n-z", "five"], "invalid literal"),
                                         (["--hybrid", "30"], "--hybrid 30")])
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
