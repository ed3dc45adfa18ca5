"""Postural synergies: the Santello data, the synergy map, grasp closure with synergy,
independent and hybrid kinematics (thesis chapter 6)."""

import hashlib

import numpy as np
import pytest

from hand_models import load_hand
from synergies import ClosureProblem, SynergyMap, santello_matrix
from synergies.closure import GRASPS
from synergies.santello import DATA, ROW_JOINTS
from synergies.sweep import penetration


def test_package_matrix_is_the_source_data_to_the_last_digit():
    """The package's CSV files are byte-for-byte SynGrasp's extraction (hashes recorded in
    synergies/data/README.md from shared/data/syngrasp), and parsing keeps every digit."""
    readme = (DATA / "README.md").read_text()
    for name in ("santello_synergies_S.csv", "santello_mean_posture_qm.csv"):
        assert hashlib.sha256((DATA / name).read_bytes()).hexdigest() in readme, name
    S = santello_matrix()
    text = (DATA / "santello_synergies_S.csv").read_text().splitlines()
    first = text[1].split(",")
    assert S.shape == (20, 15)
    assert repr(float(S[0, 0])) == first[2] and repr(float(S[0, 14])) == first[16]
    # facts of the data (shared/data/syngrasp/README.md): row 9 is zero, DIP rows are 2/3 of PIP rows
    assert np.all(S[8] == 0)
    np.testing.assert_allclose(S[[7, 11, 15, 19]], 2 / 3 * S[[6, 10, 14, 18]], rtol=1e-12)
    assert np.linalg.matrix_rank(S) == 15


def test_synergy_map_is_linear_and_zero_leaves_the_posture(rng):
    model = load_hand("full_hand")
    m = SynergyMap(model, 6)
    w, z1, z2 = rng.standard_normal(6), rng.standard_normal(6), rng.standard_normal(6)
    np.testing.assert_allclose(m(w, z1 + 2 * z2), m(w, z1) + 2 * m(np.zeros(6), z2), atol=1e-15)
    assert np.all(m(np.zeros(6), np.zeros(6)) == 0)
    q = model.director_q(model.random_theta(rng))
    np.testing.assert_allclose(np.asarray(model.Fd(m(np.zeros(6), np.zeros(6)), q)).ravel(), q, atol=1e-15)
    # the rows land on the mapped joints: the index PIP moves with S row 7 and nothing drives the thumb MCP abduction
    names = m.joint_names
    dof = {n: 5 + k for k, n in enumerate(names) if k > 0}  # names[0] is the free wrist: dofs 0..5
    u = m(np.zeros(6), np.eye(6)[0])
    S = santello_matrix()
    assert u[dof["index_pip"]] == pytest.approx(S[ROW_JOINTS.index("index_pip"), 0])
    assert u[dof["thumb_mcp_abduction"]] == 0.0
    with pytest.raises(ValueError, match="n_z"):
        SynergyMap(model, 16)
    with pytest.raises(ValueError, match="no joints .* for the Santello rows"):
        SynergyMap(load_hand("two_finger"), 2)
    with pytest.raises(ValueError, match="start must be one of"):
        ClosureProblem("tripod", nodes=4, start="flat")
    with pytest.raises(ValueError, match="radius must be positive"):
        GRASPS["tripod"].resized(0.0)
    assert GRASPS["tripod"].resized(0.02).description == "tripod grasp of a 40 mm sphere"


@pytest.fixture(scope="module")
def tripod():
    return ClosureProblem("tripod", nodes=4)


def test_start_postures(tripod):
    """"mean": the fingers at Santello's mean posture (index PIP flexed as qm says), the
    thumb at the reference; "reference": the open hand, every joint at the reference."""
    from synergies.santello import santello_mean_posture

    model = tripod.model
    pm = model.pin_model
    iq = pm.idx_qs[pm.getJointId("index_pip")]
    qm = santello_mean_posture()[ROW_JOINTS.index("index_pip")]
    assert tripod.theta0[iq] == pytest.approx(qm) and abs(qm - model.theta_ref[iq]) > 0.1
    thumb = pm.idx_qs[pm.getJointId("thumb_ip")]
    assert tripod.theta0[thumb] == model.theta_ref[thumb]
    open_hand = ClosureProblem("tripod", nodes=3, start="reference")
    np.testing.assert_array_equal(open_hand.theta0, model.theta_ref)


def test_tripod_closes_with_all_fifteen_synergies_without_penetration(tripod):
    r = tripod.solve("synergy", 15, "J1+J2")
    assert r.closed, (r.status, r.J1, r.max_violation)
    assert r.J1 < 1e-10 and r.J2 < 1e-6
    r0 = tripod.grasp.radius
    assert 0.8 * r0 - 1e-12 <= r.radius <= 1.2 * r0 + 1e-12
    assert min(penetration(tripod, r).values()) > -1e-3  # coal: no digit more than 1 mm inside
    # the contact points lie on the digit cylinders' palmar surfaces, on the sphere
    radii = np.array([b.cylinder[0] for b in tripod.bodies])
    np.testing.assert_allclose(np.hypot(r.rho[:, 0], r.rho[:, 1]), radii, rtol=1e-8)
    assert np.all(r.rho[:, 1] <= 1e-12)
    np.testing.assert_allclose(np.linalg.norm(r.contact_points - np.asarray(tripod.grasp.centre), axis=1), r.radius,
                               atol=1e-8)


def test_lifted_posture_is_pinocchio_forward_kinematics(tripod):
    """The program's final posture q_N = Fd(u_1 + ... + u_N, q_0) equals Pinocchio's forward
    kinematics of the configuration reached by the accumulated increments, and the
    finger angles are the sums of the synergy increments node by node (eq. 6.3)."""
    r = tripod.solve("synergy", 4, "J1+J2")
    values = r.info["values"]
    model = tripod.model
    U = tripod.increments(values)
    np.testing.assert_allclose(r.info["q_final_nlp"], model.director_q(model.integrate(tripod.theta0, U[-1])),
                               atol=1e-12)
    fingers = np.cumsum([tripod.Bf @ np.ravel(values[f"z{n}"]) for n in range(1, tripod.N + 1)], axis=0)
    np.testing.assert_allclose(U[1:, tripod.map.finger_dofs], fingers, atol=1e-8)
    assert np.all(np.ravel([values[f"z{n}"][4:] for n in range(1, tripod.N + 1)]) == 0)  # only 4 synergies move


def test_gap_closure_alone_needs_one_synergy(tripod):
    """J1 alone closes with a single synergy (thesis table 6.2, last column)."""
    only_j1 = tripod.solve("synergy", 1, "J1")
    assert only_j1.closed, (only_j1.J1, only_j1.status)
    assert tripod.problem_size("hybrid", 2) == (6 + 2) * 2 + (6 + 21) * 2


@pytest.mark.parametrize("grasp", ["prismatic2", "tripod"])
def test_hybrid_kinematics_close_where_two_synergies_do_not(grasp):
    """Eq. 6.9 with n_z = 2 and the thesis' 10 nodes, started from the pure 2-synergy motion:
    the pure synergy model with 2 synergies does not close the grasp (thesis tables 6.1, 6.2),
    the hybrid one does (gaps held as constraints, J2 minimised), without a digit entering
    the object."""
    problem = ClosureProblem(grasp, nodes=10)
    pure = problem.solve("synergy", 2, "J1+J2")
    assert not pure.closed and pure.J1 > 1e-9, pure.J1
    hybrid = problem.solve("hybrid", 2, "J2", initial_guess=pure, options={"max_iter": 1000})
    assert hybrid.closed, (hybrid.J1, hybrid.violations()[:1], hybrid.status)
    assert min(penetration(problem, hybrid).values()) > -1e-3
    # the synergy phase did the reaching: the gaps at node N - 2 are below 1 mm
    assert max((v.amount for v in hybrid.violations() if v.group == "gap at the end of the synergy phase"),
               default=0.0) < 1e-6


def test_synergies_command_writes_the_tables_and_reports_each_solve(tmp_path, capsys):
    from dmocc.cli import main

    assert main(["synergies", "tripod", "--out", str(tmp_path), "--nodes", "4", "--n-z", "15,3", "--no-html",
                 "--no-reference", "--no-hybrid"]) == 0
    out = capsys.readouterr().out.splitlines()
    solves = [line for line in out if line.startswith("[")]  # a counted line with elapsed time and ETA per solve
    assert [line.split()[0] for line in solves] == ["[1/4]", "[2/4]", "[3/4]", "[4/4]"]
    assert all("so far, ETA" in line for line in solves) and solves[-1].endswith("ETA 0 s)")
    assert out[-1].startswith("wrote ") and "| 15 |" not in "\n".join(out)  # a summary, not the tables
    md = (tmp_path / "sweep.md").read_text()
    assert "| 15 |" in md and "table 6.3" in md
    assert "J1 + J2 closes (J1 < 1e-10 m^2) with n_z in [15] (thesis: [4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15])" in md
    assert (tmp_path / "postures.png").stat().st_size > 0
