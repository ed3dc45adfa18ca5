"""URDF generation from parameter files and the command line."""

import json

import pinocchio as pin
import pytest

from dmocc.cli import main
from hand_models import load_hand
from hand_models.generate import BUNDLED, PARAMS_DIR, generate_description, generate_urdf
from hand_models.urdf import URDF_DIR


@pytest.mark.parametrize("urdf_name", sorted(BUNDLED))
def test_bundled_urdfs_are_in_step_with_their_parameter_files(urdf_name):
    assert (URDF_DIR / urdf_name).read_text() == generate_urdf(PARAMS_DIR / BUNDLED[urdf_name]), (
        f"{urdf_name} is out of date: run `dmocc generate-urdf`")
    description = URDF_DIR / urdf_name.replace(".urdf", ".hand.toml")
    assert description.read_text() == generate_description(PARAMS_DIR / BUNDLED[urdf_name], urdf_name), (
        f"{description.name} is out of date: run `dmocc generate-urdf`")


@pytest.mark.parametrize("name, hand_length", [("two_finger_95th", 0.2045), ("two_finger_05th", 0.1716)])
def test_percentile_hands_are_scaled_and_otherwise_the_same(models, name, hand_length):
    """The 5th and 95th percentile hands: every phalanx length scales with the hand length
    (0.188 m at the 50th), the joints are the same, the mass follows the size."""
    base, other = models("two_finger"), load_hand(name)
    assert [j.kind for j in base.joints] == [j.kind for j in other.joints]
    scale = hand_length / 0.188
    for a, b in zip(base.bodies, other.bodies):
        if a.cylinder is not None and a.link != "forearm":
            assert b.cylinder[1] == pytest.approx(scale * a.cylinder[1], rel=1e-9)
    assert other.pin_model.njoints == base.pin_model.njoints
    mass = [sum(b.mass for b in m.bodies) for m in (base, other)]
    assert (mass[1] > mass[0]) == (scale > 1)


def test_a_variant_is_one_parameter_file_away(tmp_path):
    text = (PARAMS_DIR / "two_finger_50th.toml").read_text().replace("mcp_aa_distal = true", "mcp_aa_distal = false")
    params = tmp_path / "proximal_abd.toml"
    params.write_text(text)
    urdf = tmp_path / "variant.urdf"
    urdf.write_text(generate_urdf(params))
    base, variant = load_hand("two_finger"), load_hand(urdf)

    def aa_minus_fe_along_bone(model):
        joint = model.joint("thumb_mcp")
        data = model.pin_model.createData()
        pin.forwardKinematics(model.pin_model, data, model.theta_ref)
        bone = data.oMi[model.body("thumb_metacarpal").pin_joint].rotation[:, 2]
        return (joint.points[1] - joint.points[0]) @ bone

    # the MCP A/A axis moves from distal to proximal of the F/E axis
    assert variant.joint("thumb_mcp").kind == "nino"
    assert aa_minus_fe_along_bone(base) > 1e-3
    assert aa_minus_fe_along_bone(variant) < -1e-3


def test_cli_check_hand_writes_a_passing_report(tmp_path, capsys):
    assert main(["check-hand", "two_finger", "--samples", "3", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "hand_check.json").read_text())
    assert report["passed"] and report["dof"] == 13
    assert "PASSED" in capsys.readouterr().out


def test_cli_reports_a_missing_hand(capsys):
    assert main(["check-hand", "/nonexistent/hand.urdf"]) == 2
    assert "/nonexistent/hand.urdf" in capsys.readouterr().err


def test_cli_help_explains_itself(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "check-hand" in out and "generate-urdf" in out


def test_a_study_ends_with_a_short_summary_not_the_report(tmp_path):
    """What ``dmocc study`` prints at the end: one line per objective with its audit verdict,
    where the report is, and how to view a motion (issue 27)."""
    import json

    from dmocc.cli import _study_summary

    (tmp_path / "J0").mkdir()
    (tmp_path / "J0" / "metadata.json").write_text(json.dumps({"info": {"audit": {"passed": False,
                                                                                   "failed": ["replay"]}}}))
    tables = {"scenario": "tip_pinch_hard", "total_time": 12.3,
              "status": {"J0": {"success": True, "iterations": 69, "solve_time": 16.0},
                         "J1": {"success": False, "iterations": 600, "solve_time": 90.0}}}
    text = _study_summary(tmp_path, tables)
    lines = text.splitlines()
    assert len(lines) == 5
    assert lines[1] == "  J0: success, 69 iterations, 16.0 s; audit fails: replay"
    assert lines[2] == "  J1: FAILED, 600 iterations, 90.0 s; no audit"
    assert str(tmp_path / "study.md") in text and f"dmocc view {tmp_path / 'J2'}" in text


def test_output_into_a_closed_pipe_stops_quietly(monkeypatch):
    """``dmocc audit DIR | head`` closes the pipe while dmocc still prints: the command stops
    with 141 (128 + SIGPIPE, as a shell reports it) and no traceback, its stdout sent to
    /dev/null so that the interpreter's last flush does not fail either."""
    import dmocc.cli as cli

    def reader_gone(args):
        raise BrokenPipeError(32, "Broken pipe")

    redirected = []
    monkeypatch.setattr(cli, "_validate", reader_gone)
    monkeypatch.setattr(cli.os, "dup2", lambda fd, to: redirected.append(to))
    assert main(["validate", "tip_pinch_hard"]) == 141
    assert redirected == [cli.sys.stdout.fileno()]
