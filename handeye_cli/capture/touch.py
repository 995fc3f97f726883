"""The touch test's motion: the tool tip driven to hover above board points the result predicts.

:func:`run_touch_test` takes fresh frames of the board with the arm still (the camera
``camera_source``, as ``handeye capture`` takes it), predicts the board points in the
robot base frame with their 1-sigma (:mod:`handeye_cli.pipeline.touch`) and then moves
the tool tip to hover ``hover_mm`` above each point along the board's normal, on the
printed side, and back to where the arm started. Eye-in-hand, the board lies where it lay
for the calibration (the solve's board pose joins the fresh views); eye-to-hand, the board
is taken off the flange and laid in the cell in view of the fixed camera.

The tip is the controller's active TCP, or a tip offset (x, y, z in the flange frame;
the TCP offset the controller reports, ``getTCPOffset``, relates the two). The tool's
axis (the TCP's z, or the flange's z with a tip offset) is turned to point into the
board by the smallest rotation from the arm's orientation at the start; every hover pose
has that orientation, so the moves between points are straight lines parallel to the
board, at the hover height.

Safety, as ``capture-plan``'s (:mod:`handeye_cli.capture.planned`), whose parts are
reused: the settings are checked first (:func:`check_settings`: a tip that is not finite
or more than :data:`MAX_TIP_OFFSET_MM` from the flange, a hover height or speed beyond
bounds); every pose goes through :class:`handeye_cli.capture.mover.RobotMover`'s guard
(:class:`~handeye_cli.capture.mover.UnsafeCommandError`) and bounded waits; before
anything moves, a dry run checks each move's path keeps the tip at least the hover height
above the board's plane (sampled along the line, the rotation of the first and last move
included: :func:`path_clearance_m`) and the controller checks the chain of hover poses
and the way back (:func:`handeye_cli.capture.planned.check_chain`: its safety limits,
inverse kinematics from the pose before, the joint moves); any refusal stops the test
with nothing moved. Then the caller is asked (``confirm``; None: the caller was told
yes), and the arm moves by ``moveL`` at ``speed_mm_s``. Ctrl-C or SIGTERM stop the arm
(``stopL``); a protective stop pauses the test until it is cleared on the pendant, then
the move is tried again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import field, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.capture.camera import CameraSource, parse_camera_source
from handeye_cli.capture.loop import Terminated, terminate_as_interrupt
from handeye_cli.capture.mover import (
    STOP_CONFIRMED,
    RobotMover,
    StationCheck,
    check_controller_version,
    import_rtde_control,
    lost_connection_message,
)
from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.capture.planned import MAX_TRIES, check_chain
from handeye_cli.capture.robot import RobotSource, RobotState, describe_state, import_rtde_receive
from handeye_cli.capture.touch_settings import TouchPrompts, TouchSettings
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, RobotConnectionError, UsageError, option
from handeye_cli.core.geometry import (
    invert_transform,
    pose_rotvec_from_transform,
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_difference,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.model import CalibrationResult
from handeye_cli.core.records import record
from handeye_cli.io.board_file import load_board
from handeye_cli.pipeline.touch import (
    FreshView,
    TouchPrediction,
    board_points,
    fresh_view,
    predict_points,
    result_name,
)
from handeye_cli.vision.detect import BoardDetector

Array = NDArray[np.float64]

#: Hover heights accepted, mm: nearer than this a miss of the prediction could touch the board.
MIN_HOVER_MM, MAX_HOVER_MM = 2.0, 200.0
#: The fastest moveL the touch test makes, mm/s: a tool near a board, watched by a person.
MAX_SPEED_MM_S = 250.0
#: Acceleration of every moveL, m/s^2.
ACCELERATION_M_S2 = 0.25
#: A tip offset farther than this from the flange is refused, mm (no pointed tool is longer).
MAX_TIP_OFFSET_MM = 500.0
MAX_FRAMES = 100
#: The arm counts as still across a fresh frame when its TCP moved less than this, metres.
STILL_M = 1e-5
#: Samples along a move's path in the clearance check.
PATH_SAMPLES = 200
#: A miss beyond this many of its 1-sigma is not chance (the report's verdict).
MISS_SIGMAS = 3.0


@record
class TouchPoint:
    """One touched point.

    Attributes
    ----------
    name : "corner 1", ..., "centre", "point k".
    predicted_base_m : (3,) the predicted point, base frame, metres.
    sigma_mm, sigma_lateral_mm, sigma_normal_mm : the predicted 1-sigma of the miss (:mod:`handeye_cli.pipeline.touch`).
    hover_mm : the tip's height above the point, along the board's normal.
    commanded_tcp_pose : (6,) the TCP pose sent (gripper2base, metres and rotation vector).
    commanded_tip_base_m : (3,) where the tip was sent: the predicted point plus the hover height along the normal.
    reached_tip_base_m : (3,) where the controller reported the tip on arrival; None when it did not arrive.
    miss_mm : the miss the user entered, or None.
    """

    name: str
    predicted_base_m: Array
    sigma_mm: float
    sigma_lateral_mm: float
    sigma_normal_mm: float
    hover_mm: float
    commanded_tcp_pose: Array
    commanded_tip_base_m: Array
    reached_tip_base_m: Array | None = None
    miss_mm: float | None = None


@record(frozen=False)
class TouchReport:
    """How a touch test ended.

    Attributes
    ----------
    prediction : the predicted points and how they were found.
    checks : the controller's verdict on each hover pose, then on the way back to the start.
    points : the points, with what was commanded and, once visited, reached and entered.
    stopped : ``done``, ``declined``, ``interrupted`` or ``robot connection lost``.
    error : the message when the robot failed or the stop was not confirmed.
    visited : names of the points the tip hovered above, in order.
    """

    prediction: TouchPrediction
    checks: list[StationCheck]
    points: list[TouchPoint]
    stopped: str = "done"
    error: str | None = None
    visited: list[str] = field(default_factory=list)


def check_settings(settings: TouchSettings) -> None:
    """Refuse bad settings before anything is opened (:class:`UsageError`, exit status 2)."""
    if settings.tip_mm is not None:
        tip = np.asarray(settings.tip_mm, dtype=float)
        if tip.shape != (3,) or not np.all(np.isfinite(tip)) or float(np.linalg.norm(tip)) > MAX_TIP_OFFSET_MM:
            raise UsageError(f"the tip offset must be 3 finite numbers (x, y, z mm in the flange frame) within "
                             f"{MAX_TIP_OFFSET_MM:g} mm of the flange, got {list(settings.tip_mm)}")
    if not (math.isfinite(settings.hover_mm) and MIN_HOVER_MM <= settings.hover_mm <= MAX_HOVER_MM):
        raise UsageError(f"the hover height ({option('hover_mm')}) must be a number of mm in [{MIN_HOVER_MM:g}, "
                         f"{MAX_HOVER_MM:g}], got {settings.hover_mm}")
    if not (math.isfinite(settings.speed_mm_s) and 0.0 < settings.speed_mm_s <= MAX_SPEED_MM_S):
        raise UsageError(f"the tip's speed ({option('speed_mm_s')}) must be a number of mm/s in "
                         f"(0, {MAX_SPEED_MM_S:g}], got {settings.speed_mm_s}")
    if not 1 <= settings.frames <= MAX_FRAMES:
        raise UsageError(f"the fresh frames must be 1 to {MAX_FRAMES}, got {settings.frames}")
    if not (math.isfinite(settings.max_joint_move_deg) and settings.max_joint_move_deg > 0):
        raise UsageError(f"the largest joint move must be a number of degrees > 0, got {settings.max_joint_move_deg}")
    parse_camera_source(settings.camera_source)


def tool_orientation(tcp2base: Array, axis_tcp: Array, into_board_base: Array) -> Array:
    """(3, 3) the TCP rotation nearest ``tcp2base``'s whose tool axis points along ``into_board_base``.

    Parameters
    ----------
    tcp2base : (4, 4) the arm's TCP pose at the start.
    axis_tcp : (3,) unit tool axis in the TCP frame.
    into_board_base : (3,) unit direction into the board, base frame.
    """
    rotation = tcp2base[:3, :3]
    now = rotation @ axis_tcp
    cross = np.cross(now, into_board_base)
    sin, cos = float(np.linalg.norm(cross)), float(now @ into_board_base)
    if sin < 1e-12:
        if cos > 0:
            return rotation.copy()
        perpendicular = np.cross(now, [1.0, 0.0, 0.0])
        if np.linalg.norm(perpendicular) < 1e-6:
            perpendicular = np.cross(now, [0.0, 1.0, 0.0])
        return rotation_from_rotvec(perpendicular / np.linalg.norm(perpendicular) * math.pi) @ rotation
    return rotation_from_rotvec(cross / sin * math.atan2(sin, cos)) @ rotation


def path_clearance_m(tcp_from: Array, tcp_to: Array, tip2tcp: Array, point_base: Array, normal_base: Array) -> float:
    """The tip's lowest height above the board's plane along a moveL (TCP straight, rotation slerped), metres.

    Parameters
    ----------
    tcp_from, tcp_to : (4, 4) TCP poses (gripper2base) at the move's ends.
    tip2tcp : (4, 4) the tip in the TCP frame.
    point_base, normal_base : (3,) a point of the board's plane and its unit normal to the printed side, base frame.
    """
    turn = rotvec_from_rotation(tcp_from[:3, :3].T @ tcp_to[:3, :3])
    lowest = math.inf
    for s in np.linspace(0.0, 1.0, PATH_SAMPLES + 1):
        rotation = tcp_from[:3, :3] @ rotation_from_rotvec(s * turn)
        position = (1 - s) * tcp_from[:3, 3] + s * tcp_to[:3, 3]
        tip = rotation @ tip2tcp[:3, 3] + position
        lowest = min(lowest, float(normal_base @ (tip - point_base)))
    return lowest


def hover_poses(prediction: TouchPrediction, start_tcp2base: Array, tip2tcp: Array, axis_tcp: Array,
                hover_m: float) -> tuple[Array, Array]:
    """TCP poses (K, 4, 4) putting the tip ``hover_m`` above each predicted point, and those tip positions (K, 3)."""
    normal = prediction.normal_base
    rotation = tool_orientation(start_tcp2base, axis_tcp, -normal)
    tips = np.array([p.point_base_m + hover_m * normal for p in prediction.points])
    poses = np.array([transform_from_rotation_translation(rotation, tip - rotation @ tip2tcp[:3, 3]) for tip in tips])
    return poses, tips


def run_touch_test(result: CalibrationResult, settings: TouchSettings, prompts: TouchPrompts,
                   camera: CameraIntrinsics | None = None, echo: Callable[[str], None] = print) -> TouchReport:
    """Predict board points through ``result`` and drive the tool tip to hover above each.

    Parameters
    ----------
    result : the calibration to test.
    settings : what to do (:func:`check_settings`).
    prompts : how to ask the user (:class:`TouchPrompts`).
    camera : the intrinsics; None for the result's.
    echo : prints one line.

    Raises
    ------
    UsageError
        Bad settings, ``ur_rtde`` missing, no intrinsics.
    DataError
        Before anything moves: an unreachable or stopped robot, no board in view, the result
        states no 1-sigma, a move that would bring the tip nearer the board than the hover
        height, a hover pose the controller refuses.
    """
    import_rtde_receive()
    import_rtde_control()
    check_settings(settings)
    intrinsics = camera or result.camera
    if intrinsics is None:
        raise UsageError(f"{result_name(result)} holds no camera intrinsics: give the camera file")
    board = load_board(settings.board_file)
    points_m = None if settings.points_mm is None else np.asarray(settings.points_mm, dtype=float) / 1000.0
    names, points_target = board_points(board, points_m)
    hover_m = settings.hover_mm / 1000.0
    with NativeStderr() as native, terminate_as_interrupt():
        robot = RobotSource(settings.robot_host, native)
        mover = RobotMover(settings.robot_host, native)
        try:
            robot.open()
            check_controller_version(robot.controller_version, settings.robot_host)
            mover.open()
            start = _still_state(robot)
            tcp2flange = transform_from_pose_rotvec(mover.tcp_offset())
            if settings.tip_mm is None:
                tip2tcp, axis_tcp, tip_name = np.eye(4), np.array([0.0, 0.0, 1.0]), "the controller's active TCP"
            else:
                tip2flange = transform_from_rotation_translation(np.eye(3), np.asarray(settings.tip_mm) / 1000.0)
                tip2tcp = invert_transform(tcp2flange) @ tip2flange
                axis_tcp = tcp2flange[:3, :3].T @ np.array([0.0, 0.0, 1.0])
                tip_name = "the tip at ({:g}, {:g}, {:g}) mm in the flange frame".format(*settings.tip_mm)
            views = _fresh_views(settings, native, robot, BoardDetector(board), intrinsics, settings.frames)
            prediction = predict_points(result, views, names, points_target, float(np.linalg.norm(tip2tcp[:3, 3])))
            echo(f"handeye touch test {__version__}: {result_name(result)} ({result.setup}), {len(names)} points, "
                 f"the tip {settings.hover_mm:g} mm above each at {settings.speed_mm_s:g} mm/s; tip: {tip_name}")
            for note in prediction.notes:
                echo(f"note: {note}")
            if prediction.fresh_vs_solve_mm is not None:
                echo(f"the fresh views put the board {prediction.fresh_vs_solve_mm:.2f} mm and "
                     f"{prediction.fresh_vs_solve_deg:.3f} deg from the solve's board pose "
                     f"(chi-square {prediction.fresh_vs_solve_chi2:.1f}, 6 degrees of freedom); "
                     f"predicting from the {prediction.used}")
            poses, tips = hover_poses(prediction, start.gripper2base, tip2tcp, axis_tcp, hover_m)
            points = [TouchPoint(p.name, p.point_base_m, p.sigma_mm, p.sigma_lateral_mm, p.sigma_normal_mm,
                                 settings.hover_mm, pose_rotvec_from_transform(pose), tip)
                      for p, pose, tip in zip(prediction.points, poses, tips, strict=True)]
            path = [start.gripper2base, *poses, start.gripper2base]
            centre = prediction.target2base[:3, 3]
            for k in range(len(path) - 1):
                lowest = path_clearance_m(path[k], path[k + 1], tip2tcp, centre, prediction.normal_base)
                if lowest < hover_m - 1e-6:
                    where = "from the arm's pose to the first point" if k == 0 else (
                        "back to the arm's pose" if k == len(path) - 2 else f"from point {k} to point {k + 1}")
                    raise DataError(
                        f"the move {where} would bring the tip {lowest * 1000:.1f} mm from the board's plane, "
                        f"nearer than the hover height {settings.hover_mm:g} mm: nothing moved; start with the "
                        "tool higher above the board, pointing at it")
            checks = check_chain(mover, pose_rotvec_from_transform(np.array(path[1:])), start.joints_rad,
                                 settings.max_joint_move_deg)
            report = TouchReport(prediction, checks, points)
            for line in dry_run_lines(report):
                echo(line)
            refused = [k for k, c in enumerate(checks, start=1) if c.refused is not None]
            if refused:
                which = ", ".join(names[k - 1] if k <= len(names) else "the way back" for k in refused)
                raise DataError(f"{len(refused)} of {len(checks)} moves refused by the controller ({which}): nothing "
                                "moved; touch points within the robot's reach and safety limits")
            if prompts.confirm is not None and not prompts.confirm(
                    f"move the tip to hover {settings.hover_mm:g} mm above {len(points)} points at "
                    f"{settings.speed_mm_s:g} mm/s?"):
                report.stopped = "declined"
                return report
            _execute(report, path, settings, robot, mover, prompts, echo, tip2tcp)
            return report
        finally:
            mover.close()
            robot.close()


def _still_state(robot: RobotSource) -> RobotState:
    """The arm's state now; :class:`RobotConnectionError` when it moves or is stopped."""
    state = robot.read()
    blocker = state.blocker()
    if blocker is not None or state.moving or not np.all(np.isfinite(state.joints_rad)):
        raise RobotConnectionError(f"the robot at {robot.host} is {blocker or 'moving'}: the touch test starts from "
                                   "a still, enabled arm")
    return state


def _fresh_views(settings: TouchSettings, native: NativeStderr, robot: RobotSource, detector: BoardDetector,
                 intrinsics: CameraIntrinsics, frames: int) -> list[FreshView]:
    """``frames`` fresh views of the board, each taken with the arm still (its TCP pose read around it)."""
    camera = CameraSource(settings.camera_source, native, robot_host=settings.robot_host)
    camera.open()
    try:
        views = []
        for k in range(frames):
            before = _still_state(robot)
            frame = camera.fresh_frame(time.monotonic())
            after = _still_state(robot)
            if transform_difference(before.gripper2base, after.gripper2base)[0] > STILL_M:
                raise RobotConnectionError(f"the robot at {robot.host} moved while the board was looked at: the "
                                           "touch test starts from a still arm")
            image = np.asarray(frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY),
                               dtype=np.uint8)
            views.append(fresh_view(image, detector, intrinsics, after.gripper2base, f"fresh frame {k + 1}"))
        return views
    finally:
        camera.close()


def dry_run_lines(report: TouchReport) -> list[str]:
    """One line per move of the dry run (the controller's verdict, largest joint move) and a summary."""
    lines = []
    names = [p.name for p in report.points] + ["back to the start"]
    for name, check in zip(names, report.checks, strict=True):
        if check.refused is not None:
            lines.append(f"  {name}: refused: {check.refused}")
        else:
            degrees, joint = check.largest_move
            lines.append(f"  {name}: ok, largest joint move {degrees:.1f} deg ({joint})")
    refused = sum(1 for c in report.checks if c.refused is not None)
    lines.append(f"dry run: {len(report.checks)} moves, {len(report.checks) - refused} can be made, {refused} refused")
    return lines


def _execute(report: TouchReport, path: list[Array], settings: TouchSettings, robot: RobotSource, mover: RobotMover,
             prompts: TouchPrompts, echo: Callable[[str], None], tip2tcp: Array) -> None:
    speed = settings.speed_mm_s / 1000.0
    try:
        for k in range(1, len(path)):
            last = k == len(path) - 1
            label = "back to the start" if last else f"point {k}/{len(report.points)} ({report.points[k - 1].name})"
            state = _move(label, path[k], speed, robot, mover, echo)
            if last:
                break
            point = report.points[k - 1]
            reached = (state.gripper2base @ tip2tcp)[:3, 3]
            x, y, z = point.predicted_base_m * 1000.0
            echo(f"{label}: predicted at ({x:.1f}, {y:.1f}, {z:.1f}) mm in the base frame, 1-sigma "
                 f"{point.sigma_mm:.2f} mm ({point.sigma_lateral_mm:.2f} in the board's plane, "
                 f"{point.sigma_normal_mm:.2f} along its normal); the tip hovers {point.hover_mm:g} mm above it")
            prompts.wait("look at the tip, then press Enter")
            miss = prompts.ask_miss("the miss you see, mm (Enter: not measured)") if settings.measure else None
            report.points[k - 1] = replace(point, reached_tip_base_m=reached, miss_mm=miss)
            report.visited.append(point.name)
    except (KeyboardInterrupt, Terminated):
        report.stopped = "interrupted"
        if mover.last_stop not in (None, STOP_CONFIRMED):
            report.error = (f"interrupted, and the stop was not confirmed ({mover.last_stop}): check the arm on the "
                            f"pendant; its last known state: {describe_state(robot.last_state)}")
    except RobotConnectionError as err:
        report.stopped = "robot connection lost"
        report.error = lost_connection_message(err, mover, describe_state(robot.last_state))


def _move(label: str, tcp2base: Array, speed_m_s: float, robot: RobotSource, mover: RobotMover,
          echo: Callable[[str], None]) -> RobotState:
    """moveL to ``tcp2base``; a protective stop pauses until it is cleared, then the move is tried again."""
    for _ in range(MAX_TRIES):
        state = robot.read()
        distance = float(np.linalg.norm(state.gripper2base[:3, 3] - tcp2base[:3, 3]))
        outcome = mover.move_linear(pose_rotvec_from_transform(tcp2base), speed_m_s, ACCELERATION_M_S2, robot, distance)
        if outcome.arrived and outcome.state is not None:
            return outcome.state
        echo(f"{label}: the arm stopped: {outcome.reason}")
        if robot.read().blocker() is not None:
            echo("paused: clear the stop on the pendant; the touch test goes on by itself (Ctrl-C ends it)")
            while robot.read().blocker() is not None:
                time.sleep(0.05)
            echo("the stop is cleared: going on")
        if not mover.recover():
            raise RobotConnectionError(f"the control script on {robot.host} did not start again after the stop: "
                                       "check the pendant")
    raise RobotConnectionError(f"{label}: the arm stopped {MAX_TRIES} times on the way: check the cell and the "
                               "pendant")


def touch_lines(report: TouchReport) -> list[str]:
    """The touch test's result as printed lines: per point predicted, 1-sigma, commanded, miss; a verdict."""
    lines = []
    for point in report.points:
        x, y, z = point.predicted_base_m * 1000.0
        cx, cy, cz = point.commanded_tip_base_m * 1000.0
        line = (f"  {point.name}: predicted ({x:.1f}, {y:.1f}, {z:.1f}) mm, 1-sigma {point.sigma_mm:.2f} mm; tip sent "
                f"to ({cx:.1f}, {cy:.1f}, {cz:.1f}) mm")
        if point.reached_tip_base_m is None:
            line += "; not visited"
        elif point.miss_mm is not None:
            line += f"; miss {point.miss_mm:.2f} mm ({point.miss_mm / point.sigma_mm:.1f} sigma)"
        lines.append(line)
    misses = [p for p in report.points if p.miss_mm is not None]
    beyond = [p for p in misses if p.miss_mm is not None and p.miss_mm > MISS_SIGMAS * p.sigma_mm]
    if beyond:
        worst = max(beyond, key=lambda p: (p.miss_mm or 0.0) / p.sigma_mm)
        lines.append(f"touch test: {len(beyond)} of {len(misses)} misses beyond {MISS_SIGMAS:g} sigma ({worst.name}: "
                     f"{worst.miss_mm:.2f} mm, 1-sigma {worst.sigma_mm:.2f} mm): the result does not predict this "
                     "cell")
    elif misses:
        lines.append(f"touch test: every miss within {MISS_SIGMAS:g} sigma ({len(misses)} measured): the result "
                     "predicts this cell")
    lines.append(f"touch test {report.stopped}: {len(report.visited)} of {len(report.points)} points visited")
    return lines
