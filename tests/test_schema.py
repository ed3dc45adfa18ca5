"""Scenario and study files are checked before anything is built (issue 26): each bad input
a user tried fails at once with the file, the key and the value named, through the library
and through ``dmocc validate`` / ``dmocc solve`` (exit 2, no traceback)."""

import subprocess
import sys
from pathlib import Path

import pytest

from dmocc.cli import main
from dmocc.runner import load_study
from dmocc.scenario import SCENARIO_DIR, available, load, with_values
from dmocc.schema import SchemaError

TIP = (SCENARIO_DIR / "tip_pinch_hard.toml").read_text()
LATERAL = (SCENARIO_DIR / "lateral_pinch.toml").read_text()
STUDY = (Path(__file__).parents[1] / "dmocc" / "studies" / "tip_pinch_friction.toml").read_text()

# (case, file text, what the message must contain): the bad inputs of issue 26 and one per rule
SCENARIOS = [
    ("typo in a table", TIP.replace("lift = 0.02", "lfit = 0.02"), ["'task.lfit'", "did you mean 'task.lift'"]),
    ("typo at the top", TIP.replace("friction = 0.7 ", "fricton = 0.7 "), ["'fricton'", "'friction'"]),
    ("misspelt mass", TIP.replace("mass = 0.01 ", "mas = 0.01 "), ["'object.mas'", "'object.mass'"]),
    ("negative mass", TIP.replace("mass = 0.01 ", "mass = -0.01 "), ["object.mass = -0.01", "greater than 0"]),
    ("zero mass", TIP.replace("mass = 0.01 ", "mass = 0 "), ["object.mass = 0", "greater than 0"]),
    ("negative radius", TIP.replace("radius = 0.004 ", "radius = -0.004 "), ["object.radius = -0.004"]),
    ("NaN friction", TIP.replace("friction = 0.7 ", "friction = nan "), ["friction = nan", "finite"]),
    ("NaN mass", TIP.replace("mass = 0.01 ", "mass = nan "), ["object.mass = nan", "finite"]),
    ("friction as a word", TIP.replace("friction = 0.7 ", 'friction = "high" '), ["friction = 'high'", "number"]),
    ("negative friction", TIP.replace("friction = 0.7 ", "friction = -0.1 "), ["friction = -0.1"]),
    ("no reaching nodes", TIP.replace("nodes_reaching = 30 ", "nodes_reaching = 0 "), ["nodes_reaching = 0"]),
    ("fractional nodes", TIP.replace("nodes_reaching = 30 ", "nodes_reaching = 20.5 "), ["nodes_reaching = 20.5"]),
    ("reversed durations", TIP.replace("duration_bounds = [0.01, 0.5]", "duration_bounds = [0.5, 0.01]"),
     ["duration_bounds [0.5, 0.01]", "reversed"]),
    ("initial duration outside", TIP.replace("duration_initial = 0.1 ", "duration_initial = 0.9 "),
     ["duration_initial 0.9"]),
    ("unknown shape", TIP.replace('shape = "cylinder"', 'shape = "cone"'), ["object.shape = 'cone'"]),
    ("a cylinder without length", TIP.replace("half_length = 0.06 ", ""), ["a cylinder needs half_length"]),
    ("box sizes on a cylinder", TIP.replace("half_length = 0.06 ", "half_length = 0.06\nhalf_extents = [1, 1, 1]"),
     ["a cylinder has no half_extents"]),
    ("face of another shape", TIP.replace('face = "side"', 'face = "top"', 1), ["contacts[0].face 'top'"]),
    ("reversed contact area", TIP.replace("rho_lower = [-0.01, -0.01, -0.003]", "rho_lower = [0.02, -0.01, -0.003]"),
     ["contacts[0]", "rho_lower [0.02, -0.01, -0.003] exceeds rho_upper"]),
    ("short vector", TIP.replace("d3 = [0.0, 1.0, 0.0]", "d3 = [0.0, 1.0]"), ["object.d3 = [0.0, 1.0]"]),
    ("unknown contact model", TIP.replace('contact_model = "hard"', 'contact_model = "sticky"'),
     ["contact_model = 'sticky'"]),
    ("soft without torsion", TIP.replace('contact_model = "hard"', 'contact_model = "soft"'),
     ["torsional_friction > 0"]),
    ("negative torque bound", TIP.replace("wrist = 5.0 ", "wrist = -5.0 "),
     ["torque_bounds.wrist = -5.0: must be greater than 0"]),
    ("angle beyond 180", TIP.replace("normal_angle = 140.0 ", "normal_angle = 240.0 "), ["task.normal_angle = 240.0"]),
    ("turn without axis", LATERAL.replace("turn_axis = [0.0, 0.0, 1.0]", ""), ["turn needs turn_axis"]),
    ("support longer than the phase", TIP.replace("nodes_manipulation = 30 ", "nodes_manipulation = 6 "),
     ["support_steps = 9 (the default)", "nodes_manipulation - 2 = 4"]),
    ("event ramps longer than the reach", TIP.replace("nodes_reaching = 30 ", "nodes_reaching = 7 "),
     ["ramp_steps = 4 (the default)", "nodes_reaching = 7"]),
    ("not TOML", TIP + "\n[[[", ["not a TOML file"]),
]


def _refused(loader, text: str, expected: list[str], path: Path) -> None:
    """``loader`` refuses the file with a message that names it and holds every ``expected``."""
    path.write_text(text)
    with pytest.raises(SchemaError) as err:
        loader(path)
    message = str(err.value)
    assert str(path) in message
    for part in expected:
        assert part in message, message


@pytest.mark.parametrize("case, text, expected", SCENARIOS, ids=[c[0] for c in SCENARIOS])
def test_a_bad_scenario_file_names_the_file_key_and_value(case, text, expected, tmp_path):
    _refused(load, text, expected, tmp_path / "my_pinch.toml")


def test_the_bundled_scenarios_and_studies_are_valid(capsys):
    files = available() + [str(p) for p in (Path(__file__).parents[1] / "dmocc" / "studies").glob("*.toml")]
    assert main(["validate", *files]) == 0
    assert capsys.readouterr().out.count("a valid") == len(files)


STUDIES = [
    ("grid key typo", STUDY.replace("friction = [0.6", "fricton = [0.6"),
     ["grid.fricton = 0.6", "tip_pinch_hard", "did you mean 'friction'"]),
    ("grid value out of range", STUDY.replace("friction = [0.6", "friction = [-0.6"),
     ["grid.friction = -0.6", "friction = -0.6", "greater than or equal to 0"]),
    ("objectives typo", STUDY.replace("objectives =", "objectivs ="), ["'objectivs'", "'objectives'"]),
    ("unknown objective", STUDY.replace('["J0", "J3"]', '["J0", "J7"]'), ["objectives[1] = 'J7'"]),
    ("IPOPT option typo", STUDY.replace("max_iter = 3000", "max_itr = 3000"), ["[solver]", "max_itr = 3000"]),
    ("IPOPT option value", STUDY.replace("max_iter = 3000", 'max_iter = "many"'), ["max_iter = 'many'"]),
    ("draw bound out of range", STUDY + '\n[random]\nn = 2\n"object.mass" = [-0.01, 0.02]\n',
     ["random.object.mass = -0.01", "object.mass = -0.01"]),
    ("reversed draw bounds", STUDY + '\n[random]\nn = 2\n"object.mass" = [0.02, 0.01]\n',
     ["random.object.mass", "low <= high"]),
    ("unknown scenario", STUDY.replace('["tip_pinch_hard"]', '["tip_pinch_hrad"]'), ["no scenario 'tip_pinch_hrad'"]),
    ("unknown kind", STUDY.replace('kind = "grasp"', 'kind = "grip"'), ["kind = 'grip'"]),
]


@pytest.mark.parametrize("case, text, expected", STUDIES, ids=[c[0] for c in STUDIES])
def test_a_bad_study_file_fails_before_any_task(case, text, expected, tmp_path):
    _refused(load_study, text, expected, tmp_path / "my_study.toml")


PARAMS_DIR = Path(__file__).parents[1] / "hand_models" / "params"
HAND = (PARAMS_DIR / "two_finger_50th.toml").read_text()
FULL = (PARAMS_DIR / "full_hand_50th.toml").read_text()
THUMBS = (PARAMS_DIR / "thumb_models.toml").read_text()

# hand parameter files (hand_models.schema): one case per rule
HANDS = [
    ("typo in hand", HAND.replace("hand_length = 0.188", "hand_lenght = 0.188"),
     ["'hand.hand_lenght'", "did you mean 'hand.hand_length'", "missing key 'hand.hand_length'"]),
    ("negative thickness", HAND.replace("thickness = 0.028 ", "thickness = -0.028 "),
     ["palm.thickness = -0.028", "greater than 0"]),
    ("zero density", HAND.replace("density = 1100.0", "density = 0.0"), ["hand.density = 0.0"]),
    ("NaN breadth", HAND.replace("hand_breadth = 0.085", "hand_breadth = nan"), ["hand.hand_breadth = nan", "finite"]),
    ("length as a word", HAND.replace("hand_length = 0.188", 'hand_length = "long"'), ["hand.hand_length = 'long'"]),
    ("palm longer than the hand", HAND.replace("length_ratio = 0.45 ", "length_ratio = 1.45 "),
     ["palm.length_ratio = 1.45", "less than or equal to 1"]),
    ("unknown base", HAND.replace('base = "forearm"', 'base = "shoulder"'), ["hand.base = 'shoulder'"]),
    ("unknown digit", HAND.replace('digits = ["thumb", "index"]', 'digits = ["thumb", "pointer"]'),
     ["hand.digits[1] = 'pointer'"]),
    ("a digit twice", HAND.replace('digits = ["thumb", "index"]', 'digits = ["index", "index"]'),
     ["lists a digit twice"]),
    ("two radii", HAND.replace("index = [0.0095, 0.0085, 0.0075]", "index = [0.0095, 0.0085]"),
     ["digit_radii.index = [0.0095, 0.0085]", "at least 3"]),
    ("negative radius", HAND.replace("index = [0.0095, 0.0085, 0.0075]", "index = [0.0095, -0.0085, 0.0075]"),
     ["digit_radii.index[1] = -0.0085"]),
    ("no radii for a digit", FULL.replace("little = [0.008, 0.007, 0.0065]", ""), ["no radii for little"]),
    ("reversed joint limits", HAND.replace("flexion_limits = [-90.0, 90.0]", "flexion_limits = [90.0, -90.0]"),
     ["forearm.flexion_limits must be [lower, upper]", "[90.0, -90.0]"]),
    ("a forearm base without forearm", HAND[:HAND.index("[forearm]")] + HAND[HAND.index("[palm]"):],
     ["needs a [forearm] table"]),
    ("a forearm on a floating hand", FULL.replace("[palm]", "[forearm]\nlength = 0.27\nradius = 0.035\n"
                                                 "flexion_limits = [-90.0, 90.0]\npronation_limits = [-80.0, 80.0]\n"
                                                 "[palm]"), ["[forearm] belongs to hand.base = 'forearm'"]),
    ("a boolean as a number", HAND.replace("mcp_aa_distal = true", "mcp_aa_distal = 1"), ["thumb.mcp_aa_distal = 1"]),
    ("unknown thumb axis", THUMBS.replace("thumb_axes = { cmc_aa_angle_to_mc1 = 75.0 }",
                                          "thumb_axes = { cmc_aa_angle_to_mc = 75.0 }"),
     ["'models.variant_2.thumb_axes.cmc_aa_angle_to_mc'", "did you mean 'models.variant_2.thumb_axes.cmc_aa_angle_to_mc1'"]),
    ("thumb model without description", THUMBS.replace('description = "mean Hollister axes (AMMR encoding), nino CMC and MCP"\n', ""),
     ["missing key 'models.base.description'"]),
]


@pytest.mark.parametrize("case, text, expected", HANDS, ids=[c[0] for c in HANDS])
def test_a_bad_hand_parameter_file_names_the_file_key_and_value(case, text, expected, tmp_path):
    from hand_models.generate import generate_urdf

    name = "thumb_models.toml" if "[models." in text else "my_hand.toml"
    _refused(lambda path: generate_urdf(f"{path}#base" if "[models." in text else path), text, expected,
             tmp_path / name)


def test_the_cli_checks_hand_parameter_files(tmp_path, capsys):
    files = sorted(str(p) for p in PARAMS_DIR.glob("*.toml"))
    assert main(["validate", *files]) == 0
    assert capsys.readouterr().out.count("valid hand parameters") == len(files)
    path = tmp_path / "my_hand.toml"
    path.write_text(HAND.replace("thickness = 0.028 ", "thickness = -0.028 "))
    for command in (["validate", str(path)], ["generate-urdf", str(path), "-o", str(tmp_path / "my_hand.urdf")]):
        assert main(command) == 2
        assert f"hand parameters {path}: palm.thickness = -0.028" in capsys.readouterr().err
    assert not (tmp_path / "my_hand.urdf").exists()


def test_the_file_reference_is_the_schemas(capsys):
    """docs/file_reference.md is what the schemas generate (regenerate it with
    ``dmocc validate --reference > docs/file_reference.md``) and names every key they check."""
    from dmocc.schema import ScenarioFile, file_reference

    text = file_reference()
    assert (Path(__file__).parents[1] / "docs" / "file_reference.md").read_text() == text
    for key in (*ScenarioFile.model_fields, "half_extents", "rho_lower", "hand_length", "cmc_aa_angle_to_mc1"):
        assert f"| `{key}` |" in text
    assert main(["validate", "--reference"]) == 0 and capsys.readouterr().out == text


def test_changed_values_are_checked_again():
    base = load("tip_pinch_hard")
    assert with_values(base, {"task.lift": 0.03}).task["lift"] == 0.03
    with pytest.raises(SchemaError, match=r"tip_pinch_hard.toml: object.mass = -1"):
        with_values(base, {"object.mass": -1})


def test_the_cli_answers_a_bad_file_with_one_line_and_exit_2(tmp_path):
    """Through the installed command: exit 2, the culprit named, no traceback."""
    path = tmp_path / "typo.toml"
    path.write_text(TIP.replace("lift = 0.02", "lfit = 0.02"))
    for command in (["validate", str(path)], ["solve", str(path), "--objective", "J0", "--out", str(tmp_path / "o")]):
        run = subprocess.run([sys.executable, "-m", "dmocc", *command], capture_output=True, text=True, timeout=300)
        assert run.returncode == 2
        assert "Traceback" not in run.stderr
        assert f"scenario {path}: unknown key 'task.lfit' (did you mean 'task.lift'?)" in run.stderr
    assert not (tmp_path / "o").exists()


def test_a_hand_path_on_the_command_line_is_relative_to_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"my_hand.urdf.*no such URDF file"):
        load("tip_pinch_hard").with_hand("my_hand.urdf")
    source = Path(__file__).parents[1] / "urdf" / "two_finger_hand.urdf"
    (tmp_path / "my_hand.urdf").write_text(source.read_text())
    assert load("tip_pinch_hard").with_hand("my_hand.urdf").hand == str(tmp_path / "my_hand.urdf")


def test_a_guess_from_another_scenario_names_both(tip_pinch_j0, tmp_path, capsys):
    _, sol = tip_pinch_j0
    sol.save(tmp_path / "tip_J0")
    code = main(["solve", "lateral_pinch", "--guess", str(tmp_path / "tip_J0"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "o" / "metadata.json").exists()
    assert "from scenario tip_pinch_hard (N_k = 30, N_m = 30) does not fit scenario lateral_pinch" in err
    assert "variable 'lam'" in err and "(31, 6)" in err


def test_check_hand_with_no_samples_is_refused(capsys):
    assert main(["check-hand", "two_finger", "--samples", "0"]) == 2
    assert "--samples must be at least 1" in capsys.readouterr().err


def test_a_bad_out_fails_before_the_solve(tmp_path, capsys):
    """``--out`` on an existing file, or below one: exit 2 at once, nothing built."""
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    assert main(["solve", "tip_pinch_hard", "--out", str(existing)]) == 2
    assert f"--out {existing}: exists and is not a directory" in capsys.readouterr().err
    below = existing / "J0"
    for command in (["solve", "tip_pinch_hard"], ["study", "tip_pinch_hard"], ["run-study", "tip_pinch_friction"]):
        assert main([*command, "--out", str(below)]) == 2
        err = capsys.readouterr().err
        assert f"--out {below}: cannot write there" in err and "building" not in err
    assert existing.read_text() == "keep me"


def test_a_damaged_solution_directory_names_the_file(tip_pinch_j0, tmp_path, capsys):
    from dmocc.results import ResultFileError
    from dmocc.solution import GraspSolution

    _, sol = tip_pinch_j0
    cut_arrays, cut_meta = sol.save(tmp_path / "arrays"), sol.save(tmp_path / "meta")
    data = (cut_arrays / "arrays.npz").read_bytes()
    (cut_arrays / "arrays.npz").write_bytes(data[: len(data) // 2])
    text = (cut_meta / "metadata.json").read_text()
    (cut_meta / "metadata.json").write_text(text[: len(text) // 2])
    with pytest.raises(ResultFileError, match=r"arrays/arrays.npz: unreadable, perhaps cut short"):
        GraspSolution.load(cut_arrays)
    with pytest.raises(ResultFileError, match=r"meta/metadata.json: not a complete JSON file"):
        GraspSolution.load(cut_meta)
    assert main(["audit", str(cut_arrays)]) == 2
    assert "arrays.npz: unreadable" in capsys.readouterr().err
    assert sorted(p.name for p in cut_meta.iterdir()) == ["arrays.npz", "metadata.json"]  # no temporary left
