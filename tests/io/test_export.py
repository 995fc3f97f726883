"""``handeye export``: every format read back with the consumer's own convention, re-implemented here.

Nothing in this file converts rotations with handeye_cli.core.geometry: ROS quaternions,
URDF roll-pitch-yaw, UR rotation vectors and OpenCV FileStorage are read back with the
formulas (or the library) their consumers use, so a convention error in export.py
cannot cancel itself out.
"""

from __future__ import annotations

import ast
import json
import math
import re
import shlex
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.export import export
from handeye_cli.app.solve import solve
from handeye_cli.core.errors import UsageError
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.io.export import FORMATS, UR_TOOL02FLANGE, export_transform, frame_notes
from handeye_cli.io.result_file import load_result_mapping, transform_block

from ..conftest import one_line_error, random_transform

TOL = 1e-9  # the round-trip bound; floats are written with repr, so ~1e-16 is typical


# ------------------------------------------------ conventions, implemented independently


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF / ROS fixed-axis roll-pitch-yaw: roll about x, then pitch about y, then yaw about z."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def from_quaternion_xyzw(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of a unit Hamilton quaternion given in ROS order (tf2 Matrix3x3::setRotation)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_rotate_xyzw(q_xyzw, v) -> np.ndarray:
    """q v q* by Hamilton products (how tf2 applies a quaternion to a vector)."""
    def mul(a, b):  # (w, x, y, z)
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    x, y, z, w = q_xyzw
    out = mul(mul((w, x, y, z), (0.0, *v)), (w, -x, -y, -z))
    return np.array(out[1:])


def from_rotation_vector(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rodrigues' formula: rotation by |r| about r / |r| (UR's rx, ry, rz)."""
    theta = math.sqrt(rx * rx + ry * ry + rz * rz)
    if theta < 1e-15:
        return np.eye(3)
    k = np.array([rx, ry, rz]) / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def homogeneous(rotation, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def parse_static_tf_args(args: list[str]) -> dict[str, str]:
    """The new-style flags of tf2_ros static_transform_publisher, each with its value, no strays."""
    flags = {"--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw", "--frame-id", "--child-frame-id"}
    out: dict[str, str] = {}
    it = iter(args)
    for flag in it:
        assert flag in flags, f"unknown flag {flag!r}"
        assert flag not in out, f"repeated flag {flag!r}"
        out[flag] = next(it)
    assert set(out) == flags, sorted(flags - set(out))
    return out


def from_static_tf_args(args: list[str]) -> tuple[np.ndarray, str, str]:
    f = parse_static_tf_args(args)
    t = [float(f["--x"]), float(f["--y"]), float(f["--z"])]
    q = [float(f[k]) for k in ("--qx", "--qy", "--qz", "--qw")]
    child2parent = homogeneous(from_quaternion_xyzw(*q), t)
    # the same point mapped the way tf2 does it, p_parent = q p_child q* + t
    p_child = np.array([0.3, -0.2, 0.7])
    assert np.allclose(quaternion_rotate_xyzw(q, p_child) + t, (child2parent @ np.r_[p_child, 1])[:3], atol=1e-12)
    return child2parent, f["--frame-id"], f["--child-frame-id"]


# ------------------------------------------------------------------------- readers


def read_ros2_static_tf(text: str):
    lines = [ln for ln in text.splitlines() if ln.startswith("ros2 ")]
    assert len(lines) == 1, text
    tokens = shlex.split(lines[0])
    assert tokens[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    assert all(ln.startswith("#") or ln.startswith("ros2 ") or not ln for ln in text.splitlines())
    return from_static_tf_args(tokens[4:])


def read_ros2_launch(text: str):
    compile(text, "handeye_launch.py", "exec")
    tree = ast.parse(text)
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "Node"]
    assert len(nodes) == 1
    kw = {k.arg: ast.literal_eval(k.value) for k in nodes[0].keywords}
    assert kw["package"] == "tf2_ros" and kw["executable"] == "static_transform_publisher"
    assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", kw["name"])  # a valid ROS node name
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    return from_static_tf_args(kw["arguments"])


def read_urdf(text: str):
    root = ET.fromstring(text.encode())
    joints = root.findall("joint")
    assert len(joints) == 1 and joints[0].get("type") == "fixed"
    joint = joints[0]
    parent = joint.find("parent").get("link")
    child = joint.find("child").get("link")
    assert [ln.get("name") for ln in root.findall("link")] == [child]
    origin = joint.find("origin")
    xyz = [float(v) for v in origin.get("xyz").split()]
    roll, pitch, yaw = (float(v) for v in origin.get("rpy").split())
    return homogeneous(from_rpy(roll, pitch, yaw), xyz), parent, child


PENDANT_LINE = re.compile(r"^(X|Y|Z|RX|RY|RZ)\s+(-?\d+\.\d+) (mm|rad)$")


def pendant_values(text: str) -> dict[str, float]:
    """The six typed-in values (lines not starting with '#')."""
    vals = {}
    for ln in text.splitlines():
        if ln.startswith("#"):
            continue
        m = PENDANT_LINE.match(ln)
        assert m, f"unexpected pendant line {ln!r}"
        assert m.group(3) == ("mm" if m.group(1) in "XYZ" else "rad")
        vals[m.group(1)] = float(m.group(2))
    assert list(vals) == ["X", "Y", "Z", "RX", "RY", "RZ"]
    return vals


def read_ur_pendant(text: str):
    m = re.search(r"(?:set_tcp\(|camera_pose = )p\[([^\]]*)\]", text)
    assert m, text
    x, y, z, rx, ry, rz = (float(v) for v in m.group(1).split(","))
    vals = pendant_values(text)
    # the typed values are the same pose at display precision (0.1 um, 1 urad)
    assert np.allclose([vals[k] for k in ("X", "Y", "Z")], np.array([x, y, z]) * 1000, atol=0.51e-4)
    assert np.allclose([vals[k] for k in ("RX", "RY", "RZ")], [rx, ry, rz], atol=0.51e-6)
    return homogeneous(from_rotation_vector(rx, ry, rz), [x, y, z]), None, None


def _read_mapping(data: dict):
    matrix = np.array(data["matrix"], dtype=float)
    rot, t = matrix[:3, :3], matrix[:3, 3]
    assert np.allclose(matrix[3], [0, 0, 0, 1])
    assert np.allclose(data["translation"], t, atol=TOL)
    w, x, y, z = data["quaternion_wxyz"]
    assert w >= 0
    assert data["quaternion_xyzw"] == [x, y, z, w]
    assert np.allclose(from_quaternion_xyzw(x, y, z, w), rot, atol=TOL)
    assert np.allclose(from_rotation_vector(*data["rotation_vector"]), rot, atol=TOL)
    assert np.allclose(from_rpy(*np.deg2rad(data["rpy_deg"])), rot, atol=TOL)
    assert data["format"] == "handeye-export"
    assert data["name"] == TRANSFORM_NAMES[data["setup"]]
    return matrix, data["parent_frame"], data["child_frame"]


def read_json(text: str):
    return _read_mapping(json.loads(text))


def read_yaml(text: str):
    return _read_mapping(yaml.safe_load(text))


def read_opencv(text: str):
    fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    name = fs.getNode("name").string()
    r = fs.getNode(f"R_{name}").mat()
    t = fs.getNode(f"t_{name}").mat()
    assert r.shape == (3, 3) and t.shape == (3, 1)
    assert name == TRANSFORM_NAMES[fs.getNode("setup").string()]
    return homogeneous(r, t.ravel()), fs.getNode("parent_frame").string(), fs.getNode("child_frame").string()


READERS = {
    "ros2-static-tf": read_ros2_static_tf,
    "ros2-launch": read_ros2_launch,
    "urdf": read_urdf,
    "ur-pendant": read_ur_pendant,
    "json": read_json,
    "yaml": read_yaml,
    "opencv": read_opencv,
}


def test_every_format_has_a_reader():
    assert set(READERS) == set(FORMATS)


# ------------------------------------------------------------ round trips, pure functions


def awkward_transforms(rng) -> list[np.ndarray]:
    """Random poses, plus pitch at exactly +-90 deg (RPY gimbal lock) and rotations of 180 deg (w = 0)."""
    out = [random_transform(rng, rot_scale=1.5, trans_scale=0.5) for _ in range(6)]
    out.append(homogeneous(from_rpy(0.4, math.pi / 2, -1.1), [0.1, 0.2, 0.3]))
    out.append(homogeneous(from_rpy(-2.0, -math.pi / 2, 0.7), [-0.1, 0.0, 1.3]))
    out.append(homogeneous(np.diag([1.0, -1.0, -1.0]), [0.8, 0.2, 0.9]))
    out.append(homogeneous(from_rotation_vector(*(np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25) * math.pi)), [0, 0, 0]))
    out.append(np.eye(4))
    return out


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_round_trip_pure(rng, fmt, setup):
    for child2parent in awkward_transforms(rng):
        out = export_transform(fmt, setup, child2parent, parent="frame_p", child="frame_c")
        back, parent, child = READERS[fmt](out.text)
        assert np.abs(back - child2parent).max() < TOL, (fmt, child2parent)
        if parent is not None:
            assert (parent, child) == ("frame_p", "frame_c")
        assert out.text.endswith("\n")


def test_ros2_worked_example_of_the_conventions_page():
    # docs/conventions.md: cam2gripper = +90 deg about z, optical centre at (62, -41, 48) mm.
    cam2gripper = homogeneous(rot_z(math.pi / 2), [0.062, -0.041, 0.048])
    text = export_transform("ros2-static-tf", "eye-in-hand", cam2gripper).text
    tokens = shlex.split(next(ln for ln in text.splitlines() if ln.startswith("ros2 ")))
    f = parse_static_tf_args(tokens[4:])
    assert (f["--frame-id"], f["--child-frame-id"]) == ("tool0", "camera_optical_frame")
    assert [float(f[k]) for k in ("--x", "--y", "--z")] == [0.062, -0.041, 0.048]
    s = math.sqrt(0.5)  # quaternion of +90 deg about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    assert np.allclose([float(f[k]) for k in ("--qx", "--qy", "--qz", "--qw")], [0, 0, s, s], atol=1e-15)
    # tf2 semantics: the child's (camera's) x axis is the parent's (TCP's) +y, its z the TCP's z
    q = [float(f[k]) for k in ("--qx", "--qy", "--qz", "--qw")]
    assert np.allclose(quaternion_rotate_xyzw(q, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    assert np.allclose(quaternion_rotate_xyzw(q, [0, 0, 1]), [0, 0, 1], atol=1e-15)


DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_the_conventions_diagram_draws_a_right_handed_camera_frame():
    # The worked example's diagram: each camera axis is labelled with the TCP axis it equals,
    # and drawn in the same oblique view as the TCP frame (a stroke down-left comes out of the
    # page, up-right goes into it). The labels must form the example's rotation (+90 deg about
    # z, right-handed), and the camera's y (= TCP -x) must be drawn opposite to the TCP's x.
    text = (DOCS / "conventions.md").read_text()
    block = text.split("### Worked example", 1)[1].split("```", 2)[1].splitlines()
    unit = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}
    cam_axes = {}
    for ln in block:
        for m in re.finditer(r"\b([xyz]) \((?:[^()]*), = TCP (-?)([xyz])\)", ln):
            cam_axes[m.group(1)] = (-1 if m.group(2) else 1) * np.array(unit[m.group(3)])
    assert set(cam_axes) == {"x", "y", "z"}, block
    cam2gripper_rot = np.stack([cam_axes["x"], cam_axes["y"], cam_axes["z"]], axis=1)
    assert np.array_equal(cam2gripper_rot, np.rint(rot_z(math.pi / 2)))
    assert np.linalg.det(cam2gripper_rot) == 1.0
    # where the strokes go, by the row of each axis label against the row of the origin '+'
    origin_row = next(k for k, ln in enumerate(block) if "+----- y" in ln)
    assert origin_row == next(k for k, ln in enumerate(block) if "+----- x" in ln)  # same origin row
    half = len(block[origin_row].split("+----- y")[0]) + 20  # the TCP triad is left, the camera's right
    tcp_x_row = next(k for k, ln in enumerate(block) if re.fullmatch(r"\s*x\s*", ln[:half]) and ln[:half].strip())
    cam_y_row = next(k for k, ln in enumerate(block) if "y (image down" in ln)
    assert tcp_x_row > origin_row  # TCP x: down-left, out of the page
    assert cam_y_row < origin_row  # camera y = TCP -x: up-right, into the page
    left_of = [ln[half:] for ln in block[cam_y_row + 1:origin_row]]
    assert all(ln.strip() in ("|", "") or "/" in ln for ln in left_of)


def test_urdf_rpy_is_the_fixed_axis_convention():
    roll, pitch, yaw = 0.1, 0.2, 0.3
    child2parent = homogeneous(rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), [1.0, 2.0, 3.0])
    root = ET.fromstring(export_transform("urdf", "eye-to-hand", child2parent).text.encode())
    origin = root.find("joint/origin")
    assert np.allclose([float(v) for v in origin.get("rpy").split()], [roll, pitch, yaw], atol=1e-14)
    assert [float(v) for v in origin.get("xyz").split()] == [1.0, 2.0, 3.0]
    assert root.find("joint/parent").get("link") == "base"  # eye-to-hand default: UR base
    # the moving-axis reading (Rx Ry Rz) of the same numbers is a different rotation
    assert np.abs(rot_x(roll) @ rot_y(pitch) @ rot_z(yaw) - child2parent[:3, :3]).max() > 0.01


def test_ur_pendant_hand_worked_eye_in_hand():
    # Worked by hand: the camera sits at (100, -25, 57.5) mm in the TCP frame and is turned
    # 120 deg about the axis (1, 1, 1)/sqrt(3), which maps x -> y, y -> z, z -> x, i.e.
    # R = [[0, 0, 1], [1, 0, 0], [0, 1, 0]] (columns: the camera axes in TCP coordinates).
    # Rotation vector = angle * axis = (2 pi / 3) / sqrt(3) * (1, 1, 1)
    #                 = 2.0943951 / 1.7320508 = 1.2091996 rad per component.
    cam2gripper = homogeneous([[0, 0, 1], [1, 0, 0], [0, 1, 0]], [0.1, -0.025, 0.0575])
    text = export_transform("ur-pendant", "eye-in-hand", cam2gripper).text
    assert pendant_values(text) == {"X": 100.0, "Y": -25.0, "Z": 57.5, "RX": 1.2092, "RY": 1.2092, "RZ": 1.2092}
    assert "X      100.0000 mm" in text and "RX     1.209200 rad" in text
    assert "Installation > General > TCP" in text and "set_tcp(p[0.1, -0.025, 0.0575, 1.209199576156145" in text
    assert "base_link" not in text


def test_ur_pendant_hand_worked_eye_to_hand_and_base_link_note():
    # Worked by hand: a camera looking straight down from (800, 200, 900) mm in UR base:
    # cam2base = Rx(180 deg), rotation vector (pi, 0, 0). In ROS base_link = Rz(180 deg) @ base:
    # position (-800, -200, 900) mm, rotation Rz(pi) Rx(pi) = diag(-1, 1, -1) = Ry(pi): (0, pi, 0).
    cam2base = homogeneous(np.diag([1.0, -1.0, -1.0]), [0.8, 0.2, 0.9])
    plain = export_transform("ur-pendant", "eye-to-hand", cam2base)
    assert pendant_values(plain.text) == {"X": 800.0, "Y": 200.0, "Z": 900.0, "RX": 3.141593, "RY": 0.0, "RZ": 0.0}
    assert plain.notes == () and "base_link" not in plain.text

    noted = export_transform("ur-pendant", "eye-to-hand", cam2base, parent="base_link")
    # the values to type stay those in the controller's base
    assert pendant_values(noted.text) == pendant_values(plain.text)
    assert len(noted.notes) == 1 and "180 deg about z" in noted.notes[0]
    m = re.search(r"base_link pose: p\[([^\]]*)\]", noted.text)
    bl = [float(v) for v in m.group(1).split(",")]
    assert np.allclose(bl, [-0.8, -0.2, 0.9, 0.0, math.pi, 0.0], atol=1e-12)
    assert "#   X     -800.0000 mm" in noted.text and "#   RY     3.141593 rad" in noted.text


def test_base_link_note_in_ros_formats_but_numbers_unchanged():
    cam2base = homogeneous(rot_z(0.3), [0.5, -0.4, 1.2])
    for fmt in FORMATS:
        out = export_transform(fmt, "eye-to-hand", cam2base, parent="base_link")
        assert out.notes and "base_link" in out.notes[0]
        back, parent, _ = READERS[fmt](out.text)
        assert np.abs(back - cam2base).max() < TOL  # never silently turned
        if fmt in ("json", "yaml"):
            data = json.loads(out.text) if fmt == "json" else yaml.safe_load(out.text)
            assert data["notes"] == list(out.notes)
        else:
            assert "NOTE: parent 'base_link'" in out.text
    assert export_transform("urdf", "eye-to-hand", cam2base).notes == ()


# Frame names as ur_description spells them with a tf_prefix (xacro's tf_prefix is prepended
# as it is: "ur5e_" or "robot1/"), and names that only look alike.
PREFIXED = ("{}", "ur5e_{}", "robot1/{}", "left_arm/ur_{}")
NOT_THE_FRAME = {"base_link": ["base", "robot1/base", "base_link_inertia", "ur5ebase_link", "base_linkage"],
                 "flange": ["tool0", "ur_tool0", "robot1/tool0", "flange_adapter", "myflange"]}


@pytest.mark.parametrize("setup, frame", [("eye-to-hand", "base_link"), ("eye-in-hand", "flange")])
def test_base_link_and_flange_notes_match_tf_prefixed_names(setup, frame):
    for pattern in PREFIXED:
        parent = pattern.format(frame)
        notes = frame_notes(setup, parent, "camera_optical_frame")
        assert len(notes) == 1 and notes[0].startswith(f"parent {parent!r}: "), (parent, notes)
    for parent in NOT_THE_FRAME[frame]:
        assert frame_notes(setup, parent, "camera_optical_frame") == [], parent


def test_tool_and_base_notes_match_prefixed_names_too():
    # the other setup's frames: a base frame under an eye-in-hand result, a tool frame under eye-to-hand
    for pattern in PREFIXED:
        for parent in (pattern.format("base_link"), pattern.format("base"), pattern.format("world")):
            assert "its parent is the tool frame" in " ".join(frame_notes("eye-in-hand", parent, "cam")), parent
        for parent in (pattern.format("tool0"), pattern.format("flange"), pattern.format("tcp")):
            assert "its parent is the base frame" in " ".join(frame_notes("eye-to-hand", parent, "cam")), parent
    assert frame_notes("eye-to-hand", "robot1/base", "camera_optical_frame") == []
    assert frame_notes("eye-in-hand", "robot1/tool0", "camera_optical_frame") == []
    assert frame_notes("eye-in-hand", "tool0", "robot1/tool0")  # a robot frame as the child
    assert frame_notes("eye-in-hand", "tool0", "camera_base") == []  # e.g. the Azure Kinect's camera_base


def test_ur_tool02flange_is_ur_descriptions_flange_tool0_joint():
    # ur_description: <joint name="flange-tool0"> <parent link="flange"/> <child link="tool0"/>
    # <origin xyz="0 0 0" rpy="${pi/2} 0 ${pi/2}"/>: tool0's pose in the flange, URDF rpy
    assert np.abs(UR_TOOL02FLANGE - homogeneous(from_rpy(math.pi / 2, 0.0, math.pi / 2), [0, 0, 0])).max() < 1e-15
    # the note's and the conventions page's words: the flange's x is tool0's z (the tool axis)
    assert np.allclose(UR_TOOL02FLANGE[:3, 2], [1, 0, 0])
    (note,) = frame_notes("eye-in-hand", "flange", "camera_optical_frame")
    assert "rpy (pi/2, 0, pi/2)" in note and "flange's x is tool0's z" in note and "'tool0'" in note


def test_flange_note_in_every_format_but_numbers_unchanged():
    cam2gripper = homogeneous(rot_z(0.3) @ rot_x(0.2), [0.06, -0.04, 0.05])
    for fmt in FORMATS:
        out = export_transform(fmt, "eye-in-hand", cam2gripper, parent="robot1/flange")
        assert len(out.notes) == 1 and "ur_description's flange is tool0 turned" in out.notes[0]
        back, parent, _ = READERS[fmt](out.text)
        assert np.abs(back - cam2gripper).max() < TOL  # never silently turned
        if parent is not None:
            assert parent == "robot1/flange"
        if fmt in ("json", "yaml"):
            data = json.loads(out.text) if fmt == "json" else yaml.safe_load(out.text)
            assert data["notes"] == list(out.notes)
        else:
            assert "NOTE: parent 'robot1/flange'" in out.text
    assert export_transform("urdf", "eye-in-hand", cam2gripper).notes == ()


def comment_lines(fmt: str, text: str) -> list[str]:
    """The header comment lines of an export, without their comment marks."""
    if fmt == "urdf":
        return [ln.strip() for ln in text.split("<!--", 1)[1].split("-->", 1)[0].splitlines() if ln.strip()]
    if fmt == "json":
        return []
    return [ln.lstrip("#").strip() for ln in text.splitlines() if ln.startswith("#")]


@pytest.mark.parametrize("setup, parent, true_frame", [
    ("eye-to-hand", "base_link", "the robot controller's base frame"),
    ("eye-to-hand", "robot1/base_link", "the robot controller's base frame"),
    ("eye-in-hand", "flange", "the TCP frame configured on the robot controller"),
    ("eye-to-hand", "tool0", "the robot controller's base frame"),
])
def test_the_header_never_contradicts_the_note(setup, parent, true_frame):
    transform = homogeneous(rot_z(0.3), [0.5, -0.4, 1.2])
    name = TRANSFORM_NAMES[setup]
    for fmt in FORMATS:
        text = export_transform(fmt, setup, transform, parent=parent).text
        header = comment_lines(fmt, text)
        if fmt == "json":
            continue
        head = " ".join(header[:3])
        # the numbers are not called the pose in the parent, nor said to map into it
        assert f"in '{parent}'" not in head and f"into {parent}" not in head, (fmt, head)
        assert f"The numbers are {name}, the pose of 'camera_optical_frame' in {true_frame}" in head, (fmt, head)
        assert f"written under the parent '{parent}' as given and NOT converted to it (see the NOTE)" in head
        assert any(ln.startswith(f"NOTE: parent '{parent}'") for ln in header), fmt


def test_ros2_static_tf_header_says_cam2base_under_base_link():
    # issue 19, item 5: the first lines of the script, word for word
    text = export_transform("ros2-static-tf", "eye-to-hand", homogeneous(rot_z(0.3), [0.5, -0.4, 1.2]),
                            parent="base_link", source="handeye.yaml").text
    lines = text.splitlines()
    assert lines[0] == "# handeye 0.1.0: cam2base (eye-to-hand) from handeye.yaml" or lines[0].endswith(
        ": cam2base (eye-to-hand) from handeye.yaml")
    assert lines[1] == (
        "# The numbers are cam2base, the pose of 'camera_optical_frame' in the robot controller's base frame "
        "(they map camera_optical_frame points into it), written under the parent 'base_link' as given and NOT "
        "converted to it (see the NOTE); metres, radians."
    )
    assert lines[2] == "# The base frame is the robot controller's base, the frame the robot poses were recorded in."
    assert lines[4].startswith("# NOTE: parent 'base_link': cam2base is in the robot controller's base frame")
    # the default frames keep the plain wording
    plain = export_transform("ros2-static-tf", "eye-to-hand", np.eye(4)).text.splitlines()
    assert plain[1] == (
        "# The pose of 'camera_optical_frame' in 'base' (maps camera_optical_frame points into base); metres, radians."
    )


def test_opencv_file_holds_what_calibrateHandEye_returns(rng):
    cam2gripper = random_transform(rng, 1.0, 0.1)
    target2base = random_transform(rng, 1.0, 0.5)
    gripper2base = [random_transform(rng, 0.6, 0.3) for _ in range(8)]
    # eye-in-hand: target2cam_i = inv(cam2gripper) inv(gripper2base_i) target2base
    target2cam = [np.linalg.inv(cam2gripper) @ np.linalg.inv(g) @ target2base for g in gripper2base]
    r, t = cv2.calibrateHandEye([g[:3, :3] for g in gripper2base], [g[:3, 3] for g in gripper2base],
                                [a[:3, :3] for a in target2cam], [a[:3, 3] for a in target2cam],
                                method=cv2.CALIB_HAND_EYE_TSAI)
    fs = cv2.FileStorage(export_transform("opencv", "eye-in-hand", cam2gripper).text,
                         cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    # noise-free poses: OpenCV recovers the transform to ~1e-15; 1e-9 leaves room for its numerics
    assert np.abs(fs.getNode("R_cam2gripper").mat() - r).max() < TOL
    assert np.abs(fs.getNode("t_cam2gripper").mat() - t).max() < TOL

    # eye-to-hand: OpenCV's documented recipe passes base2gripper in place of gripper2base
    cam2base = random_transform(rng, 1.0, 0.8)
    target2gripper = random_transform(rng, 1.0, 0.1)
    target2cam = [np.linalg.inv(cam2base) @ g @ target2gripper for g in gripper2base]
    base2gripper = [np.linalg.inv(g) for g in gripper2base]
    r, t = cv2.calibrateHandEye([g[:3, :3] for g in base2gripper], [g[:3, 3] for g in base2gripper],
                                [a[:3, :3] for a in target2cam], [a[:3, 3] for a in target2cam],
                                method=cv2.CALIB_HAND_EYE_TSAI)
    fs = cv2.FileStorage(export_transform("opencv", "eye-to-hand", cam2base).text,
                         cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert np.abs(fs.getNode("R_cam2base").mat() - r).max() < TOL
    assert np.abs(fs.getNode("t_cam2base").mat() - t).max() < TOL


def test_yaml_and_json_worked_example_values():
    cam2gripper = homogeneous(rot_z(math.pi / 2), [0.062, -0.041, 0.048])
    for fmt in ("json", "yaml"):
        text = export_transform(fmt, "eye-in-hand", cam2gripper, source="handeye.yaml").text
        data = json.loads(text) if fmt == "json" else yaml.safe_load(text)
        s = math.sqrt(0.5)
        assert np.allclose(data["quaternion_wxyz"], [s, 0, 0, s]) and np.allclose(data["quaternion_xyzw"], [0, 0, s, s])
        assert np.allclose(data["rpy_deg"], [0, 0, 90]) and np.allclose(data["rotation_vector"], [0, 0, math.pi / 2])
        assert (data["setup"], data["name"], data["source"]) == ("eye-in-hand", "cam2gripper", "handeye.yaml")
        assert (data["parent_frame"], data["child_frame"]) == ("tool0", "camera_optical_frame")


def test_yaml_small_numbers_stay_numbers():
    # PyYAML reads 1e-05 as a string: the writer must emit 1.0e-05
    child2parent = homogeneous(np.eye(3), [1e-5, -3e-7, 2.5e-12])
    data = yaml.safe_load(export_transform("yaml", "eye-in-hand", child2parent).text)
    assert data["translation"] == [1e-5, -3e-7, 2.5e-12]


def test_ros2_static_tf_output_is_a_valid_shell_script():
    bash = shutil.which("bash")
    if bash is None:
        pytest.skip("no bash on this machine")
    text = export_transform("ros2-static-tf", "eye-in-hand", np.eye(4)).text
    res = subprocess.run([bash, "-n"], input=text, text=True, capture_output=True)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"fmt": "ros1"}, "unknown export format 'ros1'"),
        ({"setup": "eye-on-hand"}, "setup must be eye-in-hand or eye-to-hand"),
        ({"parent": "tool 0"}, "`parent` 'tool 0' is not a usable frame name"),
        ({"child": '"cam"'}, "`child` '\"cam\"' is not a usable frame name"),
        ({"child": "-cam"}, "a leading '-'"),
        ({"parent": ""}, "`parent` must be a frame name"),
        ({"parent": "cam", "child": "cam"}, "both 'cam'"),
        ({"transform": np.diag([1.0, 1.0, -1.0, 1.0])}, "not a rotation matrix"),
        ({"transform": np.eye(3)}, "shape (4, 4)"),
    ],
)
def test_bad_arguments_are_usage_errors(kwargs, message):
    args = {"fmt": "urdf", "setup": "eye-in-hand", "transform": np.eye(4), **kwargs}
    with pytest.raises(UsageError) as err:
        export_transform(args.pop("fmt"), args.pop("setup"), args.pop("transform"), **args)
    assert message in str(err.value)


# ------------------------------------------------------------------ CLI, real results




@pytest.fixture(scope="module")
def solved(tmp_path_factory, eye_in_hand_session, eye_to_hand_session) -> dict[str, Path]:
    """Result files of the real pipeline (rendered images -> handeye solve) for both setups."""
    out = {}
    for setup, session in (("eye-in-hand", eye_in_hand_session), ("eye-to-hand", eye_to_hand_session)):
        path = tmp_path_factory.mktemp("solved") / "handeye.yaml"
        res = CliRunner().invoke(solve, [str(session), "-o", str(path), "--jobs", "1"])
        assert res.exit_code == 0, res.stderr
        out[setup] = path
    return out


def run_export(*args) -> object:
    return CliRunner().invoke(export, [str(a) for a in args])


@pytest.mark.slow  # solves rendered sessions through the command line
@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_cli_round_trip_every_format_of_a_real_solve(solved, setup):
    path = solved[setup]
    truth = load_result_mapping(path)["transform_matrix"]
    assert load_result_mapping(path)["setup"] == setup
    expected_parent = {"eye-in-hand": "tool0", "eye-to-hand": "base"}[setup]
    for fmt in FORMATS:
        res = run_export(path, "--format", fmt)
        assert res.exit_code == 0, (fmt, res.stderr)
        assert res.stderr == ""  # default frames: nothing to warn about
        back, parent, child = READERS[fmt](res.stdout)
        assert np.abs(back - truth).max() < TOL, fmt
        if parent is not None:
            assert (parent, child) == (expected_parent, "camera_optical_frame")
        assert "from handeye.yaml" in res.stdout or "\"source\": \"handeye.yaml\"" in res.stdout


def test_cli_parent_child_override_and_output_file(solved, tmp_path):
    out = tmp_path / "camera.urdf"
    out.write_text("old contents")
    res = run_export(solved["eye-in-hand"], "-f", "urdf", "--parent", "ur_tool0", "--child", "cam1_optical_frame",
                     "-o", out)
    assert res.exit_code == 0, res.stderr
    assert f"wrote {out}" in res.stdout
    back, parent, child = read_urdf(out.read_text())
    assert (parent, child) == ("ur_tool0", "cam1_optical_frame")
    assert np.abs(back - load_result_mapping(solved["eye-in-hand"])["transform_matrix"]).max() < TOL
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    # -o writes exactly what stdout would show
    shown = run_export(solved["eye-in-hand"], "-f", "urdf", "--parent", "ur_tool0", "--child", "cam1_optical_frame")
    assert shown.stdout == out.read_text()
    # a failing export leaves the earlier file as it was
    before = out.read_bytes()
    res = run_export(solved["eye-in-hand"], "-f", "urdf", "--parent", "bad name", "-o", out)
    assert res.exit_code == 2 and out.read_bytes() == before


def test_cli_warns_on_base_link_parent_for_eye_to_hand(solved):
    for parent in ("base_link", "ur5e_base_link", "robot1/base_link"):
        res = run_export(solved["eye-to-hand"], "-f", "ros2-static-tf", "--parent", parent)
        assert res.exit_code == 0
        assert one_line_error(res, prefix="warning: ").startswith(
            f"warning: parent '{parent}': cam2base is in the robot controller's base"
        )
        _, got, _ = read_ros2_static_tf(res.stdout)
        assert got == parent


@pytest.mark.parametrize("fmt", FORMATS)
def test_cli_warns_on_flange_parent_for_eye_in_hand(solved, fmt):
    res = run_export(solved["eye-in-hand"], "--format", fmt, "--parent", "flange")
    assert res.exit_code == 0, res.stderr
    line = one_line_error(res, prefix="warning: ")
    assert line.startswith("warning: parent 'flange': cam2gripper is in the TCP configured on the robot controller")
    assert "Publish it under the parent 'tool0'" in line
    back, parent, _ = READERS[fmt](res.stdout)
    assert np.abs(back - load_result_mapping(solved["eye-in-hand"])["transform_matrix"]).max() < TOL
    assert parent in ("flange", None)


def write_minimal_result(path: Path, setup: str, transform: np.ndarray) -> Path:
    """A result file with only the keys load_result_mapping needs, from a known matrix."""
    data = {
        "format": "handeye-result",
        "format_version": 1,
        "setup": setup,
        "transform": transform_block(TRANSFORM_NAMES[setup], transform),
        "target": transform_block(TARGET_NAMES[setup], np.eye(4)),
    }
    path.write_text(yaml.safe_dump(data))
    return path


def test_cli_known_matrix_result(tmp_path):
    cam2base = homogeneous(np.diag([1.0, -1.0, -1.0]), [0.8, 0.2, 0.9])
    path = write_minimal_result(tmp_path / "r.yaml", "eye-to-hand", cam2base)
    res = run_export(path, "-f", "ur-pendant")
    assert res.exit_code == 0, res.stderr
    assert pendant_values(res.stdout) == {"X": 800.0, "Y": 200.0, "Z": 900.0, "RX": 3.141593, "RY": 0.0, "RZ": 0.0}


def test_cli_bad_inputs(solved, tmp_path, eye_in_hand_session):
    good = solved["eye-in-hand"]
    cases = [
        ((tmp_path / "none.yaml", "-f", "json"), 2, "does not exist"),
        ((eye_in_hand_session / "board.yaml", "-f", "json"), 1, "not a handeye result file"),
        ((good, "-f", "ros1"), 2, "unknown format 'ros1': choose one of ros2-static-tf"),
        ((good,), 2, "--format is required"),
        ((good, "-f", "json", "-o", tmp_path / "no" / "x.json"), 2, "folder"),
        ((good, "-f", "json", "-o", tmp_path), 2, "cannot write"),
        ((good, "-f", "json", "--child", "tool0", "--parent", "tool0"), 2, "--parent and --child are both 'tool0'"),
        ((good, "-f", "json", "--parent", "tool 0"), 2, "--parent 'tool 0' is not a usable frame name"),
    ]
    for args, code, message in cases:
        res = run_export(*args)
        assert res.exit_code == code, (args, res.stderr)
        line = one_line_error(res)
        assert line.startswith("error: ") and message in line, (args, line)
        assert res.stdout == ""
    broken = tmp_path / "broken.yaml"
    broken.write_text(good.read_text().replace("name: cam2gripper", "name: gripper2cam"))
    res = run_export(broken, "-f", "json")
    assert res.exit_code == 1 and "'transform.name' is 'gripper2cam'" in one_line_error(res)


def test_cli_help_lists_formats_and_default_frames():
    res = run_export("--help")
    assert res.exit_code == 0
    for fmt in FORMATS:
        assert fmt in res.stdout
    assert "eye-in-hand: parent tool0, child camera_optical_frame" in res.stdout
    assert "eye-to-hand: parent base, child camera_optical_frame" in res.stdout
    assert "->" not in res.stdout  # an arrow reads as a2b, the wrong way round for a parent -> child


# ------------------------------------------------------------------ absurd results


def _translated(src: Path, dst: Path, value_m: float) -> Path:
    """The result file ``src`` with cam2gripper's x translation set to ``value_m`` (matrix and translation agree)."""
    data = yaml.safe_load(src.read_text())
    data["transform"]["matrix"][0][3] = value_m
    data["transform"]["translation"][0] = value_m
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("value_m, shown", [(1e308, "1e+308"), (1e6, "1e+06")])
@pytest.mark.parametrize("fmt", FORMATS)
def test_cli_refuses_to_export_a_result_beyond_the_cell(solved_eye_in_hand, tmp_path, fmt, value_m, shown):
    from handeye_cli.app.cli import main

    path = _translated(solved_eye_in_hand, tmp_path / "absurd.yaml", value_m)
    out = tmp_path / "out.txt"
    for args in (["-o", str(out)], []):
        res = CliRunner().invoke(main, ["export", str(path), "--format", fmt, *args])
        assert res.exit_code == 1, (fmt, res.output)
        line = one_line_error(res)
        assert line.startswith(f"error: {path}: 'transform.matrix' translation is {shown} m long, beyond 20 m"), line
        assert res.stdout == "" and not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["absurd.yaml"]  # nor a temporary file


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("fmt", FORMATS)
def test_an_absurd_transform_given_to_the_library_is_refused_by_every_format(fmt):
    # the last guard: a transform that comes from anywhere but a result file
    for value, message in ((1e308, "translation is 1e+308 m long"), (-2e6, "translation is 2e+06 m long"),
                           (np.nan, "NaN or infinite")):
        a2b = np.eye(4)
        a2b[2, 3] = value
        with pytest.raises(UsageError) as err:
            export_transform(fmt, "eye-to-hand", a2b)
        assert message in str(err.value) and "nothing was exported" in str(err.value)
    huge_rotation = np.eye(4)
    huge_rotation[0, 1] = 1e300  # would overflow in R @ R.T
    with pytest.raises(UsageError, match="not a rotation matrix"):
        export_transform(fmt, "eye-in-hand", huge_rotation)
