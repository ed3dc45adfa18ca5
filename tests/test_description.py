"""Hand descriptions (hand_models.description): every bundled hand and the Allegro hand have
one that fits their URDF, and a description that does not fit is refused with the culprit named."""

from pathlib import Path

import pytest

from dmocc.cli import main
from hand_models import load_hand
from hand_models.description import description_path, load_description, read_description
from hand_models.loading import BUNDLED
from hand_models.schema import SchemaError

TWO = (Path(__file__).parents[1] / "urdf" / "two_finger_hand.hand.toml").read_text()


@pytest.mark.parametrize("name", [*BUNDLED, "allegro"])
def test_every_bundled_hand_has_a_description_that_fits(name):
    model = load_hand(name)
    d = load_description(model)
    m = model.pin_model
    moving = [m.names[j] for j in range(1, m.njoints) if m.joints[j].nv > 0]
    assert list(d.roles) == moving  # every moving joint has exactly one role, in the hand's order
    links = {f.name for f in m.frames}
    assert all(set(chain) <= links for chain in d.digits.values())
    assert set(d.surfaces) <= links and d.surfaces
    for joint, bound in d.torque_bounds.items():  # no group bound given: the URDF's effort
        assert bound == m.effortLimit[m.joints[m.getJointId(joint)].idx_v]
    for joint, damping in d.damping.items():  # the URDF's <dynamics damping> unless the group gives one
        urdf = m.damping[m.joints[m.getJointId(joint)].idx_v]
        assert damping == (0.1 if name == "allegro" else urdf)
    for joint, value in d.comfortable.items():
        j = m.joints[m.getJointId(joint)]
        assert value == pytest.approx(0.5 * (m.lowerPositionLimit[j.idx_q] + m.upperPositionLimit[j.idx_q]))


def test_the_two_finger_description_is_the_thesis_hand():
    d = load_description(load_hand("two_finger"))
    assert d.digits == {"thumb": ("thumb_metacarpal", "thumb_proximal", "thumb_distal"),
                        "index": ("index_proximal", "index_middle", "index_distal")}
    assert d.joints("arm", "wrist") == ["forearm_flexion", "forearm_pronation", "wrist_flexion", "wrist_deviation"]
    assert d.couplings == (("index_dip", "index_pip", 2.0 / 3.0),)  # thesis eq. 4.44
    assert d.surfaces["index_distal"] == "cylinder" and d.surfaces["palm"] == "box"
    # passive joint damping of MS-Human-700's joint classes (hand_models/data/anatomy.toml)
    assert [d.damping[j] for j in ("forearm_flexion", "wrist_flexion", "thumb_ip", "index_dip")] == [0.3, 0.1, 0.05, 0.05]
    allegro = load_description(load_hand("allegro"))
    # MuJoCo Menagerie's damping, not the URDF's
    assert load_hand("allegro").pin_model.damping[0] == 3.0 and set(allegro.damping.values()) == {0.1}
    assert allegro.surfaces["link_3.0_tip"] == "sphere" and allegro.digits["thumb"][-1] == "link_15.0_tip"


BAD = [
    ("a link not in the URDF", TWO.replace('"index_middle", "index_distal"]', '"index_middle", "index_distl"]'),
     ["digit 'index': link 'index_distl' is not in two_finger_hand.urdf"]),
    ("a digit that is not a chain", TWO.replace('"index_middle", "index_distal"]', '"index_middle", "thumb_distal"]'),
     ["digit 'index' is not a chain: 'thumb_distal' does not hang from 'index_middle'"]),
    ("a surface without collision geometry", TWO + '\n[[surfaces]]\nlink = "index_tip"\nkind = "sphere"\n',
     ["surface on link 'index_tip' is a sphere, but the link has no collision geometry"]),
    ("a surface of another kind", TWO.replace('link = "index_distal"\nkind = "cylinder"', 'link = "index_distal"\nkind = "sphere"'),
     ["surface on link 'index_distal' is a sphere, but the link has cylinder"]),
    ("a joint without a role", TWO.replace('"index_pip", "index_dip"]', '"index_pip"]'),
     ["joints without a role (groups): index_dip"]),
    ("an unknown joint", TWO.replace('"index_pip", "index_dip"]', '"index_pip", "index_dip", "index_tip_joint"]'),
     ["group 'finger': joint 'index_tip_joint' is not a moving joint"]),
    ("a joint in two groups", TWO.replace('joints = ["wrist_flexion", "wrist_deviation"]',
                                          'joints = ["wrist_flexion", "wrist_deviation", "index_pip"]'),
     ["group joints name 'index_pip' more than once"]),
    ("a coupling of an unknown joint", TWO.replace('follows = "index_pip"', 'follows = "index_pipp"'),
     ["coupling index_dip = 0.6666666666666666 index_pipp: joint 'index_pipp' is not a moving joint"]),
    ("a posture outside the limits", TWO + '\n[postures]\nrest = { index_pip = -1.0 }\n',
     ["postures.rest.index_pip = -1.0: outside the joint's limits"]),
    ("an unknown key", TWO.replace('role = "arm"', 'role = "arm"\ntorque = 3.0'),
     ["unknown key 'groups[0].torque' (did you mean 'groups[0].torque_bound'?)"]),
    ("an unknown role", TWO.replace('role = "arm"', 'role = "elbow"'), ["groups[0].role = 'elbow'"]),
    ("a negative damping", TWO.replace('role = "arm"', 'role = "arm"\ndamping = -0.3'),
     ["groups[0].damping = -0.3", "greater than or equal to 0"]),
    ("another hand", TWO.replace('hand = "two_finger_hand"', 'hand = "allegro_hand_right"'),
     ["hand = 'allegro_hand_right', but the URDF's robot is 'two_finger_hand'"]),
]


@pytest.mark.parametrize("case, text, expected", BAD, ids=[b[0] for b in BAD])
def test_a_description_that_does_not_fit_names_the_culprit(case, text, expected, tmp_path):
    path = tmp_path / "two_finger_hand.hand.toml"
    path.write_text(text)
    with pytest.raises(SchemaError) as err:
        load_description(load_hand("two_finger"), path)
    message = str(err.value)
    assert f"hand description {path}" in message
    for part in expected:
        assert part in message, message


def test_generate_urdf_writes_the_description_beside_the_urdf(tmp_path, capsys):
    params = Path(__file__).parents[1] / "hand_models" / "params" / "two_finger_95th.toml"
    urdf = tmp_path / "my_hand.urdf"
    assert main(["generate-urdf", str(params), "-o", str(urdf)]) == 0
    d = read_description(tmp_path / "my_hand.hand.toml")
    assert d.hand == "two_finger_hand_95th" and description_path(load_hand(urdf)) == tmp_path / "my_hand.hand.toml"
    capsys.readouterr()
    assert main(["validate", str(tmp_path / "my_hand.hand.toml")]) == 0
    assert "a valid hand description (two_finger_hand_95th" in capsys.readouterr().out


def test_a_urdf_without_its_description_is_refused_before_solving(tmp_path, capsys):
    urdf = tmp_path / "h.urdf"
    urdf.write_text((Path(__file__).parents[1] / "urdf" / "two_finger_hand.urdf").read_text())
    assert main(["solve", "tip_pinch_hard", "--hand", str(urdf), "--out", str(tmp_path / "o")]) == 2
    assert f"no hand description for two_finger_hand at {tmp_path / 'h.hand.toml'}" in capsys.readouterr().err
    assert not (tmp_path / "o" / "metadata.json").exists()
