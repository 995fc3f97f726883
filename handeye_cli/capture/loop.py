"""``handeye capture``: the capture loop over a live UR arm, a camera and a session folder.

:func:`run_capture` opens the camera (:mod:`handeye_cli.capture.camera`), the robot
(:mod:`handeye_cli.capture.robot`) and the session folder
(:class:`handeye_cli.io.session_writer.SessionWriter`, which describes the files), then samples:

``auto``
    Take a sample whenever the arm has been still for ``settle_s`` seconds of
    controller time after moving at least ``min_rotation_deg`` degrees or
    ``min_translation_mm`` millimetres from the last sample, until ``count`` samples.
Interactive
    Enter captures, ``u`` undoes the last sample this run took (never one of an earlier
    run: :meth:`~handeye_cli.io.session_writer.SessionWriter.undo`), ``q`` finishes
    (:mod:`handeye_cli.capture.terminal`).

No sample is taken while the arm moves or is in a protective or emergency stop (the
reason is printed), nor when the board is not found in the image. A status line per
sample gives the corners found, the pose spread so far and a hint for the next pose
(:mod:`handeye_cli.core.coverage`). A lost robot connection stops the capture cleanly:
every sample taken is kept, the session stays readable, and the error says so (there
is no automatic reconnection; rerun with ``resume``).

With ``view`` (``--view``) the loop feeds the live view's page (:mod:`handeye_cli.capture.view`)
and reads its take and undo as keys, beside the terminal's.
"""

from __future__ import annotations

import math
import platform
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.capture.camera import CameraError, CameraSource, parse_camera_source
from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.capture.robot import RobotSource, RobotState, import_rtde_receive
from handeye_cli.capture.terminal import TerminalKeys, sample_status_line
from handeye_cli.capture.view import CaptureHooks, LiveView
from handeye_cli.core.coverage import ViewGeometry, hint_camera, pose_spread, view_from_target2cam
from handeye_cli.core.errors import Metavar, RobotConnectionError, SessionError, UsageError, option
from handeye_cli.core.geometry import rotation_angle, transform_from_pose_rotvec
from handeye_cli.core.model import Detection
from handeye_cli.core.records import record
from handeye_cli.io.board_file import load_board
from handeye_cli.io.session_writer import RobotReading, Sample, SessionWriter
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam

Array = NDArray[np.float64]

#: While settling the pose may drift by at most this much (metres, radians).
SETTLE_DRIFT_M = 2e-4
SETTLE_DRIFT_RAD = math.radians(0.05)


@record
class CaptureIO:
    """What a capture (``handeye capture`` or ``capture-plan``) talks to and writes.

    Attributes
    ----------
    robot_host : controller address.
    camera_source : the camera as given (:func:`handeye_cli.capture.camera.parse_camera_source`);
        None only for a planned dry run.
    camera_options : ``KEY=VALUE`` settings of a device camera (:mod:`handeye_cli.capture.cameras`).
    out_dir : the session folder; None only for a planned dry run.
    board_file : the board file; None to use ``board.yaml`` (of the session when resuming).
    resume : append to an existing session.
    settle_s : controller seconds the arm must be still before a sample (>= 0).
    view : (host, port) to serve the live view on (port 0: a free one); None for none.
    view_allow_remote : the live view takes and undoes samples for any host, not only 127.0.0.1.
    """

    robot_host: str
    camera_source: str | None = None
    out_dir: Path | None = None
    board_file: Path | None = None
    resume: bool = False
    settle_s: float = 1.0
    view: tuple[str, int] | None = None
    view_allow_remote: bool = False
    camera_options: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise UsageError(f"{option('settle_s')} must be a number of seconds >= 0, got {self.settle_s:g}")


@record
class CaptureSettings:
    """What ``handeye capture`` was asked to do.

    Attributes
    ----------
    io : the robot, camera, session folder (both needed) and live view.
    setup : ``eye-in-hand`` / ``eye-to-hand``; None for the default (or the session's).
    count : stop when the session holds this many samples (resumed ones included).
    auto : capture automatically instead of on Enter.
    min_rotation_deg, min_translation_mm : in auto mode, the motion since the last
        sample needed before the next (either suffices), each >= 0.
    """

    io: CaptureIO
    setup: str | None = None
    count: int = 15
    auto: bool = False
    min_rotation_deg: float = 5.0
    min_translation_mm: float = 25.0

    def __post_init__(self) -> None:
        if self.io.camera_source is None or self.io.out_dir is None:
            raise UsageError(f"a capture needs a camera and a session folder: give "
                             f"{option('camera_source', Metavar('SOURCE'))} and "
                             f"{option('out_dir', Metavar('SESSION_DIR'))}")
        if self.count < 1:
            raise UsageError(f"{option('count')} must be at least 1, got {self.count}")
        motion = (self.min_rotation_deg, self.min_translation_mm)
        if not all(math.isfinite(v) and v >= 0 for v in motion):
            raise UsageError(f"the minimum motion must be two numbers >= 0 (degrees, millimetres), got "
                             f"{motion[0]:g}, {motion[1]:g}: check {option('min_rotation_deg')}")


@record(frozen=False)
class CaptureReport:
    """How a capture ended.

    Attributes
    ----------
    session_dir : the session folder.
    samples_total : samples in the session now.
    samples_added : samples this run added (after undos).
    stopped : ``count reached``, ``finished``, ``interrupted``, ``robot connection lost``,
        ``camera lost`` or ``write failed``.
    error : the message when the robot, the camera or the disk failed.
    """

    session_dir: Path
    samples_total: int
    samples_added: int
    stopped: str
    error: str | None = None


class Terminated(Exception):
    """SIGTERM arrived: finish like Ctrl-C."""


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Capturer:
    """The capture loop over an open robot, camera and session."""

    def __init__(self, settings: CaptureSettings, robot: RobotSource, camera: CameraSource,
                 writer: SessionWriter, echo: Callable[[str], None], live_view: CaptureHooks | None = None) -> None:
        self.settings = settings
        self.robot = robot
        self.camera = camera
        self.writer = writer
        self.echo = echo
        self.live_view = live_view or CaptureHooks()  # the base class ignores everything (no --view)
        self.detector = BoardDetector(writer.board)
        self.still_since: float | None = None  # controller time the arm became still
        self.still_pose: Array | None = None
        self.armed = True  # auto: the arm moved since the last attempt
        self.category: str | None = None  # last printed robot state

    def update(self, state: RobotState) -> str:
        """Track stillness; return ``blocked:<why>``, ``moving``, ``settling`` or ``ready`` (and tell the view)."""
        blocker = state.blocker()
        if blocker is not None or state.moving:
            self.still_since = None
            if state.moving:
                self.armed = True
            category = f"blocked:{blocker}" if blocker else "moving"
        else:
            if self.still_since is None or self.still_pose is None or _drifted(self.still_pose, state.tcp_pose):
                self.still_since = state.controller_time
                self.still_pose = state.tcp_pose
            settled = state.controller_time - self.still_since >= self.settings.io.settle_s
            category = "ready" if settled else "settling"
        if category != self.category and category != "settling":
            if category.startswith("blocked:"):
                self.echo(f"robot: {category[8:]}")
            elif not self.settings.auto:  # auto mode prints only what stops it
                self.echo("robot: moving" if category == "moving" else "robot: still")
        if category != "settling":
            self.category = category
        self.live_view.robot(category, state)
        return category

    def motion_since_last(self, state: RobotState) -> tuple[float, float] | None:
        """(degrees, mm) from the last sample's pose, or None without samples."""
        if not self.writer.samples:
            return None
        metres, radians = _pose_distance(self.writer.samples[-1].tcp_pose, state.tcp_pose)
        return math.degrees(radians), metres * 1000.0

    def far_enough(self, state: RobotState) -> bool:
        motion = self.motion_since_last(state)
        if motion is None:
            return True
        return motion[0] >= self.settings.min_rotation_deg or motion[1] >= self.settings.min_translation_mm

    def attempt(self, state: RobotState, station: int | None = None) -> Sample | None:
        """Take an image after ``state`` (still, unblocked), check, detect, commit (as plan ``station``)."""
        decided = time.monotonic()
        frame = self.camera.fresh_frame(after=decided)
        after = self.robot.read()
        if after.blocker() or after.moving or _drifted(state.tcp_pose, after.tcp_pose):
            self.echo("not saved: the arm moved while the image was taken; hold still")
            return None
        image = frame.image
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        name = self.writer.next_image_name()
        outcome = self.detector.detect(gray, name)
        if outcome.detection is None:
            self.echo(f"not saved: board not found ({outcome.reason}); bring the whole board into view")
            return None
        ok, png = cv2.imencode(".png", image)
        if not ok:  # pragma: no cover - PNG encoding of a uint8 image does not fail
            raise SessionError("cannot encode the camera image as PNG")
        corners = len(outcome.detection.corner_ids)
        view = view_geometry(outcome.detection, (gray.shape[1], gray.shape[0]))
        note = ""
        motion = self.motion_since_last(after)
        if not self.settings.auto and motion is not None and not self.far_enough(after):
            note = f" (only {motion[0]:.1f} deg, {motion[1]:.1f} mm from the last sample: it adds little)"
        reading = RobotReading(after.tcp_pose, after.controller_time, after.joints_rad)
        sample = self.writer.add(png.tobytes(), reading, frame.host_time, corners, view, station)
        self.live_view.sample_added(self.writer.samples, image, outcome.detection)
        self.echo(self.status_line(sample) + note)
        return sample

    def status_line(self, sample: Sample) -> str:
        samples = self.writer.samples
        spread = pose_spread(transform_from_pose_rotvec(np.array([s.tcp_pose for s in samples])),
                             [s.view for s in samples])
        return sample_status_line(len(samples), self.settings.count, sample.image, sample.corners,
                                  self.writer.board.corner_count, spread)

    def done(self) -> bool:
        return len(self.writer.samples) >= self.settings.count

    def run_auto(self) -> str:
        announced_close = False
        while not self.done():
            self.camera.check()
            state = self.robot.read()
            category = self.update(state)
            if category == "moving":
                announced_close = False
            if category == "ready" and self.armed:
                if self.far_enough(state):
                    self.attempt(state)
                    self.armed = False
                elif not announced_close:
                    degrees, mm = self.motion_since_last(state) or (0.0, 0.0)
                    self.echo(f"still, but only {degrees:.1f} deg and {mm:.1f} mm from the last sample (the minimum "
                              f"motion is {self.settings.min_rotation_deg:g} deg or "
                              f"{self.settings.min_translation_mm:g} mm): move further")
                    announced_close = True
                    self.armed = False
            time.sleep(0.005)
        return "count reached"

    def run_interactive(self, keys: TerminalKeys) -> str:
        pending: float | None = None  # host time Enter was pressed, while waiting to settle
        while not self.done():
            self.camera.check()
            state = self.robot.read()
            category = self.update(state)
            if pending is not None:
                if category.startswith("blocked:"):
                    self.echo(f"no capture: {category[8:]}")
                    pending = None
                elif category == "moving":
                    self.echo(f"no capture: the arm is moving ({state.linear_speed * 1000:.1f} mm/s, "
                              f"{math.degrees(state.angular_speed):.1f} deg/s): wait until it stops")
                    pending = None
                elif category == "ready":
                    self.attempt(state)
                    pending = None
                elif time.monotonic() - pending > self.settings.io.settle_s + 10.0:
                    self.echo("no capture: the arm did not settle; press Enter again when it is still")
                    pending = None
            for key in keys.read(0.01) + self.live_view.keys():  # the live view's take/undo arrive as keys
                if key in "\r\n":
                    if pending is None:
                        pending = time.monotonic()
                elif key in "uU":
                    removed = self.writer.undo()
                    if removed is None:
                        self.echo("nothing to undo in this run")
                    else:
                        self.live_view.samples_changed(self.writer.samples)
                        self.echo(f"removed {removed.image} ({len(self.writer.samples)} samples left)")
                elif key in "qQ":
                    return "finished"
        return "count reached"


def _pose_distance(pose_a: Array, pose_b: Array) -> tuple[float, float]:
    """(metres, radians) between two UR poses (x, y, z, rx, ry, rz)."""
    a = transform_from_pose_rotvec(pose_a)
    b = transform_from_pose_rotvec(pose_b)
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(rotation_angle(a[:3, :3].T @ b[:3, :3]))


def _drifted(pose_a: Array, pose_b: Array) -> bool:
    """True when two poses differ by more than the settling tolerance."""
    metres, radians = _pose_distance(pose_a, pose_b)
    return metres > SETTLE_DRIFT_M or radians > SETTLE_DRIFT_RAD


def view_geometry(detection: Detection, image_size: tuple[int, int]) -> ViewGeometry | None:
    """How the board is seen in one image, for hints only; None when no board pose is found.

    The intrinsics are not known while capturing: the pose comes from the approximate
    pinhole camera :func:`handeye_cli.core.coverage.hint_camera`.

    Parameters
    ----------
    detection : the board corners found in the image.
    image_size : (width, height) of the image, pixels.
    """
    try:
        target2cam, _ = estimate_target2cam(detection, hint_camera(image_size))
    except (ValueError, cv2.error):
        return None
    return view_from_target2cam(target2cam, detection.object_points)


def tool_versions() -> dict[str, str]:
    """Versions of the tools that wrote a session."""
    from importlib import metadata

    try:
        ur_rtde_version = metadata.version("ur_rtde")
    except metadata.PackageNotFoundError:
        ur_rtde_version = "unknown"
    return {"handeye": __version__, "ur_rtde": ur_rtde_version, "opencv": cv2.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def resolve_board_file(settings: CaptureSettings) -> Path:
    """The board file to use for a new session."""
    if settings.io.board_file is not None:
        if not settings.io.board_file.is_file():
            raise UsageError(f"board file {settings.io.board_file} does not exist")
        return settings.io.board_file
    default = Path("board.yaml")
    if default.is_file():
        return default
    raise UsageError(f"no board file given and no board.yaml in the current folder: pass "
                     f"{option('board_file', Metavar('FILE'))}")


def run_capture(settings: CaptureSettings, echo: Callable[[str], None] = print,
                keys: TerminalKeys | None = None) -> CaptureReport:
    """Capture a session: open camera and robot, then sample until done, lost or stopped.

    Parameters
    ----------
    settings : what to do.
    echo : prints one status line.
    keys : the key source for interactive mode (default: the terminal on stdin).

    Returns
    -------
    CaptureReport; ``error`` is set when the robot or camera was lost (every sample
    taken is kept and the session stays readable).

    Raises
    ------
    UsageError, DataError
        Before anything is written: ``ur_rtde`` (the ``ur`` extra) not installed, bad
        options, an existing session without ``resume``, a ``view`` address that cannot
        be listened on, an unreachable robot, a camera that cannot be opened.
    """
    import_rtde_receive()  # first: without the ur extra no option or file is worth checking
    root, source = settings.io.out_dir, settings.io.camera_source
    assert root is not None and source is not None  # CaptureSettings checks them
    board_file: Path | None = None
    if settings.io.resume:
        resumed = SessionWriter.resume(root, settings.setup, settings.io.board_file)
        resumed.close()  # reopened below, after the hardware is up
        if len(resumed.samples) >= settings.count:
            raise UsageError(f"{root} already holds {len(resumed.samples)} samples "
                             f"({option('count', settings.count)}): raise {option('count')} to add more")
    else:
        SessionWriter.check_new(root)
        board_file = resolve_board_file(settings)
        board = load_board(board_file)
    parse_camera_source(source)
    if keys is None and not settings.auto:
        keys = TerminalKeys()
    if keys is not None and not settings.auto:
        keys.check_terminal()  # before anything is opened or written
    live_view = None
    if settings.io.view is not None:  # listens now (a taken port fails here); serves once the session is open
        live_view = LiveView.bind(settings.io.view, settings.io.view_allow_remote, interactive=not settings.auto)
    with NativeStderr() as native, terminate_as_interrupt():
        camera = CameraSource(source, native, robot_host=settings.io.robot_host, options=settings.io.camera_options)
        robot = RobotSource(settings.io.robot_host, native)
        writer: SessionWriter | None = None
        try:
            camera.open()
            robot.open()
            try:
                if settings.io.resume:
                    writer = SessionWriter.resume(root, settings.setup, settings.io.board_file)
                else:
                    assert board_file is not None  # set above for a new session
                    writer = SessionWriter.create(root, settings.setup or "eye-in-hand", board, board_file)
            except OSError as err:
                raise SessionError(f"cannot write the session in {root} ({err.strerror or err}): check the folder's "
                                   "permissions and free space") from err
            return _capture_with(settings, robot, camera, writer, echo, keys, live_view)
        finally:
            if live_view is not None:
                live_view.close()
            robot.close()
            camera.close()
            if writer is not None:
                writer.close()


def _capture_with(settings: CaptureSettings, robot: RobotSource, camera: CameraSource, writer: SessionWriter,
                  echo: Callable[[str], None], keys: TerminalKeys | None, live_view: LiveView | None) -> CaptureReport:
    writer.begin_run({
        "mode": "auto" if settings.auto else "interactive", "robot_host": robot.host,
        "controller_version": robot.controller_version, "camera": camera.metadata(), "tools": tool_versions(),
        "settle_s": settings.io.settle_s,
        "min_motion": {"rotation_deg": settings.min_rotation_deg, "translation_mm": settings.min_translation_mm},
        "count": settings.count})
    state = "resumed with " + _plural(len(writer.samples), "sample") if settings.io.resume else "new"
    echo(f"handeye capture {__version__}: {robot.describe()}, {camera.describe()}")
    echo(f"session {writer.root} ({state}), {writer.setup}, board {writer.board.describe()}")
    for note in camera.session_notes(writer.root):
        echo(note)
    for orphan in writer.orphans:
        echo(f"note: images/{orphan} has no row in robot.csv (left by an interrupted capture): ignored")
    if live_view is not None:
        live_view.start(camera, writer, settings.count, echo)
        echo = live_view.echo  # every line from here on shows on the page too
        echo(live_view.describe())
    if settings.auto:
        echo(f"auto: a sample whenever the arm has been still for {settings.io.settle_s:g} s after moving "
             f"{settings.min_rotation_deg:g} deg or {settings.min_translation_mm:g} mm; "
             f"{settings.count} samples wanted")
    else:
        echo(f"interactive: Enter captures, u undoes the last sample, q finishes; {settings.count} samples wanted")
    capturer = Capturer(settings, robot, camera, writer, echo, live_view)
    error: str | None = None
    try:
        if settings.auto:
            stopped = capturer.run_auto()
        else:
            assert keys is not None
            with keys:
                stopped = capturer.run_interactive(keys)
    except (KeyboardInterrupt, Terminated):
        stopped = "interrupted"
    except RobotConnectionError as err:
        stopped, error = "robot connection lost", str(err)
    except CameraError as err:
        stopped, error = "camera lost", str(err)
    except OSError as err:  # the disk: full, removed, read-only
        stopped = "write failed"
        error = f"cannot write to {writer.root} ({err.strerror or err}); the last sample was not saved"
    try:
        writer.end_run(stopped)
    except OSError:
        pass  # session.yaml keeps the state of the last committed sample
    return CaptureReport(writer.root, len(writer.samples), writer.samples_this_run(), stopped, error)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"
