"""Robot pose tables: the per-image CSV and plain pose logs of other robots.

A pose table is a text file with a header row, read by :mod:`handeye_cli.io.tables`
(fields separated by commas, semicolons, tabs or whitespace; blank and ``#`` lines
skipped); columns are found by **name**, never by position, in any order, and other
columns are ignored. Every pose is ``gripper2base`` (base -> TCP), the pose of the tool
in the robot base frame as the robot reports it.

Translation columns: ``x, y, z`` (or ``tx, ty, tz`` with a matrix), metres, or
millimetres with ``pose_units="mm"``.

Rotation, one of (found by column names):

``rx, ry, rz``
    UR rotation vector (axis times angle), radians (``angle_units="deg"``: degrees).
``qw, qx, qy, qz``
    Hamilton quaternion; the component of each column is in its name, so ``qx,qy,qz,qw``
    and ``qw,qx,qy,qz`` files read the same. It must have unit norm (within 1 %).
``r11 .. r33`` with ``tx, ty, tz`` (or ``x, y, z``), or ``m00 .. m22`` with ``m03, m13, m23``
    The rotation matrix row by row (``r12`` = row 1, column 2) and the translation.
Euler angles, only with an explicit ``euler`` sequence
    In scipy's notation: **lower case = extrinsic** (rotations about the fixed base axes,
    ``"xyz"``: first about x, then the fixed y, then the fixed z, ``R = Rz(c) Ry(b) Rx(a)``;
    this is ROS/URDF roll-pitch-yaw), **upper case = intrinsic** (about the moving axes,
    ``"ZYX"``: first about z, then the new y, then the newest x, ``R = Rz(a) Ry(b) Rx(c)``;
    KUKA's A, B, C). Angle columns: ``rx, ry, rz`` or ``roll, pitch, yaw`` (the angle about
    x, y, z; for sequences that use each axis once), ``a, b, c`` (KUKA: A about z, B about
    y, C about x), or ``e1, e2, e3`` (the first, second, third angle of the sequence, for
    any sequence including proper Euler angles such as ``"ZYZ"``).

Optional columns: ``image`` (the image file each row belongs to) and a time column
(``timestamp``, ``time``, ``time_s``, ``stamp`` or ``t``: seconds, or ISO 8601 date-times
converted to Unix seconds, UTC when no zone is given). A table with a time column and no
image column is a pose log matched to images by time (see :mod:`handeye_cli.core.timesync`).

Plausibility: positions beyond 20 m are refused as millimetres read as metres (a 400 m
reach), positions all within 5 mm of the base as metres read as millimetres, rotation
vectors or Euler angles beyond 4 pi as degrees read as radians (between 2 pi and 4 pi:
refused as angles wound past a full turn).

Bounds (the file is untrusted; it is read line by line, so a bad row fails at once
and memory grows with the rows kept, 8 bytes a value): lines of at most
:data:`handeye_cli.io.tables.MAX_LINE_CHARS` characters, at most
:data:`MAX_IMAGE_ROWS` rows in a per-image table (one row per image) and
:data:`MAX_LOG_ROWS` in a pose log with a time column, image names of at most
:data:`MAX_NAME_CHARS` characters.
"""

from __future__ import annotations

import csv
import io
import math
import os
from array import array
from collections.abc import Sequence
from dataclasses import field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import PoseFileError, UsageError, option
from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, rotation_from_quaternion_wxyz, rotation_from_rotvec
from handeye_cli.core.limits import MAX_TRANSLATION_M, safe_norms
from handeye_cli.core.records import record
from handeye_cli.io.tables import field_value, header_index, iter_text_rows, open_table, shortened
from handeye_cli.io.timestamps import parse_time_value

POSE_COLUMNS = ("x", "y", "z", "rx", "ry", "rz")
IMAGE_COLUMNS = ("image", "image_name", "filename", "file")
TIME_COLUMNS = ("timestamp", "time", "time_s", "stamp", "t")
#: The columns :func:`format_robot_csv` writes: the image file name, then the TCP pose gripper2base.
ROBOT_CSV_COLUMNS = ("image", *POSE_COLUMNS)
#: The columns ``handeye capture`` adds: the RTDE ``timestamp`` of the pose (seconds since the
#: controller started) and the host's Unix time when the image was read (seconds).
CAPTURE_TIME_COLUMNS = ("controller_time", "host_time")
#: The joint angles ``handeye capture`` records with every sample (RTDE ``actual_q``, radians,
#: base to wrist 3), after the times. Sessions captured before they were recorded lack them.
CAPTURE_JOINT_COLUMNS = ("q_base_rad", "q_shoulder_rad", "q_elbow_rad", "q_wrist1_rad", "q_wrist2_rad", "q_wrist3_rad")
CAPTURE_CSV_COLUMNS = (*ROBOT_CSV_COLUMNS, *CAPTURE_TIME_COLUMNS, *CAPTURE_JOINT_COLUMNS)
#: The header of sessions captured before the joint angles were recorded (still resumed).
CAPTURE_CSV_COLUMNS_WITHOUT_JOINTS = (*ROBOT_CSV_COLUMNS, *CAPTURE_TIME_COLUMNS)
POSE_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
ROTATION_FORMATS = ("rotation-vector", "quaternion", "matrix", "euler")

MAX_REACH_M = MAX_TRANSLATION_M  # beyond this a position is millimetres read as metres
MIN_REACH_M = 0.005  # every position this close to the base: metres read as millimetres

#: Most rows of a per-image table: one row per image, beyond any session (100 000 images).
MAX_IMAGE_ROWS = 100_000
#: Most rows of a pose log or recording matched by time (67 minutes at 500 Hz, 4.4 hours
#: at 125 Hz; about 300 bytes of memory a row once read).
MAX_LOG_ROWS = 2_000_000
#: Longest image file name in a pose file (file systems allow 255 bytes).
MAX_NAME_CHARS = 1024

_AXIS_COLUMN_SETS = (("rx", "ry", "rz"), ("roll", "pitch", "yaw"))  # angle about x, y, z
_KUKA_COLUMNS = {"z": "a", "y": "b", "x": "c"}
_SEQUENCE_COLUMNS = ("e1", "e2", "e3")
_MATRIX_R = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
_MATRIX_M = tuple(f"m{i}{j}" for i in range(3) for j in range(3))


@record
class RobotPoses:
    """Robot poses read from a file.

    Attributes
    ----------
    gripper2base : (N, 4, 4) pose of the gripper (UR TCP) in the robot base frame, metres.
    image_names : N image file names, or None when the file has no ``image`` column.
    source : the file they came from.
    lines : (N,) line number of each pose in the file, for messages.
    pose_vectors : (N, 6) the numbers as written ``x, y, z, rx, ry, rz`` (metres, radians)
        when the file holds rotation vectors, else None; the solve's convention check
        re-reads them (a canonical rotation vector cannot be re-read as Euler angles).
    """

    gripper2base: NDArray[np.float64]
    image_names: list[str] | None
    source: str
    lines: list[int]
    pose_vectors: NDArray[np.float64] | None = None


@record
class PoseTable:
    """Everything :func:`read_pose_table` found in a plain pose table.

    Attributes
    ----------
    gripper2base : (N, 4, 4) TCP pose in the robot base frame, metres.
    image_names : N image file names (``image`` column), or None.
    times_s : (N,) the time column in seconds (ISO 8601 converted to Unix seconds), or None.
    source : the file.
    lines : N line numbers (1-based) of the rows, for messages.
    rotation_format : one of :data:`ROTATION_FORMATS`.
    columns : the header names used, e.g. ``("x", "y", "z", "qw", "qx", "qy", "qz")``.
    notes : things the user should know (a choice made between column sets, ...).
    """

    gripper2base: NDArray[np.float64]
    image_names: list[str] | None
    times_s: NDArray[np.float64] | None
    source: str
    lines: list[int]
    rotation_format: str
    columns: tuple[str, ...]
    notes: list[str] = field(default_factory=list)
    pose_vectors: NDArray[np.float64] | None = None

    def robot_poses(self) -> RobotPoses:
        """The poses as :class:`RobotPoses` (without times)."""
        return RobotPoses(self.gripper2base, self.image_names, self.source, list(self.lines), self.pose_vectors)


def check_units(pose_units: str, angle_units: str) -> None:
    """Raise :class:`UsageError` unless the units are ``m|mm`` and ``rad|deg``."""
    if pose_units not in POSE_UNITS:
        raise UsageError(f"pose units must be m or mm, got {pose_units!r}")
    if angle_units not in ANGLE_UNITS:
        raise UsageError(f"angle units must be rad or deg, got {angle_units!r}")


def check_euler_sequence(euler: str) -> str:
    """Validate an Euler sequence in scipy's notation and return it.

    Three axis letters, all lower case (extrinsic: fixed axes) or all upper case
    (intrinsic: moving axes), no axis twice in a row: ``xyz``, ``ZYX``, ``ZYZ``, ...

    Raises
    ------
    UsageError
    """
    seq = euler.strip()
    if len(seq) != 3 or not (set(seq) <= set("xyz") or set(seq) <= set("XYZ")):
        raise UsageError(
            f"Euler sequence must be 3 axis letters, all lower case (extrinsic, fixed axes, e.g. xyz = "
            f"ROS roll-pitch-yaw) or all upper case (intrinsic, moving axes, e.g. ZYX = KUKA A,B,C), got {euler!r}"
        )
    if seq[0] == seq[1] or seq[1] == seq[2]:
        raise UsageError(f"Euler sequence {euler!r} turns about the same axis twice in a row: use e.g. xyz, ZYX or ZYZ")
    return seq


def check_position_units(positions_m: NDArray[np.float64], where: str, pose_units: str,
                         lines: Sequence[int] | None = None, columns: Sequence[str] = ("x", "y", "z"),
                         unit: str = "line") -> None:
    """Refuse positions (K, 3) in metres that betray a unit mix-up.

    ``lines`` (K line numbers, or record numbers with ``unit="record"``) and ``columns``
    (the 3 column names) locate the largest value in the message.

    Raises
    ------
    PoseFileError
        Beyond :data:`MAX_REACH_M` (millimetres read as metres) or all within
        :data:`MIN_REACH_M` of the base with ``pose_units="mm"`` (metres read as millimetres).
    """
    if positions_m.size == 0:
        return
    reach = float(np.abs(positions_m).max())
    if reach > MAX_REACH_M:
        row, col = (int(v) for v in np.unravel_index(int(np.argmax(np.abs(positions_m))), positions_m.shape))
        value = f"{positions_m[row, col]:.4g}"
        if lines is None:
            at = ":"
        elif unit == "line":
            at = f":{lines[row]}: column '{columns[col]}' is {value} m:"
        else:
            at = f": {unit} {lines[row]}, column '{columns[col]}' is {value} m:"
        if pose_units == "m" and reach * 1e-3 <= MAX_REACH_M:
            raise PoseFileError(f"{where}{at} positions up to {reach:.4g} m (a {reach:.4g} m reach) must be metres "
                                f"(these look like millimetres; pass {option('pose_units', 'mm')})")
        raise PoseFileError(f"{where}{at} positions up to {reach:.4g} m are beyond any robot's reach even as "
                            "millimetres (the limit is 20 m): check the pose columns")
    if pose_units == "mm" and 0.0 < reach < MIN_REACH_M:
        raise PoseFileError(f"{where}: with {option('pose_units', 'mm')} every position is within {reach * 1000:.3g} "
                            "mm of the robot base: these look like metres read as millimetres; "
                            f"drop {option('pose_units', 'mm')}")


def _choose_rotation(
    path: Path, line_no: int, index: dict[str, int], euler: str | None
) -> tuple[str, tuple[str, ...], tuple[str, ...], list[str]]:
    """Pick (rotation format, translation columns, rotation columns, notes) from the header."""
    have = set(index)
    notes: list[str] = []
    xyz = ("x", "y", "z")
    if euler is not None:
        seq = check_euler_sequence(euler)
        axes = seq.lower()
        tait_bryan = len(set(axes)) == 3
        candidates: list[tuple[str, ...]] = []
        if tait_bryan:
            for cols in _AXIS_COLUMN_SETS:
                if set(cols) <= have:
                    candidates.append(tuple(cols["xyz".index(a)] for a in axes))
            if {"a", "b", "c"} <= have:
                candidates.append(tuple(_KUKA_COLUMNS[a] for a in axes))
        if set(_SEQUENCE_COLUMNS) <= have:
            candidates.append(_SEQUENCE_COLUMNS)
        if not candidates:
            need = "rx,ry,rz or roll,pitch,yaw or a,b,c or e1,e2,e3" if tait_bryan else "e1,e2,e3"
            raise PoseFileError(f"{path}:{line_no}: {option('euler', seq)} needs three angle columns ({need}); the "
                                f"header has {', '.join(sorted(have)) or 'none'}")
        if len(candidates) > 1:
            notes.append(
                f"{path}: Euler angles read from columns {','.join(candidates[0])} (other angle columns ignored)"
            )
        trans = _need(path, line_no, have, xyz, "x,y,z (the TCP position)")
        return "euler", trans, candidates[0], notes
    found: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = []
    if {"qw", "qx", "qy", "qz"} <= have:
        found.append(("quaternion", xyz, ("qw", "qx", "qy", "qz")))
    if set(_MATRIX_R) <= have:
        trans_cols = ("tx", "ty", "tz") if {"tx", "ty", "tz"} <= have else xyz
        found.append(("matrix", trans_cols, _MATRIX_R))
    if set(_MATRIX_M) <= have:
        found.append(("matrix", ("m03", "m13", "m23"), _MATRIX_M))
    if {"rx", "ry", "rz"} <= have:
        found.append(("rotation-vector", xyz, ("rx", "ry", "rz")))
    if not found:
        missing = [c for c in POSE_COLUMNS if c not in have]
        raise PoseFileError(
            f"{path}:{line_no}: missing column(s) {', '.join(missing)}; expected a header with "
            f"x,y,z (metres) and rx,ry,rz (rotation vector, radians), optionally image; or a quaternion "
            f"qw,qx,qy,qz; or a matrix r11..r33 with tx,ty,tz; or m00..m23; or Euler angles with {option('euler')}"
        )
    fmt, trans, rot = found[0]
    if len(found) > 1:
        others = " and ".join(f"{f} ({','.join(r[:3])}...)" for f, _, r in found[1:])
        notes.append(f"{path}: the header also has {others}; the {fmt} columns {','.join(rot)} were used")
    trans = _need(path, line_no, have, trans, "the TCP position")
    return fmt, trans, rot, notes


def _need(path: Path, line_no: int, have: set[str], cols: tuple[str, ...], what: str) -> tuple[str, ...]:
    missing = [c for c in cols if c not in have]
    if missing:
        raise PoseFileError(f"{path}:{line_no}: missing column(s) {', '.join(missing)} ({what})")
    return cols


def rotations_from_euler(angles_rad: NDArray[np.float64], sequence: str) -> NDArray[np.float64]:
    """Rotation matrices (N, 3, 3) from Euler angles (N, 3) in scipy's sequence notation.

    Lower case is extrinsic: ``"xyz"`` with angles (a, b, c) is ``Rz(c) @ Ry(b) @ Rx(a)``.
    Upper case is intrinsic: ``"XYZ"`` is ``Rx(a) @ Ry(b) @ Rz(c)``. Built from elementary
    rotations of :func:`handeye_cli.core.geometry.rotation_from_rotvec`.
    """
    seq = check_euler_sequence(sequence)
    angles = np.asarray(angles_rad, dtype=float).reshape(-1, 3)
    elementary = []
    for k, axis in enumerate(seq.lower()):
        rv = np.zeros((len(angles), 3))
        rv[:, "xyz".index(axis)] = angles[:, k]
        elementary.append(rotation_from_rotvec(rv).reshape(-1, 3, 3))
    if seq.islower():  # fixed axes: the first rotation is applied first, i.e. rightmost
        return elementary[2] @ elementary[1] @ elementary[0]
    return elementary[0] @ elementary[1] @ elementary[2]


def _rotations(path: Path, fmt: str, values: NDArray[np.float64], lines: list[int], rot_cols: tuple[str, ...],
               euler: str | None, angle_scale: float, angle_units: str) -> tuple[NDArray[np.float64], list[str]]:
    """Rotation matrices (N, 3, 3) from the rotation columns (N, k); plausibility checks."""
    notes: list[str] = []
    n = len(values)
    if fmt in ("rotation-vector", "euler"):
        angles = values * angle_scale
        if fmt == "rotation-vector":
            size = safe_norms(angles)  # 1e308 in a column: no overflow
            limit_what = "rotation vector of"
        else:
            size = np.abs(angles).max(axis=1)
            limit_what = "Euler angle of"
        bad = np.flatnonzero(size > 2 * math.pi + 1e-6)
        if bad.size:
            # Degrees read as radians make angles of tens or hundreds; just past a full turn
            # (2 pi .. 4 pi) is rather an angle wound once more, which degrees rarely give.
            wild = np.flatnonzero(size > 4 * math.pi + 1e-6)
            k = int(wild[0]) if wild.size else int(bad[0])
            where = f"{path}:{lines[k]}: {limit_what} {size[k]:.4g} rad in columns {','.join(rot_cols)}"
            if angle_units == "deg":
                raise PoseFileError(f"{where} (read as degrees): beyond a full turn; check the angle columns")
            if wild.size:
                raise PoseFileError(f"{where}: angles beyond 2 pi look like degrees; "
                                    f"pass {option('angle_units', 'deg')}")
            raise PoseFileError(f"{where}: more than a full turn (2 pi = 6.283 rad), the same rotation as "
                                f"{size[k] - 2 * math.pi:.4g} rad: write angles within 2 pi (as robots report them)")
        if angle_units == "deg" and n >= 3 and float(size.max()) * 180 / math.pi <= 2 * math.pi + 1e-6:
            notes.append(
                f"{path}: with {option('angle_units', 'deg')} every angle is within "
                f"{float(size.max()) * 180 / math.pi:.3g} deg: if these are radians, "
                f"drop {option('angle_units', 'deg')}"
            )
        if fmt == "rotation-vector":
            return rotation_from_rotvec(angles).reshape(n, 3, 3), notes
        if euler is None:  # pragma: no cover - _choose_rotation returns "euler" only with a sequence
            raise UsageError("Euler angles need an Euler sequence")
        return rotations_from_euler(angles, euler), notes
    if fmt == "quaternion":
        norms = np.linalg.norm(values, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > 0.01)
        if bad.size:
            k = int(bad[0])
            raise PoseFileError(f"{path}:{lines[k]}: quaternion (columns {','.join(rot_cols)}) has "
                                f"norm {norms[k]:.6g}, expected 1: check that the columns hold a unit quaternion")
        return rotation_from_quaternion_wxyz(values).reshape(n, 3, 3), notes
    # matrix
    mats = values.reshape(n, 3, 3)
    out = np.empty_like(mats)
    for k in range(n):
        u, _, vt = np.linalg.svd(mats[k])
        ortho = float(np.abs(mats[k] @ mats[k].T - np.eye(3)).max())
        det = float(np.linalg.det(mats[k]))
        if ortho > 1e-3 or det < 0:
            raise PoseFileError(
                f"{path}:{lines[k]}: columns {rot_cols[0]}..{rot_cols[-1]} are not a rotation matrix "
                f"(orthonormality error {ortho:.2g}, determinant {det:.4g}): check the column names and order"
            )
        out[k] = u @ vt  # nearest rotation: removes the rounding of the printed values
    return out, notes


def read_pose_table(path: str | os.PathLike[str], *, euler: str | None = None, pose_units: str = "m",
                    angle_units: str = "rad", what: str = "robot pose file") -> PoseTable:
    """Read a plain pose table (see the module docstring for the columns).

    Parameters
    ----------
    euler : Euler sequence for Euler-angle files (``"xyz"`` extrinsic, ``"XYZ"`` intrinsic);
        None reads a rotation vector, quaternion or matrix.
    pose_units : ``"m"`` or ``"mm"``, the unit of the position columns.
    angle_units : ``"rad"`` or ``"deg"``, the unit of rotation vectors and Euler angles.

    Returns
    -------
    PoseTable

    Raises
    ------
    PoseFileError
        Missing file, missing or duplicated columns, non-numeric or non-finite values
        (with file, line and column), no rows, implausible units, duplicate image names.
    UsageError
        Bad ``euler``, ``pose_units`` or ``angle_units``.
    """
    check_units(pose_units, angle_units)
    p = Path(path)
    with open_table(p, what) as fh:
        _, row_iter = iter_text_rows(p, what, fh)
        header_line, header = next(row_iter)
        index = header_index(p, header_line, header,
                             example="image,x,y,z,rx,ry,rz (metres, rotation vector in radians)")
        fmt, trans_cols, rot_cols, notes = _choose_rotation(p, header_line, index, euler)
        image_col = next((index[c] for c in IMAGE_COLUMNS if c in index), None)
        time_name = next((c for c in TIME_COLUMNS if c in index), None)
        per_image = image_col is not None or time_name is None
        max_rows = MAX_IMAGE_ROWS if per_image else MAX_LOG_ROWS
        ncols = len(header)
        used = trans_cols + rot_cols
        col_idx = [index[c] for c in used]
        values = array("d")
        names: list[str] = []
        times = array("d")
        line_numbers: list[int] = []
        for line_no, fields in row_iter:
            if len(line_numbers) >= max_rows:
                kind = "per-image pose table (one row per image)" if per_image else "pose log"
                raise PoseFileError(f"{p}:{line_no}: more than {max_rows} rows, the most handeye reads from a {kind}")
            values.extend([field_value(p, line_no, fields, idx, name, ncols)
                           for idx, name in zip(col_idx, used, strict=True)])
            if image_col is not None:
                if image_col >= len(fields) or not fields[image_col]:
                    raise PoseFileError(f"{p}:{line_no}: column 'image' is empty (field {image_col + 1})")
                if len(fields[image_col]) > MAX_NAME_CHARS:
                    raise PoseFileError(f"{p}:{line_no}: column 'image' holds {len(fields[image_col])} characters, "
                                        f"more than {MAX_NAME_CHARS}: not a file name")
                names.append(fields[image_col])
            if time_name is not None:
                t_idx = index[time_name]
                if t_idx >= len(fields) or not fields[t_idx]:
                    raise PoseFileError(f"{p}:{line_no}: column '{time_name}' is empty (field {t_idx + 1})")
                try:
                    times.append(parse_time_value(fields[t_idx]))
                except ValueError as err:
                    raise PoseFileError(f"{p}:{line_no}: column '{time_name}' "
                                        f"(field {t_idx + 1}): {shortened(str(err), 200)}") from err
            line_numbers.append(line_no)
    if not line_numbers:
        raise PoseFileError(f"{p}: no pose rows after the header")
    arr = np.frombuffer(values, dtype=float).reshape(len(line_numbers), len(used)).copy()
    del values
    positions = arr[:, :3] * POSE_UNITS[pose_units]
    check_position_units(positions, str(p), pose_units, line_numbers, trans_cols)
    rotations, rot_notes = _rotations(p, fmt, arr[:, 3:], line_numbers, rot_cols, euler, ANGLE_UNITS[angle_units],
                                      angle_units)
    if image_col is not None and len(set(names)) != len(names):
        seen: dict[str, int] = {}
        for name, line_no in zip(names, line_numbers, strict=True):
            if name in seen:
                raise PoseFileError(
                    f"{p}:{line_no}: image {name!r} appears on more than one row (also line {seen[name]})"
                )
            seen[name] = line_no
    g2b = np.zeros((len(arr), 4, 4))
    g2b[:, :3, :3] = rotations
    g2b[:, :3, 3] = positions
    g2b[:, 3, 3] = 1.0
    return PoseTable(
        gripper2base=g2b, image_names=names if image_col is not None else None,
        times_s=np.frombuffer(times, dtype=float).copy() if time_name is not None else None, source=str(p),
        lines=line_numbers, rotation_format=fmt, columns=used, notes=notes + rot_notes,
        pose_vectors=np.c_[positions, arr[:, 3:] * ANGLE_UNITS[angle_units]] if fmt == "rotation-vector" else None
    )


def read_robot_csv(path: str | os.PathLike[str], *, euler: str | None = None, pose_units: str = "m",
                   angle_units: str = "rad") -> RobotPoses:
    """Read a per-image robot pose CSV (``image,x,y,z,rx,ry,rz`` or any format of :func:`read_pose_table`).

    Raises
    ------
    PoseFileError
        Missing file, missing columns, non-numeric or non-finite values (with file,
        line and column), no rows.
    """
    return read_pose_table(path, euler=euler, pose_units=pose_units, angle_units=angle_units).robot_poses()


def format_robot_csv(image_names: Sequence[str], poses_rotvec: NDArray[np.float64],
                     times: Sequence[tuple[float | None, float | None]] | None = None, *, decimals: int | None = 9,
                     joints_rad: Sequence[Sequence[float] | None] | None = None) -> str:
    """The text of a per-image robot.csv: the header :data:`ROBOT_CSV_COLUMNS`, then one row per image.

    Parameters
    ----------
    image_names : N image file names.
    poses_rotvec : (N, 6) gripper2base as ``x, y, z`` (metres) and a rotation vector
        ``rx, ry, rz`` (radians), base frame.
    times : N ``(controller_time, host_time)`` pairs, seconds, None where unknown (an
        empty field); when given the header is :data:`CAPTURE_CSV_COLUMNS`, what
        ``handeye capture`` writes (with ``joints_rad``).
    joints_rad : with ``times``, N joint-angle 6-vectors (radians, base to wrist 3; None
        where unknown: empty fields), written as :data:`CAPTURE_JOINT_COLUMNS`.
    decimals : digits after the point of every number; None writes each number exactly
        (the shortest text that reads back as the same float).

    Returns
    -------
    The lines, each ending in ``\n``; a field holding a comma, a quote or a line break
    is quoted the CSV way.

    Raises
    ------
    ValueError
        ``poses_rotvec`` is not (N, 6), or ``times`` is not N long.
    """
    poses = np.asarray(poses_rotvec, dtype=float)
    if len(image_names) == 0 and poses.size == 0:
        poses = poses.reshape(0, 6)
    if poses.shape != (len(image_names), 6):
        raise ValueError(f"expected poses of shape ({len(image_names)}, 6), one per image, got {poses.shape}")
    if times is not None and len(times) != len(image_names):
        raise ValueError(f"expected {len(image_names)} (controller_time, host_time) pairs, got {len(times)}")
    if joints_rad is not None and (times is None or len(joints_rad) != len(image_names)):
        raise ValueError(f"expected times and {len(image_names)} joint-angle vectors, got {len(joints_rad)}")

    def number(value: float | None) -> str:
        if value is None:
            return ""
        return repr(float(value)) if decimals is None else f"{float(value):.{decimals}f}"

    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    header = ROBOT_CSV_COLUMNS if times is None else CAPTURE_CSV_COLUMNS_WITHOUT_JOINTS
    writer.writerow(header if joints_rad is None else CAPTURE_CSV_COLUMNS)
    for k, (name, pose) in enumerate(zip(image_names, poses, strict=True)):
        extra = [] if times is None else [number(t) for t in times[k]]
        if joints_rad is not None:
            q = joints_rad[k]
            extra += [""] * 6 if q is None else [number(v) for v in q]
        writer.writerow([name, *(number(v) for v in pose), *extra])
    return out.getvalue()


#: The header of a pose log with times (what a ROS bag's session gets): time (s), position (m),
#: quaternion (w, x, y, z).
POSE_LOG_COLUMNS = ("time", "x", "y", "z", "qw", "qx", "qy", "qz")


def format_pose_log(times_s: NDArray[np.float64], gripper2base: NDArray[np.float64]) -> str:
    """The text of a pose log with a time column, :data:`POSE_LOG_COLUMNS`, every number exact.

    Parameters
    ----------
    times_s : (M,) sample times, seconds.
    gripper2base : (M, 4, 4) poses of the gripper in the base frame, metres; written as
        position (metres) and quaternion (w, x, y, z).
    """
    q_wxyz = np.asarray(quaternion_wxyz_from_rotation(np.asarray(gripper2base)[:, :3, :3])).reshape(-1, 4)
    lines = [",".join(POSE_LOG_COLUMNS)]
    for t, g2b, q in zip(times_s, gripper2base, q_wxyz, strict=True):
        lines.append(",".join(repr(float(v)) for v in (t, *g2b[:3, 3], *q)))
    return "\n".join(lines) + "\n"


def write_robot_csv(path: str | os.PathLike[str], image_names: list[str], poses_rotvec: NDArray[np.float64]) -> None:
    """Write a per-image CSV ``image,x,y,z,rx,ry,rz`` (metres, rotation vector radians, 9 decimals), atomically."""
    from handeye_cli.io.atomic import atomic_write_text

    atomic_write_text(path, format_robot_csv(image_names, poses_rotvec))


__all__ = ["CAPTURE_CSV_COLUMNS", "CAPTURE_CSV_COLUMNS_WITHOUT_JOINTS", "CAPTURE_JOINT_COLUMNS", "CAPTURE_TIME_COLUMNS",
           "POSE_LOG_COLUMNS", "POSE_COLUMNS", "ROBOT_CSV_COLUMNS", "PoseTable", "RobotPoses", "check_euler_sequence",
           "check_position_units", "format_pose_log", "format_robot_csv", "parse_time_value", "read_pose_table",
           "read_robot_csv", "rotations_from_euler", "write_robot_csv"]
