"""One session input: what ``handeye solve``, ``handeye verify``, the API and the report read.

A :class:`SessionInput` says where a session's data are (a session folder, an images folder
and a robot pose file, or a ROS bag) and how to read them (board, camera, setup, pose and bag
options). :func:`open_session` is the one function that opens it: it extracts a bag into a
temporary folder (:func:`handeye_cli.pipeline.bags.extracted_bag`), finds the files
(:func:`handeye_cli.io.session.resolve_session`) and reads the board;
:meth:`OpenedSession.observe` then turns images and robot poses into observations
(:func:`handeye_cli.pipeline.observe.observe_session`) with the bag's notes. With a robot
model (:class:`~handeye_cli.pipeline.joint_poses.RobotModelOptions`), or a robot.csv of joint
angles only, the robot poses are the model's forward kinematics of the joint angles
(:func:`handeye_cli.pipeline.joint_poses.session_joint_poses`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.model import SETUPS, Observations
from handeye_cli.core.records import record
from handeye_cli.io.atomic import refuse_overwriting_inputs
from handeye_cli.io.bag_paths import is_bag
from handeye_cli.io.board_file import load_board
from handeye_cli.io.poses import RobotPoses
from handeye_cli.io.session import SessionPaths, read_session_setup, resolve_session, scan_images
from handeye_cli.pipeline.bag_options import BagOptions, check_bag_arguments
from handeye_cli.pipeline.joint_poses import (
    MODEL_METAVAR,
    RobotModelOptions,
    SessionJointPoses,
    corrected_model,
    session_joint_poses,
)
from handeye_cli.pipeline.observe import DetectionPass, gather_observations, observe_session
from handeye_cli.pipeline.poses import PoseSourceOptions, poses_per_image
from handeye_cli.pipeline.solve_options import NO_CORRECTION

if TYPE_CHECKING:
    from handeye_cli.pipeline.bags import BagSession

PathLike = str | os.PathLike[str]
Array = NDArray[np.float64]
#: (the setting that names an output, its path or None when not given), per output file
Outputs = Sequence[tuple[str, PathLike | None]]


def _path(value: PathLike | None) -> Path | None:
    return None if value is None else Path(value)


@record
class SessionInput:
    """Where a session's data are and how to read them.

    Attributes
    ----------
    source : a session folder (images/, robot.csv, board.yaml, optional camera.yaml and
        session.yaml), an images folder when ``robot_poses`` is given, or a ROS bag
        (``.bag``, ``.db3``, ``.mcap``, a ROS 2 bag folder; read as ``bags`` says). None:
        the caller's default (``handeye verify``: the result file's folder).
    robot_poses : the robot pose file (any format :mod:`handeye_cli.pipeline.poses` reads).
    board, camera : board and camera files (default: board.yaml / camera.yaml of the
        session, or beside the pose file or the bag).
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"`` (None: session.yaml's, else eye-in-hand).
    poses : how to read the pose file and match it to the images.
    bags : the topics and frames of a bag.
    robot : the robot's kinematic model, when the robot poses are to be computed from the
        pose file's joint angles (and the correction asked of the solve).
    """

    source: Path | None = None
    robot_poses: Path | None = None
    board: Path | None = None
    camera: Path | None = None
    setup: str | None = None
    poses: PoseSourceOptions = field(default_factory=PoseSourceOptions)
    bags: BagOptions = field(default_factory=BagOptions)
    robot: RobotModelOptions = field(default_factory=RobotModelOptions)

    def __post_init__(self) -> None:
        for name in ("source", "robot_poses", "board", "camera"):
            object.__setattr__(self, name, _path(getattr(self, name)))
        if self.setup is not None and self.setup not in SETUPS:
            raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {self.setup!r}")
        if self.source is None or not is_bag(self.source):  # a bag may bring its robot_description
            self.robot.check_model_given()

    @classmethod
    def of(cls, session: SessionInput | PathLike | None) -> SessionInput:
        """``session`` as a :class:`SessionInput`: a path is a session folder (or bag) read with the defaults."""
        return session if isinstance(session, SessionInput) else cls(_path(session))


@record
class OpenedSession:
    """A :class:`SessionInput` opened by :func:`open_session`.

    Attributes
    ----------
    input : what was asked for.
    paths : the session's files (for a bag: those of its temporary session folder).
    bag : what the bag was extracted into, or None for a session on disk.
    correction : a result's ``refinement:`` block and the result file, when the joint-space
        poses are to be those of the model it corrected (:meth:`corrected_by`); None: the
        model as given.
    """

    input: SessionInput
    paths: SessionPaths
    bag: BagSession | None = None
    correction: tuple[Mapping[str, object], str] | None = None

    def corrected_by(self, refinement: Mapping[str, object], where: str) -> OpenedSession:
        """This session read with the kinematic correction of a result (``where``: its file).

        Raises
        ------
        UsageError
            The result was solved with a correction and no robot model is given.
        """
        if refinement.get("kinematics") not in (None, NO_CORRECTION) and self.robot.spec is None:
            raise UsageError(f"{where} was solved with the {refinement['kinematics']} correction of a robot model's "
                             f"joint-space poses: give the same {option('robot_model', MODEL_METAVAR)}")
        return replace(self, correction=(refinement, where))

    @cached_property
    def robot(self) -> RobotModelOptions:
        """The robot model options the session is read with: those asked for; for a bag whose
        poses came from its joint states and no model given, the bag's robot_description
        (:attr:`~handeye_cli.pipeline.bags.BagSession.robot_model_file`, the chain of the bag's
        frames), so that a correction can be asked of a bag without extracting its URDF.

        Raises
        ------
        UsageError
            A correction asked for, no model given, and none in the bag.
        """
        given = self.input.robot
        if given.spec is None and self.bag is not None and self.bag.robot_model_file is not None:
            return replace(given, spec=str(self.bag.robot_model_file), base_frame=self.input.bags.base_frame,
                           tool_frame=self.input.bags.tool_frame)
        given.check_model_given()
        return given

    @cached_property
    def joint_space(self) -> tuple[SessionJointPoses, RobotPoses, list[str], dict[str, str]] | None:
        """The joint-space poses matched to the images (poses, matched, notes, skipped), or None.

        None when the robot poses are the pose file's own (no robot model, and pose columns).
        """
        joint = session_joint_poses(self.paths.robot_poses, self.robot)
        if joint is None:
            return None
        if self.correction is not None:
            refinement, where = self.correction
            joint = replace(joint, model=corrected_model(joint.model, refinement, where))
            joint = replace(joint, poses=replace(joint.poses, gripper2base=joint.model.tcp2base(joint.samples.q_rad)))
        images = scan_images(Path(self.paths.images_dir))[0]
        matched, notes, skipped = poses_per_image(joint.poses, images, list(joint.notes))
        return joint, matched, notes, skipped

    def joint_angles_rad(self) -> dict[str, Array] | None:
        """Image name -> (n,) its joint angles, radians, for a joint-space session; else None."""
        if self.joint_space is None:
            return None
        joint, matched, _, _ = self.joint_space
        return joint.joint_angles_rad(matched)

    @cached_property
    def board(self) -> Board:
        """The target, read from the board file when first asked for."""
        assert self.paths.board_file is not None  # resolve_session finds one or raises
        return load_board(self.paths.board_file)

    @property
    def setup(self) -> str | None:
        """The setup asked for, else the one session.yaml records, else None."""
        return self.input.setup or read_session_setup(self.paths.session_file)

    @property
    def default_output(self) -> Path:
        """Where ``handeye solve`` writes by default: handeye.yaml in the session, ``<bag>.handeye.yaml``."""
        if self.bag is not None:
            from handeye_cli.pipeline.bags import default_bag_output

            return default_bag_output(self.bag.bag)
        assert self.paths.output is not None  # resolve_session names it
        return self.paths.output

    @property
    def shown(self) -> tuple[Path, Path]:
        """The images folder and the robot pose file as the user named them (for a bag: the bag, twice)."""
        return (self.bag.bag, self.bag.bag) if self.bag is not None else (self.paths.images_dir, self.paths.robot_poses)

    def refuse_overwriting(self, outputs: Outputs, also_read: Iterable[PathLike] = ()) -> None:
        """Refuse outputs that are inputs of this session (or ``also_read``) or each other.

        Raises
        ------
        UsageError
            An output is one of the inputs, or two outputs are one file.
        """
        refuse_overwriting_inputs(outputs, [*also_read, *self.paths.input_files()])

    def observe(self, camera: CameraIntrinsics | None, setup: str, jobs: int | None = None,
                progress: Callable[[int, int], None] | None = None) -> Observations:
        """Images and robot poses -> observations (:func:`handeye_cli.pipeline.observe.observe_session`).

        Parameters
        ----------
        camera : the intrinsics (None: calibrated from the images).
        setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
        jobs : detection threads (None: all cores).

        For a bag, the notes name the bag rather than its temporary folder, after the
        bag's own notes (topics and frames read).
        """
        if self.joint_space is None:
            obs = observe_session(self.paths, self.board, camera, setup, self.input.poses, jobs, progress)
        else:
            _, matched, notes, skipped = self.joint_space
            obs = gather_observations(Path(self.paths.images_dir), matched, self.board, camera, setup,
                                      DetectionPass(jobs, progress))
            obs = replace(obs, skipped={**skipped, **obs.skipped}, notes=(*notes, *obs.notes))
        if self.bag is None:
            return obs
        return replace(obs, notes=(*self.bag.notes, *map(self.bag.name_the_bag, obs.notes)))


@contextmanager
def open_session(session: SessionInput, outputs: Outputs = (),
                 default_source: PathLike | None = None) -> Iterator[OpenedSession]:
    """Open a session input: extract a bag, find the files, read the board.

    Parameters
    ----------
    session : what to read.
    outputs : the files the caller will write: refused before the bag is read when one is
        a file of the bag.
    default_source : the session when ``session.source`` is None.

    Yields
    ------
    OpenedSession
        A bag's temporary folder is removed when the block ends; errors raised in it name
        the bag, not the folder.

    Raises
    ------
    UsageError, SessionError, DataError
        A file or folder named does not exist, the session lacks a file, the board file or
        the bag cannot be read, bag options without a bag (see the messages).
    """
    source = session.source if session.source is not None else _path(default_source)
    if source is None:
        raise UsageError("no session given: give a session folder, an images folder and a pose file, or a bag")
    if check_bag_arguments(source, session.robot_poses, session.bags):
        from handeye_cli.io.bags import bag_files
        from handeye_cli.pipeline.bags import extracted_bag  # the bag reader, only for a bag

        refuse_overwriting_inputs(outputs, bag_files(source))
        with extracted_bag(source, session.bags, board=session.board, setup=session.setup) as bag:
            yield OpenedSession(session, resolve_session(bag.root, None, bag.board_file, session.camera), bag)
        return
    yield OpenedSession(session, resolve_session(source, session.robot_poses, session.board, session.camera))


def check_output_files(outputs: Outputs) -> None:
    """Refuse an output that is a folder, or in a folder that does not exist.

    Raises
    ------
    UsageError
        The first such output (the message names its setting and its path).
    """
    for name, given in outputs:
        path = _path(given)
        if path is None:
            continue
        if path.is_dir():
            raise UsageError(f"{name} {path} is a folder: give a file name")
        if not path.parent.is_dir():
            raise UsageError(f"cannot write {path}: folder {path.parent} does not exist")
