"""``handeye solve`` as one function: a session input in, a result file out.

:func:`solve_files` opens the session (:func:`handeye_cli.pipeline.session_input.open_session`:
a session folder, images and a pose file, or a ROS bag), refuses an output that is one of
its inputs, turns images and robot poses into observations, solves
(:func:`handeye_cli.pipeline.solve.solve_observations`, or every method side by side,
:func:`handeye_cli.pipeline.compare.compare_methods`) and writes the result file. The
command prints what it returns; the Python API offers the same call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from handeye_cli.core.board import Board
from handeye_cli.core.errors import option
from handeye_cli.core.model import CalibrationResult
from handeye_cli.core.records import record
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.result_file import write_result
from handeye_cli.pipeline.joint_poses import with_kinematics
from handeye_cli.pipeline.session_input import PathLike, SessionInput, check_output_files, open_session
from handeye_cli.pipeline.solve import SolveOptions, solve_observations

if TYPE_CHECKING:
    from handeye_cli.pipeline.compare import MethodRow


@record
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


def solve_files(session: SessionInput | PathLike, output: PathLike | None = None, options: SolveOptions | None = None,
                compare_all: bool = False, jobs: int | None = None,
                progress: Callable[[int, int], None] | None = None) -> SolvedSession:
    """Calibrate a session on disk and write the result file, as ``handeye solve`` does.

    Parameters
    ----------
    session : the session (a path: a session folder or a bag, read with the defaults);
        no camera file: the intrinsics are calibrated from the images.
    output : the result file (default: handeye.yaml in the session folder; for a bag
        ``<bag name>.handeye.yaml`` beside it).
    options : how to solve; ``options.method`` is the closed form written. Its kinematic
        correction comes from ``session.robot``, or a bag's robot_description when no model is
        given (``OpenedSession.robot``; :func:`~handeye_cli.pipeline.joint_poses.with_kinematics`).
    compare_all : also run every closed-form method on the same images (``--method all``).
    jobs : detection threads (None: all cores).

    Raises
    ------
    UsageError, DataError
        See their messages; nothing is written then (an earlier result file survives).
    """
    session = SessionInput.of(session)
    outputs = [(option("output"), output)]
    with open_session(session, outputs) as opened:
        out = Path(output) if output is not None else opened.default_output
        outputs = [(option("output"), out)]
        check_output_files(outputs)
        opened.refuse_overwriting(outputs)
        board = opened.board
        camera = load_camera(opened.paths.camera_file) if opened.paths.camera_file else None
        # the joint-space poses' model and angles for the correction asked for, before the images are read
        opts = with_kinematics(options or SolveOptions(), opened.robot, opened.joint_angles_rad())
        obs = opened.observe(camera, opened.setup or "eye-in-hand", jobs, progress)
        rows = None
        if compare_all:
            from handeye_cli.pipeline.compare import compare_methods  # not at import: only to compare methods

            result, rows = compare_methods(obs, replace(opts, method="daniilidis"))
        else:
            result = solve_observations(obs, opts)
        write_result(out, result)
        return SolvedSession(result, board, out, rows)
