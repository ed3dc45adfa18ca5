"""Broken URDFs fail with a message that names the culprit (issue 2 acceptance)."""

import pytest

from hand_models import HandModelError, load_hand

INERTIAL = ('<inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>'
            '</inertial>')


def _urdf(tmp_path, links, joints, name="robot.urdf"):
    body = "".join(f'<link name="{n}">{inertial}</link>' for n, inertial in links)
    text = f'<?xml version="1.0"?><robot name="r">{body}{joints}</robot>'
    path = tmp_path / name
    path.write_text(text)
    return path


def _joint(name, kind, parent, child, axis="1 0 0", xyz="0 0 0.1"):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')


def test_valid_two_link_chain_loads(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("a", INERTIAL), ("b", INERTIAL)],
                 _joint("j1", "revolute", "base", "a") + _joint("j2", "prismatic", "a", "b", axis="0 1 0"))
    model = load_hand(path)
    assert [j.kind for j in model.moving_joints] == ["revolute", "prismatic"]
    assert model.nu == 2 and model.nq - model.m == 2


def test_massless_moving_link_is_named(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("a", INERTIAL), ("ghost", "")],
                 _joint("j1", "revolute", "base", "a") + _joint("j_ghost", "revolute", "a", "ghost"))
    with pytest.raises(HandModelError, match=r"link 'ghost' moved by joint 'j_ghost' has no mass"):
        load_hand(path)


def test_massless_links_from_the_root_that_are_no_mount_are_named(tmp_path):
    """A mount (load_hand(mounted=True)) is six one-DoF joints through five massless links; two
    massless links from the root that end at a body after three joints are none."""
    path = _urdf(tmp_path, [("base", ""), ("m1", ""), ("m2", ""), ("a", INERTIAL)],
                 _joint("t1", "prismatic", "base", "m1") + _joint("t2", "prismatic", "m1", "m2", axis="0 1 0")
                 + _joint("j1", "revolute", "m2", "a"))
    with pytest.raises(HandModelError, match=r"joints \['t1', 't2'\] form no mount"):
        load_hand(path)


def test_unknown_joint_type_is_named(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("a", INERTIAL)], _joint("knuckle", "ball", "base", "a"))
    with pytest.raises(HandModelError, match=r"joint 'knuckle' has type 'ball'"):
        load_hand(path)


def test_planar_joint_is_rejected_by_name(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("a", INERTIAL)], _joint("slider", "planar", "base", "a"))
    with pytest.raises(HandModelError, match=r"joint 'slider' has type 'planar'"):
        load_hand(path)


def test_missing_file_names_the_path(tmp_path):
    missing = tmp_path / "no_such_hand.urdf"
    with pytest.raises(FileNotFoundError, match="no_such_hand.urdf"):
        load_hand(missing)


def test_closed_loop_is_named(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("a", INERTIAL), ("b", INERTIAL)],
                 _joint("j1", "revolute", "base", "a") + _joint("j2", "revolute", "a", "b")
                 + _joint("j3", "revolute", "base", "b"))
    with pytest.raises(HandModelError, match=r"link 'b' is the child of joints 'j2' and 'j3'"):
        load_hand(path)


def test_unphysical_inertia_is_named(tmp_path):
    bad = ('<inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="5e-4"/>'
           '</inertial>')
    path = _urdf(tmp_path, [("base", ""), ("flat", bad)], _joint("j1", "revolute", "base", "flat"))
    with pytest.raises(HandModelError, match=r"link 'flat'.*not physical"):
        load_hand(path)


def test_parallel_axes_through_a_massless_link_are_rejected(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("mid", ""), ("a", INERTIAL)],
                 _joint("j1", "revolute", "base", "mid") + _joint("j2", "revolute", "mid", "a"))
    with pytest.raises(HandModelError, match=r"'j1' and 'j2'.*parallel"):
        load_hand(path)


def test_massless_pair_with_skew_axes_is_a_nino_joint(tmp_path):
    path = _urdf(tmp_path, [("base", ""), ("mid", ""), ("a", INERTIAL)],
                 _joint("j1", "revolute", "base", "mid") + _joint("j2", "revolute", "mid", "a", axis="0 0.6 0.8"))
    model = load_hand(path)
    assert model.moving_joints[0].kind == "nino"
    assert model.nq - model.m == 2


def test_not_xml_is_reported(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot><link name='a'>")
    with pytest.raises(HandModelError, match="broken.urdf: not valid XML"):
        load_hand(path)
