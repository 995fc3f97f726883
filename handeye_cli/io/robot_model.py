"""Robot model files: a preset name, a URDF, a UR controller's calibration file, or ur_calibration's YAML.

:func:`load_robot_model` reads one ``spec``:

``ur3``, ``ur5``, ``ur10``, ``ur3e``, ``ur5e``, ``ur10e``, ``ur16e``
    A preset: Universal Robots' nominal DH (:data:`handeye_cli.core.kinematics.PRESETS`).
``PATH.urdf`` (or any file whose text starts with ``<``)
    The chain of a URDF from a base frame to a tool frame, both link names: by default
    ``base_link`` and ``tool0`` (``flange`` when there is no ``tool0``). Every joint on the
    way is ``fixed``, or ``revolute`` / ``continuous`` (a turning joint); there must be
    six turning joints, in the order of the joint columns (base first). The base frame need
    not be an ancestor of the tool frame: the joints from their common ancestor to the
    base frame must then be fixed (a UR URDF's ``base``, which hangs off ``base_link``
    turned by 180 degrees about z, is such a frame: ``base`` -> ``tool0`` is the
    controller's ``flange2base``, ``base_link`` -> ``tool0`` that turned by 180 degrees).
    A joint's ``origin`` (``xyz`` metres, ``rpy`` radians, ``R = Rz(yaw) Ry(pitch)
    Rx(roll)``) places its frame in its parent link's frame; the child link turns about
    ``axis`` (default ``1 0 0``) in that frame.
``PRESET:PATH`` (``ur5e:calibration.conf``)
    A UR controller's calibration file (``/root/.urcontrol/calibration.conf``) applied to
    that preset: the file holds only the deltas to the nominal DH of the arm's type, in
    its ``[mounting]`` section as ``key = [ v1, ..., v6 ]`` lines, ``#`` starting a
    comment::

        [mounting]
        delta_theta = [ ... ]   # added to the joint zero offsets (theta), radians
        delta_a = [ ... ]       # added to a, metres
        delta_d = [ ... ]       # added to d, metres
        delta_alpha = [ ... ]   # added to alpha, radians

    The controller computes its TCP pose with the nominal parameters plus these deltas
    (every delta is used). Other keys (``joint_checksum``, ``calibration_status``, ...)
    and other sections are ignored.
``PATH.yaml`` / ``PATH.yml`` (or any file with a top-level ``kinematics:`` key)
    The ``kinematics`` YAML of Universal Robots' ``ur_calibration`` (``my_robot_calibration.yaml``,
    the format of ``ur_description``'s ``config/<type>/default_kinematics.yaml``)::

        kinematics:
          shoulder:  {x: 0, y: 0, z: 0.1625, roll: 0, pitch: 0, yaw: 0}
          upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796327, pitch: 0, yaw: 0}
          ...        # forearm, wrist_1, wrist_2, wrist_3
          hash: calib_12345

    Entry ``k`` (:data:`UR_KINEMATICS_JOINTS`) is the origin of joint ``k`` (shoulder_pan
    ... wrist_3) in the frame of the link before it, the first in the controller's base
    frame (ur_description's ``base_link_inertia``, which is ``base``); every joint turns
    about its z axis; the flange (``tool0``) is wrist_3's frame. ``x, y, z`` are metres;
    ``roll, pitch, yaw`` radians, as ur_calibration writes them (Eigen's
    ``eulerAngles(0, 1, 2)``): ``R = Rx(roll) Ry(pitch) Rz(yaw)``, which is not URDF's
    ``Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`read_ur_kinematics_yaml`). The model has no
    DH parameters; its ``flange2base`` is the controller's (``base`` -> ``tool0``).

The files are untrusted: a file larger than its bound (:data:`MAX_URDF_BYTES`,
:data:`MAX_CALIBRATION_BYTES`, :data:`MAX_KINEMATICS_YAML_BYTES`) is refused before it is
parsed; a kinematics YAML is read by :mod:`handeye_cli.io.yamlio` (the safe loader, with
at most :data:`MAX_KINEMATICS_ALIAS_NODES` nodes added by aliases); a URDF is parsed by the
standard library's expat with document type declarations refused (no entities, so no
entity expansion bombs and no external entities); loops, mimic joints, prismatic or
floating joints, missing frames, a number of turning joints other than 6, and numbers
that are not finite or beyond a robot cell (:mod:`handeye_cli.core.limits`) are
refused. Every error is one :class:`~handeye_cli.core.errors.DataError` line naming the
file (and its line where there is one).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import field
from pathlib import Path
from xml.parsers import expat

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import DataError, UsageError, option
from handeye_cli.core.geometry import invert_transform, rotation_from_rpy, transform_from_rotation_translation
from handeye_cli.core.kinematics import (
    JOINT_COUNT,
    MAX_MODEL_ANGLE_RAD,
    PRESETS,
    DHParameters,
    JointChain,
    PerturbedArm,
    RobotModel,
    check_model,
)
from handeye_cli.core.limits import MAX_TRANSLATION_M, safe_norm
from handeye_cli.core.records import record
from handeye_cli.io.tables import shortened
from handeye_cli.io.yamlio import load_yaml_mapping, read_text_bounded

Array = NDArray[np.float64]

#: Largest URDF read, bytes: an expanded UR description is about 20 kB, one with many
#: links, sensors and Gazebo tags a few hundred kB.
MAX_URDF_BYTES = 16 * 2**20
#: Largest controller calibration file read, bytes (a real one is about 1 kB).
MAX_CALIBRATION_BYTES = 1 * 2**20
#: Most joints and links a URDF may declare (each), far beyond any robot cell's.
MAX_URDF_ELEMENTS = 10_000
#: Frames a URDF chain runs between by default: the base, then the tool frames tried in order.
DEFAULT_BASE_FRAME = "base_link"
DEFAULT_TOOL_FRAMES = ("tool0", "flange")
#: Largest ur_calibration kinematics YAML read, bytes (a real one is under 1 kB).
MAX_KINEMATICS_YAML_BYTES = 1 * 2**20
#: Most nodes YAML aliases may add to a kinematics YAML (ur_calibration writes none).
MAX_KINEMATICS_ALIAS_NODES = 1000
#: The entries of a kinematics YAML's ``kinematics`` mapping, base joint first, and the
#: ur_description joint each one is the origin of.
UR_KINEMATICS_JOINTS = (("shoulder", "shoulder_pan_joint"), ("upper_arm", "shoulder_lift_joint"),
                        ("forearm", "elbow_joint"), ("wrist_1", "wrist_1_joint"), ("wrist_2", "wrist_2_joint"),
                        ("wrist_3", "wrist_3_joint"))
#: The keys of one entry: the origin's position (metres), then its angles (radians).
UR_KINEMATICS_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
#: File name endings read as a kinematics YAML.
KINEMATICS_YAML_SUFFIXES = (".yaml", ".yml")
#: The ``[mounting]`` keys of a calibration file and the DH parameter each one adds to.
CALIBRATION_KEYS = ("delta_theta", "delta_a", "delta_d", "delta_alpha")
#: The largest calibration delta of an angle (theta, alpha), radians: half a turn.
MAX_CALIBRATION_ANGLE_RAD = math.pi
#: Joint types of a URDF that turn, and those that are rigid.
TURNING_JOINTS = ("revolute", "continuous")
FIXED_JOINTS = ("fixed",)
URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def preset_names() -> str:
    """The preset names, for messages: ``ur3, ur5, ...``."""
    return ", ".join(PRESETS)


def load_robot_model(spec: str | os.PathLike[str], *, base_frame: str | None = None,
                     tool_frame: str | None = None) -> RobotModel:
    """The robot model ``spec`` names: a preset, a URDF, ``PRESET:calibration.conf`` or a kinematics YAML.

    See the module docstring for each.

    Parameters
    ----------
    spec : a preset name (``ur5e``, any case), a URDF path, a preset and a controller
        calibration file joined by ``:``, or the path of ur_calibration's kinematics YAML.
    base_frame, tool_frame : the URDF links the chain runs between (URDF only); default
        :data:`DEFAULT_BASE_FRAME` and the first of :data:`DEFAULT_TOOL_FRAMES` present.

    Returns
    -------
    RobotModel
        Its ``flange2base`` is the pose of ``tool_frame`` in ``base_frame`` for a URDF; the
        controller's flange in its base frame for a preset, a calibration file or a
        kinematics YAML. The TCP offset is the identity.

    Raises
    ------
    DataError
        A file that is missing, too large, malformed or describes no 6-joint arm of a
        robot cell; a name that is neither a preset nor a file.
    UsageError
        Frames given with a preset, a calibration file or a kinematics YAML.
    """
    text = os.fspath(spec)
    name = text.strip().lower()
    preset, _, rest = text.partition(":")
    path = Path(text)
    is_preset = name in PRESETS or bool(rest and preset.strip().lower() in PRESETS)
    is_kinematics = not is_preset and path.exists() and _is_kinematics_yaml(path)
    if is_preset or is_kinematics:
        if base_frame is not None or tool_frame is not None:
            raise UsageError(f"{option('base_frame')} and {option('tool_frame')} name links of a URDF; "
                             f"robot model {text!r} is not one")
        if is_kinematics:
            return read_ur_kinematics_yaml(path)
        if name in PRESETS:
            return PRESETS[name]
        return read_calibration_file(Path(rest), preset.strip().lower())
    if not path.exists():
        raise DataError(f"robot model {shortened(text, 200)!r} is neither a preset ({preset_names()}) nor a file")
    if path.suffix.lower() == ".conf":
        raise DataError(f"{path}: a UR calibration file holds only the deltas to the nominal DH of the arm's type: "
                        f"name the type before it, e.g. 'ur5e:{path}' (types: {preset_names()})")
    return read_urdf(path, base_frame=base_frame, tool_frame=tool_frame)


# ----------------------------------------------------------------- calibration.conf

_SECTION = re.compile(r"\[\s*([^\]]*?)\s*\]")
_KEY_VALUE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*)")


def read_calibration_file(path: Path, preset: str) -> RobotModel:
    """The preset ``preset`` with the DH deltas of a UR controller's ``calibration.conf`` added.

    Raises
    ------
    DataError
        Missing or too large file, no ``[mounting]`` section, a delta missing, given twice,
        not 6 finite numbers, or beyond its bound; an arm that then leaves the cell.
    """
    text = read_text_bounded(path, "UR calibration", DataError, MAX_CALIBRATION_BYTES)
    deltas = _mounting_deltas(text, path)
    nominal = PRESETS[preset]
    assert nominal.dh is not None  # every preset is a DH arm
    try:
        dh = nominal.dh.with_deltas(delta_theta_rad=deltas["delta_theta"], delta_a_m=deltas["delta_a"],
                                    delta_d_m=deltas["delta_d"], delta_alpha_rad=deltas["delta_alpha"])
        return check_model(nominal.with_dh(dh, name=f"{nominal.name.split()[0]} calibrated by {path.name}"))
    except ValueError as err:
        raise DataError(f"{path}: with these deltas the {preset} is no arm of a robot cell: {err}") from err


def _mounting_deltas(text: str, path: Path) -> dict[str, Array]:
    section: str | None = None
    found: dict[str, tuple[int, Array]] = {}
    seen_mounting = False
    for line_no, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        header = _SECTION.fullmatch(line)
        if header is not None:
            section = header.group(1).lower()
            seen_mounting = seen_mounting or section == "mounting"
            continue
        pair = _KEY_VALUE.fullmatch(line)
        if pair is None:
            raise DataError(f"{path}:{line_no}: expected '[section]' or 'key = value', got {shortened(line)!r}")
        key = pair.group(1).lower()
        if section != "mounting" or key not in CALIBRATION_KEYS:
            continue
        if key in found:
            raise DataError(f"{path}:{line_no}: {key} is given twice (also line {found[key][0]})")
        found[key] = (line_no, _delta_list(pair.group(2), key, path, line_no))
    if not seen_mounting:
        raise DataError(f"{path}: no [mounting] section: not a UR controller calibration file (calibration.conf)")
    missing = [k for k in CALIBRATION_KEYS if k not in found]
    if missing:
        raise DataError(f"{path}: the [mounting] section has no {', '.join(missing)}; a UR calibration file holds "
                        f"{', '.join(CALIBRATION_KEYS)}")
    return {key: values for key, (_, values) in found.items()}


def _delta_list(text: str, key: str, path: Path, line_no: int) -> Array:
    value = text.strip()
    if not (value.startswith("[") and value.endswith("]")):
        raise DataError(f"{path}:{line_no}: {key} must be a list [ v1, ..., v6 ], got {shortened(value)!r}")
    items = [item.strip() for item in value[1:-1].split(",")]
    if len(items) != JOINT_COUNT:
        raise DataError(f"{path}:{line_no}: {key} holds {len(items)} values, expected {JOINT_COUNT} (one per joint)")
    angle = key in ("delta_theta", "delta_alpha")
    bound = MAX_CALIBRATION_ANGLE_RAD if angle else None
    out = np.empty(JOINT_COUNT)
    for k, item in enumerate(items):
        try:
            v = float(item)
        except ValueError:
            raise DataError(f"{path}:{line_no}: {key}[{k}]: {shortened(item)!r} is not a number") from None
        if not math.isfinite(v) or (bound is not None and abs(v) > bound):
            limit = f"within +-{bound:.4g} rad" if bound is not None else "finite"
            raise DataError(f"{path}:{line_no}: {key}[{k}] is {shortened(item)}; a calibration delta is {limit}")
        out[k] = v
    return out


# ------------------------------------------------- ur_calibration's kinematics YAML

_KINEMATICS_KEY = re.compile(r"^kinematics\s*:", re.MULTILINE)


def _is_kinematics_yaml(path: Path) -> bool:
    """Whether ``path`` is read as a kinematics YAML: by its name, or a top-level ``kinematics:`` key.

    A file that is not a regular file, too large or not UTF-8 is left to the URDF reader,
    which refuses it in its own words.
    """
    if path.suffix.lower() in KINEMATICS_YAML_SUFFIXES:
        return True
    try:
        text = read_text_bounded(path, "robot model", DataError, MAX_KINEMATICS_YAML_BYTES)
    except DataError:
        return False
    return not text.lstrip().startswith("<") and _KINEMATICS_KEY.search(text) is not None


def read_ur_kinematics_yaml(path: Path) -> RobotModel:
    """The arm of ur_calibration's ``kinematics`` YAML (module docstring), ``base`` -> ``tool0``.

    Joint ``k``'s origin is ``Trans(x, y, z) Rx(roll) Ry(pitch) Rz(yaw)`` of entry ``k``
    (:data:`UR_KINEMATICS_JOINTS`): ur_calibration writes each entry from the matrix
    ``Rx(alpha_{k-1}) Tx(a_{k-1}) Rz(theta_k) Tz(d_k)`` of the controller's calibrated DH
    with Eigen's ``eulerAngles(0, 1, 2)``, whose angles compose in that order. The joints
    turn about z; the flange is the last joint's frame (``Tx(a_6) Rx(alpha_6)``, zero on a
    UR, is not in the file). ``hash`` is ignored.

    Returns
    -------
    RobotModel
        ``flange2base`` is the pose of the flange (``tool0``) in the controller's base
        frame (``base``), metres; no DH parameters.

    Raises
    ------
    DataError
        Missing or too large file, not YAML, aliases that expand too far, no
        ``kinematics`` mapping, a joint entry missing, an unknown key, a value that is not
        a finite number, a position more than :data:`MAX_TRANSLATION_M` from the link
        before, an angle beyond :data:`MAX_MODEL_ANGLE_RAD`, an arm that leaves the cell.
    """
    data = load_yaml_mapping(path, "UR kinematics", DataError, max_bytes=MAX_KINEMATICS_YAML_BYTES,
                             max_alias_nodes=MAX_KINEMATICS_ALIAS_NODES)
    entries = data.get("kinematics")
    if not isinstance(entries, dict):
        raise DataError(f"{path}: no 'kinematics' mapping of joint origins: not a ur_calibration kinematics file "
                        f"(its keys: {', '.join(shortened(str(k)) for k in list(data)[:12]) or 'none'})")
    known = {name for name, _ in UR_KINEMATICS_JOINTS} | {"hash"}
    unknown = sorted(str(k) for k in entries if k not in known)
    if unknown:
        raise DataError(f"{path}: kinematics has no entry {shortened(unknown[0])!r}: its entries are "
                        f"{', '.join(name for name, _ in UR_KINEMATICS_JOINTS)} (and hash)")
    origins = [_kinematics_origin(entries.get(name), name, path) for name, _ in UR_KINEMATICS_JOINTS]
    try:
        chain = JointChain(np.array(origins), np.tile([0.0, 0.0, 1.0], (JOINT_COUNT, 1)), np.eye(4),
                           joint_names=tuple(joint for _, joint in UR_KINEMATICS_JOINTS))
        return check_model(RobotModel(f"{path.name}: base -> tool0", chain))
    except ValueError as err:
        raise DataError(f"{path}: these joint origins are no arm of a robot cell: {err}") from err


def _kinematics_origin(entry: object, name: str, path: Path) -> Array:
    """(4, 4) joint origin of one ``kinematics`` entry, checked (:func:`read_ur_kinematics_yaml`)."""
    keys = ", ".join(UR_KINEMATICS_KEYS)
    if entry is None:
        raise DataError(f"{path}: kinematics has no {name!r} entry; a ur_calibration file gives "
                        f"{', '.join(n for n, _ in UR_KINEMATICS_JOINTS)}")
    if not isinstance(entry, dict):
        raise DataError(f"{path}: kinematics.{name} must be a mapping of {keys}")
    unknown = sorted(str(k) for k in entry if k not in UR_KINEMATICS_KEYS)
    missing = [k for k in UR_KINEMATICS_KEYS if k not in entry]
    if unknown or missing:
        problem = f"has no key {shortened(unknown[0])!r}" if unknown else f"lacks {', '.join(missing)}"
        raise DataError(f"{path}: kinematics.{name} {problem}: an entry holds {keys}")
    values = []
    for key in UR_KINEMATICS_KEYS:
        value = entry[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise DataError(f"{path}: kinematics.{name}.{key} is {shortened(str(value))!r}, not a finite number")
        values.append(float(value))
    xyz_m, rpy_rad = np.array(values[:3]), np.array(values[3:])
    problem = _origin_bounds_problem(xyz_m, rpy_rad, "x, y, z", "roll, pitch, yaw")
    if problem is not None:
        raise DataError(f"{path}: kinematics.{name}: {problem}")
    # Rx(roll) Ry(pitch) Rz(yaw) is the transpose of URDF's rpy of the negated angles, Rz(-yaw) Ry(-pitch) Rx(-roll).
    return transform_from_rotation_translation(rotation_from_rpy(-rpy_rad).T, xyz_m)


# ------------------------------------------------------- a twin's true kinematics

#: The keys of a perturbed arm's block (:func:`perturbed_arm_block`) holding its DH deltas,
#: in the order of :meth:`DHParameters.as_vector`, and whether each is an angle.
DELTA_KEYS = (("delta_theta_rad", True), ("delta_d_m", False), ("delta_a_m", False), ("delta_alpha_rad", True))
#: The largest DH delta of a length a twin's block may hold, metres: a real arm's errors
#: are below a millimetre, a factory calibration's (not linearised) a few.
MAX_TWIN_DELTA_M = 0.05


def perturbed_arm_block(arm: PerturbedArm) -> dict[str, object]:
    """The mapping of a rig's ``robot_model_true`` (and a simulated session's ground truth).

    ``preset``: the nominal model the controller reports with; ``delta_theta_rad``,
    ``delta_d_m``, ``delta_a_m``, ``delta_alpha_rad``: six numbers each, the true DH minus
    the nominal (radians, metres), written exactly.
    """
    values = arm.delta.as_vector().reshape(4, JOINT_COUNT)
    block: dict[str, object] = {"preset": arm.preset}
    block.update({key: [float(v) for v in row] for (key, _), row in zip(DELTA_KEYS, values)})
    return block


def perturbed_arm_from_block(value: object, where: str) -> PerturbedArm:
    """The arm of a ``robot_model_true`` mapping (:func:`perturbed_arm_block`); a missing delta is zero.

    Raises
    ------
    DataError
        Not a mapping, an unknown key, a preset that is not one, a delta that is not six
        finite numbers or beyond its bound (:data:`MAX_CALIBRATION_ANGLE_RAD`,
        :data:`MAX_TWIN_DELTA_M`), naming ``where`` and the key.
    """
    if not isinstance(value, dict):
        raise DataError(f"{where}: robot_model_true must be a mapping of a preset and its DH deltas "
                        f"({', '.join(k for k, _ in DELTA_KEYS)})")
    known = {"preset", *(k for k, _ in DELTA_KEYS)}
    unknown = sorted(str(k) for k in value if k not in known)
    if unknown:
        raise DataError(f"{where}: robot_model_true has no key {shortened(unknown[0])!r}: "
                        f"its keys are {', '.join(sorted(known))}")
    preset = value.get("preset")
    if not isinstance(preset, str) or preset.strip().lower() not in PRESETS:
        raise DataError(f"{where}: robot_model_true.preset must be a preset ({preset_names()}), "
                        f"got {shortened(str(preset))!r}")
    rows = []
    for key, angle in DELTA_KEYS:
        items = value.get(key, [0.0] * JOINT_COUNT)
        if not isinstance(items, list) or len(items) != JOINT_COUNT:
            raise DataError(f"{where}: robot_model_true.{key} must be a list of {JOINT_COUNT} numbers (one per joint)")
        bound, unit = (MAX_CALIBRATION_ANGLE_RAD, "rad") if angle else (MAX_TWIN_DELTA_M, "m")
        for k, item in enumerate(items):
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not (
                    math.isfinite(item) and abs(item) <= bound):
                raise DataError(f"{where}: robot_model_true.{key}[{k}] is {shortened(str(item))}; "
                                f"a delta is a number within +-{bound:.4g} {unit}")
        rows.append([float(v) for v in items])
    return PerturbedArm(preset.strip().lower(), DHParameters.from_vector(np.concatenate(rows)))


# ----------------------------------------------------------------------------- URDF


class _Refused(Exception):
    """A URDF construct handeye refuses, raised inside an expat handler: its line and what is wrong."""

    def __init__(self, line: int, message: str) -> None:
        super().__init__(f"{line}: {message}")


@record(frozen=False)
class _Joint:
    name: str
    kind: str
    line: int
    parent: str | None = None
    child: str | None = None
    xyz: tuple[str, int] | None = None
    rpy: tuple[str, int] | None = None
    axis: tuple[str, int] | None = None
    mimic: str | None = None


@record(frozen=False)
class _Robot:
    links: dict[str, int] = field(default_factory=dict)  # name -> line
    joints: list[_Joint] = field(default_factory=list)
    name: str = ""


class _UrdfCollector:
    """expat handlers that keep the ``<link>`` and ``<joint>`` elements of ``<robot>`` and refuse DTDs."""

    def __init__(self, parser: expat.XMLParserType) -> None:
        self.parser = parser
        self.robot = _Robot()
        self.stack: list[str] = []
        self.joint: _Joint | None = None

    def start(self, tag: str, attrs: dict[str, str]) -> None:
        line = self.parser.CurrentLineNumber
        depth = len(self.stack)
        self.stack.append(tag)
        if tag.startswith("xacro:"):
            raise _Refused(line, f"<{tag}> is xacro, not URDF: expand it first (xacro FILE > robot.urdf)")
        if depth == 0:
            if tag != "robot":
                raise _Refused(line, f"the root element is <{shortened(tag)}>, not <robot>: not a URDF")
            self.robot.name = attrs.get("name", "")
            return
        if depth == 1 and tag in ("link", "joint"):
            if len(self.robot.links) + len(self.robot.joints) >= 2 * MAX_URDF_ELEMENTS:
                raise _Refused(line, f"more than {MAX_URDF_ELEMENTS} links or joints, more than any robot has")
            name = attrs.get("name")
            if not name:
                raise _Refused(line, f"a <{tag}> without a name")
            if tag == "link":
                if name in self.robot.links:
                    raise _Refused(line, f"link {shortened(name)!r} is declared twice "
                                   f"(also line {self.robot.links[name]})")
                self.robot.links[name] = line
            else:
                self.joint = _Joint(name, attrs.get("type", ""), line)
                self.robot.joints.append(self.joint)
            return
        if depth == 2 and self.joint is not None and self.stack[1] == "joint":
            if tag in ("parent", "child"):
                setattr(self.joint, tag, attrs.get("link"))
            elif tag == "origin":
                self.joint.xyz = (attrs.get("xyz", "0 0 0"), line)
                self.joint.rpy = (attrs.get("rpy", "0 0 0"), line)
            elif tag == "axis":
                self.joint.axis = (attrs.get("xyz", "1 0 0"), line)
            elif tag == "mimic":
                self.joint.mimic = attrs.get("joint", "?")

    def end(self, tag: str) -> None:
        self.stack.pop()
        if len(self.stack) == 1 and tag == "joint":
            self.joint = None

    def doctype(self, name: str, *args: object) -> None:
        raise _Refused(self.parser.CurrentLineNumber, "a document type declaration (<!DOCTYPE>): "
                       "a URDF has none, and handeye reads no entity declarations")

    def entity(self, *args: object) -> None:
        raise _Refused(self.parser.CurrentLineNumber, "an entity declaration: handeye reads none")

    def external(self, *args: object) -> int:
        raise _Refused(self.parser.CurrentLineNumber, "a reference to an external entity: handeye reads none")


def _parse_urdf(text: str, where: str) -> _Robot:
    parser = expat.ParserCreate()
    collector = _UrdfCollector(parser)
    parser.StartElementHandler = collector.start
    parser.EndElementHandler = collector.end
    parser.StartDoctypeDeclHandler = collector.doctype
    parser.EntityDeclHandler = collector.entity
    parser.UnparsedEntityDeclHandler = collector.entity
    parser.ExternalEntityRefHandler = collector.external
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    try:
        parser.Parse(text, True)
    except _Refused as err:
        raise DataError(f"{where}:{err}") from None
    except expat.ExpatError as err:
        raise DataError(f"{where}:{err.lineno}: not valid XML ({expat.errors.messages[err.code]})") from None
    if not collector.robot.name and not collector.robot.links:
        raise DataError(f"{where}: a <robot> without links: not a URDF")
    return collector.robot


def _numbers(value: tuple[str, int] | None, default: tuple[float, float, float], what: str, joint: _Joint,
             where: str) -> Array:
    if value is None:
        return np.array(default)
    text, line = value
    items = text.split()
    try:
        out = np.array([float(v) for v in items])
    except ValueError:
        raise DataError(f"{where}:{line}: joint {joint.name!r}: {what} {shortened(text)!r} is not 3 numbers") from None
    if out.shape != (3,):
        raise DataError(f"{where}:{line}: joint {joint.name!r}: {what} holds {len(items)} numbers, expected 3")
    if not np.all(np.isfinite(out)):
        raise DataError(f"{where}:{line}: joint {joint.name!r}: {what} {shortened(text)!r} is not finite")
    return out


def _joint_origin(joint: _Joint, where: str) -> Array:
    xyz = _numbers(joint.xyz, (0.0, 0.0, 0.0), "origin xyz", joint, where)
    rpy = _numbers(joint.rpy, (0.0, 0.0, 0.0), "origin rpy", joint, where)
    line = joint.xyz[1] if joint.xyz is not None else joint.line
    problem = _origin_bounds_problem(xyz, rpy, "origin xyz", f"origin rpy {joint.rpy[0] if joint.rpy else ''!r}")
    if problem is not None:
        raise DataError(f"{where}:{line}: joint {joint.name!r}: {problem}")
    return transform_from_rotation_translation(rotation_from_rpy(rpy), xyz)


def _origin_bounds_problem(xyz_m: Array, angles_rad: Array, position: str, angles: str) -> str | None:
    """What is beyond a robot cell in a joint origin (``position`` and ``angles`` name its parts), or None.

    ``xyz_m`` (3,) must lie within :data:`MAX_TRANSLATION_M` of the parent link, every
    angle of ``angles_rad`` (3,) within :data:`MAX_MODEL_ANGLE_RAD`.
    """
    length = safe_norm(xyz_m)
    if length > MAX_TRANSLATION_M:
        return (f"{position} is {length:.6g} m from its parent link, beyond {MAX_TRANSLATION_M:g} m "
                "(millimetres written as metres?)")
    if np.max(np.abs(angles_rad)) > MAX_MODEL_ANGLE_RAD:
        return f"{angles} beyond +-{MAX_MODEL_ANGLE_RAD:.4g} rad (degrees written as radians?)"
    return None


def _path_to_root(frame: str, parents: dict[str, _Joint], where: str) -> list[_Joint]:
    """The joints from the root link down to ``frame`` (root first)."""
    path: list[_Joint] = []
    seen = {frame}
    link = frame
    while link in parents:
        joint = parents[link]
        path.append(joint)
        assert joint.parent is not None  # checked when ``parents`` was built
        link = joint.parent
        if link in seen:
            names = " -> ".join(j.name for j in reversed(path))
            raise DataError(f"{where}: the joints {shortened(names, 200)} form a loop (link {link!r} is its own "
                            "ancestor): a URDF is a tree")
        seen.add(link)
    return path[::-1]


def read_urdf(path: Path, *, base_frame: str | None = None, tool_frame: str | None = None) -> RobotModel:
    """The chain of the URDF file ``path`` from ``base_frame`` to ``tool_frame`` (:func:`robot_model_from_urdf`)."""
    text = read_text_bounded(path, "URDF", DataError, MAX_URDF_BYTES)
    return robot_model_from_urdf(text, str(path), base_frame=base_frame, tool_frame=tool_frame)


def robot_model_from_urdf(text: str, where: str, *, base_frame: str | None = None,
                          tool_frame: str | None = None) -> RobotModel:
    """The chain of a URDF document (a file's text, or a ROS ``robot_description``) between two links.

    Parameters
    ----------
    text : the URDF (XML) text.
    where : the file or topic it came from, for messages.
    base_frame, tool_frame : link names (defaults: module docstring).

    Returns
    -------
    RobotModel
        ``flange2base`` is the pose of ``tool_frame`` in ``base_frame``; no DH parameters.

    Raises
    ------
    DataError
        Not a URDF, a DTD, a link missing, a loop, a mimic, prismatic, floating or planar
        joint on the chain, not 6 turning joints, numbers not finite or beyond a cell.
    """
    if len(text) > MAX_URDF_BYTES:
        raise DataError(f"{where}: the URDF is larger than {MAX_URDF_BYTES // 2**20} MB, the most handeye reads")
    robot = _parse_urdf(text, where)
    base = DEFAULT_BASE_FRAME if base_frame is None else base_frame
    if tool_frame is None:
        tool = next((f for f in DEFAULT_TOOL_FRAMES if f in robot.links), DEFAULT_TOOL_FRAMES[0])
    else:
        tool = tool_frame
    for role, frame in (("base", base), ("tool", tool)):
        if frame not in robot.links:
            some = ", ".join(list(robot.links)[:12]) + (", ..." if len(robot.links) > 12 else "")
            raise DataError(f"{where}: no link {shortened(frame)!r} for the {role} frame; its links: {some or 'none'}")
    parents: dict[str, _Joint] = {}
    for joint in robot.joints:
        if joint.parent is None or joint.child is None:
            raise DataError(f"{where}:{joint.line}: joint {joint.name!r} lacks its <parent link=...> or "
                            "<child link=...>")
        if joint.child in parents:
            raise DataError(f"{where}:{joint.line}: link {joint.child!r} is the child of joints "
                            f"{parents[joint.child].name!r} and {joint.name!r}: a loop (a URDF is a tree)")
        parents[joint.child] = joint
    tool_path = _path_to_root(tool, parents, where)
    base_path = _path_to_root(base, parents, where)
    tool_root = tool_path[0].parent if tool_path else tool
    base_root = base_path[0].parent if base_path else base
    if tool_root != base_root:
        raise DataError(f"{where}: links {base!r} and {tool!r} are in different trees: no chain joins them")
    common = 0
    while common < min(len(tool_path), len(base_path)) and tool_path[common] is base_path[common]:
        common += 1
    down = tool_path[common:]
    up = base_path[common:]
    if not down and not up and base == tool:
        raise DataError(f"{where}: the base and tool frames are the same link {base!r}")
    for joint in up:
        if joint.kind not in FIXED_JOINTS:
            raise DataError(f"{where}:{joint.line}: joint {joint.name!r} ({joint.kind}) lies between the base "
                            f"frame {base!r} and the arm: the base frame must be fixed to the robot's base")
    base2ancestor = np.eye(4)
    for joint in up:
        base2ancestor = base2ancestor @ _joint_origin(joint, where)
    return _chain_model(down, invert_transform(base2ancestor), base, tool, where)


def _chain_model(joints: list[_Joint], start: Array, base: str, tool: str, where: str) -> RobotModel:
    origins: list[Array] = []
    axes: list[Array] = []
    names: list[str] = []
    pending = start  # the fixed transform since the last turning joint
    for joint in joints:
        if joint.mimic is not None:
            raise DataError(f"{where}:{joint.line}: joint {joint.name!r} mimics joint {joint.mimic!r}: mimic "
                            "joints are not supported (every joint of the chain must have its own angle)")
        if joint.kind not in URDF_JOINT_TYPES:
            raise DataError(f"{where}:{joint.line}: joint {joint.name!r} has type {shortened(joint.kind)!r}, "
                            f"not one of {', '.join(URDF_JOINT_TYPES)}")
        origin = _joint_origin(joint, where)
        if joint.kind in FIXED_JOINTS:
            pending = pending @ origin
            continue
        if joint.kind not in TURNING_JOINTS:
            raise DataError(f"{where}:{joint.line}: joint {joint.name!r} is {joint.kind}: handeye models arms of "
                            "turning (revolute or continuous) joints only")
        axis = _numbers(joint.axis, (1.0, 0.0, 0.0), "axis", joint, where)
        if safe_norm(axis) < 1e-9:
            raise DataError(f"{where}:{joint.axis[1] if joint.axis else joint.line}: joint {joint.name!r}: "
                            "its axis is zero")
        origins.append(pending @ origin)
        axes.append(axis)
        names.append(joint.name)
        pending = np.eye(4)
    if len(origins) != JOINT_COUNT:
        listed = ", ".join(names) or "none"
        raise DataError(f"{where}: the chain from {base!r} to {tool!r} has {len(origins)} turning joints ({listed}); "
                        f"handeye reads arms of {JOINT_COUNT}")
    try:
        chain = JointChain(np.array(origins), np.array(axes), pending, joint_names=tuple(names))
        return check_model(RobotModel(f"{Path(where).name}: {base} -> {tool}", chain))
    except ValueError as err:
        raise DataError(f"{where}: the chain from {base!r} to {tool!r} is no arm of a robot cell: {err}") from err


__all__ = [
    "CALIBRATION_KEYS",
    "DEFAULT_BASE_FRAME",
    "DEFAULT_TOOL_FRAMES",
    "DELTA_KEYS",
    "KINEMATICS_YAML_SUFFIXES",
    "MAX_CALIBRATION_BYTES",
    "MAX_KINEMATICS_ALIAS_NODES",
    "MAX_KINEMATICS_YAML_BYTES",
    "MAX_TWIN_DELTA_M",
    "MAX_URDF_BYTES",
    "UR_KINEMATICS_JOINTS",
    "UR_KINEMATICS_KEYS",
    "load_robot_model",
    "perturbed_arm_block",
    "perturbed_arm_from_block",
    "read_calibration_file",
    "read_ur_kinematics_yaml",
    "read_urdf",
    "robot_model_from_urdf",
]
