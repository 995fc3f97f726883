"""The robot over RTDE: a UR controller's TCP pose, speed, robot and safety modes.

:class:`RobotSource` reads ``rtde_receive.RTDEReceiveInterface`` on port 30004 with an
explicit variable list (:data:`ROBOT_VARIABLES`). Before it,
:func:`query_controller_version` runs a short RTDE handshake of our own that asks the
controller for its version (and fails fast, with a clear message, when the host cannot
be reached). :class:`RobotState` is one data package, decoded: whether the arm moves and
why no sample may be taken (protective and emergency stops, bad robot modes).

``ur_rtde`` 1.6.5 facts the code relies on: an unknown variable raises ``RuntimeError``
naming it; a controller that refuses to start streaming makes the constructor return
after ~2.5 s with ``isConnected()`` False; a lost connection is noticed within ~0.05 s
(closed or reset) or ~2.5 s (silent); ``disconnect()`` sleeps 0.5 s and the destructor
calls it again, so the receiver is released by dropping its only reference (one 0.5 s
wait, also when the controller froze: measured against the emulator stopped with
SIGSTOP). The getters read what the receiving thread stored and never wait for the
controller; a stream that stops is noticed by :meth:`RobotSource.read` after
:data:`STALL_S`.

Bounded waits. The constructors of ``RTDEReceiveInterface`` and ``RTDEControlInterface``
hold the GIL while they wait, and wait for ever for a controller that accepts the
connection but does not answer (measured: a thread cannot time them out, nor can a
signal handler run). So right before each, :func:`query_controller_version` asks the
controller over a connection of our own, with a :data:`CONNECT_TIMEOUT_S` timeout, and a
controller that does not answer is refused there. Every other call that waits for the
controller (the control interface's commands, ``stopScript``, ``disconnect``) releases the
GIL and runs through :class:`BoundedCalls`: in a thread of its own, waited for at most a
named timeout, after which the controller counts as gone and the object is never called
again. ``ur_rtde`` prints its own messages on file descriptor 2;
:class:`handeye_cli.capture.native_stderr.NativeStderr` keeps them off the terminal and
hands the last one to our error messages.

``ur_rtde`` is the optional ``ur`` extra (``pip install 'handeye-cli[ur]'``): it is imported
by :func:`import_rtde_receive` (first thing in a capture, and when the robot is opened),
never at module import, so the rest of handeye installs and runs without it.
"""

from __future__ import annotations

import math
import re
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import field
from types import ModuleType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.core.errors import MissingExtraError, RobotConnectionError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.records import record

Array = NDArray[np.float64]

RTDE_PORT = 30004
#: RTDE outputs the capture subscribes to (an explicit list: nothing unneeded is streamed).
ROBOT_VARIABLES = ("timestamp", "actual_TCP_pose", "actual_TCP_speed", "actual_q", "robot_mode", "safety_mode",
                   "safety_status_bits")
#: Output rate asked of the controller, Hz (the maximum of a CB3, fine for an e-Series).
ROBOT_FREQUENCY_HZ = 125.0
#: The arm counts as moving above these TCP speeds (linear m/s, angular rad/s).
MOVING_LINEAR_M_S = 1e-3
MOVING_ANGULAR_RAD_S = math.radians(0.3)
#: No new RTDE timestamp for this long (host seconds) means the stream stalled.
STALL_S = 1.5
CONNECT_TIMEOUT_S = 3.0

# safety_mode values of the RTDE guide that forbid a sample, and why
_SAFETY_BLOCKERS = {
    3: "protective stop: no capture until it is cleared on the pendant",
    4: "safety recovery mode: no capture until the arm is back within its limits",
    5: "safeguard stop: no capture until the safeguard is reset",
    6: "emergency stop (system): no capture until it is released and the arm re-enabled",
    7: "emergency stop (robot): no capture until it is released and the arm re-enabled",
    8: "safety violation: no capture until it is cleared",
    9: "safety fault: no capture until it is cleared",
    10: "joint id validation: no capture until it is done",
    11: "undefined safety mode: no capture",
    12: "safeguard stop (automatic mode): no capture until it is reset",
    13: "three-position enabling stop: no capture until the enabling device is held",
}
# robot_mode values in which the reported pose cannot be trusted
_ROBOT_MODE_BLOCKERS = {
    -1: "no controller: no capture",
    0: "robot disconnected: no capture",
    1: "waiting for safety confirmation: no capture",
    2: "robot booting: no capture",
    8: "updating firmware: no capture",
}
_PROTECTIVE_STOP_BIT = 1 << 2
_EMERGENCY_STOP_BIT = 1 << 7


@record
class RobotState:
    """One RTDE data package, read consistently (all fields from the same package).

    Attributes
    ----------
    controller_time : RTDE ``timestamp``, seconds since the controller started.
    host_time : host monotonic clock when it was read, seconds.
    tcp_pose : (6,) ``actual_TCP_pose``: gripper2base as x, y, z (metres) and a
        rotation vector (radians), base frame.
    tcp_speed : (6,) ``actual_TCP_speed``: linear (m/s) and angular (rad/s) velocity.
    robot_mode, safety_mode, safety_status_bits : as the controller reports them.
    joints_rad : (6,) ``actual_q``: joint angles, radians, base to wrist 3.
    """

    controller_time: float
    host_time: float
    tcp_pose: Array
    tcp_speed: Array
    robot_mode: int
    safety_mode: int
    safety_status_bits: int
    joints_rad: Array = field(default_factory=lambda: np.full(6, np.nan))

    @property
    def gripper2base(self) -> Array:
        """(4, 4) pose of the TCP in the base frame, metres."""
        return transform_from_pose_rotvec(self.tcp_pose)

    @property
    def linear_speed(self) -> float:
        """TCP speed, m/s."""
        return float(np.linalg.norm(self.tcp_speed[:3]))

    @property
    def angular_speed(self) -> float:
        """TCP angular speed, rad/s."""
        return float(np.linalg.norm(self.tcp_speed[3:]))

    @property
    def moving(self) -> bool:
        """True when the TCP moves faster than :data:`MOVING_LINEAR_M_S` or :data:`MOVING_ANGULAR_RAD_S`."""
        return self.linear_speed > MOVING_LINEAR_M_S or self.angular_speed > MOVING_ANGULAR_RAD_S

    def blocker(self) -> str | None:
        """Why no sample may be taken in this state (stops, bad modes), or None."""
        if self.safety_mode in _SAFETY_BLOCKERS:
            return _SAFETY_BLOCKERS[self.safety_mode]
        if self.safety_status_bits & _EMERGENCY_STOP_BIT:
            return _SAFETY_BLOCKERS[7]
        if self.safety_status_bits & _PROTECTIVE_STOP_BIT:
            return _SAFETY_BLOCKERS[3]
        if self.robot_mode in _ROBOT_MODE_BLOCKERS:
            return _ROBOT_MODE_BLOCKERS[self.robot_mode]
        return None


def describe_state(state: RobotState | None) -> str:
    """One phrase of what a state says of the arm: moving or still, TCP position, joints; for messages."""
    if state is None:
        return "no state of the arm was read"
    x, y, z = (float(v) * 1000.0 for v in state.tcp_pose[:3])
    motion = f"moving at {state.linear_speed * 1000:.0f} mm/s" if state.moving else "still"
    joints = ", ".join(f"{math.degrees(float(v)):.1f}" for v in state.joints_rad)
    blocker = state.blocker()
    stop = f" ({blocker.split(':')[0]})" if blocker else ""
    return (f"{motion}{stop}, TCP at ({x:.1f}, {y:.1f}, {z:.1f}) mm, joints ({joints}) deg, controller time "
            f"{state.controller_time:.3f} s")


T = TypeVar("T")


class BoundedCalls:
    """Calls into one ``ur_rtde`` object, each in a daemon thread, waited for at most a timeout.

    A call that does not return in time is abandoned: it goes on in its thread, which
    keeps the object (its destructor never runs in the caller's thread), and every later
    call raises at once, because ``ur_rtde``'s objects must not be used from two threads
    at a time. A call interrupted in the caller (Ctrl-C, SIGTERM) is waited for by the
    next one, within the next one's timeout.

    Parameters
    ----------
    host : the controller, for messages.
    """

    def __init__(self, host: str) -> None:
        self.host = host
        self.abandoned: str | None = None  # the call given up on, if any
        self._running: threading.Event | None = None

    def __call__(self, what: str, call: Callable[[], T], timeout_s: float) -> T:
        """``call()``, or RobotConnectionError when it takes longer than ``timeout_s`` seconds.

        ``what`` names the call in messages ("stopJ"). Exceptions of the call are raised here.
        """
        if self.abandoned is not None:
            raise RobotConnectionError(f"the controller at {self.host} stopped answering ({self.abandoned} did not "
                                       f"return): not asked for {what}")
        running = self._running
        if running is not None and not running.wait(timeout_s):  # an interrupted call still runs
            self.abandoned = "an interrupted call"
            raise RobotConnectionError(f"the controller at {self.host} did not answer within {timeout_s:g} s")
        outcome: dict[str, Any] = {}
        done = threading.Event()

        def run() -> None:
            try:
                outcome["value"] = call()
            except BaseException as err:  # noqa: BLE001 - handed to the caller
                outcome["error"] = err
            finally:
                done.set()

        self._running = done
        threading.Thread(target=run, name=f"ur_rtde {what}", daemon=True).start()
        if not done.wait(timeout_s):
            self.abandoned = what
            raise RobotConnectionError(f"the controller at {self.host} did not answer {what} within {timeout_s:g} s")
        if "error" in outcome:
            raise outcome["error"]
        return outcome["value"]


def query_controller_version(host: str, timeout_s: float = CONNECT_TIMEOUT_S, port: int = RTDE_PORT) -> str | None:
    """Ask a UR controller for its version over a short RTDE connection of our own.

    Sends the protocol version 2 request and ``GET_URCONTROL_VERSION``, then closes.

    Returns
    -------
    ``"major.minor.bugfix.build"``, or None when the controller answers but not as
    expected (the version is then unknown, and ``ur_rtde`` will judge).

    Raises
    ------
    RobotConnectionError
        The host cannot be resolved or reached, or does not answer within ``timeout_s``
        (to connect, or to each request: a controller that accepts the connection and
        then hangs is refused here, before ``ur_rtde``'s constructors would wait for it
        for ever).
    """
    try:
        connection = socket.create_connection((host, port), timeout=timeout_s)
    except socket.gaierror as err:
        raise RobotConnectionError(f"cannot resolve the robot host {host!r} ({err.strerror}): give the controller's IP "
                                   "address") from err
    except ConnectionRefusedError as err:
        raise RobotConnectionError(f"cannot reach the robot controller at {host}:{port} (connection refused): check "
                                   "the address, that the controller is on and that RTDE is enabled") from err
    except TimeoutError as err:
        raise RobotConnectionError(f"cannot reach the robot controller at {host}:{port} (no answer within "
                                   f"{timeout_s:g} s): check the address, the cable and the network settings") from err
    except OSError as err:
        raise RobotConnectionError(f"cannot reach the robot controller at {host}:{port} ({err.strerror or err}): "
                                   "check the address and the network") from err
    with connection:
        try:
            connection.sendall(struct.pack(">HBH", 5, 86, 2))  # 'V': request protocol version 2
            reply = _read_rtde_package(connection, 86)
            if reply is None or reply[:1] != b"\x01":
                return None
            connection.sendall(struct.pack(">HB", 3, 118))  # 'v': get URControl version
            reply = _read_rtde_package(connection, 118)
        except TimeoutError as err:
            raise RobotConnectionError(f"the robot controller at {host}:{port} accepted the connection but did not "
                                       f"answer within {timeout_s:g} s: check that the controller is running and not "
                                       "frozen") from err
        except (OSError, struct.error):
            return None
    if reply is None or len(reply) < 16:
        return None
    return ".".join(str(v) for v in struct.unpack(">IIII", reply[:16]))


def _read_rtde_package(connection: socket.socket, wanted: int) -> bytes | None:
    """Payload of the next RTDE package of type ``wanted`` (skipping up to 8 others)."""
    for _ in range(8):
        header = _read_exactly(connection, 3)
        size, kind = struct.unpack(">HB", header)
        if size < 3:
            return None
        payload = _read_exactly(connection, size - 3)
        if kind == wanted:
            return payload
    return None


def _read_exactly(connection: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = connection.recv(n - len(data))
        if not chunk:
            raise OSError("connection closed")
        data += chunk
    return data


def import_rtde_receive() -> ModuleType:
    """``ur_rtde``'s ``rtde_receive`` module, which the ``ur`` extra installs.

    Raises
    ------
    MissingExtraError
        ``ur_rtde`` is not installed, or is installed but cannot be imported.
    """
    try:
        import rtde_receive
    except ImportError as err:
        absent = isinstance(err, ModuleNotFoundError) and err.name == "rtde_receive"
        raise MissingExtraError("ur", "handeye capture", "the ur_rtde robot client",
                                None if absent else str(err)) from err
    return rtde_receive


class RobotSource:
    """A UR controller's TCP pose and modes over RTDE (``ur_rtde``'s receive interface).

    Parameters
    ----------
    host : controller address (port 30004 is fixed by ``ur_rtde``).
    native : where ``ur_rtde``'s own messages are collected, for error messages.
    frequency_hz : output rate asked of the controller.
    """

    def __init__(self, host: str, native: NativeStderr | None = None, frequency_hz: float = ROBOT_FREQUENCY_HZ) -> None:
        self.host = host
        self.frequency_hz = frequency_hz
        self.controller_version: str | None = None
        self._native = native
        self._receiver: Any = None
        self._last_timestamp: float | None = None
        self._last_change = 0.0
        #: the last state :meth:`read` returned (what is known of the arm when the connection is lost)
        self.last_state: RobotState | None = None

    def _native_reason(self, since: int = 0) -> str | None:
        """The last message ``ur_rtde`` printed after offset ``since``."""
        if self._native is None:
            return None
        return self._native.last_reason(since, about=r"RTDE|boost|[Ss]ynchroni[sz]|[Cc]onnect")

    def open(self) -> None:
        """Connect and wait for the first data package.

        Raises
        ------
        MissingExtraError
            ``ur_rtde`` (the ``ur`` extra) is not installed.
        RobotConnectionError
            Unreachable host, refused stream, unsupported variable, no data.
        """
        rtde_receive = import_rtde_receive()
        self.controller_version = query_controller_version(self.host)
        mark = self._native.offset() if self._native else 0
        try:
            receiver = rtde_receive.RTDEReceiveInterface(self.host, self.frequency_hz, list(ROBOT_VARIABLES))
        except RuntimeError as err:
            text = " ".join(str(err).split())
            missing = re.search(r"not found by the controller: \[([^\]]*)\]", text)
            if missing:
                raise RobotConnectionError(
                    f"the controller at {self.host} (version {self.controller_version or 'unknown'}) does not offer "
                    f"the RTDE output(s) {missing.group(1).strip(', ')}: update PolyScope to a version that has them"
                ) from err
            reason = self._native_reason(mark) or text
            raise RobotConnectionError(f"cannot connect to the robot controller at {self.host}:{RTDE_PORT} ({reason}): "
                                       "check the address and that RTDE is enabled") from err
        if not receiver.isConnected():
            reason = self._native_reason(mark)
            del receiver  # its destructor disconnects (0.5 s)
            raise RobotConnectionError(f"the robot controller at {self.host} accepted the connection but did not start "
                                       "streaming data" + (f" ({reason})" if reason else "") + ": check that no other "
                                       "program holds the RTDE interface and that the controller is not in an error "
                                       "state")
        self._receiver = receiver
        deadline = time.monotonic() + 2.0
        while receiver.getTimestamp() == 0.0:
            if time.monotonic() > deadline or not receiver.isConnected():
                self.close()
                raise RobotConnectionError(f"the robot controller at {self.host} started the RTDE stream but sent no "
                                           "data within 2 s")
            time.sleep(0.005)
        self._last_timestamp = None

    def read(self) -> RobotState:
        """The latest data package.

        Raises
        ------
        RobotConnectionError
            The connection was lost, or no new package arrived for :data:`STALL_S` seconds.
        """
        receiver = self._receiver
        if receiver is None:
            raise RobotConnectionError(f"the connection to the robot at {self.host} is closed")
        if not receiver.isConnected():
            reason = self._native_reason()
            raise RobotConnectionError(f"lost the connection to the robot at {self.host}"
                                       + (f" ({reason})" if reason else ""))
        for _ in range(50):
            stamp = receiver.getTimestamp()
            pose = receiver.getActualTCPPose()
            speed = receiver.getActualTCPSpeed()
            robot_mode = receiver.getRobotMode()
            safety_mode = receiver.getSafetyMode()
            bits = receiver.getSafetyStatusBits()
            joints = receiver.getActualQ()
            if receiver.getTimestamp() == stamp:
                break
        now = time.monotonic()
        if stamp != self._last_timestamp:
            self._last_timestamp = stamp
            self._last_change = now
        elif now - self._last_change > STALL_S:
            raise RobotConnectionError(f"lost the connection to the robot at {self.host} (no data for "
                                       f"{now - self._last_change:.1f} s)")
        state = RobotState(float(stamp), now, np.asarray(pose, dtype=float), np.asarray(speed, dtype=float),
                           int(robot_mode), int(safety_mode), int(bits), np.asarray(joints, dtype=float))
        self.last_state = state
        return state

    def close(self) -> None:
        """Release the receiver (its destructor disconnects, which takes 0.5 s)."""
        if self._receiver is not None:
            self._receiver = None  # the only reference: ur_rtde's destructor runs here

    def describe(self) -> str:
        return f"robot {self.host} (controller {self.controller_version or 'version unknown'})"


def read_tcp_pose(host: str) -> Array:
    """The TCP pose (gripper2base, ``actual_TCP_pose``: metres, rotation vector radians) the controller reports now.

    Raises
    ------
    MissingExtraError, RobotConnectionError
        As :meth:`RobotSource.open`; also when the arm is moving or stopped (the pose is no start pose then).
    """
    with NativeStderr() as native:
        robot = RobotSource(host, native)
        robot.open()
        try:
            state = robot.read()
        finally:
            robot.close()
    blocker = state.blocker()
    if blocker is not None or state.moving:
        raise RobotConnectionError(f"the robot at {host} is " + (blocker or "moving")
                                   + ": plan from a still, enabled arm")
    return state.tcp_pose.copy()
