"""Intel RealSense colour streams through pyrealsense2 (the ``realsense`` extra).

Camera sources:

``realsense`` / ``realsense:SERIAL``
    the first (or that) connected RealSense's colour stream;
``realsense:RECORDING.db3`` (or ``.bag``)
    a recording (the RealSense Viewer's, or pyrealsense2's recorder) played back as a
    camera: frame ``n`` is delivered at its recorded time after the first one, as a video
    file plays, every frame in order, and the capture stops at the recording's end. This
    is how a capture is re-run offline.

Options (``KEY=VALUE``): ``width``, ``height`` and ``fps`` choose the colour stream profile
(live cameras; they must be one the device offers), and any option of the colour sensor
by its pyrealsense2 name (``exposure``, ``gain``, ``enable_auto_exposure``,
``white_balance``...), checked against the range the sensor reports.

Intrinsics: the device's factory calibration of the stream profile in use (it changes
with the resolution) is written to the session as camera.yaml. RealSense's
``brown_conrady`` coefficients are OpenCV's ``k1, k2, p1, p2, k3``; the ``modified`` and
``inverse`` Brown-Conrady models are taken only when all their coefficients are zero (as
on most colour streams), other models (``kannala_brandt4``, ``ftheta``) are not written.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.cameras import (
    BACKENDS,
    GRAB_TIMEOUT_S,
    CameraInfo,
    DeviceCamera,
    DeviceCameraError,
    DeviceIntrinsics,
    feature_error,
    import_sdk,
)
from handeye_cli.core.camera import CameraIntrinsics, check_intrinsics_bounds
from handeye_cli.core.errors import MissingExtraError, UsageError

BACKEND = BACKENDS["realsense"]
RECORDING_SUFFIXES = (".db3", ".bag")
#: profile options; every other option is one of the colour sensor's
PROFILE_KEYS = ("width", "height", "fps")
#: pixel formats of colour frames -> OpenCV conversion to BGR (None: already BGR)
CONVERSIONS = {"rgb8": cv2.COLOR_RGB2BGR, "bgr8": None, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR,
               "yuyv": cv2.COLOR_YUV2BGR_YUYV}


def _rs() -> Any:
    """pyrealsense2 (MissingExtraError without the realsense extra; UsageError without the system's libusb)."""
    try:
        return import_sdk(BACKEND, "pyrealsense2")
    except MissingExtraError as err:
        if "libusb" not in str(err):
            raise
        raise UsageError("camera realsense needs the system's libusb-1.0, which pyrealsense2 cannot load: "
                         "install it (Debian, Ubuntu: apt-get install libusb-1.0-0)") from err


def _is_recording(target: str) -> bool:
    return Path(target).suffix.lower() in RECORDING_SUFFIXES or Path(target).expanduser().is_file()


def list_cameras() -> list[CameraInfo]:
    """The connected RealSense devices with the colour resolutions each offers."""
    rs = _rs()
    out = []
    for device in rs.context().query_devices():
        serial = device.get_info(rs.camera_info.serial_number)
        sizes: set[tuple[int, int, int]] = set()
        for sensor in device.query_sensors():
            for profile in sensor.get_stream_profiles():
                if profile.stream_type() == rs.stream.color and profile.is_video_stream_profile():
                    video = profile.as_video_stream_profile()
                    sizes.add((video.width(), video.height(), profile.fps()))
        resolutions = tuple(f"{w}x{h}@{fps}" for w, h, fps in sorted(sizes, reverse=True))
        out.append(CameraInfo(f"realsense:{serial}", device.get_info(rs.camera_info.name), serial, resolutions))
    return out


def open_camera(target: str, options: list[tuple[str, str]]) -> RealSenseCamera:
    """Open ``realsense:TARGET`` (a serial, a recording, or empty for the first device) and start its colour stream.

    Raises
    ------
    MissingExtraError
        pyrealsense2 is not installed (or libusb-1.0 is missing).
    DeviceCameraError
        No such device or recording, or it cannot be started.
    UsageError
        An option the device does not have, or a value outside its range.
    """
    rs = _rs()
    source = f"realsense:{target}" if target else "realsense"
    profile_options = {k: v for k, v in options if k in PROFILE_KEYS}
    sensor_options = [(k, v) for k, v in options if k not in PROFILE_KEYS]
    config = rs.config()
    recording = Path(target).expanduser() if target and _is_recording(target) else None
    if recording is not None:
        if not recording.is_file():
            raise DeviceCameraError(f"no RealSense recording {recording}: give a .db3 or .bag file")
        if options:
            raise feature_error(source, options[0][0], "a recording plays as it was recorded")
        config.enable_device_from_file(str(recording), repeat_playback=False)
        config.enable_stream(rs.stream.color)
    else:
        serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        if (target and target not in serials) or not serials:
            what = f"no RealSense with serial {target}" if target else "no RealSense connected"
            raise DeviceCameraError(f"{what} (connected: {', '.join(serials) or 'none'}): check the USB3 cable "
                                    "and the serial (handeye cameras lists them)")
        config.enable_device(target or serials[0])
        width, height, fps = (_whole(source, k, profile_options.get(k, "0")) for k in PROFILE_KEYS)
        config.enable_stream(rs.stream.color, width, height, rs.format.bgr8, fps)
    pipeline = rs.pipeline()
    try:
        if recording is not None:
            # Every frame, in order, paced by its timestamps in grab(). Set before the start: a
            # playback starts in real time, and frames it plays before this would be dropped.
            config.resolve(pipeline).get_device().as_playback().set_real_time(False)
        started = pipeline.start(config)
    except RuntimeError as err:
        reason = " ".join(str(err).split())
        if recording is not None:
            raise DeviceCameraError(f"cannot play the RealSense recording {recording} ({reason})") from err
        raise DeviceCameraError(f"cannot start the RealSense colour stream {_profile_text(profile_options)} "
                                f"({reason}): the device may be in use by another program, or not offer it") from err
    try:
        device = started.get_device()
        settings = {k: _set_option(rs, device.first_color_sensor(), source, k, v) for k, v in sensor_options}
        stream = started.get_stream(rs.stream.color).as_video_stream_profile()
        intrinsics, reason = _intrinsics(rs, stream, device, recording)
    except BaseException:
        pipeline.stop()
        raise
    name, serial = device.get_info(rs.camera_info.name), device.get_info(rs.camera_info.serial_number)
    label = f"{name} (serial {serial}), colour {stream.width()}x{stream.height()} {stream.format().name} " \
            f"{stream.fps()} fps" + (f", playing {recording.name}" if recording is not None else "")
    info = {"backend": "realsense", "model": name, "serial": serial, "width": stream.width(),
            "height": stream.height(), "fps": stream.fps(), "format": stream.format().name, "settings": settings}
    if recording is not None:
        info["recording"] = str(recording.resolve())
    return RealSenseCamera(source, label, info, intrinsics, reason, pipeline, stream.format().name, recording)


def _whole(source: str, key: str, value: str) -> int:
    try:
        number = int(value)
    except ValueError:
        raise feature_error(source, key, f"{value!r} is not a whole number") from None
    if number < 0:
        raise feature_error(source, key, f"{value!r} is negative")
    return number


def _profile_text(options: dict[str, str]) -> str:
    return " ".join(f"{k}={v}" for k, v in options.items()) or "(the default profile)"


def _set_option(rs: Any, sensor: Any, source: str, key: str, value: str) -> float:
    option = getattr(rs.option, key, None)
    if option is None or not sensor.supports(option):
        raise feature_error(source, key, "the colour sensor has no such option (exposure, gain, "
                                         "enable_auto_exposure, white_balance...)")
    try:
        number = float(value)
    except ValueError:
        raise feature_error(source, key, f"{value!r} is not a number") from None
    span = sensor.get_option_range(option)
    if not span.min <= number <= span.max:
        raise feature_error(source, key, f"{value} is outside the sensor's range {span.min:g} to {span.max:g}")
    try:
        sensor.set_option(option, number)
    except RuntimeError as err:
        raise feature_error(source, key, f"the sensor refused {value} ({' '.join(str(err).split())})") from err
    return float(sensor.get_option(option))


def _intrinsics(rs: Any, stream: Any, device: Any, recording: Path | None) -> tuple[DeviceIntrinsics | None, str]:
    """The stream's intrinsics in OpenCV's model, or None and the reason."""
    intr = stream.get_intrinsics()
    model = intr.model.name
    coeffs = [float(c) for c in intr.coeffs]
    exact = {"none", "brown_conrady"}
    if model not in exact and not (model in ("modified_brown_conrady", "inverse_brown_conrady") and not any(coeffs)):
        return None, f"the RealSense stream's distortion model {model} is not OpenCV's"
    matrix = np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]], dtype=float)
    dist = np.array(coeffs[:5] if model != "none" else [0.0] * 5, dtype=float)
    try:
        camera = check_intrinsics_bounds(CameraIntrinsics(matrix, dist, (intr.width, intr.height), "device"))
    except ValueError as err:
        return None, f"the RealSense stream's intrinsics are not a real camera's ({err})"
    name, serial = device.get_info(rs.camera_info.name), device.get_info(rs.camera_info.serial_number)
    profile = f"colour stream {intr.width}x{intr.height} {stream.format().name} {stream.fps()} fps"
    if recording is not None:
        origin = f"intrinsics recorded in {recording.name} ({name}, serial {serial}, {profile}, model {model})"
    else:
        origin = f"factory intrinsics of {name} (serial {serial}), {profile}, distortion model {model}"
    return DeviceIntrinsics(camera, origin), ""


class RealSenseCamera(DeviceCamera):
    """A started colour stream, live or played back (:func:`open_camera`)."""

    def __init__(self, source: str, label: str, info: dict[str, Any], intrinsics: DeviceIntrinsics | None,
                 reason: str, pipeline: Any, pixel_format: str, recording: Path | None) -> None:
        super().__init__(source, label, info, intrinsics, reason or "the device reports no intrinsics")
        self._pipeline = pipeline
        self._conversion = CONVERSIONS.get(pixel_format, cv2.COLOR_RGB2BGR)
        self._recording = recording
        self._first: tuple[float, float] | None = None  # (monotonic, recorded ms) of the first frame played
        self._frames = 0

    def grab(self) -> NDArray[np.uint8] | None:
        ok, frames = self._pipeline.try_wait_for_frames(int(GRAB_TIMEOUT_S * 1000))
        if not ok:
            if self._recording is not None:
                raise DeviceCameraError(f"the recording {self._recording.name} ended after {self._frames} frames")
            return None
        colour = frames.get_color_frame()
        if not colour:
            return None
        image = np.asanyarray(colour.get_data())
        image = image.copy() if self._conversion is None else cv2.cvtColor(image, self._conversion)
        self._frames += 1
        if self._recording is not None:
            self._wait_until_due(float(colour.get_timestamp()))
        return np.ascontiguousarray(image, dtype=np.uint8)

    def _wait_until_due(self, recorded_ms: float) -> None:
        """Hold a played-back frame until its recorded time after the first frame (at most a grab timeout)."""
        now = time.monotonic()
        if self._first is None:
            self._first = (now, recorded_ms)
            return
        due = self._first[0] + (recorded_ms - self._first[1]) / 1000.0
        time.sleep(min(max(due - now, 0.0), GRAB_TIMEOUT_S))

    def close(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            pipeline.stop()
