"""Joint-space robot poses: the joint angles of a robot.csv through a robot model.

``handeye capture`` records with every sample the joint angles the controller reported
(RTDE ``actual_q``), as the columns :data:`handeye_cli.io.poses.CAPTURE_JOINT_COLUMNS`
(``q_base_rad`` ... ``q_wrist3_rad``, radians, base joint first). With a
:class:`~handeye_cli.core.kinematics.RobotModel` (:func:`handeye_cli.io.robot_model.load_robot_model`)
they give the poses the model predicts, ``gripper2base = model.tcp2base(q)``: the
flange in the base frame unless the model carries a TCP offset
(:meth:`~handeye_cli.core.kinematics.RobotModel.with_tcp`). Those poses, unlike the pose
columns the controller wrote, can be corrected for the model's error.

The table is read by :mod:`handeye_cli.io.tables` as every pose table is (columns by
name, any order, other columns ignored, the same bounds on lines and rows); the
``image`` column, when present, names each row's image. Every row must hold all six
joint angles: a row without them (a sample taken before the joint angles were recorded
leaves them empty) is refused, naming its line.

A session's pose file is read through a model when :class:`RobotModelOptions` names one
(then its joint columns are required, and its pose columns, if any, are not used), or
when it holds joint columns and no pose columns (a joint-space session, which then needs
a model): :func:`session_joint_poses`. :func:`with_kinematics` hands the joint angles and
the model to the solve's :class:`~handeye_cli.pipeline.solve.SolveOptions`, for the
kinematic correction asked for; :func:`corrected_model` is the model a result's joint-offset
correction describes, for verifying it.
"""

from __future__ import annotations

import os
from array import array
from collections.abc import Mapping
from dataclasses import replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import DataError, Metavar, PoseFileError, UsageError, option
from handeye_cli.core.records import record
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS, IMAGE_COLUMNS, MAX_IMAGE_ROWS, MAX_NAME_CHARS, RobotPoses
from handeye_cli.io.recordings import sniff_recording
from handeye_cli.io.tables import field_value, header_index, iter_text_rows, open_table
from handeye_cli.pipeline.solve_options import KINEMATICS_CHOICES, NO_CORRECTION, SolveOptions

if TYPE_CHECKING:
    from handeye_cli.core.kinematics import RobotModel

Array = NDArray[np.float64]

WHAT = "robot pose file"

#: Columns of a pose table that hold a TCP position (any of its formats,
#: :func:`handeye_cli.io.poses.read_pose_table`): a table with joint columns and none of
#: these is a joint-space session.
POSITION_COLUMNS = ("x", "y", "z", "tx", "ty", "tz", "m03", "m13", "m23")
#: The largest joint zero offset a result's correction may hold, degrees (half a turn).
MAX_OFFSET_DEG = 180.0
#: The largest DH length delta (d, a) a result file may hold, millimetres (the model
#: files' own bound on a delta is 50 mm).
MAX_DH_LENGTH_DELTA_MM = 50.0
#: How a message names the robot model setting's value.
MODEL_METAVAR = Metavar("ur5e|PATH.urdf|PATH.yaml|PRESET:PATH.conf")


@record
class RobotModelOptions:
    """The robot's kinematic model a session's joint angles are read through (the command-line options).

    Attributes
    ----------
    spec : what :func:`handeye_cli.io.robot_model.load_robot_model` reads (a preset name,
        a URDF, ``PRESET:calibration.conf``), or None: the pose columns as they are.
    kinematics : one of :data:`KINEMATICS_CHOICES`; a correction (``joint-offsets``,
        ``dh``) needs ``spec``.
    base_frame, tool_frame : the URDF links of the chain (URDF only; None: the defaults).

    Raises
    ------
    UsageError
        An unknown ``kinematics``, frames without a model (a correction without one:
        :meth:`check_model_given`, which a session input calls unless it is a bag).
    """

    spec: str | None = None
    kinematics: str = "auto"
    base_frame: str | None = None
    tool_frame: str | None = None

    def __post_init__(self) -> None:
        if self.kinematics not in KINEMATICS_CHOICES:
            raise UsageError(f"unknown kinematic correction {self.kinematics!r}: one of "
                             f"{', '.join(KINEMATICS_CHOICES)}")
        if self.spec is None and (self.base_frame is not None or self.tool_frame is not None):
            raise UsageError(f"{option('base_frame')} and {option('tool_frame')} name links of a URDF robot model, "
                             f"and none was given: give {option('robot_model', Metavar('PATH.urdf'))}")

    def check_model_given(self) -> None:
        """Refuse a correction without a model (a bag's own robot_description is one: see
        :attr:`~handeye_cli.pipeline.session_input.OpenedSession.robot`).

        Raises
        ------
        UsageError
            ``joint-offsets`` or ``dh`` and no ``spec``.
        """
        if self.spec is None and self.kinematics not in ("auto", NO_CORRECTION):
            raise UsageError(f"the {self.kinematics} correction corrects the robot's kinematic model, and none was "
                             f"given: give {option('robot_model', MODEL_METAVAR)}")

    @cached_property
    def model(self) -> RobotModel | None:
        """The model, loaded when first asked for; None without ``spec``."""
        if self.spec is None:
            return None
        from handeye_cli.io.robot_model import load_robot_model  # not at import: a pose file needs no model

        return load_robot_model(self.spec, base_frame=self.base_frame, tool_frame=self.tool_frame)


@record
class SessionJointPoses:
    """A session's robot poses computed from its joint angles (:func:`session_joint_poses`).

    Attributes
    ----------
    poses : ``gripper2base`` (N, 4, 4) per row, the model's ``tcp2base(q)``, metres.
    samples : the joint angles they came from.
    model : the model.
    notes : lines for the user (where the poses came from).
    """

    poses: RobotPoses
    samples: JointSamples
    model: RobotModel
    notes: tuple[str, ...]

    def joint_angles_rad(self, matched: RobotPoses) -> dict[str, Array]:
        """Image name -> its (n,) joint angles, radians, for ``poses`` matched to the images (by their lines)."""
        assert matched.image_names is not None  # matched to images: every row named
        row_of_line = {line: k for k, line in enumerate(self.samples.lines)}
        return {name: self.samples.q_rad[row_of_line[line]] for name, line in zip(matched.image_names, matched.lines)}


@record
class JointSamples:
    """The joint angles of a pose table, one row per sample.

    Attributes
    ----------
    q_rad : (N, 6) joint angles, radians, in the order of :data:`~handeye_cli.io.poses.CAPTURE_JOINT_COLUMNS`.
    image_names : N image file names (the ``image`` column), or None without one.
    source : the file.
    lines : N line numbers (1-based) of the rows, for messages.
    """

    q_rad: Array
    image_names: list[str] | None
    source: str
    lines: list[int]


def read_joint_samples(path: str | os.PathLike[str]) -> JointSamples:
    """The joint angles of every row of a robot.csv (or any pose table with the joint columns).

    Raises
    ------
    PoseFileError
        Missing file, a joint column missing from the header, a row whose joint angle is
        empty, not a number, not finite or beyond
        :data:`~handeye_cli.core.kinematics.MAX_JOINT_ANGLE_RAD` (file, line and column
        named), an empty image name or one given twice, no rows, too many rows.
    """
    from handeye_cli.core.kinematics import MAX_JOINT_ANGLE_RAD  # not at import: only for joint angles

    p = Path(path)
    with open_table(p, WHAT) as fh:
        _, rows = iter_text_rows(p, WHAT, fh)
        header_line, header = next(rows)
        index = header_index(p, header_line, header)
        missing = [c for c in CAPTURE_JOINT_COLUMNS if c not in index]
        if missing:
            raise PoseFileError(f"{p}:{header_line}: no joint angle column {', '.join(missing)}: joint-space poses "
                                f"need all of {', '.join(CAPTURE_JOINT_COLUMNS)} (radians), as handeye capture writes")
        joint_idx = [index[c] for c in CAPTURE_JOINT_COLUMNS]
        image_col = next((index[c] for c in IMAGE_COLUMNS if c in index), None)
        values = array("d")
        names: list[str] = []
        lines: list[int] = []
        seen: dict[str, int] = {}
        for line_no, fields in rows:
            if len(lines) >= MAX_IMAGE_ROWS:
                raise PoseFileError(f"{p}:{line_no}: more than {MAX_IMAGE_ROWS} rows, the most handeye reads from a "
                                    "per-image pose table (one row per image)")
            for idx, name in zip(joint_idx, CAPTURE_JOINT_COLUMNS):
                value = field_value(p, line_no, fields, idx, name, len(header))
                if abs(value) > MAX_JOINT_ANGLE_RAD:
                    raise PoseFileError(f"{p}:{line_no}: column '{name}' is {value:g} rad, beyond "
                                        f"+-{MAX_JOINT_ANGLE_RAD:.4g} rad (two turns): degrees written as radians?")
                values.append(value)
            if image_col is not None:
                name = fields[image_col] if image_col < len(fields) else ""
                if not name:
                    raise PoseFileError(f"{p}:{line_no}: column 'image' is empty (field {image_col + 1})")
                if len(name) > MAX_NAME_CHARS:
                    raise PoseFileError(f"{p}:{line_no}: column 'image' holds {len(name)} characters, more than "
                                        f"{MAX_NAME_CHARS}: not a file name")
                if name in seen:
                    raise PoseFileError(f"{p}:{line_no}: image {name!r} appears on more than one row "
                                        f"(also line {seen[name]})")
                seen[name] = line_no
                names.append(name)
            lines.append(line_no)
    if not lines:
        raise PoseFileError(f"{p}: no pose rows after the header")
    q = np.frombuffer(values, dtype=float).reshape(len(lines), len(CAPTURE_JOINT_COLUMNS)).copy()
    return JointSamples(q, names if image_col is not None else None, str(p), lines)


def joint_space_poses(samples: JointSamples, model: RobotModel) -> RobotPoses:
    """The poses ``model`` predicts for the joint angles of ``samples``.

    Returns
    -------
    RobotPoses
        ``gripper2base`` (N, 4, 4): ``model.tcp2base(q_rad)``, the TCP (the flange without a
        TCP offset) in the model's base frame, metres; the image names, source and lines
        of ``samples``; no pose vectors.

    Raises
    ------
    ValueError
        A model whose joint count is not the table's six (a programming error: the model
        readers refuse them).
    """
    if model.joint_count != samples.q_rad.shape[1]:
        raise ValueError(f"{model.name} has {model.joint_count} joints, the table {samples.q_rad.shape[1]}")
    return RobotPoses(gripper2base=model.tcp2base(samples.q_rad), image_names=samples.image_names,
                      source=samples.source, lines=list(samples.lines))


def read_joint_space_poses(path: str | os.PathLike[str], model: RobotModel) -> RobotPoses:
    """:func:`joint_space_poses` of the joint angles in the file ``path`` (:func:`read_joint_samples`)."""
    return joint_space_poses(read_joint_samples(path), model)


def holds_joints_only(path: str | os.PathLike[str]) -> bool:
    """True when the pose table ``path`` has joint angle columns and no TCP position column.

    Only the header is read; a file that is no readable text table (a missing file, an
    RTDE recording) is False here, and refused as it always was by the pose readers.
    """
    p = Path(path)
    if sniff_recording(p) is not None:
        return False
    try:
        with open_table(p, WHAT) as fh:
            _, rows = iter_text_rows(p, WHAT, fh)
            header_line, header = next(rows)
            have = header_index(p, header_line, header)
    except (PoseFileError, StopIteration):
        return False
    return any(c in have for c in CAPTURE_JOINT_COLUMNS) and not any(c in have for c in POSITION_COLUMNS)


def session_joint_poses(path: str | os.PathLike[str], robot: RobotModelOptions) -> SessionJointPoses | None:
    """The poses of a session's pose file through its robot model; None when they are the pose columns.

    Parameters
    ----------
    path : the pose file (robot.csv).
    robot : the model (``robot.spec`` None: the pose file's own poses are used, unless it
        holds joint angles only).

    Raises
    ------
    UsageError
        The file holds joint angles and no TCP poses, and no model was given.
    PoseFileError, DataError
        The model or the joint angles cannot be read (see :func:`read_joint_samples`,
        :func:`~handeye_cli.io.robot_model.load_robot_model`).
    """
    model = robot.model
    if model is None:
        if holds_joints_only(path):
            raise UsageError(f"{path} holds joint angles and no TCP poses: its poses are the forward kinematics of "
                             f"the robot's model, so give {option('robot_model', MODEL_METAVAR)} (the arm's type, "
                             "its URDF or its calibration file)")
        return None
    samples = read_joint_samples(path)
    note = (f"robot poses: the forward kinematics of robot model {model.name} at the joint angles of {path} "
            f"({len(samples.lines)} rows{'' if holds_joints_only(path) else '; its TCP pose columns are not used'})")
    return SessionJointPoses(joint_space_poses(samples, model), samples, model, (note,))


def with_kinematics(options: SolveOptions, robot: RobotModelOptions,
                    joint_angles_rad: Mapping[str, Array] | None) -> SolveOptions:
    """``options`` with the kinematic correction ``robot.kinematics`` asks for.

    Parameters
    ----------
    options : the solve's options (their ``kinematics`` None).
    robot : the model options; without a model, or with ``kinematics="none"``, the
        options are returned as they are (the poses, the model's or the file's, as given).
    joint_angles_rad : image name -> (n,) joint angles, radians, of the joint-space poses
        (None: the session has none).

    Raises
    ------
    UsageError
        An unknown correction (:class:`~handeye_cli.pipeline.solve.SolveOptions` checks it).
    """
    if robot.model is None or joint_angles_rad is None or robot.kinematics == NO_CORRECTION:
        return options
    return replace(options, kinematics=robot.kinematics, robot_model=robot.model,
                   joint_angles_rad=dict(joint_angles_rad))


def corrected_model(model: RobotModel, refinement: Mapping[str, Any], where: str) -> RobotModel:
    """The model a result's kinematic correction describes (``refinement``: its ``refinement:`` block).

    ``kinematics: joint-offsets`` adds the estimated zero offsets (``joint_offset_K_deg``,
    the joints it estimated; the others 0) to ``model``; ``kinematics: dh`` adds the
    estimated DH deltas (``dh_theta_K_deg``, ``dh_d_K_mm``, ``dh_a_K_mm``,
    ``dh_alpha_K_deg``; those the session could not tell apart are 0, as the solve left
    them) to its DH parameters; no ``kinematics``, or ``none``: ``model``.

    Raises
    ------
    DataError
        A correction that cannot be applied: another kind, a DH correction of a model
        without DH parameters, or values that are not numbers within bounds.
    """
    kind = refinement.get("kinematics")
    if kind in (None, NO_CORRECTION):  # none asked for, or the model choice chose none
        return model

    def figure(key: str, bound: float, unit: str) -> float | None:
        value = refinement.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) <= bound:
            raise DataError(f"{where}: refinement {key} is {value!r}, not a number of {unit} within +-{bound:g}")
        return float(value)

    n = model.joint_count
    if kind == "joint-offsets":
        offsets = [figure(f"joint_offset_{k + 1}_deg", MAX_OFFSET_DEG, "degrees") for k in range(n)]
        return model.with_joint_offsets(np.deg2rad([v or 0.0 for v in offsets]))
    if kind != "dh":
        raise DataError(f"{where}: the robot model's {kind} correction cannot be applied to the joint-space poses "
                        "here: verify it on its pose columns, or solve again with this version")
    if model.dh is None:
        raise DataError(f"{where}: the result holds a DH correction and the robot model {model.name} has no DH "
                        "parameters (a URDF): give the robot model the session was solved with")
    deltas = {}
    for name, unit, scale, bound in (("theta", "deg", np.pi / 180.0, MAX_OFFSET_DEG),
                                     ("d", "mm", 1e-3, MAX_DH_LENGTH_DELTA_MM),
                                     ("a", "mm", 1e-3, MAX_DH_LENGTH_DELTA_MM),
                                     ("alpha", "deg", np.pi / 180.0, MAX_OFFSET_DEG)):
        units = "degrees" if unit == "deg" else "millimetres"
        values = [figure(f"dh_{name}_{k + 1}_{unit}", bound, units) for k in range(n)]
        deltas[name] = np.array([v or 0.0 for v in values]) * scale
    dh = model.dh.with_deltas(delta_theta_rad=deltas["theta"], delta_d_m=deltas["d"], delta_a_m=deltas["a"],
                              delta_alpha_rad=deltas["alpha"])
    return model.with_dh(dh)


__all__ = ["KINEMATICS_CHOICES", "JointSamples", "RobotModelOptions", "SessionJointPoses", "corrected_model",
           "holds_joints_only", "joint_space_poses", "read_joint_samples",
           "read_joint_space_poses", "session_joint_poses", "with_kinematics"]
