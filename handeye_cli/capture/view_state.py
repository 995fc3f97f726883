"""The live view's shared state: the ``--view`` address, what the threads publish, the constants.

See :mod:`handeye_cli.capture.view` for the threads and who may touch what.
"""

from __future__ import annotations

import ipaddress
import math
import re
import threading
import time
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.robot import RobotState
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.records import record

Image = NDArray[np.uint8]

DEFAULT_HOST = "127.0.0.1"
#: Hosts whose take/undo are accepted without ``allow_remote``.
LOCAL_CLIENTS = ("127.0.0.1", "::1", "::ffff:127.0.0.1")
#: The preview renders at most this many frames a second (detection + JPEG per frame).
PREVIEW_MAX_FPS = 10.0
#: The preview is shrunk to at most this width before detection and encoding, pixels.
PREVIEW_MAX_WIDTH = 960
PREVIEW_JPEG_QUALITY = 80
#: Nobody asked for a frame for this long: the preview stops rendering.
VIEWER_IDLE_S = 5.0
THUMB_WIDTH = 200
#: The solve of the samples so far runs at most this often, seconds.
PREDICT_INTERVAL_S = 1.0
#: ``/frame.jpg?after=N`` waits this long for a newer frame before answering 204.
FRAME_WAIT_S = 2.0
#: A client that neither sends nor reads for this long is dropped, seconds.
CLIENT_TIMEOUT_S = 10.0
#: Open ``/frame.jpg`` waits and ``/stream.mjpg`` streams at most (more get 503).
MAX_STREAMS = 16
#: Page actions waiting for the loop at most (more get 429).
MAX_PENDING_ACTIONS = 8
#: Lines of the capture's output the page shows.
LOG_LINES = 40
#: Corner positions sent for the coverage map at most (evenly thinned beyond).
MAX_COVERAGE_POINTS = 4000

#: Page action -> the key the terminal gives for it.
ACTION_KEYS = {"take": "\n", "undo": "u"}
BOUNDARY = "handeyeframe"


def parse_view_address(text: str) -> tuple[str, int]:
    """``--view`` -> (host, port): ``8080``, ``127.0.0.1:8080``, ``0.0.0.0:0``, ``[::1]:8080``, ``name:8080``.

    The host defaults to :data:`DEFAULT_HOST`; port 0 picks a free port.

    Raises
    ------
    UsageError
        Not ``[HOST:]PORT``, a port outside 0-65535 or a malformed host.
    """
    value = text.strip()
    match = re.fullmatch(r"(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]:|(?P<host>[^:\[\]]+):)?(?P<port>[^:]+)", value)
    if match is None:
        raise UsageError(f"{option('view')} expects [HOST:]PORT such as 8080 or 127.0.0.1:8080, got {text!r}")
    port_text = match["port"]
    if not port_text.isdigit():
        raise UsageError(f"{option('view')} expects [HOST:]PORT with a port number such as 8080, got {text!r}")
    port = int(port_text)
    if port > 65535:
        raise UsageError(f"{option('view')} port must be 0-65535 (0: a free port), got {port}")
    if match["v6"] is not None:
        try:
            return str(ipaddress.IPv6Address(match["v6"])), port
        except ValueError:
            raise UsageError(f"{option('view')} host {match['v6']!r} is no IPv6 address") from None
    host = match["host"]
    if host is None:
        return DEFAULT_HOST, port
    try:
        return str(ipaddress.IPv4Address(host)), port
    except ValueError:
        pass
    if re.fullmatch(r"\d+(\.\d+)*", host) or not re.fullmatch(
            r"(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}"
            r"[A-Za-z0-9])?)*", host):
        raise UsageError(f"{option('view')} host {host!r} is no IP address or host name: give e.g. 127.0.0.1:8080")
    return host, port


def url_host(host: str) -> str:
    if host in ("0.0.0.0", "::"):
        return "127.0.0.1"  # listening everywhere: this machine's own address works in a browser here
    return f"[{host}]" if ":" in host else host


@record
class PreviewFrame:
    """One rendered preview frame.

    Attributes
    ----------
    jpeg : the frame with corners and axes drawn, JPEG.
    number : the camera's frame number.
    host_time : host Unix time the frame was read, seconds.
    corners : board corners found in it, None when the board was not found.
    """

    jpeg: bytes
    number: int
    host_time: float
    corners: int | None


class ViewState:
    """Everything the page shows, behind one lock: the threads publish, the server reads.

    Published objects are never changed afterwards (new ones replace them), so a
    reader holding one needs no lock.
    """

    def __init__(self, mode: str, count: int, corner_total: int, session: str) -> None:
        self._lock = threading.Lock()
        self._new_frame = threading.Condition(self._lock)
        self.closed = False
        self.static = {"mode": mode, "count": count, "corner_total": corner_total, "session": session}
        self.frame: PreviewFrame | None = None
        self.last_viewer = -math.inf  # monotonic time a frame was last asked for
        self.viewer_arrived = threading.Event()
        self.robot: tuple[str, RobotState] | None = None
        self.loop_stats: dict[str, float] = {}
        self._loop_window: list[float] = []  # iteration times in the current window, seconds
        self._loop_window_start: float | None = None
        self._loop_last: float | None = None
        self.session: dict[str, Any] = {"samples": [], "coverage": None, "spread": None}
        self.thumbs: dict[str, bytes] = {}
        self.prediction: dict[str, Any] = {"status": "waiting", "message": "no samples yet"}
        self.log: deque[str] = deque(maxlen=LOG_LINES)
        self.actions: deque[str] = deque()
        self.streams = 0  # open /frame.jpg waits and /stream.mjpg streams

    def put_frame(self, frame: PreviewFrame) -> None:
        with self._new_frame:
            self.frame = frame
            self._new_frame.notify_all()

    def put_robot(self, category: str, state: RobotState) -> None:
        """Called every loop iteration: stores the state and times the iteration."""
        now = time.monotonic()
        with self._lock:
            self.robot = (category, state)
            if self._loop_last is not None:
                self._loop_window.append(now - self._loop_last)
            self._loop_last = now
            if self._loop_window_start is None:
                self._loop_window_start = now
            elif now - self._loop_window_start >= 1.0 and self._loop_window:
                times = self._loop_window
                self.loop_stats = {"window_s": round(now - self._loop_window_start, 3), "iterations": len(times),
                                   "mean_ms": round(1000.0 * sum(times) / len(times), 3),
                                   "max_ms": round(1000.0 * max(times), 3)}
                self._loop_window = []
                self._loop_window_start = now

    def put_session(self, session: dict[str, Any], thumbs: dict[str, bytes]) -> None:
        with self._lock:
            self.session, self.thumbs = session, thumbs

    def put_prediction(self, prediction: dict[str, Any]) -> None:
        with self._lock:
            self.prediction = prediction

    def put_log(self, line: str) -> None:
        with self._lock:
            self.log.append(line)

    def close(self) -> None:
        with self._new_frame:
            self.closed = True
            self.actions.clear()
            self._new_frame.notify_all()
        self.viewer_arrived.set()

    # -- actions (server -> loop) -------------------------------------------------------

    def queue_action(self, action: str) -> bool:
        """Queue a page action for the loop; False when too many are waiting or the capture ended."""
        with self._lock:
            if self.closed or len(self.actions) >= MAX_PENDING_ACTIONS:
                return False
            self.actions.append(action)
            return True

    def take_actions(self) -> list[str]:
        with self._lock:
            actions = list(self.actions)
            self.actions.clear()
            return actions

    # -- viewers (server threads) -------------------------------------------------------

    def open_stream(self) -> bool:
        """Count one more waiting or streaming client; False beyond :data:`MAX_STREAMS`."""
        with self._lock:
            if self.streams >= MAX_STREAMS:
                return False
            self.streams += 1
        self.note_viewer()
        return True

    def close_stream(self) -> None:
        with self._lock:
            self.streams -= 1

    def watched(self) -> bool:
        """True while somebody asked for frames within :data:`VIEWER_IDLE_S`."""
        return time.monotonic() - self.last_viewer < VIEWER_IDLE_S

    def note_viewer(self) -> None:
        self.last_viewer = time.monotonic()
        self.viewer_arrived.set()

    def wait_frame(self, after: int, timeout_s: float) -> PreviewFrame | None:
        """The newest frame unless it is frame ``after``, waiting up to ``timeout_s`` for another; else None.

        A client asks for frames after the last one it got; one that is ahead of the
        camera saw an earlier capture on this port and gets the newest frame at once.
        """
        deadline = time.monotonic() + timeout_s
        with self._new_frame:
            while not self.closed:
                if self.frame is not None and self.frame.number != after:
                    return self.frame
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._new_frame.wait(remaining)
        return None

    def snapshot(self, actions_allowed: bool, actions_reason: str) -> dict[str, Any]:
        """The page's state as a JSON-ready mapping."""
        with self._lock:
            robot, frame, loop_stats = self.robot, self.frame, dict(self.loop_stats)
            session, prediction, log = self.session, self.prediction, list(self.log)
        return {
            **self.static,
            "closed": self.closed,
            "actions": {"allowed": actions_allowed and self.static["mode"] == "interactive" and not self.closed,
                        "reason": actions_reason},
            "robot": _robot_json(robot),
            "frame": None if frame is None else {"number": frame.number, "corners": frame.corners,
                                                 "age_s": round(time.time() - frame.host_time, 3)},
            "loop": loop_stats,
            **session,
            "prediction": prediction,
            "log": log,
        }


def _robot_json(robot: tuple[str, RobotState] | None) -> dict[str, Any] | None:
    if robot is None:
        return None
    category, state = robot
    text = {"ready": "still", "settling": "settling", "moving": "moving"}.get(category, category[8:])
    return {"category": category.split(":")[0], "text": text,
            "linear_mm_s": round(state.linear_speed * 1000.0, 2),
            "angular_deg_s": round(math.degrees(state.angular_speed), 3),
            "controller_time": state.controller_time}


def is_ip_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True
