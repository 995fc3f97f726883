"""Moving the arm through ``ur_rtde``'s control interface, carefully.

:class:`RobotMover` wraps ``rtde_control.RTDEControlInterface`` (which uploads ur_rtde's
control script to the controller through its script port 30003, after checking through
the dashboard server on port 29999 that the robot is in remote control). It offers what
a planned capture needs and nothing else:

- :meth:`RobotMover.check_station`: the controller's own checks of a TCP pose, without
  moving: ``isPoseWithinSafetyLimits``, ``getInverseKinematicsHasSolution`` then
  ``getInverseKinematics`` from the previous station's joint angles (so the solution
  stays on the arm's current configuration branch), and the joint move from there.
- :meth:`RobotMover.move_joints`: an asynchronous ``moveJ`` to the checked joint angles,
  watched through the receive interface until the arm is there; Ctrl-C (or SIGTERM)
  stops the arm with ``stopJ`` before it is passed on; a protective stop ends the move
  with its reason.
- :meth:`RobotMover.move_linear`: the same for an asynchronous ``moveL`` of the TCP in a
  straight line (the touch test, :mod:`handeye_cli.capture.touch`), stopped with ``stopL``;
  :meth:`RobotMover.tcp_offset`: the controller's active TCP (``getTCPOffset``).
- :meth:`RobotMover.recover`: after a protective stop has been cleared, the control
  script is uploaded again (``reuploadScript``).

Every value is checked right before it is handed to ``ur_rtde`` (:func:`checked_pose`,
:func:`checked_joints`, :func:`checked_rate`): finite, a TCP pose within
:data:`handeye_cli.core.plan.MAX_TCP_DISTANCE_M` of the base with a rotation vector
within 2 pi, joint angles within :data:`MAX_JOINT_ANGLE_RAD`, speeds and accelerations
within the limits below. The planned capture checks the plan where it is read
(:func:`handeye_cli.io.plan_file.load_plan`), so a value that fails here is a bug
upstream: :class:`UnsafeCommandError` is raised and nothing is sent.

Every call that waits for the controller runs through
:class:`handeye_cli.capture.robot.BoundedCalls` with a named timeout
(:data:`COMMAND_TIMEOUT_S`, :data:`STOP_MARGIN_S`, :data:`CLOSE_TIMEOUT_S`): ``ur_rtde``
itself waits up to 300 s for a command, and for ever for ``stopJ`` or ``stopScript`` while
it tries to reconnect to a controller that froze (seen in a backtrace). Once a call was
given up on, the connection is not used again; :meth:`RobotMover.stop` says whether the
stop was confirmed, so that the capture never claims a stop it could not send.

Facts about ``ur_rtde`` 1.6.5 relied on: ``getInverseKinematics`` without a solution
stops the control script on a real controller (a script runtime error), so
``getInverseKinematicsHasSolution`` is always asked first (PolyScope >= 5.10 / 3.15);
commands return False while the arm is in a protective stop; ``moveJ`` with
``asynchronous=True`` returns as soon as the controller has accepted it; the commands,
``stopScript`` and ``disconnect`` release the GIL while they wait (so a thread can time
them out); the constructor does not (see :mod:`handeye_cli.capture.robot`: the
controller is asked over a connection of our own, with a timeout, right before it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.capture.robot import BoundedCalls, RobotSource, RobotState, query_controller_version
from handeye_cli.core.errors import MissingExtraError, RobotConnectionError, option
from handeye_cli.core.geometry import transform_difference, transform_from_pose_rotvec
from handeye_cli.core.plan import MAX_JOINT_ANGLE_RAD, move_times_s, pose_problem
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Conservative defaults of a planned capture's moves (UR's own moveJ defaults: 60 deg/s, 80 deg/s^2).
DEFAULT_JOINT_SPEED_DEG_S = 20.0
DEFAULT_JOINT_ACCELERATION_DEG_S2 = 40.0
#: The largest joint speed and acceleration accepted (ur_rtde refuses more than 3.14 rad/s, 40 rad/s^2).
MAX_JOINT_SPEED_DEG_S = 180.0
MAX_JOINT_ACCELERATION_DEG_S2 = 1000.0
#: The deceleration of a stop (Ctrl-C), rad/s^2 (ur_rtde's stopJ default 2.0).
STOP_DECELERATION_RAD_S2 = 2.0
#: A station whose joint solution needs a larger move of any joint than this is refused by
#: default: a configuration flip (wrist or elbow) that would swing the arm and its cables.
DEFAULT_MAX_JOINT_MOVE_DEG = 120.0
#: The largest such move a caller may allow: a whole turn.
MAX_JOINT_MOVE_DEG = 360.0
#: Without remote control or the inverse-kinematics check: the plan's program on the pendant.
URSCRIPT_INSTEAD = f"({option('urscript')} of handeye plan) with an automatic capture ({option('auto')})"
#: The arm is at a station when every joint is within this of its target, radians.
ARRIVED_RAD = math.radians(0.05)
#: A move may take this much longer than the trapezoid predicts (speed scaling on the pendant).
MOVE_TIMEOUT_FACTOR = 3.0
MOVE_TIMEOUT_MARGIN_S = 10.0
#: How long the control script may take to run after it is uploaded again (ur_rtde's own wait: 5 s).
SCRIPT_START_TIMEOUT_S = 5.0
#: Longest wait for a command's answer (a safety check, inverse kinematics, an asynchronous
#: moveJ being accepted, isProgramRunning), seconds: each takes a few control cycles; a
#: controller that froze or went away is noticed by ur_rtde after 2.5 s at the earliest.
COMMAND_TIMEOUT_S = 3.0
#: A synchronous stopJ returns once the arm is at rest: it may take the deceleration time
#: from the last move's speed (speed / STOP_DECELERATION_RAD_S2) plus this, seconds.
STOP_MARGIN_S = 2.0
#: Longest wait for stopScript and disconnect when closing, seconds.
CLOSE_TIMEOUT_S = 3.0
#: :attr:`RobotMover.last_stop` of a stop the controller confirmed (the arm reported still after it).
STOP_CONFIRMED = "confirmed"
#: The largest TCP speed and acceleration of a moveL accepted (ur_rtde refuses more than 3 m/s, 150 m/s^2).
MAX_LINEAR_SPEED_M_S = 0.25
MAX_LINEAR_ACCELERATION_M_S2 = 1.0
#: The deceleration of a stop after a moveL (Ctrl-C), m/s^2 (ur_rtde's stopL default 10).
STOP_LINEAR_DECELERATION_M_S2 = 1.0
#: The arm is at a moveL's target when its TCP is within these of it (metres, radians).
ARRIVED_M = 1e-4
JOINT_NAMES = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")


class UnsafeCommandError(RuntimeError):
    """A value about to be sent to the controller is outside physical bounds (nothing was sent).

    Not a user error: the values come from checked plans and the controller's own answers,
    so this is a bug upstream of :class:`RobotMover` (it shows as an internal error).
    """


def checked_pose(pose: Array, what: str) -> list[float]:
    """A TCP pose (6,) about to be sent, as floats; :class:`UnsafeCommandError` beyond physical bounds."""
    values = np.asarray(pose, dtype=float).reshape(-1)
    problem = pose_problem(values)
    if problem is not None:
        raise UnsafeCommandError(f"refusing to send {what}: the TCP pose {values.tolist()} {problem}")
    return [float(v) for v in values]


def checked_joints(joints_rad: Array, what: str) -> list[float]:
    """Joint angles (6,) about to be sent, as floats; :class:`UnsafeCommandError` unless finite and within +-360 deg."""
    values = np.asarray(joints_rad, dtype=float).reshape(-1)
    if values.shape != (6,) or not np.all(np.isfinite(values)) or np.any(np.abs(values) > MAX_JOINT_ANGLE_RAD):
        raise UnsafeCommandError(f"refusing to send {what}: joint angles {values.tolist()} rad are not 6 finite "
                                 f"numbers within +-{MAX_JOINT_ANGLE_RAD:g}")
    return [float(v) for v in values]


def checked_rate(value: float, high: float, what: str) -> float:
    """A speed, acceleration or deceleration about to be sent; :class:`UnsafeCommandError` unless in (0, high]."""
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v <= high):
        raise UnsafeCommandError(f"refusing to send {what}: {v!r} is not a number in (0, {high:g}]")
    return v


def import_rtde_control() -> ModuleType:
    """``rtde_control``, or a one-line error naming the ``ur`` extra."""
    try:
        import rtde_control
    except ImportError as err:
        absent = isinstance(err, ModuleNotFoundError) and err.name == "rtde_control"
        raise MissingExtraError("ur", "moving the arm", "the ur_rtde robot client",
                                None if absent else str(err)) from err
    return rtde_control


def check_controller_version(version: str | None, host: str) -> None:
    """Refuse controllers whose control script lacks the inverse-kinematics check (PolyScope < 5.10 / 3.15).

    ur_rtde's control script only has ``get_inverse_kin_has_solution`` from PolyScope 5.10
    (e-Series) and 3.15 (CB3) on; before, the check answers with a stale register, and
    ``get_inverse_kin`` without a solution stops the script. An unknown version passes.

    Raises
    ------
    RobotConnectionError
        The version is known and too old.
    """
    if version is None:
        return
    try:
        major, minor = (int(part) for part in version.split(".")[:2])
    except ValueError:
        return
    if (major >= 5 and (major, minor) < (5, 10)) or (major == 3 and minor < 15) or major < 3:
        raise RobotConnectionError(
            f"the controller at {host} runs PolyScope {version}: a planned capture needs 5.10 or later (e-Series) "
            "or 3.15 or later (CB3) for the controller's inverse-kinematics check; update PolyScope, or run the "
            f"plan's URScript program {URSCRIPT_INSTEAD}"
        )


def move_time_s(joint_move_rad: float, speed_rad_s: float, acceleration_rad_s2: float) -> float:
    """Duration of a moveJ whose largest joint move is ``joint_move_rad`` (trapezoidal profile), seconds.

    See :func:`handeye_cli.core.plan.move_times_s` (a moveL's distance in metres alike).
    """
    return float(move_times_s(np.asarray(joint_move_rad, dtype=float), speed_rad_s, acceleration_rad_s2))


@record
class StationCheck:
    """What the controller says of one station, before anything moves.

    Attributes
    ----------
    tcp_pose : (6,) the station's TCP pose gripper2base (metres, rotation vector radians).
    joints_rad : (6,) the joint angles that reach it (radians, base to wrist 3), None without a solution.
    joint_move_rad : (6,) joint moves from the previous station (or the start), radians; None without a solution.
    refused : why the station cannot be used, or None.
    refused_as : the kind of refusal, to count alike ones: ``"outside the safety limits"``,
        ``"out of reach"`` or ``"a configuration flip"``; None when not refused.
    """

    tcp_pose: Array
    joints_rad: Array | None
    joint_move_rad: Array | None
    refused: str | None
    refused_as: str | None = None

    @property
    def largest_move(self) -> tuple[float, str]:
        """(degrees, joint name) of the largest joint move."""
        if self.joint_move_rad is None:
            return 0.0, ""
        k = int(np.argmax(np.abs(self.joint_move_rad)))
        return math.degrees(abs(float(self.joint_move_rad[k]))), JOINT_NAMES[k]


@record
class MoveOutcome:
    """How a move ended: ``arrived``, or ``stopped`` with the reason (a protective stop, ...)."""

    arrived: bool
    reason: str | None = None
    state: RobotState | None = None


class RobotMover:
    """A UR arm moved through ``rtde_control`` (see the module docstring).

    Parameters
    ----------
    host : controller address.
    native : where ``ur_rtde``'s own messages are collected, for error messages.

    Attributes
    ----------
    last_stop : what became of the last stop (:meth:`stop`) since the last move began:
        None (none was sent), :data:`STOP_CONFIRMED`, or why it was not confirmed (the arm
        may still move: check it on the pendant).
    """

    def __init__(self, host: str, native: NativeStderr | None = None) -> None:
        self.host = host
        self._native = native
        self._control: Any = None
        self._calls = BoundedCalls(host)
        self._speed = math.radians(MAX_JOINT_SPEED_DEG_S)  # of the last move (rad/s, m/s after a moveL): bounds a stop
        self._linear = False  # the last move was a moveL: stopped with stopL
        self.last_stop: str | None = None

    def _reason(self, since: int) -> str | None:
        if self._native is None:
            return None
        return self._native.last_reason(since, about=r"RTDE|ur_rtde|[Cc]ontrol|script|boost|[Cc]onnect")

    def open(self) -> None:
        """Connect the control interface (uploads ur_rtde's control script).

        Raises
        ------
        MissingExtraError
            ``ur_rtde`` is not installed.
        RobotConnectionError
            No dashboard server, not in remote control, the script does not start, the
            controller does not answer RTDE within :data:`handeye_cli.capture.robot.CONNECT_TIMEOUT_S`.
        """
        rtde_control = import_rtde_control()
        query_controller_version(self.host)  # the constructor would wait for ever for a controller that hangs
        mark = self._native.offset() if self._native else 0
        try:
            control = rtde_control.RTDEControlInterface(self.host)
        except (RuntimeError, ValueError) as err:  # ur_rtde's logic_error/runtime_error arrive as RuntimeError
            text = " ".join(str(err).split())
            if "remote control" in text:
                raise RobotConnectionError(
                    f"the robot at {self.host} is not in remote control: switch it to remote control on the "
                    f"pendant (or, in local mode, run the plan's URScript program {URSCRIPT_INSTEAD})"
                ) from err
            reason = self._reason(mark) or text
            raise RobotConnectionError(
                f"cannot take control of the robot at {self.host} ({reason}): check that the dashboard server "
                "(port 29999) and the script port (30003) are reachable and the arm is powered on and released"
            ) from err
        self._control = control
        running = self._calls("isProgramRunning",
                              lambda: control.isConnected() and control.isProgramRunning(), COMMAND_TIMEOUT_S)
        if not running:
            raise RobotConnectionError(
                f"the robot at {self.host} did not start ur_rtde's control script: check the pendant for an error"
            )

    def _require(self) -> Any:
        if self._control is None:
            raise RobotConnectionError(f"the control connection to the robot at {self.host} is closed")
        return self._control

    def check_station(self, tcp_pose: Array, qnear: Array, max_joint_move_deg: float) -> StationCheck:
        """The controller's checks of one station (nothing moves); see the module docstring.

        Raises
        ------
        RobotConnectionError
            The controller did not answer within :data:`COMMAND_TIMEOUT_S`, or failed.
        UnsafeCommandError
            The pose or ``qnear`` is beyond physical bounds (nothing is sent).
        """
        control = self._require()
        pose = checked_pose(tcp_pose, "a TCP pose to check")
        near = checked_joints(qnear, "the joint angles to solve the inverse kinematics near")
        station = np.asarray(pose, dtype=float)
        try:
            if not self._calls("isPoseWithinSafetyLimits", lambda: control.isPoseWithinSafetyLimits(pose),
                               COMMAND_TIMEOUT_S):
                return StationCheck(station, None, None,
                                    "outside the robot's safety limits (the controller's isPoseWithinSafetyLimits)",
                                    "outside the safety limits")
            if not self._calls("getInverseKinematicsHasSolution",
                               lambda: control.getInverseKinematicsHasSolution(pose, near), COMMAND_TIMEOUT_S):
                return StationCheck(station, None, None, "out of reach: no inverse kinematics solution",
                                    "out of reach")
            solution = self._calls("getInverseKinematics", lambda: control.getInverseKinematics(pose, near),
                                   COMMAND_TIMEOUT_S)
        except RuntimeError as err:  # "... function did not succeed!": the connection went during the call
            raise RobotConnectionError(f"the controller at {self.host} did not answer a check "
                                       f"({' '.join(str(err).split())})") from err
        joints = np.asarray(solution, dtype=float)
        if joints.shape != (6,) or not np.all(np.isfinite(joints)) or np.any(np.abs(joints) > MAX_JOINT_ANGLE_RAD):
            return StationCheck(station, None, None, "the controller returned no joint solution within the joint "
                                "range", "out of reach")
        move = joints - np.asarray(near, dtype=float)
        check = StationCheck(station, joints, move, None)
        degrees, joint = check.largest_move
        if degrees > max_joint_move_deg:
            return StationCheck(
                check.tcp_pose, joints, move,
                f"the {joint} joint would turn {degrees:.0f} deg (more than {max_joint_move_deg:g}, "
                f"{option('max_joint_move_deg')}): a configuration flip", "a configuration flip",
            )
        return check

    def move_joints(self, joints_rad: Array, speed_rad_s: float, acceleration_rad_s2: float,
                    robot: RobotSource, joint_move_rad: float,
                    watch: Callable[[RobotState], None] | None = None) -> MoveOutcome:
        """Move to ``joints_rad`` (asynchronous moveJ) and watch until there, stopped or blocked.

        ``watch`` is told every robot state read while the arm moves (for the live view).

        Ctrl-C (KeyboardInterrupt) and SIGTERM (any BaseException) stop the arm with ``stopJ``
        and are raised again (:attr:`last_stop` says whether the stop was confirmed).

        Raises
        ------
        RobotConnectionError
            The controller refused the move for no reason it reports, did not answer, or the
            connection was lost.
        UnsafeCommandError
            A joint angle, the speed or the acceleration is beyond bounds (nothing is sent).
        """
        control = self._require()
        target = checked_joints(joints_rad, "moveJ")
        speed = checked_rate(speed_rad_s, math.radians(MAX_JOINT_SPEED_DEG_S), "moveJ's joint speed (rad/s)")
        acceleration = checked_rate(acceleration_rad_s2, math.radians(MAX_JOINT_ACCELERATION_DEG_S2),
                                    "moveJ's joint acceleration (rad/s^2)")

        def there(state: RobotState) -> bool:
            return bool(np.max(np.abs(state.joints_rad - np.asarray(target))) <= ARRIVED_RAD)

        timeout_s = move_time_s(joint_move_rad, speed, acceleration) * MOVE_TIMEOUT_FACTOR + MOVE_TIMEOUT_MARGIN_S
        return self._move("moveJ", lambda: control.moveJ(target, speed, acceleration, True), there, speed, False,
                          timeout_s, robot, watch)

    def _move(self, name: str, send: Callable[[], bool], there: Callable[[RobotState], bool], speed: float,
              linear: bool, timeout_s: float, robot: RobotSource,
              watch: Callable[[RobotState], None] | None) -> MoveOutcome:
        """Send an asynchronous move (checked values) and watch it until ``there`` and still, stopped or blocked."""
        state = robot.read()
        blocker = state.blocker()
        if blocker is not None:
            return MoveOutcome(False, blocker, state)
        self._speed, self._linear = speed, linear
        self.last_stop = None
        try:
            accepted = self._calls(name, send, COMMAND_TIMEOUT_S)
        except BaseException:
            self.stop(robot)
            raise
        if not accepted:
            state = robot.read()
            return MoveOutcome(False, state.blocker() or "the controller did not accept the move", state)
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                state = robot.read()
                if watch is not None:
                    watch(state)
                blocker = state.blocker()
                if blocker is not None:
                    return MoveOutcome(False, blocker, state)
                if there(state) and not state.moving:
                    return MoveOutcome(True, None, state)
                if time.monotonic() > deadline:
                    self.stop(robot)
                    return MoveOutcome(False, f"the arm did not arrive within {timeout_s:.0f} s "
                                              "(speed slider turned down, or the program paused?)", state)
                time.sleep(0.004)
        except BaseException:
            self.stop(robot)
            raise

    def tcp_offset(self) -> Array:
        """(6,) the controller's active TCP offset: tcp2flange as x, y, z (metres) and a rotation vector.

        Raises
        ------
        RobotConnectionError
            The controller did not answer within :data:`COMMAND_TIMEOUT_S`, or its answer is no pose.
        """
        control = self._require()
        try:
            offset = np.asarray(self._calls("getTCPOffset", control.getTCPOffset, COMMAND_TIMEOUT_S), dtype=float)
        except RuntimeError as err:
            raise RobotConnectionError(f"the controller at {self.host} did not answer getTCPOffset "
                                       f"({' '.join(str(err).split())})") from err
        if offset.shape != (6,) or pose_problem(offset) is not None:
            raise RobotConnectionError(f"the controller at {self.host} reported no TCP offset ({offset.tolist()})")
        return offset

    def move_linear(self, tcp_pose: Array, speed_m_s: float, acceleration_m_s2: float, robot: RobotSource,
                    distance_m: float) -> MoveOutcome:
        """Move the TCP in a straight line to ``tcp_pose`` (asynchronous moveL) and watch until there.

        As :meth:`move_joints`, for a TCP pose (6,) gripper2base (metres, rotation vector)
        and a speed and acceleration in m/s and m/s^2; ``distance_m`` (the TCP's travel)
        bounds the wait. Ctrl-C and SIGTERM stop the arm with ``stopL``.

        Raises
        ------
        RobotConnectionError
            As :meth:`move_joints`.
        UnsafeCommandError
            The pose, the speed or the acceleration is beyond bounds (nothing is sent).
        """
        control = self._require()
        target = checked_pose(tcp_pose, "moveL")
        speed = checked_rate(speed_m_s, MAX_LINEAR_SPEED_M_S, "moveL's speed (m/s)")
        acceleration = checked_rate(acceleration_m_s2, MAX_LINEAR_ACCELERATION_M_S2, "moveL's acceleration (m/s^2)")
        goal = transform_from_pose_rotvec(target)

        def there(state: RobotState) -> bool:
            off_m, off_rad = transform_difference(state.gripper2base, goal)
            return off_m <= ARRIVED_M and off_rad <= ARRIVED_RAD

        timeout_s = move_time_s(distance_m, speed, acceleration) * MOVE_TIMEOUT_FACTOR + MOVE_TIMEOUT_MARGIN_S
        return self._move("moveL", lambda: control.moveL(target, speed, acceleration, True), there, speed, True,
                          timeout_s, robot, None)

    def stop(self, robot: RobotSource | None = None) -> bool:
        """Stop the arm (``stopJ``; ``stopL`` after a moveL), waiting at most the deceleration time plus a margin.

        The margin is :data:`STOP_MARGIN_S`.

        ``stopJ`` returns nothing, also when it could not be sent (a controller that went
        away), so the stop counts as confirmed only when ``robot`` then reports the arm
        still, in a fresh data package, within :data:`STOP_MARGIN_S` (without ``robot``:
        when ``stopJ`` returned in time).

        Returns True when confirmed; else False, with the reason in :attr:`last_stop`.
        Raises no connection error (it runs while other errors are handled); Ctrl-C and
        SIGTERM (``Terminated``) still interrupt it (the stop then stays unconfirmed).
        """
        control = self._control
        if control is None:
            return True
        self.last_stop = "interrupted before the controller confirmed it"
        if self._linear:  # after a moveL: along its line, in m/s^2
            name, send = "stopL", control.stopL
            deceleration = checked_rate(STOP_LINEAR_DECELERATION_M_S2, MAX_LINEAR_ACCELERATION_M_S2,
                                        "stopL's deceleration (m/s^2)")
        else:
            name, send = "stopJ", control.stopJ
            deceleration = checked_rate(STOP_DECELERATION_RAD_S2, math.radians(MAX_JOINT_ACCELERATION_DEG_S2),
                                        "stopJ's deceleration (rad/s^2)")
        timeout_s = self._speed / deceleration + STOP_MARGIN_S
        try:
            self._calls(name, lambda: send(deceleration, False), round(timeout_s, 1))
            if robot is not None:
                deadline = time.monotonic() + STOP_MARGIN_S
                returned = robot.read().controller_time  # then a package the controller sent after it
                while True:
                    state = robot.read()
                    if state.controller_time > returned and not state.moving:
                        break
                    if time.monotonic() > deadline:
                        raise RobotConnectionError(f"the controller at {self.host} did not report the arm still "
                                                   f"within {STOP_MARGIN_S:g} s of the stop")
                    time.sleep(0.004)
        except (RobotConnectionError, RuntimeError) as err:  # not masking the error that made us stop
            self.last_stop = " ".join(str(err).split()) or type(err).__name__
            return False
        self.last_stop = STOP_CONFIRMED
        return True

    def recover(self) -> bool:
        """After a protective stop is cleared: upload the control script again; True when it runs."""
        control = self._require()
        try:
            if self._calls("isProgramRunning", control.isProgramRunning, COMMAND_TIMEOUT_S):
                return True
            # reuploadScript returns once the script is sent, before it runs
            if not self._calls("reuploadScript", control.reuploadScript, SCRIPT_START_TIMEOUT_S + COMMAND_TIMEOUT_S):
                return False
            deadline = time.monotonic() + SCRIPT_START_TIMEOUT_S
            while not self._calls("isProgramRunning", control.isProgramRunning, COMMAND_TIMEOUT_S):
                if time.monotonic() > deadline:
                    return False
                time.sleep(0.01)
            return True
        except RuntimeError:  # ur_rtde's; a controller that stopped answering raises RobotConnectionError
            return False

    def close(self) -> None:
        """Stop the control script and disconnect (the arm holds where it is), within :data:`CLOSE_TIMEOUT_S`.

        After a call was given up on (the controller stopped answering), nothing is asked:
        the abandoned call's thread keeps the connection.
        """
        control, self._control = self._control, None
        if control is None or self._calls.abandoned is not None:
            return

        def shut() -> None:
            control.stopScript()
            control.disconnect()

        try:
            self._calls("stopScript", shut, CLOSE_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - closing after a lost connection
            pass

    def describe(self) -> str:
        return f"control of {self.host} through ur_rtde's control script"


def lost_connection_message(err: Exception, mover: RobotMover, state: str, stop: str = "the stop") -> str:
    """One line for a robot connection lost mid-run: the error, a stop the controller did not
    confirm (named ``stop``) and the arm's last known state (``state``, as described)."""
    unconfirmed = "" if mover.last_stop in (None, STOP_CONFIRMED) else (
        f"; {stop} was not confirmed ({mover.last_stop}): check the arm on the pendant")
    return f"{err}{unconfirmed}; the arm's last known state: {state}"
