"""``handeye solve`` as one function: a session's files in, a result file out.

:func:`solve_files` finds the session's files (:func:`handeye_cli.io.session.resolve_session`),
refuses an output that is one of its inputs, reads board and camera, turns images and
robot poses into observations (:func:`handeye_cli.pipeline.observe.observe_session`, any
pose source), solves (:func:`handeye_cli.pipeline.solve.solve_observations`, or every
method side by side, :func:`handeye_cli.pipeline.compare.compare_methods`) and writes the
result file. The command prints what it returns; the Python API offers the same call.

A ROS bag as ``first`` (:mod:`handeye_cli.pipeline.bags`) is extracted into a temporary
session folder first, which then goes the same way.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from handeye_cli.core.board import Board
from handeye_cli.core.model import CalibrationResult
from handeye_cli.io.atomic import refuse_overwriting_inputs
from handeye_cli.io.bags import bag_files
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.result_file import write_result
from handeye_cli.io.session import SessionPaths, read_session_setup, resolve_session
from handeye_cli.pipeline.bags import BagOptions, BagSession, check_bag_arguments, default_bag_output, extracted_bag
from handeye_cli.pipeline.compare import MethodRow, compare_methods
from handeye_cli.pipeline.observe import observe_session
from handeye_cli.pipeline.poses import PoseSourceOptions
from handeye_cli.pipeline.solve import SolveOptions, solve_observations


@dataclass(frozen=True)
class SolvedSession:
    """What :func:`solve_files` did.

    Attributes
    ----------
    result : the calibration.
    board : the target, as read from the board file.
    output : the result file written.
    methods : with ``compare_all``, one row per method on the same images; else None.
    """

    result: CalibrationResult
    board: Board
    output: Path
    methods: list[MethodRow] | None = None


def solve_files(
    first: str | os.PathLike[str],
    robot_poses: str | os.PathLike[str] | None = None,
    *,
    board: str | os.PathLike[str] | None = None,
    camera: str | os.PathLike[str] | None = None,
    setup: str | None = None,
    output: str | os.PathLike[str] | None = None,
    options: SolveOptions | None = None,
    pose_options: PoseSourceOptions | None = None,
    compare_all: bool = False,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    bag_options: BagOptions | None = None,
) -> SolvedSession:
    """Calibrate a session on disk and write the result file, as ``handeye solve`` does.

    Parameters
    ----------
    first : a session folder (images/, robot.csv, board.yaml, optional camera.yaml and
        session.yaml), or an images folder when ``robot_poses`` is given, or a ROS bag
        (``.bag``, ``.db3``, ``.mcap``, a ROS 2 bag folder; read as ``bag_options`` say; its
        board file ``board`` or board.yaml beside it; default output
        ``<bag name>.handeye.yaml`` beside it).
    robot_poses : the robot pose file (any format :mod:`handeye_cli.pipeline.poses` reads).
    board, camera : board and camera files (default: board.yaml / camera.yaml of the
        session; no camera file: the intrinsics are calibrated from the images).
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"`` (default: session.yaml's, else eye-in-hand).
    output : the result file (default: handeye.yaml in the session folder).
    options : how to solve; ``options.method`` is the closed form written.
    pose_options : how to read the pose file and match it to the images.
    compare_all : also run every closed-form method on the same images (``--method all``).
    jobs : detection threads (None: all cores).
    bag_options : the topics and frames of a bag (see :class:`handeye_cli.pipeline.bags.BagOptions`).

    Raises
    ------
    UsageError, DataError
        See their messages; nothing is written then (an earlier result file survives).
    """
    if check_bag_arguments(first, robot_poses, bag_options):
        out = Path(output) if output is not None else default_bag_output(first)
        refuse_overwriting_inputs([("-o", out)], bag_files(first))
        with extracted_bag(first, bag_options, board=board, setup=setup) as bag_session:
            return _solve_paths(
                resolve_session(bag_session.root, None, bag_session.board_file, camera, out), setup, options,
                pose_options, compare_all, jobs, progress, bag_session,
            )
    paths = resolve_session(first, robot_poses, board, camera, output)
    return _solve_paths(paths, setup, options, pose_options, compare_all, jobs, progress, None)


def _solve_paths(
    paths: SessionPaths,
    setup: str | None,
    options: SolveOptions | None,
    pose_options: PoseSourceOptions | None,
    compare_all: bool,
    jobs: int | None,
    progress: Callable[[int, int], None] | None,
    bag_session: BagSession | None,
) -> SolvedSession:
    refuse_overwriting_inputs([("-o", paths.output)], paths.input_files())
    assert paths.board_file is not None  # resolve_session finds one or raises
    board_obj = load_board(paths.board_file)
    camera_obj = load_camera(paths.camera_file) if paths.camera_file else None
    setup = setup or read_session_setup(paths.session_file) or "eye-in-hand"
    obs = observe_session(
        paths.images_dir, paths.robot_poses, board_obj, camera_obj, setup, session_file=paths.session_file,
        pose_options=pose_options, jobs=jobs, progress=progress,
    )
    if bag_session is not None:
        obs = replace(obs, notes=(*bag_session.notes, *map(bag_session.name_the_bag, obs.notes)))
    opts = options or SolveOptions()
    rows = None
    if compare_all:
        result, rows = compare_methods(obs, replace(opts, method="daniilidis"))
    else:
        result = solve_observations(obs, opts)
    write_result(paths.output, result)
    return SolvedSession(result, board_obj, paths.output, rows)
