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
- :meth:`RobotMover.recover`: after a protective stop has been cleared, the control
  script is uploaded again (``reuploadScript``).

Facts about ``ur_rtde`` 1.6.5 relied on: ``getInverseKinematics`` without a solution
stops the control script on a real controller (a script runtime error), so
``getInverseKinematicsHasSolution`` is always asked first (PolyScope >= 5.10 / 3.15);
commands return False while the arm is in a protective stop; ``moveJ`` with
``asynchronous=True`` returns as soon as the controller has accepted it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.capture.robot import RobotSource, RobotState
from handeye_cli.core.errors import MissingExtraError, RobotConnectionError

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
#: The arm is at a station when every joint is within this of its target, radians.
ARRIVED_RAD = math.radians(0.05)
#: A move may take this much longer than the trapezoid predicts (speed scaling on the pendant).
MOVE_TIMEOUT_FACTOR = 3.0
MOVE_TIMEOUT_MARGIN_S = 10.0
#: How long the control script may take to run after it is uploaded again (ur_rtde's own wait: 5 s).
SCRIPT_START_TIMEOUT_S = 5.0
JOINT_NAMES = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")


def import_rtde_control() -> ModuleType:
    """``rtde_control``, or a one-line error naming the ``ur`` extra."""
    try:
        import rtde_control
    except ImportError as err:
        raise MissingExtraError(
            "moving the arm needs ur_rtde (the 'ur' extra): pip install 'handeye-cli[ur]'"
        ) from err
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
            "or 3.15 or later (CB3) for the controller's inverse-kinematics check; update PolyScope, or use "
            "handeye plan --urscript and capture --auto"
        )


def move_time_s(joint_move_rad: float, speed_rad_s: float, acceleration_rad_s2: float) -> float:
    """Duration of a moveJ whose largest joint move is ``joint_move_rad`` (trapezoidal profile), seconds."""
    d = abs(joint_move_rad)
    if d <= speed_rad_s**2 / acceleration_rad_s2:  # never reaches full speed: a triangle
        return 2.0 * math.sqrt(d / acceleration_rad_s2)
    return d / speed_rad_s + speed_rad_s / acceleration_rad_s2


@dataclass(frozen=True)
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


@dataclass(frozen=True)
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
    """

    def __init__(self, host: str, native: NativeStderr | None = None) -> None:
        self.host = host
        self._native = native
        self._control: Any = None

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
            No dashboard server, not in remote control, the script does not start.
        """
        rtde_control = import_rtde_control()
        mark = self._native.offset() if self._native else 0
        try:
            control = rtde_control.RTDEControlInterface(self.host)
        except (RuntimeError, ValueError) as err:  # ur_rtde's logic_error/runtime_error arrive as RuntimeError
            text = " ".join(str(err).split())
            if "remote control" in text:
                raise RobotConnectionError(
                    f"the robot at {self.host} is not in remote control: switch it to remote control on the "
                    "pendant (or use handeye plan --urscript and capture --auto in local mode)"
                ) from err
            reason = self._reason(mark) or text
            raise RobotConnectionError(
                f"cannot take control of the robot at {self.host} ({reason}): check that the dashboard server "
                "(port 29999) and the script port (30003) are reachable and the arm is powered on and released"
            ) from err
        if not control.isConnected() or not control.isProgramRunning():
            raise RobotConnectionError(
                f"the robot at {self.host} did not start ur_rtde's control script: check the pendant for an error"
            )
        self._control = control

    def _require(self) -> Any:
        if self._control is None:
            raise RobotConnectionError(f"the control connection to the robot at {self.host} is closed")
        return self._control

    def check_station(self, tcp_pose: Array, qnear: Array, max_joint_move_deg: float) -> StationCheck:
        """The controller's checks of one station (nothing moves); see the module docstring."""
        control = self._require()
        pose = [float(v) for v in tcp_pose]
        near = [float(v) for v in qnear]
        if not control.isPoseWithinSafetyLimits(pose):
            return StationCheck(np.asarray(tcp_pose, float), None, None,
                                "outside the robot's safety limits (the controller's isPoseWithinSafetyLimits)",
                                "outside the safety limits")
        if not control.getInverseKinematicsHasSolution(pose, near):
            return StationCheck(np.asarray(tcp_pose, float), None, None, "out of reach: no inverse kinematics solution",
                                "out of reach")
        joints = np.asarray(control.getInverseKinematics(pose, near), dtype=float)
        if joints.shape != (6,) or not np.all(np.isfinite(joints)):
            return StationCheck(np.asarray(tcp_pose, float), None, None, "the controller returned no joint solution",
                                "out of reach")
        move = joints - np.asarray(qnear, dtype=float)
        check = StationCheck(np.asarray(tcp_pose, float), joints, move, None)
        degrees, joint = check.largest_move
        if degrees > max_joint_move_deg:
            return StationCheck(
                check.tcp_pose, joints, move,
                f"the {joint} joint would turn {degrees:.0f} deg (more than {max_joint_move_deg:g}, "
                "--max-joint-move-deg): a configuration flip", "a configuration flip",
            )
        return check

    def move_joints(self, joints_rad: Array, speed_rad_s: float, acceleration_rad_s2: float,
                    robot: RobotSource, joint_move_rad: float,
                    watch: Callable[[RobotState], None] | None = None) -> MoveOutcome:
        """Move to ``joints_rad`` (asynchronous moveJ) and watch until there, stopped or blocked.

        ``watch`` is told every robot state read while the arm moves (for the live view).

        Ctrl-C (KeyboardInterrupt) and SIGTERM (any BaseException) stop the arm with ``stopJ``
        and are raised again.

        Raises
        ------
        RobotConnectionError
            The controller refused the move for no reason it reports, or the connection was lost.
        """
        control = self._require()
        target = [float(v) for v in joints_rad]
        state = robot.read()
        blocker = state.blocker()
        if blocker is not None:
            return MoveOutcome(False, blocker, state)
        if not control.moveJ(target, speed_rad_s, acceleration_rad_s2, True):
            state = robot.read()
            return MoveOutcome(False, state.blocker() or "the controller did not accept the move", state)
        timeout_s = (move_time_s(joint_move_rad, speed_rad_s, acceleration_rad_s2) * MOVE_TIMEOUT_FACTOR
                     + MOVE_TIMEOUT_MARGIN_S)
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                state = robot.read()
                if watch is not None:
                    watch(state)
                blocker = state.blocker()
                if blocker is not None:
                    return MoveOutcome(False, blocker, state)
                if (np.max(np.abs(state.joints_rad - np.asarray(target))) <= ARRIVED_RAD) and not state.moving:
                    return MoveOutcome(True, None, state)
                if time.monotonic() > deadline:
                    self.stop()
                    return MoveOutcome(False, f"the arm did not arrive within {timeout_s:.0f} s "
                                              "(speed slider turned down, or the program paused?)", state)
                time.sleep(0.004)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Stop the arm (``stopJ``); never raises (it runs while other errors are handled)."""
        control = self._control
        if control is None:
            return
        try:
            control.stopJ(STOP_DECELERATION_RAD_S2, False)
        except Exception:  # noqa: BLE001 - stopping must not mask the error that made us stop
            pass

    def recover(self) -> bool:
        """After a protective stop is cleared: upload the control script again; True when it runs."""
        control = self._require()
        try:
            if control.isProgramRunning():
                return True
            if not control.reuploadScript():  # returns once the script is sent, before it runs
                return False
            deadline = time.monotonic() + SCRIPT_START_TIMEOUT_S
            while not control.isProgramRunning():
                if time.monotonic() > deadline:
                    return False
                time.sleep(0.01)
            return True
        except RuntimeError:
            return False

    def close(self) -> None:
        """Stop the control script and disconnect (the arm holds where it is)."""
        control, self._control = self._control, None
        if control is None:
            return
        try:
            control.stopScript()
            control.disconnect()
        except Exception:  # noqa: BLE001 - closing after a lost connection
            pass

    def describe(self) -> str:
        return f"control of {self.host} through ur_rtde's control script"
