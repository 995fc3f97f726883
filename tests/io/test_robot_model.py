"""Robot model files (io/robot_model.py): presets, URDFs, UR calibration files and ur_calibration's
kinematics YAML, hostile ones too."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.errors import DataError, UsageError
from handeye_cli.core.geometry import invert_transform, rotvec_from_rotation, transform_from_pose_rotvec
from handeye_cli.core.kinematics import JOINT_COUNT, PRESETS, DHParameters, PerturbedArm, RobotModel
from handeye_cli.io.robot_model import (
    MAX_CALIBRATION_BYTES,
    MAX_KINEMATICS_YAML_BYTES,
    MAX_URDF_BYTES,
    load_robot_model,
    perturbed_arm_block,
    perturbed_arm_from_block,
    robot_model_from_urdf,
)
from handeye_cli.io.yamlio import dump_yaml, load_yaml_mapping
from tests.support import ur_kinematics as kin

UR5E = PRESETS["ur5e"]
PI = math.pi


def assert_same_pose(a2b, c2b, position_m=1e-9, rotation_rad=1e-9) -> None:
    d = invert_transform(a2b) @ c2b
    assert np.linalg.norm(d[:3, 3]) < position_m and np.linalg.norm(rotvec_from_rotation(d[:3, :3])) < rotation_rad


def joint_xml(name, kind, parent, child, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), axis="0 0 1", extra="") -> str:
    axis_xml = f'<axis xyz="{axis}"/>' if kind in ("revolute", "continuous", "prismatic") else ""
    limit = '<limit lower="-6.28" upper="6.28" effort="150" velocity="3.14"/>' if kind == "revolute" else ""
    return (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{" ".join(repr(float(v)) for v in xyz)}" rpy="{" ".join(repr(float(v)) for v in rpy)}"/>'
            f'\n    {axis_xml}{limit}{extra}\n  </joint>\n')


def robot_xml(links, joints, name="ur5e") -> str:
    body = "".join(f'  <link name="{link}"/>\n' for link in links) + "".join(joints)
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{body}</robot>\n'


def dh_urdf(dh=UR5E.dh) -> str:
    """A URDF of a DH arm: joint i's origin is link i-1's Tz(d) Tx(a) Rx(alpha): xyz (a, 0, d), rpy (alpha, 0, 0)."""
    links = ["base_link"] + [f"link{k}" for k in range(1, 7)] + ["tool0"]
    joints = []
    for k in range(JOINT_COUNT):
        xyz, rpy = ((0, 0, 0), (0, 0, 0)) if k == 0 else ((dh.a_m[k - 1], 0, dh.d_m[k - 1]),
                                                          (dh.alpha_rad[k - 1], 0, 0))
        joints.append(joint_xml(f"joint{k + 1}", "revolute", links[k], links[k + 1], xyz, rpy))
    joints.append(joint_xml("link6-tool0", "fixed", "link6", "tool0", (dh.a_m[5], 0, dh.d_m[5]),
                            (dh.alpha_rad[5], 0, 0)))
    return robot_xml(links, joints)


def ur_description_urdf(dh=UR5E.dh) -> str:
    """A URDF laid out as Universal Robots' ur_description (its default_kinematics of the DH), with
    base_link_inertia turned by pi, the controller's ``base`` frame off base_link, and flange / tool0."""
    d, a = dh.d_m, dh.a_m
    links = ["base_link", "base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
             "wrist_2_link", "wrist_3_link", "base", "flange", "tool0"]
    joints = [
        joint_xml("base_link-base_link_inertia", "fixed", "base_link", "base_link_inertia", rpy=(0, 0, PI)),
        joint_xml("shoulder_pan_joint", "revolute", "base_link_inertia", "shoulder_link", (0, 0, d[0])),
        joint_xml("shoulder_lift_joint", "revolute", "shoulder_link", "upper_arm_link", rpy=(PI / 2, 0, 0)),
        joint_xml("elbow_joint", "revolute", "upper_arm_link", "forearm_link", (a[1], 0, 0)),
        joint_xml("wrist_1_joint", "revolute", "forearm_link", "wrist_1_link", (a[2], 0, d[3])),
        joint_xml("wrist_2_joint", "revolute", "wrist_1_link", "wrist_2_link", (0, -d[4], 0), (PI / 2, 0, 0)),
        joint_xml("wrist_3_joint", "revolute", "wrist_2_link", "wrist_3_link", (0, d[5], 0), (PI / 2, PI, PI)),
        joint_xml("base_link-base_fixed_joint", "fixed", "base_link", "base", rpy=(0, 0, PI)),
        joint_xml("wrist_3-flange", "fixed", "wrist_3_link", "flange", rpy=(0, -PI / 2, -PI / 2)),
        joint_xml("flange-tool0", "fixed", "flange", "tool0", rpy=(PI / 2, 0, PI / 2)),
    ]
    text = robot_xml(links, joints)
    # what real descriptions also hold: visuals with their own origins, transmissions, plugins
    return text.replace('<link name="shoulder_link"/>',
                        '<link name="shoulder_link"><visual><origin xyz="5 5 5" rpy="1 2 3"/>'
                        '<geometry><mesh filename="package://ur_description/shoulder.dae"/></geometry></visual>'
                        '</link>').replace(
        "</robot>", '  <transmission name="t1"><joint name="elbow_joint"/></transmission>\n'
                    '  <gazebo><plugin name="x" filename="y.so"/></gazebo>\n</robot>')


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refused(spec, match: str, **frames) -> str:
    with pytest.raises(DataError, match=match) as info:
        load_robot_model(spec, **frames)
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message
    return message


# --------------------------------------------------------------------------- presets


@pytest.mark.parametrize("name", ["ur3", "ur5", "ur10", "ur3e", "ur5e", "ur10e", "ur16e", "UR5e", " ur10e "])
def test_a_preset_name_loads_the_preset(name):
    assert load_robot_model(name) is PRESETS[name.strip().lower()]


def test_a_name_that_is_no_preset_nor_file_is_refused(tmp_path):
    message = refused(str(tmp_path / "ur7"), "is neither a preset")
    assert "ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e" in message


def test_frames_with_a_preset_are_a_usage_error():
    with pytest.raises(UsageError, match="`base_frame` and `tool_frame` name links of a URDF"):
        load_robot_model("ur5e", tool_frame="tool0")


# ------------------------------------------------------------------------------ URDF


def test_a_urdf_written_from_the_dh_gives_the_presets_fk(tmp_path, rng):
    model = load_robot_model(write(tmp_path, "ur5e.urdf", dh_urdf()))
    assert model.dh is None and model.chain.joint_names == tuple(f"joint{k}" for k in range(1, 7))
    assert model.name == "ur5e.urdf: base_link -> tool0"
    q = rng.uniform(-2 * PI, 2 * PI, size=(50, JOINT_COUNT))
    for a2b, c2b in zip(model.flange2base(q), UR5E.flange2base(q)):
        assert_same_pose(a2b, c2b)


def test_a_ur_description_layout_gives_the_controllers_fk_from_base_and_turned_from_base_link(tmp_path, rng):
    path = write(tmp_path, "ur.urdf", ur_description_urdf())
    from_base = load_robot_model(path, base_frame="base")
    from_base_link = load_robot_model(path)  # base_link -> tool0
    flange = load_robot_model(path, base_frame="base", tool_frame="flange")
    assert from_base.chain.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                           "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    turn_z = np.diag([-1.0, -1.0, 1.0, 1.0])  # Rz(pi): ROS base_link is the controller's base turned about z
    for q in rng.uniform(-PI, PI, size=(20, JOINT_COUNT)):
        controller = transform_from_pose_rotvec(kin.forward_kinematics(list(q)))
        assert_same_pose(from_base.flange2base(q), controller)
        assert_same_pose(from_base_link.flange2base(q), turn_z @ controller)
        # ur_description's flange frame: x along the tool axis (tool0 is the flange turned)
        np.testing.assert_allclose(flange.flange2base(q)[:3, 0], controller[:3, 2], atol=1e-12)


def test_the_tool_frame_defaults_to_flange_without_tool0(tmp_path, rng):
    text = dh_urdf().replace('"tool0"', '"flange"')
    model = load_robot_model(write(tmp_path, "arm.urdf", text))
    q = rng.uniform(-PI, PI, JOINT_COUNT)
    assert_same_pose(model.flange2base(q), UR5E.flange2base(q))
    assert model.name.endswith("base_link -> flange")


def test_the_text_of_a_robot_description_reads_the_same():
    model = robot_model_from_urdf(dh_urdf(), "/robot_description")
    assert_same_pose(model.flange2base([0.1] * 6), UR5E.flange2base([0.1] * 6))


def test_a_continuous_joint_turns_and_the_axis_defaults_to_x(tmp_path, rng):
    text = dh_urdf().replace('"joint6" type="revolute"', '"joint6" type="continuous"')
    text = text.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 2"/>', 1)  # normalised
    model = load_robot_model(write(tmp_path, "arm.urdf", text))
    q = rng.uniform(-PI, PI, JOINT_COUNT)
    assert_same_pose(model.flange2base(q), UR5E.flange2base(q))
    x_axis = load_robot_model(write(tmp_path, "x.urdf", dh_urdf().replace('<axis xyz="0 0 1"/>', "", 1)))
    np.testing.assert_allclose(x_axis.chain.axes[0], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("frames, match", [
    ({"base_frame": "world"}, r"no link 'world' for the base frame; its links: base_link, link1, link2"),
    ({"tool_frame": "tool1"}, r"no link 'tool1' for the tool frame"),
    ({"base_frame": "link2"}, r"the chain from 'link2' to 'tool0' has 4 turning joints \(joint3, joint4, joint5, "
                               r"joint6\); handeye reads arms of 6"),
    ({"base_frame": "tool0", "tool_frame": "base_link"}, r":11: joint 'joint1' \(revolute\) lies between the base "
                                                       r"frame 'tool0' and the arm: the base frame must be fixed"),
    ({"base_frame": "tool0", "tool_frame": "tool0"}, "the base and tool frames are the same link 'tool0'"),
])
def test_a_chain_without_the_named_frames_or_six_joints_is_refused(tmp_path, frames, match):
    refused(write(tmp_path, "arm.urdf", dh_urdf()), match, **frames)


@pytest.mark.parametrize("change, match", [
    # a seventh turning joint (between link6 and tool0)
    (lambda t: t.replace('<joint name="link6-tool0" type="fixed">', '<joint name="link6-tool0" type="revolute">'),
     r"has 7 turning joints .*; handeye reads arms of 6"),
    (lambda t: t.replace('"joint3" type="revolute"', '"joint3" type="fixed"'), r"has 5 turning joints"),
    (lambda t: t.replace('"joint3" type="revolute"', '"joint3" type="prismatic"'),
     r":\d+: joint 'joint3' is prismatic: handeye models arms of turning \(revolute or continuous\) joints only"),
    (lambda t: t.replace('"joint3" type="revolute"', '"joint3" type="floating"'), "joint 'joint3' is floating"),
    (lambda t: t.replace('"joint3" type="revolute"', '"joint3" type="hinge"'), "has type 'hinge', not one of"),
    (lambda t: t.replace('<child link="link4"/>', '<child link="link4"/><mimic joint="joint3" multiplier="1"/>'),
     r":\d+: joint 'joint4' mimics joint 'joint3': mimic joints are not supported"),
    # loops: a link with two parents, and a cycle of joints
    (lambda t: t.replace("</robot>", '<joint name="back" type="fixed"><parent link="link5"/><child link="link2"/>'
                                     '</joint></robot>'),
     r"link 'link2' is the child of joints 'joint2' and 'back': a loop \(a URDF is a tree\)"),
    (lambda t: t.replace('<parent link="base_link"/>', '<parent link="link3"/>'),
     r"form a loop \(link '.*' is its own ancestor\): a URDF is a tree"),
    (lambda t: t.replace('<parent link="base_link"/>', '<parent link="elsewhere"/>').replace(
        '<link name="base_link"/>', '<link name="base_link"/><link name="elsewhere"/>'),
     r"links 'base_link' and 'tool0' are in different trees"),
    (lambda t: t.replace('<parent link="link2"/>', ""), r"joint 'joint3' lacks its <parent link=...>"),
    (lambda t: t.replace('<link name="link3"/>', '<link name="link3"/><link name="link3"/>'),
     r"link 'link3' is declared twice"),
])
def test_a_urdf_that_is_no_chain_of_six_independent_turning_joints_is_refused(tmp_path, change, match):
    refused(write(tmp_path, "arm.urdf", change(dh_urdf())), match)


@pytest.mark.parametrize("origin, match", [
    ('xyz="nan 0 0"', r"joint 'joint3': origin xyz 'nan 0 0' is not finite"),
    ('xyz="inf 0 0"', r"origin xyz 'inf 0 0' is not finite"),
    ('xyz="1e300 0 0"', r"origin xyz is 1e\+300 m from its parent link, beyond 20 m"),
    ('xyz="-425 0 0"', r"origin xyz is 425 m from its parent link, beyond 20 m \(millimetres written as metres\?\)"),
    ('xyz="0.1 0.2"', r"origin xyz holds 2 numbers, expected 3"),
    ('xyz="a b c"', r"origin xyz 'a b c' is not 3 numbers"),
    ('rpy="0 0 1e300"', r"origin rpy '0 0 1e300' beyond"),
    ('rpy="0 0 90"', r"origin rpy '0 0 90' beyond .*degrees written as radians"),
])
def test_non_finite_or_absurd_numbers_in_a_urdf_are_refused(tmp_path, origin, match):
    text = dh_urdf()
    start = text.index('<joint name="joint3"')
    at = text.index("<origin ", start)
    end = text.index("/>", at)
    text = text[:at] + f"<origin {origin}" + text[end:]
    message = refused(write(tmp_path, "arm.urdf", text), match)
    assert message.startswith(f"{tmp_path / 'arm.urdf'}:")  # names the file and the line


def test_a_zero_axis_and_a_linear_unit_slip_in_the_whole_arm_are_refused(tmp_path):
    refused(write(tmp_path, "a.urdf", dh_urdf().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1)),
            r"joint 'joint1': its axis is zero")
    # every origin within 20 m, the arm as a whole 28 m long
    long_arm = PRESETS["ur5e"].dh.with_deltas(delta_a_m=[0, -14.0, -14.0, 0, 0, 0])
    refused(write(tmp_path, "b.urdf", dh_urdf(long_arm)), r"is no arm of a robot cell: at joint angles .* the flange "
                                                          r"is 28\.\d+ m from the base, beyond 20 m")


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE robot [
 <!ENTITY lol "lol">
 <!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<robot name="&lol9;"><link name="base_link"/></robot>
"""


@pytest.mark.parametrize("text, match", [
    (BILLION_LAUGHS, r":2: a document type declaration \(<!DOCTYPE>\): a URDF has none, and handeye reads no entity"),
    ('<?xml version="1.0"?>\n<!DOCTYPE robot SYSTEM "file:///etc/passwd">\n<robot name="&x;"/>',
     r"a document type declaration"),
    ("<robot name='a'><link name='base_link'>", r":1: not valid XML \(no element found\)"),
    ("robot: {links: []}", r":1: not valid XML \(syntax error\)"),
    ("<urdf><link name='base_link'/></urdf>", r"the root element is <urdf>, not <robot>: not a URDF"),
    ('<robot name="ur" xmlns:xacro="http://wiki.ros.org/xacro">\n<xacro:include filename="ur_macro.xacro"/></robot>',
     r":2: <xacro:include> is xacro, not URDF: expand it first \(xacro FILE > robot.urdf\)"),
    ("<robot name='a'><link/></robot>", r"a <link> without a name"),
])
def test_hostile_and_malformed_xml_is_refused_at_once(tmp_path, text, match):
    start = time.monotonic()
    refused(write(tmp_path, "bad.urdf", text), match)
    assert time.monotonic() - start < 5.0  # bounded: nothing was expanded (a generous bound, not a timing test)


def test_a_urdf_beyond_the_size_bound_is_refused_before_parsing(tmp_path):
    path = tmp_path / "huge.urdf"
    text = dh_urdf()
    path.write_text(text + " " * (MAX_URDF_BYTES - len(text) + 1), encoding="utf-8")
    refused(path, r"the URDF file is larger than 16 MB, the most handeye reads")
    with pytest.raises(DataError, match="larger than 16 MB"):
        robot_model_from_urdf(text + " " * MAX_URDF_BYTES, "/robot_description")


# ----------------------------------------------------------------- calibration.conf


def calibration_text(delta_theta, delta_a, delta_d, delta_alpha, extra: str = "") -> str:
    def numbers(values):
        return "[ " + ", ".join(repr(float(v)) for v in values) + "]"

    return ("# calibration written by the controller\n[mounting]\n"
            f"delta_theta = {numbers(delta_theta)}\ndelta_a = {numbers(delta_a)}\n"
            f"delta_d = {numbers(delta_d)}\ndelta_alpha = {numbers(delta_alpha)}\n"
            "joint_checksum = [ 0x6e0f7bf, 0xa32a713f, 0xf636a50, 0x9ec2338a, 0xa1afded8, 0xb29b2979]\n"
            "calibration_status = 2 # 0 == notInitialized / 1 == notLinearised / 2 == Linearised\n" + extra)


def test_calibration_deltas_change_the_fk_as_the_controllers_parameters_would(tmp_path, rng):
    """The controller's kinematics are the nominal DH plus the deltas, delta_theta added to the
    joint angles: the emulator's FK with those parameters is the reference."""
    dtheta, da, dd, dalpha = (rng.normal(0, s, 6) for s in (1e-3, 2e-4, 3e-4, 1e-3))
    path = write(tmp_path, "calibration.conf", calibration_text(dtheta, da, dd, dalpha))
    model = load_robot_model(f"ur5e:{path}")
    assert model.name == "UR5e calibrated by calibration.conf"
    np.testing.assert_allclose(model.dh.theta_rad, dtheta, rtol=0, atol=0)
    calibrated = kin.DHParameters(tuple(UR5E.dh.d_m + dd), tuple(UR5E.dh.a_m + da), tuple(UR5E.dh.alpha_rad + dalpha))
    moved = []
    for q in rng.uniform(-PI, PI, size=(20, JOINT_COUNT)):
        expected = transform_from_pose_rotvec(kin.forward_kinematics(list(q + dtheta), dh=calibrated))
        assert_same_pose(model.flange2base(q), expected)
        moved.append(np.linalg.norm(model.flange2base(q)[:3, 3] - UR5E.flange2base(q)[:3, 3]))
    assert 1e-4 < np.median(moved) < 1e-2  # the calibration moves the flange by about a millimetre


def test_a_linearised_calibration_with_metre_long_d_is_read(tmp_path, rng):
    """Real calibrations hold delta_d of tens of metres on the parallel joints 2 to 4 (cancelling)."""
    zeros = [0.0] * 6
    path = write(tmp_path, "calibration.conf", calibration_text(zeros, zeros, [0.0, 11.2, -92.5, 81.3, 0.0, 0.0],
                                                                zeros))
    model = load_robot_model(f"UR5e:{path}")
    for q in rng.uniform(-PI, PI, size=(10, JOINT_COUNT)):
        assert_same_pose(model.flange2base(q), UR5E.flange2base(q), 1e-9, 1e-12)


@pytest.mark.parametrize("text, match", [
    ("[other]\ndelta_theta = [0, 0, 0, 0, 0, 0]\n", r"no \[mounting\] section: not a UR controller calibration file"),
    ("[mounting]\ndelta_theta = [0, 0, 0, 0, 0, 0]\ndelta_a = [0, 0, 0, 0, 0, 0]\ndelta_d = [0, 0, 0, 0, 0, 0]\n",
     r"the \[mounting\] section has no delta_alpha"),
    (calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6).replace("delta_a = [ 0.0, ", "delta_a = [ "),
     r":4: delta_a holds 5 values, expected 6 \(one per joint\)"),
    (calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6).replace("delta_d = [ 0.0,", "delta_d = [ nan,"),
     r":5: delta_d\[0\] is nan; a calibration delta is finite"),
    (calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6).replace("delta_d = [ 0.0,", "delta_d = [ abc,"),
     r":5: delta_d\[0\]: 'abc' is not a number"),
    (calibration_text([0, 4.0, 0, 0, 0, 0], [0] * 6, [0] * 6, [0] * 6),
     r":3: delta_theta\[1\] is 4.0; a calibration delta is within \+-3.142 rad"),
    (calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6, extra="delta_d = [0, 0, 0, 0, 0, 0]\n"),
     r":9: delta_d is given twice \(also line 5\)"),
    (calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6).replace("delta_a = [", "delta_a = "),
     r":4: delta_a must be a list \[ v1, ..., v6 \]"),
    (calibration_text([0] * 6, [0] * 6, [0, 1e6, 0, 0, 0, 0], [0] * 6),
     r"with these deltas the ur5e is no arm of a robot cell: DH d_m\[1\] is 1e\+06 m, beyond"),
    (calibration_text([0] * 6, [0, -30.0, 0, 0, 0, 0], [0] * 6, [0] * 6),
     r"no arm of a robot cell: at joint angles .* the flange is 3\d\.\d+ m from the base"),
    ("[mounting]\nthis is not a key value line\n", r":2: expected '\[section\]' or 'key = value'"),
])
def test_bad_calibration_files_are_refused(tmp_path, text, match):
    message = refused(f"ur5e:{write(tmp_path, 'calibration.conf', text)}", match)
    assert str(tmp_path / "calibration.conf") in message


def test_a_calibration_file_needs_the_arms_type_and_a_bounded_size(tmp_path):
    path = write(tmp_path, "calibration.conf", calibration_text([0] * 6, [0] * 6, [0] * 6, [0] * 6))
    refused(path, r"a UR calibration file holds only the deltas to the nominal DH of the arm's type: name the type "
                  r"before it, e.g. 'ur5e:")
    refused(f"ur5e:{tmp_path / 'missing.conf'}", r"UR calibration file .*missing.conf does not exist")
    big = write(tmp_path, "big.conf", "#" * (MAX_CALIBRATION_BYTES + 1))
    refused(f"ur5e:{big}", r"the UR calibration file is larger than 1 MB")
    with pytest.raises(UsageError):
        load_robot_model(f"ur5e:{path}", base_frame="base")


# ------------------------------------------------- ur_calibration's kinematics YAML

#: ur_description's config/ur5e/default_kinematics.yaml (Universal_Robots_ROS2_Description 2.4.5), as it is.
UR5E_DEFAULT_KINEMATICS = """kinematics:
  shoulder:
    x: 0
    y: 0
    z: 0.1625
    roll: 0
    pitch: 0
    yaw: 0
  upper_arm:
    x: 0
    y: 0
    z: 0
    roll: 1.570796327
    pitch: 0
    yaw: 0
  forearm:
    x: -0.425
    y: 0
    z: 0
    roll: 0
    pitch: 0
    yaw: 0
  wrist_1:
    x: -0.3922
    y: 0
    z: 0.1333
    roll: 0
    pitch: 0
    yaw: 0
  wrist_2:
    x: 0
    y: -0.0997
    z: -2.044881182297852e-11
    roll: 1.570796327
    pitch: 0
    yaw: 0
  wrist_3:
    x: 0
    y: 0.09959999999999999
    z: -2.042830148012698e-11
    roll: 1.570796326589793
    pitch: 3.141592653589793
    yaw: 3.141592653589793
  hash: calib_12788084448423163542
"""
UR_CALIBRATION_NAMES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")


def _rotation_x(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_z(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def eigen_euler_angles_xyz(rotation):
    """Eigen's ``Matrix3d::eulerAngles(0, 1, 2)`` (Eigen 3.3/3.4 EulerAngles.h), the angles
    ur_calibration writes: ``rotation = Rx(a0) Ry(a1) Rz(a2)``, a0 in [0, pi]."""
    m = rotation
    res = np.zeros(3)
    res[0] = math.atan2(m[1, 2], m[2, 2])
    c2 = math.hypot(m[0, 0], m[0, 1])
    if res[0] > 0:
        res[0] -= math.pi
        res[1] = math.atan2(-m[0, 2], -c2)
    else:
        res[1] = math.atan2(-m[0, 2], c2)
    s1, c1 = math.sin(res[0]), math.cos(res[0])
    res[2] = math.atan2(s1 * m[2, 0] - c1 * m[1, 0], c1 * m[1, 1] - s1 * m[2, 1])
    return -res


def ur_calibration_yaml(dh) -> str:
    """The kinematics YAML ur_calibration writes for DH ``dh`` (calibration.cpp: buildChain, getSimplified,
    toYaml; without its correctChain, which keeps the forward kinematics): entry k is the matrix
    ``Rx(alpha_{k-1}) Tx(a_{k-1}) Rz(theta_k) Tz(d_k)``, its angles by Eigen's eulerAngles(0, 1, 2)."""
    lines = ["kinematics:"]
    for k, name in enumerate(UR_CALIBRATION_NAMES):
        before = np.eye(4)
        if k > 0:
            before[:3, :3], before[0, 3] = _rotation_x(dh.alpha_rad[k - 1]), dh.a_m[k - 1]
        joint = np.eye(4)
        joint[:3, :3], joint[2, 3] = _rotation_z(dh.theta_rad[k]), dh.d_m[k]
        segment = before @ joint
        roll, pitch, yaw = (float(v) for v in eigen_euler_angles_xyz(segment[:3, :3]))
        x, y, z = (float(v) for v in segment[:3, 3])
        lines.append(f"  {name}: {{x: {x!r}, y: {y!r}, z: {z!r}, roll: {roll!r}, pitch: {pitch!r}, yaw: {yaw!r}}}")
    return "\n".join(lines) + "\n  hash: calib_1234\n"


def test_ur_descriptions_ur5e_default_kinematics_gives_the_presets_fk(tmp_path, rng):
    model = load_robot_model(write(tmp_path, "default_kinematics.yaml", UR5E_DEFAULT_KINEMATICS))
    assert model.dh is None and model.name == "default_kinematics.yaml: base -> tool0"
    assert model.chain.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                                       "wrist_2_joint", "wrist_3_joint")
    q = rng.uniform(-2 * PI, 2 * PI, size=(50, JOINT_COUNT))
    # the file's numbers are rounded to 1e-10 rad and 2e-11 m: well within 1e-9
    for a2b, c2b in zip(model.flange2base(q), UR5E.flange2base(q)):
        assert_same_pose(a2b, c2b)


def test_a_calibrated_kinematics_yaml_gives_the_controllers_calibrated_fk(tmp_path, rng):
    """The file ur_calibration writes from a controller's calibration reproduces that controller's
    calibrated DH (the same deltas as a calibration.conf), which reading its angles as URDF rpy would
    not (by about a millimetre for these deltas)."""
    dtheta, da, dd, dalpha = (rng.normal(0, s, 6) for s in (1e-3, 2e-4, 3e-4, 1e-3))
    da[5] = dalpha[5] = 0.0  # Tx(a_6) Rx(alpha_6) is not in the file; a UR's a_6 and alpha_6 are zero
    calibrated = UR5E.dh.with_deltas(delta_theta_rad=dtheta, delta_a_m=da, delta_d_m=dd, delta_alpha_rad=dalpha)
    model = load_robot_model(write(tmp_path, "my_robot_calibration.yaml", ur_calibration_yaml(calibrated)))
    conf = load_robot_model(f"ur5e:{write(tmp_path, 'calibration.conf', calibration_text(dtheta, da, dd, dalpha))}")
    moved = []
    for q in rng.uniform(-PI, PI, size=(30, JOINT_COUNT)):
        assert_same_pose(model.flange2base(q), RobotModel.from_dh("true", calibrated).flange2base(q))
        assert_same_pose(model.flange2base(q), conf.flange2base(q))
        moved.append(np.linalg.norm(model.flange2base(q)[:3, 3] - UR5E.flange2base(q)[:3, 3]))
    assert 1e-4 < np.median(moved) < 1e-2


def test_a_delta_on_one_joint_origin_moves_the_fk_as_that_link_length(tmp_path, rng):
    """forearm.x is the upper arm's length (DH a_2): 1 mm longer is the preset with a_2 1 mm longer."""
    text = UR5E_DEFAULT_KINEMATICS.replace("x: -0.425\n", "x: -0.426\n")
    model = load_robot_model(write(tmp_path, "longer.yaml", text))
    dh = UR5E.dh
    longer = RobotModel.from_dh("longer", DHParameters(d_m=dh.d_m, a_m=dh.a_m + [0, -0.001, 0, 0, 0, 0],
                                                       alpha_rad=dh.alpha_rad))
    for q in rng.uniform(-PI, PI, size=(20, JOINT_COUNT)):
        assert_same_pose(model.flange2base(q), longer.flange2base(q))
        assert np.linalg.norm(model.flange2base(q)[:3, 3] - UR5E.flange2base(q)[:3, 3]) > 1e-5


def test_a_kinematics_yaml_is_known_by_its_key_and_takes_no_frames(tmp_path, rng):
    model = load_robot_model(write(tmp_path, "robot_calibration.txt", UR5E_DEFAULT_KINEMATICS))
    q = rng.uniform(-PI, PI, size=JOINT_COUNT)
    assert_same_pose(model.flange2base(q), UR5E.flange2base(q))
    with pytest.raises(UsageError, match="name links of a URDF"):
        load_robot_model(tmp_path / "robot_calibration.txt", base_frame="base_link")


def _without_line(text: str, line: str) -> str:
    assert line in text
    return text.replace(line, "", 1)


ALIAS_BOMB = ("a: &a [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
              "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
              "e: [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]\n" + UR5E_DEFAULT_KINEMATICS)


@pytest.mark.parametrize("text, match", [
    ("- 1\n- 2\n", r"expected a YAML mapping of keys for a UR kinematics file, got list"),
    ("kinematics: [1, 2]\n", r"no 'kinematics' mapping of joint origins: not a ur_calibration kinematics file"),
    ("robot: ur5e\n", r"no 'kinematics' mapping .*\(its keys: robot\)"),
    (UR5E_DEFAULT_KINEMATICS.replace("  wrist_2:\n", "  wrist_2:\n    elbow: 0\n"),
     r"kinematics.wrist_2 has no key 'elbow': an entry holds x, y, z, roll, pitch, yaw"),
    (UR5E_DEFAULT_KINEMATICS.split("  wrist_3:")[0], r"kinematics has no 'wrist_3' entry; a ur_calibration file gives"),
    (UR5E_DEFAULT_KINEMATICS.replace("  forearm:", "  elbow:"), r"kinematics has no entry 'elbow': its entries are"),
    (UR5E_DEFAULT_KINEMATICS.split("  forearm:")[0] + "  forearm: 3\n  wrist_1:" + UR5E_DEFAULT_KINEMATICS.split(
        "  wrist_1:")[1],
     r"kinematics.forearm must be a mapping of x, y, z, roll, pitch, yaw"),
    (_without_line(UR5E_DEFAULT_KINEMATICS, "    yaw: 3.141592653589793\n"), r"kinematics.wrist_3 lacks yaw"),
    (UR5E_DEFAULT_KINEMATICS.replace("z: 0.1625", "z: .nan"), r"kinematics.shoulder.z is 'nan', not a finite number"),
    (UR5E_DEFAULT_KINEMATICS.replace("z: 0.1625", "z: -.inf"), r"kinematics.shoulder.z is '-inf', not a finite"),
    (UR5E_DEFAULT_KINEMATICS.replace("z: 0.1625", "z: '0.1625'"), r"kinematics.shoulder.z is '0.1625', not a fin"),
    (UR5E_DEFAULT_KINEMATICS.replace("z: 0.1625", "z: true"), r"kinematics.shoulder.z is 'True', not a finite"),
    (UR5E_DEFAULT_KINEMATICS.replace("x: -0.425", "x: -425"),
     r"kinematics.forearm: x, y, z is 425 m from its parent link, beyond 20 m \(millimetres written as metres\?\)"),
    (UR5E_DEFAULT_KINEMATICS.replace("roll: 1.570796327", "roll: 90", 1),
     r"kinematics.upper_arm: roll, pitch, yaw beyond \+-12.57 rad \(degrees written as radians\?\)"),
    (UR5E_DEFAULT_KINEMATICS.replace("x: -0.425", "x: -15").replace("x: -0.3922", "x: -15"),
     r"these joint origins are no arm of a robot cell: at joint angles .* the flange is 3\d\.\d+ m from the base"),
    ("kinematics: {shoulder: [\n", r":2: not valid YAML"),
    (ALIAS_BOMB, r"YAML aliases \(\*name\) expand this \d+-node document to .* nodes, more than the 1000 extra"),
])
def test_bad_kinematics_yaml_is_refused(tmp_path, text, match):
    message = refused(write(tmp_path, "calibration.yaml", text), match)
    assert str(tmp_path / "calibration.yaml") in message


def test_a_kinematics_yaml_beyond_the_size_bound_is_refused_before_parsing(tmp_path):
    big = write(tmp_path, "big.yaml", UR5E_DEFAULT_KINEMATICS + "#" * MAX_KINEMATICS_YAML_BYTES)
    refused(big, r"big.yaml: the UR kinematics file is larger than 1 MB, the most handeye reads")
    refused(tmp_path / "missing.yaml", r"is neither a preset .* nor a file")


# ------------------------------------------------------- a twin's true kinematics


def test_a_perturbed_arms_block_round_trips_exactly_through_yaml(tmp_path):
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(2))
    block = perturbed_arm_block(arm)
    assert block["preset"] == "ur5e" and block["delta_alpha_rad"] == [0.0] * JOINT_COUNT
    (tmp_path / "truth.yaml").write_text(dump_yaml({"robot_model_true": block}))
    back = perturbed_arm_from_block(load_yaml_mapping(tmp_path / "truth.yaml", "truth", DataError)["robot_model_true"],
                                    "truth.yaml")
    assert back.preset == "ur5e"
    np.testing.assert_array_equal(back.delta.as_vector(), arm.delta.as_vector())
    # a delta left out is zero; the preset in any case
    only_offsets = perturbed_arm_from_block({"preset": "UR5e", "delta_theta_rad": [0.001] * 6}, "rig.yaml")
    np.testing.assert_array_equal(only_offsets.delta.as_vector(), [0.001] * 6 + [0.0] * 18)


@pytest.mark.parametrize(("block", "message"), [
    ("ur5e", "robot_model_true must be a mapping of a preset and its DH deltas"),
    ({"preset": "ur5e", "delta_theta": [0] * 6}, "robot_model_true has no key 'delta_theta': its keys are"),
    ({"preset": "ur7"}, r"robot_model_true.preset must be a preset \(ur3, ur5"),
    ({}, "robot_model_true.preset must be a preset"),
    ({"preset": "ur5e", "delta_d_m": [0] * 5}, "delta_d_m must be a list of 6 numbers"),
    ({"preset": "ur5e", "delta_a_m": [0, 0, 0.2, 0, 0, 0]}, r"delta_a_m\[2\] is 0.2; a delta is a number within "
                                                            r"\+-0.05 m"),
    ({"preset": "ur5e", "delta_theta_rad": [0, "x", 0, 0, 0, 0]}, r"delta_theta_rad\[1\] is x"),
    ({"preset": "ur5e", "delta_alpha_rad": [0, 0, 0, 0, 0, float("nan")]}, r"delta_alpha_rad\[5\] is nan"),
    ({"preset": "ur5e", "delta_theta_rad": [True] * 6}, r"delta_theta_rad\[0\] is True"),
])
def test_bad_true_models_are_one_line_errors(block, message):
    with pytest.raises(DataError, match=message) as caught:
        perturbed_arm_from_block(block, "rig.yaml")
    assert str(caught.value).startswith("rig.yaml: ") and "\n" not in str(caught.value)
