"""The live view of ``handeye capture --view``: a small web page served by the capture itself.

The page (``view.html`` beside this module, one file with inline CSS and JavaScript,
no external assets) shows the newest camera frame with the detected board corners and
axes, the samples so far (thumbnails, corners, board fill), where the corners have landed
in the image, the pose spread against the targets of
:func:`handeye_cli.core.coverage.next_pose_hint`, and the 1-sigma the result would have if
the session were solved now. Its buttons take a sample and undo the last one.

Threads, and who may touch what:

capture loop (the caller's thread)
    Calls the hooks of :class:`CaptureHooks` (:class:`LiveView`): :meth:`~LiveView.robot`
    each iteration, :meth:`~LiveView.sample_added` / :meth:`~LiveView.samples_changed`
    after a sample or an undo, :meth:`~LiveView.keys` for the page's actions. Each hook
    only stores references or drains a queue under a lock: nothing in them waits.
preview (``handeye-view-preview``)
    While somebody watches, takes the camera's newest frame, detects the board, draws
    the corners and axes and publishes the JPEG (at most :data:`PREVIEW_MAX_FPS`).
analysis (``handeye-view-analysis``)
    After a sample or an undo: thumbnails, board fill, the corner coverage, the spread,
    and (at most every :data:`PREDICT_INTERVAL_S`) the solve of the samples so far
    (:func:`handeye_cli.pipeline.solve.solve_observations`, as ``handeye solve`` would).
server (``handeye-view-server``, one more thread per connection)
    :class:`http.server.ThreadingHTTPServer`; reads what the others published from the
    :class:`ViewState` holder and queues page actions. A client that stalls blocks only
    its own thread (socket timeout :data:`CLIENT_TIMEOUT_S`); one that disconnects ends
    its thread (broken pipes are expected, not errors).

The page's take and undo reach the capture loop as the keys the terminal gives
(``"\\n"``, ``"u"``), so they go through the same code as the keyboard. They are
accepted only from 127.0.0.1 (or ::1) unless ``allow_remote``; every host that can reach
the socket may watch.

Routes: ``GET /`` (the page), ``GET /state.json``, ``GET /frame.jpg?after=N`` (waits up to
:data:`FRAME_WAIT_S` for a frame newer than N), ``GET /stream.mjpg`` (MJPEG, for other
viewers), ``GET /thumb/NAME``, ``POST /action`` with JSON ``{"action": "take" | "undo"}``.
"""

from __future__ import annotations

import ipaddress
import json
import math
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.camera import CameraError, CameraSource
from handeye_cli.capture.robot import RobotState
from handeye_cli.core.board import Board
from handeye_cli.core.coverage import (
    board_fill,
    format_spread,
    next_pose_hint,
    pose_spread,
    spread_targets,
)
from handeye_cli.core.errors import HandEyeError, UsageError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.model import Detection, DetectionOutcome
from handeye_cli.io.session import Sample, SessionWriter
from handeye_cli.vision.detect import BoardDetector, detect_images
from handeye_cli.vision.intrinsics import COVERAGE_GRID, coverage_grid
from handeye_cli.vision.overlays import DETECTED_BGR, draw_detection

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
_BOUNDARY = "handeyeframe"


# --------------------------------------------------------------------------------------
# --view [HOST:]PORT
# --------------------------------------------------------------------------------------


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
        raise UsageError(f"--view expects [HOST:]PORT such as 8080 or 127.0.0.1:8080, got {text!r}")
    port_text = match["port"]
    if not port_text.isdigit():
        raise UsageError(f"--view expects [HOST:]PORT with a port number such as 8080, got {text!r}")
    port = int(port_text)
    if port > 65535:
        raise UsageError(f"--view port must be 0-65535 (0: a free port), got {port}")
    if match["v6"] is not None:
        try:
            return str(ipaddress.IPv6Address(match["v6"])), port
        except ValueError:
            raise UsageError(f"--view host {match['v6']!r} is no IPv6 address") from None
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
        raise UsageError(f"--view host {host!r} is no IP address or host name: give e.g. 127.0.0.1:8080")
    return host, port


def _url_host(host: str) -> str:
    if host in ("0.0.0.0", "::"):
        return "127.0.0.1"  # listening everywhere: this machine's own address works in a browser here
    return f"[{host}]" if ":" in host else host


# --------------------------------------------------------------------------------------
# What the threads publish, and what the server reads
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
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

    # -- writers ----------------------------------------------------------------------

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

    # -- readers ------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# The hooks the capture loop calls
# --------------------------------------------------------------------------------------


class CaptureHooks:
    """What the capture loop tells a view; this base class ignores it all (no ``--view``)."""

    def robot(self, category: str, state: RobotState) -> None:
        """One loop iteration: the robot's state and the loop's category for it."""

    def sample_added(self, samples: Sequence[Sample], image: Image, detection: Detection) -> None:
        """A sample was committed (the last of ``samples``), from ``image`` with ``detection``."""

    def samples_changed(self, samples: Sequence[Sample]) -> None:
        """The session's samples changed otherwise (an undo)."""

    def keys(self) -> str:
        """Page actions waiting for the loop, as the keys the terminal would give."""
        return ""


class LiveView(CaptureHooks):
    """The live view: the HTTP server, the preview and analysis threads, and the loop's hooks.

    Build with :meth:`bind` before anything is opened (a bad address fails early), then
    :meth:`start` once the camera and the session are open; :meth:`close` at the end.
    """

    def __init__(self, server: _ViewServer, interactive: bool) -> None:
        self.server = server
        self.interactive = interactive
        self.state: ViewState | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._echo: Callable[[str], None] = print
        self._analysis: _Analysis | None = None

    @classmethod
    def bind(cls, address: tuple[str, int], allow_remote: bool, interactive: bool) -> LiveView:
        """Listen on ``address`` (host, port; port 0: a free one); nothing is served yet.

        Raises
        ------
        UsageError
            The address cannot be listened on (in use, not this machine's, unknown name).
        """
        host, port = address
        try:
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            if not _is_ip(host):
                family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
            server = _ViewServer((host, port), family, allow_remote)
        except OSError as err:
            where = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
            raise UsageError(
                f"cannot serve the live view on {where} ({err.strerror or err}): give an address of this machine "
                "and a free port, or port 0 for any free one"
            ) from None
        return cls(server, interactive)

    @property
    def url(self) -> str:
        host, port = self.server.server_address[:2]
        return f"http://{_url_host(str(host))}:{port}/"

    def describe(self) -> str:
        host = str(self.server.server_address[0])
        who = "any host" if self.server.allow_remote else "this machine only"
        where = " (listening on all interfaces)" if host in ("0.0.0.0", "::") else ""
        actions = f"take/undo from {who}" if self.interactive else "watch only (the capture takes the samples itself)"
        return f"live view: {self.url}{where}; {actions}"

    def start(self, camera: CameraSource, writer: SessionWriter, count: int, echo: Callable[[str], None]) -> None:
        """Serve: the page, the preview of ``camera`` and the analysis of the session's samples.

        ``echo`` prints a line; :meth:`echo` prints through it and shows the line on the page.
        """
        self._echo = echo
        self.state = ViewState("interactive" if self.interactive else "auto", count, writer.board.corner_count,
                               str(writer.root))
        self.server.state = self.state
        self._analysis = _Analysis(self.state, writer.board, writer.root, writer.setup, self._stop)
        self._analysis.submit(tuple(writer.samples), None)
        self._threads = [
            threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.2},
                             name="handeye-view-server", daemon=True),
            threading.Thread(target=_run_preview, args=(self.state, camera, writer.board, self._stop),
                             name="handeye-view-preview", daemon=True),
            threading.Thread(target=self._analysis.run, name="handeye-view-analysis", daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def echo(self, line: str) -> None:
        """Print a status line and show it on the page."""
        if self.state is not None:
            self.state.put_log(line)
        self._echo(line)

    # -- hooks ------------------------------------------------------------------------

    def robot(self, category: str, state: RobotState) -> None:
        if self.state is not None:
            self.state.put_robot(category, state)

    def sample_added(self, samples: Sequence[Sample], image: Image, detection: Detection) -> None:
        if self._analysis is not None:
            self._analysis.submit(tuple(samples), (samples[-1].image, image, detection))

    def samples_changed(self, samples: Sequence[Sample]) -> None:
        if self._analysis is not None:
            self._analysis.submit(tuple(samples), None)

    def keys(self) -> str:
        if self.state is None:
            return ""
        actions = self.state.take_actions()
        for action in actions:
            self.echo(f"live view: {'take a sample' if action == 'take' else 'undo the last sample'}")
        return "".join(ACTION_KEYS[a] for a in actions)

    def close(self) -> None:
        self._stop.set()
        if self.state is not None:
            self.state.close()
        if self._threads:
            self.server.shutdown()
        self.server.server_close()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------------
# Preview: the newest frame with the board drawn
# --------------------------------------------------------------------------------------


def _run_preview(state: ViewState, camera: CameraSource, board: Board, stop: threading.Event) -> None:
    detector = BoardDetector(board)
    last_monotonic = 0.0
    while not stop.is_set():
        if not state.watched():
            state.viewer_arrived.clear()
            state.viewer_arrived.wait(0.5)
            continue
        started = time.monotonic()
        try:
            frame = camera.fresh_frame(after=last_monotonic, frames=1, timeout_s=1.0)
        except CameraError:
            stop.wait(0.5)  # the capture loop reports the camera's failure
            continue
        last_monotonic = frame.monotonic
        try:
            jpeg, corners = render_preview(frame.image, detector, board)
        except Exception as err:  # noqa: BLE001 - the view must never stop the capture: skip the frame
            state.put_log(f"live view: cannot draw frame {frame.number} ({type(err).__name__}: {err})")
            stop.wait(1.0)
            continue
        state.put_frame(PreviewFrame(jpeg, frame.number, frame.host_time, corners))
        stop.wait(max(0.0, started + 1.0 / PREVIEW_MAX_FPS - time.monotonic()))


def render_preview(image: Image, detector: BoardDetector, board: Board,
                   max_width: int = PREVIEW_MAX_WIDTH) -> tuple[bytes, int | None]:
    """A camera frame shrunk to ``max_width``, with the board's corners and axes drawn, as JPEG.

    Parameters
    ----------
    image : (H, W, 3) BGR or (H, W) grey, uint8.
    detector : a detector of ``board`` (used from this thread only).

    Returns
    -------
    (JPEG bytes, corners found or None when the board is not in view)
    """
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    height, width = bgr.shape[:2]
    if width > max_width:
        bgr = cv2.resize(bgr, (max_width, int(round(height * max_width / width))), interpolation=cv2.INTER_AREA)
    else:
        bgr = bgr.copy()
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    outcome = detector.detect(gray, "live")
    corners = None
    if outcome.detection is not None:
        corners = len(outcome.detection.corner_ids)
        draw_detection(bgr, outcome.detection, board)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, PREVIEW_JPEG_QUALITY])
    if not ok:  # pragma: no cover - JPEG encoding of a uint8 image does not fail
        raise cv2.error("cannot encode the preview as JPEG")
    return buf.tobytes(), corners


# --------------------------------------------------------------------------------------
# Analysis: thumbnails, coverage, spread, the solve so far
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SampleView:
    """What the page shows of one sample; ``detection`` feeds the coverage map and the solve."""

    thumb: bytes | None
    detection: Detection | None
    fill: float | None
    reason: str | None = None  # why there is no detection (a resumed image the board is not found in)


class _Analysis:
    """The analysis thread: takes the loop's sample lists, publishes what the page shows of them."""

    def __init__(self, state: ViewState, board: Board, root: Path, setup: str, stop: threading.Event) -> None:
        self.state, self.board, self.root, self.setup, self.stop = state, board, root, setup, stop
        self._cond = threading.Condition()
        self._samples: tuple[Sample, ...] = ()
        self._new: deque[tuple[str, Image, Detection]] = deque()
        self._revision = 0  # counts submits: an undo and a new sample of the same name differ
        self._views: dict[str, _SampleView] = {}
        self._published = 0
        self._predicted = 0
        self._predicted_at = -math.inf

    def submit(self, samples: tuple[Sample, ...], new: tuple[str, Image, Detection] | None) -> None:
        """From the loop: the samples now, and the image of the one just taken (never waits long)."""
        with self._cond:
            self._samples = samples
            if new is not None:
                self._new.append(new)
            self._revision += 1
            self._cond.notify()

    def run(self) -> None:
        while not self.stop.is_set():
            with self._cond:
                self._cond.wait_for(lambda: self._revision != self._published or self.stop.is_set(),
                                    timeout=PREDICT_INTERVAL_S / 2)
                revision, samples, new = self._revision, self._samples, list(self._new)
                self._new.clear()
            try:
                if revision != self._published:
                    for name, image, detection in new:
                        self._views[name] = _SampleView(_thumbnail(image, detection), detection,
                                                        board_fill(detection.image_points, detection.image_size))
                    names = {s.image for s in samples}
                    self._views = {k: v for k, v in self._views.items() if k in names}  # undone ones go
                    self._describe_resumed(samples)
                    self._publish_session(samples)
                    self._published = revision
                if revision != self._predicted and time.monotonic() - self._predicted_at >= PREDICT_INTERVAL_S:
                    self._predicted, self._predicted_at = revision, time.monotonic()
                    self.state.put_prediction(self._predict(samples))
            except Exception as err:  # noqa: BLE001 - the view must never stop the capture
                self.state.put_log(f"live view: analysis failed ({type(err).__name__}: {err})")

    def _describe_resumed(self, samples: tuple[Sample, ...]) -> None:
        """Samples of earlier runs (no detection in memory): detect their images once."""
        todo = [s.image for s in samples if s.image not in self._views]
        if not todo:
            return
        paths = [self.root / "images" / name for name in todo]
        for name, path, outcome in zip(todo, paths, detect_images(paths, self.board, jobs=1)):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            detection = outcome.detection
            self._views[name] = _SampleView(
                None if image is None else _thumbnail(image, detection), detection,
                None if detection is None else board_fill(detection.image_points, detection.image_size),
                outcome.reason)

    def _publish_session(self, samples: tuple[Sample, ...]) -> None:
        views = [self._views.get(s.image) for s in samples]
        rows = []
        for sample, view in zip(samples, views):
            rows.append({"image": sample.image, "run": sample.run, "corners": sample.corners,
                         "fill": None if view is None or view.fill is None else round(view.fill, 4),
                         "thumb": view is not None and view.thumb is not None})
        detections = [v.detection for v in views if v is not None and v.detection is not None]
        spread = pose_spread(transform_from_pose_rotvec(np.array([s.tcp_pose for s in samples]).reshape(-1, 6)),
                             [s.view for s in samples])
        session = {
            "samples": rows,
            "coverage": _coverage_json(detections),
            "spread": {"text": format_spread(spread), "hint": next_pose_hint(spread),
                       "targets": [{"name": t.name, "value": None if t.value is None else round(t.value, 3),
                                    "target": t.target, "unit": t.unit, "met": t.met}
                                   for t in spread_targets(spread)]},
        }
        thumbs = {s.image: v.thumb for s, v in zip(samples, views) if v is not None and v.thumb is not None}
        self.state.put_session(session, thumbs)

    def _predict(self, samples: tuple[Sample, ...]) -> dict[str, Any]:
        """Solve the samples so far as ``handeye solve`` would; the refinement's 1-sigma."""
        from handeye_cli.io.camera_file import load_camera
        from handeye_cli.io.poses import RobotPoses
        from handeye_cli.pipeline.observe import gather_observations
        from handeye_cli.pipeline.solve import MIN_POSES, solve_observations

        n = len(samples)
        if n < MIN_POSES:
            return {"status": "waiting", "samples": n,
                    "message": f"{n} of the {MIN_POSES} samples a solve needs"}
        started = time.monotonic()
        camera_file = self.root / "camera.yaml"
        try:
            camera = load_camera(camera_file) if camera_file.is_file() else None
            tcp = np.array([s.tcp_pose for s in samples])
            poses = RobotPoses(transform_from_pose_rotvec(tcp), [s.image for s in samples], "the capture",
                               list(range(2, n + 2)), tcp)
            known = {s.image: DetectionOutcome(s.image, v.detection, v.reason)
                     for s in samples if (v := self._views.get(s.image)) is not None}
            obs = gather_observations(self.root / "images", poses, self.board, camera, self.setup, jobs=1,
                                      detected=known)
            result = solve_observations(obs)
        except HandEyeError as err:
            return {"status": "not yet", "samples": n, "message": str(err)}
        seconds = time.monotonic() - started
        intrinsics = ("camera.yaml" if camera is not None
                      else f"calibrated from these {len(obs.images)} images (no camera.yaml)")
        out: dict[str, Any] = {
            "status": "ok", "samples": n, "transform": result.transform_name, "images_used": len(result.images_used),
            "outliers": len(result.outliers), "intrinsics": intrinsics, "seconds": round(seconds, 3),
            "warnings": list(result.warnings)[:3],
        }
        if result.transform_sigma is None:
            out.update(status="no covariance", message="the refinement did not run or did not lower the cost")
            return out
        sigma = np.asarray(result.transform_sigma, dtype=float)
        out.update(translation_mm=[round(v, 4) for v in (sigma[:3] * 1000.0).tolist()],
                   rotation_deg=[round(v, 5) for v in np.degrees(sigma[3:]).tolist()],
                   translation_norm_mm=round(float(np.linalg.norm(sigma[:3]) * 1000.0), 4),
                   rotation_norm_deg=round(float(np.degrees(np.linalg.norm(sigma[3:]))), 5))
        return out


def _thumbnail(image: Image, detection: Detection | None) -> bytes | None:
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    height, width = bgr.shape[:2]
    scale = THUMB_WIDTH / width
    small = cv2.resize(bgr, (THUMB_WIDTH, max(1, int(round(height * scale)))), interpolation=cv2.INTER_AREA)
    if detection is not None:
        for x, y in detection.image_points * scale:
            cv2.circle(small, (int(round(x * 16)), int(round(y * 16))), 2 * 16, DETECTED_BGR, 1, cv2.LINE_AA, 4)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return buf.tobytes() if ok else None


def _coverage_json(detections: list[Detection]) -> dict[str, Any] | None:
    """Where the corners landed: points (thinned), the grid cells hit, the fraction covered."""
    if not detections:
        return None
    size = detections[0].image_size
    covered = coverage_grid(detections, size, COVERAGE_GRID)
    points = np.concatenate([d.image_points for d in detections])
    step = max(1, math.ceil(len(points) / MAX_COVERAGE_POINTS))
    return {"image_size": list(size), "grid": list(COVERAGE_GRID), "covered": covered.astype(int).tolist(),
            "fraction": round(float(covered.mean()), 4), "corners": int(len(points)),
            "points": np.round(points[::step], 1).tolist()}


# --------------------------------------------------------------------------------------
# The HTTP server
# --------------------------------------------------------------------------------------


class _ViewServer(ThreadingHTTPServer):
    daemon_threads = True  # a connection's thread never holds up the exit
    block_on_close = False

    def __init__(self, address: tuple[str, int], family: int, allow_remote: bool) -> None:
        self.address_family = family
        self.allow_remote = allow_remote
        self.state: ViewState | None = None
        self.page = resources.files("handeye_cli.capture").joinpath("view.html").read_bytes()
        super().__init__(address, _Handler)

    def server_bind(self) -> None:
        """Bind without HTTPServer's ``getfqdn`` (a reverse name lookup that can hang without a network)."""
        import socketserver

        socketserver.TCPServer.server_bind(self)
        host, port = self.server_address[:2]
        self.server_name, self.server_port = str(host), int(port)

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client's failure ends its connection quietly (no traceback on the capture's terminal)."""
        import sys

        err = sys.exc_info()[1]
        if isinstance(err, (ConnectionError, TimeoutError)):
            return
        if self.state is not None:
            self.state.put_log(f"live view: request from {client_address[0]} failed ({type(err).__name__}: {err})")


class _Handler(BaseHTTPRequestHandler):
    server: _ViewServer
    protocol_version = "HTTP/1.1"  # keep-alive for the page's polling
    timeout = CLIENT_TIMEOUT_S  # a stalled client drops out of its own thread
    server_version = "handeye-capture-view"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - BaseHTTPRequestHandler's name
        pass  # the terminal shows the capture's status lines only

    # -- helpers ----------------------------------------------------------------------

    def _client_may_act(self) -> bool:
        return self.server.allow_remote or self.client_address[0] in LOCAL_CLIENTS

    def _host_is_ours(self) -> bool:
        """The Host header names this server: an IP address, ``localhost``, the bound name or this machine's.

        A page of another site whose name was re-pointed at this machine (DNS rebinding)
        sends its own name, and so cannot act.
        """
        host = (self.headers.get("Host") or "").strip().lower()
        name = host[1:host.index("]")] if host.startswith("[") and "]" in host else host.rsplit(":", 1)[0]
        return _is_ip(name) or name in ("localhost", str(self.server.server_address[0]).lower(),
                                        socket.gethostname().lower())

    def _actions_reason(self) -> str:
        state = self.server.state
        if state is not None and state.static["mode"] != "interactive":
            return "the capture runs --auto: it takes the samples itself"
        if self._client_may_act():
            return ""
        return ("take/undo only from this machine (127.0.0.1); this page is read-only from "
                f"{self.client_address[0]}: start the capture with --view-allow-remote to allow it")

    def _send(self, status: HTTPStatus, body: bytes, content_type: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: HTTPStatus, data: Any) -> None:
        self._send(status, json.dumps(data).encode("utf-8"), "application/json; charset=utf-8")

    def _error(self, status: HTTPStatus, message: str) -> None:
        self._json(status, {"error": message})

    # -- routes -----------------------------------------------------------------------

    def do_GET(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        state = self.server.state
        url = urlsplit(self.path)
        if url.path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8",
                       {"Content-Security-Policy": "default-src 'self'; img-src 'self' blob:; "
                                                   "style-src 'unsafe-inline'; script-src 'unsafe-inline'"})
        elif state is None:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "the capture is starting")
        elif url.path == "/state.json":
            self._json(HTTPStatus.OK, state.snapshot(self._client_may_act(), self._actions_reason()))
        elif url.path == "/frame.jpg":
            self._frame(state, parse_qs(url.query).get("after", ["-1"])[0])
        elif url.path == "/stream.mjpg":
            self._stream(state)
        elif url.path.startswith("/thumb/"):
            thumb = state.thumbs.get(unquote(url.path[len("/thumb/"):]))
            if thumb is None:
                self._error(HTTPStatus.NOT_FOUND, "no such sample")
            else:
                self._send(HTTPStatus.OK, thumb, "image/jpeg")
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no page {url.path}")

    def _frame(self, state: ViewState, after_text: str) -> None:
        try:
            after = int(after_text)
        except ValueError:
            self._error(HTTPStatus.BAD_REQUEST, "after must be a frame number")
            return
        if not state.open_stream():
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"more than {MAX_STREAMS} viewers")
            return
        try:
            frame = state.wait_frame(after, FRAME_WAIT_S)
        finally:
            state.close_stream()
        if frame is None:
            self._send(HTTPStatus.NO_CONTENT, b"", "image/jpeg")
            return
        corners = "" if frame.corners is None else str(frame.corners)
        self._send(HTTPStatus.OK, frame.jpeg, "image/jpeg", {"X-Frame-Number": str(frame.number), "X-Corners": corners,
                                                             "X-Frame-Time": f"{frame.host_time:.3f}"})

    def _stream(self, state: ViewState) -> None:
        """MJPEG (multipart/x-mixed-replace) until the client leaves or the capture ends."""
        if not state.open_stream():
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"more than {MAX_STREAMS} viewers")
            return
        self.close_connection = True
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={_BOUNDARY}")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "close")
            self.end_headers()
            last = -1
            while not state.closed:
                state.note_viewer()
                frame = state.wait_frame(last, FRAME_WAIT_S)
                if frame is None:
                    continue
                last = frame.number
                self.wfile.write(f"--{_BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(frame.jpeg)}\r\n"
                                 f"X-Frame-Number: {frame.number}\r\n\r\n".encode("ascii") + frame.jpeg + b"\r\n")
                self.wfile.flush()
        except (ConnectionError, TimeoutError):
            pass  # the viewer left or stalled: only this thread ends
        finally:
            state.close_stream()

    def do_POST(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        state = self.server.state
        if urlsplit(self.path).path != "/action":
            self._error(HTTPStatus.NOT_FOUND, f"no action at {self.path}")
            return
        length_text = self.headers.get("Content-Length") or "0"
        length = int(length_text) if length_text.isdigit() else -1
        if not 0 <= length <= 4096:
            self.close_connection = True
            self._error(HTTPStatus.BAD_REQUEST, "an action is a small JSON body with a Content-Length")
            return
        body = self.rfile.read(length)
        if not self._client_may_act():
            self._error(HTTPStatus.FORBIDDEN, self._actions_reason())
            return
        # Cross-site pages cannot post here: they cannot send JSON without a preflight this
        # server does not answer, their Origin names another host, and a rebound name of
        # theirs is no Host this server answers to.
        origin = self.headers.get("Origin")
        if not self._host_is_ours() or origin is not None and urlsplit(origin).netloc != self.headers.get("Host"):
            self._error(HTTPStatus.FORBIDDEN, f"actions from pages of another site ({origin or 'no origin'}, "
                                              f"host {self.headers.get('Host')}) are refused")
            return
        if (self.headers.get("Content-Type") or "").split(";")[0].strip() != "application/json":
            self._error(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, 'post JSON: {"action": "take"} or {"action": "undo"}')
            return
        try:
            action = json.loads(body.decode("utf-8")).get("action")
        except (ValueError, AttributeError):
            action = None
        if action not in ACTION_KEYS:
            self._error(HTTPStatus.BAD_REQUEST, 'expected {"action": "take"} or {"action": "undo"}')
            return
        if state is None or state.static["mode"] != "interactive":
            self._error(HTTPStatus.CONFLICT, "the capture runs --auto: it takes the samples itself")
            return
        if not state.queue_action(action):
            self._error(HTTPStatus.TOO_MANY_REQUESTS if not state.closed else HTTPStatus.SERVICE_UNAVAILABLE,
                        "the capture has ended" if state.closed else "too many actions waiting for the capture loop")
            return
        self._json(HTTPStatus.ACCEPTED, {"accepted": action})

    def do_OPTIONS(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        self._error(HTTPStatus.METHOD_NOT_ALLOWED, "no cross-origin requests")
