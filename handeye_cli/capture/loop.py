"""``handeye capture``: record a calibration session from a live UR arm and a camera.

This is the hardware layer: the only module that talks to ``ur_rtde`` and opens
cameras with ``cv2.VideoCapture``. It has four parts.

Robot (:class:`RobotSource`)
    ``rtde_receive.RTDEReceiveInterface`` on port 30004 with an explicit variable
    list (:data:`ROBOT_VARIABLES`). Before it, a short RTDE handshake of our own asks
    the controller for its version (and fails fast, with a clear message, when the
    host cannot be reached). ``ur_rtde`` 1.6.5 facts the code relies on: an unknown
    variable raises ``RuntimeError`` naming it; a controller that refuses to start
    streaming makes the constructor return after ~2.5 s with ``isConnected()``
    False; a lost connection is noticed within ~0.05 s (closed or reset) or ~2.5 s
    (silent); ``disconnect()`` sleeps 0.5 s and the destructor calls it again, so the
    receiver is released by dropping its only reference (one 0.5 s wait). ``ur_rtde``
    prints its own messages on file descriptor 2; :class:`NativeStderr` keeps them
    off the terminal and hands the last one to our error messages.

Camera (:class:`CameraSource`)
    A device index (``0``), a video file, a URL (``rtsp://...``) or a GStreamer
    pipeline (a string with ``!``). A thread reads frames continuously and keeps only
    the newest, so no stale buffered frame is ever used: an image is taken from the
    frames that arrive *after* the arm is known to be still. A video file plays at its
    own frame rate against the wall clock, like a live camera, and loops at its end,
    so a short video can stand in for a camera.

Session (:class:`SessionWriter`)
    ``images/NNN.png``, ``robot.csv``, ``board.yaml`` (a copy of the board file) and
    ``session.yaml``: exactly what ``handeye solve SESSION`` reads. Each sample is
    committed in this order, every file written atomically (temporary name, then
    rename): the image, then ``robot.csv`` rewritten with the new row, then
    ``session.yaml``. A crash can leave an image without a row (ignored, and its
    number never reused) but never a row without its image. Existing files are never
    overwritten; ``resume`` appends.

Capture loop (:func:`run_capture`)
    ``auto``: take a sample whenever the arm has been still for ``settle_s`` seconds
    of controller time after moving at least ``min_rotation_deg`` degrees or
    ``min_translation_mm`` millimetres from the last sample, until ``count`` samples.
    Interactive: Enter captures, ``u`` undoes the last sample of this run, ``q``
    finishes. No sample is taken while the arm moves or is in a protective or
    emergency stop (the reason is printed), nor when the board is not found in the
    image. A status line per sample gives the corners found, the pose spread so far
    and a hint for the next pose. A lost robot connection stops the capture cleanly:
    every sample taken is kept, the session stays readable, and the error says so
    (there is no automatic reconnection; rerun with ``resume``).

Files
-----
``robot.csv`` columns: ``image,x,y,z,rx,ry,rz,controller_time,host_time``: the
image file name, the TCP pose ``gripper2base`` as the controller reports it
(``actual_TCP_pose``: metres, rotation vector in radians), the RTDE ``timestamp``
of that pose (seconds since the controller started) and the host's Unix time
(seconds) when the image was read. ``session.yaml`` holds ``setup``, the robot host
and controller version, the camera source, tool versions, one entry per run (start,
end, why it stopped) and one per sample (``image``, ``controller_time``,
``host_time``, ``corners``, ``run``).
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import platform
import re
import select
import signal
import socket
import struct
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.core.board import Board, CharucoBoard
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, RobotConnectionError, SessionError, UsageError
from handeye_cli.core.geometry import rotation_angle, rotvec_from_rotation, transform_from_pose_rotvec
from handeye_cli.core.model import SETUPS, Detection
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text
from handeye_cli.io.board_file import board_to_mapping, load_board
from handeye_cli.io.poses import POSE_COLUMNS, read_robot_csv
from handeye_cli.io.yamlio import dump_yaml, load_yaml_mapping
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam

Array = NDArray[np.float64]

RTDE_PORT = 30004
#: RTDE outputs the capture subscribes to (an explicit list: nothing unneeded is streamed).
ROBOT_VARIABLES = (
    "timestamp",
    "actual_TCP_pose",
    "actual_TCP_speed",
    "robot_mode",
    "safety_mode",
    "safety_status_bits",
)
#: Output rate asked of the controller, Hz (the maximum of a CB3, fine for an e-Series).
ROBOT_FREQUENCY_HZ = 125.0
#: The arm counts as moving above these TCP speeds (linear m/s, angular rad/s).
MOVING_LINEAR_M_S = 1e-3
MOVING_ANGULAR_RAD_S = math.radians(0.3)
#: While settling the pose may drift by at most this much (metres, radians).
SETTLE_DRIFT_M = 2e-4
SETTLE_DRIFT_RAD = math.radians(0.05)
#: No new RTDE timestamp for this long (host seconds) means the stream stalled.
STALL_S = 1.5
CONNECT_TIMEOUT_S = 3.0
#: Frames to wait for after the arm is known still (the first may have been exposed before).
FRESH_FRAMES = 2
FRAME_TIMEOUT_S = 3.0

SESSION_FORMAT = "handeye-capture-session"
CSV_COLUMNS = ("image", *POSE_COLUMNS, "controller_time", "host_time")
_IMAGE_NUMBER = re.compile(r"^(\d+)\.[A-Za-z0-9]+$")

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


class CameraError(DataError):
    """The camera could not be opened or stopped delivering frames (exit status 1)."""


# --------------------------------------------------------------------------------------
# Native messages on file descriptor 2
# --------------------------------------------------------------------------------------


class NativeStderr:
    """Redirect file descriptor 2 into a temporary file while native libraries may print.

    ``ur_rtde`` and FFmpeg write their diagnostics straight to file descriptor 2
    ("RTDEReceiveInterface boost system Exception: ... Connection reset by peer"),
    which would break the one-line error contract of the command line. Inside the
    ``with`` block those lines go to a temporary file; :meth:`last_reason` gives the
    most recent one, for our own messages. Python's ``sys.stderr`` is only affected
    when it is file descriptor 2 itself.
    """

    def __init__(self) -> None:
        self._saved: int | None = None
        self._write_fd: int | None = None
        self._reader: Any = None
        self._final = ""

    def __enter__(self) -> NativeStderr:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError):
            pass
        try:
            self._saved = os.dup(2)
        except OSError:  # no file descriptor 2: nothing to protect
            self._saved = None
            return self
        fd, path = tempfile.mkstemp(prefix="handeye-native-", suffix=".log")
        os.close(fd)
        # appending descriptor for writers, a separate one for reading: no shared offset
        self._write_fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        self._reader = open(path, "rb")  # closed in __exit__
        os.unlink(path)
        os.dup2(self._write_fd, 2)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is None:
            return
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError):
            pass
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._saved = None
        self._final = self.text()
        if self._write_fd is not None:
            os.close(self._write_fd)
            self._write_fd = None
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def text(self) -> str:
        """Everything written to file descriptor 2 so far."""
        if self._reader is None:
            return self._final
        self._reader.seek(0)
        return self._reader.read().decode("utf-8", "replace")

    def last_reason(self, since: int = 0, about: str | None = None) -> str | None:
        """The last non-empty native line after offset ``since``, shortened to its cause.

        ``about`` is a regular expression the line must match (to pick one library's lines).
        """
        lines = [ln.strip() for ln in self.text()[since:].splitlines() if ln.strip()]
        for line in reversed(lines):
            if about is not None and not re.search(about, line):
                continue
            if "Operation canceled" in line:  # our own disconnect, not a cause
                continue
            match = re.search(r"Exception: \(system:\d+\) (.+)$", line)
            if match:
                return match.group(1)
            return re.sub(r"^\[[^\]]* @ 0x[0-9a-fA-F]+\]\s*", "", line)  # FFmpeg's "[tcp @ 0x...]" prefix
        return None

    def offset(self) -> int:
        return len(self.text())


# --------------------------------------------------------------------------------------
# Robot
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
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
    """

    controller_time: float
    host_time: float
    tcp_pose: Array
    tcp_speed: Array
    robot_mode: int
    safety_mode: int
    safety_status_bits: int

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
        The host cannot be resolved or reached, or does not answer within ``timeout_s``.
    """
    try:
        connection = socket.create_connection((host, port), timeout=timeout_s)
    except socket.gaierror as err:
        raise RobotConnectionError(
            f"cannot resolve the robot host {host!r} ({err.strerror}): give the controller's IP address"
        ) from err
    except ConnectionRefusedError as err:
        raise RobotConnectionError(
            f"cannot reach the robot controller at {host}:{port} (connection refused): check the address, "
            "that the controller is on and that RTDE is enabled"
        ) from err
    except TimeoutError as err:
        raise RobotConnectionError(
            f"cannot reach the robot controller at {host}:{port} (no answer within {timeout_s:g} s): "
            "check the address, the cable and the network settings"
        ) from err
    except OSError as err:
        raise RobotConnectionError(
            f"cannot reach the robot controller at {host}:{port} ({err.strerror or err}): "
            "check the address and the network"
        ) from err
    with connection:
        try:
            connection.sendall(struct.pack(">HBH", 5, 86, 2))  # 'V': request protocol version 2
            reply = _read_rtde_package(connection, 86)
            if reply is None or reply[:1] != b"\x01":
                return None
            connection.sendall(struct.pack(">HB", 3, 118))  # 'v': get URControl version
            reply = _read_rtde_package(connection, 118)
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

    def _native_reason(self, since: int = 0) -> str | None:
        """The last message ``ur_rtde`` printed after offset ``since``."""
        if self._native is None:
            return None
        return self._native.last_reason(since, about=r"RTDE|boost|[Ss]ynchroni[sz]|[Cc]onnect")

    def open(self) -> None:
        """Connect and wait for the first data package.

        Raises
        ------
        RobotConnectionError
            Unreachable host, refused stream, unsupported variable, no data.
        """
        self.controller_version = query_controller_version(self.host)
        try:
            import rtde_receive
        except ImportError as err:
            raise RobotConnectionError(
                f"the ur_rtde package is not installed ({err}): pip install ur_rtde"
            ) from err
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
            raise RobotConnectionError(
                f"cannot connect to the robot controller at {self.host}:{RTDE_PORT} ({reason}): check the address "
                "and that RTDE is enabled"
            ) from err
        if not receiver.isConnected():
            reason = self._native_reason(mark)
            del receiver  # its destructor disconnects (0.5 s)
            raise RobotConnectionError(
                f"the robot controller at {self.host} accepted the connection but did not start streaming data"
                + (f" ({reason})" if reason else "")
                + ": check that no other program holds the RTDE interface and that the controller is not "
                "in an error state"
            )
        self._receiver = receiver
        deadline = time.monotonic() + 2.0
        while receiver.getTimestamp() == 0.0:
            if time.monotonic() > deadline or not receiver.isConnected():
                self.close()
                raise RobotConnectionError(
                    f"the robot controller at {self.host} started the RTDE stream but sent no data within 2 s"
                )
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
            raise RobotConnectionError(
                f"lost the connection to the robot at {self.host}" + (f" ({reason})" if reason else "")
            )
        for _ in range(50):
            stamp = receiver.getTimestamp()
            pose = receiver.getActualTCPPose()
            speed = receiver.getActualTCPSpeed()
            robot_mode = receiver.getRobotMode()
            safety_mode = receiver.getSafetyMode()
            bits = receiver.getSafetyStatusBits()
            if receiver.getTimestamp() == stamp:
                break
        now = time.monotonic()
        if stamp != self._last_timestamp:
            self._last_timestamp = stamp
            self._last_change = now
        elif now - self._last_change > STALL_S:
            raise RobotConnectionError(
                f"lost the connection to the robot at {self.host} (no data for {now - self._last_change:.1f} s)"
            )
        return RobotState(
            float(stamp), now, np.asarray(pose, dtype=float), np.asarray(speed, dtype=float),
            int(robot_mode), int(safety_mode), int(bits),
        )

    def close(self) -> None:
        """Release the receiver (its destructor disconnects, which takes 0.5 s)."""
        if self._receiver is not None:
            self._receiver = None  # the only reference: ur_rtde's destructor runs here

    def describe(self) -> str:
        return f"robot {self.host} (controller {self.controller_version or 'version unknown'})"


# --------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    image : (H, W, 3) BGR or (H, W) grey, uint8, as the camera delivers it.
    host_time : host Unix time when the frame was read, seconds.
    monotonic : host monotonic clock at the same instant, seconds.
    number : frames delivered before this one since the camera was opened.
    """

    image: NDArray[np.uint8]
    host_time: float
    monotonic: float
    number: int


def parse_camera_source(source: str) -> tuple[str, str | int]:
    """Classify a ``--camera`` argument.

    Returns
    -------
    (kind, target) with kind ``"device"`` (target an int index), ``"file"`` (an
    absolute path), ``"url"`` or ``"gstreamer"``.

    Raises
    ------
    UsageError
        A folder, or neither an index, an existing file, a URL nor a pipeline.
    """
    text = source.strip()
    if not text:
        raise UsageError("--camera is empty: give a device index (0), a video file, a URL or a GStreamer pipeline")
    if text.isdigit():
        return "device", int(text)
    path = Path(text).expanduser()
    if path.is_dir():
        raise UsageError(f"camera source {source} is a folder: give a video file, a device index, a URL or a pipeline")
    if path.is_file():
        return "file", str(path.resolve())
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", text):
        return "url", text
    if "!" in text:
        return "gstreamer", text
    raise UsageError(
        f"camera source {source!r} is no device index, existing file, URL (rtsp://...) or GStreamer pipeline "
        "(with '!'): check the name"
    )


class CameraSource:
    """Frames from OpenCV's ``VideoCapture``, always the newest (stale frames are dropped).

    A reader thread keeps reading. For a device, URL or pipeline it reads as fast as
    the camera delivers; for a video file it delivers frame ``n`` at ``n / fps``
    seconds after opening, skipping frames when it falls behind, and starts again
    at the end of the file.
    """

    def __init__(self, source: str, native: NativeStderr | None = None) -> None:
        self.source = source
        self.kind, self._target = parse_camera_source(source)
        self._native = native
        self._capture: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._error: str | None = None
        self.fps: float | None = None
        self.frame_count: int | None = None
        self.image_size: tuple[int, int] | None = None
        self.loops = 0

    def _open_capture(self) -> Any:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        if self.kind == "gstreamer":
            return cv2.VideoCapture(str(self._target), cv2.CAP_GSTREAMER)
        if self.kind == "url":
            return cv2.VideoCapture(str(self._target), cv2.CAP_FFMPEG)
        return cv2.VideoCapture(self._target)

    def open(self, first_frame_timeout_s: float = 5.0) -> None:
        """Open the source and wait for the first frame.

        Raises
        ------
        CameraError
            The source cannot be opened or delivers no frame.
        """
        mark = self._native.offset() if self._native else 0
        capture = self._open_capture()
        if not capture.isOpened():
            capture.release()
            raise CameraError(self._open_failure(mark))
        if self.kind == "file":
            fps = capture.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if math.isfinite(fps) and 0.1 <= fps <= 1000.0 else 30.0
            count = capture.get(cv2.CAP_PROP_FRAME_COUNT)
            self.frame_count = int(count) if math.isfinite(count) and count > 0 else None
        else:
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._capture = capture
        self._thread = threading.Thread(target=self._run, name="handeye-camera", daemon=True)
        self._thread.start()
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None or self._error is not None, first_frame_timeout_s)
            error, latest = self._error, self._latest
        if latest is None:
            self.close()
            raise CameraError(
                f"camera {self.source} opened but delivered no frame within {first_frame_timeout_s:g} s"
                + (f" ({error})" if error else "") + ": check the camera and its cable"
            )
        height, width = latest.image.shape[:2]
        self.image_size = (int(width), int(height))

    def _open_failure(self, mark: int) -> str:
        native = self._native.last_reason(mark) if self._native else None
        detail = f" ({native})" if native else ""
        if self.kind == "device":
            return (f"cannot open camera device {self._target}{detail}: no such device or it is in use; "
                    "list the devices (v4l2-ctl --list-devices) and give the right index")
        if self.kind == "gstreamer":
            if "GStreamer:                   NO" in cv2.getBuildInformation():
                return ("cannot open the GStreamer pipeline: this OpenCV build has no GStreamer support; "
                        "use a device index or a URL, or an OpenCV built with GStreamer")
            return f"cannot open the GStreamer pipeline {self._target!r}{detail}: check it with gst-launch-1.0"
        if self.kind == "url":
            return f"cannot open the camera stream {self._target}{detail}: check the URL and that the camera is on"
        return (f"cannot read {self._target} as a video{detail}: give a video file OpenCV can decode "
                "(e.g. MJPG .avi, .mp4)")

    def _publish(self, image: NDArray[np.uint8], number: int) -> None:
        frame = Frame(image, time.time(), time.monotonic(), number)
        with self._cond:
            self._latest = frame
            self._cond.notify_all()

    def _fail(self, message: str) -> None:
        with self._cond:
            self._error = message
            self._cond.notify_all()

    def _run(self) -> None:
        try:
            if self.kind == "file":
                self._run_file()
            else:
                self._run_live()
        except Exception as err:  # noqa: BLE001 - reported to the capture loop, never lost
            self._fail(f"{type(err).__name__}: {err}")

    def _run_live(self) -> None:
        number = 0
        failing_since: float | None = None
        while not self._stop.is_set():
            ok, image = self._capture.read()
            if ok and image is not None:
                failing_since = None
                self._publish(image, number)
                number += 1
                continue
            now = time.monotonic()
            failing_since = failing_since or now
            if now - failing_since > 2.0:
                self._fail(f"camera {self.source} stopped delivering frames")
                return
            time.sleep(0.01)

    def _run_file(self) -> None:
        assert self.fps is not None  # set by open() before the thread starts
        period = 1.0 / self.fps
        start = time.monotonic()
        number = 0  # frames delivered (or skipped) so far; frame n is due at start + n * period
        while not self._stop.is_set():
            due = start + number * period
            wait = due - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            behind = int((time.monotonic() - start) / period) - number
            for _ in range(max(behind, 0)):  # late: skip frames as a live camera would
                if not self._capture.grab():
                    self._rewind()
                    self._capture.grab()  # the skipped frame is the first one of the next loop
                number += 1
            ok, image = self._capture.read()
            if not ok or image is None:
                self._rewind()
                ok, image = self._capture.read()
                if not ok or image is None:
                    self._fail(f"cannot read frames from {self._target}")
                    return
            self._publish(image, number)
            number += 1

    def _rewind(self) -> None:
        """Start the video file again (it loops like an endless camera)."""
        self._capture.release()
        self._capture = cv2.VideoCapture(str(self._target))
        self.loops += 1

    def check(self) -> None:
        """Raise :class:`CameraError` when the reader thread stopped with an error."""
        with self._cond:
            error = self._error
        if error:
            raise CameraError(error)

    def fresh_frame(self, after: float, frames: int = FRESH_FRAMES, timeout_s: float = FRAME_TIMEOUT_S) -> Frame:
        """The ``frames``-th frame read after the monotonic instant ``after``.

        Frames buffered before ``after`` are never returned, so the image shows the
        scene after that instant (one more frame covers an exposure that began before).

        Raises
        ------
        CameraError
            No such frame within ``timeout_s``, or the camera failed.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            seen: list[int] = []
            while True:
                latest = self._latest
                if self._error:
                    raise CameraError(self._error)
                if latest is not None and latest.monotonic > after and latest.number not in seen:
                    seen.append(latest.number)
                    if len(seen) >= frames:
                        return latest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise CameraError(f"camera {self.source} delivered no new frame for {timeout_s:g} s")
                self._cond.wait(min(remaining, 0.1))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def describe(self) -> str:
        size = f"{self.image_size[0]}x{self.image_size[1]}" if self.image_size else "size unknown"
        if self.kind == "file":
            return f"camera {self.source} ({size}, video file played at {self.fps:g} fps, looping)"
        return f"camera {self.source} ({size}, {self.kind})"

    def metadata(self) -> dict[str, Any]:
        data: dict[str, Any] = {"source": self.source, "kind": self.kind}
        if self.image_size:
            data["image_width"], data["image_height"] = self.image_size
        if self.kind == "file":
            data["fps"] = self.fps
            data["frames"] = self.frame_count
        return data


# --------------------------------------------------------------------------------------
# Pose spread and hints
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewGeometry:
    """How the board is seen in one image, from an approximate pinhole camera.

    Attributes
    ----------
    tilt_x_deg : tilt of the board normal about the camera's x axis, degrees.
    tilt_y_deg : tilt of the board normal about the camera's y axis, degrees.
    roll_deg : angle of the board's x axis in the image plane, degrees.
    distance_m : distance from the camera to the detected corners' centre, metres.
    """

    tilt_x_deg: float
    tilt_y_deg: float
    roll_deg: float
    distance_m: float


def view_geometry(detection: Detection, image_size: tuple[int, int]) -> ViewGeometry | None:
    """Board orientation in the camera frame, for hints only.

    Without known intrinsics a pinhole with focal length = image width and the
    principal point at the image centre is assumed: good to a few degrees, which is
    enough to tell which way to tilt next.
    """
    width, height = image_size
    camera = CameraIntrinsics(
        np.array([[float(width), 0.0, width / 2.0], [0.0, float(width), height / 2.0], [0.0, 0.0, 1.0]]),
        np.zeros(5), image_size,
    )
    try:
        target2cam, _ = estimate_target2cam(detection, camera)
    except (ValueError, cv2.error):
        return None
    normal = target2cam[:3, 2]  # board z (into the board), camera frame
    x_axis = target2cam[:3, 0]
    centre = target2cam[:3, :3] @ detection.object_points.mean(axis=0) + target2cam[:3, 3]
    return ViewGeometry(
        math.degrees(math.atan2(normal[1], normal[2])),
        math.degrees(math.atan2(normal[0], normal[2])),
        math.degrees(math.atan2(x_axis[1], x_axis[0])),
        float(np.linalg.norm(centre)),
    )


@dataclass(frozen=True)
class PoseSpread:
    """How varied the samples are.

    Attributes
    ----------
    samples : number of samples.
    rotation_deg : largest rotation between the gripper orientations of two samples, degrees.
    translation_mm : largest distance between the TCP positions of two samples, mm.
    rotation_axes : independent rotation axes exercised (0-3): the principal
        directions of the samples' rotations relative to the first one with an RMS of
        at least 5 degrees.
    tilt_x_range_deg, tilt_y_range_deg, roll_range_deg : ranges of the board view
        angles (see :class:`ViewGeometry`), None without views.
    distance_ratio : (max - min) / mean of the camera-to-board distances, None without views.
    """

    samples: int
    rotation_deg: float
    translation_mm: float
    rotation_axes: int
    tilt_x_range_deg: float | None = None
    tilt_y_range_deg: float | None = None
    roll_range_deg: float | None = None
    distance_ratio: float | None = None


def pose_spread(gripper2base: Array, views: Sequence[ViewGeometry | None] = ()) -> PoseSpread:
    """Spread of sample poses.

    Parameters
    ----------
    gripper2base : (N, 4, 4) TCP poses in the base frame, metres.
    views : the board views of the samples where known (None elsewhere).
    """
    poses = np.asarray(gripper2base, dtype=float).reshape(-1, 4, 4)
    n = len(poses)
    if n < 2:
        rotation_deg = translation_mm = 0.0
        axes = 0
    else:
        rotations = poses[:, :3, :3]
        relative = np.einsum("ji,njk->nik", rotations[0], rotations)  # R_0^T R_i
        pairwise = np.einsum("aji,bjk->abik", rotations, rotations)  # R_a^T R_b
        rotation_deg = float(np.degrees(np.max(rotation_angle(pairwise))))
        positions = poses[:, :3, 3]
        translation_mm = float(np.max(np.linalg.norm(positions[:, None] - positions[None], axis=-1)) * 1000.0)
        rotvecs = np.array([rotvec_from_rotation(r) for r in relative[1:]])
        rms = np.linalg.svd(rotvecs, compute_uv=False) / math.sqrt(len(rotvecs))
        axes = int(np.sum(rms > math.radians(5.0)))
    known = [v for v in views if v is not None]
    if len(known) >= 2:
        def span(values: list[float]) -> float:
            return float(max(values) - min(values))

        distances = [v.distance_m for v in known]
        rolls = np.unwrap(np.radians([v.roll_deg for v in known]))
        return PoseSpread(
            n, rotation_deg, translation_mm, axes,
            span([v.tilt_x_deg for v in known]), span([v.tilt_y_deg for v in known]),
            float(np.degrees(rolls.max() - rolls.min())), span(distances) / float(np.mean(distances)),
        )
    return PoseSpread(n, rotation_deg, translation_mm, axes)


def next_pose_hint(spread: PoseSpread) -> str:
    """A suggestion for the next pose, from what the samples so far lack."""
    if spread.samples == 0:
        return "put the board in view and hold still"
    if spread.samples == 1:
        return "move to a pose tilted 20-40 deg from this one"
    if spread.rotation_deg < 20.0:
        return f"more rotation needed (only {spread.rotation_deg:.0f} deg between poses so far): tilt 20-40 deg"
    if spread.tilt_x_range_deg is not None and spread.tilt_y_range_deg is not None:
        if spread.tilt_x_range_deg < 20.0 and spread.tilt_x_range_deg <= spread.tilt_y_range_deg:
            return "tilt about the camera's x axis (the board's top or bottom edge nearer)"
        if spread.tilt_y_range_deg < 20.0:
            return "tilt about the camera's y axis (the board's left or right edge nearer)"
    if spread.rotation_axes < 2:
        return "rotate about a different axis: the rotations so far share one axis"
    if spread.roll_range_deg is not None and spread.roll_range_deg < 30.0:
        return "rotate about the camera's optical axis"
    if spread.distance_ratio is not None and spread.distance_ratio < 0.15:
        return "vary the distance to the board"
    return "good spread: keep varying tilt, roll and distance"


def format_spread(spread: PoseSpread) -> str:
    if spread.samples < 2:
        return "spread: none yet"
    axes = "axis" if spread.rotation_axes == 1 else "axes"
    return (f"spread {spread.rotation_deg:.0f} deg about {spread.rotation_axes} {axes}, "
            f"{spread.translation_mm:.0f} mm")


# --------------------------------------------------------------------------------------
# Session files
# --------------------------------------------------------------------------------------


@dataclass
class Sample:
    """One committed sample.

    Attributes
    ----------
    image : file name in ``images/``.
    tcp_pose : (6,) gripper2base as x, y, z (metres) and rotation vector (radians).
    controller_time : RTDE timestamp of the pose, seconds since the controller started.
    host_time : host Unix time when the image was read, seconds.
    run : which capture run took it (1 for the first).
    corners : board corners found in the image.
    view : how the board was seen (for hints), when known.
    """

    image: str
    tcp_pose: Array
    controller_time: float | None
    host_time: float | None
    run: int
    corners: int | None = None
    view: ViewGeometry | None = None


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def tool_versions() -> dict[str, str]:
    """Versions of the tools that wrote a session."""
    from importlib import metadata

    try:
        ur_rtde_version = metadata.version("ur_rtde")
    except metadata.PackageNotFoundError:
        ur_rtde_version = "unknown"
    return {"handeye": __version__, "ur_rtde": ur_rtde_version, "opencv": cv2.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def _board_mapping_without_paths(board: Board) -> dict[str, Any]:
    data = board_to_mapping(board)
    if isinstance(data.get("dictionary"), dict) and "file" in data["dictionary"]:
        data["dictionary"] = {"file": Path(data["dictionary"]["file"]).name}
    return data


def _csv_float(value: float | None) -> str:
    return "" if value is None else repr(float(value))


class SessionWriter:
    """Writes one capture session folder; every sample is committed atomically.

    Build with :meth:`create` (a new folder) or :meth:`resume` (an existing one).
    """

    def __init__(self, root: Path, setup: str, board: Board, samples: list[Sample], meta: dict[str, Any],
                 first_free_number: int) -> None:
        self.root = root
        self.images_dir = root / "images"
        self.setup = setup
        self.board = board
        self.samples = samples
        self.meta = meta
        self.run = len(meta.get("runs", [])) + 1
        self._next_number = first_free_number
        self._lock: Any = None
        self.orphans: list[str] = []

    # -- opening ------------------------------------------------------------------------

    @staticmethod
    def check_new(root: Path) -> None:
        """Raise :class:`UsageError` unless ``root`` can hold a new session."""
        if root.exists() and not root.is_dir():
            raise UsageError(f"{root} exists and is not a folder: choose a new session folder")
        if root.is_dir() and any(root.iterdir()):
            raise UsageError(
                f"{root} exists and is not empty: pass --resume to add samples to that session, or choose a new folder"
            )

    @classmethod
    def create(cls, root: Path, setup: str, board: Board, board_file: Path) -> SessionWriter:
        """Make a new session folder: images/, board.yaml, an empty robot.csv, session.yaml."""
        cls.check_new(root)
        if setup not in SETUPS:
            raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")
        (root / "images").mkdir(parents=True, exist_ok=True)
        writer = cls(root, setup, board, [], {"created": _now_iso(), "runs": []}, 0)
        writer._acquire_lock()
        _copy_board(board_file, board, root)
        writer._write_csv()
        writer._write_meta()
        return writer

    @classmethod
    def resume(cls, root: Path, setup: str | None, board_file: Path | None) -> SessionWriter:
        """Open an existing capture session to append to it.

        Raises
        ------
        UsageError
            No such folder, or ``setup``/``board_file`` contradict the session.
        SessionError
            The folder is not a capture session or is inconsistent.
        """
        if not root.is_dir():
            raise UsageError(f"--resume: {root} does not exist: nothing to resume (leave out --resume to start it)")
        session_file = root / "session.yaml"
        if not session_file.is_file():
            raise SessionError(f"{root} has no session.yaml: it is not a handeye capture session, cannot resume it")
        meta = load_yaml_mapping(session_file, "session", SessionError)
        if meta.get("format") != SESSION_FORMAT:
            raise SessionError(
                f"{session_file} was not written by handeye capture (format {meta.get('format')!r}): "
                "capture into a new folder"
            )
        session_setup = meta.get("setup")
        if session_setup not in SETUPS:
            raise SessionError(f"{session_file}: setup must be eye-in-hand or eye-to-hand, got {session_setup!r}")
        if setup is not None and setup != session_setup:
            raise UsageError(f"--setup {setup} contradicts the session's setup {session_setup}: leave out --setup")
        own_board_file = root / "board.yaml"
        if not own_board_file.is_file():
            raise SessionError(f"{root} has no board.yaml: the session is incomplete")
        board = load_board(own_board_file)
        if board_file is not None:
            given = load_board(board_file)
            if _board_mapping_without_paths(given) != _board_mapping_without_paths(board):
                raise UsageError(
                    f"--board {board_file} differs from the session's board.yaml ({board.describe()}): "
                    "leave out --board to use the session's board, or capture into a new folder"
                )
        images_dir = root / "images"
        if not images_dir.is_dir():
            raise SessionError(f"{root} has no images/ folder: the session is incomplete")
        samples = _read_capture_csv(root / "robot.csv", images_dir, meta)
        numbers = [int(m.group(1)) for p in images_dir.iterdir() if (m := _IMAGE_NUMBER.match(p.name))]
        numbers += [int(m.group(1)) for s in samples if (m := _IMAGE_NUMBER.match(s.image))]
        writer = cls(root, session_setup, board, samples, meta, max(numbers, default=-1) + 1)
        named = {s.image for s in samples}
        writer.orphans = sorted(
            p.name for p in images_dir.iterdir() if _IMAGE_NUMBER.match(p.name) and p.name not in named
        )
        writer._acquire_lock()
        return writer

    def _acquire_lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on POSIX: no lock
            return
        handle = open(self.root / ".capture.lock", "a")  # held until close()
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            handle.close()
            raise UsageError(f"another handeye capture is writing to {self.root}: stop it first") from err
        self._lock = handle

    def close(self) -> None:
        """Release the session lock."""
        if self._lock is not None:
            try:
                os.unlink(self._lock.name)
            except OSError:
                pass
            self._lock.close()
            self._lock = None

    # -- samples --------------------------------------------------------------------------

    def begin_run(self, info: dict[str, Any]) -> None:
        """Record a new capture run in session.yaml."""
        self.meta.setdefault("runs", []).append({"run": self.run, "started": _now_iso(), **info, "samples_added": 0})
        self._write_meta()

    def end_run(self, stopped: str) -> None:
        run = self._current_run()
        if run is not None:
            run["ended"] = _now_iso()
            run["stopped"] = stopped
            self._write_meta()

    def _current_run(self) -> dict[str, Any] | None:
        runs = self.meta.get("runs") or []
        return runs[-1] if runs and runs[-1].get("run") == self.run else None

    def next_image_name(self) -> str:
        while True:
            name = f"{self._next_number:03d}.png"
            if not any((self.images_dir / f"{self._next_number:03d}{s}").exists() for s in (".png", ".jpg")):
                return name
            self._next_number += 1

    def add(self, png: bytes, state: RobotState, frame: Frame, corners: int, view: ViewGeometry | None) -> Sample:
        """Commit one sample: the image, then its row in robot.csv, then session.yaml."""
        name = self.next_image_name()
        path = self.images_dir / name
        if path.exists():  # pragma: no cover - next_image_name skips existing files
            raise SessionError(f"{path} exists: never overwritten")
        atomic_write_bytes(path, png)
        self._next_number += 1
        sample = Sample(name, np.asarray(state.tcp_pose, dtype=float).copy(), state.controller_time,
                        frame.host_time, self.run, corners, view)
        self.samples.append(sample)
        try:
            self._write_csv()
        except BaseException:
            self.samples.pop()  # the image stays as an orphan; robot.csv is unchanged
            raise
        run = self._current_run()
        if run is not None:
            run["samples_added"] = run.get("samples_added", 0) + 1
        self._write_meta()
        return sample

    def undo(self) -> Sample | None:
        """Remove the last sample of this run: its row first, then its image."""
        if not self.samples or self.samples[-1].run != self.run:
            return None
        sample = self.samples.pop()
        self._write_csv()
        try:
            (self.images_dir / sample.image).unlink()
        except FileNotFoundError:
            pass
        self._next_number = min(self._next_number, int(Path(sample.image).stem))
        run = self._current_run()
        if run is not None:
            run["samples_added"] = max(run.get("samples_added", 1) - 1, 0)
        self._write_meta()
        return sample

    def samples_this_run(self) -> int:
        return sum(1 for s in self.samples if s.run == self.run)

    # -- files ----------------------------------------------------------------------------

    def _write_csv(self) -> None:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for s in self.samples:
            writer.writerow([s.image, *(repr(float(v)) for v in s.tcp_pose),
                             _csv_float(s.controller_time), _csv_float(s.host_time)])
        atomic_write_text(self.root / "robot.csv", out.getvalue())

    def _write_meta(self) -> None:
        data: dict[str, Any] = {
            "format": SESSION_FORMAT,
            "format_version": 1,
            "setup": self.setup,
            "board": "board.yaml",
        }
        for key in ("created",):
            if key in self.meta:
                data[key] = self.meta[key]
        data["updated"] = _now_iso()
        runs = self.meta.get("runs") or []
        if runs:
            last = runs[-1]
            data["robot"] = {"host": last.get("robot_host"), "controller_version": last.get("controller_version")}
            data["camera"] = last.get("camera")
            data["tools"] = last.get("tools")
        data["runs"] = runs
        data["samples"] = [_sample_meta(s) for s in self.samples]
        atomic_write_text(
            self.root / "session.yaml",
            "# handeye capture session: read by `handeye solve` (setup) and `handeye capture --resume`\n"
            "# controller_time: RTDE timestamp (s since controller start); host_time: Unix time (s)\n"
            + dump_yaml(data),
        )
        self.meta = {**self.meta, **{k: v for k, v in data.items() if k != "samples"}}


def _sample_meta(sample: Sample) -> dict[str, Any]:
    entry: dict[str, Any] = {"image": sample.image, "controller_time": sample.controller_time,
                             "host_time": sample.host_time, "run": sample.run}
    if sample.corners is not None:
        entry["corners"] = sample.corners
    if sample.view is not None:
        entry["view_deg"] = [round(sample.view.tilt_x_deg, 3), round(sample.view.tilt_y_deg, 3),
                             round(sample.view.roll_deg, 3)]
        entry["distance"] = round(sample.view.distance_m, 5)
    return entry


def _copy_board(board_file: Path, board: Board, root: Path) -> None:
    """Copy the board file into the session (with its dictionary file, if it has one)."""
    if isinstance(board, CharucoBoard) and board.dictionary.file is not None:
        dictionary = Path(board.dictionary.file)
        atomic_write_bytes(root / dictionary.name, dictionary.read_bytes())
        mapping = _board_mapping_without_paths(board)
        atomic_write_text(root / "board.yaml",
                          f"# copied by handeye capture from {board_file}\n" + dump_yaml(mapping))
        return
    atomic_write_bytes(root / "board.yaml", board_file.read_bytes())


def _read_capture_csv(path: Path, images_dir: Path, meta: dict[str, Any]) -> list[Sample]:
    """Samples of an existing capture session (robot.csv checked with the solve reader too)."""
    if not path.is_file():
        raise SessionError(f"{path.parent} has no robot.csv: the session is incomplete")
    text = path.read_text(encoding="utf-8")
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(h.strip() for h in rows[0]) != CSV_COLUMNS:
        raise SessionError(
            f"{path}: header is not {','.join(CSV_COLUMNS)}: robot.csv was not written by handeye capture, "
            "cannot resume; capture into a new folder"
        )
    if len(rows) > 1:
        read_robot_csv(path)  # the solve reader accepts it: values, names, units
    extra = {e.get("image"): e for e in meta.get("samples") or [] if isinstance(e, dict)}
    samples = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(CSV_COLUMNS):
            raise SessionError(f"{path}:{line}: expected {len(CSV_COLUMNS)} columns, got {len(row)}")
        name = row[0]
        if not (images_dir / name).is_file():
            raise SessionError(
                f"{path}:{line}: image {name} is not in {images_dir}: restore it or remove its row before resuming"
            )
        info = extra.get(name, {})
        view = info.get("view_deg")
        samples.append(Sample(
            name, np.array([float(v) for v in row[1:7]]),
            float(row[7]) if row[7] else None, float(row[8]) if row[8] else None,
            int(info.get("run", 0) or 0), info.get("corners"),
            ViewGeometry(*map(float, view), float(info.get("distance", 1.0)))
            if isinstance(view, list) and len(view) == 3 else None,
        ))
    return samples


# --------------------------------------------------------------------------------------
# Interactive keys
# --------------------------------------------------------------------------------------


class TerminalKeys:
    """Single key presses from a terminal (cbreak mode: no Enter needed, no echo).

    Raises
    ------
    UsageError
        On entering, when standard input is not a terminal.
    """

    def __init__(self, stream: Any = None) -> None:
        self._stream = stream if stream is not None else sys.stdin
        self._fd: int | None = None
        self._saved: Any = None
        self.eof = False

    def check_terminal(self) -> int:
        """The terminal's file descriptor; :class:`UsageError` when the stream is no terminal."""
        try:
            fd = self._stream.fileno()
        except (AttributeError, ValueError, io.UnsupportedOperation):
            fd = -1
        if fd < 0 or not os.isatty(fd):
            raise UsageError("interactive capture needs a terminal (Enter, u, q): run it in a terminal or pass --auto")
        return fd

    def __enter__(self) -> TerminalKeys:
        fd = self.check_terminal()
        import termios
        import tty

        self._fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None and self._saved is not None:
            import termios

            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._fd = None

    def read(self, timeout_s: float) -> str:
        """Keys pressed within ``timeout_s`` (may be empty)."""
        if self._fd is None or self.eof:
            time.sleep(timeout_s)
            return ""
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return ""
        data = os.read(self._fd, 64)
        if not data:
            self.eof = True
            return "q"
        return data.decode("utf-8", "replace")


# --------------------------------------------------------------------------------------
# The capture loop
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CaptureSettings:
    """What ``handeye capture`` was asked to do.

    Attributes
    ----------
    robot_host : controller address.
    camera_source : ``--camera`` as given.
    out_dir : the session folder.
    board_file : the board file; None to use ``board.yaml`` (of the session when resuming).
    setup : ``eye-in-hand`` / ``eye-to-hand``; None for the default (or the session's).
    count : stop when the session holds this many samples (resumed ones included).
    auto : capture automatically instead of on Enter.
    settle_s : controller seconds the arm must be still before a sample.
    min_rotation_deg, min_translation_mm : in auto mode, the motion since the last
        sample needed before the next (either suffices).
    resume : append to an existing session.
    """

    robot_host: str
    camera_source: str
    out_dir: Path
    board_file: Path | None = None
    setup: str | None = None
    count: int = 15
    auto: bool = False
    settle_s: float = 1.0
    min_rotation_deg: float = 5.0
    min_translation_mm: float = 25.0
    resume: bool = False


@dataclass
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


class _Terminated(Exception):
    """SIGTERM arrived: finish like Ctrl-C."""


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Capturer:
    """The capture loop over an open robot, camera and session."""

    def __init__(self, settings: CaptureSettings, robot: RobotSource, camera: CameraSource,
                 writer: SessionWriter, echo: Callable[[str], None]) -> None:
        self.settings = settings
        self.robot = robot
        self.camera = camera
        self.writer = writer
        self.echo = echo
        self.detector = BoardDetector(writer.board)
        self.still_since: float | None = None  # controller time the arm became still
        self.still_pose: Array | None = None
        self.armed = True  # auto: the arm moved since the last attempt
        self.category: str | None = None  # last printed robot state

    # -- state tracking -------------------------------------------------------------------

    def update(self, state: RobotState) -> str:
        """Track stillness; return ``blocked:<why>``, ``moving``, ``settling`` or ``ready``."""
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
            settled = state.controller_time - self.still_since >= self.settings.settle_s
            category = "ready" if settled else "settling"
        if category != self.category and category != "settling":
            if category.startswith("blocked:"):
                self.echo(f"robot: {category[8:]}")
            elif not self.settings.auto:  # auto mode prints only what stops it
                self.echo("robot: moving" if category == "moving" else "robot: still")
        if category != "settling":
            self.category = category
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

    # -- taking a sample ------------------------------------------------------------------

    def attempt(self, state: RobotState) -> Sample | None:
        """Take an image after ``state`` (still, unblocked), check, detect, commit."""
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
        sample = self.writer.add(png.tobytes(), after, frame, corners, view)
        self.echo(self.status_line(sample) + note)
        return sample

    def status_line(self, sample: Sample) -> str:
        samples = self.writer.samples
        spread = pose_spread(transform_from_pose_rotvec(np.array([s.tcp_pose for s in samples])),
                             [s.view for s in samples])
        total = self.writer.board.corner_count
        return (f"sample {len(samples)}/{self.settings.count}: {sample.image}, {sample.corners} of {total} corners; "
                f"{format_spread(spread)}; next: {next_pose_hint(spread)}")

    # -- loops ----------------------------------------------------------------------------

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
                    self.echo(
                        f"still, but only {degrees:.1f} deg and {mm:.1f} mm from the last sample "
                        f"(--min-motion {self.settings.min_rotation_deg:g},{self.settings.min_translation_mm:g}): "
                        "move further"
                    )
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
                elif time.monotonic() - pending > self.settings.settle_s + 10.0:
                    self.echo("no capture: the arm did not settle; press Enter again when it is still")
                    pending = None
            for key in keys.read(0.01):
                if key in "\r\n":
                    if pending is None:
                        pending = time.monotonic()
                elif key in "uU":
                    removed = self.writer.undo()
                    if removed is None:
                        self.echo("nothing to undo in this run")
                    else:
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


def resolve_board_file(settings: CaptureSettings) -> Path:
    """The board file to use for a new session."""
    if settings.board_file is not None:
        if not settings.board_file.is_file():
            raise UsageError(f"board file {settings.board_file} does not exist")
        return settings.board_file
    default = Path("board.yaml")
    if default.is_file():
        return default
    raise UsageError("no --board given and no board.yaml in the current folder: pass --board FILE")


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
        Before anything is written: bad options, an existing session without
        ``resume``, an unreachable robot, a camera that cannot be opened.
    """
    if settings.count < 1:
        raise UsageError(f"--count must be at least 1, got {settings.count}")
    if settings.settle_s < 0 or not math.isfinite(settings.settle_s):
        raise UsageError(f"--settle must be a number of seconds >= 0, got {settings.settle_s}")
    root = settings.out_dir
    board_file: Path | None = None
    if settings.resume:
        resumed = SessionWriter.resume(root, settings.setup, settings.board_file)
        resumed.close()  # reopened below, after the hardware is up
        if len(resumed.samples) >= settings.count:
            raise UsageError(
                f"{root} already holds {len(resumed.samples)} samples (--count {settings.count}): "
                "raise --count to add more"
            )
    else:
        SessionWriter.check_new(root)
        board_file = resolve_board_file(settings)
        board = load_board(board_file)
    parse_camera_source(settings.camera_source)
    if keys is None and not settings.auto:
        keys = TerminalKeys()
    if keys is not None and not settings.auto:
        keys.check_terminal()  # before anything is opened or written
    with NativeStderr() as native, _terminate_as_interrupt():
        camera = CameraSource(settings.camera_source, native)
        robot = RobotSource(settings.robot_host, native)
        writer: SessionWriter | None = None
        try:
            camera.open()
            robot.open()
            try:
                if settings.resume:
                    writer = SessionWriter.resume(root, settings.setup, settings.board_file)
                else:
                    assert board_file is not None  # set above for a new session
                    writer = SessionWriter.create(root, settings.setup or "eye-in-hand", board, board_file)
            except OSError as err:
                raise SessionError(
                    f"cannot write the session in {root} ({err.strerror or err}): check the folder's permissions "
                    "and free space"
                ) from err
            return _capture_with(settings, robot, camera, writer, echo, keys)
        finally:
            robot.close()
            camera.close()
            if writer is not None:
                writer.close()


def _capture_with(settings: CaptureSettings, robot: RobotSource, camera: CameraSource, writer: SessionWriter,
                  echo: Callable[[str], None], keys: TerminalKeys | None) -> CaptureReport:
    writer.begin_run({
        "mode": "auto" if settings.auto else "interactive",
        "robot_host": robot.host,
        "controller_version": robot.controller_version,
        "camera": camera.metadata(),
        "tools": tool_versions(),
        "settle_s": settings.settle_s,
        "min_motion": {"rotation_deg": settings.min_rotation_deg, "translation_mm": settings.min_translation_mm},
        "count": settings.count,
    })
    state = "resumed with " + _plural(len(writer.samples), "sample") if settings.resume else "new"
    echo(f"handeye capture {__version__}: {robot.describe()}, {camera.describe()}")
    echo(f"session {writer.root} ({state}), {writer.setup}, board {writer.board.describe()}")
    for orphan in writer.orphans:
        echo(f"note: images/{orphan} has no row in robot.csv (left by an interrupted capture): ignored")
    if settings.auto:
        echo(f"auto: a sample whenever the arm has been still for {settings.settle_s:g} s after moving "
             f"{settings.min_rotation_deg:g} deg or {settings.min_translation_mm:g} mm; "
             f"{settings.count} samples wanted")
    else:
        echo(f"interactive: Enter captures, u undoes the last sample, q finishes; {settings.count} samples wanted")
    capturer = _Capturer(settings, robot, camera, writer, echo)
    error: str | None = None
    try:
        if settings.auto:
            stopped = capturer.run_auto()
        else:
            assert keys is not None
            with keys:
                stopped = capturer.run_interactive(keys)
    except (KeyboardInterrupt, _Terminated):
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


def parse_min_motion(text: str) -> tuple[float, float]:
    """``"DEG,MM"`` -> (degrees, millimetres), both finite and >= 0.

    Raises
    ------
    UsageError
        Not two numbers separated by a comma.
    """
    parts = [p.strip() for p in text.split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        degrees, mm = float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"--min-motion expects DEG,MM such as 5,25, got {text!r}") from None
    if not (math.isfinite(degrees) and math.isfinite(mm)) or degrees < 0 or mm < 0:
        raise UsageError(f"--min-motion expects two numbers >= 0 (DEG,MM), got {text!r}")
    return degrees, mm

