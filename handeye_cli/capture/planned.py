"""``handeye capture-plan PLAN.yaml``: the arm moved through a plan's stations, a sample at each.

By default a **dry run**: nothing moves. The plan was checked where it was read
(:func:`handeye_cli.io.plan_file.load_plan`: physical bounds, and each station against
the plan's own travel, rotation and workspace limits: a station beyond them is refused
and never sent); the arm's TCP pose is compared with the plan's start; the controller
checks every other station in the order the arm will move through them
(:func:`check_chain`, the same chain ``handeye plan --check-on-robot`` checks:
:meth:`handeye_cli.capture.mover.RobotMover.check_station`: its safety limits, its
inverse kinematics from the previous station's joint angles, the joint moves between
stations) and the moves are printed. With ``execute`` the arm moves through the
stations that passed, with conservative speed and acceleration, waits at each until it
has been still for ``settle_s`` seconds, and takes a sample (image, TCP pose, joint
angles and the station's number) exactly as ``handeye capture --auto`` does
(:class:`handeye_cli.capture.loop.Capturer`); a station where the board is not found
is reported and passed.

Safety: nothing moves without ``execute``; a plan with refused stations does not start
unless ``skip_refused``; an arm that is not at the plan's start (:data:`START_TOLERANCE_MM`,
:data:`START_TOLERANCE_DEG`; on resume: within the plan's own limits) is refused unless the
caller asks and is told yes; the caller asks before the first move (``confirm``); Ctrl-C
or SIGTERM stop the arm (``stopJ``) and keep every sample; every call to the controller
has a bounded wait, and a stop the controller does not confirm is reported as such, with
the arm's last known state; a protective stop pauses the capture with its reason until it
is cleared on the pendant, then ur_rtde's control script is uploaded again and the
station tried again. ``resume`` skips the stations the session already holds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.capture.camera import CameraError, CameraSource, parse_camera_source
from handeye_cli.capture.loop import (
    CaptureIO,
    Capturer,
    CaptureSettings,
    Terminated,
    terminate_as_interrupt,
    tool_versions,
)
from handeye_cli.capture.mover import (
    DEFAULT_JOINT_ACCELERATION_DEG_S2,
    DEFAULT_JOINT_SPEED_DEG_S,
    DEFAULT_MAX_JOINT_MOVE_DEG,
    MAX_JOINT_ACCELERATION_DEG_S2,
    MAX_JOINT_MOVE_DEG,
    MAX_JOINT_SPEED_DEG_S,
    STOP_CONFIRMED,
    RobotMover,
    StationCheck,
    check_controller_version,
    import_rtde_control,
    lost_connection_message,
    move_time_s,
)
from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.capture.robot import RobotSource, RobotState, describe_state, import_rtde_receive
from handeye_cli.capture.view import LiveView
from handeye_cli.core.errors import DataError, Metavar, RobotConnectionError, SessionError, UsageError, option
from handeye_cli.core.geometry import pose_rotvec_from_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.plan import arm_order
from handeye_cli.core.records import record
from handeye_cli.io.board_file import load_board
from handeye_cli.io.plan_file import LoadedPlan, load_plan
from handeye_cli.io.session_writer import SessionWriter
from handeye_cli.pipeline.plan import PlanOutcome, plan_capture
from handeye_cli.pipeline.plan_request import PlanRequest, StationChain

Array = NDArray[np.float64]

#: Tries of one station when protective stops interrupt its move.
MAX_TRIES = 3
#: How long to wait for the still arm to settle at a station before passing it, seconds.
SETTLE_TIMEOUT_S = 30.0
#: The arm's TCP must be this near the plan's start pose before the arm moves through a
#: plan (a plan made for another start, cell or setup would send it elsewhere): in a
#: terminal the capture asks, without one it refuses. On resume the arm stands where the
#: last run left it: there it must be within the plan's own travel and rotation limits.
START_TOLERANCE_MM = 5.0
START_TOLERANCE_DEG = 2.0
#: ``StationCheck.refused_as`` of a station beyond the plan's own limits (never sent to the controller).
OUTSIDE_PLAN_LIMITS = "outside the plan's limits"


@record
class JointMotion:
    """How a planned capture moves the arm.

    Attributes
    ----------
    joint_speed_deg_s, joint_acceleration_deg_s2 : of every moveJ, in (0, :data:`MAX_JOINT_SPEED_DEG_S`]
        and (0, :data:`MAX_JOINT_ACCELERATION_DEG_S2`].
    max_joint_move_deg : refuse stations needing a larger move of any joint (a flip), in
        (0, :data:`MAX_JOINT_MOVE_DEG`].
    """

    joint_speed_deg_s: float = DEFAULT_JOINT_SPEED_DEG_S
    joint_acceleration_deg_s2: float = DEFAULT_JOINT_ACCELERATION_DEG_S2
    max_joint_move_deg: float = DEFAULT_MAX_JOINT_MOVE_DEG

    def __post_init__(self) -> None:
        for name, high in (("joint_speed_deg_s", MAX_JOINT_SPEED_DEG_S),
                           ("joint_acceleration_deg_s2", MAX_JOINT_ACCELERATION_DEG_S2),
                           ("max_joint_move_deg", MAX_JOINT_MOVE_DEG)):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= high):
                raise UsageError(f"{option(name)} must be a number in (0, {high:g}], got {value:g}")


@record
class PlannedCaptureSettings:
    """What ``handeye capture-plan`` was asked to do.

    Attributes
    ----------
    plan_file : the plan (``handeye plan``).
    io : the robot, the camera and session folder (needed with ``execute``), the board file
        (None for the plan's, else ./board.yaml; the session's on resume), ``resume`` (skip
        the stations the session holds), ``settle_s``, and the live view (only while
        executing; it never takes samples here).
    motion : the joint speed, acceleration and largest joint move.
    execute : move the arm; False is a dry run.
    skip_refused : move through the stations that passed when others were refused.

    Raises
    ------
    UsageError
        ``execute`` without a camera or session folder, a camera source that cannot be,
        ``resume`` or a live view without ``execute``.
    """

    plan_file: Path
    io: CaptureIO
    motion: JointMotion = field(default_factory=JointMotion)
    execute: bool = False
    skip_refused: bool = False

    def __post_init__(self) -> None:
        io = self.io
        if self.execute:
            if io.camera_source is None or io.out_dir is None:
                raise UsageError(f"{option('execute')} captures: give {option('camera_source', Metavar('SOURCE'))} "
                                 f"and {option('out_dir', Metavar('SESSION_DIR'))}")
            parse_camera_source(io.camera_source)
        elif io.resume:
            raise UsageError(f"{option('resume')} continues an executed plan: add {option('execute')}")
        elif io.view is not None:
            raise UsageError(f"{option('view')} shows a capture: add {option('execute')} (a dry run shows nothing)")


@record(frozen=False)
class PlannedCaptureReport:
    """How a planned capture ended.

    Attributes
    ----------
    checks : the controller's verdict on every station, in plan order.
    stopped : ``dry run``, ``plan done``, ``declined``, ``interrupted``, ``robot connection lost``,
        ``camera lost`` or ``write failed``.
    session_dir : the session folder (None for a dry run).
    samples_total, samples_added : samples in the session, and added by this run.
    missed : station numbers visited without a sample (board not found, arm would not settle).
    error : the message when the robot, the camera or the disk failed.
    """

    checks: list[StationCheck]
    stopped: str
    session_dir: Path | None = None
    samples_total: int = 0
    samples_added: int = 0
    missed: list[int] = field(default_factory=list)
    error: str | None = None


def _plan_board_file(plan: LoadedPlan, plan_file: Path) -> Path | None:
    """The board file the plan was made with, when it can be found (beside the plan, or here)."""
    name = plan.data.get("board_file")
    if not isinstance(name, str) or not name:
        return None
    for candidate in (plan_file.parent / name, Path(name)):
        if candidate.is_file():
            return candidate
    return None


def check_chain(mover: RobotMover, tcp_poses: Array, start_joints_rad: Array, max_joint_move_deg: float,
                outside_limits: Sequence[str | None] | None = None) -> list[StationCheck]:
    """The controller's checks of stations in the order the arm moves through them (nothing moves).

    Each station is checked from the joint angles of the last one that passed (the start
    joints for the first): the chain both ``handeye plan --check-on-robot`` and ``handeye
    capture-plan`` check, so that a plan that passed is a plan the capture accepts.

    Parameters
    ----------
    tcp_poses : (N, 6) the stations' TCP poses (gripper2base), in the order of the moves.
    start_joints_rad : (6,) the arm's joint angles now.
    outside_limits : (N,) per station, why it is beyond the plan's own limits, or None:
        such a station is refused without asking the controller (it is never sent).
    """
    checks = []
    previous = np.asarray(start_joints_rad, dtype=float)
    poses = np.asarray(tcp_poses, dtype=float).reshape(-1, 6)
    for k, pose in enumerate(poses):
        beyond = outside_limits[k] if outside_limits is not None else None
        if beyond is not None:
            checks.append(StationCheck(pose, None, None, beyond, OUTSIDE_PLAN_LIMITS))
            continue
        check = mover.check_station(pose, previous, max_joint_move_deg)
        checks.append(check)
        if check.joints_rad is not None and check.refused is None:
            previous = check.joints_rad
    return checks


def order_stations(mover: RobotMover, tcp_poses: Array, start_joints_rad: Array,
                   speed_rad_s: float = math.radians(DEFAULT_JOINT_SPEED_DEG_S),
                   acceleration_rad_s2: float = math.radians(DEFAULT_JOINT_ACCELERATION_DEG_S2)) -> list[int]:
    """A capture order for the arm: the least time of moveJ from the start joints.

    Each station's joint angles are the controller's inverse kinematics near the start
    joints (the arm's present configuration); the order is
    :func:`handeye_cli.core.plan.arm_order` of them (nearest neighbour, then 2-opt and
    Or-opt on the moves' time at ``speed_rad_s`` and ``acceleration_rad_s2``, each joint
    turned by whole turns near the station before, as the chain check's inverse kinematics
    returns it). Stations without a solution go last (the chain check refuses them).

    Returns
    -------
    list of N indices into ``tcp_poses``.
    """
    poses = np.asarray(tcp_poses, dtype=float).reshape(-1, 6)
    joints = [mover.check_station(pose, start_joints_rad, math.inf).joints_rad for pose in poses]
    reachable = [k for k, q in enumerate(joints) if q is not None]
    best = arm_order(start_joints_rad, np.array([joints[k] for k in reachable]).reshape(-1, 6), speed_rad_s,
                     acceleration_rad_s2)
    return [reachable[i] for i in best] + [k for k, q in enumerate(joints) if q is None]


def start_offset(plan: LoadedPlan, tcp_pose: Array) -> tuple[float, float]:
    """(mm, deg) from the plan's start pose to a TCP pose (6,): translation distance and rotation angle."""
    distance_m, angle_rad = transform_difference(transform_from_pose_rotvec(plan.start_tcp_pose),
                                                 transform_from_pose_rotvec(tcp_pose))
    return distance_m * 1000.0, math.degrees(angle_rad)


def away_from_start(plan: LoadedPlan, tcp_pose: Array, resume: bool) -> str | None:
    """Why the arm's TCP pose (6,) is too far from the plan's start to move through it, or None.

    Not resumed: more than :data:`START_TOLERANCE_MM` or :data:`START_TOLERANCE_DEG`
    from the start pose. Resumed: beyond the plan's own travel and rotation limits.
    """
    mm, deg = start_offset(plan, tcp_pose)
    if resume:
        problem = plan.limits.problems(transform_from_pose_rotvec(plan.start_tcp_pose),
                                       transform_from_pose_rotvec(tcp_pose)[None])[0]
        return None if problem is None else f"the arm's TCP is {problem}: not where a run of this plan leaves it"
    if mm <= START_TOLERANCE_MM and deg <= START_TOLERANCE_DEG:
        return None
    return (f"the arm's TCP is {mm:.1f} mm and {deg:.2f} deg from the plan's start pose (more than "
            f"{START_TOLERANCE_MM:g} mm or {START_TOLERANCE_DEG:g} deg): the plan was made from another pose, or for "
            "another cell or setup")


def dry_run_lines(checks: list[StationCheck], speed_rad_s: float, acceleration_rad_s2: float) -> list[str]:
    """One line per station (its verdict, largest joint move, time) and a summary line."""
    lines = []
    total_s = 0.0
    for k, check in enumerate(checks, start=1):
        if check.refused is not None:
            lines.append(f"  station {k:2d}: refused: {check.refused}")
            continue
        degrees, joint = check.largest_move
        seconds = move_time_s(math.radians(degrees), speed_rad_s, acceleration_rad_s2)
        total_s += seconds
        lines.append(f"  station {k:2d}: ok, largest joint move {degrees:5.1f} deg ({joint}), about {seconds:.1f} s")
    refused = sum(1 for c in checks if c.refused is not None)
    lines.append(f"{len(checks)} stations: {len(checks) - refused} can be reached, {refused} refused; "
                 f"the moves take about {total_s:.0f} s")
    return lines


def run_planned_capture(settings: PlannedCaptureSettings, echo: Callable[[str], None] = print,
                        confirm: Callable[[str], bool] | None = None) -> PlannedCaptureReport:
    """Check a plan on the controller (dry run) or move through it and capture (``execute``).

    Parameters
    ----------
    settings : what to do.
    echo : prints one status line.
    confirm : asked before the first move (the prompt); a False answer moves nothing.
        None moves without asking (the caller made sure that was wanted: ``--yes``).

    Raises
    ------
    UsageError, DataError
        Before anything moves: ``ur_rtde`` missing, bad options, a bad plan, an unreachable
        robot, refused stations (without ``skip_refused``), a session that contradicts the plan.
    """
    import_rtde_receive()
    import_rtde_control()
    plan = load_plan(settings.plan_file)
    speed = math.radians(settings.motion.joint_speed_deg_s)
    acceleration = math.radians(settings.motion.joint_acceleration_deg_s2)
    board_file = settings.io.board_file or _plan_board_file(plan, settings.plan_file)
    if settings.execute and not settings.io.resume:
        assert settings.io.out_dir is not None  # PlannedCaptureSettings checks it
        SessionWriter.check_new(settings.io.out_dir)
        board_file = board_file or Path("board.yaml")
        if not board_file.is_file():
            raise UsageError(f"board file {board_file} does not exist: pass {option('board_file', Metavar('FILE'))}")
    live_view = None
    if settings.io.view is not None:  # listens now (a taken port fails here, before anything moves)
        live_view = LiveView.bind(settings.io.view, settings.io.view_allow_remote, interactive=False)
    with NativeStderr() as native, terminate_as_interrupt():
        robot = RobotSource(settings.io.robot_host, native)
        mover = RobotMover(settings.io.robot_host, native)
        camera: CameraSource | None = None
        writer: SessionWriter | None = None
        try:
            robot.open()
            check_controller_version(robot.controller_version, settings.io.robot_host)
            mover.open()
            start = robot.read()
            if not np.all(np.isfinite(start.joints_rad)):
                raise RobotConnectionError(f"the controller at {settings.io.robot_host} reports no joint angles")
            checks = check_chain(mover, plan.tcp_poses, start.joints_rad, settings.motion.max_joint_move_deg,
                                 plan.outside_limits)
            mode = "checking on the controller" if settings.execute else "dry run (nothing moves)"
            echo(f"handeye capture-plan {__version__}: {settings.plan_file}, {len(checks)} stations, {plan.setup}; "
                 f"{mode} on {settings.io.robot_host}; joints at {settings.motion.joint_speed_deg_s:g} deg/s, "
                 f"{settings.motion.joint_acceleration_deg_s2:g} deg/s^2")
            offset_mm, offset_deg = start_offset(plan, start.tcp_pose)
            echo(f"the arm's TCP is {offset_mm:.1f} mm and {offset_deg:.2f} deg from the plan's start pose "
                 f"(allowed: {START_TOLERANCE_MM:g} mm, {START_TOLERANCE_DEG:g} deg)")
            away = away_from_start(plan, start.tcp_pose, settings.io.resume)
            for line in dry_run_lines(checks, speed, acceleration):
                echo(line)
            if not settings.execute:
                if away is not None:
                    echo(f"warning: {away}; moving through the plan would be asked first, and refused without "
                         "a terminal")
                echo(f"dry run: nothing moved; add {option('execute')} to move the arm through the stations and "
                     "capture")
                return PlannedCaptureReport(checks, "dry run")
            refused = [k for k, c in enumerate(checks, start=1) if c.refused is not None]
            if refused and not settings.skip_refused:
                beyond = sum(1 for c in checks if c.refused_as == OUTSIDE_PLAN_LIMITS)
                by_whom = "by the controller" if not beyond else (
                    "beyond the plan's own limits" if beyond == len(refused) else
                    f"({beyond} beyond the plan's own limits, {len(refused) - beyond} by the controller)")
                raise DataError(
                    f"{len(refused)} of {len(checks)} stations refused {by_whom} (station "
                    f"{', '.join(map(str, refused))}): nothing moved; plan again within the limits "
                    f"({option('workspace_m')}, {option('max_travel_m')}) or pass {option('skip_refused')}"
                )
            if away is not None:
                if confirm is None:
                    raise DataError(f"{away}: nothing moved; move the arm to the plan's start pose (start.tcp_pose) "
                                    "or plan again from where it is")
                if not confirm(f"{away}; move the arm through the plan from where it is anyway?"):
                    return PlannedCaptureReport(checks, "declined")
            out_dir = settings.io.out_dir
            assert settings.io.camera_source is not None and out_dir is not None  # PlannedCaptureSettings checks
            if settings.io.resume:
                writer = _open_session(out_dir, lambda: SessionWriter.resume(out_dir, plan.setup,
                                                                             settings.io.board_file))
            done = {s.station for s in writer.samples if s.station is not None} if writer is not None else set()
            todo = [k for k, c in enumerate(checks, start=1) if c.refused is None and k not in done]
            if done:
                echo(f"resumed: the session holds stations {', '.join(map(str, sorted(done)))}; {len(todo)} to go")
            if writer is not None and not todo:
                echo("every station of the plan is in the session: nothing to do")
                return _finish(PlannedCaptureReport(checks, "plan done", writer.root), writer)
            first = checks[todo[0] - 1]
            degrees, joint = first.largest_move
            prompt = (f"move the arm to station {todo[0]} ({degrees:.0f} deg at the {joint} joint, "
                      f"{settings.motion.joint_speed_deg_s:g} deg/s) and on through {len(todo)} stations?")
            if confirm is not None and not confirm(prompt):  # before any file is written or the camera opened
                return PlannedCaptureReport(checks, "declined", out_dir if writer is not None else None,
                                            len(writer.samples) if writer is not None else 0)
            camera = CameraSource(settings.io.camera_source, native, robot_host=settings.io.robot_host,
                                  options=settings.io.camera_options)
            camera.open()
            if writer is None:
                board_path = board_file
                assert board_path is not None  # checked above for a new session
                new_board = load_board(board_path)
                writer = _open_session(
                    out_dir, lambda: SessionWriter.create(out_dir, plan.setup, new_board, board_path))
            return _execute(settings, plan, checks, todo, robot, mover, camera, writer, echo, speed, acceleration,
                            live_view)
        finally:
            if live_view is not None:
                live_view.close()
            mover.close()
            robot.close()
            if camera is not None:
                camera.close()
            if writer is not None:
                writer.close()


def _open_session(root: Path, opener: Callable[[], SessionWriter]) -> SessionWriter:
    """Open (or create) the session folder, a disk error as one line."""
    try:
        return opener()
    except OSError as err:
        raise SessionError(f"cannot write the session in {root} ({err.strerror or err}): "
                           "check the folder's permissions and free space") from err


def _execute(settings: PlannedCaptureSettings, plan: LoadedPlan, checks: list[StationCheck], todo: list[int],
             robot: RobotSource, mover: RobotMover, camera: CameraSource, writer: SessionWriter,
             echo: Callable[[str], None], speed: float, acceleration: float,
             live_view: LiveView | None = None) -> PlannedCaptureReport:
    capture_settings = CaptureSettings(replace(settings.io, out_dir=writer.root), setup=plan.setup,
                                       count=len(writer.samples) + len(todo), auto=True)
    report = PlannedCaptureReport(checks, "plan done", writer.root)
    writer.begin_run({
        "mode": "planned", "plan": str(settings.plan_file), "robot_host": robot.host,
        "controller_version": robot.controller_version, "camera": camera.metadata(), "tools": tool_versions(),
        "settle_s": settings.io.settle_s, "joint_speed_deg_s": settings.motion.joint_speed_deg_s,
        "joint_acceleration_deg_s2": settings.motion.joint_acceleration_deg_s2, "count": capture_settings.count,
    })
    echo(f"session {writer.root}, {writer.setup}, board {writer.board.describe()}; {camera.describe()}")
    for note in camera.session_notes(writer.root):
        echo(note)
    if live_view is not None:
        live_view.start(camera, writer, capture_settings.count, echo)
        echo = live_view.echo  # every line from here on shows on the page too
        echo(live_view.describe())
    capturer = Capturer(capture_settings, robot, camera, writer, echo, live_view)
    try:
        for k in todo:
            _visit(k, len(checks), checks[k - 1], capturer, robot, mover, echo, speed, acceleration, report)
    except (KeyboardInterrupt, Terminated):
        report.stopped = "interrupted"
        if mover.last_stop == STOP_CONFIRMED:
            echo("interrupted: the arm was stopped (stopJ); every sample is kept")
        elif mover.last_stop is None:
            echo("interrupted between moves (the arm had arrived at its station); every sample is kept")
        else:
            report.error = (f"interrupted, and the stop (stopJ) was not confirmed ({mover.last_stop}): check the "
                            f"arm on the pendant; its last known state: {describe_state(robot.last_state)}")
    except RobotConnectionError as err:
        report.stopped = "robot connection lost"
        report.error = lost_connection_message(err, mover, describe_state(robot.last_state), "the stop (stopJ)")
    except CameraError as err:
        report.stopped, report.error = "camera lost", str(err)
    except OSError as err:
        report.stopped = "write failed"
        report.error = f"cannot write to {writer.root} ({err.strerror or err}); the last sample was not saved"
    return _finish(report, writer)


def _finish(report: PlannedCaptureReport, writer: SessionWriter) -> PlannedCaptureReport:
    try:
        writer.end_run(report.stopped)
    except OSError:
        pass
    report.samples_total = len(writer.samples)
    report.samples_added = writer.samples_this_run()
    return report


def _visit(k: int, n: int, check: StationCheck, capturer: Capturer, robot: RobotSource, mover: RobotMover,
           echo: Callable[[str], None], speed: float, acceleration: float, report: PlannedCaptureReport) -> None:
    """Move to station ``k``, wait until still, take its sample (protective stops pause it)."""
    assert check.joints_rad is not None
    for attempt in range(1, MAX_TRIES + 1):
        state = robot.read()
        joint_move = float(np.max(np.abs(check.joints_rad - state.joints_rad)))
        echo(f"station {k}/{n}: moving ({math.degrees(joint_move):.1f} deg at the most)")
        outcome = mover.move_joints(check.joints_rad, speed, acceleration, robot, joint_move,
                                    watch=lambda state: capturer.live_view.robot(_category(state), state))
        if outcome.arrived:
            break
        echo(f"station {k}/{n}: the arm stopped: {outcome.reason}")
        _wait_until_cleared(robot, mover, echo)
        if attempt == MAX_TRIES:
            echo(f"station {k}/{n}: passed after {MAX_TRIES} interrupted moves")
            report.missed.append(k)
            return
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    while True:
        state = robot.read()
        category = capturer.update(state)
        if category == "ready":
            break
        if category.startswith("blocked:") or time.monotonic() > deadline:
            echo(f"station {k}/{n}: no sample: " + (category[8:] if category.startswith("blocked:")
                                                    else "the arm did not settle"))
            report.missed.append(k)
            return
        time.sleep(0.005)
    if capturer.attempt(state, station=k) is None:
        report.missed.append(k)


def _category(state: RobotState) -> str:
    """The live view's word for a state read during a move: blocked, moving or settling."""
    blocker = state.blocker()
    if blocker is not None:
        return f"blocked:{blocker}"
    return "moving" if state.moving else "settling"


def _wait_until_cleared(robot: RobotSource, mover: RobotMover, echo: Callable[[str], None]) -> None:
    """Pause until the arm is out of its stop, then restart the control script."""
    state = robot.read()
    if state.blocker() is not None:
        echo("paused: clear the stop on the pendant; the capture goes on by itself (Ctrl-C ends it, "
             "keeping every sample)")
        while robot.read().blocker() is not None:
            time.sleep(0.05)
        echo("the stop is cleared: going on")
    if not mover.recover():
        raise RobotConnectionError(
            f"the control script on {robot.host} did not start again after the stop: check the pendant"
        )


def plan_on_robot(request: PlanRequest, host: str, max_joint_move_deg: float = DEFAULT_MAX_JOINT_MOVE_DEG
                  ) -> PlanOutcome:
    """``handeye plan --robot HOST --check-on-robot``: plan from the arm's pose, the chosen stations checked by it.

    The start pose is the TCP pose the controller reports. The stations the plan chooses
    are put in an order for the arm (:func:`order_stations`: the least time of the moves
    from the arm's present joints at the default joint speed and acceleration) and checked
    on the controller as the chain ``handeye capture-plan`` will check and move through
    (:func:`check_chain`: safety limits, inverse kinematics from the station before, no
    joint turning more than ``max_joint_move_deg``); the plan takes that order, and refused stations are replaced
    by the next best until the chain passes (:func:`handeye_cli.pipeline.plan.plan_capture`
    with a ``station_chain``). Nothing moves.

    Raises
    ------
    MissingExtraError, RobotConnectionError
        ur_rtde missing; the robot unreachable, not in remote control, moving, stopped, or
        not answering (every call has a bounded wait).
    UsageError, DataError
        As :func:`handeye_cli.pipeline.plan.plan_capture`.
    """
    import_rtde_receive()
    import_rtde_control()
    with NativeStderr() as native:
        robot = RobotSource(host, native)
        mover = RobotMover(host, native)
        try:
            robot.open()
            check_controller_version(robot.controller_version, host)
            state = robot.read()
            blocker = state.blocker()
            if blocker is not None or state.moving:
                raise RobotConnectionError(f"the robot at {host} is {blocker or 'moving'}: plan from a still, "
                                           "enabled arm")
            mover.open()
            start_joints = state.joints_rad.copy()

            def chain(gripper2base: Array) -> StationChain:
                poses = pose_rotvec_from_transform(gripper2base)
                order = order_stations(mover, poses, start_joints)
                checks = check_chain(mover, poses[order], start_joints, max_joint_move_deg)
                return StationChain(order, [c.refused_as for c in checks])

            outcome = plan_capture(replace(request, start_tcp_pose=state.tcp_pose.copy(), station_chain=chain))
            outcome.notes.insert(0, f"start pose read from {host}: " + ",".join(f"{v:.6f}" for v in state.tcp_pose))
            return outcome
        finally:
            mover.close()
            robot.close()
