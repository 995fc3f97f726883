"""Export a hand-eye result to the systems that use it: ROS 2, URDF, the UR pendant, JSON, YAML, OpenCV.

Pure conversions (numpy, :mod:`handeye_cli.core.geometry` and :mod:`~handeye_cli.core.limits`
only): every function takes the result's transform, refuses one beyond the physical limits
of a robot cell, and returns text. ``handeye export`` (:mod:`handeye_cli.app.export`)
reads the result file and writes that text; docs/export.md shows every format.

Direction. Every format here publishes **the pose of the child frame in the parent
frame**, i.e. the transform that maps child-frame points into the parent frame:
``child2parent`` in handeye's ``<src>2<dst>`` naming. That is what ROS means by a
transform from ``frame_id`` (parent) to ``child_frame_id`` (``geometry_msgs/Transform``:
"translation and rotation of child_frame_id from header.frame_id"), what a URDF joint's
``<origin>`` is (the child link's pose in the parent link), and what a UR TCP offset or a
feature is (the new frame's pose in the flange or in base). handeye's answer is already
of that form, so it is exported as it is, never inverted:

============  ===============  ================================  ==========================
setup         answer           default parent                    default child
============  ===============  ================================  ==========================
eye-in-hand   ``cam2gripper``  ``tool0`` (the TCP, zero offset)  ``camera_optical_frame``
eye-to-hand   ``cam2base``     ``base`` (the UR base frame)      ``camera_optical_frame``
============  ===============  ================================  ==========================

The child is the camera's *optical* frame (x right in the image, y down, z along the
optical axis), which ROS names ``*_optical_frame`` (REP 103).

The result's frames are the robot controller's (docs/conventions.md): ``gripper`` is the
TCP as configured on the controller while the poses were recorded, which is
``ur_description``'s ``tool0`` only when that TCP offset is zero; ``base`` is the
controller's base. ``ur_description`` also has ``base_link`` (``base`` turned 180 degrees
about z, ``base2base_link = Rz(pi)``) and ``flange`` (``tool0`` turned by rpy
``(pi/2, 0, pi/2)``, x along the tool axis). handeye never applies either turn on its own:
asking for ``base_link`` as the parent of a ``cam2base``, or ``flange`` as the parent of
a ``cam2gripper``, adds a note saying so to the output (names are matched with any
``tf_prefix``: ``base_link``, ``ur5e_base_link`` and ``robot1/base_link`` alike), and the
header then says which frame the numbers are really in.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli._version import __version__
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, rotvec_from_rotation, rpy_from_rotation
from handeye_cli.core.limits import check_cell_transform
from handeye_cli.core.model import TRANSFORM_NAMES, CalibrationResult
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Every format ``handeye export --format`` knows, in the order the help lists them.
FORMATS = ("ros2-static-tf", "ros2-launch", "urdf", "ur-pendant", "json", "yaml", "opencv")

#: Default (parent, child) frame names per setup.
DEFAULT_FRAMES = {"eye-in-hand": ("tool0", "camera_optical_frame"), "eye-to-hand": ("base", "camera_optical_frame")}

#: ``base2base_link`` on a UR arm in ROS (``ur_description``): a half turn about z.
UR_BASE2BASE_LINK = np.array([[-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

#: ``tool02flange`` on a UR arm in ROS (``ur_description``'s fixed joint ``flange-tool0``,
#: ``rpy = (pi/2, 0, pi/2)``): tool0's x, y, z are the flange's y, z, x.
UR_TOOL02FLANGE = np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

#: The argument names of ``tf2_ros static_transform_publisher``, each given after ``--``:
#: translation (m), quaternion (x, y, z, w), parent and child frame.
_TF2_ARGUMENTS = ("x", "y", "z", "qx", "qy", "qz", "qw", "frame-id", "child-frame-id")

_FRAME_NAME = re.compile(r"[A-Za-z0-9_./~][A-Za-z0-9_./~-]*")
_BASE_LIKE = ("base", "base_link", "world", "map")
_TOOL_LIKE = ("tool0", "flange", "tcp", "tool", "ee_link", "wrist_3_link")

#: What the result's parent frame really is, per setup (for headers and notes).
_RESULT_FRAME = {"eye-in-hand": "the TCP frame configured on the robot controller",
                 "eye-to-hand": "the robot controller's base frame"}


@record
class Export:
    """One exported result.

    Attributes
    ----------
    format : one of :data:`FORMATS`.
    text : the file contents (ends with a newline).
    parent, child : the frame names used: ``text`` holds the pose of ``child`` in ``parent``.
    notes : things the user must know about these frames (also written into ``text`` as
        comments where the format has comments, and as ``notes`` in JSON/YAML).
    """

    format: str
    text: str
    parent: str
    child: str
    notes: tuple[str, ...] = ()


def check_frame_name(name: str, setting: str) -> str:
    """Return ``name`` if it can be a ROS frame / URDF link name, else raise :class:`UsageError`.

    Letters, digits and ``_ . / ~ -`` only (not starting with ``-``), so that the name
    needs no quoting in a shell command, a Python string or an XML attribute.
    """
    if not isinstance(name, str) or not name:
        raise UsageError(f"{setting} must be a frame name such as tool0, got an empty name")
    if not _FRAME_NAME.fullmatch(name):
        bad = sorted({c for c in name if not re.fullmatch(r"[A-Za-z0-9_./~-]", c)})
        what = f"characters {' '.join(repr(c) for c in bad)}" if bad else "a leading '-'"
        raise UsageError(
            f"{setting} {name!r} is not a usable frame name ({what}): use letters, digits and _ . / ~ - only"
        )
    return name


def frames_for(setup: str, parent: str | None = None, child: str | None = None) -> tuple[str, str]:
    """The (parent, child) frame names: :data:`DEFAULT_FRAMES` of the setup unless given.

    Raises
    ------
    UsageError
        Unknown setup, a name that is not a usable frame name, or parent == child.
    """
    if setup not in DEFAULT_FRAMES:
        raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")
    default_parent, default_child = DEFAULT_FRAMES[setup]
    p = check_frame_name(default_parent if parent is None else parent, option("parent"))
    c = check_frame_name(default_child if child is None else child, option("child"))
    if p == c:
        raise UsageError(
            f"{option('parent')} and {option('child')} are both {p!r}: the camera frame needs its own name"
        )
    return p, c


def frame_is(name: str, frame: str) -> bool:
    """True when ``name`` is ``frame`` with or without a prefix (``ur5e_base_link``, ``robot1/base_link``).

    ``ur_description`` prepends its ``tf_prefix`` as it is (``ur5e_`` or ``robot1/``), so a
    frame is recognised as the whole name or as its end after a ``_`` or a ``/``.
    """
    return name == frame or name.endswith("_" + frame) or name.endswith("/" + frame)


def _frame_in(name: str, frames: tuple[str, ...]) -> bool:
    return any(frame_is(name, f) for f in frames)


def _parent_notes(setup: str, parent: str) -> list[str]:
    name = TRANSFORM_NAMES[setup]
    notes = []
    if setup == "eye-to-hand" and frame_is(parent, "base_link"):
        notes.append(f"parent {parent!r}: cam2base is in the robot controller's base frame (the one the robot "
                     "poses were recorded in); on a UR arm ROS base_link is that frame turned 180 deg about z "
                     "(x and y negated). Publish it under the parent 'base' (ur_description has that frame), "
                     "unless this robot's base_link is its controller base")
    elif setup == "eye-to-hand" and _frame_in(parent, _TOOL_LIKE):
        notes.append(f"parent {parent!r}: an eye-to-hand result is {name}, the camera's pose in the robot base "
                     "frame; its parent is the base frame, not the tool")
    if setup == "eye-in-hand" and frame_is(parent, "flange"):
        notes.append(f"parent {parent!r}: cam2gripper is in the TCP configured on the robot controller (the one "
                     "the robot poses were recorded with), which is ROS tool0 when that TCP offset is zero; "
                     "ur_description's flange is tool0 turned by rpy (pi/2, 0, pi/2) (the flange's x is tool0's z, "
                     "the tool axis). Publish it under the parent 'tool0' (or your TCP frame)")
    elif setup == "eye-in-hand" and _frame_in(parent, _BASE_LIKE):
        notes.append(f"parent {parent!r}: an eye-in-hand result is {name}, the camera's pose in the gripper (TCP) "
                     "frame; its parent is the tool frame (tool0 or your TCP frame), not the robot base")
    return notes


def frame_notes(setup: str, parent: str, child: str) -> list[str]:
    """Warnings about frame names that look wrong for the setup (the base/base_link trap first).

    Frames are recognised with any ``tf_prefix`` (:func:`frame_is`): eye-to-hand under
    ``base_link`` or a tool frame, eye-in-hand under ``flange`` or a base frame, and a
    child named like a robot frame each get a note.
    """
    notes = _parent_notes(setup, parent)
    bare_child = child.rsplit("/", 1)[-1]
    if bare_child in _BASE_LIKE or bare_child in _TOOL_LIKE:
        notes.append(f"child {child!r}: the child is the camera's optical frame, not a robot frame")
    return notes


def _checked(a2b: ArrayLike) -> Array:
    """The last guard before any number is written: a rigid transform within the robot cell.

    Whatever the transform came from (a result file, which its reader has checked, or a
    caller's array), nothing is exported that :func:`handeye_cli.core.limits.check_cell_transform`
    refuses: no ``set_tcp(p[1e+308, ...])``.
    """
    try:
        return check_cell_transform(a2b, "transform")
    except ValueError as err:
        raise UsageError(f"{err}: nothing was exported") from err


def float_text(value: float) -> str:
    """Shortest text that reads back as the same float (``repr``), with -0.0 and |v| < 1e-15 as 0.0."""
    v = float(value)
    return repr(0.0 if abs(v) < 1e-15 else v)


def _yaml_num(value: float) -> str:
    """A float as YAML 1.1 (PyYAML) reads it back as a float: ``1e-05`` would be a string."""
    text = float_text(value)
    mantissa, sep, exponent = text.partition("e")
    if sep and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def ros_translation_quaternion(child2parent: ArrayLike) -> tuple[Array, Array]:
    """ROS ``geometry_msgs/Transform`` of a pose: translation (m) and quaternion **(x, y, z, w)**.

    Parameters
    ----------
    child2parent : (4, 4) pose of the child frame in the parent frame.

    Returns
    -------
    translation : (3,) metres, the child's origin in the parent frame.
    quaternion_xyzw : (4,) ROS order, ``w >= 0``.
    """
    arr = _checked(child2parent)
    q_wxyz = quaternion_wxyz_from_rotation(arr[:3, :3])
    return arr[:3, 3].copy(), np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


def urdf_origin(child2parent: ArrayLike) -> tuple[Array, Array]:
    """URDF joint ``<origin xyz rpy>`` of a pose: xyz (m) and fixed-axis roll, pitch, yaw (rad).

    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (URDF: "roll about x, then pitch about y, then
    yaw about z", all about the parent's fixed axes).
    """
    arr = _checked(child2parent)
    return arr[:3, 3].copy(), rpy_from_rotation(arr[:3, :3])


def ur_pose(a2b: ArrayLike) -> Array:
    """UR pose ``p[x, y, z, rx, ry, rz]`` of a transform: metres, rotation vector in radians."""
    arr = _checked(a2b)
    return np.concatenate([arr[:3, 3], rotvec_from_rotation(arr[:3, :3])])


def ur_pendant_values(a2b: ArrayLike) -> Array:
    """The six numbers a UR pendant shows for a pose: X, Y, Z in mm, RX, RY, RZ rotation vector in rad."""
    pose = ur_pose(a2b)
    return np.concatenate([pose[:3] * 1000.0, pose[3:]])


def export_mapping(setup: str, child2parent: ArrayLike, parent: str, child: str) -> dict[str, Any]:
    """The JSON/YAML export's content: the transform in every common representation.

    Keys: ``format`` (``handeye-export``), ``format_version``, ``handeye_version``,
    ``setup``, ``name`` (``cam2gripper`` / ``cam2base``), ``parent_frame``,
    ``child_frame``, ``matrix`` (4x4, maps child-frame points into the parent frame,
    metres), ``translation`` (m), ``quaternion_wxyz``, ``quaternion_xyzw`` (the same
    quaternion in ROS/scipy order), ``rotation_vector`` (rad), ``rpy_deg`` (fixed-axis
    x-y-z, degrees), ``notes``.
    """
    arr = _checked(child2parent)
    rot = arr[:3, :3]
    q_wxyz = quaternion_wxyz_from_rotation(rot)
    return {"format": "handeye-export", "format_version": 1, "handeye_version": __version__, "setup": setup,
            "name": TRANSFORM_NAMES[setup], "parent_frame": parent, "child_frame": child,
            "matrix": [[float(v) for v in row] for row in arr], "translation": [float(v) for v in arr[:3, 3]],
            "quaternion_wxyz": [float(v) for v in q_wxyz],
            "quaternion_xyzw": [float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])],
            "rotation_vector": [float(v) for v in rotvec_from_rotation(rot)],
            "rpy_deg": [float(v) for v in np.rad2deg(rpy_from_rotation(rot))],
            "notes": frame_notes(setup, parent, child)}


def _clean_source(source: str | None) -> str | None:
    """The source name without control characters (it goes into one-line comments)."""
    return None if not source else re.sub(r"[\x00-\x1f\x7f]", "?", str(source))


def _header(setup: str, source: str | None, parent: str, child: str) -> list[str]:
    """The comment lines every format starts with: what the numbers are, in which frame.

    When the parent does not look like the result's frame (a note of :func:`frame_notes`),
    the header does not call the numbers the pose in ``parent``: it says which frame they
    are in and that they are written under ``parent`` as asked.
    """
    name = TRANSFORM_NAMES[setup]
    origin = f" from {source}" if source else ""
    lines = [f"handeye {__version__}: {name} ({setup}){origin}"]
    if _parent_notes(setup, parent):
        lines.append(f"The numbers are {name}, the pose of '{child}' in {_RESULT_FRAME[setup]} (they map {child} "
                     f"points into it), written under the parent '{parent}' as given and NOT converted to it "
                     "(see the NOTE); metres, radians.")
    else:
        lines.append(f"The pose of '{child}' in '{parent}' (maps {child} points into {parent}); metres, radians.")
    if setup == "eye-in-hand":
        lines.append("The gripper frame is the TCP configured on the controller while the robot poses were "
                     "recorded: it is ROS tool0 only if that TCP offset was zero (ur_description's flange is "
                     "tool0 turned).")
    else:
        lines.append("The base frame is the robot controller's base, the frame the robot poses were recorded in.")
    return lines


def _comment(lines: list[str], mark: str = "#") -> str:
    return "".join(f"{mark} {ln}\n" if ln else f"{mark}\n" for ln in lines)


def ros2_static_tf_arguments(child2parent: ArrayLike, parent: str, child: str) -> list[str]:
    """The arguments of ``tf2_ros static_transform_publisher`` (ROS 2 Humble and newer).

    ``--x --y --z`` (m) ``--qx --qy --qz --qw`` ``--frame-id PARENT --child-frame-id CHILD``:
    the node publishes the pose of CHILD in PARENT.
    """
    t, q = ros_translation_quaternion(child2parent)
    args = []
    for name, value in zip(_TF2_ARGUMENTS, (*t, *q, parent, child), strict=True):
        args += ["--" + name, value if isinstance(value, str) else float_text(value)]
    return args


def ros2_static_tf_command(child2parent: ArrayLike, parent: str, child: str) -> str:
    """The one-line ``ros2 run tf2_ros static_transform_publisher ...`` command (no newline)."""
    args = ros2_static_tf_arguments(child2parent, parent, child)
    return "ros2 run tf2_ros static_transform_publisher " + " ".join(args)


def _launch_node(child2parent: Array, parent: str, child: str) -> list[str]:
    args = ros2_static_tf_arguments(child2parent, parent, child)
    node_name = "handeye_" + re.sub(r"[^A-Za-z0-9_]", "_", child) + "_tf"
    pairs = [f'"{args[k]}", "{args[k + 1]}"' for k in range(0, len(args), 2)]
    return [
        "from launch import LaunchDescription",
        "from launch_ros.actions import Node",
        "",
        "",
        "def generate_launch_description():",
        "    return LaunchDescription([",
        "        Node(",
        '            package="tf2_ros",',
        '            executable="static_transform_publisher",',
        f'            name="{node_name}",',
        "            arguments=[",
        f"                {', '.join(pairs[:3])},",
        f"                {', '.join(pairs[3:7])},",
        f"                {', '.join(pairs[7:])},",
        "            ],",
        "        ),",
        "    ])",
    ]


def ros2_static_tf_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """A shell script: the ``static_transform_publisher`` command, then the launch-file form as comments."""
    arr = _checked(child2parent)
    head = _header(setup, source, parent, child)
    head.append("ROS quaternion order (x, y, z, w). Run it with ROS 2 (Humble or newer) sourced:")
    notes = [f"NOTE: {n}" for n in frame_notes(setup, parent, child)]
    launch = ["", "The same in a Python launch file (the ros2-launch export format writes one):", ""]
    launch += _launch_node(arr, parent, child)
    return _comment(head + notes) + ros2_static_tf_command(arr, parent, child) + "\n" + _comment(launch)


def ros2_launch_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """A complete Python launch file starting ``static_transform_publisher`` for the pose."""
    arr = _checked(child2parent)
    notes = [f"NOTE: {n}" for n in frame_notes(setup, parent, child)]
    head = _header(setup, source, parent, child) + notes
    head.append("Start with: ros2 launch <this file> (ROS 2 Humble or newer).")
    return _comment(head) + "\n".join(_launch_node(arr, parent, child)) + "\n"


def urdf_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """A URDF/xacro fragment: the child ``<link>`` and a ``<joint type="fixed">`` with its ``<origin>``."""
    xyz, rpy = urdf_origin(child2parent)
    notes = [f"NOTE: {n}" for n in frame_notes(setup, parent, child)]
    comment = _header(setup, source, parent, child) + notes + [
        "URDF joint origin = the child link's pose in the parent link: xyz in metres,",
        "rpy in radians about the fixed parent axes, R = Rz(yaw) Ry(pitch) Rx(roll).",
        "Paste the joint (and the link, unless your description has it) into your URDF,",
        "or xacro:include this file.",
    ]
    # '--' may not appear inside an XML comment.
    body = "\n".join("     " + re.sub(r"-(?=-)", "- ", ln) for ln in comment)
    return ('<?xml version="1.0"?>\n'
            f"<!--\n{body}\n-->\n"
            '<robot name="handeye_calibration" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
            f'  <link name="{child}"/>\n'
            f'  <joint name="{parent}_to_{child}" type="fixed">\n'
            f'    <parent link="{parent}"/>\n'
            f'    <child link="{child}"/>\n'
            f'    <origin xyz="{" ".join(float_text(v) for v in xyz)}" rpy="{" ".join(float_text(v) for v in rpy)}"/>\n'
            "  </joint>\n"
            "</robot>\n")


def _pendant_block(values: Array) -> list[str]:
    x, y, z, rx, ry, rz = values
    return [f"X  {x:12.4f} mm", f"Y  {y:12.4f} mm", f"Z  {z:12.4f} mm",
            f"RX {rx:12.6f} rad", f"RY {ry:12.6f} rad", f"RZ {rz:12.6f} rad"]


def script_pose(pose: Array) -> str:
    """A UR pose (6,) as a URScript pose literal ``p[x, y, z, rx, ry, rz]``."""
    return "p[" + ", ".join(float_text(v) for v in pose) + "]"


def ur_pendant_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """What to type on a UR teach pendant, with the same pose as a URScript literal.

    Eye-in-hand: a TCP (Installation > General > TCP): the camera's pose in the flange,
    X, Y, Z in mm and RX, RY, RZ the rotation vector in rad. Eye-to-hand: the camera's
    pose in the robot's Base, same units, for a feature or a pose variable. The pendant
    works in the controller's ``base``; with ``parent='base_link'`` a note gives the
    ROS ``base_link`` numbers beside them.
    """
    arr = _checked(child2parent)
    values = ur_pendant_values(arr)
    pose = ur_pose(arr)
    lines = [f"# {ln}" for ln in _header(setup, source, parent, child)]
    lines += [f"# NOTE: {n}" for n in frame_notes(setup, parent, child)]
    if setup == "eye-in-hand":
        lines += ["# UR teach pendant: Installation > General > TCP: add a TCP (e.g. 'camera') and enter",
                  "# the camera's pose in the tool flange:"]
    else:
        lines += ["# UR teach pendant: the camera's pose in the robot's Base, for a feature or a pose",
                  "# installation variable (what a feature shows as its position and orientation):"]
    lines += _pendant_block(values)
    lines += ["# RX, RY, RZ are a rotation vector (axis times angle), not RPY: where the pendant offers",
              "# an orientation format, choose Rotation Vector [rad] before typing them."]
    if setup == "eye-in-hand":
        lines += ["# These values are relative to the TCP active while the robot poses were recorded:",
                  "# the flange only if that TCP was all zeros; otherwise enter pose_trans(old_tcp, this).",
                  f"# URScript (metres, radians): set_tcp({script_pose(pose)})"]
    else:
        lines += [f"# URScript (metres, radians): camera_pose = {script_pose(pose)}",
                  "# A point p_cam the camera sees is at pose_trans(camera_pose, p_cam) in Base."]
        if frame_is(parent, "base_link"):
            bl = UR_BASE2BASE_LINK @ arr
            lines += ["# The pendant always works in the controller's base: type the values above.",
                      "# For comparison only, the same camera pose in ROS base_link (Rz(180 deg) @ cam2base):"]
            lines += ["#   " + ln for ln in _pendant_block(ur_pendant_values(bl))]
            lines.append(f"#   base_link pose: {script_pose(ur_pose(bl))}")
    return "\n".join(lines) + "\n"


def _json_text(data: dict[str, Any]) -> str:
    rows = []
    for key, value in data.items():
        if key == "matrix":
            inner = ",\n".join("    " + json.dumps(row) for row in value)
            rows.append(f'  "matrix": [\n{inner}\n  ]')
        else:
            rows.append(f"  {json.dumps(key)}: {json.dumps(value)}")
    return "{\n" + ",\n".join(rows) + "\n}\n"


def json_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """JSON object of :func:`export_mapping` (plus ``source``, the result file, when given)."""
    data = export_mapping(setup, child2parent, parent, child)
    if source:
        data["source"] = source
    return _json_text(data)


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        raise TypeError(f"unexpected YAML value {value!r}")
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid YAML double-quoted scalar
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _yaml_num(value)
    if isinstance(value, list):
        return "[" + ", ".join(_yaml_scalar(v) for v in value) + "]"
    raise TypeError(f"unexpected YAML value {value!r}")


_YAML_COMMENTS = {"matrix": "4x4, maps child-frame points into the parent frame, metres",
                  "translation": "metres: the child's origin in the parent frame",
                  "quaternion_wxyz": "Hamilton, scalar first, w >= 0",
                  "quaternion_xyzw": "the same quaternion in ROS / scipy order",
                  "rotation_vector": "axis * angle, radians (UR rx, ry, rz)",
                  "rpy_deg": "roll, pitch, yaw in degrees, fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll)"}


def yaml_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """YAML of :func:`export_mapping` (plus ``source`` when given), with a comment per key."""
    data = export_mapping(setup, child2parent, parent, child)
    if source:
        data["source"] = source
    out = _comment(_header(setup, source, parent, child) + [f"NOTE: {n}" for n in data["notes"]])
    for key, value in data.items():
        note = f"  # {_YAML_COMMENTS[key]}" if key in _YAML_COMMENTS else ""
        if key == "matrix":
            out += f"{key}:{note}\n" + "".join(f"  - {_yaml_scalar(row)}\n" for row in value)
        else:
            out += f"{key}: {_yaml_scalar(value)}{note}\n"
    return out


def _cv_matrix(name: str, arr: Array) -> str:
    rows, cols = arr.shape
    data = ", ".join(float_text(v) for v in arr.ravel())
    return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]\n"


def opencv_text(setup: str, child2parent: ArrayLike, parent: str, child: str, source: str | None = None) -> str:
    """OpenCV FileStorage YAML with ``R_<name>`` (3x3) and ``t_<name>`` (3x1, metres).

    These are exactly what ``cv2.calibrateHandEye`` returns: ``R_cam2gripper,
    t_cam2gripper`` for eye-in-hand; for eye-to-hand (robot poses inverted before the
    call, as OpenCV's documentation says) ``R_cam2base, t_cam2base``. Read them with
    ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ).getNode("R_cam2gripper").mat()``.
    """
    arr = _checked(child2parent)
    name = TRANSFORM_NAMES[setup]
    notes = [f"NOTE: {n}" for n in frame_notes(setup, parent, child)]
    return ("%YAML:1.0\n---\n" + _comment(_header(setup, source, parent, child) + notes)
            + f"setup: {json.dumps(setup)}\n" + f"name: {json.dumps(name)}\n"
            + f"parent_frame: {json.dumps(parent)}\n" + f"child_frame: {json.dumps(child)}\n"
            + _cv_matrix(f"R_{name}", arr[:3, :3]) + _cv_matrix(f"t_{name}", arr[:3, 3:4]))


_RENDERERS: dict[str, Callable[[str, ArrayLike, str, str, str | None], str]] = {
    "ros2-static-tf": ros2_static_tf_text, "ros2-launch": ros2_launch_text, "urdf": urdf_text,
    "ur-pendant": ur_pendant_text, "json": json_text, "yaml": yaml_text, "opencv": opencv_text}


def export_transform(fmt: str, setup: str, transform: ArrayLike, parent: str | None = None, child: str | None = None,
                     source: str | None = None) -> Export:
    """Export a hand-eye answer in one format.

    Parameters
    ----------
    fmt : one of :data:`FORMATS`.
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    transform : (4, 4) the answer as handeye names it: ``cam2gripper`` (eye-in-hand) or
        ``cam2base`` (eye-to-hand), i.e. the pose of the camera (child) in the parent.
    parent, child : frame names; default :data:`DEFAULT_FRAMES` of the setup.
    source : where the result came from (a file name), for the header comment.

    Raises
    ------
    UsageError
        Unknown format or setup, unusable frame names, a transform that is not rigid or
        lies beyond the robot cell (:data:`handeye_cli.core.limits.MAX_TRANSLATION_M`).
    """
    if fmt not in _RENDERERS:
        raise UsageError(f"unknown export format {fmt!r}: choose one of {', '.join(FORMATS)}")
    p, c = frames_for(setup, parent, child)
    arr = _checked(transform)
    text = _RENDERERS[fmt](setup, arr, p, c, _clean_source(source))
    return Export(fmt, text, p, c, tuple(frame_notes(setup, p, c)))


def export_result(result: CalibrationResult, fmt: str, parent: str | None = None, child: str | None = None,
                  source: str | None = None) -> Export:
    """:func:`export_transform` of a result (solved, or read with :func:`~handeye_cli.io.result_file.load_result`)."""
    return export_transform(fmt, result.setup, np.asarray(result.transform, dtype=float), parent, child, source)


def export_file(result_file: str | os.PathLike[str], fmt: str | None, parent: str | None = None,
                child: str | None = None, output: str | os.PathLike[str] | None = None) -> Export:
    """``handeye export``: read a result file, export it, and write it to ``output`` if given.

    The result file is the input and ``output`` may not be it; the output is written
    atomically (an existing file is replaced whole or not at all).

    Raises
    ------
    UsageError
        Unknown or missing format, a missing result file, an output that cannot be written.
    ResultFileError
        The result file is not a handeye result.
    """
    from handeye_cli.io.atomic import atomic_write_text, refuse_overwriting_inputs
    from handeye_cli.io.result_file import load_result

    if fmt is None:
        raise UsageError(f"{option('fmt')} is required: one of {', '.join(FORMATS)}")
    if fmt not in FORMATS:
        raise UsageError(f"unknown format {fmt!r}: choose one of {', '.join(FORMATS)}")
    source = Path(result_file)
    if not source.exists():
        raise UsageError(f"{source} does not exist: give the result file written by handeye solve")
    out_path = None if output is None else Path(output)
    if out_path is not None and not out_path.parent.is_dir():
        raise UsageError(f"cannot write {out_path}: folder {out_path.parent} does not exist")
    refuse_overwriting_inputs([("-o", out_path)], [source])
    out = export_result(load_result(source), fmt, parent=parent, child=child, source=source.name)
    if out_path is not None:
        try:
            atomic_write_text(out_path, out.text)
        except OSError as err:
            raise UsageError(f"cannot write {out_path}: {err.strerror or err}: choose a writable file") from err
    return out
