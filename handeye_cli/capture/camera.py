"""Camera sources and the frame thread: always the newest frame, never a stale one.

A ``--camera`` source is a device index (``0``), a video file, a URL (``rtsp://...``)
or a GStreamer pipeline (a string with ``!``), opened with ``cv2.VideoCapture``;
``sim:RIG`` is a simulated camera (:mod:`handeye_cli.capture.sim_camera`) for digital-twin
runs against a controller emulator or URSim; ``basler:SERIAL``, ``realsense:SERIAL`` and
``genicam:PRODUCER.cti`` are device cameras behind their SDKs (:mod:`handeye_cli.capture.cameras`).
:class:`CameraSource`'s thread reads all of them and keeps only the newest frame, so that
:meth:`CameraSource.fresh_frame` takes an image from the frames that arrive *after* the arm
is known to be still.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture import cameras
from handeye_cli.capture.native_stderr import NativeStderr
from handeye_cli.core.errors import DataError, HandEyeError, Metavar, UsageError, option
from handeye_cli.core.records import record

#: Frames to wait for after the arm is known still (the first may have been exposed before).
FRESH_FRAMES = 2
FRAME_TIMEOUT_S = 3.0


class CameraError(DataError):
    """The camera could not be opened or stopped delivering frames (exit status 1)."""


@record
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
    absolute path), ``"url"``, ``"gstreamer"``, ``"sim"`` (the rig file or folder), or
    a camera backend's name (``"basler"``, ``"realsense"``, ``"genicam"``: target the
    source as given, :mod:`handeye_cli.capture.cameras` opens it).

    Raises
    ------
    UsageError
        A folder, or neither an index, an existing file, a URL nor a pipeline.
    """
    text = source.strip()
    if not text:
        raise UsageError(f"{option('camera_source')} is empty: give a device index (0), a video file, a URL or a "
                         "GStreamer pipeline")
    if text.isdigit():
        return "device", int(text)
    backend = cameras.backend_of(text)
    if backend is not None:
        return backend.name, text
    if text.startswith("sim:"):
        rig = Path(text[4:]).expanduser()
        if not text[4:].strip() or not rig.exists():
            raise UsageError(f"camera source {source!r}: no rig file {text[4:]!r}; give sim:RIG.yaml or "
                             "sim:SESSION (a folder written by handeye simulate)")
        return "sim", str(rig.resolve())
    path = Path(text).expanduser()
    if path.is_dir():
        raise UsageError(f"camera source {source} is a folder: give a video file, a device index, a URL or a pipeline")
    if path.is_file():
        return "file", str(path.resolve())
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", text):
        return "url", text
    if "!" in text:
        return "gstreamer", text
    raise UsageError(f"camera source {source!r} is no device index, existing file, URL (rtsp://...) or GStreamer "
                     "pipeline (with '!'): check the name")


class CameraSource:
    """Frames from a camera source, always the newest (stale frames are dropped).

    A reader thread keeps reading. For a device, URL or pipeline it reads as fast as
    the camera delivers; a video file plays like a live camera: frame ``n`` at ``n / fps``
    seconds after opening, skipping frames when it falls behind, and again from the start
    at the end of the file (a short video can stand in for a camera).
    """

    def __init__(self, source: str, native: NativeStderr | None = None, robot_host: str | None = None,
                 options: Sequence[str] = ()) -> None:
        self.source = source
        self.kind, self._target = parse_camera_source(source)
        self._options = tuple(options)  # KEY=VALUE settings of a device camera
        if self._options and self.kind not in cameras.BACKENDS:
            raise UsageError(f"camera {source}: options are settings of a device camera "
                             f"({', '.join(b.syntax for b in cameras.BACKENDS.values())})")
        self._device: cameras.DeviceCamera | None = None
        self._native = native
        self._robot_host = robot_host  # the pose a simulated camera renders from
        self._demand = threading.Event()  # a simulated camera renders when a frame is wanted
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
        if self.kind == "sim":
            from handeye_cli.capture.sim_camera import SimulatedCamera

            if self._robot_host is None:
                raise UsageError(f"camera source {self.source}: a simulated camera needs the robot "
                                 f"({option('robot_host', Metavar('HOST'))})")
            self._capture = SimulatedCamera.open(Path(str(self._target)), self._robot_host)
        elif self.kind in cameras.BACKENDS:
            self._capture = self._device = cameras.open_device_camera(self.source, self._options)
        else:
            self._capture = self._open_capture()
            if not self._capture.isOpened():
                self._capture.release()
                self._capture = None
                raise CameraError(self._open_failure(mark))
        capture = self._capture
        if self.kind == "file":
            fps = capture.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if math.isfinite(fps) and 0.1 <= fps <= 1000.0 else 30.0
            count = capture.get(cv2.CAP_PROP_FRAME_COUNT)
            self.frame_count = int(count) if math.isfinite(count) and count > 0 else None
        elif self.kind != "sim" and self._device is None:
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._thread = threading.Thread(target=self._run, name="handeye-camera", daemon=True)
        self._thread.start()
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None or self._error is not None, first_frame_timeout_s)
            error, latest = self._error, self._latest
        if latest is None:
            self.close()
            raise CameraError(f"camera {self.source} opened but delivered no frame within {first_frame_timeout_s:g} s"
                              + (f" ({error})" if error else "") + ": check the camera and its cable")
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
            elif self.kind == "sim":
                self._run_sim()
            else:
                self._run_live()
        except HandEyeError as err:  # a device camera's own words (the end of a recording...)
            self._fail(str(err))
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

    def _run_sim(self) -> None:
        """Render a frame whenever one is wanted (and at least every second, for a preview)."""
        number = 0
        while not self._stop.is_set():
            self._publish(self._capture.render(number), number)
            number += 1
            self._demand.wait(1.0)
            self._demand.clear()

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
                self._demand.set()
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
        if self.kind == "sim":
            return f"camera {self.source} ({size}, simulated: the rig's board seen from the robot's TCP pose)"
        if self._device is not None:
            return f"camera {self.source} ({size}, {self._device.label})"
        return f"camera {self.source} ({size}, {self.kind})"

    def metadata(self) -> dict[str, Any]:
        data: dict[str, Any] = {"source": self.source, "kind": self.kind}
        if self.image_size:
            data["image_width"], data["image_height"] = self.image_size
        if self.kind == "file":
            data["fps"] = self.fps
            data["frames"] = self.frame_count
        if self._device is not None:
            data.update(self._device.info)
        return data

    def session_notes(self, session_root: Path) -> list[str]:
        """A device camera's intrinsics written into the session as camera.yaml; the lines saying so."""
        return cameras.session_notes(self._device, session_root) if self._device is not None else []
